//! Who ended a child, and why, pure: a signal the monitor itself sent (a hang, a fault of the
//! schedule, a shutdown that took too long), a signal nobody in the run sent, or the child's own
//! reason, which its last heartbeat carries (`Heartbeat::end_cause`).

use std::os::unix::process::ExitStatusExt as _;
use std::process::ExitStatus;

use ipc_types::{ChildState, EndCause, Heartbeat};

/// A fatal signal the monitor sent to a child, and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sent {
    /// It was hung: silent for this long of the monitor's ticks, against its limit, ms.
    Hung { silent_ms: f64, limit_ms: f64 },
    /// A fault of the schedule (`kill:P@T`).
    Fault,
    /// It was still running when the shutdown's wait ran out.
    Shutdown,
}

/// How a child ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ExitCause {
    /// The monitor killed it as hung.
    KilledAsHung { silent_ms: f64, limit_ms: f64 },
    /// An injected fault killed it.
    KilledByFault { signal: i32 },
    /// Killed at the end of a shutdown it did not follow in time.
    KilledAtShutdown,
    /// A signal that nobody in the run sent.
    SignalFromOutside { signal: i32 },
    /// It ended its run itself, for this reason; the supervisor had been silent this long of its
    /// loop time, ms.
    Ended {
        cause: EndCause,
        supervisor_silent_ms: f64,
    },
    /// It exited with an error status (its message went to stderr).
    Failed { code: i32 },
    /// It exited with status 0 and its last heartbeat never came.
    Exited,
}

/// How a child that exited with `status` ended, given the fatal signal the monitor last sent it and
/// its last heartbeat.
pub fn exit_cause(status: ExitStatus, sent: Option<Sent>, last: Option<Heartbeat>) -> ExitCause {
    if let Some(signal) = status.signal() {
        return match sent {
            Some(Sent::Hung {
                silent_ms,
                limit_ms,
            }) if signal == rt::sys::SIGKILL => ExitCause::KilledAsHung {
                silent_ms,
                limit_ms,
            },
            Some(Sent::Fault) if signal == rt::sys::SIGKILL => ExitCause::KilledByFault { signal },
            Some(Sent::Shutdown) if signal == rt::sys::SIGKILL => ExitCause::KilledAtShutdown,
            _ => ExitCause::SignalFromOutside { signal },
        };
    }
    let code = status.code().unwrap_or(-1);
    if code != 0 {
        return ExitCause::Failed { code };
    }
    let ended = last
        .filter(|h| h.state == ChildState::Stopping.wire())
        .and_then(|h| Some((EndCause::from_wire(h.end_cause)?, h.supervisor_silent_ns)))
        .filter(|(c, _)| *c != EndCause::Running);
    match ended {
        Some((cause, silent_ns)) => ExitCause::Ended {
            cause,
            supervisor_silent_ms: silent_ns as f64 / 1e6,
        },
        None => ExitCause::Exited,
    }
}

impl ExitCause {
    /// A short stable name, for tools (the report's restart records, the soak's counts).
    pub fn kind(&self) -> &'static str {
        match self {
            ExitCause::KilledAsHung { .. } => "killed-as-hung",
            ExitCause::KilledByFault { .. } => "killed-by-fault",
            ExitCause::KilledAtShutdown => "killed-at-shutdown",
            ExitCause::SignalFromOutside { .. } => "signal-from-outside",
            ExitCause::Ended { cause, .. } => match cause {
                EndCause::Shutdown => "ended-on-shutdown",
                EndCause::Terminated => "ended-on-sigterm",
                EndCause::SupervisorLost => "ended-supervisor-lost",
                EndCause::Orphaned => "ended-orphaned",
                EndCause::ProtocolMismatch => "ended-protocol-mismatch",
                EndCause::Braked => "ended-after-braking",
                EndCause::Running => "exited",
            },
            ExitCause::Failed { .. } => "failed",
            ExitCause::Exited => "exited",
        }
    }

    /// Whether the child ended because the run was over or stopping (not a fault of its own).
    pub fn is_orderly(&self) -> bool {
        matches!(
            self,
            ExitCause::Ended {
                cause: EndCause::Shutdown | EndCause::Braked,
                ..
            }
        )
    }

    /// In words: "killed as hung: silent for 1000 ms of the monitor's ticks (limit 1000 ms)".
    pub fn describe(&self) -> String {
        match self {
            ExitCause::KilledAsHung {
                silent_ms,
                limit_ms,
            } => format!(
                "killed as hung by the supervisor: silent for {silent_ms:.0} ms of its monitor's \
                 ticks (limit {limit_ms:.0} ms)"
            ),
            ExitCause::KilledByFault { signal } => {
                format!("killed by the injected fault ({})", signal_name(*signal))
            }
            ExitCause::KilledAtShutdown => format!(
                "killed by the supervisor: still running {:.1} s into the shutdown",
                crate::monitor::phase::SHUTDOWN_KILL_AFTER_NS as f64 / 1e9
            ),
            ExitCause::SignalFromOutside { signal } => format!(
                "killed by signal {signal} ({}) from outside the run",
                signal_name(*signal)
            ),
            ExitCause::Ended {
                cause,
                supervisor_silent_ms,
            } => match cause {
                EndCause::SupervisorLost => format!(
                    "it lost the supervisor (silent for {supervisor_silent_ms:.0} ms of its own \
                     loop) and ended"
                ),
                EndCause::Shutdown => "ended on the supervisor's word (shutdown)".into(),
                EndCause::Terminated => "ended on SIGTERM".into(),
                EndCause::Orphaned => "ended: its supervisor is gone".into(),
                EndCause::ProtocolMismatch => {
                    "ended: the supervisor speaks another protocol version".into()
                }
                EndCause::Braked => "ended after braking and holding the robot".into(),
                EndCause::Running => "exit status 0".into(),
            },
            ExitCause::Failed { code } => {
                format!("exit status {code} (an error: its message is above)")
            }
            ExitCause::Exited => "exit status 0".into(),
        }
    }
}

