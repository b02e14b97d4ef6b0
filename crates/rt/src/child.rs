//! What every child process does the same way: its command line, config loading, real-time set-up,
//! shutdown flag, iceoryx2 node, heartbeat to the supervisor, and the supervisor's word and heartbeat.
//! The loop around them is [`crate::task`].

use std::path::PathBuf;

use iceoryx2::prelude::*;
use ipc_types::{
    ChildState, EndCause, Heartbeat, Loop, Process, RunId, SupervisorCommand, SupervisorMode,
    Versioned,
};
use robot_config::Config;
use robot_config::processes::{OnSupervisorSilence, Resume, spec};
use robot_config::silence::Silence;

use crate::clock::monotonic_ns;
use crate::ipc::IpcError;
use crate::priority::{RtStatus, make_realtime};

/// The command line every child takes (the supervisor passes it; users rarely do).
#[derive(clap::Args, Debug, Clone)]
pub struct ChildArgs {
    /// The run's id, `<prefix>_<8 hex digits>` (service names and iceoryx2 files).
    #[arg(long)]
    pub run_id: String,
    /// The run's full configuration as TOML (the supervisor writes it into the run's private
    /// directory); the defaults when absent.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The run's private iceoryx2 root directory.
    #[arg(long)]
    pub ipc_root: PathBuf,
    /// Do not ask for SCHED_FIFO or mlockall.
    #[arg(long)]
    pub no_rt: bool,
    /// The run's report directory (the bridge answers queries for its report.json and its runs).
    #[arg(long)]
    pub report_dir: Option<PathBuf>,
}

impl ChildArgs {
    /// The long option of each field, in order: the one spelling of the child command line.
    pub const OPTIONS: [&'static str; 5] = [
        "--run-id",
        "--config",
        "--ipc-root",
        "--no-rt",
        "--report-dir",
    ];

    /// These arguments as a command line (what the supervisor passes to a child).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let [run_id, config, ipc_root, no_rt, report_dir] = Self::OPTIONS;
        let mut v: Vec<std::ffi::OsString> = vec![run_id.into(), self.run_id.clone().into()];
        if let Some(c) = &self.config {
            v.push(config.into());
            v.push(c.clone().into());
        }
        v.push(ipc_root.into());
        v.push(self.ipc_root.clone().into());
        if self.no_rt {
            v.push(no_rt.into());
        }
        if let Some(d) = &self.report_dir {
            v.push(report_dir.into());
            v.push(d.clone().into());
        }
        v
    }
}

impl AsRef<ChildArgs> for ChildArgs {
    fn as_ref(&self) -> &ChildArgs {
        self
    }
}

/// The estimates a restarted estimator starts from: stiffness (k_x, k_y) and damping (d_x, d_y),
/// written `k_x,k_y,d_x,d_y`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResumeEstimate {
    pub stiffness: [f64; 2],
    pub damping: [f64; 2],
}

/// Text that is not four finite numbers `k_x,k_y,d_x,d_y`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("expected four finite numbers k_x,k_y,d_x,d_y, got '{0}'")]
pub struct BadEstimate(pub String);

impl std::str::FromStr for ResumeEstimate {
    type Err = BadEstimate;
    fn from_str(s: &str) -> Result<Self, BadEstimate> {
        let bad = || BadEstimate(s.to_string());
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad())?;
        match v.as_slice() {
            [a, b, c, d] if v.iter().all(|x| x.is_finite()) => Ok(ResumeEstimate {
                stiffness: [*a, *b],
                damping: [*c, *d],
            }),
            _ => Err(bad()),
        }
    }
}

impl std::fmt::Display for ResumeEstimate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ([a, b], [c, d]) = (self.stiffness, self.damping);
        write!(f, "{a},{b},{c},{d}")
    }
}

/// The estimator's command line: every child's, and where a restart resumes from. Declared once: the
/// supervisor writes it with [`EstimatorArgs::to_args`], the estimator parses it.
#[derive(clap::Args, Debug, Clone)]
pub struct EstimatorArgs {
    #[command(flatten)]
    pub child: ChildArgs,
    /// Start from these estimates `k_x,k_y,d_x,d_y` (the supervisor passes the last ones on a restart);
    /// clipped into the bounds.
    #[arg(long, value_name = "K_X,K_Y,D_X,D_Y")]
    pub resume_estimate: Option<ResumeEstimate>,
}

impl AsRef<ChildArgs> for EstimatorArgs {
    fn as_ref(&self) -> &ChildArgs {
        &self.child
    }
}

