//! The stack's tools beside a run, apart from its real-time supervisor: `compare` (two reports side by
//! side, gates for CI), `top` (the dashboard of a live run or a recording), `replay` (a
//! recording re-run through the pure cores, compared bit for bit), `recover` (a cut recording made
//! whole) and the Foxglove client
//! they and the tests use. They read a run through `report-format`, never through the supervisor.

pub mod compare;
pub mod error;
pub mod foxglove_client;
pub mod recover;
pub mod recovered;
pub mod replay;
pub mod top;

pub use error::ToolError;
