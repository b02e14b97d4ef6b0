//! `supervisor run`: start the children one after another (`launch`), arm them, monitor every deadline
//! at 1 kHz (`monitor`), stop the robot in order (or safely), end the children, and report (`report`).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::sync_channel;

use ipc_types::{Loop, MONITOR_PERIOD_NS, RunPrefix, SupervisorMode};
use robot_config::Config;
use rt::clock::monotonic_ns;
use rt::steal::Stealer;

use crate::launch::launcher::Restarter;
use crate::launch::{LaunchError, Refusal, Stack, StartFailure, StartOptions, start_stack};
use crate::monitor::metrics::HistogramSet;
use crate::monitor::outbox::ToReporter;
use crate::monitor::stall::Placement;
use crate::monitor::{Monitor, ReportLink};
use crate::output::ReportError;
use crate::output::dir::ReportDir;
use crate::record::{RecordLink, RecordingReport};
use crate::report::RunReport;
use crate::report::assemble::{Finished, ReportOptions, write_report};
use crate::report::thread::{Reported, reporter};

/// What `supervisor run` was asked to do.
pub struct RunOptions {
    pub cfg: Config,
    pub duration_s: f64,
    /// Opened (and checked) before anything starts.
    pub report: ReportDir,
    pub prefix: RunPrefix,
    pub no_rt: bool,
    /// The executables, found and checked before anything starts.
    pub bins: crate::launch::launcher::Binaries,
    /// Read before anything starts.
    pub metadata: crate::report::metadata::RunMetadata,
    /// Record every message to run.mcap (`--no-record` turns it off).
    pub record: bool,
    /// The live view (`--live`), started before any process; the recorder takes it.
    pub live: std::cell::Cell<Option<crate::record::Live>>,
    /// The rate of the robot in 3D in the recording and the live view, Hz (`--scene-hz`; 0: none).
    pub scene_hz: u32,
}

impl RunOptions {
    /// Whether the run asks for real time (SCHED_FIFO, locked memory).
    fn realtime(&self) -> bool {
        realtime(&self.cfg, self.no_rt)
    }

    /// What starting the stack takes of them.
    fn start_options(&self) -> StartOptions<'_> {
        StartOptions {
            cfg: &self.cfg,
            prefix: &self.prefix,
            report: &self.report,
            bins: &self.bins,
            no_rt: self.no_rt,
        }
    }

    /// What the report takes of them.
    fn report_options(&self) -> ReportOptions<'_> {
        ReportOptions {
            cfg: &self.cfg,
            report: &self.report,
            bins: &self.bins,
            metadata: &self.metadata,
            prefix: &self.prefix,
            duration_s: self.duration_s,
        }
    }
}

impl From<StartFailure> for RunError {
    fn from(e: StartFailure) -> RunError {
        match e {
            StartFailure::Refused(r) => RunError::Refused(r),
            StartFailure::Interrupted => RunError::InterruptedDuringStartup,
            StartFailure::Launch(e) => RunError::internal(e),
            StartFailure::Ipc(e) => RunError::internal(e),
        }
    }
}

/// Whether a run of `cfg` asks for real time (SCHED_FIFO, locked memory), `--no-rt` given or not.
fn realtime(cfg: &Config, no_rt: bool) -> bool {
    cfg.realtime.enabled && !no_rt
}

/// What failed in a run after it started.
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    #[error(transparent)]
    Launch(#[from] LaunchError),
    #[error(transparent)]
    Ipc(#[from] rt::ipc::IpcError),
    #[error(transparent)]
    Report(#[from] ReportError),
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    #[error("the monitor's deadline timer (timerfd): {0}")]
    Timer(std::io::Error),
}

/// How a run that produced no report ended.
#[derive(Debug)]
pub enum RunError {
    /// Refused before any process started (exit 2): the error names what and why.
    Refused(Refusal),
    /// Ctrl-C during start-up: everything started was stopped and removed (exit 0).
    InterruptedDuringStartup,
    /// Anything else (exit 1).
    Internal(Failure),
}

impl RunError {
    pub fn internal(e: impl Into<Failure>) -> RunError {
        RunError::Internal(e.into())
    }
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
            RunError::Refused(e) => write!(f, "{e}"),
            RunError::Internal(e) => write!(f, "{e}"),
            RunError::InterruptedDuringStartup => f.write_str(
                "interrupted during start-up: every process stopped, nothing ran (report.json \
                 says never-armed)",
            ),
        }
    }
}

