"""The Python package against the Rust crate: run by tests/python/run.sh from the repo root.

Each check prints one line; any failure raises (exit status 1). ``ROLLOUT`` is the path of the
Rust reference rollout (JSON lines of ``cargo run --example rollout``), ``BENCH_JSON`` the
output of ``mtnav sim bench --workload random --json``.
"""

import importlib.util
import json
import os
import sys
import tempfile
import time

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import mtnav


def check_checker() -> str:
    for tracking, dim in (("single", 18), ("dual", 30)):
        env = gym.make("mtnav/KclMt-v0", tracking=tracking, render_mode="rgb_array")
        assert env.observation_space.shape == (dim,), env.observation_space
        assert env.action_space.shape == (4,) and env.action_space.low.min() == -1.0
        check_env(env.unwrapped, skip_render_check=False)
        env.reset(seed=3)
        img = env.render()
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3, img.shape
        # The frame shows something: lumen, devices and target are not all background.
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20
        env.close()
    print(f"check_env: passed (single 18 / dual 30 values, rgb_array {img.shape})")
    return "check_env ok"


def check_rollout(path: str) -> str:
    with open(path) as f:
        rows = [json.loads(line) for line in f]
    env = mtnav.KclMtEnv(tracking="single")
    seed = rows[0]["info"]["seed"]
    obs, info = env.reset(seed=seed)
    np.testing.assert_array_equal(obs, np.asarray(rows[0]["obs"], dtype=np.float32))
    assert info["target"] == rows[0]["info"]["target"], (info["target"], rows[0]["info"]["target"])
    for k, row in enumerate(rows[1:], 1):
        obs, reward, terminated, truncated, info = env.step(np.asarray(row["action"]))
        np.testing.assert_array_equal(obs, np.asarray(row["obs"], dtype=np.float32), err_msg=f"step {k}")
        assert reward == row["reward"], (k, reward, row["reward"])
        assert (terminated, truncated) == (row["terminated"], row["truncated"]), k
        for key in ("success", "steps", "path_ratio", "procedure_time_s", "max_contact_force_n", "sim_error"):
            assert info[key] == row["info"][key], (k, key, info[key], row["info"][key])
    print(f"rollout: Python equals Rust step by step ({len(rows) - 1} steps, seed {seed}, target {info['target']})")
    return f"rollout = Rust for {len(rows) - 1} steps"


def check_vector(bench_json: str) -> str:
    n = int(os.environ.get("MTNAV_VEC_ENVS", "4"))
    venv = mtnav.KclMtVectorEnv(n, tracking="single")
    obs, infos = venv.reset(seed=0)
    assert obs.shape == (n, 18) and infos["_success"].all()
    # The same seeds one at a time give the same first observations.
    for i in (0, n - 1):
        o, _ = mtnav.KclMtEnv(tracking="single").reset(seed=i)
        np.testing.assert_array_equal(obs[i], o)
    rng = np.random.default_rng(0)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 20.0:
        obs, rew, term, trunc, infos = venv.step(rng.uniform(-1, 1, size=(n, 4)))
        assert venv.observation_space.contains(obs) and np.isfinite(rew).all()
        steps += n
    rate = steps / (time.perf_counter() - t0)
    rust = json.loads(bench_json) if bench_json.strip() else {}
    rust_rate = rust.get("steps_per_second")
    print(f"vector env: {rate:.0f} steps/s ({n} envs, {venv.threads} threads, random actions, {steps} steps)"
          f" | Rust sim bench --workload random (1 thread): {rust_rate} steps/s")
    rust_text = f"{rust_rate:.0f}" if isinstance(rust_rate, (int, float)) else "n/a"
    return f"vector env {rate:.0f} steps/s ({n} envs, {venv.threads} threads) vs Rust sim bench {rust_text} steps/s (1 thread)"


def check_demos() -> str:
    demos = list(mtnav.read_demos("demos"))
    d = demos[0]
    assert d["obs"].shape[0] == d["acts"].shape[0] == d["summary"]["steps"] > 0
    assert d["obs"].shape[1] == d["meta"]["obs_layout"]["dim"]
    assert np.abs(d["acts"]).max() <= 1.0
    # Consecutive transitions chain: next_obs of step t is obs of step t+1.
    np.testing.assert_array_equal(d["next_obs"][:-1], d["obs"][1:])
    try:
        mtnav.read_demo("README.md")
        raise AssertionError("a non-MCAP file was read")
    except ValueError as e:
        assert "README.md" in str(e), e
    total = sum(len(x["rews"]) for x in demos)
    print(f"demos: {len(demos)} files, {total} (obs, action) pairs, obs dim {d['obs'].shape[1]}")
    return f"{len(demos)} demos read"