/// A signal's name.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        s if s == rt::sys::SIGKILL => "SIGKILL",
        s if s == rt::sys::SIGTERM => "SIGTERM",
        s if s == rt::sys::SIGINT => "SIGINT",
        s if s == rt::sys::SIGSTOP => "SIGSTOP",
        s if s == rt::sys::SIGCONT => "SIGCONT",
        s if s == rt::sys::SIGPIPE => "SIGPIPE",
        6 => "SIGABRT",
        11 => "SIGSEGV",
        _ => "another signal",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::Process;

    fn killed(sig: i32) -> ExitStatus {
        ExitStatus::from_raw(sig)
    }
    fn exited(code: i32) -> ExitStatus {
        ExitStatus::from_raw(code << 8)
    }
    fn last(cause: EndCause, silent_ns: u64) -> Heartbeat {
        let mut h = Heartbeat::new(Process::Estimator);
        h.state = ChildState::Stopping.wire();
        h.end_cause = cause.wire();
        h.supervisor_silent_ns = silent_ns;
        h
    }

    #[test]
    fn a_kill_the_monitor_sent_is_named_for_its_reason_and_any_other_is_from_outside() {
        let hung = Sent::Hung {
            silent_ms: 1000.0,
            limit_ms: 1000.0,
        };
        let c = exit_cause(killed(9), Some(hung), None);
        assert_eq!(c.kind(), "killed-as-hung");
        assert_eq!(
            c.describe(),
            "killed as hung by the supervisor: silent for 1000 ms of its monitor's ticks (limit \
             1000 ms)"
        );
        assert_eq!(
            exit_cause(killed(9), Some(Sent::Fault), None).kind(),
            "killed-by-fault"
        );
        assert_eq!(
            exit_cause(killed(9), Some(Sent::Shutdown), None).kind(),
            "killed-at-shutdown"
        );
        let outside = exit_cause(killed(9), None, None);
        assert_eq!(
            outside.describe(),
            "killed by signal 9 (SIGKILL) from outside the run"
        );
        // Killed by another signal than the one the monitor sent: from outside too.
        assert_eq!(
            exit_cause(killed(15), Some(hung), None).kind(),
            "signal-from-outside"
        );
    }

    #[test]
    fn a_child_that_ended_itself_says_why_in_its_last_heartbeat() {
        let c = exit_cause(
            exited(0),
            None,
            Some(last(EndCause::SupervisorLost, 76_000_000)),
        );
        assert_eq!(c.kind(), "ended-supervisor-lost");
        assert_eq!(
            c.describe(),
            "it lost the supervisor (silent for 76 ms of its own loop) and ended"
        );
        let c = exit_cause(exited(0), None, Some(last(EndCause::Shutdown, 0)));
        assert!(c.is_orderly());
        // A heartbeat of a running child says nothing about its end.
        let mut running = last(EndCause::Running, 0);
        running.state = ChildState::Running.wire();
        assert_eq!(
            exit_cause(exited(0), None, Some(running)),
            ExitCause::Exited
        );
        assert_eq!(
            exit_cause(exited(1), None, Some(last(EndCause::Shutdown, 0))),
            ExitCause::Failed { code: 1 }
        );
    }
}