/// Runs the stack; the report says how it ended (exit code 0 or 3).
pub fn run(opts: RunOptions, interrupted: Arc<AtomicBool>) -> Result<RunReport, RunError> {
    let stealers = spawn_stealers(&opts).map_err(RunError::Refused)?;
    // Held to the end of the run (restored after the report is written, or on an early return).
    let (_shield, shield) =
        crate::launch::shield::raise(&opts.cfg, opts.realtime(), opts.prefix.as_str());
    let stack = match start_stack(&opts.start_options(), &interrupted) {
        Ok(s) => s,
        Err(StartFailure::Interrupted) => {
            crate::report::assemble::never_armed(&opts.report_options(), shield);
            return Err(RunError::InterruptedDuringStartup);
        }
        Err(e) => return Err(e.into()),
    };
    // Room for the report's own files, whatever the recording does to the disk.
    let reserve = match opts.report.reserve(REPORT_RESERVE_BYTES) {
        Ok(r) => Some(r),
        Err(e) => {
            rt::warn!("supervisor: warning: {e}: a full disk may cost the report");
            None
        }
    };
    let armed = arm(&opts, stack, stealers, interrupted).map_err(RunError::internal)?;
    finish(&opts, armed, reserve, shield)
}

/// What [`ReportDir::reserve`](crate::output::dir::ReportDir::reserve) holds for the report: its
/// histograms, logs, latency.png and last_cycles.csv take about 0.4 MiB.
const REPORT_RESERVE_BYTES: u64 = 1 << 20;

/// An armed run: the monitor and what it hands back at the end.
struct Armed<'a> {
    mon: Monitor<'a>,
    stack: Leftovers,
    rec_thread: Option<crate::record::Recorder>,
    rep_thread: std::thread::JoinHandle<Reported>,
    /// The monitor's absolute deadlines, polled with the children's pidfds.
    timer: rt::sys::DeadlineTimer,
    dma: Option<(std::fs::File, u32)>,
    supervisor_rt: rt::priority::RtStatus,
    run_id: String,
}

/// What of the stack the monitor does not own, held until the run is over.
struct Leftovers {
    node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    dir: crate::launch::run_dir::RunDir,
}

/// Arms the started stack: the restart and housekeeping threads, the idle-state latency, the
/// supervisor's own real time, the arming instant, the report thread, and the monitor.
fn arm(
    opts: &RunOptions,
    stack: Stack,
    stealers: Vec<Stealer>,
    interrupted: Arc<AtomicBool>,
) -> Result<Armed<'_>, Failure> {
    let cfg = &opts.cfg;
    let Stack {
        dir,
        node,
        mut ports,
        children,
        health,
        launch,
    } = stack;
    let run_id = dir.run.to_string();
    let timer = rt::sys::DeadlineTimer::new().map_err(Failure::Timer)?;
    let restarter = Restarter::spawn(launch)?;
    // The supervisor's ordinary threads: their CPUs, and whether they run at SCHED_FIFO 1.
    let housekeeping = housekeeping(cfg, opts.no_rt);
    let (record, rec_thread) = match opts.record {
        true => {
            let live = opts.live.take();
            let header = crate::record::Header {
                config_toml: cfg.to_toml(),
                metadata: (opts
                    .metadata
                    .live_info(&opts.prefix, cfg.preset)
                    .into_iter())
                .map(|(k, v)| (k, v.as_str().unwrap_or_default().to_string()))
                .chain([("run".to_string(), run_id.clone())])
                .collect(),
            };
            let scene = crate::record::scene::Scene::new(cfg, opts.scene_hz);
            let (l, t) =
                crate::record::spawn(&opts.report, housekeeping.clone(), (live, scene), &header)?;
            (l, Some(t))
        }
        false => (RecordLink::off(), None),
    };
    let dma = hold_idle_latency(opts);
    // Memory locked (tens of ms for the supervisor's address space) before the arming instant, so the
    // monitor's first deadline is not already past when its loop begins.
    let (prio, cpu) = (
        cfg.realtime.monitor_priority,
        cfg.realtime.cpu(Loop::Monitor),
    );
    let supervisor_rt = rt::priority::make_realtime("supervisor", opts.realtime(), prio, cpu);
    let armed_ns = monotonic_ns();
    let feeds = report_feeds(opts, armed_ns, &record)?;
    let placement = stall_placement(cfg, &housekeeping.0);
    let ipc = (dir.run.clone(), dir.path.clone());
    let (link, rep_thread) = spawn_reporter(armed_ns, feeds, housekeeping, (placement, ipc))?;
    ports.publish(SupervisorMode::Run, false, armed_ns);
    let mon = Monitor::new(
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
    Ok(Armed {
        mon,
        stack: Leftovers { node, dir },
        rec_thread,
        rep_thread,
        timer,
        dma,
        supervisor_rt,
        run_id,
    })
}

