//! Typed errors of the `train` module.

use std::path::PathBuf;

use crate::env::EnvError;
use crate::rl::RlError;

/// Errors of training runs, run directories and evaluation.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Reading or writing a file of the run failed.
    #[error("{path}: {action}: {source}")]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// The training config is malformed or has an invalid value (the field is named).
    #[error("{path}: {msg}")]
    Config { path: PathBuf, msg: String },
    /// The run directory is not in the state the command needs (exists / missing / damaged).
    #[error("run directory {path}: {msg}")]
    RunDir { path: PathBuf, msg: String },
    /// `--reward irl|shaped` without the IRL reward networks.
    #[error(
        "IRL models not available: run `mtnav irl fit demos/` (rewards irl and shaped need the IRL reward networks in {models_dir}; {cause})"
    )]
    IrlUnavailable { models_dir: PathBuf, cause: String },
    #[error(transparent)]
    Rl(#[from] RlError),
    #[error(transparent)]
    Env(#[from] EnvError),
}

pub(crate) fn io(
    path: &std::path::Path,
    action: &'static str,
) -> impl FnOnce(std::io::Error) -> TrainError {
    let path = path.to_path_buf();
    move |source| TrainError::Io {
        path,
        action,
        source,
    }
}
