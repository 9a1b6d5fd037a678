//! Reading run directories (`mtnav train` output, see `crate::train::rundir`): the
//! configuration from the resolved `config.toml` (reward, tracking, seed), the evaluation
//! curve from `eval.csv`, the best evaluation (highest success rate, ties: lower procedure
//! time, the earlier one on a full tie — the trainer's rule) and its per-target outcomes from
//! `eval_targets.csv`, and tip trajectories from `trajectories/eval-STEP.csv`. Beside the
//! paper's best evaluation, the evaluation selected on validation (the training targets'
//! validation columns of `eval.csv`, same rule on the validation metrics), whose held-out
//! metrics are the honest figure.

use std::path::{Path, PathBuf};

use super::ReportError;
use super::csv::Csv;
use super::error::io;
use crate::env::Tracking;
use crate::train::rundir::{self, CheckpointState};
use crate::train::{RewardKind, TrainConfig, TrainError};

/// The pipeline's re-evaluation of the best policy (`eval_targets.csv` columns).
pub const REEVAL_CSV: &str = "best_heldout.csv";

/// One evaluation (a row of `eval.csv`).
#[derive(Clone, Debug, PartialEq)]
pub struct EvalPoint {
    /// Exploration steps at the evaluation.
    pub step: u64,
    pub episodes: usize,
    /// Success rate (%).
    pub success_rate_pct: f64,
    /// Mean procedure time of the successful episodes (s).
    pub procedure_time_s: Option<f64>,
    /// Mean path ratio over all episodes (%).
    pub path_ratio_pct: f64,
    /// Validation success rate (%) and procedure time (s) on the training targets (`None` for
    /// runs without validation).
    pub val_success_rate_pct: Option<f64>,
    pub val_procedure_time_s: Option<f64>,
    /// Mean validation return (the third tie-break of the validation selection).
    pub val_mean_return: Option<f64>,
}

/// One evaluation episode (a row of `eval_targets.csv`).
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// `region:test:index`.
    pub target: String,
    /// The anatomy's id (`None` in files of runs before anatomy sets, which had one anatomy).
    pub anatomy: Option<String>,
    pub success: bool,
    /// Steps / control rate (s).
    pub procedure_time_s: f64,
    /// 1 − remaining / initial path length (%).
    pub path_ratio_pct: f64,
    /// Mean and largest tip force, largest whole-wall force (N); `None` in files written
    /// before these columns existed.
    pub forces: Option<EpisodeForces>,
}

/// An episode's wall forces (`eval_targets.csv`, see `crate::env::Info`), N.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeForces {
    pub tip_mean_n: f64,
    pub tip_max_n: f64,
    pub wall_max_n: f64,
}

/// A run with at least one evaluation.
#[derive(Clone, Debug)]
pub struct Run {
    pub dir: PathBuf,
    pub name: String,
    pub reward: RewardKind,
    pub tracking: Tracking,
    pub seed: u64,
    /// Whether the run learned from the scripted expert (its replay is sampled; not in the
    /// paper), with `[expert] episodes` and the behaviour-cloning weight `sac.bc_weight`.
    pub expert_active: bool,
    pub expert_episodes: usize,
    pub bc_weight: f32,
    /// `sac.total_steps` of the config.
    pub total_steps: u64,
    /// The run's `[anatomies]` (training / held-out sets), if any.
    pub anatomy_sets: Option<crate::train::AnatomiesConfig>,
    /// Exploration steps of the last checkpoint (without a readable checkpoint.json: of
    /// train.csv's last row; `None` without either).
    pub trained_steps: Option<u64>,
    /// Training wall time at the last checkpoint (s; the same fallback).
    pub wall_s: Option<f64>,
    pub evals: Vec<EvalPoint>,
    /// Index of the best evaluation in `evals` (the paper's selection, on the held-out targets).
    pub best: usize,
    /// Index of the evaluation selected on validation (`None` without validation columns).
    pub selected: Option<usize>,
    /// The episodes of the best evaluation.
    pub best_episodes: Vec<Episode>,
    /// The best policy re-evaluated by `mtnav pipeline` (`best_heldout.csv`), if present and
    /// of the same best step.
    pub reeval: Option<Vec<Episode>>,
}

