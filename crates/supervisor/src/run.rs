//! `supervisor run`: start the children one after another, arm them, monitor every deadline at 1 kHz,
//! stop the robot in order (or safely), end the children, and report.

use std::os::unix::fs::DirBuilderExt as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::sync_channel;

use anyhow::{Context, Result, anyhow, bail};
use ipc_types::{DriveMode, MONITOR_PERIOD_NS, RunPrefix, SupervisorMode};
use robot_config::units::{ms_to_ns, ns_to_ms, ns_to_s};
use robot_config::{Config, Process};
use rt::clock::monotonic_ns;

use crate::children::{Children, RunFiles, remove_stale_runs};
use crate::fault_schedule::{FaultSchedule, ScheduledFault};
use crate::health::ChildHealth;
use crate::launcher::ChildLaunch;
use crate::metrics::HistogramSet;
use crate::monitor::{Monitor, ReportLink, SafeStop, hang_limits};
use crate::observer::Observer;
use crate::ports::{Ports, drain_heartbeats};
use crate::report::{
    Allocations, CpuPlacement, FaultRecord, Privileges, RealtimeReport, RestartRecord, RunReport,
    SafeStopRecord, StallRecord, StallSummary, TimingReport, percentiles, write_dump,
};
use crate::reporter::{Reported, ToReporter, reporter};

/// What `supervisor run` was asked to do.
pub struct RunOptions {
    pub cfg: Config,
    pub duration_s: f64,
    pub report_dir: PathBuf,
    pub prefix: RunPrefix,
    pub no_rt: bool,
    pub bin_dir: PathBuf,
}

/// Runs the stack; the report says how it ended (exit code 0 or 3). Errors are internal (exit 1).
pub fn run(opts: RunOptions, interrupted: Arc<AtomicBool>) -> Result<RunReport> {
    let cfg = &opts.cfg;
    let prefix = &opts.prefix;
    let (files, config_file) = prepare_run(&opts)?;
    let ipc_root = files.root.clone();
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
    let mut health = [ChildHealth::started(hang_limits(cfg)); 3];
    // Start the children one after another, each ready before the next.
    for p in [Process::Plant, Process::Estimator, Process::Controller] {
        start_child(
            p,
            &launch,
            &mut children,
            &mut ports,
            &mut health,
            cfg,
            &interrupted,
        )?;
    }
    // Discard what was published before arming.
    ports.discard_pending();

    let armed_ns = monotonic_ns();
    let (link, rep_thread) = spawn_reporter(armed_ns)?;
    let rt_status = rt::priority::make_realtime(
        "supervisor",
        cfg.realtime.enabled && !opts.no_rt,
        cfg.realtime.monitor_priority,
        cfg.realtime.monitor_cpu,
    );
    ports.publish(SupervisorMode::Run, false, armed_ns);
    let pidfds = children.pidfds.clone();
    let mut mon = Monitor::new(
        cfg,
        ports,
        children,
        launch,
        health,
        armed_ns,
        opts.duration_s,
        interrupted,
        link,
    );
    // Every tick, and at once when a child exits (its pidfd becomes readable).
    rt::schedule::run_periodic_watching(
        MONITOR_PERIOD_NS,
        armed_ns + MONITOR_PERIOD_NS,
        &pidfds,
        |w, now, _| mon.on_wake(w, now),
    );
    let stopped_ns = monotonic_ns();
    mon.close_records();
    // The last partial interval, then the report thread ends.
    mon.obs.interval.end_ns = stopped_ns;
    let last = std::mem::replace(&mut mon.obs.interval, Box::new(HistogramSet::new()));
    let _ = mon.report.to.send(ToReporter::Interval(last));
    let Monitor {
        obs,
        faults,
        safe_stop,
        health,
        restart_records,
        internal_error,
        interrupted_seen,
        ports,
        children,
        report: link,
        ..
    } = mon;
    drop(link);
    let reported = rep_thread
        .join()
        .map_err(|_| anyhow!("report thread panicked"))?;
    // Nothing of the run is left when the report is written.
    drop((ports, node, children, files));
    if let Some(e) = internal_error {
        return Err(e);
    }
    write_report(
        &opts,
        Finished {
            obs,
            faults,
            safe_stop,
            health,
            restart_records,
            interrupted: interrupted_seen,
            armed_ns,
            stopped_ns,
            supervisor_rt: rt_status,
        },
        reported,
    )
}

/// What the monitor left when it ended.
struct Finished {
    obs: Observer,
    faults: FaultSchedule,
    safe_stop: Option<SafeStop>,
    health: [ChildHealth; 3],
    restart_records: Vec<RestartRecord>,
    interrupted: bool,
    armed_ns: u64,
    stopped_ns: u64,
    supervisor_rt: rt::priority::RtStatus,
}

