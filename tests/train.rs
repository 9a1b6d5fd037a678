//! `mtnav::train`: a short run completes, writes its run directory, stops, resumes after a
//! simulated kill (continuing the step counter, appending to the CSVs) and its best policy
//! evaluates; each reward mode wires the right reward (dense = R1 on known transitions,
//! shaped = dense + 0.001 · IRL with a stub IRL reward, irl = the IRL reward); irl / shaped
//! without models are a clear error; the shipped config loads.

mod common;
use common::TestDir;

use std::path::Path;

use mtnav::anatomy::Split;
use mtnav::env::{ACT_DIM, MtEnv, Reward, RewardContext, TargetRef, Tracking};
use mtnav::rl::PolicyModel;
use mtnav::train::rundir::{self, CheckpointState};
use mtnav::train::{
    Acting, Event, RewardKind, SHAPING_ALPHA, TrainConfig, TrainError, evaluate_heldout,
    evaluate_set_acting, make_reward, make_reward_with, train_run,
};

/// An env config like the shipped one (absolute paths) with a 60-step timeout, and a tiny
/// training config next to it.
fn tiny_config(dir: &Path, workers: usize, total: u64) -> TrainConfig {
    common::write_short_env(dir);
    let train_toml = format!(
        "env = \"env.toml\"\nworkers = {workers}\ncheckpoint_every = 150\ntracking = \"dual\"\n\
         validation_targets = 4\n\
         [sac]\ntotal_steps = {total}\nheatup_steps = 100\neval_every = 200\neval_episodes = 2\n\
         embedder = \"lstm\"\nembedder_size = 8\nhidden = [16, 16]\nbatch_size = 8\nseq_len = 4\n\
         burn_in = 2\nbuffer_size = 10000\n"
    );
    let p = dir.join("train.toml");
    std::fs::write(&p, train_toml).unwrap();
    TrainConfig::load(&p).unwrap()
}

