//! Starting the stack: the run's private directory and its files, the supervisor's node and ports under
//! the start-up watchdog, and the children one after another in the process table's order, each ready
//! before the next (a child restarted on its death is started again when it dies in start-up).

pub mod children;
pub mod isolate;
pub mod launcher;
pub(crate) mod run_dir;
pub mod shield;
mod watchdog;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use ipc_types::{MONITOR_PERIOD_NS, PerProcess, RunId, SupervisorMode};
use robot_config::processes::{OnHang, spec, start_order};
use robot_config::units::{ms_to_ns, ms_to_ticks};
use robot_config::{Config, Process};
use rt::clock::monotonic_ns;
use rt::ipc::IpcError;

use crate::launch::launcher::Binaries;
use crate::output::ReportError;
use crate::output::dir::ReportDir;
use crate::stack::hang_limits;
use crate::stack::health::ChildHealth;
use crate::stack::ports::{Ports, drain_heartbeats};
use children::Children;
use launcher::ChildLaunch;
use run_dir::{RunDir, RunDirError};
use watchdog::Watchdog;

/// What failed in starting the children or the supervisor's own threads.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error(
        "cannot find the {binary} binary at {path} (build every binary with `cargo build \
         --release --workspace`, or point --bin-dir at the directory that holds them)"
    )]
    MissingBinary { binary: &'static str, path: String },
    #[error("locating the supervisor's own executable: {0}")]
    OwnExecutable(std::io::Error),
    #[error("startup failed: starting {binary}: {cause}")]
    Spawn {
        binary: &'static str,
        cause: std::io::Error,
    },
    #[error("startup failed: {binary} exited during start-up ({status}); see its message above")]
    ExitedAtStart {
        binary: &'static str,
        status: std::process::ExitStatus,
    },
    #[error("startup failed: {binary} did not report ready within {ms} ms")]
    NotReady { binary: &'static str, ms: u32 },
    #[error(
        "startup failed: {binary} sent no heartbeat for {silent_ms} ms during start-up (stopped or \
         hung; limit {limit_ms} ms){}", waiting.map_or(String::new(), |w| format!(", while {w} waited for it"))
    )]
    HungAtStart {
        binary: &'static str,
        silent_ms: u64,
        limit_ms: u64,
        waiting: Option<&'static str>,
    },
    #[error("starting the {0} thread: {1}")]
    Thread(&'static str, std::io::Error),
    #[error("the restart thread ended")]
    RestartThreadGone,
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Descriptors a run of the supervisor holds at most besides the live view's: its iceoryx2 node and
/// ports, the children's pidfds and pipes, the report's and the recording's files, the timers, with
/// room for an estimator restart and the report's own writes at the end (a run holds about 60).
pub const RUN_DESCRIPTORS: u64 = 256;

/// Descriptors the live view holds at most with `max_clients`: its listener, that many clients
/// served and as many in their handshake.
pub fn live_descriptors(max_clients: usize) -> u64 {
    1 + 2 * max_clients as u64
}

/// Raises the soft descriptor limit to the hard one, and checks that what is left covers `needed`
/// (a run and its live view): refused otherwise, before anything starts, saying how to raise it.
pub fn reserve_descriptors(needed: u64) -> Result<(), TooFewDescriptors> {
    let Some(limit) = rt::sys::raise_descriptor_limit() else {
        return Ok(());
    };
    let open = rt::sys::open_descriptors();
    let free = limit.saturating_sub(open);
    if free >= needed {
        return Ok(());
    }
    Err(TooFewDescriptors {
        limit,
        open,
        free,
        needed,
    })
}

/// Why a child could not be started again after arming, small and `Copy` (the monitor passes it
/// on without allocating): the system's error, or the restart thread gone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpawnFailure {
    /// fork or exec failed with this errno (EMFILE: no descriptor left, ENOENT: no binary).
    Os(i32),
    /// Failed with an error of this kind, without an errno.
    Kind(std::io::ErrorKind),
    /// The restart thread is gone: nothing can be started any more.
    ThreadGone,
}

impl SpawnFailure {
    pub fn of(e: &LaunchError) -> SpawnFailure {
        match e {
            LaunchError::Spawn { cause, .. } => cause
                .raw_os_error()
                .map_or(SpawnFailure::Kind(cause.kind()), SpawnFailure::Os),
            LaunchError::RestartThreadGone => SpawnFailure::ThreadGone,
            _ => SpawnFailure::Kind(std::io::ErrorKind::Other),
        }
    }
}

