//! The supervisor's safety triggers on the data, pure, and the reasons of a safe stop. The supervisor
//! runs them on the real stack's telemetry; the lockstep simulation can run the same ones.
//!
//! - [`safety`]: TDE error saturated (a causal windowed mean), adaptive gain saturated, missed commands,
//!   non-finite values, and the warnings at the lower levels;
//! - [`CommandRate`]: the missed-command rate over a sliding window;
//! - [`WindowedMean`]: the causal moving mean of the TDE-error trigger (and of the lockstep summary);
//! - [`StopReason`]: why a safe stop was triggered.

mod command_rate;
pub mod safety;
mod windowed_mean;

pub use command_rate::CommandRate;
pub use safety::{
    MISS_STREAK_NOTICE_NS, Notice, SafetyMonitor, Trip, Warnings, plant_braked_on_its_own,
};
pub use windowed_mean::WindowedMean;

use ipc_types::Process;

/// Why a safe stop was triggered (not on the wire: the supervisor's own).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StopReason {
    TdeErrorSaturated,
    AdaptiveGainSaturated,
    CommandDeadlineMissed,
    /// Too many periods on a stale command over a window (`safety.missed_rate_limit`), without a
    /// streak long enough for the deadline: a starved controller.
    CommandRateLow,
    /// A child whose death is a safe stop (its process table policy) exited or was killed.
    ChildDied,
    /// A child restarted on its death died once more than its budget allows.
    RestartsExhausted,
    ChildHung,
    NonFiniteValue,
    PlantBrakedOnItsOwn,
    ProtocolMismatch,
    /// The plant's real-time factor over `safety.real_time_window_ms` fell below
    /// `safety.real_time_stop`: it ran too little of the time (stopped, throttled).
    RealTimeFactorLow,
    /// The supervisor monitor's real-time factor (its ticks against the plant's) fell below
    /// `safety.real_time_stop`: the watcher of every deadline ran too little of the plant's time to
    /// watch it.
    MonitorStarved,
}

impl StopReason {
    /// The reason's name in the report and on stderr; a reason about a process names it:
    /// `PlantDied`, `ControllerDied`, `EstimatorRestartsExhausted`.
    pub fn name(self, process: Option<Process>) -> String {
        let who = || {
            let n = process.map_or("Child", |p| p.name());
            let mut c = n.chars();
            c.next()
                .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
                .unwrap_or_default()
        };
        match self {
            StopReason::ChildDied => format!("{}Died", who()),
            StopReason::RestartsExhausted => format!("{}RestartsExhausted", who()),
            StopReason::TdeErrorSaturated => "TdeErrorSaturated".into(),
            StopReason::AdaptiveGainSaturated => "AdaptiveGainSaturated".into(),
            StopReason::CommandDeadlineMissed => "CommandDeadlineMissed".into(),
            StopReason::CommandRateLow => "CommandRateLow".into(),
            StopReason::ChildHung => "ChildHung".into(),
            StopReason::NonFiniteValue => "NonFiniteValue".into(),
            StopReason::PlantBrakedOnItsOwn => "PlantBrakedOnItsOwn".into(),
            StopReason::ProtocolMismatch => "ProtocolMismatch".into(),
            StopReason::RealTimeFactorLow => "RealTimeFactorLow".into(),
            StopReason::MonitorStarved => "MonitorStarved".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reason_about_a_process_names_it() {
        let died = |p| StopReason::ChildDied.name(Some(p));
        assert_eq!(died(Process::Plant), "PlantDied");
        assert_eq!(died(Process::Controller), "ControllerDied");
        assert_eq!(
            StopReason::RestartsExhausted.name(Some(Process::Estimator)),
            "EstimatorRestartsExhausted"
        );
        assert_eq!(
            StopReason::ChildHung.name(Some(Process::Plant)),
            "ChildHung"
        );
    }
}