impl Run {
    pub fn best_eval(&self) -> &EvalPoint {
        &self.evals[self.best]
    }

    /// The evaluation selected on validation (training targets), if the run has one.
    pub fn selected_eval(&self) -> Option<&EvalPoint> {
        self.selected.map(|i| &self.evals[i])
    }

    /// The anatomies of the best evaluation's episodes, in first-appearance order (empty for
    /// a run of an older mtnav, whose files name none).
    pub fn anatomies(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for e in &self.best_episodes {
            if let Some(a) = e.anatomy.as_deref().filter(|a| !out.contains(a)) {
                out.push(a);
            }
        }
        out
    }
}

impl Episode {
    /// What paired t-tests pair on: the target, or `anatomy/target` when `multi` (the run was
    /// evaluated over several anatomies, whose `lica:test:0` are different places).
    pub fn pair_key(&self, multi: bool) -> String {
        match (&self.anatomy, multi) {
            (Some(a), true) => format!("{a}/{}", self.target),
            _ => self.target.clone(),
        }
    }
}

/// A directory that could not be used, and why (one line).
#[derive(Clone, Debug)]
pub struct Skipped {
    pub dir: PathBuf,
    pub reason: String,
}

/// The runs under `runs_dir` (its subdirectories holding a run; or `runs_dir` itself if it
/// is one), sorted by name, and the ones skipped with the reason. Errors only if `runs_dir`
/// cannot be listed.
pub fn scan(runs_dir: &Path) -> Result<(Vec<Run>, Vec<Skipped>), ReportError> {
    let mut dirs = Vec::new();
    if looks_like_run(runs_dir) {
        dirs.push(runs_dir.to_path_buf());
    } else {
        let rd = std::fs::read_dir(runs_dir).map_err(io(runs_dir, "cannot list"))?;
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() && looks_like_run(&p) {
                dirs.push(p);
            }
        }
        dirs.sort();
    }
    let mut runs = Vec::new();
    let mut skipped = Vec::new();
    for d in dirs {
        match load_run(&d) {
            Ok(r) => runs.push(r),
            Err(e) => skipped.push(Skipped {
                dir: d,
                reason: super::error::one_line(&e.to_string()),
            }),
        }
    }
    Ok((runs, skipped))
}

fn looks_like_run(dir: &Path) -> bool {
    [
        rundir::CONFIG_TOML,
        rundir::TRAIN_CSV,
        rundir::EVAL_CSV,
        rundir::CHECKPOINT_JSON,
    ]
    .iter()
    .any(|f| dir.join(f).is_file())
}

/// Loads one run directory; errors name the file that is missing or malformed.
pub fn load_run(dir: &Path) -> Result<Run, ReportError> {
    let cfg_path = dir.join(rundir::CONFIG_TOML);
    let text = std::fs::read_to_string(&cfg_path).map_err(io(&cfg_path, "cannot read"))?;
    let cfg = TrainConfig::parse(&cfg_path, &text).map_err(|e| ReportError::File {
        path: cfg_path.clone(),
        msg: match e {
            TrainError::Config { msg, .. } => super::error::one_line(&msg),
            other => super::error::one_line(&other.to_string()),
        },
    })?;
    let progress = read_progress(dir);
    let evals = read_evals(&dir.join(rundir::EVAL_CSV))?;
    let best = best_index(&evals);
    let selected = selected_index(&evals);
    let step = evals[best].step;
    let tpath = dir.join(rundir::EVAL_TARGETS_CSV);
    let best_episodes = read_episodes(&tpath, step)?;
    if best_episodes.is_empty() {
        return Err(ReportError::File {
            path: tpath,
            msg: format!("no episodes of the best evaluation (step {step})"),
        });
    }
    let rpath = dir.join(REEVAL_CSV);
    let reeval = if rpath.is_file() {
        Some(read_episodes(&rpath, step)?).filter(|e| !e.is_empty())
    } else {
        None
    };
    Ok(Run {
        dir: dir.to_path_buf(),
        name: dir
            .file_name()
            .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into()),
        reward: cfg.reward,
        tracking: cfg.tracking,
        seed: cfg.sac.seed,
        expert_active: cfg.expert.windows_of(cfg.sac.batch_size) > 0,
        expert_episodes: cfg.expert.episodes,
        bc_weight: cfg.sac.bc_weight,
        total_steps: cfg.sac.total_steps,
        anatomy_sets: cfg.anatomies.clone(),
        trained_steps: progress.map(|p| p.0),
        wall_s: progress.map(|p| p.1),
        evals,
        best,
        selected,
        best_episodes,
        reeval,
    })
}