def check_sb3() -> str:
    """A short Stable-Baselines3 SAC run (the README's example at a small size): it learns
    without error (every gradient step's losses finite, the entropy temperature tuned down from
    its start of 1, the actor changed), saves, loads and predicts. Skipped only when
    stable-baselines3 is not installed; any error once it is fails the test."""
    if importlib.util.find_spec("stable_baselines3") is None:
        print("SB3 SAC: skipped (stable-baselines3 not installed)")
        return "SB3 SAC skipped (not installed)"
    import stable_baselines3
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainValues(BaseCallback):
        """The logger's ``train/*`` values after each gradient step (SAC records them in
        ``train()``; the logger clears them when it dumps, so they are read before the next
        rollout)."""

        def __init__(self):
            super().__init__()
            self.rows: dict[int, dict[str, float]] = {}

        def _on_step(self) -> bool:
            return True

        def _on_rollout_start(self) -> None:
            v = self.logger.name_to_value
            if "train/n_updates" in v:
                self.rows[int(v["train/n_updates"])] = {k: float(x) for k, x in v.items() if k.startswith("train/")}

    steps = int(os.environ.get("MTNAV_SB3_STEPS", "3000"))
    learning_starts = 100
    if steps <= learning_starts + 1:
        raise ValueError(f"MTNAV_SB3_STEPS={steps}: must exceed learning_starts + 1 = {learning_starts + 1}")
    env = gym.make("mtnav/KclMt-v0", tracking="dual", reward="dense")
    model = SAC("MlpPolicy", env, learning_starts=learning_starts, batch_size=64, buffer_size=10_000,
                policy_kwargs={"net_arch": [64, 64]}, seed=0, verbose=0)
    before = [p.detach().clone() for p in model.policy.actor.parameters()]
    values = TrainValues()
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=values)
    seconds = time.perf_counter() - t0
    rate = steps / seconds

    assert model.num_timesteps == steps, model.num_timesteps
    # One gradient step per env step after learning_starts; the last one is recorded after
    # the last rollout, so at least all but one were read.
    assert values.rows and len(values.rows) >= steps - learning_starts - 1, (len(values.rows), steps)
    for n, row in values.rows.items():
        for key in ("train/actor_loss", "train/critic_loss", "train/ent_coef"):
            assert np.isfinite(row[key]), (n, key, row[key])
    last = values.rows[max(values.rows)]
    # "auto" entropy tuning starts at 1.0; the policy's entropy is above the target (-4) at
    # first, so a working temperature gradient lowers it.
    assert last["train/ent_coef"] < 0.95, last
    changed = any((a != b.detach()).any().item() for a, b in zip(before, model.policy.actor.parameters()))
    assert changed, "SAC did not update the actor"

    obs, _ = env.reset(seed=1)
    a, _ = model.predict(obs, deterministic=True)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "sac_mtnav.zip")
        model.save(path)
        loaded = SAC.load(path, env=env)
    b, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, b, err_msg="the loaded model predicts differently")
    assert env.action_space.contains(b.astype(np.float32)), b
    obs, reward, terminated, truncated, info = env.step(b)
    assert np.isfinite(reward) and info["sim_error"] is None, info
    env.close()
    print(f"SB3 SAC: {steps} steps ({len(values.rows)} gradient steps) learned in {seconds:.0f} s = {rate:.1f} steps/s,"
          f" critic loss {last['train/critic_loss']:.3g}, ent_coef {last['train/ent_coef']:.3f};"
          f" saved, loaded, same prediction (stable-baselines3 {stable_baselines3.__version__},"
          f" torch {torch.__version__}, gymnasium {gym.__version__})")
    return f"SB3 SAC {steps} steps learned + saved + loaded at {rate:.1f} steps/s"


def main() -> None:
    parts = [
        check_checker(),
        check_rollout(os.environ["ROLLOUT"]),
        check_demos(),
        check_vector(os.environ.get("BENCH_JSON", "")),
        check_sb3(),
    ]
    print("SUMMARY: " + "; ".join(parts))


if __name__ == "__main__":
    try:
        main()
    except Exception as e:  # one line for the log, then fail
        print(f"python tests FAILED: {type(e).__name__}: {e}", file=sys.stderr)
        raise
