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
    /// Started again, as its [`Restart`] says: from where it resumes, while its budget lasts (then a
    /// safe stop); also when it dies during start-up.
    Restart(Restart),
    /// Nothing: its exit is reported, the run goes on without it (a process nothing depends on, such as
    /// a logger).
    Ignore,
}

impl OnDeath {
    /// Its restart, when its death is one.
    pub fn restart(self) -> Option<Restart> {
        match self {
            OnDeath::Restart(r) => Some(r),
            OnDeath::SafeStop | OnDeath::Ignore => None,
        }
    }
}

/// A process's restart, as data: its budget, what the new process resumes from, and what its budget
/// spent means.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Restart {
    pub budget: RestartLimit,
    pub resume: Resume,
    pub exhausted: Exhausted,
}

/// What a process's restart budget spent means to the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exhausted {
    /// A safe stop (`RestartsExhausted`): the run cannot go on without it for long (the estimator).
    SafeStop,
    /// The run goes on without it, and says so (the bridge: nothing on the robot depends on it).
    RunOn,
}

/// When a process is started at all.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Started {
    /// Every run.
    Always,
    /// When the config's `[fleet]` is on (`fleet.enabled`, or `supervisor run --zenoh`).
    WithFleet,
}

/// The restart budget of a process: which fields of [`Safety`] it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RestartLimit {
    /// `safety.estimator_max_restarts` within `safety.estimator_restart_window_s`.
    Estimator,
    /// `safety.bridge_max_restarts` within `safety.bridge_restart_window_s`.
    Bridge,
}

impl RestartLimit {
    /// The restarts allowed within [`Self::window_s`].
    pub fn max(self, s: &Safety) -> u32 {
        match self {
            RestartLimit::Estimator => s.estimator_max_restarts,
            RestartLimit::Bridge => s.bridge_max_restarts,
        }
    }

    /// The sliding window of the budget, s.
    pub fn window_s(self, s: &Safety) -> f64 {
        match self {
            RestartLimit::Estimator => s.estimator_restart_window_s,
            RestartLimit::Bridge => s.bridge_restart_window_s,
        }
    }
}

/// What a restarted process resumes from: what the supervisor adds to every child's options on its
/// command line (`rt::child::ResumePoint`). Its task says which it supports (`rt::task::Task::RESUMES`,
/// none by default): a row that asks for another does not build ([`supports_restart`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resume {
    /// Nothing: it starts as it did at first.
    Afresh,
    /// The newest estimates the supervisor received (`--resume-estimate K_X,K_Y,D_X,D_Y`), so the
    /// controller's impedance does not jump back to the initial one.
    LastEstimate,
}

impl Resume {
    /// In words, after "restarting <binary>".
    pub fn describe(self) -> &'static str {
        match self {
            Resume::Afresh => "afresh",
            Resume::LastEstimate => "from its last estimates",
        }
    }
}

/// Whether a task that supports the resumes `task` can be restarted as its `row` says (a row with no
/// restart asks for nothing). Const: `rt::task::run` asserts it for each task when it is compiled, so a
/// row that marks a process Restart from what its task does not support does not build.
pub const fn supports_restart(row: &ProcessSpec, task: &[Resume]) -> bool {
    let OnDeath::Restart(r) = row.policy.on_death else {
        return true;
    };
    let mut i = 0;
    while i < task.len() {
        if task[i] as u8 == r.resume as u8 {
            return true;
        }
        i += 1;
    }
    false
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
    /// `safety.estimator_hang_timeout_ms`: longer than any stall of one CPU (the estimator, the
    /// bridge: the loops off the control CPU).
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
    /// Whether this run starts it.
    pub started: Started,
    /// Whether it goes on after the run's end, until the supervisor has written the report and
    /// `fleet.linger_s` passed (then TERM): the bridge, which answers for the report meanwhile. The
    /// shutdown does not wait for it.
    pub outlasts_run: bool,
    /// Whether it asks for SCHED_FIFO (at `realtime.<loop>_priority`) and mlockall; a process that
    /// does not runs at normal priority (SCHED_OTHER, below every real-time loop), unlocked.
    pub real_time: bool,
    pub policy: FailurePolicy,
    pub hang_limit: HangLimit,
    /// Whether its output is watched for a hang besides its heartbeat (the plant's states).
    pub output_watched: bool,
    /// Whether it wakes on its own absolute deadlines and its messages carry the deadline and the
    /// wake-up, so the supervisor sees its lateness (a source of the stall classifier); the controller
    /// is woken by the plant's states and has no clock of its own.
    pub own_clock: bool,
    /// Whether it runs on the control CPU, with the loops it judges or is judged by within the 75 ms
    /// timeouts (`Realtime::auto_placement`).
    pub on_control_cpu: bool,
    pub ports: &'static [Port],
    /// The processes that must be ready before it starts (the controller needs a profile).
    pub starts_after: &'static [Process],
    /// The loops whose priority must be above its own (validated: `realtime.*_priority`): the plant
    /// preempts the controller, the controller every judge and slower loop, so that no judge and no
    /// slow estimate ever delays a command.
    pub preempted_by: &'static [Loop],
    /// The recording's (and the live view's) channel of what it publishes (None: it publishes nothing
    /// but its heartbeats), and of its heartbeats. The rows with a channel come first.
    pub topic: Option<&'static str>,
    pub heartbeat_topic: &'static str,
}