/// Exploration steps and training wall time (s) of the last checkpoint, or, for a run
/// directory kept without its checkpoint.json (e.g. the small files of a finished run), of
/// the last row of train.csv.
fn read_progress(dir: &Path) -> Option<(u64, f64)> {
    let ckpt = std::fs::read_to_string(dir.join(rundir::CHECKPOINT_JSON))
        .ok()
        .and_then(|text| serde_json::from_str::<CheckpointState>(&text).ok());
    if let Some(c) = ckpt {
        return Some((c.step, c.wall_s));
    }
    let csv = Csv::read(&dir.join(rundir::TRAIN_CSV), &["step", "wall_s"]).ok()?;
    let last = csv.rows().last()?;
    Some((last.get("step").ok()?, last.f64("wall_s").ok()?))
}

/// `eval.csv` → evaluations; an error if there is none.
pub fn read_evals(path: &Path) -> Result<Vec<EvalPoint>, ReportError> {
    if !path.is_file() {
        return Err(ReportError::File {
            path: path.to_path_buf(),
            msg: "missing: no evaluation yet".into(),
        });
    }
    let csv = Csv::read(
        path,
        &[
            "step",
            "episodes",
            "success_rate_pct",
            "procedure_time_s",
            "path_ratio_pct",
        ],
    )?;
    let with_val = csv.has("val_success_rate_pct") && csv.has("val_procedure_time_s");
    let mut out = Vec::with_capacity(csv.len());
    for r in csv.rows() {
        let (val_success_rate_pct, val_procedure_time_s, val_mean_return) = if with_val {
            (
                r.opt_f64("val_success_rate_pct")?,
                r.opt_f64("val_procedure_time_s")?,
                r.opt_f64("val_mean_return")?,
            )
        } else {
            (None, None, None)
        };
        out.push(EvalPoint {
            step: r.get("step")?,
            episodes: r.get("episodes")?,
            success_rate_pct: r.f64("success_rate_pct")?,
            procedure_time_s: r.opt_f64("procedure_time_s")?,
            path_ratio_pct: r.f64("path_ratio_pct")?,
            val_success_rate_pct,
            val_procedure_time_s,
            val_mean_return,
        });
    }
    if out.is_empty() {
        return Err(ReportError::File {
            path: path.to_path_buf(),
            msg: "no evaluation yet".into(),
        });
    }
    Ok(out)
}

/// The best evaluation by the paper's (and the trainer's) rule.
pub fn best_index(evals: &[EvalPoint]) -> usize {
    best_by(evals, |e| {
        Some((e.success_rate_pct, e.procedure_time_s, 0.0))
    })
    .unwrap_or(0)
}

/// The evaluation selected on validation by the trainer's rule (highest validation success,
/// ties: lower validation procedure time, then higher validation mean return, then the
/// earlier one); `None` if no evaluation has validation metrics.
pub fn selected_index(evals: &[EvalPoint]) -> Option<usize> {
    best_by(evals, |e| {
        e.val_success_rate_pct.map(|s| {
            (
                s,
                e.val_procedure_time_s,
                e.val_mean_return.unwrap_or(f64::NEG_INFINITY),
            )
        })
    })
}

/// What an evaluation is ranked by: success rate (%), procedure time (s; none without a
/// success) and mean return.
type Rank = (f64, Option<f64>, f64);

