//! What every child process does the same way: its command line, config loading, real-time set-up,
//! shutdown flag, iceoryx2 node, heartbeat to the supervisor, and the supervisor's word and heartbeat.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, anyhow};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::{
    ChildState, EndCause, Heartbeat, Process, RunId, SupervisorCommand, SupervisorMode, Versioned,
};
use robot_config::Config;
use robot_config::units::ms_to_ns;

use crate::clock::monotonic_ns;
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
}

impl ChildArgs {
    /// The long option of each field, in order: the one spelling of the child command line.
    pub const OPTIONS: [&'static str; 4] = ["--run-id", "--config", "--ipc-root", "--no-rt"];

    /// These arguments as a command line (what the supervisor passes to a child).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let [run_id, config, ipc_root, no_rt] = Self::OPTIONS;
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
        v
    }
}

/// A child's start-up result: everything its loop needs.
pub struct Child {
    pub who: Process,
    pub cfg: Config,
    pub run: RunId,
    pub node: Node<ipc::Service>,
    pub rt: RtStatus,
    /// Set by SIGTERM (SIGINT is ignored: see [`Child::start`]).
    pub stop: Arc<AtomicBool>,
    pub heartbeat: HeartbeatPublisher,
    pub supervisor: SupervisorLink,
}

impl Child {
    /// Parses nothing (the binary's clap does); loads the config, sets up real time with the given
    /// priority, the signal flag and the node. Errors name what failed.
    pub fn start(
        who: Process,
        args: &ChildArgs,
        priority: impl Fn(&Config) -> (u8, Option<usize>),
    ) -> Result<Child> {
        let name = who.name().to_string();
        let cfg = match &args.config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading config {}", p.display()))?;
                Config::from_preset_and_toml(
                    robot_config::Preset::Default,
                    &text,
                    &p.display().to_string(),
                )?
            }
            None => Config::default(),
        };
        let run = RunId::parse(&args.run_id).map_err(|e| anyhow!(e))?;
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
            .context("installing the SIGTERM handler")?;
        // A terminal's Ctrl-C reaches the whole process group; it is the supervisor's to handle (it
        // stops the robot in order), so the children ignore SIGINT. SIGTERM still stops them.
        crate::sys::ignore_sigint();
        let (prio, cpu) = priority(&cfg);
        let rt = make_realtime(&name, cfg.realtime.enabled && !args.no_rt, prio, cpu);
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
            stop,
            heartbeat,
            supervisor,
        })
    }

    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Whether this child's run ends now, and why: SIGTERM, the supervisor's Shutdown, its death, or
    /// another protocol version; and its silence for the heartbeat timeout when `on` says this child
    /// ends on it (the estimator does not: the robot's safety is the plant's, and the supervisor's
    /// death ends it anyway). The one stop condition of every child loop.
    pub fn end_cause(
        &self,
        view: &SupervisorView,
        health: LinkHealth,
        on: EndsOn,
    ) -> Option<EndCause> {
        if self.stop_requested() {
            return Some(EndCause::Terminated);
        }
        match health {
            LinkHealth::Orphaned => return Some(EndCause::Orphaned),
            LinkHealth::Incompatible => return Some(EndCause::ProtocolMismatch),
            LinkHealth::Lost if on == EndsOn::SupervisorSilence => {
                return Some(EndCause::SupervisorLost);
            }
            _ => {}
        }
        (view.mode == SupervisorMode::Shutdown).then_some(EndCause::Shutdown)
    }

    /// The last heartbeat, saying why the child ends (always sent).
    pub fn last_beat(&mut self, iterations: u64, overruns: u64, cause: EndCause) {
        let silent = self.supervisor.view.silent_ns;
        self.heartbeat
            .last_beat(iterations, overruns, cause, silent);
    }

    /// Waits, heartbeating, until the supervisor says Run (`Ok`), or the run ends first (`Err`, why:
    /// Shutdown or SafeStop, a signal, the supervisor's heartbeat lost within the start-up
    /// allowance). `ready` is called every 2 ms and says whether this child is ready to run.
    pub fn standby(&mut self, mut ready: impl FnMut(&mut Self) -> bool) -> Result<(), EndCause> {
        loop {
            let now = monotonic_ns();
            let (view, health) = self.supervisor.poll(STANDBY_PERIOD_NS);
            let safe_stop = (view.mode == SupervisorMode::SafeStop).then_some(EndCause::Shutdown);
            if let Some(cause) = self
                .end_cause(&view, health, EndsOn::SupervisorSilence)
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

/// Whether a child ends its run when its supervisor goes silent (it always ends when the supervisor is
/// gone, says Shutdown, or speaks another protocol).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EndsOn {
    /// Silent for the heartbeat timeout of this child's own loop ticks: the controller (the plant
    /// brakes on it, and decides itself).
    SupervisorSilence,
    /// Only on the supervisor's word or death: the estimator, which is not safety-critical and has
    /// nothing to protect; a supervisor that comes back finds it running.
    SupervisorWordOrDeath,
}

/// The period of a child's stand-by loop, ns.
const STANDBY_PERIOD_NS: u64 = 2_000_000;

/// The child's heartbeat to the supervisor.
pub struct HeartbeatPublisher {
    publisher: Publisher<ipc::Service, Heartbeat, ()>,
    msg: Heartbeat,
    last_ns: u64,
}

/// A child heartbeats at most this often, and at least this often while its loop runs (the first
/// iteration after a stall beats at once). The contract of `ipc_types::Heartbeat`.
pub const HEARTBEAT_PERIOD_NS: u64 = ipc_types::HEARTBEAT_PERIOD_NS;

impl HeartbeatPublisher {
    fn new(node: &Node<ipc::Service>, run: &RunId, who: Process, rt: RtStatus) -> Result<Self> {
        let svc = crate::ipc::pubsub::<Heartbeat>(node, &run.heartbeat(who))?;
        let publisher = svc
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("heartbeat publisher: {e:?}"))?;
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
    /// Loop time this child executed since the newest supervisor message, ns: the sum of the
    /// `advance_ns` of every poll without one (never wall-clock time, so a stall of the whole machine
    /// does not count).
    pub silent_ns: u64,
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

/// Receives the supervisor's mode and heartbeat.
pub struct SupervisorLink {
    subscriber: Subscriber<ipc::Service, SupervisorCommand, ()>,
    view: SupervisorView,
    heard: bool,
    timeout_ns: u64,
    startup_ns: u64,
    incompatible: bool,
    /// The supervisor's pid when this child started.
    parent: i32,
}

impl SupervisorLink {
    fn new(node: &Node<ipc::Service>, run: &RunId, cfg: &Config) -> Result<Self> {
        let svc = crate::ipc::pubsub::<SupervisorCommand>(node, &run.supervisor_command())?;
        let subscriber = svc
            .subscriber_builder()
            .buffer_size(16)
            .create()
            .map_err(|e| anyhow!("supervisor subscriber: {e:?}"))?;
        Ok(SupervisorLink {
            subscriber,
            view: SupervisorView {
                mode: SupervisorMode::Standby,
                inject_nan_command: false,
                silent_ns: 0,
                armed_ns: 0,
            },
            heard: false,
            timeout_ns: ms_to_ns(cfg.safety.heartbeat_timeout_ms),
            startup_ns: 3 * ms_to_ns(cfg.safety.startup_timeout_ms),
            incompatible: false,
            parent: crate::sys::parent_pid(),
        })
    }

    /// Drains the supervisor's messages (newest wins; SafeStop and Shutdown are latched). `advance_ns`
    /// is the loop time this call stands for: the caller's period times the ticks it executed since
    /// the last poll. The link is lost once `heartbeat_timeout_ms` of such time passed without a new
    /// message, however long the machine itself was stalled.
    /// The supervisor's arming instant as last heard (0 before it armed).
    pub fn armed_ns(&self) -> u64 {
        self.view.armed_ns
    }

    pub fn poll(&mut self, advance_ns: u64) -> (SupervisorView, LinkHealth) {
        let mut fresh = false;
        while let Some(m) = crate::ipc::receive(&self.subscriber) {
            if m.check_version().is_err() {
                self.incompatible = true;
                continue;
            }
            fresh = true;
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
        if fresh {
            self.heard = true;
            self.view.silent_ns = 0;
        } else {
            self.view.silent_ns = self.view.silent_ns.saturating_add(advance_ns);
        }
        // Until the supervisor says Run nothing moves, and arming (threads, locking memory) may keep
        // it silent for a while on a loaded machine: the start-up allowance holds until then. (Its
        // death is seen at once anyway: `Orphaned`.)
        let limit = if self.heard && self.view.mode != SupervisorMode::Standby {
            self.timeout_ns
        } else {
            self.startup_ns
        };
        let health = if crate::sys::parent_pid() != self.parent {
            LinkHealth::Orphaned
        } else if self.incompatible {
            LinkHealth::Incompatible
        } else if self.view.silent_ns >= limit {
            LinkHealth::Lost
        } else {
            LinkHealth::Alive
        };
        (self.view, health)
    }
}

/// Runs a child's `main`: prints the error chain and exits 1 on failure.
pub fn exit_on_error(who: &str, r: Result<()>) -> std::process::ExitCode {
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            crate::say!("{who}: error: {e:#}");
            std::process::ExitCode::from(1)
        }
    }
}

/// The command-line contract every child binary keeps, checked by each child's `tests/cli.rs`:
/// `--help` names every shared option, a missing `--prefix` is a usage error (exit 2), and an
/// unreadable config is refused naming its path (exit 1).
pub fn check_cli_contract(bin: &str) {
    use std::process::Command;
    let out = Command::new(bin)
        .arg("--help")
        .output()
        .expect("running --help");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for opt in ChildArgs::OPTIONS {
        assert!(text.contains(opt), "{opt} missing from --help:\n{text}");
    }
    let out = Command::new(bin)
        .output()
        .expect("running without arguments");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--run-id"));
    let out = Command::new(bin)
        .args([
            "--run-id",
            "cli_test_00000000",
            "--ipc-root",
            "/nonexistent",
            "--config",
            "/nonexistent/x.toml",
        ])
        .output()
        .expect("running with a missing config");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml"));
}

#[cfg(test)]
mod args_tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        child: ChildArgs,
    }

    #[test]
    fn the_command_line_round_trips_through_the_parser() {
        let a = ChildArgs {
            run_id: "run_1_0000abcd".into(),
            config: Some(PathBuf::from("/run/x/config.toml")),
            ipc_root: PathBuf::from("/tmp/robot-stack-0/run_1"),
            no_rt: true,
        };
        let mut argv = vec![std::ffi::OsString::from("child")];
        argv.extend(a.to_args());
        let b = Cli::parse_from(argv).child;
        assert_eq!(
            (b.run_id, b.config, b.ipc_root, b.no_rt),
            (a.run_id, a.config, a.ipc_root, a.no_rt)
        );
    }
}
