//! The run directory: resolved config, CSV logs, atomic checkpoints, policy weights and
//! evaluation trajectories.
//!
//! ```text
//! runs/NAME/
//!   config.toml            the resolved training config (absolute paths; --resume reads it)
//!   env.toml               the resolved environment config (tracking as trained)
//!   train.csv              one row per training episode
//!   eval.csv               one row per evaluation
//!   eval_targets.csv       one row per evaluation episode (per-target outcomes)
//!   checkpoint.json        the last checkpoint: counters, best evaluation, weights file
//!   checkpoints/ckpt-STEP.safetensors (+ .json)   all networks, log α, Adam's moments
//!   checkpoints/ckpt-STEP.replay.safetensors      the replay buffer
//!   best.safetensors (+ .json)    policy (embedder + head) of the best held-out evaluation
//!   best_eval.json         that evaluation's metrics (the paper's selection)
//!   selected.safetensors (+ .json)  policy of the best validation (training targets)
//!   selection.json         both selections: the paper's (best held-out evaluation) and the
//!                          one chosen on validation, with its held-out metrics
//!   final.safetensors (+ .json)   policy at the end of the run
//!   trajectories/eval-STEP.csv    tip trajectories of every evaluation episode
//!   evals/step-STEP.safetensors (+ .json)   the policy of every evaluation (~0.4 MB each)
//!   expert.json            what the scripted-expert replay holds (with `[expert]` on)
//!   anatomies/ID/          generated anatomies of `[anatomies]` (written once, reused on resume)
//! ```
//!
//! Every file but the CSVs (appended row by row, flushed before each checkpoint) is written
//! to a temporary name and renamed.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::TrainError;
use super::error::io;
use super::eval::EvalSummary;
use crate::anatomy::Anatomy;

pub const TRAIN_CSV: &str = "train.csv";
pub const EVAL_CSV: &str = "eval.csv";
pub const EVAL_TARGETS_CSV: &str = "eval_targets.csv";
pub const CHECKPOINT_JSON: &str = "checkpoint.json";
pub const CONFIG_TOML: &str = "config.toml";

pub const TRAIN_HEADER: &str = "step,episode,worker,target,return,length,success,path_ratio_pct,updates,q1_loss,q2_loss,policy_loss,alpha_loss,alpha,entropy,q_mean,bc_loss,anatomy,steps_per_s,wall_s";
pub const EVAL_HEADER: &str = "eval,step,wall_s,updates,episodes,success_rate_pct,procedure_time_s,path_ratio_pct,mean_return,eval_wall_s,best,val_episodes,val_success_rate_pct,val_procedure_time_s,val_mean_return,selected";

/// The columns `eval.csv` gained with the validation set (issue 16), at its end; files of
/// older runs lack them and get them, empty, on `--resume` ([`truncate_after`]).
pub const VALIDATION_COLUMNS: &str =
    "val_episodes,val_success_rate_pct,val_procedure_time_s,val_mean_return,selected";
pub const EVAL_TARGETS_HEADER: &str = "step,episode,target,success,steps,procedure_time_s,path_ratio_pct,return,max_contact_force_n,sim_error,unconverged_substeps,tip_force_mean_n,tip_force_max_n,wall_force_max_n,anatomy";
pub const TRAJECTORY_HEADER: &str = "episode,target,success,t_s,gw_x,gw_y,gw_z,cath_x,cath_y,cath_z,gw_xp,gw_zp,cath_xp,cath_zp,anatomy";

/// The column `train.csv` (before the timing columns) and `eval_targets.csv` (last) gained
/// with anatomy sets (issue 18); files of older runs lack it and get it on `--resume`
/// ([`truncate_after`]).
pub const ANATOMY_COLUMN: &str = "anatomy";