impl EstimatorArgs {
    pub const RESUME_ESTIMATE: &'static str = "--resume-estimate";

    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let mut v = self.child.to_args();
        if let Some(r) = &self.resume_estimate {
            v.push(Self::RESUME_ESTIMATE.into());
            v.push(r.to_string().into());
        }
        v
    }
}

/// What a restart passes a child besides every child's options: its row's [`Resume`], filled in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ResumePoint {
    Afresh,
    /// The newest estimates (`--resume-estimate`).
    Estimate(ResumeEstimate),
}

impl ResumePoint {
    /// The kind of its row's restart.
    pub fn kind(&self) -> Resume {
        match self {
            ResumePoint::Afresh => Resume::Afresh,
            ResumePoint::Estimate(_) => Resume::LastEstimate,
        }
    }

    /// The command line of a child restarted from here: `child`'s options and this point's.
    pub fn args(&self, child: ChildArgs) -> Vec<std::ffi::OsString> {
        match self {
            ResumePoint::Afresh => child.to_args(),
            ResumePoint::Estimate(e) => EstimatorArgs {
                child,
                resume_estimate: Some(*e),
            }
            .to_args(),
        }
    }
}

/// What failed when a child started.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("reading config {path}: {cause}")]
    ReadConfig {
        path: String,
        #[source]
        cause: std::io::Error,
    },
    #[error(transparent)]
    Config(#[from] robot_config::LoadError),
    #[error("--run-id: {0}")]
    RunId(#[source] ipc_types::NameError),
    #[error("installing the SIGTERM handler: {0}")]
    Signal(#[source] std::io::Error),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Ports(#[from] robot_config::processes::PortMismatch),

    #[error("opened a port of {0}, a service the process table does not know")]
    UnknownService(String),
}

/// A child's start-up result: everything its loop needs.
pub struct Child {
    pub who: Process,
    pub cfg: Config,
    pub run: RunId,
    pub node: Node<ipc::Service>,
    pub rt: RtStatus,
    /// SIGTERM, and whether the run ends on it (SIGINT is ignored: see [`Child::start`]).
    pub term: crate::termination::Termination,
    pub heartbeat: HeartbeatPublisher,
    pub supervisor: SupervisorLink,
}

impl Child {
    /// Parses nothing (the binary's clap does); loads the config, sets up real time with the loop's
    /// priority and CPU, the signal flag and the node. Errors name what failed.
    pub fn start(who: Process, args: &ChildArgs) -> Result<Child, StartError> {
        let name = who.name().to_string();
        let cfg = match &args.config {
            Some(p) => {
                let text =
                    robot_config::untrusted::read_text(p, robot_config::untrusted::CONFIG_LIMIT)
                        .map_err(|cause| StartError::ReadConfig {
                            path: p.display().to_string(),
                            cause,
                        })?;
                let origin = p.display().to_string();
                Config::from_preset_and_toml(robot_config::Preset::Default, &text, &origin)?
            }
            None => Config::default(),
        };
        let run = RunId::parse(&args.run_id).map_err(StartError::RunId)?;
        // A TERM from outside waits for the supervisor's word as long as its heartbeat may be missed.
        let grace_ns = robot_config::units::ms_to_ns(cfg.safety.heartbeat_timeout_ms);
        let term =
            crate::termination::Termination::install(grace_ns).map_err(StartError::Signal)?;
        // A terminal's Ctrl-C (or its Ctrl-\, a hang-up, a user's USR1/USR2) reaches the whole process
        // group; it is the supervisor's to handle (it stops the robot in order, the plant braking
        // first), so the children ignore them. SIGTERM still stops a child (the plant brakes first),
        // once the supervisor had the time to order the stop itself: see `termination`.
        crate::sys::ignore_group_signals();
        let l = Loop::of(who);
        // A process whose row is not real-time (the bridge) has no priority: pinned, never FIFO.
        let priority = cfg.realtime.priority(l).filter(|_| spec(who).real_time);
        let rt = make_realtime(
            &name,
            cfg.realtime.enabled && !args.no_rt && priority.is_some(),
            priority.unwrap_or(0),
            cfg.realtime.cpu(l),
        );
        crate::debug!(
            "{}: debug: run {run}, config {}, SCHED_FIFO {}, memory locked {}, CPU {}",
            who.binary(),
            args.config
                .as_ref()
                .map_or("(the defaults)".into(), |p| p.display().to_string()),
            if rt.fifo {
                priority.map_or(0, i32::from)
            } else {
                0
            },
            rt.mlocked,
            cfg.realtime.cpu(l).map_or("any".into(), |c| c.to_string())
        );
        let ipc_cfg = crate::ipc::ipc_config(&run, &args.ipc_root)?;
        let node = crate::ipc::create_node(&ipc_cfg, &name)?;
        let heartbeat = HeartbeatPublisher::new(&node, &run, who, rt)?;
        let supervisor = SupervisorLink::new(&node, &run, &cfg)?;
        Ok(Child {
            who,
            cfg,
            run,
            node,
            rt,
            term,
            heartbeat,
            supervisor,
        })
    }

    /// Whether the run ends on SIGTERM (see [`crate::termination`]).
    pub fn stop_requested(&self) -> bool {
        self.term.due()
    }

    /// Whether this child's run ends now, and why: SIGTERM, the supervisor's Shutdown, its death, or
    /// another protocol version; and its silence for the heartbeat timeout when the process table says
    /// this child ends on it. The one stop condition of every child loop.
    pub fn end_cause(
        &self,
        view: &SupervisorView,
        health: LinkHealth,
        on_silence: OnSupervisorSilence,
    ) -> Option<EndCause> {
        if self.stop_requested() {
            return Some(EndCause::Terminated);
        }
        match health {
            LinkHealth::Orphaned => return Some(EndCause::Orphaned),
            LinkHealth::Incompatible => return Some(EndCause::ProtocolMismatch),
            LinkHealth::Lost if on_silence == OnSupervisorSilence::End => {
                return Some(EndCause::SupervisorLost);
            }
            _ => {}
        }
        (view.mode == SupervisorMode::Shutdown).then_some(EndCause::Shutdown)
    }

    /// The last heartbeat, saying why the child ends (always sent).
    pub fn last_beat(&mut self, iterations: u64, overruns: u64, cause: EndCause) {
        let silent_ns = self.supervisor.silent_ns();
        self.heartbeat
            .last_beat(iterations, overruns, cause, silent_ns);
    }

    /// Waits, heartbeating, until the supervisor says Run (`Ok`), or the run ends first (`Err`, why:
    /// Shutdown or SafeStop, a signal, the supervisor's heartbeat lost within the start-up
    /// allowance). `ready` is called every 2 ms and says whether this child is ready to run.
    pub fn standby(&mut self, mut ready: impl FnMut(&mut Self) -> bool) -> Result<(), EndCause> {
        loop {
            let now = monotonic_ns();
            let (view, health) = self.supervisor.poll(1);
            self.term.poll(STANDBY_PERIOD_NS);
            let safe_stop = (view.mode == SupervisorMode::SafeStop).then_some(EndCause::Shutdown);
            if let Some(cause) = self
                .end_cause(&view, health, OnSupervisorSilence::End)
                .or(safe_stop)
            {
                return Err(cause);
            }
            let is_ready = ready(self);
            let state = if is_ready {
                ChildState::Ready
            } else {
                ChildState::Starting
            };
            self.heartbeat.beat(now, state, 0, 0, false);
            if is_ready && view.mode == SupervisorMode::Run {
                return Ok(());
            }
            crate::clock::sleep_until_ns(now + STANDBY_PERIOD_NS);
        }
    }
}

/// The period of a child's stand-by loop, ns.
pub const STANDBY_PERIOD_NS: u64 = 2_000_000;

/// The child's heartbeat to the supervisor.
pub struct HeartbeatPublisher {
    publisher: crate::ipc::Pub<Heartbeat>,
    msg: Heartbeat,
    last_ns: u64,
}

/// A child heartbeats at most this often, and at least this often while its loop runs (the first
/// iteration after a stall beats at once). The contract of `ipc_types::Heartbeat`.
pub const HEARTBEAT_PERIOD_NS: u64 = ipc_types::HEARTBEAT_PERIOD_NS;

impl HeartbeatPublisher {
    fn new(
        node: &Node<ipc::Service>,
        run: &RunId,
        who: Process,
        rt: RtStatus,
    ) -> Result<Self, IpcError> {
        let name = run.heartbeat(who);
        let publisher =
            crate::ipc::publisher::<Heartbeat>(node, &name, crate::ipc::MAX_SUBSCRIBER_BUFFER)?;
        let mut msg = Heartbeat::new(who);
        msg.fifo = rt.fifo as u8;
        msg.mlocked = rt.mlocked as u8;
        Ok(HeartbeatPublisher {
            publisher,
            msg,
            last_ns: 0,
        })
    }

    /// The last heartbeat of a child that is ending (always sent): why, and how long the supervisor
    /// had been silent, ns of this child's loop time.
    pub fn last_beat(&mut self, iterations: u64, overruns: u64, cause: EndCause, silent_ns: u64) {
        self.msg.end_cause = cause.wire();
        self.msg.supervisor_silent_ns = silent_ns;
        self.beat(
            monotonic_ns(),
            ChildState::Stopping,
            iterations,
            overruns,
            true,
        );
    }

    /// Sends a heartbeat when one is due (or `force`). Allocation-free; a failed send is not retried (the
    /// supervisor sees the gap as a late heartbeat).
    pub fn beat(
        &mut self,
        now: u64,
        state: ChildState,
        iterations: u64,
        overruns: u64,
        force: bool,
    ) {
        if !force && now.saturating_sub(self.last_ns) < HEARTBEAT_PERIOD_NS {
            return;
        }
        self.last_ns = now;
        self.msg.seq += 1;
        self.msg.stamp_ns = now;
        self.msg.state = state.wire();
        self.msg.iterations = iterations;
        self.msg.overruns = overruns;
        self.msg.hot_loop_allocations = crate::alloc_count::hot_allocations();
        self.msg.ipc_allocations = crate::alloc_count::ipc_allocations();
        crate::ipc::send(&self.publisher, self.msg);
    }
}

/// The supervisor's newest word as this child last saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupervisorView {
    pub mode: SupervisorMode,
    pub inject_nan_command: bool,
    /// This child's executed loop ticks since the newest supervisor message, against the heartbeat
    /// timeout in those ticks (never wall-clock time: a stall of the machine is one tick).
    pub silence: Silence,
    /// The supervisor's arming instant (0 before it armed): the origin of the deadline grid.
    pub armed_ns: u64,
}

/// What the supervisor's heartbeat says about the link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkHealth {
    /// Heard within the timeout (or still within the startup allowance).
    Alive,
    /// Silent for longer than the timeout: the supervisor is gone or hung.
    Lost,
    /// A message of another protocol version arrived.
    Incompatible,
    /// The supervisor process is gone: this child was handed to another parent (seen at once, by
    /// `getppid`, whatever the heartbeat says).
    Orphaned,
}

