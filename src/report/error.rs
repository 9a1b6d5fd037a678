//! Typed errors of the report: each names the file and the cause on one line.

use std::path::PathBuf;

/// Errors reading run directories or writing the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file cannot be read or written.
    #[error("{path}: {action}: {source}")]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// A CSV file is malformed (line numbers are 1-based, the header is line 1).
    #[error("{path}: line {line}: {msg}")]
    Csv {
        path: PathBuf,
        line: usize,
        msg: String,
    },
    /// A run file other than a CSV is malformed or missing.
    #[error("{path}: {msg}")]
    File { path: PathBuf, msg: String },
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// The environment (for the demonstrator's trajectory) failed.
    #[error("demonstrator trajectory: {0}")]
    Env(#[from] crate::env::EnvError),
}

pub(crate) fn io(
    path: &std::path::Path,
    action: &'static str,
) -> impl FnOnce(std::io::Error) -> ReportError {
    let path = path.to_path_buf();
    move |source| ReportError::Io {
        path,
        action,
        source,
    }
}

/// A multi-line message (TOML errors quote the source with a caret) on one line: the
/// message lines joined with ": ", the quoted source dropped.
pub(crate) fn one_line(msg: &str) -> String {
    msg.lines()
        .map(str::trim)
        .filter(|l| {
            let quoted = l.starts_with('|')
                || l.split_once('|')
                    .is_some_and(|(n, _)| n.trim().chars().all(|c| c.is_ascii_digit()));
            !l.is_empty() && !quoted
        })
        .collect::<Vec<_>>()
        .join(": ")
}
