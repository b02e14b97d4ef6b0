//! What failed in writing or reading a report, or refused its directory.

/// What failed in writing (or reading) a report, or refused its directory.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{what} {path}: {cause}")]
    Io {
        what: &'static str,
        path: String,
        cause: std::io::Error,
    },
    #[error("report directory {path} {why}")]
    Refused { path: String, why: String },
    #[error("{path} is not a report of this stack: {cause}")]
    NotAReport {
        path: String,
        #[source]
        cause: serde_json::Error,
    },
    #[error("{what}: {}", chain(cause.as_ref()))]
    Encode {
        what: &'static str,
        #[source]
        cause: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("latency.png: {bin} ended with {status}")]
    Plot {
        bin: String,
        status: std::process::ExitStatus,
    },
    #[error("{0}")]
    Threshold(String),
}

/// An error and each of its sources, `: `-separated (an MCAP error says little without its cause).
fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text += &format!(": {c}");
        cause = c.source();
    }
    text
}

impl ReportError {
    /// The error of `what` on `path`, from its I/O error.
    pub fn io(what: &'static str, path: String) -> impl FnOnce(std::io::Error) -> Self {
        move |cause| ReportError::Io { what, path, cause }
    }
    /// An encoding error (JSON, MCAP) of `what`.
    pub fn encode<E: Into<Box<dyn std::error::Error + Send + Sync>>>(
        what: &'static str,
    ) -> impl FnOnce(E) -> Self {
        move |cause| ReportError::Encode {
            what,
            cause: cause.into(),
        }
    }
}