/// Writes the interval logs, the dump of a safe stop and report.json into the report directory.
fn write_report(opts: &RunOptions, f: Finished, reported: Reported) -> Result<RunReport> {
    let dir = &opts.report_dir;
    let mut files_written = reported.logs.write(dir)?;
    let safe = match &f.safe_stop {
        None => None,
        Some(s) => {
            let dump = "last_cycles.csv".to_string();
            write_dump(&dir.join(&dump), &f.obs.ring)?;
            files_written.push(dump.clone());
            Some(safe_stop_record(
                s,
                &f.obs,
                f.armed_ns,
                &reported.stalls,
                dump,
            ))
        }
    };
    let report = RunReport::assemble(ReportParts {
        opts,
        armed_duration_s: ns_to_s(f.stopped_ns - f.armed_ns),
        interrupted: f.interrupted,
        obs: &f.obs,
        health: &f.health,
        supervisor_rt: f.supervisor_rt,
        faults: f.faults.faults(),
        stalls: &reported.stalls,
        safe_stop: safe,
        restarts: f.restart_records,
        files: files_written,
    });
    report.write_json(dir)?;
    Ok(report)
}

/// Before anything starts: stale runs cleaned, the run's private directory (refused when a run of this
/// prefix is active), the report directory and the config the children read.
fn prepare_run(opts: &RunOptions) -> Result<(RunFiles, PathBuf)> {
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
    std::fs::write(&config_file, opts.cfg.to_toml()).context("writing config.toml")?;
    Ok((files, config_file))
}

/// The report thread (an ordinary thread) and the monitor's channels to it.
fn spawn_reporter(armed_ns: u64) -> Result<(ReportLink, std::thread::JoinHandle<Reported>)> {
    let (to_rep, rep_rx) = sync_channel::<ToReporter>(256);
    let (empty_tx, empty_rx) = sync_channel::<Box<HistogramSet>>(4);
    for _ in 0..2 {
        empty_tx
            .send(Box::new(HistogramSet::new()))
            .expect("channel open");
    }
    let allowed = rt::priority::allowed_cpus();
    let thread = std::thread::Builder::new()
        .name("report".into())
        // Memory is locked: keep the stack small, it is all resident.
        .stack_size(256 * 1024)
        .spawn(move || reporter(rep_rx, empty_tx, armed_ns, allowed))?;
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
    armed_duration_s: f64,
    interrupted: bool,
    obs: &'a Observer,
    health: &'a [ChildHealth; 3],
    supervisor_rt: rt::priority::RtStatus,
    faults: &'a [ScheduledFault],
    stalls: &'a [StallRecord],
    safe_stop: Option<SafeStopRecord>,
    restarts: Vec<RestartRecord>,
    files: Vec<String>,
}

impl RunReport {
    /// The report of a finished run, from its parts.
    fn assemble(p: ReportParts) -> RunReport {
        let (cfg, obs) = (&p.opts.cfg, p.obs);
        let (realtime, hot_loop_allocations, ipc_allocations) =
            child_figures(p.health, p.supervisor_rt);
        let mut files = vec!["report.json".to_string(), "config.toml".to_string()];
        files.extend(p.files);
        let r = &cfg.realtime;
        RunReport {
            prefix: p.opts.prefix.to_string(),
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
        }
    }
}

fn fault_record(f: &ScheduledFault) -> FaultRecord {
    FaultRecord {
        at_s: f.fault.at_s,
        kind: format!("{:?}", f.fault.kind).to_lowercase(),
        target: f.fault.target.map(|t| t.name().to_string()),
        for_s: f.fault.for_s,
        fired: f.fired_at_tick.is_some(),
    }
}

/// Starts one child and waits, publishing Standby, until it reports ready.
fn start_child(
    p: Process,
    launch: &ChildLaunch,
    children: &mut Children,
    ports: &mut Ports,
    health: &mut [ChildHealth; 3],
    cfg: &Config,
    interrupted: &AtomicBool,
) -> Result<()> {
    let child = launch
        .spawn(p)
        .map_err(|e| anyhow!("startup failed: {e:#}"))?;
    children.set(p, child);
    let limits = hang_limits(cfg);
    let deadline = monotonic_ns() + ms_to_ns(cfg.safety.startup_timeout_ms);
    loop {
        let now = monotonic_ns();
        ports.publish(SupervisorMode::Standby, false, now);
        drain_heartbeats(ports, health, limits);
        if health[p as usize].is_ready() {
            return Ok(());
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

/// What the children's last heartbeats say: privileges granted, and the allocations in their loops
/// (with the supervisor monitor's own).
fn child_figures(
    health: &[ChildHealth; 3],
    supervisor: rt::priority::RtStatus,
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
