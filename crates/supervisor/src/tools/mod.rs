//! The supervisor's tools beside the run: `compare` (two reports side by side, thresholds for CI).

pub mod compare;
pub mod foxglove_client;
pub mod top;

/// Why a tool could not do its job.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    #[error("ws://{addr}: {source}")]
    Connect {
        addr: String,
        #[source]
        source: Box<tungstenite::Error>,
    },
    #[error("ws://{addr} does not speak {}", foxglove_client::SUBPROTOCOL)]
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
    #[error(transparent)]
    Launch(#[from] crate::launch::LaunchError),
}
