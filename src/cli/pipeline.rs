//! `mtnav pipeline`: the main job on the shipped defaults, in resumable stages — `irl fit`
//! on `demos/`, training of the four configurations per seed (the grid of
//! `mtnav::pipeline`, scheduled by the local or the Slurm executor), re-evaluation of each
//! best policy on the held-out targets, and the report.
//!
//! Everything goes to one directory (default `runs/pipeline`, `--quick`:
//! `runs/pipeline-quick`):
//!
//! ```text
//! DIR/env.toml             --quick only: the environment with 200-step episodes
//! DIR/models/              irl-lica.*, irl-rica.* (`irl fit`)
//! DIR/train.toml           the training config every run starts from (absolute paths)
//! DIR/runs/pipeline.json   the plan: quick or not, seeds, the grid of runs
//! DIR/runs/REWARD-TRACKING-seedS/   run directories (`mtnav train`) + best_heldout.csv
//! DIR/logs/train-I.log     task I's output (either executor); report.log (Slurm)
//! DIR/slurm/               train.sbatch, report.sbatch, jobs.json (Slurm)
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
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use mtnav::env::{EnvConfig, MtEnv, ObsLayout, TargetRef, Tracking};
use mtnav::irl;
use mtnav::pipeline::local::{self, LocalEvent};
use mtnav::pipeline::slurm::{self, SlurmConfig};
use mtnav::pipeline::{self as grid, Plan, RunState, TaskStart};
use mtnav::report::{self, ReportOptions};
use mtnav::rl::PolicyModel;
use mtnav::train::rundir::BestEval;
use mtnav::train::{TrainConfig, evaluate_heldout};

/// Where the grid's runs are executed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Executor {
    /// Child processes on this machine, `--jobs` at once.
    Local,
    /// An sbatch job array and a dependent report job (needs sbatch on PATH).
    Slurm,
}

/// Options of `mtnav pipeline`.
pub struct PipelineArgs<'a> {
    pub quick: bool,
    pub out: Option<&'a Path>,
    pub seeds: &'a [u64],
    pub steps: Option<u64>,
    pub config: &'a Path,
    /// Every run with the paper's SAC protocol ([`TrainConfig::use_paper_sac`]).
    pub paper_sac: bool,
    pub env: &'a Path,
    pub demos: &'a Path,
    pub eval_episodes: Option<usize>,
    pub executor: Executor,
    /// Local: runs at once (default: the cores / threads per run).
    pub jobs: Option<usize>,
    /// Rollout worker threads per run (overrides the training config's `workers`).
    pub workers: Option<usize>,
    /// Slurm options file and the flags that override it.
    pub slurm_config: &'a Path,
    pub slurm: SlurmConfig,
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
    // Half the held-out targets: an untrained agent's 200-step episode costs ~10 s of
    // simulation (its pushing jams the devices), and .ci/run's Slurm test runs 16 evaluations.
    s.eval_episodes = 10;
    s.buffer_size = 50_000;
    s.embedder_size = 16;
    s.hidden = vec![32, 32];
    s.batch_size = 16;
    s.seq_len = 4;
    s.burn_in = 4;
    cfg.checkpoint_every = 1_500;
    // A few expert episodes (one is ~1 s of simulation), not the full replay.
    cfg.expert.episodes = cfg.expert.episodes.min(10);
    // One validation target per branch: the selection still runs.
    cfg.validation_targets = cfg.validation_targets.min(2);
}

fn abs(p: &Path) -> anyhow::Result<PathBuf> {
    std::fs::canonicalize(p).with_context(|| format!("{}: cannot resolve the path", p.display()))
}

/// The pipeline directory: `--out`, else `runs/pipeline` (`--quick`: `runs/pipeline-quick`).
pub fn out_dir(quick: bool, out: Option<&Path>) -> PathBuf {
    out.map(Path::to_path_buf).unwrap_or_else(|| {
        PathBuf::from(if quick {
            "runs/pipeline-quick"
        } else {
            "runs/pipeline"
        })
    })
}

/// The Slurm options: `--slurm-config` (if the file exists or was named) under the flags.
fn slurm_options(a: &PipelineArgs) -> anyhow::Result<SlurmConfig> {
    let mut c = if a.slurm_config.is_file() || a.slurm_config != Path::new(DEFAULT_SLURM_CONFIG) {
        SlurmConfig::load(a.slurm_config)?
    } else {
        SlurmConfig::default()
    };
    let f = &a.slurm;
    if f.partition.is_some() {
        c.partition = f.partition.clone();
    }
    if f.time_limit.is_some() {
        c.time_limit = f.time_limit.clone();
    }
    if f.cpus_per_task.is_some() {
        c.cpus_per_task = f.cpus_per_task;
    }
    c.sbatch_options.extend(f.sbatch_options.iter().cloned());
    c.validate("the --partition/--time-limit/--cpus-per-task/--sbatch-option flags")?;
    Ok(c)
}

