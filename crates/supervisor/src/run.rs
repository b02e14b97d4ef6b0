//! `supervisor run`: start the children one after another, arm them, monitor every deadline at 1 kHz,
//! stop the robot in order (or safely), end the children, and report.

use std::cell::Cell;
use std::ops::ControlFlow;
use std::os::unix::fs::DirBuilderExt as _;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_types::{
    ChildState, ControlCommand, DriveMode, Heartbeat, ImpedanceProfile, PlantState, ProcessId,
    RunPrefix, StopReason, SupervisorCommand, SupervisorMode, Versioned,
};
use robot_config::{Config, FaultKind, Process};
use rt::clock::monotonic_ns;
use rt::ipc::pubsub;

use crate::launcher::ChildLaunch;
use crate::metrics::HistogramSet;
use crate::observer::Observer;
use crate::report::{
    Allocations, FaultRecord, IntervalLogs, Privileges, RealtimeReport, RestartRecord, RunReport,
    SafeStopRecord, percentiles, write_dump,
};
use crate::safety::Trip;

/// What `supervisor run` was asked to do.
pub struct RunOptions {
    pub cfg: Config,
    pub duration_s: f64,
    pub report_dir: PathBuf,
    pub prefix: RunPrefix,
    pub no_rt: bool,
    pub bin_dir: PathBuf,
}

const MONITOR_PERIOD_NS: u64 = 1_000_000;

/// The run's files (iceoryx2 root, shared memory); removed when dropped, whatever happened.
struct RunFiles {
    prefix: RunPrefix,
    root: PathBuf,
}

impl Drop for RunFiles {
    fn drop(&mut self) {
        rt::ipc::remove_run_files(&self.prefix, &self.root);
    }
}

/// Removes the files of earlier runs of this user whose supervisor is gone (SIGKILLed, crashed).
fn remove_stale_runs(base: &Path) -> usize {
    let mut n = 0;
    let Ok(rd) = std::fs::read_dir(base) else {
        return 0;
    };
    for e in rd.flatten() {
        let dir = e.path();
        let Some(name) = dir.file_name().and_then(|s| s.to_str()).map(str::to_string) else {
            continue;
        };
        let Ok(prefix) = RunPrefix::new(&name) else {
            continue;
        };
        let alive = std::fs::read_to_string(dir.join("supervisor.pid"))
            .ok()
            .and_then(|s| s.trim().parse::<i32>().ok())
            // SAFETY: signal 0 only checks that the process exists.
            .is_some_and(|pid| unsafe { libc::kill(pid, 0) } == 0);
        if !alive {
            n += rt::ipc::remove_run_files(&prefix, &dir);
        }
    }
    n
}

/// The children; any still alive when this is dropped is killed and reaped (no orphans). Each has a
/// pidfd, readable when it exits, so the monitor wakes at once.
struct Children {
    procs: [Option<Child>; 3],
    pidfds: Rc<[Cell<i32>; 3]>,
}

impl Children {
    fn new() -> Self {
        Children {
            procs: [None, None, None],
            pidfds: Rc::new([Cell::new(-1), Cell::new(-1), Cell::new(-1)]),
        }
    }
    fn set(&mut self, p: Process, c: Child) {
        // SAFETY: pidfd_open on our own child; -1 (no pidfd, older kernel) only loses the early wake.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, c.id() as libc::pid_t, 0) } as i32;
        self.close_pidfd(p);
        self.pidfds[p as usize].set(fd);
        self.procs[p as usize] = Some(c);
    }
    fn close_pidfd(&self, p: Process) {
        let fd = self.pidfds[p as usize].replace(-1);
        if fd >= 0 {
            // SAFETY: our own fd.
            unsafe { libc::close(fd) };
        }
    }
    fn pid(&self, p: Process) -> Option<i32> {
        self.procs[p as usize].as_ref().map(|c| c.id() as i32)
    }
    fn signal(&self, p: Process, sig: i32) {
        if let Some(pid) = self.pid(p) {
            // SAFETY: plain syscall on our own child.
            unsafe { libc::kill(pid, sig) };
        }
    }
    /// Reaps `p` if it exited: its exit status.
    fn reap(&mut self, p: Process) -> Option<std::process::ExitStatus> {
        let c = self.procs[p as usize].as_mut()?;
        match c.try_wait() {
            Ok(Some(st)) => {
                self.procs[p as usize] = None;
                self.close_pidfd(p);
                Some(st)
            }
            _ => None,
        }
    }
    fn all_gone(&self) -> bool {
        self.procs.iter().all(Option::is_none)
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for c in self.procs.iter_mut().flatten() {
            let _ = c.kill();
            let _ = c.wait();
        }
        for p in Process::ALL {
            self.close_pidfd(p);
        }
    }
}

