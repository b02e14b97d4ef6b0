//! What failed in writing the lockstep run's files.

use std::path::Path;

/// What failed in writing the lockstep run's files, with its typed cause.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("writing {path}: {source}")]
    Csv {
        path: String,
        #[source]
        source: csv::Error,
    },
    #[error("encoding {path}: {source}")]
    Json {
        path: String,
        #[source]
        source: serde_json::Error,
    },
    #[error(transparent)]
    Plot(#[from] latency_plot::PlotError),
}

/// The error of `what` on `path`.
pub(crate) fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> SimError {
    let path = path.display().to_string();
    move |source| SimError::Io { what, path, source }
}