/// Idle CPUs poll instead of halting while a real-time run lasts (`realtime.cpu_dma_latency_us`; the
/// file holds it, dropped at the end): the held file and its value, or None (not asked, or refused,
/// which it says once).
fn hold_idle_latency(opts: &RunOptions) -> Option<(std::fs::File, u32)> {
    let us = opts.cfg.realtime.cpu_dma_latency_us;
    (opts.realtime() && us >= 0)
        .then(|| {
            rt::priority::hold_cpu_dma_latency("supervisor", us as u32).map(|f| (f, us as u32))
        })
        .flatten()
}

/// What the report thread writes as the run goes, from the arming instant `armed_ns`: the events
/// (events.jsonl, and the recording's channel), the once-a-second status (also recorded), and one
/// interval log per metric (a failed create: that log is only written at the end).
fn report_feeds(opts: &RunOptions, armed_ns: u64, record: &RecordLink) -> Result<Feeds, Failure> {
    // A report directory that refuses events.jsonl after arming costs the file, not the run.
    let events_file = match opts.report.create_new("events.jsonl") {
        Ok(f) => Some(f),
        Err(e) => {
            rt::warn!("supervisor: warning: {e}: the events go to stderr and the recording only");
            None
        }
    };
    let events = crate::report::events::EventLog::new(armed_ns, events_file, record.events());
    let limits = crate::report::status_feed::Limits {
        tde_error: opts.cfg.safety.tde_error_limit,
        adaptive_gain: opts.cfg.gain_limit(),
    };
    let feed = crate::report::status_feed::StatusFeed::new(limits, record.events());
    let hlogs = crate::monitor::metrics::Metric::ALL
        .iter()
        .map(|m| opts.report.create_new(&format!("{}.hlog", m.name())).ok())
        .collect();
    Ok((events, feed, hlogs))
}

/// The report thread's feeds: the events, the status, the interval logs.
type Feeds = (
    crate::report::events::EventLog,
    crate::report::status_feed::StatusFeed,
    Vec<Option<std::fs::File>>,
);

/// Monitors the armed run to its end, ends the report and recorder threads, and writes the report.
fn finish(
    opts: &RunOptions,
    a: Armed,
    reserve: Option<crate::output::dir::Reserve>,
    shield: rt::shield::ShieldReport,
) -> Result<RunReport, RunError> {
    let Armed {
        mut mon,
        stack,
        rec_thread,
        rep_thread,
        timer,
        dma,
        supervisor_rt,
        run_id,
    } = a;
    let armed_ns = mon.armed_ns;
    let stopped_ns = monitor_to_the_end(&mut mon, &timer, opts.cfg.timing.phase_ns(Loop::Monitor));
    let Monitor {
        obs,
        faults,
        health,
        records,
        ports,
        children,
        restarter,
        report: link,
        mut record,
        real_time,
        ..
    } = mon;
    drop(link);
    let reported = rep_thread
        .join()
        .map_err(|_| RunError::internal(Failure::Panicked("report")))?;
    let internal_error = records.internal_error.as_ref().map(|e| e.to_string());
    let (level, last_word) = last_word(
        &records.safe_stop,
        records.interrupted,
        internal_error.as_deref(),
    );
    record.close(level, last_word);
    let recording = finish_recording(rec_thread.as_ref(), &record);
    // Nothing of the run is left when the report is written: the ports and the node, then the
    // children (killed and reaped), the restart thread (its children die with it), and last the run's
    // directory and files.
    let mut children = children;
    let outlasting = children.take_outlasting();
    drop((ports, stack.node, children, restarter));
    if let Some(e) = &internal_error {
        // After arming, an error still ends in a report (exit 1): the run it ended is worth one.
        rt::error!("error: the run ended on an internal error: {e}");
    }
    let f = Finished {
        obs,
        faults: faults.faults().to_vec(),
        health,
        records,
        armed_ns,
        stopped_ns,
        cpu_dma_latency_us: dma.as_ref().map(|(_, us)| *us),
        shield,
        supervisor_rt,
        run_id,
        recording,
        real_time,
    };
    drop(reserve);
    let seal = |report: &mut RunReport| seal_recording(rec_thread, report);
    let written = write_report(&opts.report_options(), f, reported, seal);
    // The bridge answers for the report a while (`fleet.linger_s`), then the run's directory goes.
    crate::launch::children::end_outlasting(outlasting, opts.cfg.fleet.linger_s);
    drop(stack.dir);
    Ok(written)
}