/// The services the supervisor itself publishes (its word and heartbeat, from the monitor; its
/// status and events, from the report thread).
pub const SUPERVISOR_PUBLISHES: &[Service] = &[
    Service::SupervisorCommand,
    Service::SupervisorStatus,
    Service::SupervisorEvents,
];

/// The loops whose priority must be above the supervisor's monitor's: it judges the others, and must
/// never delay a command.
pub const MONITOR_PREEMPTED_BY: &[Loop] = &[Loop::Controller];

/// Every (higher, lower) pair of loops whose priorities the config must order, from the table.
pub fn priority_order() -> Vec<(Loop, Loop)> {
    Loop::ALL
        .into_iter()
        .flat_map(|low| {
            let above = low
                .process()
                .map_or(MONITOR_PREEMPTED_BY, |p| spec(p).preempted_by);
            above.iter().map(move |high| (*high, low))
        })
        .collect()
}

/// The loops whose lateness the supervisor sees (the stall classifier's sources), in loop order: each
/// process with its own clock, and the monitor.
pub const STALL_SOURCES: [Loop; stall_source_count()] = stall_sources();

const fn is_stall_source(i: usize) -> bool {
    i >= Process::COUNT || PROCESSES.0[i].own_clock
}

const fn stall_source_count() -> usize {
    let (mut n, mut i) = (0, 0);
    while i < Loop::COUNT {
        if is_stall_source(i) {
            n += 1;
        }
        i += 1;
    }
    n
}

const fn stall_sources() -> [Loop; stall_source_count()] {
    let mut s = [Loop::Monitor; stall_source_count()];
    let (mut n, mut i) = (0, 0);
    while i < Loop::COUNT {
        if is_stall_source(i) {
            s[n] = Loop::ALL[i];
            n += 1;
        }
        i += 1;
    }
    s
}

/// The recording's channel of the supervisor's status (once a second).
pub const STATUS_TOPIC: &str = "/supervisor/status";
/// The recording's channel of the supervisor's events (`foxglove.Log`).
pub const EVENTS_TOPIC: &str = "/supervisor/events";
/// The recording's channel of the robot in 3D (`foxglove.SceneUpdate`, at `supervisor run --scene-hz`).
pub const SCENE_TOPIC: &str = "/robot/scene";
/// The recording's channel of the robot's frames (`foxglove.FrameTransform`: world -> base -> end
/// effector).
pub const TF_TOPIC: &str = "/robot/tf";
/// The recording's attachment of the run's config, the TOML text every child read (what a replay
/// runs the cores with).
pub const CONFIG_ATTACHMENT: &str = "config.toml";
/// The recording's attachment of the run's report, at its end: report.json as it stood when the
/// recording closed, the same but for `recording.bytes` (the file's size without this attachment
/// and the summary) and `recording.complete` and `recording.error` (which only the closed file knows).
pub const REPORT_ATTACHMENT: &str = "report.json";
/// The name of the recording's metadata record: the program that recorded it, the preset, the run.
pub const RECORDING_METADATA: &str = "robot-stack";
/// The name of the recording's metadata records of the events a replay compares (the safe stop, the
/// data triggers' warnings, the phases): each event's fields as text, and its `log_time`.
pub const EVENT_METADATA: &str = "robot-stack/event";

/// The process whose data or heartbeat channel `topic` is (`false`: its data, `true`: its heartbeats).
pub fn of_topic(topic: &str) -> Option<(Process, bool)> {
    Process::ALL.into_iter().find_map(|p| {
        let row = spec(p);
        (row.topic == Some(topic))
            .then_some((p, false))
            .or((row.heartbeat_topic == topic).then_some((p, true)))
    })
}

impl ProcessSpec {
    /// Whether it publishes anything besides its heartbeat (the first of which, after a restart,
    /// ends its degraded window).
    pub fn publishes_output(&self) -> bool {
        let beat = Service::Heartbeat(self.process);
        (self.ports.iter()).any(|port| matches!(port, Port::Publishes(s) if *s != beat))
    }
}

use Port::*;
use Service::*;

