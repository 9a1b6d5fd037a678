//! Typed errors for loading anatomy data: each names the file and, where there is one, the
//! field and the cause.

use std::path::PathBuf;

/// Something in an anatomy config, curve or mesh file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum AnatomyError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not valid JSON: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{path}: invalid anatomy config: {message}")]
    Toml { path: PathBuf, message: String },
    /// A field is missing or has the wrong type or value.
    #[error("{path}: field `{field}`: {cause}")]
    Field {
        path: PathBuf,
        field: String,
        cause: String,
    },
    /// A malformed line in an OBJ mesh.
    #[error("{path}: line {line}: {cause}")]
    Obj {
        path: PathBuf,
        line: usize,
        cause: String,
    },
    /// The data loaded but does not form a usable anatomy.
    #[error("{path}: {cause}")]
    Invalid { path: PathBuf, cause: String },
}

impl AnatomyError {
    pub(crate) fn field(
        path: &std::path::Path,
        field: impl Into<String>,
        cause: impl Into<String>,
    ) -> Self {
        AnatomyError::Field {
            path: path.to_path_buf(),
            field: field.into(),
            cause: cause.into(),
        }
    }
}
