//! Typed errors of the IRL layer: each names the file (or directory), the field and the cause.

use std::path::PathBuf;

use crate::demo::DemoError;
use crate::nn::NnError;

/// Something fitting, loading or applying an IRL reward model could not do.
#[derive(Debug, thiserror::Error)]
pub enum IrlError {
    /// Reading or writing a file failed.
    #[error("{path}: {action}: {source}")]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// The demonstration directory holds no readable demonstration.
    #[error("{dir}: no demonstrations (*.mcap) found{hint}")]
    NoDemos { dir: PathBuf, hint: String },
    /// A demonstration file could not be read (damaged, another format or action set, ...).
    #[error(transparent)]
    Demo(#[from] DemoError),
    /// A branch the fit needs has no demonstrations.
    #[error(
        "{dir}: no demonstrations of branch `{branch}` (found: {found}); IRL fits one reward \
         per branch and needs demonstrations of each of {required}"
    )]
    MissingBranch {
        dir: PathBuf,
        branch: String,
        found: String,
        required: String,
    },
    /// A demonstration is inconsistent with the others or with what the fit supports.
    #[error("{path}: {field}: {cause}")]
    Demonstration {
        path: PathBuf,
        field: String,
        cause: String,
    },
    /// A branch has too few demonstrations for the leave-demos-out (held-out) metric.
    #[error(
        "branch `{branch}`: {found} demonstration(s) with steps; the held-out metric needs at \
         least 2 (one to fit, one to hold out)"
    )]
    TooFewDemos { branch: String, found: usize },
    /// A fit setting cannot be used.
    #[error("fit setting `{field}`: {cause}")]
    Config { field: String, cause: String },
    /// The optimisation produced a non-finite loss.
    #[error(
        "branch `{branch}`: the fit diverged at iteration {iteration} (loss {loss}); \
         lower the learning rate"
    )]
    Diverged {
        branch: String,
        iteration: usize,
        loss: f64,
    },
    /// Saving or loading the weights / architecture JSON failed.
    #[error(transparent)]
    Nn(#[from] NnError),
    /// A model file's metadata is unusable or disagrees with what it is used with.
    #[error("{path}: {field}: {cause}")]
    Model {
        path: PathBuf,
        field: String,
        cause: String,
    },
    /// The environment the reward is used in observes something else than the model was
    /// fitted on.
    #[error("{path}: the model was fitted on {field} = {model}, but the environment has {env}")]
    EnvMismatch {
        path: PathBuf,
        field: String,
        model: String,
        env: String,
    },
}

impl IrlError {
    pub(crate) fn demo(
        path: &std::path::Path,
        field: impl Into<String>,
        cause: impl Into<String>,
    ) -> Self {
        IrlError::Demonstration {
            path: path.to_path_buf(),
            field: field.into(),
            cause: cause.into(),
        }
    }

    pub(crate) fn model(
        path: &std::path::Path,
        field: impl Into<String>,
        cause: impl Into<String>,
    ) -> Self {
        IrlError::Model {
            path: path.to_path_buf(),
            field: field.into(),
            cause: cause.into(),
        }
    }
}
