//! What a tool reports when it cannot do its job.

/// Why a tool could not do its job.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    #[error("ws://{addr}: {source}")]
    Connect {
        addr: String,
        #[source]
        source: Box<tungstenite::Error>,
    },
    #[error("ws://{addr} does not speak {}", crate::foxglove_client::SUBPROTOCOL)]
    Protocol { addr: String },
    #[error("ws://{addr}: {source}")]
    Socket {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Recording {
        path: String,
        #[source]
        source: mcap::McapError,
    },
    #[error("{path}: not an MCAP recording (it does not begin with MCAP's magic bytes)")]
    NotRecording { path: String },
    #[error("the terminal: {0}")]
    Terminal(#[source] std::io::Error),
    #[error("running {bin}: {source} (cargo build --release builds it)")]
    Run {
        bin: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{bin} ended with {status}")]
    Ended {
        bin: String,
        status: std::process::ExitStatus,
    },
    #[error("{path} is not a report of this stack: {cause}")]
    NotAReport {
        path: String,
        #[source]
        cause: serde_json::Error,
    },
    #[error("--fail-if: no metric '{metric}' in both reports (they have: {have})")]
    NoMetric { metric: String, have: String },
    #[error("--fail-if: no count '{count}' (one of {have})")]
    NoCount { count: String, have: String },
    #[error("{0}")]
    Write(#[source] report_format::ReportError),
    #[error("finding the tools' own directory: {0}")]
    OwnExecutable(#[source] std::io::Error),
}
