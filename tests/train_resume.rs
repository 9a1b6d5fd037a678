//! Kill -9 + `--resume` continues a `--workers 0` run exactly: the checkpoint carries every
//! network, Adam's moments and the replay buffer, and the random streams are re-seeded from
//! (seed, step) at every checkpoint, so the resumed run makes the same updates as one that
//! was never stopped (same CSV rows, bit-identical final weights).

mod common;
use common::TestDir;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn mtnav() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mtnav"))
}

/// A tiny run on kcl-mt (60-step episodes, small LSTM SAC, 2 expert episodes with behaviour
/// cloning, 2 validation episodes, the Polyak-averaged policy evaluated), checkpoints every
/// 120 steps.
fn write_config(dir: &Path) -> PathBuf {
    common::write_short_env(dir);
    let train_toml = "env = \"env.toml\"\nworkers = 0\ncheckpoint_every = 120\n\
         tracking = \"dual\"\neval_threads = 1\nvalidation_targets = 2\n[expert]\nepisodes = 2\n\
         [sac]\ntotal_steps = 720\nheatup_steps = 100\neval_every = 240\neval_episodes = 2\n\
         embedder = \"lstm\"\nembedder_size = 8\nhidden = [16, 16]\nbatch_size = 8\nseq_len = 4\n\
         burn_in = 2\nbuffer_size = 10000\nbc_weight = 0.4\npolyak_policy_tau = 0.05\n";
    let p = dir.join("train.toml");
    std::fs::write(&p, train_toml).unwrap();
    p
}

/// The CSV without the columns that measure time (steps/s, wall seconds).
fn timeless(path: &Path, drop: &[&str]) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<bool> = header.iter().map(|h| !drop.contains(h)).collect();
    lines
        .map(|l| {
            l.split(',')
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(v, _)| v)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

/// Every tensor of a safetensors file, by name (the header's metadata order varies).
fn tensors(path: &Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.data().to_vec()))
        .collect();
    out.sort();
    assert!(!out.is_empty());
    out
}

#[test]
fn kill_and_resume_gives_the_same_updates_as_an_uninterrupted_run() {
    let dir = TestDir::new("resume-exact");
    let cfg = write_config(&dir);
    let (whole, killed) = (dir.join("whole"), dir.join("killed"));

    let out = mtnav()
        .args(["train", "--config"])
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&whole)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // The same run, killed (SIGKILL) as soon as its first checkpoint is on disk.
    let mut child = mtnav()
        .args(["train", "--config"])
        .arg(&cfg)
        .arg("--run-dir")
        .arg(&killed)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !killed.join("checkpoint.json").exists() {
        assert!(t0.elapsed() < Duration::from_secs(300), "no checkpoint");
        assert!(
            child.try_wait().unwrap().is_none(),
            "ended before a checkpoint"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let ckpt: serde_json::Value =
        serde_json::from_slice(&std::fs::read(killed.join("checkpoint.json")).unwrap()).unwrap();
    let at = ckpt["step"].as_u64().unwrap();
    assert!(at < 720, "killed at the checkpoint of step {at}");

    let out = mtnav()
        .args(["train", "--resume", "--run-dir"])
        .arg(&killed)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(&format!("resumed from {at}")), "{stdout}");

    let time_cols = ["steps_per_s", "wall_s", "eval_wall_s"];
    let strip = |p: &Path| -> serde_json::Value {
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        for k in ["paper", "validation"] {
            v[k].as_object_mut().map(|o| o.remove("wall_s"));
        }
        v
    };
    let f = "selection.json";
    assert_eq!(strip(&whole.join(f)), strip(&killed.join(f)), "{f}");
    for csv in ["train.csv", "eval.csv", "eval_targets.csv"] {
        let (a, b) = (
            timeless(&whole.join(csv), &time_cols),
            timeless(&killed.join(csv), &time_cols),
        );
        assert!(a.len() >= 3, "{csv}: {} rows", a.len());
        assert_eq!(a, b, "{csv} differs after the resume at step {at}");
    }
    // The averaged policy (final, best, selected are averaged ones) resumes exactly too.
    for f in [
        "final.safetensors",
        "best.safetensors",
        "selected.safetensors",
    ] {
        assert_eq!(
            tensors(&whole.join(f)),
            tensors(&killed.join(f)),
            "{f} differs after the resume at step {at}"
        );
    }
}

#[test]
fn resume_of_a_run_stopped_before_its_first_checkpoint_starts_it_again() {
    let dir = TestDir::new("resume-empty");
    let cfg_path = write_config(&dir);
    let run = dir.join("run");
    // What a run killed before its first checkpoint leaves: its config and a few log rows.
    let mut cfg = mtnav::train::TrainConfig::load(&cfg_path).unwrap();
    cfg.sac.total_steps = 150;
    std::fs::create_dir_all(run.join("trajectories")).unwrap();
    std::fs::write(run.join("config.toml"), cfg.to_toml()).unwrap();
    std::fs::write(run.join("train.csv"), "garbage of the killed run\n").unwrap();
    std::fs::write(run.join("trajectories/eval-000000120.csv"), "x\n").unwrap();
    let mut notes = Vec::new();
    let rep = mtnav::train::train_run(&cfg, &run, true, &mut |e| {
        if let mtnav::train::Event::Note(n) = e {
            notes.push(n.clone());
        }
    })
    .unwrap();
    assert_eq!(rep.resumed_from, None);
    assert!(rep.steps >= 150);
    assert!(
        notes.iter().any(|n| n.contains("no checkpoint yet")),
        "{notes:?}"
    );
    let text = std::fs::read_to_string(run.join("train.csv")).unwrap();
    assert!(!text.contains("garbage"), "the old rows are gone");
    assert!(run.join("checkpoint.json").exists());
}

#[test]
fn a_diverging_run_stops_with_an_error_and_writes_no_nan() {
    let dir = TestDir::new("diverge");
    let cfg_path = write_config(&dir);
    let mut cfg = mtnav::train::TrainConfig::load(&cfg_path).unwrap();
    (cfg.sac.q_lr, cfg.sac.policy_lr, cfg.sac.alpha_lr) = (1e6, 1e6, 1e6);
    let run = dir.join("run");
    let err = mtnav::train::train_run(&cfg, &run, false, &mut |_| {}).expect_err("diverged");
    assert!(
        matches!(err, mtnav::train::TrainError::Diverged { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("diverged"), "{err}");
    for f in ["train.csv", "eval.csv", "eval_targets.csv"] {
        let text = std::fs::read_to_string(run.join(f)).unwrap_or_default();
        assert!(!text.to_lowercase().contains("nan"), "{f}: {text}");
        assert!(!text.contains("inf"), "{f}: {text}");
    }
    assert!(!run.join("final.safetensors").exists());
}
