//! The supervisor's phase machine, pure: running, safe-stopping (waiting for the plant to hold the
//! robot), shutting down (waiting for the children to exit, then killing them).

use ipc_types::SupervisorMode;

/// How long a safe stop waits for the plant to report the robot held before the run is shut down
/// anyway, ns.
pub const SAFE_STOP_WAIT_NS: u64 = 2_000_000_000;
/// How long the shutdown waits for the children to exit before it kills them, ns.
pub const SHUTDOWN_KILL_AFTER_NS: u64 = 3_000_000_000;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Running,
    SafeStopping {
        since_ns: u64,
    },
    /// `killed`: the children that did not exit in time were killed (once).
    ShuttingDown {
        since_ns: u64,
        killed: bool,
    },
}

/// What the monitor saw this tick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PhaseInputs {
    pub now_ns: u64,
    /// A safety trigger fired.
    pub tripped: bool,
    /// The run is to end in order (duration over, Ctrl-C, internal error).
    pub end_requested: bool,
    /// The plant reports the robot held, or the plant is gone.
    pub plant_held_or_gone: bool,
    pub children_gone: bool,
}

/// What the monitor must do on entering a phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PhaseAction {
    Nothing,
    /// Begin the safe stop (tell every child SafeStop).
    BeginSafeStop,
    /// Begin the shutdown (tell every child Shutdown; continue stopped children once).
    BeginShutdown,
    /// The children did not exit in time: kill them.
    KillChildren,
    /// Every child is gone: the monitor ends.
    Done,
}

impl Phase {
    /// The word the supervisor publishes in this phase.
    pub fn mode(self) -> SupervisorMode {
        match self {
            Phase::Running => SupervisorMode::Run,
            Phase::SafeStopping { .. } => SupervisorMode::SafeStop,
            Phase::ShuttingDown { .. } => SupervisorMode::Shutdown,
        }
    }

    /// One tick of the machine.
    pub fn step(&mut self, i: PhaseInputs) -> PhaseAction {
        match *self {
            Phase::Running if i.tripped => {
                *self = Phase::SafeStopping { since_ns: i.now_ns };
                PhaseAction::BeginSafeStop
            }
            Phase::Running if i.end_requested => self.shut_down(i.now_ns),
            Phase::Running => PhaseAction::Nothing,
            Phase::SafeStopping { since_ns } => {
                if i.plant_held_or_gone || i.now_ns.saturating_sub(since_ns) > SAFE_STOP_WAIT_NS {
                    self.shut_down(i.now_ns)
                } else {
                    PhaseAction::Nothing
                }
            }
            Phase::ShuttingDown { since_ns, killed } => {
                if i.children_gone {
                    PhaseAction::Done
                } else if !killed && i.now_ns.saturating_sub(since_ns) > SHUTDOWN_KILL_AFTER_NS {
                    *self = Phase::ShuttingDown {
                        since_ns,
                        killed: true,
                    };
                    PhaseAction::KillChildren
                } else {
                    PhaseAction::Nothing
                }
            }
        }
    }

    fn shut_down(&mut self, now_ns: u64) -> PhaseAction {
        *self = Phase::ShuttingDown {
            since_ns: now_ns,
            killed: false,
        };
        PhaseAction::BeginShutdown
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn at(now_ns: u64) -> PhaseInputs {
        PhaseInputs {
            now_ns,
            ..Default::default()
        }
    }

    #[test]
    fn a_trip_safe_stops_then_shuts_down_once_held() {
        let mut p = Phase::Running;
        assert_eq!(p.step(at(1)), PhaseAction::Nothing);
        let trip = PhaseInputs {
            tripped: true,
            ..at(10)
        };
        assert_eq!(p.step(trip), PhaseAction::BeginSafeStop);
        assert_eq!(p.mode(), SupervisorMode::SafeStop);
        // Another trip or an end request while stopping changes nothing.
        assert_eq!(p.step(trip), PhaseAction::Nothing);
        let held = PhaseInputs {
            plant_held_or_gone: true,
            ..at(20)
        };
        assert_eq!(p.step(held), PhaseAction::BeginShutdown);
        assert_eq!(
            p,
            Phase::ShuttingDown {
                since_ns: 20,
                killed: false
            }
        );
    }

    #[test]
    fn a_safe_stop_that_never_holds_shuts_down_after_its_wait() {
        let mut p = Phase::SafeStopping { since_ns: 0 };
        assert_eq!(p.step(at(2 * S)), PhaseAction::Nothing);
        assert_eq!(p.step(at(2 * S + 1)), PhaseAction::BeginShutdown);
    }

    #[test]
    fn an_end_request_shuts_down_and_slow_children_are_killed() {
        let mut p = Phase::Running;
        let end = PhaseInputs {
            end_requested: true,
            ..at(5)
        };
        assert_eq!(p.step(end), PhaseAction::BeginShutdown);
        assert_eq!(p.mode(), SupervisorMode::Shutdown);
        assert_eq!(p.step(at(3 * S)), PhaseAction::Nothing);
        assert_eq!(p.step(at(3 * S + 6)), PhaseAction::KillChildren);
        // Killed once: a child that cannot die at once (its CPU held) is not killed every tick.
        assert_eq!(p.step(at(3 * S + 7)), PhaseAction::Nothing);
        let gone = PhaseInputs {
            children_gone: true,
            ..at(3 * S + 7)
        };
        assert_eq!(p.step(gone), PhaseAction::Done);
    }

    #[test]
    fn a_trip_wins_over_an_end_request_in_the_same_tick() {
        let mut p = Phase::Running;
        let both = PhaseInputs {
            tripped: true,
            end_requested: true,
            ..at(5)
        };
        assert_eq!(p.step(both), PhaseAction::BeginSafeStop);
    }
}