fn csv_rows(p: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

#[test]
fn short_run_writes_the_run_dir_stops_resumes_and_evaluates() {
    let dir = TestDir::new("run");
    let run = dir.join("run");
    let mut cfg = tiny_config(&dir, 1, 400);
    let mut evals = 0;
    let rep = train_run(&cfg, &run, false, &mut |e| {
        if matches!(e, Event::Eval(_)) {
            evals += 1
        }
    })
    .unwrap();
    assert!(
        rep.steps >= 400 && rep.steps < 400 + 60,
        "steps {}",
        rep.steps
    );
    assert!(rep.updates > 0, "the learner updated");
    assert!(evals >= 2, "evaluations: {evals}");
    for f in [
        "config.toml",
        "env.toml",
        "train.csv",
        "eval.csv",
        "eval_targets.csv",
        "checkpoint.json",
        "best.safetensors",
        "best.json",
        "best_eval.json",
        "selected.safetensors",
        "selection.json",
        "final.safetensors",
        "final.json",
        "best_trajectories.csv",
    ] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    let st: CheckpointState = rundir::read_checkpoint(&run).unwrap();
    assert_eq!(st.step, rep.steps);
    assert!(run.join(&st.weights).exists());
    assert!(run.join(st.replay.as_deref().unwrap()).exists());
    assert_eq!(
        std::fs::read_dir(run.join("checkpoints")).unwrap().count(),
        3,
        "one checkpoint kept (weights + json + replay)"
    );
    let train1 = csv_rows(&run.join("train.csv"));
    assert_eq!(train1.last().unwrap()[0].parse::<u64>().unwrap(), rep.steps);
    let eval1 = csv_rows(&run.join("eval.csv"));
    assert_eq!(eval1.len(), evals);
    assert_eq!(csv_rows(&run.join("eval_targets.csv")).len(), 2 * evals);
    assert!(std::fs::read_dir(run.join("trajectories")).unwrap().count() >= 2);
    // A second start without --resume refuses to overwrite.
    let again = train_run(&cfg, &run, false, &mut |_| {});
    assert!(matches!(again, Err(TrainError::RunDir { .. })));

    // Simulate a kill -9 after the checkpoint: a row logged later must not survive resume.
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(run.join("train.csv"))
        .unwrap();
    writeln!(f, "999999,99,0,lica:train:0,0,1,0,0,0,,,,,,,,0,0").unwrap();
    drop(f);

    // Resume from the run's own config with a larger total.
    let mut resumed = TrainConfig::load(&run.join("config.toml")).unwrap();
    assert_eq!(
        resumed.sac, cfg.sac,
        "config.toml holds the resolved config"
    );
    resumed.sac.total_steps = 700;
    cfg.sac.total_steps = 700;
    let rep2 = train_run(&resumed, &run, true, &mut |_| {}).unwrap();
    assert_eq!(rep2.resumed_from, Some(rep.steps));
    assert!(rep2.steps >= 700 && rep2.steps > rep.steps);
    assert!(rep2.updates > rep.updates, "update counter continues");
    let st2 = rundir::read_checkpoint(&run).unwrap();
    assert_eq!((st2.step, st2.sessions), (rep2.steps, 2));
    let train2 = csv_rows(&run.join("train.csv"));
    assert!(train2.len() > train1.len());
    assert_eq!(
        &train2[..train1.len()],
        &train1[..],
        "rows before the checkpoint kept"
    );
    let steps: Vec<u64> = train2.iter().map(|r| r[0].parse().unwrap()).collect();
    assert!(
        steps.windows(2).all(|w| w[0] < w[1]),
        "step column increases: {steps:?}"
    );
    let episodes: Vec<u64> = train2.iter().map(|r| r[1].parse().unwrap()).collect();
    assert!(
        episodes.windows(2).all(|w| w[1] == w[0] + 1),
        "episode counter continues"
    );
    assert!(csv_rows(&run.join("eval.csv")).len() > eval1.len());

    // The validation selection: the first evaluation with the highest validation success
    // (ties: lower validation procedure time, then higher return), reported with its held-out
    // metrics.
    let text = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let evals = csv_rows(&run.join("eval.csv"));
    let num = |r: &Vec<String>, c: &str| r[col(c)].parse::<f64>().ok();
    let key = |r: &Vec<String>| {
        (
            num(r, "val_success_rate_pct").unwrap(),
            -num(r, "val_procedure_time_s").unwrap_or(f64::INFINITY),
            num(r, "val_mean_return").unwrap(),
        )
    };
    let mut want = &evals[0];
    for r in &evals {
        assert_eq!(r[col("val_episodes")], "4", "4 validation episodes");
        if key(r) > key(want) {
            want = r;
        }
    }
    let sel: rundir::Selection =
        serde_json::from_str(&std::fs::read_to_string(run.join("selection.json")).unwrap())
            .unwrap();
    let v = sel.validation.expect("a validation selection");
    assert_eq!(v.step.to_string(), want[col("step")]);
    assert_eq!(Some(v.success_rate_pct), num(want, "success_rate_pct"));
    assert_eq!(
        Some(v.val_success_rate_pct),
        num(want, "val_success_rate_pct")
    );
    let last_marked = evals
        .iter()
        .rev()
        .find(|r| r[col("selected")] == "1")
        .unwrap();
    assert_eq!(last_marked[col("step")], want[col("step")]);
    assert_eq!(
        sel.paper,
        Some(rundir::read_checkpoint(&run).unwrap().best.unwrap())
    );

    // The best policy evaluates on the held-out targets.
    let policy = PolicyModel::load(&run.join("best.safetensors")).unwrap();
    let env = MtEnv::load(&dir.join("env.toml")).unwrap();
    let mut env_cfg = env.config().clone();
    env_cfg.tracking = Tracking::Dual;
    let env = MtEnv::from_config(env_cfg).unwrap();
    let s = evaluate_heldout(&policy, &env, 3, 2, true).unwrap();
    assert_eq!(s.episodes.len(), 3);
    let targets: Vec<String> = s.episodes.iter().map(|e| e.target.to_string()).collect();
    assert_eq!(targets, ["lica:test:0", "lica:test:1", "lica:test:2"]);
    assert!(
        s.episodes
            .iter()
            .all(|e| e.target.split == Split::Test && e.trajectory.len() == e.steps + 1)
    );
    assert!((0.0..=100.0).contains(&s.success_rate_pct));
    // Deterministic: the same numbers on one thread.
    let s1 = evaluate_heldout(&policy, &env, 3, 1, false).unwrap();
    assert_eq!(s1.path_ratio_pct, s.path_ratio_pct);
    // Sampled actions: reproducible from the seed on any number of threads, and not the
    // deterministic episodes.
    let envs = std::slice::from_ref(&env);
    let sampled = |seed, threads| {
        evaluate_set_acting(&policy, envs, 3, threads, false, Acting::Sampled { seed }).unwrap()
    };
    let outcome = |s: &mtnav::train::EvalSummary| -> Vec<(usize, u64)> {
        s.episodes
            .iter()
            .map(|e| (e.steps, e.path_ratio.to_bits()))
            .collect()
    };
    let (a, b) = (sampled(7, 1), sampled(7, 2));
    assert_eq!(outcome(&a), outcome(&b));
    assert_ne!(
        outcome(&a),
        outcome(&s1),
        "sampled differs from deterministic"
    );
    assert_ne!(outcome(&a), outcome(&sampled(8, 1)), "the seed matters");
    // Every evaluation's policy is kept: one file per eval.csv row, named by its step.
    let mut kept: Vec<String> = std::fs::read_dir(run.join("evals"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".safetensors"))
        .collect();
    kept.sort();
    let want: Vec<String> = evals
        .iter()
        .map(|r| {
            format!(
                "step-{:09}.safetensors",
                r[col("step")].parse::<u64>().unwrap()
            )
        })
        .collect();
    assert_eq!(kept, want);
    PolicyModel::load(&run.join("evals").join(&want[0])).unwrap();
}

#[test]
fn single_thread_runs_are_reproducible() {
    let dir = TestDir::new("repro");
    let cfg = tiny_config(&dir, 0, 150);
    let cols = |run: &Path| -> Vec<Vec<String>> {
        // Drop the timing columns (steps_per_s, wall_s).
        csv_rows(&run.join("train.csv"))
            .into_iter()
            .map(|r| r[..r.len() - 2].to_vec())
            .collect()
    };
    train_run(&cfg, &dir.join("a"), false, &mut |_| {}).unwrap();
    train_run(&cfg, &dir.join("b"), false, &mut |_| {}).unwrap();
    let (a, b) = (cols(&dir.join("a")), cols(&dir.join("b")));
    assert!(!a.is_empty());
    assert_eq!(a, b);
}

fn kcl_env() -> MtEnv {
    MtEnv::load(Path::new("configs/env.toml")).unwrap()
}

#[test]
fn validation_targets_are_distinct_training_targets_over_both_branches() {
    use mtnav::env::list_targets;
    use mtnav::train::eval::validation_schedule;
    let env = kcl_env();
    let envs = std::slice::from_ref(&env);
    let plan = validation_schedule(envs, 10);
    let names: Vec<String> = plan.iter().map(|(_, t)| t.to_string()).collect();
    // 5 per branch, alternating, spread evenly over each branch's 20 training targets.
    assert_eq!(
        names,
        [
            "lica:train:2",
            "rica:train:2",
            "lica:train:6",
            "rica:train:6",
            "lica:train:10",
            "rica:train:10",
            "lica:train:14",
            "rica:train:14",
            "lica:train:18",
            "rica:train:18"
        ]
    );
    let heldout = list_targets(env.anatomy(), Split::Test);
    let train = list_targets(env.anatomy(), Split::Train);
    for (a, t) in &plan {
        assert_eq!(*a, 0);
        assert!(!heldout.contains(t), "{t} is held out");
        assert!(train.contains(t), "{t} is a training target");
    }
    assert_eq!(validation_schedule(envs, 10), plan, "deterministic");
    // Capped at the 40 distinct training targets; 0 = none; an odd count favours LICA.
    let all = validation_schedule(envs, 100);
    assert_eq!(all.len(), train.len());
    let mut uniq: Vec<String> = all.iter().map(|(_, t)| t.to_string()).collect();
    uniq.sort();
    uniq.dedup();
    assert_eq!(uniq.len(), train.len());
    assert!(validation_schedule(envs, 0).is_empty());
    let three = validation_schedule(envs, 3);
    assert_eq!(three.iter().filter(|(_, t)| t.region == "lica").count(), 2);
}

/// A stand-in for the IRL reward R2 (test double, not shipped): a smooth function of the
/// action and the step.
#[derive(Clone)]
struct StubIrl;

impl Reward for StubIrl {
    fn reset(&mut self, _ctx: &RewardContext) {}
    fn reward(&mut self, ctx: &RewardContext) -> f64 {
        0.3 + ctx.action[0] - 0.5 * ctx.action[2] + 0.01 * ctx.step as f64
    }
}

fn stub_value(a: &[f64; ACT_DIM], step: usize) -> f64 {
    0.3 + a[0] - 0.5 * a[2] + 0.01 * step as f64
}

const ACTIONS: [[f64; ACT_DIM]; 4] = [
    [1.0, 0.0, 1.0, 0.0],
    [1.0, 0.5, 0.8, -0.2],
    [-0.3, 1.0, 0.5, 0.0],
    [0.7, -1.0, 0.0, 0.4],
];

#[test]
fn dense_reward_is_r1_on_known_transitions() {
    let mut env = kcl_env();
    let r = make_reward(RewardKind::Dense, Path::new("/nonexistent"), &env).unwrap();
    env.set_reward(r);
    let target: TargetRef = "lica:train:0".parse().unwrap();
    env.reset_to(&target, 0).unwrap();
    let mut before = env.info().path_length_mm;
    for (k, a) in ACTIONS.iter().cycle().take(12).enumerate() {
        let tr = env.step_checked(a).unwrap();
        let after = tr.info.path_length_mm;
        let r1 = -0.005 - 0.001 * (after - before) + if tr.terminated { 1.0 } else { 0.0 };
        assert!(
            (tr.reward - r1).abs() < 1e-12,
            "step {k}: {} vs R1 {r1}",
            tr.reward
        );
        before = after;
    }
    assert!(
        env.info().path_length_mm < env.info().initial_path_length_mm,
        "the wire moved in"
    );
}

#[test]
fn shaped_is_dense_plus_alpha_irl_and_irl_is_the_irl_reward() {
    assert_eq!(SHAPING_ALPHA, 0.001);
    let target: TargetRef = "rica:train:3".parse().unwrap();
    let base = kcl_env();
    let mut dense = base.clone();
    dense.set_reward(make_reward_with(RewardKind::Dense, || panic!("dense needs no IRL")).unwrap());
    let mut shaped = base.clone();
    shaped.set_reward(make_reward_with(RewardKind::Shaped, || Ok(Box::new(StubIrl))).unwrap());
    let mut irl = base.clone();
    irl.set_reward(make_reward_with(RewardKind::Irl, || Ok(Box::new(StubIrl))).unwrap());
    for e in [&mut dense, &mut shaped, &mut irl] {
        e.reset_to(&target, 7).unwrap();
    }
    for (k, a) in ACTIONS.iter().cycle().take(8).enumerate() {
        let (d, s, i) = (
            dense.step_checked(a).unwrap(),
            shaped.step_checked(a).unwrap(),
            irl.step_checked(a).unwrap(),
        );
        assert_eq!(d.obs, s.obs, "same dynamics");
        let r2 = stub_value(a, k + 1);
        assert!((i.reward - r2).abs() < 1e-12, "irl = R2");
        assert!(
            (s.reward - (d.reward + 0.001 * r2)).abs() < 1e-12,
            "step {k}: shaped {} vs {} + 0.001 * {r2}",
            s.reward,
            d.reward
        );
    }
}

#[test]
fn irl_and_shaped_without_models_are_a_clear_error() {
    let env = kcl_env();
    for kind in [RewardKind::Irl, RewardKind::Shaped] {
        let Err(e) = make_reward(kind, Path::new("/nonexistent/models"), &env) else {
            panic!("{kind} without models must fail");
        };
        let msg = e.to_string();
        assert!(
            msg.contains("IRL models not available: run `mtnav irl fit demos/`"),
            "{msg}"
        );
    }
}

#[test]
fn shipped_config_loads_and_rejects_unknown_keys() {
    let cfg = TrainConfig::load(Path::new("configs/train.toml")).unwrap();
    assert_eq!(cfg.sac.embedder, mtnav::rl::EmbedderKind::Lstm);
    assert_eq!(cfg.tracking, Tracking::Dual);
    assert!(cfg.env.ends_with("env.toml") && cfg.env.exists());
    assert!(cfg.sac.eval_every < 250_000 && cfg.sac.eval_episodes <= 100);
    let err = TrainConfig::parse(Path::new("x.toml"), "rewrd = \"dense\"\n").unwrap_err();
    assert!(err.to_string().contains("rewrd"), "{err}");
    let err = TrainConfig::parse(Path::new("x.toml"), "[sac]\neval_every = 0\n").unwrap_err();
    assert!(err.to_string().contains("eval_every"), "{err}");
    assert_eq!("shaped".parse::<RewardKind>().unwrap(), RewardKind::Shaped);
    assert!("sparse".parse::<RewardKind>().is_err());
}

#[test]
fn expert_replay_holds_the_scripted_expert_and_is_thread_independent() {
    use mtnav::rl::SeqBatch;
    use mtnav::train::{ExpertConfig, expert_replay};
    use rand::SeedableRng;
    let dir = TestDir::new("expert");
    let cfg = tiny_config(&dir, 0, 150);
    let env = MtEnv::load(&cfg.env).unwrap();
    let xc = ExpertConfig {
        episodes: 3,
        batch_fraction: 0.5,
        action_noise: 0.3,
    };
    let (r1, s1) = expert_replay(&env, &xc, 1).unwrap();
    let (r2, s2) = expert_replay(&env, &xc, 2).unwrap();
    // 60-step timeout: no expert episode reaches a ~600 mm target, all are full length.
    assert_eq!((s1.episodes, s1.successes, s1.transitions), (3, 0, 180));
    assert_eq!(r1.len(), 180);
    // The expert pushes up the aorta at full speed: well past a third of the path in 8 s
    // (random actions stay near the insertion).
    assert!(s1.path_ratio_pct > 30.0, "path ratio {}", s1.path_ratio_pct);
    assert_eq!(s1.path_ratio_pct, s2.path_ratio_pct);
    let sample = |r: &mtnav::rl::EpisodeReplay| {
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let mut b = SeqBatch::new();
        r.sample(16, 4, 2, &mut rng, &mut b);
        (b.obs, b.act, b.rew)
    };
    assert_eq!(sample(&r1), sample(&r2), "same replay on 1 and 2 threads");
}

#[test]
fn run_with_expert_replay_and_behaviour_cloning_completes() {
    let dir = TestDir::new("expert-run");
    let mut cfg = tiny_config(&dir, 0, 150);
    cfg.expert.episodes = 2;
    cfg.sac.bc_weight = 0.4;
    let mut seen = None;
    train_run(&cfg, &dir.join("run"), false, &mut |e| {
        if let Event::Expert(x) = e {
            seen = Some(x.transitions);
        }
    })
    .unwrap();
    assert_eq!(seen, Some(120));
    let json = std::fs::read_to_string(dir.join("run/expert.json")).unwrap();
    assert!(json.contains("\"transitions\": 120"), "{json}");
    let resolved = std::fs::read_to_string(dir.join("run/config.toml")).unwrap();
    assert!(resolved.contains("[expert]") && resolved.contains("bc_weight = 0.4"));
}

#[test]
fn appending_to_a_csv_of_another_column_layout_is_a_clear_error() {
    let dir = TestDir::new("header");
    std::fs::write(dir.join("train.csv"), "step,episode,old_layout\n1,1,0\n").unwrap();
    let err = match rundir::Logs::open(&dir) {
        Ok(_) => panic!("opened a train.csv of another layout"),
        Err(e) => e.to_string(),
    };
    assert!(
        err.contains("train.csv") && err.contains("start a new run directory"),
        "{err}"
    );
}

/// A fractional update-to-data ratio (stEVE's 1/20) does the expected number of updates:
/// ⌊0.05 × (steps since the learner started)⌋, the learner starting once the replay holds the
/// heat-up steps.
#[test]
fn fractional_update_to_data_gives_the_expected_update_count() {
    let dir = TestDir::new("utd");
    let mut cfg = tiny_config(&dir, 0, 600);
    cfg.sac.update_to_data = 0.05;
    let rep = train_run(&cfg, &dir.join("run"), false, &mut |_| {}).unwrap();
    let heat = cfg.sac.heatup_steps;
    // The learner starts at the end of the episode that crosses the heat-up (≤ 60 steps later).
    let most = (0.05 * (rep.steps - heat) as f64).floor() as u64;
    let least = (0.05 * (rep.steps.saturating_sub(heat + 60)) as f64).floor() as u64;
    assert!(
        rep.updates >= least && rep.updates <= most && rep.updates > 0,
        "{} updates after {} steps (expected {least}..={most})",
        rep.updates,
        rep.steps
    );
}