/// Receives the supervisor's mode and heartbeat, and judges its silence in the child's own loop ticks.
pub struct SupervisorLink {
    subscriber: crate::ipc::Sub<SupervisorCommand>,
    view: SupervisorView,
    /// The loop's period and the heartbeat timeout in its ticks, once the loop runs.
    run: Option<(u64, u64)>,
    heartbeat_timeout_ms: u32,
    /// The start-up allowance, in stand-by ticks.
    startup_ticks: u64,
    incompatible: bool,
    /// The supervisor's pid when this child started.
    parent: i32,
}

impl SupervisorLink {
    fn new(node: &Node<ipc::Service>, run: &RunId, cfg: &Config) -> Result<Self, IpcError> {
        let name = run.supervisor_command();
        let max = crate::ipc::MAX_SUBSCRIBER_BUFFER;
        let subscriber = crate::ipc::subscriber::<SupervisorCommand>(node, &name, max, 16)?;
        let startup = 3 * robot_config::units::ms_to_ns(cfg.safety.startup_timeout_ms);
        let startup_ticks = startup / STANDBY_PERIOD_NS;
        Ok(SupervisorLink {
            subscriber,
            view: SupervisorView {
                mode: SupervisorMode::Standby,
                inject_nan_command: false,
                silence: Silence::new(startup_ticks),
                armed_ns: 0,
            },
            run: None,
            heartbeat_timeout_ms: cfg.safety.heartbeat_timeout_ms,
            startup_ticks,
            incompatible: false,
            parent: crate::sys::parent_pid(),
        })
    }