/// The process table.
pub const PROCESSES: PerProcess<ProcessSpec> = PerProcess([
    ProcessSpec {
        process: Process::Plant,
        started: Started::Always,
        outlasts_run: false,
        real_time: true,
        policy: FailurePolicy {
            on_death: OnDeath::SafeStop,
            on_hang: OnHang::SafeStop,
            on_supervisor_silence: OnSupervisorSilence::End,
            on_supervisor_death: OnSupervisorDeath::EndsItself,
        },
        hang_limit: HangLimit::ChildHeartbeat,
        output_watched: true,
        own_clock: true,
        on_control_cpu: true,
        ports: &[
            Publishes(PlantState),
            Notifies(PlantState),
            Reads(ControlCommand),
            Reads(SupervisorCommand),
            Publishes(Heartbeat(Process::Plant)),
        ],
        starts_after: &[],
        preempted_by: &[],
        topic: Some("/plant/state"),
        heartbeat_topic: "/heartbeats/plant",
    },
    ProcessSpec {
        process: Process::Controller,
        started: Started::Always,
        outlasts_run: false,
        real_time: true,
        policy: FailurePolicy {
            on_death: OnDeath::SafeStop,
            on_hang: OnHang::SafeStop,
            on_supervisor_silence: OnSupervisorSilence::End,
            on_supervisor_death: OnSupervisorDeath::Dies,
        },
        hang_limit: HangLimit::ChildHeartbeat,
        output_watched: false,
        own_clock: false,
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
        preempted_by: &[Loop::Plant],
        topic: Some("/controller/command"),
        heartbeat_topic: "/heartbeats/controller",
    },
    ProcessSpec {
        process: Process::Estimator,
        started: Started::Always,
        outlasts_run: false,
        real_time: true,
        policy: FailurePolicy {
            on_death: OnDeath::Restart(Restart {
                budget: RestartLimit::Estimator,
                resume: Resume::LastEstimate,
                exhausted: Exhausted::SafeStop,
            }),
            on_hang: OnHang::Kill,
            on_supervisor_silence: OnSupervisorSilence::RunOn,
            on_supervisor_death: OnSupervisorDeath::Dies,
        },
        hang_limit: HangLimit::Estimator,
        output_watched: false,
        own_clock: true,
        on_control_cpu: false,
        ports: &[
            Reads(PlantState),
            Publishes(ImpedanceProfile),
            Reads(SupervisorCommand),
            Publishes(Heartbeat(Process::Estimator)),
        ],
        starts_after: &[],
        preempted_by: &[Loop::Controller],
        topic: Some("/estimator/impedance"),
        heartbeat_topic: "/heartbeats/estimator",
    },
    ProcessSpec {
        process: Process::Bridge,
        started: Started::WithFleet,
        outlasts_run: true,
        real_time: false,
        policy: FailurePolicy {
            on_death: OnDeath::Restart(Restart {
                budget: RestartLimit::Bridge,
                resume: Resume::Afresh,
                exhausted: Exhausted::RunOn,
            }),
            on_hang: OnHang::Kill,
            on_supervisor_silence: OnSupervisorSilence::RunOn,
            on_supervisor_death: OnSupervisorDeath::Dies,
        },
        hang_limit: HangLimit::Estimator,
        output_watched: false,
        own_clock: false,
        on_control_cpu: false,
        ports: &[
            Reads(PlantState),
            Reads(ControlCommand),
            Reads(ImpedanceProfile),
            Reads(SupervisorStatus),
            Reads(SupervisorEvents),
            Reads(Heartbeat(Process::Plant)),
            Reads(Heartbeat(Process::Controller)),
            Reads(Heartbeat(Process::Estimator)),
            Reads(SupervisorCommand),
            Publishes(Heartbeat(Process::Bridge)),
        ],
        starts_after: &[Process::Controller],
        preempted_by: &[],
        topic: None,
        heartbeat_topic: "/heartbeats/bridge",
    },
]);

impl Started {
    /// Whether a run of `cfg` starts it.
    pub fn by(self, cfg: &crate::Config) -> bool {
        match self {
            Started::Always => true,
            Started::WithFleet => cfg.fleet.enabled,
        }
    }
}

/// Whether a run of `cfg` starts process `p`.
pub fn is_started(cfg: &crate::Config, p: Process) -> bool {
    spec(p).started.by(cfg)
}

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

/// The row of `p` (const, for the compile-time checks).
pub const fn spec(p: Process) -> &'static ProcessSpec {
    &PROCESSES.0[p as usize]
}

/// Whether a loop runs on the control CPU (the supervisor's monitor does: it judges the plant and the
/// controller within 75 ms).
pub fn on_control_cpu(l: Loop) -> bool {
    l.process().is_none_or(|p| spec(p).on_control_cpu)
}

/// Whether a loop asks for SCHED_FIFO and mlockall (the monitor does; the bridge does not).
pub fn asks_real_time(l: Loop) -> bool {
    l.process().is_none_or(|p| spec(p).real_time)
}

/// Whether a loop wakes on its own absolute deadlines (the monitor does): its phase is configured
/// and its lateness seen ([`STALL_SOURCES`]).
pub fn on_its_own_clock(l: Loop) -> bool {
    l.process().is_none_or(|p| spec(p).own_clock)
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
