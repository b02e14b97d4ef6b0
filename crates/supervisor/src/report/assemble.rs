//! The report of a finished run, made from the monitor's records by one function ([`assemble`]), and
//! its files written into the report directory ([`write_report`]). A report that cannot be written is
//! not lost: the error and the whole report go to stderr, and a safe stop still exits 3.

use std::io::Write as _;

use ipc_types::{DriveMode, Heartbeat, Loop, PerLoop, PerProcess, Process};
use robot_config::units::{ns_to_ms, ns_to_s};

use super::{
    FaultRecord, LoopPhases, Privileges, RealtimeReport, ReportError, RestartRecord, RunReport,
    SafeStopRecord, StallRecord, StallSummary, TimingReport, percentiles,
};
use crate::launch::launcher::Binaries;
use crate::monitor::fault_schedule::ScheduledFault;
use crate::monitor::metrics::Metric;
use crate::monitor::observer::Observer;
use crate::monitor::{Restart, RunRecords, SafeStop};
use crate::output::dir::ReportDir;
use crate::record::RecordingReport;
use crate::report::metadata::RunMetadata;
use crate::report::thread::Reported;
use crate::stack::health::ChildHealth;

/// What the report takes of the run's options.
pub(crate) struct ReportOptions<'a> {
    pub(crate) cfg: &'a robot_config::Config,
    pub(crate) report: &'a ReportDir,
    /// Where stack-plot is (it draws latency.png).
    pub(crate) bins: &'a Binaries,
    pub(crate) metadata: &'a RunMetadata,
    pub(crate) prefix: &'a ipc_types::RunPrefix,
    pub(crate) duration_s: f64,
}

/// What the monitor left when it ended: its records.
pub(crate) struct Finished {
    pub(crate) obs: Observer,
    pub(crate) faults: Vec<ScheduledFault>,
    pub(crate) health: PerProcess<ChildHealth>,
    /// The monitor's records of the run (the safe stop, restarts, forced stops, the interrupt, the
    /// internal error).
    pub(crate) records: RunRecords,
    pub(crate) armed_ns: u64,
    pub(crate) stopped_ns: u64,
    pub(crate) cpu_dma_latency_us: Option<u32>,
    /// What the run's CPU shield did.
    pub(crate) shield: rt::shield::ShieldReport,
    pub(crate) supervisor_rt: rt::priority::RtStatus,
    pub(crate) run_id: String,
    pub(crate) recording: Option<RecordingReport>,
    /// The plant's and the monitor's real-time factors, judged as the run went.
    pub(crate) real_time: crate::monitor::real_time::RealTimeJudge,
}

