//! Typed errors of the `rl` module.

use std::path::PathBuf;

use crate::nn::NnError;

/// Errors from configs, checkpoints and policy files.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    /// Reading a config file failed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The SAC config is malformed, has an unknown key, or an invalid value.
    #[error("{path}: {msg}")]
    Config { path: PathBuf, msg: String },
    /// Saving or loading network weights failed.
    #[error(transparent)]
    Nn(#[from] NnError),
    /// A saved policy does not fit the environment or config it is used with.
    #[error("{path}: {msg}")]
    Mismatch { path: PathBuf, msg: String },
}
