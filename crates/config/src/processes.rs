//! The process table: one row per child process, holding every fact about it that the rest of the
//! stack needs and that is not a configured number: what its death, its hang and its supervisor's
//! silence mean (its failure policy, as data), which of the configured limits makes it hung, whether
//! it shares the control CPU, which services it publishes and reads, which processes must be ready
//! before it starts, and where the recording shows it. Its name and binary are the `Process` enum's;
//! its priority, CPU and phase are the config's, per [`Loop`] (`Realtime::priority`, `Realtime::cpu`,
//! `Timing::phase_ns`). Adding a process: docs/DESIGN.md, "Adding a process".

use ipc_types::{Loop, PerProcess, Process, Service};

use crate::Safety;

/// What a child's death means to the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnDeath {
    /// A safe stop (`PlantDied`, `ControllerDied`): the run cannot go on without it.
    SafeStop,
    /// Started again from its last estimates, at most `safety.estimator_max_restarts` times within
    /// `safety.estimator_restart_window_s` (then a safe stop); also when it dies during start-up.
    Restart,
    /// Nothing: its exit is reported, the run goes on without it (a process nothing depends on, such as
    /// a logger).
    Ignore,
}

/// What the supervisor does with a hung child (silent for its hang limit of monitor ticks).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnHang {
    /// A safe stop (`ChildHung`).
    SafeStop,
    /// Killed, then its death is handled ([`OnDeath`]).
    Kill,
}

/// What a child does when its supervisor's heartbeat is silent for the heartbeat timeout of the child's
/// own loop ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnSupervisorSilence {
    /// It ends its run (the plant after braking and holding the robot).
    End,
    /// It runs on; only the supervisor's word (Shutdown) or death ends it.
    RunOn,
}

/// What a child does when its supervisor's process dies, once it runs (before, it dies with it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnSupervisorDeath {
    /// It is killed with it (`PR_SET_PDEATHSIG` SIGKILL).
    Dies,
    /// It is woken (SIGCONT, even when stopped), sees at its next tick that it was orphaned, and ends
    /// its run itself: the plant, which brakes and holds the robot first, as a drive would.
    EndsItself,
}

/// A process's failure policy: what its death, its hang, its supervisor's silence and its
/// supervisor's death mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FailurePolicy {
    pub on_death: OnDeath,
    pub on_hang: OnHang,
    pub on_supervisor_silence: OnSupervisorSilence,
    pub on_supervisor_death: OnSupervisorDeath,
}

/// The hang limit of a process: which field of [`Safety`] it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HangLimit {
    /// `safety.child_heartbeat_timeout_ms`: for the loops on the monitor's CPU.
    ChildHeartbeat,
    /// `safety.estimator_hang_timeout_ms`: longer than any stall of one CPU.
    Estimator,
}

impl HangLimit {
    pub fn ms(self, s: &Safety) -> u32 {
        match self {
            HangLimit::ChildHeartbeat => s.child_heartbeat_timeout_ms,
            HangLimit::Estimator => s.estimator_hang_timeout_ms,
        }
    }
}

/// One port of a process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Port {
    Publishes(Service),
    Reads(Service),
    /// Notifies the event of the service's name.
    Notifies(Service),
    /// Waits on the event of the service's name.
    Listens(Service),
}

/// Everything the stack knows of one child process, but its configured numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProcessSpec {
    pub process: Process,
    pub policy: FailurePolicy,
    pub hang_limit: HangLimit,
    /// Whether its output is watched for a hang besides its heartbeat (the plant's states).
    pub output_watched: bool,
    /// Whether it runs on the control CPU, with the loops it judges or is judged by within the 75 ms
    /// timeouts (`Realtime::auto_placement`).
    pub on_control_cpu: bool,
    pub ports: &'static [Port],
    /// The processes that must be ready before it starts (the controller needs a profile).
    pub starts_after: &'static [Process],
    /// The recording's channel of what it publishes.
    pub topic: &'static str,
}

use Port::*;
use Service::*;