/// The supervisor's iceoryx2 ports.
struct Ports {
    command: iceoryx2::port::publisher::Publisher<ipc::Service, SupervisorCommand, ()>,
    states: Subscriber<ipc::Service, PlantState, ()>,
    commands: Subscriber<ipc::Service, ControlCommand, ()>,
    profiles: Subscriber<ipc::Service, ImpedanceProfile, ()>,
    heartbeats: [Subscriber<ipc::Service, Heartbeat, ()>; 3],
    msg: SupervisorCommand,
}

impl Ports {
    fn open(node: &Node<ipc::Service>, prefix: &RunPrefix) -> Result<Ports> {
        let e = |what: &str| {
            let what = what.to_string();
            move |err: &dyn std::fmt::Debug| anyhow!("{what}: {err:?}")
        };
        let sub_err = e("subscriber");
        let command = pubsub::<SupervisorCommand>(node, &prefix.supervisor_command())?
            .publisher_builder()
            .create()
            .map_err(|x| e("supervisor publisher")(&x))?;
        let big = rt::ipc::MAX_SUBSCRIBER_BUFFER;
        let states = pubsub::<PlantState>(node, &prefix.plant_state())?
            .subscriber_builder()
            .buffer_size(big)
            .create()
            .map_err(|x| sub_err(&x))?;
        let commands = pubsub::<ControlCommand>(node, &prefix.control_command())?
            .subscriber_builder()
            .buffer_size(big)
            .create()
            .map_err(|x| sub_err(&x))?;
        let profiles = pubsub::<ImpedanceProfile>(node, &prefix.impedance_profile())?
            .subscriber_builder()
            .buffer_size(16)
            .create()
            .map_err(|x| sub_err(&x))?;
        let hb = |p: ProcessId| -> Result<Subscriber<ipc::Service, Heartbeat, ()>> {
            pubsub::<Heartbeat>(node, &prefix.heartbeat(p))?
                .subscriber_builder()
                .buffer_size(16)
                .create()
                .map_err(|x| anyhow!("heartbeat subscriber: {x:?}"))
        };
        Ok(Ports {
            command,
            states,
            commands,
            profiles,
            heartbeats: [
                hb(ProcessId::Plant)?,
                hb(ProcessId::Controller)?,
                hb(ProcessId::Estimator)?,
            ],
            msg: SupervisorCommand::new(SupervisorMode::Standby, 0, 0),
        })
    }

    fn publish(&mut self, mode: SupervisorMode, inject_nan: bool, now: u64) {
        self.msg.mode = mode.wire();
        self.msg.inject_nan_command = inject_nan as u8;
        self.msg.seq += 1;
        self.msg.stamp_ns = now;
        rt::ipc::send(&self.command, self.msg);
    }
}

/// A child's newest heartbeat, and when it is due again.
#[derive(Clone, Copy, Debug)]
struct ChildHealth {
    last: Option<Heartbeat>,
    deadline_ns: u64,
}

/// Messages to the report thread (it polls; the monitor never blocks on it).
enum ToReporter {
    Status(Status),
    Interval(Box<HistogramSet>),
}

#[derive(Clone, Copy, Debug)]
struct Status {
    armed_s: f64,
    states: u64,
    worst_wake_ns: u64,
    worst_wake_so_far_ns: u64,
    missed: u64,
    k_hat: [f64; 2],
    d_hat: [f64; 2],
    w: [f64; 2],
}