    /// The loop begins, of period `period_ns`: from now on the supervisor is lost after
    /// `safety.heartbeat_timeout_ms` of its ticks (until the supervisor says Run, and while it is still
    /// silent, the start-up allowance holds: arming may keep it silent on a loaded machine).
    pub fn begin_loop(&mut self, period_ns: u64) {
        let limit = Silence::of_ms(self.heartbeat_timeout_ms, period_ns).limit;
        self.run = Some((period_ns, limit));
    }

    /// The supervisor's arming instant as last heard (0 before it armed).
    pub fn armed_ns(&self) -> u64 {
        self.view.armed_ns
    }

    /// The supervisor's silence in ns of this child's loop time.
    pub fn silent_ns(&self) -> u64 {
        self.view
            .silence
            .ticks
            .saturating_mul(self.loop_period_ns())
    }

    /// The period one executed tick of this child's loop stands for (its stand-by's before it).
    pub fn loop_period_ns(&self) -> u64 {
        self.run.map_or(STANDBY_PERIOD_NS, |(p, _)| p)
    }

    /// Drains the supervisor's messages (newest wins; SafeStop and Shutdown are latched). `ticks` is
    /// the loop time this call stands for, in the caller's executed ticks since the last poll.
    pub fn poll(&mut self, ticks: u64) -> (SupervisorView, LinkHealth) {
        let mut fresh = false;
        while let Some(m) = crate::ipc::receive(&self.subscriber) {
            if m.check_version().is_err() {
                self.incompatible = true;
                continue;
            }
            fresh = true;
            self.take(&m);
        }
        // Until the supervisor says Run nothing moves: the start-up allowance holds until then. (Its
        // death is seen at once anyway: `Orphaned`.)
        let limit = match self.run {
            Some((_, limit)) if self.view.mode != SupervisorMode::Standby => limit,
            _ => self.startup_ticks,
        };
        if fresh {
            self.view.silence.heard(limit);
        } else {
            self.view.silence.limit = limit;
            self.view.silence.pass(ticks);
        }
        let health = if crate::sys::parent_pid() != self.parent {
            LinkHealth::Orphaned
        } else if self.incompatible {
            LinkHealth::Incompatible
        } else if self.view.silence.is_over() {
            LinkHealth::Lost
        } else {
            LinkHealth::Alive
        };
        (self.view, health)
    }