/// One `eval_targets.csv` row (no newline) for an evaluation episode at exploration `step`.
pub fn eval_target_row(step: u64, e: &super::eval::EvalEpisode) -> String {
    format!(
        "{step},{},{},{},{},{:.3},{:.2},{:.4},{:.4},{},{},{:.4},{:.4},{:.4},{}",
        e.index,
        e.target,
        u8::from(e.success),
        e.steps,
        e.procedure_time_s,
        100.0 * e.path_ratio,
        e.ret,
        e.max_contact_force_n,
        u8::from(e.sim_error),
        e.unconverged_substeps,
        e.tip_force_mean_n,
        e.tip_force_max_n,
        e.wall_force_max_n,
        e.anatomy
    )
}

/// The best evaluation so far (the paper compares models at their best evaluation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BestEval {
    pub step: u64,
    pub success_rate_pct: f64,
    pub procedure_time_s: Option<f64>,
    pub path_ratio_pct: f64,
    pub wall_s: f64,
}

/// The checkpoint with the best validation success (on training targets; ties: the lower
/// validation procedure time, then the higher validation mean return, then the earlier one), with its held-out metrics: the honest
/// counterpart of [`BestEval`], whose choice looks at the held-out targets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectedEval {
    pub step: u64,
    /// Validation episodes, success rate (%) and mean procedure time of the successful ones.
    pub val_episodes: usize,
    pub val_success_rate_pct: f64,
    pub val_procedure_time_s: Option<f64>,
    /// Mean validation return under the training reward.
    pub val_mean_return: f64,
    /// Held-out success rate (%), procedure time (s) and path ratio (%) of that checkpoint.
    pub success_rate_pct: f64,
    pub procedure_time_s: Option<f64>,
    pub path_ratio_pct: f64,
    pub wall_s: f64,
}

/// `selection.json`: the two ways of picking a run's model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// The paper's: the best held-out evaluation (`best.safetensors`).
    pub paper: Option<BestEval>,
    /// Chosen on the validation targets (`selected.safetensors`); `None` without validation.
    pub validation: Option<SelectedEval>,
}

pub const SELECTION_JSON: &str = "selection.json";

impl Selection {
    /// One line per selection, for the terminal.
    pub fn describe(&self) -> Vec<String> {
        let time = |p: Option<f64>| p.map_or("-".into(), |p| format!("{p:.1} s"));
        let mut out = Vec::new();
        if let Some(b) = &self.paper {
            out.push(format!(
                "paper's selection (best held-out evaluation) @ {} exploration steps: success rate {:.1} %, procedure time {}, path ratio {:.1} % (chosen on the targets it is reported on)",
                b.step,
                b.success_rate_pct,
                time(b.procedure_time_s),
                b.path_ratio_pct
            ));
        }
        match &self.validation {
            Some(v) => out.push(format!(
                "selected on validation ({} training targets: {:.1} %, {}) @ {} exploration steps: held-out success rate {:.1} %, procedure time {}, path ratio {:.1} %",
                v.val_episodes,
                v.val_success_rate_pct,
                time(v.val_procedure_time_s),
                v.step,
                v.success_rate_pct,
                time(v.procedure_time_s),
                v.path_ratio_pct
            )),
            None => out.push("selected on validation: none (validation_targets = 0)".into()),
        }
        out
    }

    /// `run_dir/selection.json`, if present and readable.
    pub fn read(run_dir: &Path) -> Option<Selection> {
        let text = std::fs::read_to_string(run_dir.join(SELECTION_JSON)).ok()?;
        serde_json::from_str(&text).ok()
    }
}

/// `checkpoint.json`: what `--resume` restores besides the networks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointState {
    /// `"mtnav-train-checkpoint-v1"`.
    pub format: String,
    /// Exploration steps so far.
    pub step: u64,
    pub episodes: u64,
    /// Gradient updates so far (all sessions).
    pub updates: u64,
    pub evals: u64,
    /// Wall-clock seconds of training so far (all sessions).
    pub wall_s: f64,
    /// Step of the next evaluation / checkpoint.
    pub next_eval: u64,
    pub next_checkpoint: u64,
    pub best: Option<BestEval>,
    /// The validation selection so far (`None` in checkpoints of older mtnav or without
    /// validation).
    #[serde(default)]
    pub selected: Option<SelectedEval>,
    /// Success rate of the last evaluation (%).
    pub last_success_rate_pct: Option<f64>,
    /// Step of the last evaluation.
    pub last_eval_step: Option<u64>,
    /// Network weights, relative to the run directory.
    pub weights: String,
    /// Training sessions so far (1 for a run never resumed).
    pub sessions: u64,
    /// The replay buffer at this checkpoint, relative to the run directory (`None` in
    /// checkpoints of older mtnav versions, whose resume started with an empty replay).
    #[serde(default)]
    pub replay: Option<String>,
    /// Step at which gradient updates began (the replay first held `heatup_steps`).
    #[serde(default)]
    pub learn_from: Option<u64>,
    /// Updates made since `learn_from` (the update-to-data ratio continues from them).
    #[serde(default)]
    pub learned_updates: u64,
}

