//! The counts of a run, as its report gives them.

use serde::{Deserialize, Serialize};

/// Counts of the run.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Counts {
    pub states_received: u64,
    pub commands_received: u64,
    pub profiles_received: u64,
    /// From the plant: periods without a fresh command, the longest run of them, wake-ups more than a
    /// period late, and stalls (two periods or more late) among them.
    pub missed_commands: u64,
    pub max_miss_streak: u32,
    pub plant_overruns: u64,
    pub plant_stalls: u64,
    /// Commands published after the plant's next tick (negative slack).
    pub late_commands: u64,
    /// Telemetry the supervisor did not receive (gaps in the publish counters).
    pub lost_states: u64,
    pub lost_commands: u64,
    pub lost_profiles: u64,
    /// Plant states the estimator did not get.
    pub estimator_lost_samples: u64,
    /// Messages refused for a protocol mismatch.
    pub version_mismatches: u64,
    /// Notifications (READY=1, STATUS=, WATCHDOG=1, STOPPING=1) the service manager's socket
    /// (`NOTIFY_SOCKET`) refused; the first is said on stderr.
    #[serde(default)]
    pub notify_failures: u64,
}
