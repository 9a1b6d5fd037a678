//! The pipeline's grid and executors without training: the plan, run progress read from run
//! directories, task starts, the generated sbatch scripts and the parsing of squeue/sacct.
//! (The real Slurm run is `.ci/slurm-test`.)

use std::path::{Path, PathBuf};

use mtnav::env::Tracking;
use mtnav::pipeline::slurm::{self, SlurmConfig};
use mtnav::pipeline::{self, Plan, RunProgress, RunState, TaskStart};
use mtnav::train::RewardKind;

mod common;
use common::TestDir;

/// A scratch pipeline directory with its `runs/`.
fn pipeline_dir(name: &str) -> TestDir {
    let d = TestDir::new(name);
    std::fs::create_dir_all(d.join("runs")).unwrap();
    d
}

fn plan(seeds: &[u64]) -> Plan {
    Plan::new(
        true,
        seeds,
        3000,
        PathBuf::from("/abs/env.toml"),
        PathBuf::from("/abs/train.toml"),
        20,
    )
}

#[test]
fn plan_is_seed_major_over_the_four_configurations_and_round_trips() {
    let p = plan(&[0, 7]);
    let names: Vec<&str> = p.runs.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "dense-single-seed0",
            "dense-dual-seed0",
            "irl-dual-seed0",
            "shaped-dual-seed0",
            "dense-single-seed7",
            "dense-dual-seed7",
            "irl-dual-seed7",
            "shaped-dual-seed7"
        ]
    );
    assert_eq!(p.runs[6].reward, RewardKind::Irl);
    assert_eq!(p.runs[4].tracking, Tracking::Single);
    let d = pipeline_dir("plan");
    p.save(&d).unwrap();
    assert_eq!(Plan::load(&d).unwrap(), p);
    // The report still finds the quick flag in the same file.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(Plan::path(&d)).unwrap()).unwrap();
    assert_eq!(v["quick"], true);
    std::fs::write(Plan::path(&d), "{").unwrap();
    let e = Plan::load(&d).unwrap_err().to_string();
    assert!(
        e.contains("pipeline.json") && e.contains("malformed"),
        "{e}"
    );
}

fn checkpoint(dir: &Path, step: u64) {
    let json = serde_json::json!({
        "format": "mtnav-train-checkpoint-v1", "step": step, "episodes": 3, "updates": 10,
        "evals": 1, "wall_s": 1.0, "next_eval": step + 1, "next_checkpoint": step + 1,
        "best": null, "last_success_rate_pct": null, "last_eval_step": null,
        "weights": "checkpoint", "sessions": 1
    });
    std::fs::write(dir.join("checkpoint.json"), json.to_string()).unwrap();
}

#[test]
fn progress_and_task_start_follow_the_run_directory() {
    let d = pipeline_dir("progress");
    let run = d.join("runs").join("dense-single-seed0");
    assert_eq!(pipeline::run_progress(&run, 3000), RunProgress::NotStarted);
    assert_eq!(pipeline::task_start(&run, 3000).unwrap(), TaskStart::Fresh);

    // Killed before the first checkpoint: episodes logged, nothing to resume -> removed.
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("train.csv"),
        "step,episode\n200,1\n417,2\n", // the last complete row counts
    )
    .unwrap();
    assert_eq!(
        pipeline::run_progress(&run, 3000),
        RunProgress::Training { step: 417 }
    );
    assert_eq!(pipeline::task_start(&run, 3000).unwrap(), TaskStart::Fresh);
    assert!(!run.exists());

    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("train.csv"), "step,episode\n1400,7\n1612,8\n17").unwrap();
    checkpoint(&run, 1500);
    assert_eq!(
        pipeline::run_progress(&run, 3000),
        RunProgress::Training { step: 1612 }
    );
    assert_eq!(pipeline::task_start(&run, 3000).unwrap(), TaskStart::Resume);

    // At the step count but without final weights it is not finished.
    checkpoint(&run, 3000);
    assert_eq!(pipeline::task_start(&run, 3000).unwrap(), TaskStart::Resume);
    std::fs::write(run.join("final.safetensors"), b"x").unwrap();
    assert_eq!(
        pipeline::run_progress(&run, 3000),
        RunProgress::Finished { step: 3000 }
    );
    assert_eq!(pipeline::task_start(&run, 3000).unwrap(), TaskStart::Done);
}

#[test]
fn status_without_a_scheduler_reads_runs_and_logs() {
    let d = pipeline_dir("status");
    let p = plan(&[0]);
    p.save(&d).unwrap();
    let r1 = p.run_dir(&d, 1);
    std::fs::create_dir_all(&r1).unwrap();
    checkpoint(&r1, 3000);
    std::fs::write(r1.join("final.safetensors"), b"x").unwrap();
    let r2 = p.run_dir(&d, 2);
    std::fs::create_dir_all(&r2).unwrap();
    checkpoint(&r2, 1500);
    std::fs::create_dir_all(d.join("logs")).unwrap();
    std::fs::write(
        Plan::task_log(&d, 3),
        "[task 3] shaped-dual-seed0: starting\nerror: /x/train.toml: field `sac.lr`: must be > 0\n",
    )
    .unwrap();
    let s = pipeline::status(&d).unwrap();
    let states: Vec<&RunState> = s.runs.iter().map(|r| &r.state).collect();
    assert_eq!(
        states,
        [
            &RunState::NotStarted,
            &RunState::Finished,
            &RunState::Stopped,
            &RunState::Failed("/x/train.toml: field `sac.lr`: must be > 0".into()),
        ]
    );
    assert!(s.slurm.is_none() && s.report.is_none());
    // A task process holding its lock is running.
    let _held = pipeline::lock_task(&d, 2).unwrap();
    assert_eq!(
        pipeline::status(&d).unwrap().runs[2].state,
        RunState::Running
    );
}

