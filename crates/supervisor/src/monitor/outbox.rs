//! What the monitor sends out of its loop to the report thread (which polls; the monitor never
//! blocks on it): the status of each second, the interval histograms, stalls, the safe stop and the
//! events as they happen. The report thread turns them into lines, events.jsonl and `.hlog` files
//! (`report::thread`, `report::events`).

use robot_config::Process;
use triggers::{Notice, Trip};

use crate::monitor::exits::ExitCause;
use crate::monitor::fault_schedule::FaultAction;
use crate::monitor::metrics::{HistogramSet, Metric};
use crate::monitor::observer::Observer;
use crate::monitor::stall::StallEvent;

/// Messages to the report thread (it polls; the monitor never blocks on it).
pub(crate) enum ToReporter {
    Status(Status),
    Interval(Box<HistogramSet>),
    Stall(StallEvent),
    /// A safe stop began at this instant, ns, on this trigger.
    SafeStop(u64, Trip),
    /// Something worth a line at once (at this instant, ns).
    Event(u64, Event),
}

/// What the monitor reports as it happens (printed by the report thread, never by the monitor).
#[derive(Clone, Copy, Debug)]
pub(crate) enum Event {
    /// A child exited: its exit status, who ended it, and why.
    ChildExited(Process, std::process::ExitStatus, ExitCause),
    /// The monitor found a child hung and killed it (the estimator: it is restarted once reaped).
    KilledAsHung {
        process: Process,
        silent_ms: f64,
        limit_ms: f64,
    },
    /// A fault of the schedule fired.
    FaultFired(FaultAction),
    /// A restart of this process was asked for, resuming from this (its row's `Resume`).
    Restart(Process, robot_config::processes::Resume),
    /// A warning of the data triggers, or a missed-command streak that ended.
    Notice(Notice),
    /// The shutdown began, and why.
    ShutdownBegan(ShutdownWhy),
    /// The children did not exit in time and were killed.
    ChildrenKilled,
    /// The plant's or the monitor's real-time factor fell below its warning level.
    RealTime(crate::monitor::real_time::Verdict),
    /// Starting a process again failed (its error); it is tried again after `retry_ms`.
    RestartFailed {
        process: Process,
        error: crate::launch::SpawnFailure,
        retry_ms: f64,
    },
    /// A decision of the monitor, with its inputs (a debug line: `-v`).
    Decision(Decision),
    /// A process whose row lets the run go on without it spent its restart budget (`restarts`
    /// within the window, `max` allowed): it is not started again.
    GivenUp {
        process: Process,
        restarts: u32,
        max: u32,
    },
}

/// A decision of the monitor, with the inputs it was taken on.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Decision {
    /// The phase machine acted (`action`, not `Nothing`) in phase `from` on `inputs`.
    Phase {
        from: crate::monitor::phase::Phase,
        action: crate::monitor::phase::PhaseAction,
        inputs: crate::monitor::phase::PhaseInputs,
    },
    /// A dead process is to be started again after `wait_ns`: at once when the restart before came
    /// back (it ran), after the back-off when it did not.
    RestartDue {
        process: Process,
        wait_ns: u64,
        came_back: bool,
    },
}

/// The status of one second, as the monitor saw it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Status {
    pub(crate) armed_s: f64,
    pub(crate) states: u64,
    pub(crate) worst_wake_ns: u64,
    pub(crate) worst_wake_so_far_ns: u64,
    pub(crate) missed: u64,
    pub(crate) overruns: u64,
    pub(crate) k_hat: [f64; 2],
    pub(crate) d_hat: [f64; 2],
    pub(crate) w: [f64; 2],
    pub(crate) tde_error: [f64; 2],
    /// Each child's pid (0: not running), set by the monitor: the report thread reads their usage.
    pub(crate) pids: ipc_types::PerProcess<i32>,
}

impl Status {
    /// The status of the second that ends now (the observer's window starts again).
    pub(crate) fn of(obs: &mut Observer, armed_s: f64) -> Status {
        let (states, worst) = obs.take_window();
        let last = obs.ring.last().and_then(|c| c.command);
        Status {
            armed_s,
            states,
            worst_wake_ns: worst,
            worst_wake_so_far_ns: obs.total.get(Metric::PlantWakeLatency).max(),
            missed: obs.counts.missed_commands,
            overruns: obs.counts.plant_overruns,
            k_hat: obs.control.stiffness_estimate,
            d_hat: obs.control.damping_estimate,
            w: last.map(|c| c.adaptive_gain).unwrap_or([0.0; 2]),
            tde_error: last.map(|c| c.tde_error).unwrap_or([0.0; 2]),
            pids: ipc_types::PerProcess::from_fn(|_| 0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_of_a_second_counts_its_states_and_starts_a_new_window() {
        let cfg = robot_config::Config::default();
        let mut obs = Observer::new(&cfg);
        for k in 1..=3u64 {
            let mut s = ipc_types::PlantState::new();
            s.seq = k;
            s.tick_ns = k * 1_000_000;
            s.wake_ns = s.tick_ns + 40_000 * k;
            s.missed_commands = k;
            obs.on_state(&s);
        }
        let st = Status::of(&mut obs, 1.0);
        assert_eq!((st.states, st.worst_wake_ns, st.missed), (3, 120_000, 3));
        assert!(st.worst_wake_so_far_ns >= 119_000);
        let st = Status::of(&mut obs, 2.0);
        assert_eq!((st.states, st.worst_wake_ns), (0, 0));
        assert!(st.worst_wake_so_far_ns >= 119_000);
    }
}

/// Why the shutdown began.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShutdownWhy {
    /// The run's duration is over.
    DurationOver,
    /// A signal asked for the ordered stop (INT, TERM, HUP, QUIT, USR1 or USR2).
    Asked,
    /// After a safe stop, once the robot was held (or its plant gone).
    AfterSafeStop,
    /// An error of the supervisor's own.
    InternalError,
}

impl ShutdownWhy {
    pub fn words(self) -> &'static str {
        match self {
            ShutdownWhy::DurationOver => "the run's duration is over",
            ShutdownWhy::Asked => "a signal asked for it (INT, TERM, HUP, QUIT, USR1 or USR2)",
            ShutdownWhy::AfterSafeStop => "after the safe stop",
            ShutdownWhy::InternalError => "an internal error",
        }
    }
}