fn reporter(
    rx: Receiver<ToReporter>,
    empty: SyncSender<Box<HistogramSet>>,
    base_ns: u64,
) -> IntervalLogs {
    let mut logs = IntervalLogs::new(base_ns);
    loop {
        match rx.try_recv() {
            Ok(ToReporter::Status(s)) => eprintln!(
                "[{:6.1} s] rate {:4} Hz  missed {:3}  worst wake {:7.1} us (so far {:7.1} us)  k_hat [{:.3}, {:.3}]  d_hat [{:.3}, {:.3}]  W [{:.3}, {:.3}]",
                s.armed_s,
                s.states,
                s.missed,
                s.worst_wake_ns as f64 / 1e3,
                s.worst_wake_so_far_ns as f64 / 1e3,
                s.k_hat[0],
                s.k_hat[1],
                s.d_hat[0],
                s.d_hat[1],
                s.w[0],
                s.w[1]
            ),
            Ok(ToReporter::Interval(mut set)) => {
                logs.append(&set);
                set.reset();
                let _ = empty.try_send(set);
            }
            Err(TryRecvError::Empty) => std::thread::sleep(std::time::Duration::from_millis(20)),
            Err(TryRecvError::Disconnected) => return logs,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Running,
    SafeStopping { since_ns: u64 },
    ShuttingDown { since_ns: u64 },
}

struct SafeStop {
    trip: Trip,
    at_ns: u64,
    onset_ns: Option<u64>,
}

/// Runs the stack; the report says how it ended (exit code 0 or 3). Errors are internal (exit 1).
pub fn run(opts: RunOptions, interrupted: Arc<AtomicBool>) -> Result<RunReport> {
    let cfg = &opts.cfg;
    let prefix = &opts.prefix;
    let base = rt::ipc::private_root()?;
    let stale = remove_stale_runs(&base);
    if stale > 0 {
        eprintln!("supervisor: removed {stale} stale iceoryx2 resources of earlier runs");
    }
    let run_root = base.join(prefix.as_str());
    if run_root.exists() {
        bail!(
            "a run with prefix '{prefix}' is active ({}); choose another --prefix",
            run_root.display()
        );
    }
    std::fs::DirBuilder::new()
        .mode(0o700)
        .create(&run_root)
        .context("creating the run directory")?;
    let files = RunFiles {
        prefix: prefix.clone(),
        root: run_root.clone(),
    };
    std::fs::write(
        run_root.join("supervisor.pid"),
        std::process::id().to_string(),
    )?;
    std::fs::create_dir_all(&opts.report_dir)
        .with_context(|| format!("creating report directory {}", opts.report_dir.display()))?;
    let config_file = opts.report_dir.join("config.toml");
    std::fs::write(&config_file, cfg.to_toml()).context("writing config.toml")?;

    let ipc_root = run_root.clone();
    let ipc_cfg = rt::ipc::ipc_config(prefix, &ipc_root)?;
    let node = rt::ipc::create_node(&ipc_cfg, "supervisor")?;
    let mut ports = Ports::open(&node, prefix)?;
    let launch = ChildLaunch {
        bin_dir: &opts.bin_dir,
        prefix: prefix.as_str(),
        config_file: &config_file,
        ipc_root: &ipc_root,
        no_rt: opts.no_rt,
    };
    let mut children = Children::new();
    let startup_ns = cfg.safety.startup_timeout_ms as u64 * 1_000_000;
    let hb_timeout_ns = cfg.safety.child_heartbeat_timeout_ms as u64 * 1_000_000;
    let mut health = [ChildHealth {
        last: None,
        deadline_ns: u64::MAX,
    }; 3];

    // Start the children one after another, each ready before the next.
    for p in [Process::Plant, Process::Estimator, Process::Controller] {
        let child = launch
            .spawn(p)
            .map_err(|e| anyhow!("startup failed: {e:#}"))?;
        children.set(p, child);
        let deadline = monotonic_ns() + startup_ns;
        loop {
            let now = monotonic_ns();
            ports.publish(SupervisorMode::Standby, false, now);
            drain_heartbeats(&ports, &mut health, now, hb_timeout_ns);
            if health[p as usize]
                .last
                .is_some_and(|h| h.state == ChildState::Ready.wire())
            {
                break;
            }
            if let Some(st) = children.reap(p) {
                bail!(
                    "startup failed: {} exited during start-up ({st}); see its message above",
                    p.binary()
                );
            }
            if interrupted.load(Ordering::SeqCst) {
                bail!("interrupted during start-up");
            }
            if now > deadline {
                bail!(
                    "startup failed: {} did not report ready within {} ms",
                    p.binary(),
                    cfg.safety.startup_timeout_ms
                );
            }
            rt::clock::sleep_until_ns(now + MONITOR_PERIOD_NS);
        }
    }
    // Discard what was published before arming.
    while let Ok(Some(_)) = ports.states.receive() {}
    while let Ok(Some(_)) = ports.commands.receive() {}
    while let Ok(Some(_)) = ports.profiles.receive() {}

    let rt_status = rt::priority::make_realtime(
        "supervisor",
        cfg.realtime.enabled && !opts.no_rt,
        cfg.realtime.monitor_priority,
        None,
    );
    let mut obs = Observer::new(cfg);
    let (to_rep, rep_rx) = sync_channel::<ToReporter>(64);
    let (empty_tx, empty_rx) = sync_channel::<Box<HistogramSet>>(4);
    for _ in 0..2 {
        empty_tx
            .send(Box::new(HistogramSet::new()))
            .expect("channel open");
    }
    let armed_ns = monotonic_ns();
    let rep_thread = std::thread::Builder::new()
        .name("report".into())
        // Memory is locked: keep the stack small, it is all resident.
        .stack_size(256 * 1024)
        .spawn(move || reporter(rep_rx, empty_tx, armed_ns))?;
    obs.interval.start_ns = armed_ns;
    for h in health.iter_mut() {
        h.deadline_ns = armed_ns + startup_ns;
    }

    let mut faults: Vec<(u64, robot_config::Fault, bool)> = cfg
        .faults
        .inject
        .iter()
        .map(|f| (armed_ns + (f.at_s * 1e9) as u64, f.clone(), false))
        .collect();
    faults.sort_by_key(|f| f.0);
    let mut fault_records = Vec::new();
    let mut inject_nan = false;
    let mut phase = Phase::Running;
    let mut mode = SupervisorMode::Run;
    let mut safe_stop: Option<SafeStop> = None;
    let mut outcome = "completed";
    let end_ns = armed_ns + (opts.duration_s * 1e9) as u64;
    let mut restarts: Vec<u64> = Vec::new();
    let mut restart_records: Vec<RestartRecord> = Vec::new();
    let mut degraded_since: Option<u64> = None;
    let mut last_state_ns = armed_ns;
    let mut last_onset: Option<u64> = None;
    let mut tick = 0u64;
    let output_timeout_ns = cfg.safety.command_timeout_ms as u64 * 1_000_000;
    let restart_window_ns = (cfg.safety.estimator_restart_window_s * 1e9) as u64;
    let mut internal_error: Option<anyhow::Error> = None;

    ports.publish(mode, false, armed_ns);
    let pidfds = children.pidfds.clone();
    // Every tick, and at once when a child exits (its pidfd becomes readable).
    rt::schedule::run_periodic_watching(
        MONITOR_PERIOD_NS,
        armed_ns + MONITOR_PERIOD_NS,
        &pidfds,
        |w, now, _| {
            let periodic = w.is_some();
            tick += periodic as u64;
            let mut trip: Option<Trip> = None;

            // Faults due now, through real paths.
            for f in faults.iter_mut().filter(|f| !f.2 && f.0 <= now) {
                f.2 = true;
                match (f.1.kind, f.1.target) {
                    (FaultKind::Kill, Some(t)) => children.signal(t, libc::SIGKILL),
                    (FaultKind::Stop, Some(t)) => children.signal(t, libc::SIGSTOP),
                    (FaultKind::NanCommand, _) => inject_nan = true,
                    _ => {}
                }
                last_onset = Some(now);
            }

            // Telemetry.
            drain_heartbeats(&ports, &mut health, now, hb_timeout_ns);
            while let Some(st) = rt::ipc::receive(&ports.states) {
                let st = &st;
                if st.check_version().is_err() {
                    obs.counts.version_mismatches += 1;
                    trip = trip.or(Some(
                        Trip::of(StopReason::ProtocolMismatch, Process::Plant).values(
                            st.protocol_version as f64,
                            ipc_types::PROTOCOL_VERSION as f64,
                        ),
                    ));
                    continue;
                }
                last_state_ns = now;
                let t = obs.on_state(st);
                trip = trip.or(t);
            }
            while let Some(c) = rt::ipc::receive(&ports.commands) {
                let c = &c;
                if c.check_version().is_err() {
                    obs.counts.version_mismatches += 1;
                    continue;
                }
                let t = obs.on_command(c);
                trip = trip.or(t);
            }
            while let Some(p) = rt::ipc::receive(&ports.profiles) {
                let p = &p;
                if p.check_version().is_err() {
                    obs.counts.version_mismatches += 1;
                    continue;
                }
                if let Some(since) = degraded_since.take() {
                    restart_records.push(RestartRecord {
                        died_at_s: (since - armed_ns) as f64 * 1e-9,
                        degraded_s: Some((now - since) as f64 * 1e-9),
                    });
                }
                let t = obs.on_profile(p);
                trip = trip.or(t);
            }

            // Process faults: exits (we are the parent: reaped at once) and hangs.
            if !matches!(phase, Phase::ShuttingDown { .. }) {
                for p in Process::ALL {
                    if let Some(_status) = children.reap(p) {
                        match p {
                            Process::Plant => {
                                trip = trip.or(Some(Trip::of(StopReason::PlantDied, p)))
                            }
                            Process::Controller => {
                                trip = trip.or(Some(Trip::of(StopReason::ControllerDied, p)))
                            }
                            Process::Estimator if phase == Phase::Running => {
                                restarts.retain(|t| now.saturating_sub(*t) < restart_window_ns);
                                degraded_since.get_or_insert(now);
                                obs.estimator_restarted();
                                if restarts.len() as u32 >= cfg.safety.estimator_max_restarts {
                                    trip = trip.or(Some(
                                        Trip::of(StopReason::EstimatorRestartsExhausted, p).values(
                                            restarts.len() as f64 + 1.0,
                                            cfg.safety.estimator_max_restarts as f64,
                                        ),
                                    ));
                                } else {
                                    restarts.push(now);
                                    let resume = [
                                        obs.control.stiffness_estimate,
                                        obs.control.damping_estimate,
                                    ];
                                    match launch.spawn_estimator_resuming(resume) {
                                        Ok(c) => {
                                            children.set(p, c);
                                            health[p as usize] = ChildHealth {
                                                last: None,
                                                deadline_ns: now + startup_ns,
                                            };
                                        }
                                        Err(e) => internal_error = Some(e),
                                    }
                                }
                            }
                            Process::Estimator => {}
                        }
                    }
                }
                for p in Process::ALL {
                    if children.pid(p).is_some() && now > health[p as usize].deadline_ns {
                        if p == Process::Estimator {
                            // Not safety-critical: a hung estimator is killed and restarted.
                            children.signal(p, libc::SIGKILL);
                            health[p as usize].deadline_ns = u64::MAX;
                        } else if phase == Phase::Running {
                            trip = trip.or(Some(Trip::of(StopReason::ChildHung, p).values(
                                (now - health[p as usize].deadline_ns + hb_timeout_ns) as f64
                                    * 1e-6,
                                hb_timeout_ns as f64 * 1e-6,
                            )));
                        }
                    }
                }
                if phase == Phase::Running
                    && children.pid(Process::Plant).is_some()
                    && now.saturating_sub(last_state_ns) > output_timeout_ns
                {
                    trip = trip.or(Some(
                        Trip::of(StopReason::ChildHung, Process::Plant).values(
                            (now - last_state_ns) as f64 * 1e-6,
                            output_timeout_ns as f64 * 1e-6,
                        ),
                    ));
                }
            }

            // The plant braked by itself (invalid command, lost heartbeat, out of workspace) while we ran.
            if phase == Phase::Running
                && trip.is_none()
                && obs.plant_brake_cause != ipc_types::BrakeCause::None.wire()
            {
                trip = Some(
                    Trip::of(StopReason::PlantBrakedOnItsOwn, Process::Plant)
                        .values(obs.plant_brake_cause as f64, 0.0),
                );
            }

            // Decisions.
            match phase {
                Phase::Running => {
                    if let Some(t) = trip {
                        // The onset of a deadline miss is its first missed period.
                        let onset = match t.reason {
                            StopReason::CommandDeadlineMissed => Some(now.saturating_sub(
                                (t.value as u64) * cfg.timing.period_us as u64 * 1000,
                            ))
                            .max(last_onset)
                            .map(|o| o.min(now)),
                            _ => last_onset,
                        };
                        safe_stop = Some(SafeStop {
                            trip: t,
                            at_ns: now,
                            onset_ns: onset,
                        });
                        outcome = "safe-stop";
                        mode = SupervisorMode::SafeStop;
                        phase = Phase::SafeStopping { since_ns: now };
                    } else if interrupted.load(Ordering::Relaxed)
                        || now >= end_ns
                        || internal_error.is_some()
                    {
                        if interrupted.load(Ordering::Relaxed) {
                            outcome = "interrupted";
                        }
                        mode = SupervisorMode::Shutdown;
                        phase = Phase::ShuttingDown { since_ns: now };
                    }
                }
                Phase::SafeStopping { since_ns } => {
                    let plant_gone = children.pid(Process::Plant).is_none();
                    if obs.held_ns.is_some() || plant_gone || now - since_ns > 2_000_000_000 {
                        mode = SupervisorMode::Shutdown;
                        phase = Phase::ShuttingDown { since_ns: now };
                    }
                }
                Phase::ShuttingDown { since_ns } => {
                    if now - since_ns < 5_000_000 {
                        // Let stopped children hear the end.
                        for p in Process::ALL {
                            children.signal(p, libc::SIGCONT);
                        }
                    }
                    for p in Process::ALL {
                        children.reap(p);
                    }
                    if children.all_gone() {
                        return ControlFlow::Break(());
                    }
                    if now - since_ns > 3_000_000_000 {
                        for p in Process::ALL {
                            children.signal(p, libc::SIGKILL);
                        }
                    }
                }
            }
            ports.publish(mode, inject_nan, now);

            // Once a second: the status line and the interval histograms.
            if periodic && tick.is_multiple_of(1000) {
                let (states, worst) = obs.take_window();
                let last = obs.ring.iter().last().and_then(|c| c.command);
                let _ = to_rep.try_send(ToReporter::Status(Status {
                    armed_s: (now - armed_ns) as f64 * 1e-9,
                    states,
                    worst_wake_ns: worst,
                    worst_wake_so_far_ns: obs
                        .total
                        .get(crate::metrics::Metric::PlantWakeLatency)
                        .max(),
                    missed: obs.counts.missed_commands,
                    k_hat: obs.control.stiffness_estimate,
                    d_hat: obs.control.damping_estimate,
                    w: last.map(|c| c.adaptive_gain).unwrap_or([0.0; 2]),
                }));
                if let Ok(mut fresh) = empty_rx.try_recv() {
                    obs.interval.end_ns = now;
                    std::mem::swap(&mut obs.interval, &mut fresh);
                    obs.interval.start_ns = now;
                    let _ = to_rep.try_send(ToReporter::Interval(fresh));
                }
            }
            ControlFlow::Continue(())
        },
    );
    let stopped_ns = monotonic_ns();
    // The last partial interval, then the report thread ends.
    obs.interval.end_ns = stopped_ns;
    let last = std::mem::replace(&mut obs.interval, Box::new(HistogramSet::new()));
    let _ = to_rep.send(ToReporter::Interval(last));
    drop(to_rep);
    let logs = rep_thread
        .join()
        .map_err(|_| anyhow!("report thread panicked"))?;
    for f in &faults {
        fault_records.push(FaultRecord {
            at_s: f.1.at_s,
            kind: format!("{:?}", f.1.kind).to_lowercase(),
            target: f.1.target.map(|t| t.name().to_string()),
        });
    }
    if let Some(since) = degraded_since {
        restart_records.push(RestartRecord {
            died_at_s: (since - armed_ns) as f64 * 1e-9,
            degraded_s: None,
        });
    }
    drop(ports);
    drop(node);
    drop(children);
    drop(files);
    if let Some(e) = internal_error {
        return Err(e);
    }

    // The report.
    let dir = &opts.report_dir;
    let mut files_written = logs.write(dir)?;
    let safe = match &safe_stop {
        None => None,
        Some(s) => {
            let dump = "last_cycles.csv".to_string();
            write_dump(&dir.join(&dump), &obs.ring)?;
            files_written.push(dump.clone());
            let ms = |a: Option<u64>| a.map(|t| t.saturating_sub(s.at_ns) as f64 * 1e-6);
            Some(SafeStopRecord {
                reason: s.trip.reason.name().to_string(),
                process: s.trip.process.map(|p| p.name().to_string()),
                axis: s.trip.axis,
                value: s.trip.value,
                limit: s.trip.limit,
                at_s: (s.at_ns - armed_ns) as f64 * 1e-9,
                detection_latency_ms: s.onset_ns.map(|o| s.at_ns.saturating_sub(o) as f64 * 1e-6),
                stop_latency_braking_ms: ms(obs.braking_ns),
                stop_latency_held_ms: ms(obs.held_ns),
                plant_brake_cause: ipc_types::BrakeCause::from_wire(obs.plant_brake_cause)
                    .map(|c| c.name())
                    .unwrap_or("?")
                    .to_string(),
                plant_final_mode: DriveMode::from_wire(obs.plant_mode)
                    .map(|m| m.name())
                    .unwrap_or("?")
                    .to_string(),
                dump: Some(dump),
            })
        }
    };
    let priv_of = |p: Process| {
        health[p as usize]
            .last
            .map(|h| Privileges {
                sched_fifo: h.fifo != 0,
                memory_locked: h.mlocked != 0,
            })
            .unwrap_or_default()
    };
    let mut realtime = RealtimeReport {
        supervisor_monitor: Privileges {
            sched_fifo: rt_status.fifo,
            memory_locked: rt_status.mlocked,
        },
        plant: priv_of(Process::Plant),
        controller: priv_of(Process::Controller),
        estimator: priv_of(Process::Estimator),
        real_time: false,
    };
    realtime.real_time = [
        realtime.supervisor_monitor,
        realtime.plant,
        realtime.controller,
        realtime.estimator,
    ]
    .iter()
    .all(|p| p.sched_fifo && p.memory_locked);
    let alloc_of = |p: Process| {
        health[p as usize]
            .last
            .map(|h| h.hot_loop_allocations)
            .unwrap_or(0)
    };
    let ipc_alloc_of = |p: Process| {
        health[p as usize]
            .last
            .map(|h| h.ipc_allocations)
            .unwrap_or(0)
    };
    files_written.insert(0, "report.json".into());
    files_written.insert(1, "config.toml".into());
    let report = RunReport {
        prefix: prefix.to_string(),
        preset: cfg.preset.to_string(),
        requested_duration_s: opts.duration_s,
        armed_duration_s: (stopped_ns - armed_ns) as f64 * 1e-9,
        outcome: outcome.to_string(),
        exit_code: if safe.is_some() { 3 } else { 0 },
        realtime,
        metrics: percentiles(&obs.total),
        counts: obs.counts,
        control: obs.control,
        warnings: obs.safety.warnings,
        hot_loop_allocations: Allocations {
            plant: alloc_of(Process::Plant),
            controller: alloc_of(Process::Controller),
            estimator: alloc_of(Process::Estimator),
            supervisor_monitor: rt::alloc_count::hot_allocations(),
        },
        ipc_allocations: Allocations {
            plant: ipc_alloc_of(Process::Plant),
            controller: ipc_alloc_of(Process::Controller),
            estimator: ipc_alloc_of(Process::Estimator),
            supervisor_monitor: rt::alloc_count::ipc_allocations(),
        },
        safe_stop: safe,
        estimator_restarts: restart_records,
        faults_injected: fault_records,
        files: files_written,
    };
    report.write_json(dir)?;
    Ok(report)
}

fn drain_heartbeats(ports: &Ports, health: &mut [ChildHealth; 3], now: u64, timeout_ns: u64) {
    for (i, sub) in ports.heartbeats.iter().enumerate() {
        while let Some(h) = rt::ipc::receive(sub) {
            if h.check_version().is_ok() {
                health[i].last = Some(h);
                health[i].deadline_ns = now + timeout_ns;
            }
        }
    }
}
