//! `supervisor run`: start the children one after another, arm them, monitor every deadline at 1 kHz,
//! stop the robot in order (or safely), end the children, and report.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::sync_channel;
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use ipc_types::{DriveMode, MONITOR_PERIOD_NS, RunId, RunPrefix, SupervisorMode};
use robot_config::units::{ms_to_ns, ns_to_ms, ns_to_s};
use robot_config::{Config, Process};
use rt::clock::monotonic_ns;

use crate::children::Children;
use crate::fault_schedule::{FaultSchedule, ScheduledFault};
use crate::health::ChildHealth;
use crate::launcher::{ChildLaunch, Restarter};
use crate::metrics::HistogramSet;
use crate::monitor::{Monitor, ReportLink, Restart, SafeStop, hang_limits};
use crate::observer::Observer;
use crate::ports::{Ports, drain_heartbeats};
use crate::recorder::{RecordLink, RecordingReport};
use crate::report::{
    Allocations, CpuPlacement, FaultRecord, LoopPhases, Privileges, RealtimeReport, RestartRecord,
    RunReport, SafeStopRecord, StallRecord, StallSummary, TimingReport, percentiles,
};
use crate::report_dir::ReportDir;
use crate::reporter::{Reported, ToReporter, reporter};
use crate::run_dir::RunDir;
use crate::watchdog::Watchdog;

/// What `supervisor run` was asked to do.
pub struct RunOptions {
    pub cfg: Config,
    pub duration_s: f64,
    /// Opened (and checked) before anything starts.
    pub report: ReportDir,
    pub prefix: RunPrefix,
    pub no_rt: bool,
    pub bin_dir: PathBuf,
    /// Read before anything starts.
    pub metadata: crate::metadata::RunMetadata,
    /// Record every message to run.mcap (`--no-record` turns it off).
    pub record: bool,
}

/// How a run that produced no report ended.
#[derive(Debug)]
pub enum RunError {
    /// Refused before any process started (exit 2): the error names what and why.
    Refused(anyhow::Error),
    /// Ctrl-C during start-up: everything started was stopped and removed (exit 0).
    InterruptedDuringStartup,
    /// Anything else (exit 1).
    Internal(anyhow::Error),
}

impl From<anyhow::Error> for RunError {
    fn from(e: anyhow::Error) -> Self {
        RunError::Internal(e)
    }
}

impl RunError {
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::Refused(_) => 2,
            RunError::InterruptedDuringStartup => 0,
            RunError::Internal(_) => 1,
        }
    }
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Refused(e) | RunError::Internal(e) => write!(f, "{e:#}"),
            RunError::InterruptedDuringStartup => {
                f.write_str("interrupted during start-up: every process stopped, nothing ran")
            }
        }
    }
}

/// A started stack, ready to arm: its directory, the supervisor's node and ports, the children.
struct Stack {
    dir: RunDir,
    node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    ports: Ports,
    children: Children,
    health: [ChildHealth; 3],
    launch: ChildLaunch,
}