impl std::fmt::Display for SpawnFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SpawnFailure::Os(errno) => write!(f, "{}", std::io::Error::from_raw_os_error(*errno)),
            SpawnFailure::Kind(k) => write!(f, "{k}"),
            SpawnFailure::ThreadGone => f.write_str("the restart thread ended"),
        }
    }
}

/// A started stack, ready to arm: its directory, the supervisor's node and ports, the children.
pub(crate) struct Stack {
    pub(crate) dir: RunDir,
    pub(crate) node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    pub(crate) ports: Ports,
    pub(crate) children: Children,
    pub(crate) health: PerProcess<ChildHealth>,
    pub(crate) launch: ChildLaunch,
}

/// What starting the stack takes of the run's options.
pub(crate) struct StartOptions<'a> {
    pub(crate) cfg: &'a Config,
    pub(crate) prefix: &'a ipc_types::RunPrefix,
    /// Cleared of an earlier run's files; the run's config.toml is written there.
    pub(crate) report: &'a ReportDir,
    pub(crate) bins: &'a Binaries,
    pub(crate) no_rt: bool,
}

/// How starting the stack failed.
#[derive(Debug)]
pub(crate) enum StartFailure {
    /// Refused before any process started.
    Refused(Refusal),
    /// Interrupted (Ctrl-C, TERM) during the start-up: everything started was stopped.
    Interrupted,
    Launch(LaunchError),
    Ipc(IpcError),
}

/// Everything before arming: the run's files, the supervisor's node and ports (under the start-up
/// watchdog), the children one after another, each ready before the next.
pub(crate) fn start_stack(
    opts: &StartOptions,
    interrupted: &AtomicBool,
) -> Result<Stack, StartFailure> {
    let cfg = opts.cfg;
    let (dir, launch) = prepare_run(opts).map_err(StartFailure::Refused)?;
    let run_id = dir.run.clone();
    let (node, mut ports) = open_ports(cfg, &dir).map_err(StartFailure::Launch)?;
    let mut children = Children::new();
    let mut health = PerProcess::from_fn(|p| ChildHealth::started(hang_limits(cfg, p)));
    let mut startup = Startup {
        launch: &launch,
        children: &mut children,
        ports: &mut ports,
        health: &mut health,
        cfg,
        interrupted,
        started: PerProcess::from_fn(|_| false),
        restarts: PerProcess::from_fn(|_| 0),
    };
    for p in start_order() {
        if robot_config::processes::is_started(cfg, p) {
            startup.start_child(p)?;
        }
    }
    // iceoryx2 files the children created.
    rt::ipc::restrict_run_files(&run_id).map_err(StartFailure::Ipc)?;
    // Discard what was published before arming.
    ports.discard_pending();
    Ok(Stack {
        dir,
        node,
        ports,
        children,
        health,
        launch,
    })
}

/// The supervisor's node and ports; no iceoryx2 call may hold the supervisor beyond the start-up
/// timeout (the watchdog removes the run's files and ends it).
fn open_ports(
    cfg: &Config,
    dir: &RunDir,
) -> Result<
    (
        iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
        Ports,
    ),
    LaunchError,
> {
    let (wd_run, wd_path) = (dir.run.clone(), dir.path.clone());
    let watchdog = Watchdog::arm(
        Duration::from_millis(cfg.safety.startup_timeout_ms as u64),
        "creating the supervisor's iceoryx2 node and ports",
        move || {
            rt::ipc::remove_run_files(&wd_run, &wd_path);
        },
    )
    .map_err(|e| LaunchError::Thread("start-up watchdog", e))?;
    let ipc_cfg = rt::ipc::ipc_config(&dir.run, &dir.path)?;
    let node = rt::ipc::create_node(&ipc_cfg, "supervisor")?;
    rt::ipc::restrict_run_files(&dir.run)?;
    let ports = Ports::open(&node, &dir.run, cfg.timing.period_ns())?;
    drop(watchdog);
    Ok((node, ports))
}

/// Why a run was refused before any process started.
#[derive(Debug, thiserror::Error)]
pub enum Refusal {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Report(#[from] ReportError),
    #[error("drawing the run's random id: {0}")]
    Random(std::io::Error),
    #[error(
        "faults.inject: a steal needs a real-time run (its SCHED_FIFO 99 busy loop stands for the \
         hypervisor): drop --no-rt and realtime.enabled = false"
    )]
    StealNeedsRealTime,
    #[error("faults.inject: steal of {0}")]
    Steal(#[source] rt::steal::StealError),
}