    fn take(&mut self, m: &SupervisorCommand) {
        self.view.inject_nan_command = m.inject_nan_command != 0;
        if m.armed_ns != 0 {
            self.view.armed_ns = m.armed_ns;
        }
        if let Some(mode) = SupervisorMode::from_wire(m.mode) {
            // Latched modes never go back.
            let latched = matches!(
                self.view.mode,
                SupervisorMode::SafeStop | SupervisorMode::Shutdown
            );
            if !latched || mode == SupervisorMode::Shutdown {
                self.view.mode = mode;
            }
        }
    }
}

/// Runs a child's `main`: prints the error (it names what failed and why) and exits 1 on failure.
pub fn exit_on_error(who: &str, r: Result<(), StartError>) -> std::process::ExitCode {
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            crate::error!("{who}: error: {e}");
            std::process::ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod args_tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        est: EstimatorArgs,
    }

    #[test]
    fn the_command_line_round_trips_through_the_parser() {
        let a = EstimatorArgs {
            child: ChildArgs {
                run_id: "run_1_0000abcd".into(),
                config: Some(PathBuf::from("/run/x/config.toml")),
                ipc_root: PathBuf::from("/tmp/robot-stack-0/run_1"),
                no_rt: true,
                report_dir: None,
            },
            resume_estimate: Some(ResumeEstimate {
                stiffness: [0.8, 0.75],
                damping: [0.5, 0.125],
            }),
        };
        let mut argv = vec![std::ffi::OsString::from("child")];
        argv.extend(a.to_args());
        let b = Cli::parse_from(argv).est;
        assert_eq!(
            (
                b.child.run_id,
                b.child.config,
                b.child.ipc_root,
                b.child.no_rt
            ),
            (
                a.child.run_id,
                a.child.config,
                a.child.ipc_root,
                a.child.no_rt
            )
        );
        assert_eq!(b.resume_estimate, a.resume_estimate);
        for bad in ["1,2,3", "1,2,3,nan", "a,b,c,d"] {
            assert!(bad.parse::<ResumeEstimate>().is_err(), "{bad}");
        }
    }

    /// A restart's command line carries its resume point, which a child that does not support it
    /// (every child's options only: the plant's, the controller's) refuses.
    #[test]
    fn a_resume_point_reaches_the_estimator_and_is_refused_by_a_child_without_it() {
        #[derive(Parser)]
        struct Plain {
            #[command(flatten)]
            child: ChildArgs,
        }
        let child = ChildArgs {
            run_id: "run_1_0000abcd".into(),
            config: None,
            ipc_root: PathBuf::from("/tmp/x"),
            no_rt: false,
            report_dir: None,
        };
        let e = ResumeEstimate {
            stiffness: [1.0, 2.0],
            damping: [3.0, 4.0],
        };
        let line = |p: ResumePoint| std::iter::once("child".into()).chain(p.args(child.clone()));
        let parsed = Cli::try_parse_from(line(ResumePoint::Estimate(e))).unwrap();
        assert_eq!(parsed.est.resume_estimate, Some(e));
        let afresh = Cli::try_parse_from(line(ResumePoint::Afresh)).unwrap();
        assert_eq!(afresh.est.resume_estimate, None);
        assert!(Plain::try_parse_from(line(ResumePoint::Afresh)).is_ok());
        let refused = Plain::try_parse_from(line(ResumePoint::Estimate(e)));
        assert!(refused.is_err_and(|e| e.to_string().contains("--resume-estimate")));
    }
}
