//! `supervisor run`: start the children one after another, arm them, monitor every deadline at 1 kHz,
//! stop the robot in order (or safely), end the children, and report.

use std::ops::ControlFlow;
use std::os::unix::fs::DirBuilderExt as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::sync_channel;

use anyhow::{Context, Result, anyhow, bail};
use ipc_types::{ChildState, DriveMode, RunPrefix, StopReason, SupervisorMode, Versioned};
use robot_config::{Config, FaultKind, Process};
use rt::clock::monotonic_ns;

use crate::children::{Children, RunFiles, remove_stale_runs};
use crate::launcher::ChildLaunch;
use crate::metrics::HistogramSet;
use crate::observer::Observer;
use crate::ports::{ChildHealth, Ports, drain_heartbeats};
use crate::report::{
    Allocations, FaultRecord, Privileges, RealtimeReport, RestartRecord, RunReport, SafeStopRecord,
    percentiles, write_dump,
};
use crate::reporter::{Status, ToReporter, reporter};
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
    ports.discard_pending();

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
                    if let Some(_status) = children.reap_on_wake(p, !periodic) {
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
                        phase = begin_shutdown(&children, now);
                    }
                }
                Phase::SafeStopping { since_ns } => {
                    let plant_gone = children.pid(Process::Plant).is_none();
                    if obs.held_ns.is_some() || plant_gone || now - since_ns > 2_000_000_000 {
                        mode = SupervisorMode::Shutdown;
                        phase = begin_shutdown(&children, now);
                    }
                }
                Phase::ShuttingDown { since_ns } => {
                    for p in Process::ALL {
                        children.reap_on_wake(p, !periodic);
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
                let last = obs.ring.last().and_then(|c| c.command);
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
    let (realtime, hot_loop_allocations, ipc_allocations) = child_figures(&health, rt_status);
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
        hot_loop_allocations,
        ipc_allocations,
        safe_stop: safe,
        estimator_restarts: restart_records,
        faults_injected: fault_records,
        files: files_written,
    };
    report.write_json(dir)?;
    Ok(report)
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

/// Enters the end of the run: stopped (SIGSTOPped) children are continued once, so they hear it.
fn begin_shutdown(children: &Children, now: u64) -> Phase {
    for p in Process::ALL {
        children.signal(p, libc::SIGCONT);
    }
    Phase::ShuttingDown { since_ns: now }
}
