//! The shared message contract. Every message is `#[repr(C)]`, `ZeroCopySend`, carries a stable
//! `#[type_name]` and the [`PROTOCOL_VERSION`]; service names are built from the run's prefix here and
//! nowhere else.
//!
//! Stamps are CLOCK_MONOTONIC nanoseconds (the same clock in every process of the machine).

mod enums;
pub mod fleet;
pub mod live_link;
mod messages;
mod names;
pub mod recorded;

pub use enums::*;
pub use messages::*;
pub use names::*;

/// Version of this contract. Bump it on any change of a message's layout or meaning.
pub const PROTOCOL_VERSION: u32 = 7;

/// Every child sends a [`Heartbeat`] this often while its loop runs (and at once on the first
/// iteration after a stall), ns. The supervisor's own heartbeat, [`SupervisorCommand`], goes out on
/// every tick of its monitor, [`MONITOR_PERIOD_NS`].
pub const HEARTBEAT_PERIOD_NS: u64 = 5_000_000;

/// The period of the supervisor's monitor, and so of the supervisor's heartbeat, ns (1 kHz). Hang
/// timeouts are counted in these ticks.
pub const MONITOR_PERIOD_NS: u64 = 1_000_000;

/// A message from a peer that speaks another version of the contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VersionMismatch {
    pub message: &'static str,
    pub got: u32,
}

impl std::fmt::Display for VersionMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "protocol version mismatch on {}: peer speaks version {}, this build speaks {}; \
             rebuild all processes from the same source",
            self.message, self.got, PROTOCOL_VERSION
        )
    }
}

impl std::error::Error for VersionMismatch {}

/// Implemented by every message: its version field, checked on receipt.
pub trait Versioned {
    const NAME: &'static str;
    fn protocol_version(&self) -> u32;
    /// `Ok` when the peer speaks this build's version.
    fn check_version(&self) -> Result<(), VersionMismatch> {
        match self.protocol_version() {
            PROTOCOL_VERSION => Ok(()),
            got => Err(VersionMismatch {
                message: Self::NAME,
                got,
            }),
        }
    }
}
