//! `mtnav pipeline`: the main job on the shipped defaults, in resumable stages — `irl fit`
//! on `demos/`, training of the four configurations per seed, re-evaluation of each best
//! policy on the held-out targets, and the report.
//!
//! Everything goes to one directory (default `runs/pipeline`, `--quick`:
//! `runs/pipeline-quick`):
//!
//! ```text
//! DIR/env.toml             --quick only: the environment with 200-step episodes
//! DIR/models/              irl-lica.*, irl-rica.* (`irl fit`)
//! DIR/train.toml           the training config every run starts from (absolute paths)
//! DIR/runs/pipeline.json   quick or not, seeds, configurations
//! DIR/runs/REWARD-TRACKING-seedS/   run directories (`mtnav train`) + best_heldout.csv
//! DIR/report/              report.md and figures (`mtnav report`)
//! ```
//!
//! Re-running skips finished stages: IRL models that load, runs whose checkpoint has
//! reached the step count (an unfinished one resumes from its last checkpoint), re-evaluations
//! of the same best step. A killed pipeline loses at most the stage unit it was in (the IRL
//! fit, the steps since a run's last checkpoint, one re-evaluation).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use mtnav::env::{EnvConfig, MtEnv, ObsLayout, TargetRef, Tracking};
use mtnav::irl;
use mtnav::report::{self, ReportOptions};
use mtnav::rl::PolicyModel;
use mtnav::train::rundir::{self, BestEval};
use mtnav::train::{RewardKind, TrainConfig, evaluate_heldout};

/// The configurations of the paper's Tables 1 and 2.
pub const CONFIGS: [(RewardKind, Tracking); 4] = [
    (RewardKind::Dense, Tracking::Single),
    (RewardKind::Dense, Tracking::Dual),
    (RewardKind::Irl, Tracking::Dual),
    (RewardKind::Shaped, Tracking::Dual),
];

/// Options of `mtnav pipeline`.
pub struct PipelineArgs<'a> {
    pub quick: bool,
    pub out: Option<&'a Path>,
    pub seeds: &'a [u64],
    pub steps: Option<u64>,
    pub config: &'a Path,
    pub env: &'a Path,
    pub demos: &'a Path,
    pub eval_episodes: Option<usize>,
}

/// `--quick`: episodes time out after this many steps (the shipped 400; the scripted expert
/// needs 142–187).
const QUICK_MAX_STEPS: usize = 200;

/// `--quick`: tiny step counts and small networks (a first look, not results).
fn quick_config(cfg: &mut TrainConfig) {
    let s = &mut cfg.sac;
    s.total_steps = 3_000;
    s.heatup_steps = 1_000;
    s.eval_every = 1_500;
    s.eval_episodes = 20;
    s.buffer_size = 50_000;
    s.embedder_size = 16;
    s.hidden = vec![32, 32];
    s.batch_size = 16;
    s.seq_len = 4;
    s.burn_in = 4;
    cfg.checkpoint_every = 1_500;
    // A few expert episodes (one is ~1 s of simulation), not the full replay.
    cfg.expert.episodes = cfg.expert.episodes.min(10);
}

fn abs(p: &Path) -> anyhow::Result<PathBuf> {
    std::fs::canonicalize(p).with_context(|| format!("{}: cannot resolve the path", p.display()))
}

