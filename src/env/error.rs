//! Typed errors of the environment: each names the file and field, or the offending value.

use std::path::PathBuf;

use crate::anatomy::AnatomyError;
use crate::sim::DeviceError;

/// Something the environment could not do.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The env TOML does not parse (unknown or mistyped field; the message names it).
    #[error("{path}: invalid env config: {message}")]
    Toml { path: PathBuf, message: String },
    /// A field parsed but its value cannot be used.
    #[error("{path}: field `{field}`: {cause}")]
    Field {
        path: PathBuf,
        field: String,
        cause: String,
    },
    #[error(transparent)]
    Anatomy(#[from] AnatomyError),
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The anatomy lacks something the environment needs (e.g. target regions).
    #[error("anatomy `{anatomy}`: {cause}")]
    AnatomyContent { anatomy: String, cause: String },
    /// A target reference names no existing target.
    #[error("target `{target}`: {cause}")]
    Target { target: String, cause: String },
    /// An action with the wrong number of values.
    #[error("action has {got} values, expected {expected}")]
    ActionLength { got: usize, expected: usize },
    /// An action value is NaN or infinite.
    #[error("action is not finite: {0:?}")]
    NonFiniteAction(Vec<f64>),
    /// `step` after the episode terminated or was truncated; call `reset` first.
    #[error("the episode is over (terminated or truncated); reset the environment first")]
    EpisodeOver,
}

impl EnvError {
    pub(crate) fn field(
        path: &std::path::Path,
        field: impl Into<String>,
        cause: impl Into<String>,
    ) -> Self {
        EnvError::Field {
            path: path.to_path_buf(),
            field: field.into(),
            cause: cause.into(),
        }
    }
}