/// The monitor's loop, from the arming to the run's end: every tick, `phase` after the plant's tick
/// on the run's grid, and at once when a child exits (its pidfd becomes readable). Then the thread
/// is an ordinary one again and the last partial interval goes to the report thread. When it stopped.
fn monitor_to_the_end(mon: &mut Monitor, timer: &rt::sys::DeadlineTimer, phase: u64) -> u64 {
    let armed_ns = mon.armed_ns;
    let first = rt::schedule::first_deadline(armed_ns, MONITOR_PERIOD_NS, phase, armed_ns);
    let pidfds = mon.children.pidfds.clone();
    let grid = (MONITOR_PERIOD_NS, first);
    rt::schedule::run_periodic_watching(grid, &pidfds.0, timer, |w, now, _| mon.on_wake(w, now));
    let stopped_ns = monotonic_ns();
    // The rest is ordinary work: at SCHED_FIFO, removing the run's directory while a process of the
    // run still used it on the same CPU livelocked in the kernel (rmdir's dentry shrink spinning
    // against the preempted user: priority inversion). Back to SCHED_OTHER on every allowed CPU.
    rt::priority::make_normal_thread(&rt::priority::allowed_cpus());
    mon.obs.interval.end_ns = stopped_ns;
    let last = std::mem::replace(&mut mon.obs.interval, Box::new(HistogramSet::new()));
    let _ = mon.report.to.send(ToReporter::Interval(last));
    stopped_ns
}

/// How the run ended, for the recording's last line and the live view's clients: its level, and the
/// words (a safe stop names its trigger).
fn last_word(
    safe_stop: &Option<crate::monitor::SafeStop>,
    interrupted: bool,
    internal_error: Option<&str>,
) -> (crate::record::live::Level, String) {
    use crate::record::live::Level;
    match (safe_stop, internal_error) {
        (Some(s), _) => (
            Level::Error,
            format!(
                "SAFE STOP: {}{}; the run ended",
                s.trip.reason_name(),
                triggers::Trip::value_text(s.trip.value, s.trip.limit)
            ),
        ),
        (None, Some(e)) => (
            Level::Error,
            format!("the run ended on an internal error: {e}"),
        ),
        (None, None) if interrupted => (Level::Info, "the run was stopped in order".into()),
        (None, None) => (Level::Info, "the run completed".into()),
    }
}

/// The stealers of the config's `steal` faults, one per CPU, ready before anything starts: refused
/// (nothing started) when the run is not real-time or SCHED_FIFO 99 is not permitted.
fn spawn_stealers(opts: &RunOptions) -> Result<Vec<Stealer>, Refusal> {
    let mut cpus: Vec<usize> = (opts.cfg.faults.inject.iter())
        .filter(|f| f.kind == robot_config::FaultKind::Steal)
        .filter_map(|f| f.cpu)
        .collect();
    cpus.sort_unstable();
    cpus.dedup();
    if !cpus.is_empty() && !opts.realtime() {
        return Err(Refusal::StealNeedsRealTime);
    }
    cpus.into_iter()
        .map(|c| Stealer::spawn(c).map_err(Refusal::Steal))
        .collect()
}

