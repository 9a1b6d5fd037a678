//! The pipeline's re-evaluation of a run's best policy: its episodes are written to
//! `RUN/best_heldout.csv` in the `eval_targets.csv` format (step = the best evaluation's
//! step), which the report reads beside the training-time evaluations.

use std::fmt::Write as _;
use std::path::Path;

use super::ReportError;
use super::error::io;
use crate::train::EvalSummary;
use crate::train::rundir::{EVAL_TARGETS_HEADER, eval_target_row};

/// Writes `summary`'s episodes as `RUN/best_heldout.csv` (atomic).
pub fn write(run_dir: &Path, step: u64, summary: &EvalSummary) -> Result<(), ReportError> {
    let mut out = String::from(EVAL_TARGETS_HEADER);
    out.push('\n');
    for e in &summary.episodes {
        let _ = writeln!(out, "{}", eval_target_row(step, e));
    }
    let path = run_dir.join(super::runs::REEVAL_CSV);
    crate::atomic::write(&path, out.as_bytes()).map_err(io(&path, "cannot write"))
}