/// Writes the interval logs, the distributions, `latency.png`, the dump of a safe stop and
/// report.json into the report directory; the report. `seal` gets the report before report.json is
/// written (the recording attaches it, and gives back its file's final size).
pub(crate) fn write_report(
    opts: &ReportOptions,
    f: Finished,
    reported: Reported,
    seal: impl FnOnce(&mut RunReport),
) -> RunReport {
    let dir = opts.report;
    let mut failures: Vec<ReportError> = Vec::new();
    let mut files = Vec::new();
    if reported.events_complete {
        files.push("events.jsonl".to_string());
    }
    if let Some(lines) = &reported.events_in_order {
        let rewritten = dir.write_with("events.jsonl", |w| {
            lines.iter().try_for_each(|l| writeln!(w, "{l}"))
        });
        if let Err(e) = rewritten {
            failures.push(e);
        }
    }
    for written in [
        reported.logs.write(dir),
        super::hlog::write_distributions(dir, &f.obs.total),
    ] {
        match written {
            Ok(names) => files.extend(names),
            Err(e) => failures.push(e),
        }
    }
    let title = format!(
        "{} ({} preset): latency percentiles",
        f.run_id, opts.cfg.preset
    );
    let sampled = (Metric::ALL.iter()).any(|m| !f.obs.total.get(*m).is_empty());
    match draw_latency_png(opts, &title, sampled) {
        Ok(true) => files.push("latency.png".to_string()),
        Ok(false) => {}
        Err(e) => failures.push(e),
    }
    let safe = f.records.safe_stop.as_ref().map(|s| {
        let dump = "last_cycles.csv".to_string();
        let written = dir.write_with(&dump, |w| {
            super::dump::write_dump(w, &f.obs.ring, f.armed_ns)
        });
        match written {
            Ok(()) => files.push(dump.clone()),
            Err(e) => failures.push(e),
        }
        safe_stop_record(s, &f.obs, f.armed_ns, &reported.stalls, dump)
    });
    let mut report = assemble(opts, &f, &reported.stalls, safe, files);
    seal(&mut report);
    if let Err(e) = report.write_json(dir) {
        failures.push(e);
    }
    if !failures.is_empty() {
        for e in &failures {
            rt::error!("error: the report is incomplete: {e}");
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

/// `latency.png`, drawn by `stack-plot` (next to the supervisor) from the `.hgrm` files just written:
/// the supervisor links no plotting. Whether it was drawn; a missing `stack-plot` is a warning, and a
/// run without a single sample (`sampled` false) draws nothing.
fn draw_latency_png(opts: &ReportOptions, title: &str, sampled: bool) -> Result<bool, ReportError> {
    if !sampled {
        // A run interrupted at its arming: nothing to draw, and nothing wrong.
        rt::say!("supervisor: latency.png not drawn: the run ended before any loop was measured");
        return Ok(false);
    }
    let Some(bin) = &opts.bins.stack_plot else {
        rt::warn!(
            "supervisor: warning: latency.png not drawn: {} is missing (cargo build --release builds it)",
            opts.bins.dir.join("stack-plot").display()
        );
        return Ok(false);
    };
    let status = std::process::Command::new(bin)
        .arg("run")
        .arg(opts.report.path())
        .args(["--title", title])
        .stdin(std::process::Stdio::null())
        .status()
        .map_err(ReportError::io("running", bin.display().to_string()))?;
    if !status.success() {
        return Err(ReportError::Plot {
            bin: bin.display().to_string(),
            status,
        });
    }
    Ok(true)
}

/// The report of a run stopped in order during its start-up (INT, TERM, HUP, QUIT, USR1 or USR2
/// before arming): every process stopped, nothing ran; report.json is written beside config.toml, and
/// says `never-armed`.
pub(crate) fn never_armed(opts: &ReportOptions, shield: rt::shield::ShieldReport) -> RunReport {
    // config.toml was written before the first child started.
    let files = vec!["report.json".to_string(), "config.toml".to_string()];
    let report = RunReport {
        metadata: opts.metadata.clone(),
        prefix: opts.prefix.to_string(),
        preset: opts.cfg.preset.to_string(),
        requested_duration_s: opts.duration_s,
        outcome: "never-armed".to_string(),
        exit_code: 0,
        realtime: super::RealtimeReport {
            shield,
            ..super::RealtimeReport::default()
        },
        files,
        ..RunReport::default()
    };
    if let Err(e) = report.write_json(opts.report) {
        rt::error!("error: {e}");
    }
    report
}

/// The report of a finished run, from the monitor's records: the one place the report's types are
/// made.
pub(crate) fn assemble(
    opts: &ReportOptions,
    f: &Finished,
    stalls: &[StallRecord],
    safe_stop: Option<SafeStopRecord>,
    written: Vec<String>,
) -> RunReport {
    let (cfg, obs) = (&opts.cfg, &f.obs);
    let armed_duration_s = ns_to_s(f.stopped_ns - f.armed_ns);
    let mut files = vec!["report.json".to_string(), "config.toml".to_string()];
    files.extend(written);
    files.extend(f.recording.as_ref().map(|r| r.file.clone()));
    let last = |p| f.health[p].last;
    let forced_stop: Vec<String> = (Process::ALL.iter())
        .filter(|p| f.records.forced_stop[**p])
        .map(|p| p.binary().to_string())
        .collect();
    let count = |g: fn(&Heartbeat) -> u64, monitor: u64| {
        PerLoop::from_fn(|l| {
            l.process()
                .map_or(monitor, |p| last(p).map_or(0, |h| g(&h)))
        })
    };
    RunReport {
        metadata: opts.metadata.clone(),
        prefix: opts.prefix.to_string(),
        run_id: f.run_id.clone(),
        preset: cfg.preset.to_string(),
        requested_duration_s: opts.duration_s,
        armed_duration_s,
        outcome: match (&safe_stop, &f.records.internal_error, f.records.interrupted) {
            (Some(_), _, _) => "safe-stop",
            (None, Some(_), _) => "internal-error",
            (None, None, true) => "interrupted",
            (None, None, false) => "completed",
        }
        .to_string(),
        exit_code: match (
            &safe_stop,
            &f.records.internal_error,
            forced_stop.is_empty(),
        ) {
            (Some(_), _, _) => 3,
            (None, Some(_), _) => 1,
            (None, None, false) => 4,
            (None, None, true) => 0,
        },
        internal_error: f.records.internal_error.as_ref().map(|e| e.to_string()),
        forced_stop,
        realtime: realtime(f),
        timing: timing(opts, f, armed_duration_s),
        metrics: percentiles(&obs.total),
        stalls: StallSummary::of(stalls),
        counts: report_format::counts::Counts {
            notify_failures: super::service::failures(),
            ..obs.counts
        },
        control: obs.control,
        warnings: obs.safety.warnings,
        hot_loop_allocations: count(
            |h| h.hot_loop_allocations,
            rt::alloc_count::hot_allocations(),
        ),
        ipc_allocations: count(|h| h.ipc_allocations, rt::alloc_count::ipc_allocations()),
        safe_stop,
        restart_failures: f.records.restart_failures,
        given_up: (f.records.given_up.iter())
            .map(|p| p.name().to_string())
            .collect(),
        estimator_restarts: f
            .records
            .restarts
            .iter()
            .map(|r| restart_record(r, f.armed_ns))
            .collect(),
        faults_injected: f.faults.iter().map(fault_record).collect(),
        files,
        recording: f.recording.clone(),
    }
}

/// The privileges each loop was granted (the children's last heartbeats, the supervisor's own), and
/// the idle-state latency held.
fn realtime(f: &Finished) -> RealtimeReport {
    let loops = PerLoop::from_fn(|l| match l.process() {
        Some(p) => f.health[p]
            .last
            .map_or_else(Privileges::default, |h| Privileges {
                sched_fifo: h.fifo != 0,
                memory_locked: h.mlocked != 0,
            }),
        None => Privileges {
            sched_fifo: f.supervisor_rt.fifo,
            memory_locked: f.supervisor_rt.mlocked,
        },
    });
    // A process that never asks for SCHED_FIFO (the bridge) does not make a run "NOT real-time".
    let asks = robot_config::processes::asks_real_time;
    RealtimeReport {
        real_time: (loops.iter()).all(|(l, p)| !asks(l) || (p.sched_fifo && p.memory_locked)),
        loops,
        cpu_dma_latency_us: f.cpu_dma_latency_us,
        shield: f.shield.clone(),
    }
}

/// How the run kept time: the overrun policy, the real-time factor, where each loop ran and its phase.
fn timing(opts: &ReportOptions, f: &Finished, armed_duration_s: f64) -> TimingReport {
    let (cfg, obs) = (&opts.cfg, &f.obs);
    let period = cfg.timing.period_ns();
    TimingReport {
        overrun: cfg.timing.overrun.name().to_string(),
        sim_time_s: obs.control.sim_time_s,
        real_time_factor: obs.control.sim_time_s / armed_duration_s.max(1e-9),
        monitor_real_time_factor: f.real_time.overall()[1],
        worst_real_time_factor: f.real_time.worst[0],
        worst_monitor_real_time_factor: f.real_time.worst[1],
        cpu: PerLoop::from_fn(|l| cfg.realtime.cpu(l)),
        period_us: cfg.timing.period_us as f64,
        phase_us: LoopPhases::from_fn(|l| match l {
            Loop::Plant => (obs.last_state.filter(|s| s.seq > 0))
                .map(|s| (s.tick_ns.saturating_sub(f.armed_ns) % period) as f64 / 1e3),
            _ if robot_config::processes::on_its_own_clock(l) => {
                Some(cfg.timing.phase_ns(l) as f64 / 1e3)
            }
            _ => None,
        }),
    }
}

/// The report's record of one death of a process its row restarts.
fn restart_record(r: &Restart, armed_ns: u64) -> RestartRecord {
    RestartRecord {
        process: r.process.name().to_string(),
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
    let name = |n: Option<&'static str>| n.unwrap_or("?").to_string();
    SafeStopRecord {
        reason: s.trip.reason_name(),
        process: s.trip.process.map(|p| p.name().to_string()),
        axis: s.trip.axis,
        value: s.trip.value,
        limit: s.trip.limit,
        at_s,
        sim_time_s: s.trip.sim_time_s,
        detection_latency_ms: s.onset_ns.map(|o| ns_to_ms(s.at_ns.saturating_sub(o))),
        detection_ticks: s.detection_ticks,
        plant_brake_seq: last.map(|l| l.brake_seq).filter(|b| *b != u64::MAX),
        plant_brake_after_ticks: last.map(|l| l.brake_after_ticks).unwrap_or(0),
        stall_before: stalls
            .iter()
            .rev()
            .find(|r| {
                let end = r.at_s + r.length_ms * 1e-3;
                r.injected.is_none() && end <= at_s + 0.05 && end >= at_s - 1.0
            })
            .cloned(),
        stop_latency_braking_ms: ms(obs.braking_ns),
        stop_latency_held_ms: ms(obs.held_ns),
        plant_brake_cause: name(
            ipc_types::BrakeCause::from_wire(obs.plant_brake_cause).map(|c| c.name()),
        ),
        plant_final_mode: name(DriveMode::from_wire(obs.plant_mode).map(|m| m.name())),
        dump: Some(dump),
    }
}
