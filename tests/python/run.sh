#!/usr/bin/env bash
# The Python package (issue 19): build the wheel with maturin in a virtual env, pip install it
# and run tests/python/test_mtnav.py against the Rust crate (check_env, a rollout equal to
# the Rust env's step by step, demos as arrays, vector env steps/s beside `mtnav sim bench`,
# a short Stable-Baselines3 SAC run). Called by .ci/run after `cargo test --release`.
#
# Prints one summary line. When Python tooling cannot be installed it says so and exits 0 (CI
# stays green on the Rust tests); a failing test exits 1.
#
# Stable-Baselines3 needs torch, and PyPI's torch for Linux pulls the CUDA libraries (GBs);
# Debian ships a CPU-only build for its /usr/bin/python3 (python3-torch 1.13.1, ~150 MB of
# packages), installed here with apt-get when run as root. The venv then sees it
# (--system-site-packages). With PYTHON set, that interpreter is used as it is: its own torch,
# if it has one. Without a torch the SAC check is skipped and the summary says why.
set -uo pipefail
cd "$(dirname "$0")/../.." || exit 1
log=target/python-tests.log
mkdir -p target
: >"$log"
skip() {
  echo "python tests: SKIPPED ($1; details in $log)"
  exit 0
}
has_torch() { "$1" -c "import torch" >/dev/null 2>&1; }
root=false
[ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && root=true
py=${PYTHON:-python3}
no_torch="no torch for $py"
if [ -z "${PYTHON:-}" ] && ! has_torch "$py"; then
  debian_py=/usr/bin/python3
  if ! has_torch "$debian_py"; then
    if $root; then
      { apt-get update && apt-get install -y --no-install-recommends python3-torch python3-venv; } >>"$log" 2>&1 ||
        no_torch="apt-get install python3-torch failed"
    elif command -v apt-get >/dev/null 2>&1; then
      no_torch="Debian's python3-torch is not installed and installing it needs root"
    else
      no_torch="no CPU torch: not Debian, and $py has no torch (set PYTHON to a python with torch)"
    fi
  fi
  has_torch "$debian_py" && py=$debian_py
fi
command -v "$py" >/dev/null 2>&1 || skip "no $py"
torch=false
has_torch "$py" && torch=true

venv=target/py-venv
# A venv made by another interpreter or without the system's torch is made anew.
want="$(command -v "$py") torch=$torch"
if [ "$(cat "$venv/.mtnav-python" 2>/dev/null)" != "$want" ]; then
  rm -rf "$venv"
fi
if [ ! -x "$venv/bin/pip" ]; then
  opts=()
  $torch && opts=(--system-site-packages)
  if ! "$py" -m venv "${opts[@]}" "$venv" >>"$log" 2>&1; then
    # Debian's python3 needs python3-venv for ensurepip.
    if $root; then
      { apt-get update && apt-get install -y python3-venv; } >>"$log" 2>&1
    fi
    rm -rf "$venv"
    "$py" -m venv "${opts[@]}" "$venv" >>"$log" 2>&1 || skip "cannot create a virtual env"
  fi
  echo "$want" >"$venv/.mtnav-python"
fi
pip=("$venv/bin/python" -m pip --disable-pip-version-check -q)
if $torch; then
  # Stable-Baselines3 2.4.1 is the newest release for torch < 2.3 (2.5 needs torch >= 2.3); it
  # needs gymnasium < 1.1, and numpy < 2 for a torch built against numpy 1.x. --no-deps for
  # SB3 itself: Debian's torch calls itself 1.13.0a0, which pip reads as older than SB3's
  # torch >= 1.13 and would replace by PyPI's CUDA build; its other requirements are here.
  "${pip[@]}" install "maturin>=1.9,<2" "gymnasium>=1.0,<1.1" "numpy>=1.24,<2" cloudpickle pandas matplotlib \
    >>"$log" 2>&1 || skip "cannot pip install maturin, gymnasium, numpy, pandas, matplotlib"
  if "${pip[@]}" install --no-deps "stable-baselines3==2.4.1" >>"$log" 2>&1; then
    sb3="installed"
  else
    sb3="not installed (pip install stable-baselines3 failed)"
  fi
else
  "${pip[@]}" install "maturin>=1.9,<2" "gymnasium>=1.0,<2" "numpy>=1.24" >>"$log" 2>&1 ||
    skip "cannot pip install maturin, gymnasium, numpy"
  sb3="not installed ($no_torch)"
fi

# The Rust references: a seeded rollout and the simulator's own steps/s (already built by
# `cargo test --release`, so these are quick).
cargo build --release --locked --example rollout --bin mtnav >>"$log" 2>&1 || {
  echo "python tests: FAILED (cargo build of the Rust references; see $log)"
  exit 1
}
rollout=target/python-rollout.jsonl
target/release/examples/rollout configs single 7 60 >"$rollout" 2>>"$log" || {
  echo "python tests: FAILED (the Rust rollout; see $log)"
  exit 1
}
bench=$(target/release/mtnav sim bench --workload random --steps 500 --json 2>>"$log") || bench=""

# The wheel, built as a user would (`maturin build --release`), then installed.
rm -rf target/wheels
"$venv/bin/maturin" build --release --locked -o target/wheels >>"$log" 2>&1 || {
  echo "python tests: FAILED (maturin build; see $log)"
  exit 1
}
"${pip[@]}" install --force-reinstall --no-deps target/wheels/mtnav-*.whl >>"$log" 2>&1 || {
  echo "python tests: FAILED (pip install of the wheel; see $log)"
  exit 1
}
out=$(ROLLOUT=$rollout BENCH_JSON=$bench "$venv/bin/python" tests/python/test_mtnav.py 2>&1)
status=$?
echo "$out" >>"$log"
if [ $status -ne 0 ]; then
  echo "python tests: FAILED ($(echo "$out" | grep 'FAILED' | tail -1); see $log)"
  exit 1
fi
echo "python tests: passed: $(echo "$out" | sed -n 's/^SUMMARY: //p'); stable-baselines3 $sb3 (details in $log)"
