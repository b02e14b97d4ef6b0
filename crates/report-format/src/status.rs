//! `/supervisor/status`: once a second, the run's rate and counts, the estimates and the trigger
//! signals against their limits, and every metric's latency percentiles over the last interval (what
//! the recording, the live view and the dashboard carry).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::Percentiles;

/// The limits the dashboard sets the signals against (from the run's config).
#[derive(Clone, Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default)]
pub struct Limits {
    /// The TDE-error trigger: the causal windowed mean of |eps_i| above this stops, m/s^2.
    pub tde_error: f64,
    /// The adaptive-gain trigger: W_ii at or above this stops, m/s^2.
    pub adaptive_gain: f64,
}

/// What one process of the run costs the machine (read from /proc by the report thread).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default)]
pub struct ProcessUsage {
    /// Its process id.
    pub pid: i32,
    /// Its CPU time (user and system, every thread) over the last second, percent of one core.
    pub cpu_percent: f64,
    /// Its resident memory, MiB.
    pub rss_mib: f64,
}

/// One status message (what `supervisor top` reads back; a field it lacks reads as its default).
#[derive(Clone, Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default)]
pub struct StatusMessage {
    /// Time since arming, s.
    pub armed_s: f64,
    /// Plant states received over the last second (the plant loop's rate), Hz.
    pub rate_hz: u64,
    /// Commands the plant missed so far (periods run on a stale command), total.
    pub missed_commands: u64,
    /// Plant wake-ups more than one period late so far, total.
    pub overruns: u64,
    /// Host stalls classified so far, total.
    pub stalls: u64,
    /// Worst plant wake-up latency of the last second, us.
    pub worst_wake_us: f64,
    /// Worst plant wake-up latency so far, us.
    pub worst_wake_so_far_us: f64,
    /// Estimated environment stiffness k_hat_e (8)-(14), N/m.
    pub stiffness_estimate: [f64; 2],
    /// Estimated environment damping d_hat_e (8)-(14), N s/m.
    pub damping_estimate: [f64; 2],
    /// Adaptive gains W_ii (36) of the newest command, m/s^2.
    pub adaptive_gain: [f64; 2],
    /// TDE error (33) of the newest command, m/s^2.
    pub tde_error: [f64; 2],
    /// The triggers' limits.
    pub limits: Limits,
    /// Each metric's percentiles over the last interval (1 s), ns.
    pub latency_interval: BTreeMap<String, Percentiles>,
    /// Per process of the run that is running (`plant`, `controller`, ..., and `supervisor`): its
    /// pid, CPU and memory.
    pub processes: BTreeMap<String, ProcessUsage>,
}
