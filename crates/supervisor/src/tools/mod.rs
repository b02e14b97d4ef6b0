//! The supervisor's tools beside the run: `compare` (two reports side by side, thresholds for CI).

pub mod compare;
pub mod foxglove_client;
pub mod top;