/// Everything before arming: the run's files, the supervisor's node and ports (under the start-up
/// watchdog), the children one after another, each ready before the next.
fn start_stack(opts: &RunOptions, interrupted: &AtomicBool) -> Result<Stack, RunError> {
    let cfg = &opts.cfg;
    let (dir, launch) = prepare_run(opts).map_err(RunError::Refused)?;
    let run_id = dir.run.clone();
    // No iceoryx2 call may hold the supervisor beyond the start-up timeout.
    let (wd_run, wd_path) = (run_id.clone(), dir.path.clone());
    let watchdog = Watchdog::arm(
        Duration::from_millis(cfg.safety.startup_timeout_ms as u64),
        "creating the supervisor's iceoryx2 node and ports",
        move || {
            rt::ipc::remove_run_files(&wd_run, &wd_path);
        },
    )
    .context("arming the start-up watchdog")?;
    let ipc_cfg = rt::ipc::ipc_config(&run_id, &dir.path)?;
    let node = rt::ipc::create_node(&ipc_cfg, "supervisor")?;
    rt::ipc::restrict_run_files(&run_id)?;
    let mut ports = Ports::open(&node, &run_id, cfg.timing.period_ns())?;
    drop(watchdog);
    let mut children = Children::new();
    let mut health: [ChildHealth; 3] =
        std::array::from_fn(|i| ChildHealth::started(hang_limits(cfg, Process::ALL[i])));
    let mut startup = Startup {
        launch: &launch,
        children: &mut children,
        ports: &mut ports,
        health: &mut health,
        cfg,
        interrupted,
    };
    for p in [Process::Plant, Process::Estimator, Process::Controller] {
        startup.start_child(p)?;
    }
    // iceoryx2 files the children created.
    rt::ipc::restrict_run_files(&run_id)?;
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

/// The stealers of the config's `steal` faults, one per CPU, ready before anything starts: refused
/// (nothing started) when the run is not real-time or SCHED_FIFO 99 is not permitted.
fn spawn_stealers(opts: &RunOptions) -> Result<Vec<rt::steal::Stealer>> {
    let mut cpus: Vec<usize> = opts
        .cfg
        .faults
        .inject
        .iter()
        .filter(|f| f.kind == robot_config::FaultKind::Steal)
        .filter_map(|f| f.cpu)
        .collect();
    cpus.sort_unstable();
    cpus.dedup();
    if !cpus.is_empty() && (opts.no_rt || !opts.cfg.realtime.enabled) {
        anyhow::bail!(
            "faults.inject: a steal needs a real-time run (its SCHED_FIFO 99 busy loop stands for \
             the hypervisor): drop --no-rt and realtime.enabled = false"
        );
    }
    cpus.into_iter()
        .map(|c| rt::steal::Stealer::spawn(c).map_err(|e| anyhow!("faults.inject: steal of {e}")))
        .collect()
}

/// Where each source of lateness runs, for the stall classifier: the plant, the monitor and the
/// estimator, and the report thread when it has one CPU of its own.
fn stall_placement(cfg: &Config, housekeeping: &[usize]) -> crate::stall::Placement {
    let r = &cfg.realtime;
    crate::stall::Placement {
        loops: [r.plant_cpu, r.monitor_cpu, r.estimator_cpu],
        sentinel: match housekeeping {
            [c] => Some(*c),
            _ => None,
        },
    }
}

/// Runs the stack; the report says how it ended (exit code 0 or 3).
pub fn run(opts: RunOptions, interrupted: Arc<AtomicBool>) -> Result<RunReport, RunError> {
    let cfg = &opts.cfg;
    let stealers = spawn_stealers(&opts).map_err(RunError::Refused)?;
    let Stack {
        dir,
        node,
        mut ports,
        children,
        health,
        launch,
    } = start_stack(&opts, &interrupted)?;
    let run_name = dir.run.to_string();
    let restarter = Restarter::spawn(launch)?;
    // The supervisor's ordinary threads: their CPUs, and whether they run at SCHED_FIFO 1.
    let housekeeping = (housekeeping_cpus(cfg), fifo_housekeeping(&opts));
    let (record, rec_thread) = if opts.record {
        let (l, t) = crate::recorder::spawn(&opts.report, housekeeping.0.clone(), housekeeping.1)?;
        (l, Some(t))
    } else {
        (RecordLink::off(), None)
    };
    // Idle CPUs poll instead of halting while the run lasts (the file holds it; dropped at the end).
    let want_dma = cfg.realtime.enabled && !opts.no_rt && cfg.realtime.cpu_dma_latency_us >= 0;
    let dma = want_dma
        .then(|| {
            let us = cfg.realtime.cpu_dma_latency_us as u32;
            rt::priority::hold_cpu_dma_latency("supervisor", us).map(|f| (f, us))
        })
        .flatten();
    // Memory locked (tens of ms for the supervisor's address space) before the arming instant, so the
    // monitor's first deadline is not already past when its loop begins.
    let rt_status = rt::priority::make_realtime(
        "supervisor",
        cfg.realtime.enabled && !opts.no_rt,
        cfg.realtime.monitor_priority,
        cfg.realtime.monitor_cpu,
    );
    let armed_ns = monotonic_ns();
    let events_file = opts.report.create_new("events.jsonl")?;
    let events = crate::events::EventLog::new(armed_ns, Some(events_file), record.events());
    let placement = stall_placement(cfg, &housekeeping.0);
    let (link, rep_thread) = spawn_reporter(armed_ns, events, housekeeping, placement)?;
    ports.publish(SupervisorMode::Run, false, armed_ns);
    let pidfds = children.pidfds.clone();
    let mut mon = Monitor::new(
        cfg,
        ports,
        children,
        restarter,
        health,
        stealers,
        armed_ns,
        opts.duration_s,
        interrupted,
        (link, record),
    );
    // Every tick, `timing.monitor_phase` of a plant period after the plant's tick, and at once when a
    // child exits (its pidfd becomes readable).
    let first = rt::schedule::first_deadline(
        armed_ns,
        MONITOR_PERIOD_NS,
        cfg.timing.monitor_phase_ns(),
        armed_ns,
    );
    rt::schedule::run_periodic_watching(MONITOR_PERIOD_NS, first, &pidfds, |w, now, _| {
        mon.on_wake(w, now)
    });
    let stopped_ns = monotonic_ns();
    // The rest is ordinary work: at SCHED_FIFO, removing the run's directory while a process of the
    // run still used it on the same CPU livelocked in the kernel (rmdir's dentry shrink spinning
    // against the preempted user: priority inversion). Back to SCHED_OTHER on every allowed CPU.
    rt::priority::make_normal_thread(&rt::priority::allowed_cpus());
    // The last partial interval, then the report thread ends.
    mon.obs.interval.end_ns = stopped_ns;
    let last = std::mem::replace(&mut mon.obs.interval, Box::new(HistogramSet::new()));
    let _ = mon.report.to.send(ToReporter::Interval(last));
    let Monitor {
        obs,
        faults,
        safe_stop,
        health,
        restarts_seen,
        internal_error,
        interrupted_seen,
        ports,
        children,
        restarter,
        report: link,
        mut record,
        ..
    } = mon;
    drop(link);
    let reported = rep_thread
        .join()
        .map_err(|_| anyhow!("report thread panicked"))?;
    record.close();
    let recording = finish_recording(rec_thread, &record);
    // Nothing of the run is left when the report is written (the restart thread ends after the
    // children: they die with it).
    drop((ports, node, children, restarter, dir));
    if let Some(e) = internal_error {
        return Err(e.into());
    }
    Ok(write_report(
        &opts,
        Finished {
            obs,
            faults,
            safe_stop,
            health,
            restarts: restarts_seen,
            interrupted: interrupted_seen,
            armed_ns,
            stopped_ns,
            cpu_dma_latency_us: dma.as_ref().map(|(_, us)| *us),
            supervisor_rt: rt_status,
            run_id: run_name,
            recording,
        },
        reported,
    ))
}

/// The recorder's report, with what the monitor dropped; an error of the recorder is reported, not
/// fatal (the run's report is worth more than its recording).
fn finish_recording(
    thread: Option<std::thread::JoinHandle<Result<RecordingReport>>>,
    link: &RecordLink,
) -> Option<RecordingReport> {
    let mut r = match thread?.join() {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => {
            rt::say!("error: the recording failed: {e:#}");
            return None;
        }
        Err(_) => {
            rt::say!("error: the recorder thread panicked");
            return None;
        }
    };
    for (c, n) in crate::recorder::CHANNELS.iter().zip(link.dropped) {
        r.dropped.insert(c.to_string(), n);
    }
    Some(r)
}

/// What the monitor left when it ended.
struct Finished {
    obs: Observer,
    faults: FaultSchedule,
    safe_stop: Option<SafeStop>,
    health: [ChildHealth; 3],
    restarts: Vec<Restart>,
    interrupted: bool,
    armed_ns: u64,
    stopped_ns: u64,
    cpu_dma_latency_us: Option<u32>,
    supervisor_rt: rt::priority::RtStatus,
    run_id: String,
    recording: Option<RecordingReport>,
}

/// Writes the interval logs, the dump of a safe stop and report.json into the report directory.
/// A report that cannot be written is not lost: the error and the whole report go to stderr, and a
/// safe stop still exits 3.
fn write_report(opts: &RunOptions, f: Finished, reported: Reported) -> RunReport {
    let dir = &opts.report;
    let mut failures: Vec<anyhow::Error> = Vec::new();
    let mut files_written = Vec::new();
    if reported.events_complete {
        files_written.push("events.jsonl".to_string());
    }
    for written in [
        reported.logs.write(dir),
        crate::hlog::write_distributions(dir, &f.obs.total),
    ] {
        match written {
            Ok(names) => files_written.extend(names),
            Err(e) => failures.push(e),
        }
    }
    let title = format!(
        "{} ({} preset): latency percentiles",
        f.run_id, opts.cfg.preset
    );
    match crate::plot::latency_png(&f.obs.total, &title)
        .and_then(|png| dir.write("latency.png", &png))
    {
        Ok(()) => files_written.push("latency.png".to_string()),
        Err(e) => failures.push(e),
    }
    let safe = f.safe_stop.as_ref().map(|s| {
        let dump = "last_cycles.csv".to_string();
        match dir.write_with(&dump, |w| {
            crate::dump::write_dump(w, &f.obs.ring, f.armed_ns)
        }) {
            Ok(()) => files_written.push(dump.clone()),
            Err(e) => failures.push(e),
        }
        safe_stop_record(s, &f.obs, f.armed_ns, &reported.stalls, dump)
    });
    let mut report = RunReport::assemble(ReportParts {
        opts,
        run_id: f.run_id.clone(),
        armed_duration_s: ns_to_s(f.stopped_ns - f.armed_ns),
        armed_ns: f.armed_ns,
        cpu_dma_latency_us: f.cpu_dma_latency_us,
        interrupted: f.interrupted,
        obs: &f.obs,
        health: &f.health,
        supervisor_rt: f.supervisor_rt,
        faults: f.faults.faults(),
        stalls: &reported.stalls,
        safe_stop: safe,
        restarts: f
            .restarts
            .iter()
            .map(|r| restart_record(r, f.armed_ns))
            .collect(),
        files: files_written,
        recording: f.recording.clone(),
    });
    if let Err(e) = report.write_json(dir) {
        failures.push(e);
    }
    if !failures.is_empty() {
        for e in &failures {
            rt::say!("error: the report is incomplete: {e:#}");
        }
        report.files.clear();
        rt::say!(
            "supervisor: the report, on stderr instead:\n{}",
            serde_json::to_string_pretty(&report).unwrap_or_default()
        );
        if report.exit_code == 0 {
            report.exit_code = 1;
        }
    }
    report
}

/// Before anything starts: stale runs cleaned (refused when a run of this prefix is active), a fresh
/// run id whose files nobody created first, the run's private directory with the config the
/// children read, and the earlier run's files in the report directory removed.
fn prepare_run(opts: &RunOptions) -> Result<(RunDir, ChildLaunch)> {
    let root = rt::ipc::private_root()?;
    let swept = crate::run_dir::sweep(&root.path, &opts.prefix)?;
    if swept.stale_runs > 0 {
        rt::say!(
            "supervisor: cleaned {} stale run(s) of earlier supervisors ({} leftover processes ended)",
            swept.stale_runs,
            swept.killed
        );
    }
    let nonce = rt::sys::random_u64().context("random run id")? as u32;
    let run = RunId::new(opts.prefix.clone(), nonce);
    rt::ipc::check_fresh(&run)?;
    let dir = RunDir::create(root, run)?;
    let toml = opts.cfg.to_toml();
    let config_file = dir.write_config(&toml)?;
    opts.report.clear_run_files()?;
    opts.report.write("config.toml", toml.as_bytes())?;
    let launch = ChildLaunch {
        bin_dir: opts.bin_dir.clone(),
        run_id: dir.run.to_string(),
        config_file,
        ipc_root: dir.path.clone(),
        no_rt: opts.no_rt,
        record: dir.processes_path(),
    };
    Ok((dir, launch))
}

/// The report thread (an ordinary thread) and the monitor's channels to it.
/// The CPUs the supervisor's ordinary threads (report, recorder) use: every allowed CPU but the plant's
/// and the controller's, when one is left; else every allowed CPU.
fn housekeeping_cpus(cfg: &Config) -> Vec<usize> {
    let allowed = rt::priority::allowed_cpus();
    let busy = [cfg.realtime.plant_cpu, cfg.realtime.controller_cpu];
    let spare: Vec<usize> = allowed
        .iter()
        .copied()
        .filter(|c| !busy.contains(&Some(*c)))
        .collect();
    if spare.is_empty() { allowed } else { spare }
}

/// Whether the housekeeping threads run at SCHED_FIFO 1 (when the run is real-time).
fn fifo_housekeeping(opts: &RunOptions) -> bool {
    opts.cfg.realtime.enabled && !opts.no_rt
}

fn spawn_reporter(
    armed_ns: u64,
    events: crate::events::EventLog,
    cpus: (Vec<usize>, bool),
    placement: crate::stall::Placement,
) -> Result<(ReportLink, std::thread::JoinHandle<Reported>)> {
    let (to_rep, rep_rx) = sync_channel::<ToReporter>(256);
    let (empty_tx, empty_rx) = sync_channel::<Box<HistogramSet>>(4);
    for _ in 0..2 {
        empty_tx
            .send(Box::new(HistogramSet::new()))
            .expect("channel open");
    }
    let thread = std::thread::Builder::new()
        .name("report".into())
        // Memory is locked: keep the stack small, it is all resident.
        .stack_size(256 * 1024)
        .spawn(move || reporter(rep_rx, empty_tx, armed_ns, cpus, events, placement))?;
    Ok((
        ReportLink {
            to: to_rep,
            empty: empty_rx,
        },
        thread,
    ))
}

/// What a finished run's report is made of.
struct ReportParts<'a> {
    opts: &'a RunOptions,
    run_id: String,
    armed_duration_s: f64,
    armed_ns: u64,
    cpu_dma_latency_us: Option<u32>,
    interrupted: bool,
    obs: &'a Observer,
    health: &'a [ChildHealth; 3],
    supervisor_rt: rt::priority::RtStatus,
    faults: &'a [ScheduledFault],
    stalls: &'a [StallRecord],
    safe_stop: Option<SafeStopRecord>,
    restarts: Vec<RestartRecord>,
    files: Vec<String>,
    recording: Option<RecordingReport>,
}

