//! `mtnav eval --trajectories FILE` writes the tip trajectories in the trainer's format, and a
//! kept policy re-evaluated reproduces the trajectories its training run recorded: the
//! committed IRL-dual run of the campaign (docs/results/campaign), first episodes
//! of its best evaluation. Fails when the simulator, the environment or the evaluation no
//! longer give that run's episodes (then the committed results are from another simulator).

use std::path::Path;
use std::process::Command;

const RUN: &str = "docs/results/campaign/runs/irl-dual-seed0";

#[test]
fn a_kept_policy_reproduces_its_recorded_trajectories() {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("eval-trajectories.csv");
    let _ = std::fs::remove_file(&out);
    let episodes = 3;
    let status = Command::new(env!("CARGO_BIN_EXE_mtnav"))
        .args(["eval", "--policy", &format!("{RUN}/best.safetensors")])
        .args(["--episodes", &episodes.to_string(), "--threads", "1"])
        .arg("--trajectories")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let written = std::fs::read_to_string(&out).unwrap();
    let recorded =
        std::fs::read_to_string(format!("{RUN}/trajectories/eval-000100194.csv")).unwrap();
    // The recorded file's rows of the first episodes (episode is the first column).
    let first: Vec<&str> = recorded
        .lines()
        .enumerate()
        .filter(|(i, l)| {
            *i == 0
                || l.split(',')
                    .next()
                    .and_then(|e| e.parse::<usize>().ok())
                    .is_some_and(|e| e < episodes)
        })
        .map(|(_, l)| l)
        .collect();
    let written: Vec<&str> = written.lines().collect();
    assert!(first.len() > 100, "{} rows", first.len());
    assert_eq!(written.len(), first.len(), "row counts differ");
    for (k, (w, r)) in written.iter().zip(&first).enumerate() {
        assert_eq!(w, r, "row {k} differs");
    }
}