pub fn run(a: &PipelineArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let dir = a.out.map(Path::to_path_buf).unwrap_or_else(|| {
        PathBuf::from(if a.quick {
            "runs/pipeline-quick"
        } else {
            "runs/pipeline"
        })
    });
    let runs_dir = dir.join("runs");
    std::fs::create_dir_all(&runs_dir)
        .with_context(|| format!("{}: cannot create", runs_dir.display()))?;
    if a.seeds.is_empty() {
        anyhow::bail!("--seeds: give at least one seed");
    }
    println!(
        "pipeline{} -> {} (seeds {:?})",
        if a.quick {
            " --quick (a first look, not results)"
        } else {
            ""
        },
        dir.display(),
        a.seeds
    );

    // The environment of every stage (`--quick`: DIR/env.toml with shorter episodes).
    let env_path = if a.quick {
        let mut e = EnvConfig::load(a.env)?;
        for p in [
            &mut e.anatomy,
            &mut e.guidewire,
            &mut e.catheter,
            &mut e.sim,
        ] {
            *p = abs(p)?;
        }
        e.max_steps = QUICK_MAX_STEPS;
        let p = dir.join("env.toml");
        let text = format!(
            "# Written by `mtnav pipeline --quick` from {} (max_steps {QUICK_MAX_STEPS}).\n{}",
            a.env.display(),
            toml::to_string(&e)?
        );
        mtnav::atomic::write(&p, text.as_bytes())
            .with_context(|| format!("{}: cannot write", p.display()))?;
        p
    } else {
        a.env.to_path_buf()
    };
    let env = env_path.as_path();

    // 1. The IRL reward (`irl fit` on the demonstrations), once.
    let models = dir.join("models");
    if irl::IrlReward::load(&models).is_ok() {
        println!("[irl fit] done before: {}", models.display());
    } else {
        println!("[irl fit] {} -> {}", a.demos.display(), models.display());
        super::irl::fit(&super::irl::FitArgs {
            dir: a.demos,
            out: &models,
            iterations: if a.quick {
                300
            } else {
                irl::DEFAULT_ITERATIONS
            },
            seed: 0,
            folds: if a.quick { 2 } else { 5 },
            entropy_weight: 0.0,
        })?;
    }
    // The IRL and shaped runs track both devices: fail now, not after hours of training.
    {
        let mut env_cfg = EnvConfig::load(env)?;
        env_cfg.tracking = Tracking::Dual;
        let env = MtEnv::from_config(env_cfg)?;
        irl::IrlReward::load_for_env(&models, &env).with_context(|| {
            format!(
                "the IRL models in {} do not fit the dual-tracking environment",
                models.display()
            )
        })?;
    }

    // 3. The training config of every run.
    let mut cfg = TrainConfig::load(a.config)?;
    cfg.env = abs(env)?;
    cfg.irl_models = abs(&models)?;
    if a.quick {
        quick_config(&mut cfg);
    }
    if let Some(s) = a.steps {
        cfg.sac.total_steps = s;
    }
    cfg.validate(a.config)?;
    let train_toml = dir.join("train.toml");
    let text = format!(
        "# Written by `mtnav pipeline{}` from {} (resolved).\n{}",
        if a.quick { " --quick" } else { "" },
        a.config.display(),
        cfg.to_toml()
    );
    mtnav::atomic::write(&train_toml, text.as_bytes())
        .with_context(|| format!("{}: cannot write", train_toml.display()))?;
    let meta = serde_json::json!({
        "quick": a.quick,
        "seeds": a.seeds,
        "configurations": CONFIGS.iter().map(|(r, t)| format!("{r}-{t}")).collect::<Vec<_>>(),
        "total_steps": cfg.sac.total_steps,
    });
    let meta_path = runs_dir.join(report::PIPELINE_JSON);
    mtnav::atomic::write(&meta_path, serde_json::to_string_pretty(&meta)?.as_bytes())
        .with_context(|| format!("{}: cannot write", meta_path.display()))?;

    // 4. Training.
    let total = cfg.sac.total_steps;
    let mut run_dirs = Vec::new();
    for &seed in a.seeds {
        for (reward, tracking) in CONFIGS {
            let run_dir = runs_dir.join(format!("{reward}-{tracking}-seed{seed}"));
            run_dirs.push(run_dir.clone());
            let ckpt = rundir::read_checkpoint(&run_dir).ok();
            let done = ckpt.as_ref().is_some_and(|c| c.step >= total)
                && run_dir.join("final.safetensors").is_file();
            if done {
                println!("[train] done before: {}", run_dir.display());
                continue;
            }
            let resume = ckpt.is_some();
            if !resume && run_dir.exists() {
                // Killed before its first checkpoint: nothing to resume from.
                println!(
                    "[train] {} has no checkpoint yet: starting it again",
                    run_dir.display()
                );
                std::fs::remove_dir_all(&run_dir)
                    .with_context(|| format!("{}: cannot remove", run_dir.display()))?;
            }
            println!(
                "[train] {reward} reward, {tracking} tracking, seed {seed}{}",
                if resume { " (resuming)" } else { "" }
            );
            super::train::train(&super::train::TrainArgs {
                config: &train_toml,
                reward: (!resume).then_some(reward),
                tracking: (!resume).then_some(tracking),
                steps: Some(total),
                seed: (!resume).then_some(seed),
                workers: None,
                run_dir: Some(&run_dir),
                paper_sac: false,
                resume,
            })?;
        }
    }

    // 5. The best policy of every run over the held-out targets.
    let episodes = a.eval_episodes.unwrap_or(if a.quick { 20 } else { 100 });
    for run_dir in &run_dirs {
        reevaluate(run_dir, env, episodes)?;
    }

    // 6. The report.
    let out = report::write(&ReportOptions {
        runs_dir: runs_dir.clone(),
        out_dir: dir.join("report"),
        env_config: env.to_path_buf(),
        format: "png".into(),
        target: "lica:test:0".parse::<TargetRef>()?,
        quick: a.quick,
    })?;
    super::report::print_outcome(&out);
    println!(
        "pipeline finished in {:.1} min; the report is {}",
        t0.elapsed().as_secs_f64() / 60.0,
        out.report.display()
    );
    Ok(())
}