pub const CHECKPOINT_FORMAT: &str = "mtnav-train-checkpoint-v1";

/// Reads `run_dir/checkpoint.json`.
pub fn read_checkpoint(run_dir: &Path) -> Result<CheckpointState, TrainError> {
    let p = run_dir.join(CHECKPOINT_JSON);
    let text = std::fs::read_to_string(&p)
        .map_err(io(&p, "cannot read the checkpoint (nothing to resume?)"))?;
    let st: CheckpointState = serde_json::from_str(&text).map_err(|e| TrainError::RunDir {
        path: run_dir.to_path_buf(),
        msg: format!("{CHECKPOINT_JSON}: {e}"),
    })?;
    if st.format != CHECKPOINT_FORMAT {
        return Err(TrainError::RunDir {
            path: run_dir.to_path_buf(),
            msg: format!(
                "{CHECKPOINT_JSON}: format `{}` (expected `{CHECKPOINT_FORMAT}`)",
                st.format
            ),
        });
    }
    Ok(st)
}

/// Writes `bytes` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    crate::atomic::write(path, bytes).map_err(io(path, "cannot write"))
}

/// The appending CSV logs of a run.
pub struct Logs {
    pub train: BufWriter<File>,
    pub eval: BufWriter<File>,
    pub eval_targets: BufWriter<File>,
}

fn open_append(path: &Path, header: &str) -> Result<BufWriter<File>, TrainError> {
    let fresh = !path.exists()
        || std::fs::metadata(path)
            .map(|m| m.len() == 0)
            .unwrap_or(true);
    if !fresh {
        // Appending rows of another column layout (a run of an older mtnav) would shift them.
        let text = std::fs::read_to_string(path).map_err(io(path, "cannot read"))?;
        let found = text.lines().next().unwrap_or("");
        if found != header {
            return Err(TrainError::RunDir {
                path: path.to_path_buf(),
                msg: format!(
                    "its columns `{found}` are not this mtnav's `{header}` (a run of another \
                     version): start a new run directory"
                ),
            });
        }
    }
    let f = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io(path, "cannot open"))?;
    let mut w = BufWriter::new(f);
    if fresh {
        writeln!(w, "{header}").map_err(io(path, "cannot write"))?;
    }
    Ok(w)
}

impl Logs {
    /// Opens (creating with headers) the three CSVs of `run_dir` for appending.
    pub fn open(run_dir: &Path) -> Result<Logs, TrainError> {
        Ok(Logs {
            train: open_append(&run_dir.join(TRAIN_CSV), TRAIN_HEADER)?,
            eval: open_append(&run_dir.join(EVAL_CSV), EVAL_HEADER)?,
            eval_targets: open_append(&run_dir.join(EVAL_TARGETS_CSV), EVAL_TARGETS_HEADER)?,
        })
    }

    pub fn flush(&mut self, run_dir: &Path) -> Result<(), TrainError> {
        for (w, name) in [
            (&mut self.train, TRAIN_CSV),
            (&mut self.eval, EVAL_CSV),
            (&mut self.eval_targets, EVAL_TARGETS_CSV),
        ] {
            w.flush().map_err(io(&run_dir.join(name), "cannot write"))?;
        }
        Ok(())
    }
}

