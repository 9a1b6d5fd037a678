//! Typed errors of the demonstration layer: each names the file and the cause.

use std::path::PathBuf;

/// Something a demonstration file could not do or did not contain.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("{path}: {action}: {source}")]
    Io {
        path: PathBuf,
        /// What was being done (e.g. "cannot read", "cannot create").
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// Not a complete MCAP file: truncated (e.g. killed while writing), corrupt, or not MCAP.
    #[error("{path}: not a complete MCAP file (truncated or corrupt): {source}")]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    /// The MCAP writer failed.
    #[error("{path}: cannot write MCAP: {source}")]
    McapWrite {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    /// The `mtnav.demo` metadata record (or one of its keys) is missing.
    #[error("{path}: missing metadata: {what}")]
    MissingMetadata { path: PathBuf, what: String },
    /// A topic the reader needs is missing.
    #[error("{path}: missing topic `{topic}` (not an mtnav demonstration, or unfinished)")]
    MissingTopic { path: PathBuf, topic: String },
    /// A topic has the wrong schema or encoding.
    #[error("{path}: topic `{topic}`: expected {expected}, found {found}")]
    WrongSchema {
        path: PathBuf,
        topic: String,
        expected: String,
        found: String,
    },
    /// A JSON message or metadata value does not parse as its type.
    #[error("{path}: {what}: invalid JSON: {source}")]
    Json {
        path: PathBuf,
        what: String,
        #[source]
        source: serde_json::Error,
    },
    /// The file was written in another format version.
    #[error("{path}: demonstration format `{found}` is not supported (expected `{expected}`)")]
    Format {
        path: PathBuf,
        found: String,
        expected: String,
    },
    /// The file was recorded with another discrete action set.
    #[error("{path}: recorded with action set `{found}`, this mtnav uses `{expected}`")]
    ActionSet {
        path: PathBuf,
        found: String,
        expected: String,
    },
    /// A value parsed but is inconsistent (wrong length, order, non-finite, …).
    #[error("{path}: {field}: {cause}")]
    Invalid {
        path: PathBuf,
        field: String,
        cause: String,
    },
    /// An unfinished demonstration (`*.mcap.partial`): its writer was killed. Skipped.
    #[error("{path}: unfinished demonstration (the recorder was killed while writing it), skipped")]
    Partial { path: PathBuf },
}

impl DemoError {
    /// The file the error is about.
    pub fn path(&self) -> &std::path::Path {
        match self {
            DemoError::Io { path, .. }
            | DemoError::Mcap { path, .. }
            | DemoError::McapWrite { path, .. }
            | DemoError::MissingMetadata { path, .. }
            | DemoError::MissingTopic { path, .. }
            | DemoError::WrongSchema { path, .. }
            | DemoError::Json { path, .. }
            | DemoError::Format { path, .. }
            | DemoError::ActionSet { path, .. }
            | DemoError::Invalid { path, .. }
            | DemoError::Partial { path } => path,
        }
    }
}