impl RunReport {
    /// The report of a finished run, from its parts.
    fn assemble(p: ReportParts) -> RunReport {
        let (cfg, obs) = (&p.opts.cfg, p.obs);
        let (realtime, hot_loop_allocations, ipc_allocations) =
            child_figures(p.health, p.supervisor_rt, p.cpu_dma_latency_us);
        let mut files = vec!["report.json".to_string(), "config.toml".to_string()];
        files.extend(p.files);
        files.extend(p.recording.as_ref().map(|r| r.file.clone()));
        let r = &cfg.realtime;
        RunReport {
            metadata: p.opts.metadata.clone(),
            prefix: p.opts.prefix.to_string(),
            run_id: p.run_id,
            preset: cfg.preset.to_string(),
            requested_duration_s: p.opts.duration_s,
            armed_duration_s: p.armed_duration_s,
            outcome: match (&p.safe_stop, p.interrupted) {
                (Some(_), _) => "safe-stop",
                (None, true) => "interrupted",
                (None, false) => "completed",
            }
            .to_string(),
            exit_code: if p.safe_stop.is_some() { 3 } else { 0 },
            realtime,
            timing: TimingReport {
                overrun: cfg.timing.overrun.name().to_string(),
                sim_time_s: obs.control.sim_time_s,
                real_time_factor: obs.control.sim_time_s / p.armed_duration_s.max(1e-9),
                cpu: CpuPlacement {
                    plant: r.plant_cpu,
                    controller: r.controller_cpu,
                    estimator: r.estimator_cpu,
                    monitor: r.monitor_cpu,
                },
                period_us: cfg.timing.period_us as f64,
                phase_us: LoopPhases {
                    plant: obs.last_state.filter(|s| s.seq > 0).map(|s| {
                        let period = cfg.timing.period_ns();
                        (s.tick_ns.saturating_sub(p.armed_ns) % period) as f64 / 1e3
                    }),
                    monitor: cfg.timing.monitor_phase_ns() as f64 / 1e3,
                    estimator: cfg.timing.estimator_phase_ns() as f64 / 1e3,
                },
            },
            metrics: percentiles(&obs.total),
            stalls: StallSummary::of(p.stalls),
            counts: obs.counts,
            control: obs.control,
            warnings: obs.safety.warnings,
            hot_loop_allocations,
            ipc_allocations,
            safe_stop: p.safe_stop,
            estimator_restarts: p.restarts,
            faults_injected: p.faults.iter().map(fault_record).collect(),
            files,
            recording: p.recording,
        }
    }
}