/// Re-evaluates `run_dir/best.safetensors` over `episodes` held-out episodes into
/// `best_heldout.csv`, unless that file already holds the same best step.
fn reevaluate(run_dir: &Path, env: &Path, episodes: usize) -> anyhow::Result<()> {
    let best_path = run_dir.join("best_eval.json");
    let Ok(text) = std::fs::read_to_string(&best_path) else {
        println!(
            "[evaluate] {}: no best policy yet, skipped",
            run_dir.display()
        );
        return Ok(());
    };
    let best: BestEval = serde_json::from_str(&text)
        .with_context(|| format!("{}: malformed", best_path.display()))?;
    let out = run_dir.join(report::runs::REEVAL_CSV);
    if report::runs::read_episodes(&out, best.step).is_ok_and(|e| e.len() == episodes) {
        println!("[evaluate] done before: {}", out.display());
        return Ok(());
    }
    let policy_path = run_dir.join("best.safetensors");
    let policy = PolicyModel::load(&policy_path)
        .with_context(|| format!("loading the policy {}", policy_path.display()))?;
    let mut cfg = EnvConfig::load(env)?;
    cfg.tracking = [Tracking::Single, Tracking::Dual]
        .into_iter()
        .find(|t| ObsLayout::new(*t, cfg.tracking_points).dim() == policy.arch.obs_dim)
        .with_context(|| {
            format!(
                "{}: observation width fits no tracking mode",
                policy_path.display()
            )
        })?;
    let env = MtEnv::from_config(cfg)?;
    let t0 = Instant::now();
    let s = evaluate_heldout(&policy, &env, episodes, 0, false)?;
    report::reeval::write(run_dir, best.step, &s)?;
    println!(
        "[evaluate] {} (best @ {} steps) over {episodes} episodes: success rate {:.1} %, procedure time {}, path ratio {:.1} % ({:.0} s)",
        run_dir.display(),
        best.step,
        s.success_rate_pct,
        s.procedure_time_s
            .map_or("-".into(), |p| format!("{p:.1} s")),
        s.path_ratio_pct,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