/// The shipped Slurm options file (`--slurm-config`'s default).
pub const DEFAULT_SLURM_CONFIG: &str = "configs/slurm.toml";

pub fn run(a: &PipelineArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    // Every flag and config is checked before any work (the IRL fit, training).
    if a.seeds.is_empty() {
        anyhow::bail!("--seeds: give at least one seed");
    }
    if a.eval_episodes == Some(0) {
        anyhow::bail!("--eval-episodes: must be >= 1");
    }
    if a.jobs == Some(0) {
        anyhow::bail!("--jobs: must be >= 1");
    }
    let mut env_cfg = EnvConfig::load(a.env)?;
    {
        let mut dual = env_cfg.clone();
        dual.tracking = Tracking::Dual;
        MtEnv::from_config(dual)?;
    }
    let mut cfg = TrainConfig::load(a.config)?;
    if a.quick {
        quick_config(&mut cfg);
    }
    if a.paper_sac {
        cfg.use_paper_sac();
    }
    if let Some(s) = a.steps {
        cfg.sac.total_steps = s;
    }
    if let Some(w) = a.workers {
        cfg.workers = w;
    }
    cfg.validate(a.config)
        .context("(with the pipeline's --quick/--paper-sac/--steps/--workers applied)")?;
    let slurm_cfg = match a.executor {
        Executor::Slurm => Some(slurm_options(a)?),
        Executor::Local => None,
    };
    let dir = out_dir(a.quick, a.out);
    let models = dir.join("models");
    if irl::IrlReward::load(&models).is_err() && !a.demos.is_dir() {
        anyhow::bail!(
            "{}: no such directory of demonstrations (needed for the IRL fit into {})",
            a.demos.display(),
            models.display()
        );
    }

    let runs_dir = dir.join("runs");
    std::fs::create_dir_all(&runs_dir)
        .with_context(|| format!("{}: cannot create", runs_dir.display()))?;
    let dir = abs(&dir)?;
    let models = dir.join("models");
    outln!(
        "pipeline{} -> {} (seeds {:?}, {} executor)",
        if a.quick {
            " --quick (a first look, not results)"
        } else {
            ""
        },
        dir.display(),
        a.seeds,
        match a.executor {
            Executor::Local => "local",
            Executor::Slurm => "slurm",
        }
    )?;

    // The environment of every stage (`--quick`: DIR/env.toml with shorter episodes).
    let env_path = if a.quick {
        for p in [
            &mut env_cfg.anatomy,
            &mut env_cfg.guidewire,
            &mut env_cfg.catheter,
            &mut env_cfg.sim,
        ] {
            *p = abs(p)?;
        }
        env_cfg.max_steps = QUICK_MAX_STEPS;
        let p = dir.join("env.toml");
        let text = format!(
            "# Written by `mtnav pipeline --quick` from {} (max_steps {QUICK_MAX_STEPS}).\n{}",
            a.env.display(),
            toml::to_string(&env_cfg)?
        );
        mtnav::atomic::write(&p, text.as_bytes())
            .with_context(|| format!("{}: cannot write", p.display()))?;
        p
    } else {
        abs(a.env)?
    };

    // The training config of every run, and the plan.
    cfg.env = env_path.clone();
    cfg.irl_models = models.clone();
    let train_toml = dir.join("train.toml");
    let text = format!(
        "# Written by `mtnav pipeline{}` from {} (resolved).\n{}",
        if a.quick { " --quick" } else { "" },
        a.config.display(),
        cfg.to_toml()
    );
    mtnav::atomic::write(&train_toml, text.as_bytes())
        .with_context(|| format!("{}: cannot write", train_toml.display()))?;
    let plan = Plan::new(
        a.quick,
        a.seeds,
        cfg.sac.total_steps,
        env_path.clone(),
        train_toml.clone(),
        a.eval_episodes.unwrap_or(if a.quick { 20 } else { 100 }),
    );
    plan.save(&dir)?;
    let exe = std::env::current_exe().context("cannot locate the mtnav binary")?;

    // Slurm: the scripts, checked by sbatch --test-only before the IRL fit.
    let cpus = slurm_cfg
        .as_ref()
        .and_then(|c| c.cpus_per_task)
        .unwrap_or(cfg.workers + 1);
    let scripts = match &slurm_cfg {
        Some(sc) => {
            if dir.to_string_lossy().contains(char::is_whitespace) {
                anyhow::bail!(
                    "{}: a pipeline directory for Slurm must not contain spaces (#SBATCH --output)",
                    dir.display()
                );
            }
            if let Some(s) = slurm::Submission::load(&dir)? {
                let mut notes = Vec::new();
                let q = slurm::job_states(&[&s.train_job, &s.report_job], &mut notes);
                if q.values()
                    .any(|j| matches!(j.run_state(), RunState::Queued(_) | RunState::Running))
                {
                    anyhow::bail!(
                        "{}: jobs {} / {} of this pipeline are still queued or running (see \
                         `mtnav pipeline --status {}`; scancel them to submit again)",
                        dir.display(),
                        s.train_job,
                        s.report_job,
                        dir.display()
                    );
                }
            }
            let (train, report) = slurm::write_scripts(&dir, &plan, &exe, sc, cpus)?;
            slurm::test_only(&train)
                .with_context(|| format!("{}: refused by Slurm", train.display()))?;
            Some((train, report))
        }
        None => None,
    };

    // 1. The IRL reward (`irl fit` on the demonstrations), once.
    if irl::IrlReward::load(&models).is_ok() {
        outln!("[irl fit] done before: {}", models.display())?;
    } else {
        outln!("[irl fit] {} -> {}", a.demos.display(), models.display())?;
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
        let mut env_cfg = EnvConfig::load(&env_path)?;
        env_cfg.tracking = Tracking::Dual;
        let env = MtEnv::from_config(env_cfg)?;
        irl::IrlReward::load_for_env(&models, &env).with_context(|| {
            format!(
                "the IRL models in {} do not fit the dual-tracking environment",
                models.display()
            )
        })?;
    }

    // 2. Training: the executor schedules the grid's tasks.
    if let Some((train, report)) = scripts {
        let s = slurm::submit(&dir, &train, &report)?;
        outln!(
            "[slurm] submitted {} training task(s) as job array {} ({} CPU(s) per task) and the \
             report as job {} (afterany:{}); scripts in {}",
            plan.runs.len(),
            s.train_job,
            cpus,
            s.report_job,
            s.train_job,
            slurm::script_dir(&dir).display()
        )?;
        outln!(
            "follow with `mtnav pipeline --status {}`; the report will be {}",
            dir.display(),
            dir.join("report").join("report.md").display()
        )?;
        return Ok(());
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| local::default_jobs(cfg.workers + 1));
    outln!(
        "[train] {} run(s), {} at once ({} thread(s) each); logs in {}",
        plan.runs.len(),
        jobs,
        cfg.workers + 1,
        dir.join("logs").display()
    )?;
    let failed = run_local(&dir, &plan, &exe, jobs)?;

    // 3. Re-evaluation and the report.
    finish(&dir)?;
    outln!(
        "pipeline finished in {:.1} min",
        t0.elapsed().as_secs_f64() / 60.0
    )?;
    if !failed.is_empty() {
        anyhow::bail!(
            "{} of {} run(s) failed: {} (see their logs; running the pipeline again resumes them)",
            failed.len(),
            plan.runs.len(),
            failed
                .iter()
                .map(|&i| format!(
                    "{} ({})",
                    plan.runs[i].name,
                    Plan::task_log(&dir, i).display()
                ))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}

/// The local executor with one progress bar per running run (lines on a non-terminal).
fn run_local(dir: &Path, plan: &Plan, exe: &Path, jobs: usize) -> anyhow::Result<Vec<usize>> {
    let mp = MultiProgress::new();
    let style =
        ProgressStyle::with_template("{prefix:<24} [{bar:30}] {pos}/{len} steps  {elapsed}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
    let mut bars: Vec<Option<ProgressBar>> = vec![None; plan.runs.len()];
    let mut quarter = vec![0u64; plan.runs.len()];
    let total = plan.total_steps;
    // Progress lines are best effort (each task's log holds its full output): an unwritable
    // stdout must not stop the runs.
    let say = |line: String| {
        if mp.is_hidden() {
            let _ = outln!("{line}");
        } else {
            let _ = mp.println(line);
        }
    };
    let failed = local::run(dir, plan, exe, jobs, &mut |e| match e {
        LocalEvent::Started { index } => {
            let b = mp.add(ProgressBar::new(total));
            b.set_style(style.clone());
            b.set_prefix(plan.runs[*index].name.clone());
            bars[*index] = Some(b);
            say(format!(
                "[train] {} started (task {index}, log {})",
                plan.runs[*index].name,
                Plan::task_log(dir, *index).display()
            ));
        }
        LocalEvent::Progress { index, step } => {
            if let Some(b) = &bars[*index] {
                b.set_position((*step).min(total));
                if let Some(best) = grid::best_eval(&plan.run_dir(dir, *index)) {
                    b.set_message(format!("best {:.0} %", best.success_rate_pct));
                }
            }
            // On a log file: one line per quarter of the run.
            let q = 4 * step / total.max(1);
            if mp.is_hidden() && q > quarter[*index] && q < 4 {
                quarter[*index] = q;
                say(format!(
                    "[train] {}: {step}/{total} steps",
                    plan.runs[*index].name
                ));
            }
        }
        LocalEvent::Finished {
            index,
            wall_s,
            error,
        } => {
            if let Some(b) = bars[*index].take() {
                b.finish_and_clear();
                mp.remove(&b);
            }
            let name = &plan.runs[*index].name;
            match error {
                None => say(format!(
                    "[train] {name} finished in {:.1} min{}",
                    wall_s / 60.0,
                    grid::best_eval(&plan.run_dir(dir, *index)).map_or(String::new(), |b| format!(
                        " (best {:.0} % success @ {} steps)",
                        b.success_rate_pct, b.step
                    ))
                )),
                Some(e) => say(format!(
                    "[train] {name} FAILED after {:.1} min: {e}",
                    wall_s / 60.0
                )),
            }
        }
    })?;
    Ok(failed)
}

/// `mtnav pipeline --task I`: trains run I of the plan in `dir` (fresh, resumed from its last
/// checkpoint, or nothing when finished). Both executors run exactly this.
pub fn task(dir: &Path, index: usize) -> anyhow::Result<()> {
    let plan = Plan::load(dir)?;
    let run = plan.runs.get(index).with_context(|| {
        format!(
            "--task {index}: the plan {} has tasks 0..{}",
            Plan::path(dir).display(),
            plan.runs.len().saturating_sub(1)
        )
    })?;
    let run_dir = plan.run_dir(dir, index);
    let _lock = grid::lock_task(dir, index)?;
    let start = grid::task_start(&run_dir, plan.total_steps)?;
    outln!(
        "[task {index}] {}: {}{}",
        run.name,
        match start {
            TaskStart::Done => "finished before, nothing to do",
            TaskStart::Fresh => "starting",
            TaskStart::Resume => "resuming from its last checkpoint",
        },
        slurm_task_id().map_or(String::new(), |j| format!(" (Slurm job {j})"))
    )?;
    if start == TaskStart::Done {
        return Ok(());
    }
    let fresh = start == TaskStart::Fresh;
    super::train::train(&super::train::TrainArgs {
        config: &plan.train_config,
        reward: fresh.then_some(run.reward),
        tracking: fresh.then_some(run.tracking),
        steps: Some(plan.total_steps),
        seed: fresh.then_some(run.seed),
        workers: None,
        run_dir: Some(&run_dir),
        paper_sac: false,
        resume: !fresh,
        anatomies: None,
        heldout: None,
    })
}

/// The Slurm id of this process's job (`ARRAY_TASK` for an array task), if under Slurm.
fn slurm_task_id() -> Option<String> {
    let var = |k: &str| std::env::var(k).ok();
    match (var("SLURM_ARRAY_JOB_ID"), var("SLURM_ARRAY_TASK_ID")) {
        (Some(a), Some(t)) => Some(format!("{a}_{t}")),
        _ => var("SLURM_JOB_ID"),
    }
}

/// `mtnav pipeline --finish`: re-evaluates every run's best policy and writes the report of
/// the pipeline in `dir` (whatever has finished: runs without an evaluation are skipped).
pub fn finish(dir: &Path) -> anyhow::Result<()> {
    let plan = Plan::load(dir)?;
    for i in 0..plan.runs.len() {
        reevaluate(&plan.run_dir(dir, i), &plan.env, plan.eval_episodes)?;
    }
    let out = report::write(&ReportOptions {
        runs_dir: dir.join("runs"),
        out_dir: dir.join("report"),
        env_config: plan.env.clone(),
        format: "png".into(),
        target: "lica:test:0".parse::<TargetRef>()?,
        quick: plan.quick,
    })?;
    super::report::write_outcome(&out)?;
    Ok(())
}

/// `mtnav pipeline --status DIR`: one line per run (state, steps, best evaluation, job), the
/// counts, and the report job.
pub fn status(dir: &Path) -> anyhow::Result<()> {
    let s = grid::status(dir)?;
    outln!(
        "pipeline {}: {} run(s) of {} exploration steps{}",
        dir.display(),
        s.runs.len(),
        s.plan.total_steps,
        if s.plan.quick { " (--quick)" } else { "" }
    )?;
    outln!(
        "{:<4} {:<24} {:<22} {:>17} {:>14}  job",
        "task",
        "run",
        "state",
        "steps",
        "best success"
    )?;
    for r in &s.runs {
        outln!(
            "{:<4} {:<24} {:<22} {:>17} {:>14}  {}",
            r.index,
            r.name,
            match &r.state {
                RunState::Failed(_) => "failed".to_string(),
                st => st.to_string(),
            },
            format!("{}/{}", r.progress.step(), s.plan.total_steps),
            r.best.as_ref().map_or("-".into(), |b| format!(
                "{:.0} % @ {}",
                b.success_rate_pct, b.step
            )),
            r.job.as_deref().unwrap_or("-")
        )?;
        if let RunState::Failed(why) = &r.state {
            outln!("     {why} (log: {})", r.log.display())?;
        }
    }
    let n = |f: fn(&RunState) -> bool| s.count(f);
    outln!(
        "queued {}, running {}, finished {}, failed {}, stopped {}, not started {}",
        n(|x| matches!(x, RunState::Queued(_))),
        n(|x| matches!(x, RunState::Running)),
        n(|x| matches!(x, RunState::Finished)),
        n(|x| matches!(x, RunState::Failed(_))),
        n(|x| matches!(x, RunState::Stopped)),
        n(|x| matches!(x, RunState::NotStarted)),
    )?;
    if let Some((sub, st)) = &s.slurm {
        outln!(
            "report job {}: {}",
            sub.report_job,
            st.as_deref().unwrap_or("not in the queue")
        )?;
    }
    match &s.report {
        Some(p) => outln!("report: {}", p.display())?,
        None => outln!("report: not written yet")?,
    }
    for note in &s.notes {
        outln!("note: {note}")?;
    }
    Ok(())
}

/// Re-evaluates `run_dir/best.safetensors` over `episodes` held-out episodes into
/// `best_heldout.csv`, unless that file already holds the same best step.
fn reevaluate(run_dir: &Path, env: &Path, episodes: usize) -> anyhow::Result<()> {
    let best_path = run_dir.join("best_eval.json");
    let Ok(text) = std::fs::read_to_string(&best_path) else {
        outln!(
            "[evaluate] {}: no best policy yet, skipped",
            run_dir.display()
        )?;
        return Ok(());
    };
    let best: BestEval = serde_json::from_str(&text)
        .with_context(|| format!("{}: malformed", best_path.display()))?;
    let out = run_dir.join(report::runs::REEVAL_CSV);
    if report::runs::read_episodes(&out, best.step).is_ok_and(|e| e.len() == episodes) {
        outln!("[evaluate] done before: {}", out.display())?;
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
    // A run over anatomy sets is re-evaluated on its held-out set (RUN/anatomies/).
    let cfg_path = run_dir.join(mtnav::train::rundir::CONFIG_TOML);
    let sets = TrainConfig::load(&cfg_path)?.anatomies;
    let s = if sets.is_some() {
        let eval_envs = mtnav::train::anatomies::eval_envs(
            sets.as_ref(),
            env,
            &run_dir.join("anatomies"),
            &cfg_path,
        )?;
        mtnav::train::evaluate_set(&policy, &eval_envs, episodes, 0, false)?
    } else {
        evaluate_heldout(&policy, &env, episodes, 0, false)?
    };
    report::reeval::write(run_dir, best.step, &s)?;
    outln!(
        "[evaluate] {} (best @ {} steps) over {episodes} episodes: success rate {:.1} %, procedure time {}, path ratio {:.1} % ({:.0} s)",
        run_dir.display(),
        best.step,
        s.success_rate_pct,
        s.procedure_time_s
            .map_or("-".into(), |p| format!("{p:.1} s")),
        s.path_ratio_pct,
        t0.elapsed().as_secs_f64()
    )?;
    Ok(())
}