/// The report's record of one estimator death.
fn restart_record(r: &Restart, armed_ns: u64) -> RestartRecord {
    RestartRecord {
        died_at_s: ns_to_s(r.died_ns.saturating_sub(armed_ns)),
        degraded_s: r.back_ns.map(|b| ns_to_s(b.saturating_sub(r.died_ns))),
        cause: r.cause.kind().to_string(),
        why: r.cause.describe(),
    }
}

fn fault_record(f: &ScheduledFault) -> FaultRecord {
    FaultRecord {
        at_s: f.fault.at_s,
        kind: format!("{:?}", f.fault.kind).to_lowercase(),
        target: f.fault.target.map(|t| t.name().to_string()),
        cpu: f.fault.cpu,
        for_s: f.fault.for_s,
        fired: f.fired_at_tick.is_some(),
    }
}

/// What starting the children works on.
struct Startup<'a> {
    launch: &'a ChildLaunch,
    children: &'a mut Children,
    ports: &'a mut Ports,
    health: &'a mut [ChildHealth; 3],
    cfg: &'a Config,
    interrupted: &'a AtomicBool,
}

impl Startup<'_> {
    /// Starts one child and waits, publishing Standby, until it reports ready. An estimator that
    /// exits during start-up is started again (it is not safety-critical), up to the restart budget.
    fn start_child(&mut self, p: Process) -> Result<(), RunError> {
        let attempts = match p {
            Process::Estimator => 1 + self.cfg.safety.estimator_max_restarts,
            _ => 1,
        };
        for attempt in 1..=attempts {
            let Some(st) = self.wait_ready(p)? else {
                return Ok(());
            };
            if attempt == attempts {
                return Err(RunError::Internal(anyhow!(
                    "startup failed: {} exited during start-up ({st}); see its message above",
                    p.binary()
                )));
            }
            rt::say!(
                "supervisor: {} exited during start-up ({st}); starting it again",
                p.binary()
            );
        }
        Ok(())
    }

    /// One start of `p`: None once it is ready, its exit status when it exited first.
    fn wait_ready(&mut self, p: Process) -> Result<Option<std::process::ExitStatus>, RunError> {
        let child = self
            .launch
            .spawn(p)
            .map_err(|e| anyhow!("startup failed: {e:#}"))?;
        self.children.set(p, child);
        self.health[p as usize] = ChildHealth::started(hang_limits(self.cfg, p));
        let deadline = monotonic_ns() + ms_to_ns(self.cfg.safety.startup_timeout_ms);
        loop {
            let now = monotonic_ns();
            self.ports.publish(SupervisorMode::Standby, false, now);
            drain_heartbeats(self.ports, self.health, |_| {});
            if self.health[p as usize].is_ready() {
                return Ok(None);
            }
            if let Some(st) = self.children.reap(p) {
                return Ok(Some(st));
            }
            if self.interrupted.load(Ordering::SeqCst) {
                // Every started child hears Shutdown, then the children are killed when dropped.
                self.ports.publish(SupervisorMode::Shutdown, false, now);
                return Err(RunError::InterruptedDuringStartup);
            }
            if now > deadline {
                return Err(RunError::Internal(anyhow!(
                    "startup failed: {} did not report ready within {} ms",
                    p.binary(),
                    self.cfg.safety.startup_timeout_ms
                )));
            }
            rt::clock::sleep_until_ns(now + MONITOR_PERIOD_NS);
        }
    }
}