/// The process table.
pub const PROCESSES: PerProcess<ProcessSpec> = PerProcess([
    ProcessSpec {
        process: Process::Plant,
        policy: FailurePolicy {
            on_death: OnDeath::SafeStop,
            on_hang: OnHang::SafeStop,
            on_supervisor_silence: OnSupervisorSilence::End,
            on_supervisor_death: OnSupervisorDeath::EndsItself,
        },
        hang_limit: HangLimit::ChildHeartbeat,
        output_watched: true,
        on_control_cpu: true,
        ports: &[
            Publishes(PlantState),
            Notifies(PlantState),
            Reads(ControlCommand),
            Reads(SupervisorCommand),
            Publishes(Heartbeat(Process::Plant)),
        ],
        starts_after: &[],
        topic: "/plant/state",
    },
    ProcessSpec {
        process: Process::Controller,
        policy: FailurePolicy {
            on_death: OnDeath::SafeStop,
            on_hang: OnHang::SafeStop,
            on_supervisor_silence: OnSupervisorSilence::End,
            on_supervisor_death: OnSupervisorDeath::Dies,
        },
        hang_limit: HangLimit::ChildHeartbeat,
        output_watched: false,
        on_control_cpu: true,
        ports: &[
            Reads(PlantState),
            Listens(PlantState),
            Reads(ImpedanceProfile),
            Publishes(ControlCommand),
            Reads(SupervisorCommand),
            Publishes(Heartbeat(Process::Controller)),
        ],
        starts_after: &[Process::Estimator],
        topic: "/controller/command",
    },
    ProcessSpec {
        process: Process::Estimator,
        policy: FailurePolicy {
            on_death: OnDeath::Restart,
            on_hang: OnHang::Kill,
            on_supervisor_silence: OnSupervisorSilence::RunOn,
            on_supervisor_death: OnSupervisorDeath::Dies,
        },
        hang_limit: HangLimit::Estimator,
        output_watched: false,
        on_control_cpu: false,
        ports: &[
            Reads(PlantState),
            Publishes(ImpedanceProfile),
            Reads(SupervisorCommand),
            Publishes(Heartbeat(Process::Estimator)),
        ],
        starts_after: &[],
        topic: "/estimator/impedance",
    },
]);

/// Ports a process opened that its row does not declare, and ports its row declares that it did not
/// open: a child is held to its row at start-up (`rt::task::run`), so the table's ports are what
/// really runs.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "{} does not open its row's ports of the process table (crates/config/src/processes.rs): \
     opened but not declared {undeclared:?}, declared but not opened {unopened:?}",
    process.binary()
)]
pub struct PortMismatch {
    pub process: Process,
    pub undeclared: Vec<Port>,
    pub unopened: Vec<Port>,
}

/// Whether `opened`, the ports process `p` opened, are exactly its row's (as sets).
pub fn check_ports(p: Process, opened: &[Port]) -> Result<(), PortMismatch> {
    let row = spec(p).ports;
    let undeclared: Vec<Port> = opened
        .iter()
        .filter(|o| !row.contains(o))
        .copied()
        .collect();
    let unopened: Vec<Port> = row
        .iter()
        .filter(|r| !opened.contains(r))
        .copied()
        .collect();
    if undeclared.is_empty() && unopened.is_empty() {
        Ok(())
    } else {
        Err(PortMismatch {
            process: p,
            undeclared,
            unopened,
        })
    }
}

/// The row of `p`.
pub fn spec(p: Process) -> &'static ProcessSpec {
    &PROCESSES[p]
}

/// Whether a loop runs on the control CPU (the supervisor's monitor does: it judges the plant and the
/// controller within 75 ms).
pub fn on_control_cpu(l: Loop) -> bool {
    l.process().is_none_or(|p| spec(p).on_control_cpu)
}

/// The order the supervisor starts the children in: each after those it needs, else in table order.
pub fn start_order() -> Vec<Process> {
    let mut order: Vec<Process> = Vec::with_capacity(Process::COUNT);
    while order.len() < Process::COUNT {
        let next = Process::ALL
            .into_iter()
            .find(|p| !order.contains(p) && spec(*p).starts_after.iter().all(|a| order.contains(a)))
            .expect("the process table's start dependencies have no cycle (checked by a test)");
        order.push(next);
    }
    order
}