/// After a kill: drops the CSV rows logged after the checkpoint's step (their first column is
/// the step), so the resumed run appends without duplicates; deletes later trajectory files.
/// A `train.csv` / `eval_targets.csv` of an older mtnav (its header is this one's without
/// [`ANATOMY_COLUMN`]) gets that column, filled with `anatomy` (the run's one anatomy: older
/// runs had one). An `eval.csv` without the validation columns ([`VALIDATION_COLUMNS`])
/// gets them, empty.
pub fn truncate_after(run_dir: &Path, step: u64, anatomy: &str) -> Result<(), TrainError> {
    for name in [TRAIN_CSV, EVAL_CSV, EVAL_TARGETS_CSV] {
        let p = run_dir.join(name);
        let Ok(text) = std::fs::read_to_string(&p) else {
            continue;
        };
        let header = match name {
            TRAIN_CSV => TRAIN_HEADER,
            EVAL_TARGETS_CSV => EVAL_TARGETS_HEADER,
            _ => EVAL_HEADER,
        };
        let cols: Vec<&str> = header.split(',').collect();
        let at = cols.iter().position(|c| *c == ANATOMY_COLUMN);
        let old: Option<String> = at.map(|k| {
            let mut c = cols.clone();
            c.remove(k);
            c.join(",")
        });
        let migrate = at.filter(|_| text.lines().next() == old.as_deref());
        // eval.csv without the validation columns: append them, empty.
        let pre_validation = header
            .strip_suffix(VALIDATION_COLUMNS)
            .and_then(|h| h.strip_suffix(','));
        let add_validation = pre_validation.is_some() && text.lines().next() == pre_validation;
        let mut out = String::with_capacity(text.len());
        for (i, line) in text.lines().enumerate() {
            let col = if name == EVAL_CSV { 1 } else { 0 };
            let keep = i == 0
                || line
                    .split(',')
                    .nth(col)
                    .and_then(|s| s.parse::<u64>().ok())
                    .is_some_and(|s| s <= step);
            if keep {
                match migrate {
                    Some(k) => {
                        let mut f: Vec<&str> = line.split(',').collect();
                        f.insert(
                            k.min(f.len()),
                            if i == 0 { ANATOMY_COLUMN } else { anatomy },
                        );
                        out.push_str(&f.join(","));
                    }
                    None => out.push_str(line),
                }
                if add_validation {
                    if i == 0 {
                        out.push(',');
                        out.push_str(VALIDATION_COLUMNS);
                    } else {
                        out.push_str(&",".repeat(VALIDATION_COLUMNS.split(',').count()));
                    }
                }
                out.push('\n');
            }
        }
        write_atomic(&p, out.as_bytes())?;
    }
    // Per-evaluation files: trajectories/eval-STEP.csv, evals/step-STEP.safetensors (+ .json).
    for (dir, prefix, suffixes) in [
        ("trajectories", "eval-", &[".csv"][..]),
        ("evals", "step-", &[".safetensors", ".json"][..]),
    ] {
        let Ok(rd) = std::fs::read_dir(run_dir.join(dir)) else {
            continue;
        };
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let s = name.strip_prefix(prefix).and_then(|n| {
                suffixes
                    .iter()
                    .find_map(|x| n.strip_suffix(x))
                    .and_then(|n| n.parse::<u64>().ok())
            });
            if s.is_some_and(|s| s > step) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// Files of a run that never reached its first checkpoint, removed before it starts again
/// (`config.toml` stays: `--resume` read it).
const RESTART_REMOVES: [&str; 13] = [
    TRAIN_CSV,
    EVAL_CSV,
    EVAL_TARGETS_CSV,
    "best.safetensors",
    "best.json",
    "best_eval.json",
    "selected.safetensors",
    "selected.json",
    SELECTION_JSON,
    "best_trajectories.csv",
    "final.safetensors",
    "final.json",
    "expert.json",
];

/// Clears a run directory without a checkpoint so the run can start again from step 0: its
/// logs, best / final weights and trajectories go (nothing in them can be continued).
pub fn clear_for_restart(run_dir: &Path) -> Result<(), TrainError> {
    for name in RESTART_REMOVES {
        let p = run_dir.join(name);
        if p.exists() {
            std::fs::remove_file(&p).map_err(io(&p, "cannot remove"))?;
        }
    }
    let traj = run_dir.join("trajectories");
    if traj.exists() {
        std::fs::remove_dir_all(&traj).map_err(io(&traj, "cannot remove"))?;
    }
    Ok(())
}

/// Appends one evaluation to `eval.csv` and `eval_targets.csv`.
#[allow(clippy::too_many_arguments)]
pub fn log_eval(
    logs: &mut Logs,
    run_dir: &Path,
    eval: u64,
    step: u64,
    wall_s: f64,
    updates: u64,
    s: &EvalSummary,
    best: bool,
    validation: Option<&EvalSummary>,
    selected: bool,
) -> Result<(), TrainError> {
    let time = |p: Option<f64>| p.map_or(String::new(), |p| format!("{p:.3}"));
    let pt = time(s.procedure_time_s);
    let val = validation.map_or(",,,".to_string(), |v| {
        format!(
            "{},{:.2},{},{:.4}",
            v.episodes.len(),
            v.success_rate_pct,
            time(v.procedure_time_s),
            v.mean_return
        )
    });
    writeln!(
        logs.eval,
        "{eval},{step},{wall_s:.1},{updates},{},{:.2},{pt},{:.2},{:.4},{:.1},{},{val},{}",
        s.episodes.len(),
        s.success_rate_pct,
        s.path_ratio_pct,
        s.mean_return,
        s.wall_s,
        u8::from(best),
        u8::from(selected)
    )
    .map_err(io(&run_dir.join(EVAL_CSV), "cannot write"))?;
    for e in &s.episodes {
        writeln!(logs.eval_targets, "{}", eval_target_row(step, e))
            .map_err(io(&run_dir.join(EVAL_TARGETS_CSV), "cannot write"))?;
    }
    Ok(())
}

/// Writes the tip trajectories of an evaluation as CSV (atomic): one row per episode and
/// time (reset = 0 s), tips in mm (simulation frame) and in image coordinates (x', z') of the
/// episode's anatomy (found in `anatomies` by id; episodes of other anatomies are left out).
pub fn write_trajectories(
    path: &Path,
    s: &EvalSummary,
    anatomies: &[Arc<Anatomy>],
    control_hz: f64,
) -> Result<(), TrainError> {
    use std::fmt::Write as _;
    let mut out = String::new();
    out.push_str(TRAJECTORY_HEADER);
    out.push('\n');
    for e in &s.episodes {
        let Some(anatomy) = anatomies.iter().find(|a| a.id == e.anatomy) else {
            continue;
        };
        for (k, [gw, cath]) in e.trajectory.iter().enumerate() {
            let g2 = anatomy.fluoro.project(&crate::anatomy::Vec3::from(*gw));
            let c2 = anatomy.fluoro.project(&crate::anatomy::Vec3::from(*cath));
            let _ = writeln!(
                out,
                "{},{},{},{:.4},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{}",
                e.index,
                e.target,
                u8::from(e.success),
                k as f64 / control_hz,
                gw[0],
                gw[1],
                gw[2],
                cath[0],
                cath[1],
                cath[2],
                g2[0],
                g2[1],
                c2[0],
                c2[1],
                e.anatomy
            );
        }
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir, "cannot create directory"))?;
    }
    write_atomic(path, out.as_bytes())
}

/// `runs/NAME/trajectories/eval-STEP.csv`.
/// The policy evaluated at `step` (embedder + head, as best.safetensors), kept for every
/// evaluation so a run's swings can be studied afterwards (e.g. `mtnav eval --stochastic`).
pub fn eval_policy_path(run_dir: &Path, step: u64) -> PathBuf {
    run_dir
        .join("evals")
        .join(format!("step-{step:09}.safetensors"))
}

pub fn trajectory_path(run_dir: &Path, step: u64) -> PathBuf {
    run_dir
        .join("trajectories")
        .join(format!("eval-{step:09}.csv"))
}