/// The first evaluation with the highest (success rate, −procedure time, return) of `key`.
fn best_by(evals: &[EvalPoint], key: impl Fn(&EvalPoint) -> Option<Rank>) -> Option<usize> {
    let pt = |p: Option<f64>| p.unwrap_or(f64::INFINITY);
    let mut best: Option<(usize, Rank)> = None;
    for (i, e) in evals.iter().enumerate() {
        let Some(k) = key(e) else { continue };
        let better = match &best {
            None => true,
            Some((_, b)) if k.0 != b.0 => k.0 > b.0,
            Some((_, b)) if pt(k.1) != pt(b.1) => pt(k.1) < pt(b.1),
            Some((_, b)) => k.2 > b.2,
        };
        if better {
            best = Some((i, k));
        }
    }
    best.map(|(i, _)| i)
}

/// The episodes of the evaluation at `step` in an `eval_targets.csv`-format file.
pub fn read_episodes(path: &Path, step: u64) -> Result<Vec<Episode>, ReportError> {
    if !path.is_file() {
        return Err(ReportError::File {
            path: path.to_path_buf(),
            msg: "missing (per-target evaluation outcomes)".into(),
        });
    }
    let csv = Csv::read(
        path,
        &[
            "step",
            "target",
            "success",
            "procedure_time_s",
            "path_ratio_pct",
        ],
    )?;
    let with_anatomy = csv.has(rundir::ANATOMY_COLUMN);
    let mut out = Vec::new();
    let with_forces = csv.has("tip_force_mean_n");
    for r in csv.rows() {
        if r.get::<u64>("step")? != step {
            continue;
        }
        let forces = if with_forces {
            Some(EpisodeForces {
                tip_mean_n: r.f64("tip_force_mean_n")?,
                tip_max_n: r.f64("tip_force_max_n")?,
                wall_max_n: r.f64("wall_force_max_n")?,
            })
        } else {
            None
        };
        out.push(Episode {
            target: r.str("target")?.to_string(),
            anatomy: if with_anatomy {
                Some(r.str(rundir::ANATOMY_COLUMN)?.to_string())
            } else {
                None
            },
            success: r.flag("success")?,
            procedure_time_s: r.f64("procedure_time_s")?,
            path_ratio_pct: r.f64("path_ratio_pct")?,
            forces,
        });
    }
    Ok(out)
}

/// Tip paths of one episode in image coordinates (x', z') (mm).
#[derive(Clone, Debug, PartialEq)]
pub struct TipPaths {
    pub guidewire: Vec<[f64; 2]>,
    pub catheter: Vec<[f64; 2]>,
    pub success: bool,
}

/// The first episode to `target` in anatomy `anatomy` in the trajectories of the run's best
/// evaluation (`Ok(None)` if that evaluation has no such episode; files of runs before
/// anatomy sets name no anatomy and had one).
pub fn best_trajectory(
    run: &Run,
    target: &str,
    anatomy: &str,
) -> Result<Option<TipPaths>, ReportError> {
    let path = rundir::trajectory_path(&run.dir, run.best_eval().step);
    if !path.is_file() {
        return Err(ReportError::File {
            path,
            msg: "missing (tip trajectories of the best evaluation)".into(),
        });
    }
    let csv = Csv::read(
        &path,
        &[
            "episode", "target", "success", "gw_xp", "gw_zp", "cath_xp", "cath_zp",
        ],
    )?;
    let mut episode: Option<u64> = None;
    let mut tips = TipPaths {
        guidewire: Vec::new(),
        catheter: Vec::new(),
        success: false,
    };
    let with_anatomy = csv.has(rundir::ANATOMY_COLUMN);
    for r in csv.rows() {
        if r.str("target")? != target || (with_anatomy && r.str(rundir::ANATOMY_COLUMN)? != anatomy)
        {
            continue;
        }
        let e: u64 = r.get("episode")?;
        if *episode.get_or_insert(e) != e {
            continue;
        }
        tips.success = r.flag("success")?;
        tips.guidewire.push([r.f64("gw_xp")?, r.f64("gw_zp")?]);
        tips.catheter.push([r.f64("cath_xp")?, r.f64("cath_zp")?]);
    }
    Ok(episode.map(|_| tips))
}