/// Where each source of lateness runs, for the stall classifier: the plant, the monitor and the
/// estimator, and the report thread when it has one CPU of its own.
fn stall_placement(cfg: &Config, housekeeping: &[usize]) -> Placement {
    let r = &cfg.realtime;
    Placement {
        loops: ipc_types::PerLoop::from_fn(|l| r.cpu(l)),
        sentinel: match housekeeping {
            [c] => Some(*c),
            _ => None,
        },
    }
}

/// Where the supervisor's ordinary threads (report, recorder, live view) run, and whether at the
/// housekeeping real-time priority: (their CPUs, real time).
pub fn housekeeping(cfg: &Config, no_rt: bool) -> (Vec<usize>, bool) {
    (housekeeping_cpus(cfg), realtime(cfg, no_rt))
}

/// The CPUs the supervisor's ordinary threads use: every allowed CPU but those of the control
/// CPU's loops, when one is left; else every allowed CPU.
fn housekeeping_cpus(cfg: &Config) -> Vec<usize> {
    let allowed = rt::priority::allowed_cpus();
    let busy = cfg.realtime.control_cpus();
    let spare: Vec<usize> = (allowed.iter().copied())
        .filter(|c| !busy.contains(c))
        .collect();
    if spare.is_empty() { allowed } else { spare }
}

/// The report thread (an ordinary thread) and the monitor's channels to it.
fn spawn_reporter(
    armed_ns: u64,
    events: Feeds,
    cpus: (Vec<usize>, bool),
    (placement, ipc): (Placement, (ipc_types::RunId, std::path::PathBuf)),
) -> Result<(ReportLink, std::thread::JoinHandle<Reported>), LaunchError> {
    let (to_rep, rep_rx) = sync_channel::<ToReporter>(256);
    let (empty_tx, empty_rx) = sync_channel::<Box<HistogramSet>>(4);
    for _ in 0..2 {
        empty_tx
            .send(Box::new(HistogramSet::new()))
            .expect("channel open");
    }
    let progress = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let watchdog = crate::report::service::Watchdog::from_env(progress.clone());
    let horizon = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let seen = horizon.clone();
    let thread = std::thread::Builder::new()
        .name("report".into())
        // Memory is locked: keep the stack small, it is all resident (512 KiB: the status and
        // events on iceoryx2 copy 16 KiB messages through it).
        .stack_size(512 * 1024)
        .spawn(move || {
            reporter(
                rep_rx,
                empty_tx,
                armed_ns,
                cpus,
                events,
                (placement, watchdog, seen),
                ipc,
            )
        })
        .map_err(|e| LaunchError::Thread("report", e))?;
    let link = ReportLink {
        to: to_rep,
        empty: empty_rx,
        progress,
        horizon,
    };
    Ok((link, thread))
}

/// The recorder's report, with what the monitor dropped; an error of the recorder is reported, not
/// fatal (the run's report is worth more than its recording).
fn finish_recording(
    recorder: Option<&crate::record::Recorder>,
    link: &RecordLink,
) -> Option<RecordingReport> {
    // None: the thread ended early; `seal_recording` says why.
    let mut r = recorder?.recorded()?;
    for (c, n) in crate::record::CHANNELS.iter().zip(link.dropped) {
        r.dropped.insert(c.to_string(), n);
    }
    Some(r)
}

/// Attaches the report to the recording and ends the file with its summary; the report takes the
/// file's final size, and whether it ended as planned.
fn seal_recording(recorder: Option<crate::record::Recorder>, report: &mut RunReport) {
    let Some(recorder) = recorder else { return };
    let json = serde_json::to_vec_pretty(&*report).ok();
    match recorder.seal(json) {
        Ok(sealed) => {
            if let Some(e) = &sealed.error {
                rt::error!(
                    "error: the recording ended early: {e}; run.mcap keeps every chunk written before it"
                );
            }
            if let Some(r) = &mut report.recording {
                (r.bytes, r.complete, r.error) = (sealed.bytes, sealed.complete, sealed.error);
            }
        }
        Err(e) => rt::error!("error: {e}"),
    }
}