/// The safe-stop record of the report.
fn safe_stop_record(
    s: &SafeStop,
    obs: &Observer,
    armed_ns: u64,
    stalls: &[StallRecord],
    dump: String,
) -> SafeStopRecord {
    let ms = |a: Option<u64>| a.map(|t| ns_to_ms(t.saturating_sub(s.at_ns)));
    let at_s = ns_to_s(s.at_ns - armed_ns);
    let last = obs.ring.last().map(|c| c.state);
    SafeStopRecord {
        reason: s.trip.reason.name().to_string(),
        process: s.trip.process.map(|p| p.name().to_string()),
        axis: s.trip.axis,
        value: s.trip.value,
        limit: s.trip.limit,
        at_s,
        detection_latency_ms: s.onset_ns.map(|o| ns_to_ms(s.at_ns.saturating_sub(o))),
        detection_ticks: s.detection_ticks,
        plant_brake_seq: last.map(|l| l.brake_seq).filter(|b| *b != u64::MAX),
        plant_brake_after_ticks: last.map(|l| l.brake_after_ticks).unwrap_or(0),
        stall_before: stalls
            .iter()
            .rev()
            .find(|r| {
                let end = r.at_s + r.length_ms * 1e-3;
                end <= at_s + 0.05 && end >= at_s - 1.0
            })
            .cloned(),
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
    }
}