/// Too few descriptors left for a run: refused before anything starts.
#[derive(Debug, thiserror::Error)]
#[error(
    "the descriptor limit (RLIMIT_NOFILE, soft and hard) is {limit} with {open} open: {free} left, \
     and a run needs {needed} (its restarts, its report and the live view's clients); raise it \
     (ulimit -n, or LimitNOFILE= of a systemd unit)"
)]
pub struct TooFewDescriptors {
    pub limit: u64,
    pub open: u64,
    pub free: u64,
    pub needed: u64,
}

/// Before anything starts: stale runs cleaned (refused when a run of this prefix is active), a fresh
/// run id whose files nobody created first, the run's private directory with the config the
/// children read, and the earlier run's files in the report directory removed.
fn prepare_run(opts: &StartOptions) -> Result<(RunDir, ChildLaunch), Refusal> {
    let root = rt::ipc::private_root()?;
    let prefix_lock = run_dir::PrefixLock::take(&root.path, opts.prefix)?;
    let locks = run_dir::sweep_prefix_locks(&root.path);
    if locks > 0 {
        rt::debug!("supervisor: debug: removed {locks} prefix lock(s) of killed runs");
    }
    let mut swept = run_dir::sweep(&root.path, opts.prefix)?;
    let mut roots = 0;
    for (path, _lock) in rt::ipc::stale_fallback_roots(&std::env::temp_dir()) {
        if let Ok(s) = run_dir::sweep(&path, opts.prefix) {
            swept.stale_runs += s.stale_runs;
            swept.killed += s.killed;
            roots += std::fs::remove_dir_all(&path).is_ok() as usize;
        }
    }
    if swept.stale_runs > 0 || roots > 0 {
        rt::say!(
            "supervisor: cleaned {} stale run(s) of earlier supervisors ({} leftover processes \
             ended, {roots} fallback director(ies) removed)",
            swept.stale_runs,
            swept.killed
        );
    }
    let nonce = rt::sys::random_u64().map_err(Refusal::Random)? as u32;
    let run = RunId::new(opts.prefix.clone(), nonce);
    rt::ipc::check_fresh(&run)?;
    let dir = RunDir::create(root, run, prefix_lock)?;
    let toml = opts.cfg.to_toml();
    let config_file = dir.write_config(&toml)?;
    opts.report.clear_run_files()?;
    // The report's copy is for a reader: every field with its documentation, unit and range, as
    // `print-config` prints them (it parses back to the same config; the children read `toml`).
    let commented = opts.cfg.to_commented_toml();
    opts.report.write("config.toml", commented.as_bytes())?;
    let launch = ChildLaunch {
        exe: opts.bins.exe.clone(),
        run_id: dir.run.to_string(),
        config_file,
        ipc_root: dir.path.clone(),
        no_rt: opts.no_rt,
        record: dir.processes_path(),
        report_dir: Some(opts.report.path().to_path_buf()),
    };
    Ok((dir, launch))
}

/// What starting the children works on.
struct Startup<'a> {
    launch: &'a ChildLaunch,
    children: &'a mut Children,
    ports: &'a mut Ports,
    health: &'a mut PerProcess<ChildHealth>,
    cfg: &'a Config,
    interrupted: &'a AtomicBool,
    /// Which children this start-up has spawned, and how often each was started again.
    started: PerProcess<bool>,
    restarts: PerProcess<u32>,
}