#[test]
fn sbatch_scripts_hold_the_array_the_task_command_and_the_options() {
    let p = plan(&[0, 1]);
    let cfg = SlurmConfig {
        partition: Some("cpu".into()),
        time_limit: Some("2-00:00:00".into()),
        cpus_per_task: None,
        sbatch_options: vec!["--mem=4G".into()],
    };
    let dir = Path::new("/data/my pipe's");
    let exe = Path::new("/opt/mtnav/bin/mtnav");
    let s = slurm::train_script(dir, &p, exe, &cfg, 2);
    for line in [
        "#SBATCH --array=0-7\n",
        "#SBATCH --cpus-per-task=2\n",
        "#SBATCH --partition=cpu\n",
        "#SBATCH --time=2-00:00:00\n",
        "#SBATCH --mem=4G\n",
        "#SBATCH --requeue\n",
        "#   7     shaped-dual-seed1\n",
        "exec '/opt/mtnav/bin/mtnav' pipeline --out '/data/my pipe'\\''s' --task \"$SLURM_ARRAY_TASK_ID\"\n",
    ] {
        assert!(s.contains(line), "missing {line:?} in\n{s}");
    }
    // sbatch reads #SBATCH lines only before the first command.
    let first_cmd = s.find("\nset -eu").unwrap();
    assert!(s.rfind("#SBATCH").unwrap() < first_cmd);
    let r = slurm::report_script(dir, exe, &cfg, 2);
    assert!(r.contains("--finish\n") && r.contains("#SBATCH --job-name=mtnav-report\n"));
}

#[test]
fn slurm_options_are_checked() {
    let ok = SlurmConfig {
        time_limit: Some("90".into()),
        ..Default::default()
    };
    assert!(ok.validate("f").is_ok());
    for (c, field) in [
        (
            SlurmConfig {
                time_limit: Some("1h".into()),
                ..Default::default()
            },
            "time_limit",
        ),
        (
            SlurmConfig {
                partition: Some("a b".into()),
                ..Default::default()
            },
            "partition",
        ),
        (
            SlurmConfig {
                cpus_per_task: Some(0),
                ..Default::default()
            },
            "cpus_per_task",
        ),
        (
            SlurmConfig {
                sbatch_options: vec!["mem=4G".into()],
                ..Default::default()
            },
            "sbatch_options",
        ),
    ] {
        let e = c.validate("configs/slurm.toml").unwrap_err().to_string();
        assert!(
            e.starts_with("configs/slurm.toml: ") && e.contains(field),
            "{e}"
        );
    }
    let d = pipeline_dir("slurmcfg");
    let f = d.join("slurm.toml");
    std::fs::write(&f, "partitoin = \"cpu\"\n").unwrap();
    let e = SlurmConfig::load(&f).unwrap_err().to_string();
    assert!(e.contains("slurm.toml") && e.contains("partitoin"), "{e}");
    // The shipped file loads.
    SlurmConfig::load(Path::new("configs/slurm.toml")).unwrap();
}

#[test]
fn squeue_and_sacct_output_maps_to_run_states() {
    let q =
        slurm::parse_squeue("12_0|RUNNING|None\n12_1|PENDING|Resources\n13|PENDING|Dependency\n");
    assert_eq!(q["12_0"].run_state(), RunState::Running);
    assert_eq!(q["12_1"].run_state(), RunState::Queued("Resources".into()));
    assert_eq!(q["13"].run_state().to_string(), "queued (Dependency)");
    let a =
        slurm::parse_sacct("12_0|COMPLETED\n12_1|CANCELLED by 0\n12_[2-7]|PENDING\n12_3|TIMEOUT\n");
    assert_eq!(a["12_0"].run_state(), RunState::Finished);
    assert_eq!(
        a["12_1"].run_state(),
        RunState::Failed("Slurm state CANCELLED".into())
    );
    assert_eq!(
        a["12_3"].run_state(),
        RunState::Failed("Slurm state TIMEOUT".into())
    );
    assert!(!a.contains_key("12_[2-7]"));
}

#[test]
fn a_task_cannot_run_twice_at_once() {
    let d = pipeline_dir("lock");
    let held = pipeline::lock_task(&d, 3).unwrap();
    let e = pipeline::lock_task(&d, 3).unwrap_err().to_string();
    assert!(
        e.contains("train-3.lock") && e.contains("already running"),
        "{e}"
    );
    assert!(pipeline::lock_task(&d, 4).is_ok());
    drop(held);
    assert!(pipeline::lock_task(&d, 3).is_ok());
}