/// What the children's last heartbeats say: privileges granted (with the supervisor's own and the
/// idle-state latency it held), and the allocations in their loops (with the supervisor monitor's own).
fn child_figures(
    health: &[ChildHealth; 3],
    supervisor: rt::priority::RtStatus,
    cpu_dma_latency_us: Option<u32>,
) -> (RealtimeReport, Allocations, Allocations) {
    let last = |p: Process| health[p as usize].last;
    let privileges = |p: Process| {
        last(p)
            .map(|h| Privileges {
                sched_fifo: h.fifo != 0,
                memory_locked: h.mlocked != 0,
            })
            .unwrap_or_default()
    };
    let mut realtime = RealtimeReport {
        supervisor_monitor: Privileges {
            sched_fifo: supervisor.fifo,
            memory_locked: supervisor.mlocked,
        },
        plant: privileges(Process::Plant),
        controller: privileges(Process::Controller),
        estimator: privileges(Process::Estimator),
        real_time: false,
        cpu_dma_latency_us,
    };
    realtime.real_time = [
        realtime.supervisor_monitor,
        realtime.plant,
        realtime.controller,
        realtime.estimator,
    ]
    .iter()
    .all(|p| p.sched_fifo && p.memory_locked);
    let count = |f: fn(&ipc_types::Heartbeat) -> u64, monitor: u64| Allocations {
        plant: last(Process::Plant).map(|h| f(&h)).unwrap_or(0),
        controller: last(Process::Controller).map(|h| f(&h)).unwrap_or(0),
        estimator: last(Process::Estimator).map(|h| f(&h)).unwrap_or(0),
        supervisor_monitor: monitor,
    };
    (
        realtime,
        count(
            |h| h.hot_loop_allocations,
            rt::alloc_count::hot_allocations(),
        ),
        count(|h| h.ipc_allocations, rt::alloc_count::ipc_allocations()),
    )
}