impl Startup<'_> {
    /// Starts one child and waits, publishing Standby, until it and every child started before it
    /// are ready. Every started child is watched meanwhile, not only the one starting: one that exits
    /// (an estimator that dies while the controller starts) is started again when its death is a
    /// restart (the process table), within the restart budget; otherwise the start-up fails naming
    /// it.
    fn start_child(&mut self, p: Process) -> Result<(), StartFailure> {
        self.spawn(p)?;
        let timeout_ns = ms_to_ns(self.cfg.safety.startup_timeout_ms);
        let mut deadline = monotonic_ns() + timeout_ns;
        loop {
            let now = monotonic_ns();
            self.ports.publish(SupervisorMode::Standby, false, now);
            // Each pass is one tick of the start-up's judgment of silence, as the monitor's are.
            for (_, h) in self.health.iter_mut() {
                h.tick();
            }
            drain_heartbeats(self.ports, self.health, |_, _| {});
            let waiting = Process::ALL
                .into_iter()
                .find(|&q| self.started[q] && !self.health[q].is_ready());
            let Some(waiting) = waiting else {
                return Ok(());
            };
            self.judge_silence(waiting)?;
            for q in Process::ALL {
                if let Some(status) = self.started[q].then(|| self.children.reap(q)).flatten() {
                    self.start_again(q, status)?;
                    deadline = deadline.max(monotonic_ns() + timeout_ns);
                }
            }
            if self.interrupted.load(Ordering::SeqCst) {
                // Every started child hears Shutdown, then the children are killed when dropped.
                self.ports.publish(SupervisorMode::Shutdown, false, now);
                return Err(StartFailure::Interrupted);
            }
            if now > deadline {
                let (binary, ms) = (waiting.binary(), self.cfg.safety.startup_timeout_ms);
                return Err(StartFailure::Launch(LaunchError::NotReady { binary, ms }));
            }
            rt::clock::sleep_until_ns(now + MONITOR_PERIOD_NS);
        }
    }

    /// A started child that heartbeated, then went silent for its hang limit (at least the longest
    /// stall of one CPU: the start-up is not pinned with the loops), is handled by its process
    /// table policy: killed, and started again when it dies (the estimator); the start-up's
    /// failure otherwise. Named either way, with the child that `waiting` for it, if another: a
    /// stopped estimator holds the controller, which waits for its profile.
    fn judge_silence(&mut self, waiting: Process) -> Result<(), StartFailure> {
        let floor = ms_to_ticks(self.cfg.safety.estimator_hang_timeout_ms, MONITOR_PERIOD_NS);
        for q in Process::ALL {
            let h = &self.health[q];
            let limit = h.limits.hung_ticks.max(floor);
            if !self.started[q] || !h.watched || h.last.is_none() || h.heartbeat.ticks < limit {
                continue;
            }
            let ms = |t: u64| t * MONITOR_PERIOD_NS / 1_000_000;
            let (silent_ms, limit_ms) = (ms(h.heartbeat.ticks), ms(limit));
            let by = (waiting != q).then(|| waiting.binary());
            if spec(q).policy.on_hang != OnHang::Kill {
                return Err(StartFailure::Launch(LaunchError::HungAtStart {
                    binary: q.binary(),
                    silent_ms,
                    limit_ms,
                    waiting: by,
                }));
            }
            rt::say!(
                "supervisor: {} sent no heartbeat for {silent_ms} ms during start-up (stopped or \
                 hung; limit {limit_ms} ms){}: killed as hung",
                q.binary(),
                by.map_or(String::new(), |w| format!(", while {w} waited for it"))
            );
            self.children.signal(q, rt::sys::SIGKILL);
            // Its death, once reaped, is the start-up's to handle (a restart within the budget).
            self.health[q].watched = false;
        }
        Ok(())
    }

    fn spawn(&mut self, p: Process) -> Result<(), StartFailure> {
        let child = self.launch.spawn(p).map_err(StartFailure::Launch)?;
        self.children.set(p, child);
        self.health[p] = ChildHealth::started(hang_limits(self.cfg, p));
        self.started[p] = true;
        Ok(())
    }

    /// `q` exited during the start-up with `status`: started again when its death is a restart and
    /// its budget allows, the start-up's failure otherwise.
    fn start_again(
        &mut self,
        q: Process,
        status: std::process::ExitStatus,
    ) -> Result<(), StartFailure> {
        let restart = spec(q).policy.on_death.restart();
        let budget = restart.map_or(0, |r| r.budget.max(&self.cfg.safety));
        if self.restarts[q] >= budget
            && restart.is_some_and(|r| r.exhausted == robot_config::processes::Exhausted::RunOn)
        {
            // Nothing of the run depends on it (the bridge): the run starts without it.
            rt::say!(
                "supervisor: {} exited during start-up ({status}) after {} restarts: the run goes \
                 on without it",
                q.binary(),
                self.restarts[q]
            );
            self.started[q] = false;
            return Ok(());
        }
        if self.restarts[q] >= budget {
            let binary = q.binary();
            return Err(StartFailure::Launch(LaunchError::ExitedAtStart {
                binary,
                status,
            }));
        }
        self.restarts[q] += 1;
        rt::say!(
            "supervisor: {} exited during start-up ({status}); starting it again",
            q.binary()
        );
        self.spawn(q)
    }
}
