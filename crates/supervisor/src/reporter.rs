//! The report thread (an ordinary thread, off the monitor): prints the status line once a second and
//! each host stall as it happens, samples the hypervisor's steal time per CPU to tell a stalled vCPU
//! from a process that did not run, and writes the interval histograms into the `.hlog` buffers. It
//! polls its channel, so the monitor's `try_send` never takes a lock it shares.

use std::collections::VecDeque;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};

use robot_config::units::{ns_to_ms, ns_to_s};

use crate::events::EventLog;
use crate::fault_schedule::FaultAction;
use crate::hlog::IntervalLogs;
use crate::metrics::{HistogramSet, Metric};
use crate::observer::Observer;
use crate::report::StallRecord;
use crate::safety::{Notice, Trip};
use crate::stall::{StallEvent, StealSample, classify_with_steal, parse_steal};
use robot_config::Process;

/// Messages to the report thread (it polls; the monitor never blocks on it).
pub(crate) enum ToReporter {
    Status(Status),
    Interval(Box<HistogramSet>),
    Stall(StallEvent),
    /// A safe stop began at this instant, ns, on this trigger.
    SafeStop(u64, Trip),
    /// Something worth a line at once (at this instant, ns).
    Event(u64, Event),
}

/// What the monitor reports as it happens (printed by the report thread, never by the monitor).
#[derive(Clone, Copy, Debug)]
pub(crate) enum Event {
    /// A child exited: its exit status (code or signal).
    ChildExited(Process, std::process::ExitStatus),
    /// A fault of the schedule fired.
    FaultFired(FaultAction),
    /// An estimator restart was asked for.
    EstimatorRestart,
    /// A warning of the data triggers, or a missed-command streak that ended.
    Notice(Notice),
    /// The shutdown began (the end of the run, Ctrl-C or after a safe stop).
    ShutdownBegan,
    /// The children did not exit in time and were killed.
    ChildrenKilled,
}

/// How a child ended, in words: "exit status 1", "killed by signal 9 (SIGKILL)".
pub(crate) fn describe_exit(st: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt as _;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(sig)) => format!("killed by signal {sig} ({})", signal_name(sig)),
        _ => format!("{st}"),
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        s if s == rt::sys::SIGKILL => "SIGKILL",
        s if s == rt::sys::SIGTERM => "SIGTERM",
        s if s == rt::sys::SIGINT => "SIGINT",
        s if s == rt::sys::SIGSTOP => "SIGSTOP",
        s if s == rt::sys::SIGCONT => "SIGCONT",
        s if s == rt::sys::SIGPIPE => "SIGPIPE",
        6 => "SIGABRT",
        11 => "SIGSEGV",
        _ => "another signal",
    }
}

impl Event {
    fn kind(&self) -> &'static str {
        match self {
            Event::ChildExited(..) => "child-exited",
            Event::FaultFired(_) => "fault",
            Event::EstimatorRestart => "restart",
            Event::Notice(Notice::MissedCommandStreak { .. }) => "missed-commands",
            Event::Notice(_) => "warning",
            Event::ShutdownBegan | Event::ChildrenKilled => "phase",
        }
    }

    /// The event's figures, for tools.
    fn fields(&self) -> serde_json::Value {
        use std::os::unix::process::ExitStatusExt as _;
        match self {
            Event::ChildExited(p, st) => serde_json::json!({
                "process": p.name(), "exit_code": st.code(), "signal": st.signal(),
            }),
            Event::FaultFired(FaultAction::Signal(p, sig)) => {
                serde_json::json!({"process": p.name(), "signal": sig})
            }
            Event::FaultFired(FaultAction::NanCommands) => {
                serde_json::json!({"process": "controller", "fault": "nan-command"})
            }
            Event::Notice(Notice::TdeErrorWarning { axis, value, level }) => serde_json::json!({
                "warning": "tde_error", "axis": axis, "value": value, "level": level,
            }),
            Event::Notice(Notice::AdaptiveGainWarning { axis, value, level }) => {
                serde_json::json!({
                    "warning": "adaptive_gain", "axis": axis, "value": value, "level": level,
                })
            }
            Event::Notice(Notice::MissedCommandStreak { ticks }) => {
                serde_json::json!({"plant_ticks": ticks})
            }
            Event::EstimatorRestart | Event::ShutdownBegan | Event::ChildrenKilled => {
                serde_json::Value::Null
            }
        }
    }
}

const AXES: [&str; 2] = ["x", "y"];

fn describe_event(at_s: f64, e: &Event) -> String {
    match e {
        Event::ChildExited(p, st) => {
            format!(
                "{} exited at {at_s:.3} s: {}",
                p.binary(),
                describe_exit(st)
            )
        }
        Event::FaultFired(FaultAction::Signal(p, sig)) => format!(
            "fault at {at_s:.3} s: {} sent to {}",
            signal_name(*sig),
            p.binary()
        ),
        Event::FaultFired(FaultAction::NanCommands) => {
            format!("fault at {at_s:.3} s: the controller sends NaN commands from now on")
        }
        Event::EstimatorRestart => {
            format!("restarting estimator-proc at {at_s:.3} s from its last estimates")
        }
        Event::Notice(Notice::TdeErrorWarning { axis, value, level }) => format!(
            "warning at {at_s:.3} s: TDE error on {} at {value:.3} m/s^2 (10 ms mean), above {level}",
            AXES[*axis]
        ),
        Event::Notice(Notice::AdaptiveGainWarning { axis, value, level }) => format!(
            "warning at {at_s:.3} s: adaptive gain W on {} at {value:.3}, above {level:.3}",
            AXES[*axis]
        ),
        Event::Notice(Notice::MissedCommandStreak { ticks }) => {
            format!("the plant ran {ticks} ticks in a row on a stale command, until {at_s:.3} s")
        }
        Event::ShutdownBegan => format!("shutting down at {at_s:.3} s"),
        Event::ChildrenKilled => format!(
            "children still running {:.1} s into the shutdown at {at_s:.3} s: killed",
            crate::phase::SHUTDOWN_KILL_AFTER_NS as f64 / 1e9
        ),
    }
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct Status {
    pub(crate) armed_s: f64,
    pub(crate) states: u64,
    pub(crate) worst_wake_ns: u64,
    pub(crate) worst_wake_so_far_ns: u64,
    pub(crate) missed: u64,
    pub(crate) k_hat: [f64; 2],
    pub(crate) d_hat: [f64; 2],
    pub(crate) w: [f64; 2],
}

impl Status {
    /// The status of the second that ends now (the observer's window starts again).
    pub(crate) fn of(obs: &mut Observer, armed_s: f64) -> Status {
        let (states, worst) = obs.take_window();
        let last = obs.ring.last().and_then(|c| c.command);
        Status {
            armed_s,
            states,
            worst_wake_ns: worst,
            worst_wake_so_far_ns: obs.total.get(Metric::PlantWakeLatency).max(),
            missed: obs.counts.missed_commands,
            k_hat: obs.control.stiffness_estimate,
            d_hat: obs.control.damping_estimate,
            w: last.map(|c| c.adaptive_gain).unwrap_or([0.0; 2]),
        }
    }
}

/// What the report thread hands back at the end.
pub(crate) struct Reported {
    pub(crate) logs: IntervalLogs,
    pub(crate) stalls: Vec<StallRecord>,
    /// Whether `events.jsonl` was written to the end.
    pub(crate) events_complete: bool,
}

/// How often steal time is sampled, and how long after a stall the sample that closes it is taken.
const POLL_MS: u64 = 20;
const STEAL_AFTER_NS: u64 = 30_000_000;
/// Steal samples kept (about 4 s).
const STEAL_KEPT: usize = 200;
fn steal_now(user_hz: u64) -> Option<StealSample> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    Some(StealSample {
        at_ns: rt::clock::monotonic_ns(),
        steal_ns: parse_steal(&text, user_hz),
    })
}

/// The newest sample at or before `t`, and the oldest at or after `t2`.
fn bracket(
    samples: &VecDeque<StealSample>,
    t: u64,
    t2: u64,
) -> Option<(&StealSample, &StealSample)> {
    let before = samples.iter().rev().find(|s| s.at_ns <= t)?;
    let after = samples.iter().find(|s| s.at_ns >= t2)?;
    Some((before, after))
}

fn classify(e: &StallEvent, samples: &VecDeque<StealSample>, base_ns: u64) -> StallRecord {
    let (kind, steal) = match bracket(samples, e.start_ns, e.end_ns) {
        Some((b, a)) => {
            let (k, most) = classify_with_steal(e, b, a);
            (k, most)
        }
        None => (e.kind, None),
    };
    StallRecord {
        at_s: ns_to_s(e.start_ns.saturating_sub(base_ns)),
        length_ms: ns_to_ms(e.length_ns()),
        plant_late_ms: ns_to_ms(e.plant_ns),
        monitor_late_ms: ns_to_ms(e.monitor_ns),
        kind,
        steal_cpu: steal.map(|(c, _)| c),
        steal_ms: steal.map(|(_, d)| ns_to_ms(d)),
        while_running: e.while_running,
        safe_stop_followed: false,
    }
}

/// Whether a safe stop began within 1 s after the stall ended.
fn followed(e: &StallEvent, safe_stop_ns: Option<u64>) -> bool {
    safe_stop_ns.is_some_and(|t| t + 1_000_000 >= e.end_ns && t <= e.end_ns + 1_000_000_000)
}

fn describe_stall(r: &StallRecord) -> String {
    format!(
        "stall {:.1} ms at {:.2} s, {}{}, {}",
        r.length_ms,
        r.at_s,
        r.kind.describe(),
        match (r.steal_cpu, r.steal_ms) {
            (Some(c), Some(ms)) => format!(" (steal on cpu{c} +{ms:.0} ms)"),
            _ => String::new(),
        },
        match (r.while_running, r.safe_stop_followed) {
            (true, false) => "nothing tripped",
            (true, true) => "a safe stop followed",
            (false, _) => "during the stop",
        }
    )
}

fn stall_event(events: &mut EventLog, r: &StallRecord, at_ns: u64) {
    let mut fields = serde_json::to_value(r).unwrap_or_default();
    if let Some(f) = fields.as_object_mut() {
        f.remove("at_s");
        if let Some(k) = f.remove("kind") {
            f.insert("stall_kind".into(), k);
        }
    }
    events.emit(at_ns, "stall", &describe_stall(r), fields);
}

fn print_status(s: &Status, note: &str) {
    rt::say!(
        "[{:6.1} s] rate {:4} Hz  missed {:3}  worst wake {:7.1} us (so far {:7.1} us)  k_hat [{:.3}, {:.3}]  d_hat [{:.3}, {:.3}]  W [{:.3}, {:.3}]{note}",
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
    );
}

pub(crate) fn reporter(
    rx: Receiver<ToReporter>,
    empty: SyncSender<Box<HistogramSet>>,
    base_ns: u64,
    (allowed_cpus, fifo): (Vec<usize>, bool),
    mut events: EventLog,
) -> Reported {
    rt::priority::make_housekeeping_thread(&allowed_cpus, fifo);
    events.emit(
        base_ns,
        "phase",
        "armed: the run begins",
        serde_json::Value::Null,
    );
    let user_hz = rt::sys::clock_ticks_per_s();
    let mut logs = IntervalLogs::new(base_ns);
    let mut samples: VecDeque<StealSample> = VecDeque::with_capacity(STEAL_KEPT + 1);
    let mut pending: Vec<StallEvent> = Vec::new();
    let mut stalls = Vec::new();
    let mut last_sample = 0u64;
    let mut safe_stop_ns: Option<u64> = None;
    loop {
        let now = rt::clock::monotonic_ns();
        if now.saturating_sub(last_sample) >= POLL_MS * 1_000_000
            && let Some(s) = steal_now(user_hz)
        {
            last_sample = s.at_ns;
            samples.push_back(s);
            if samples.len() > STEAL_KEPT {
                samples.pop_front();
            }
        }
        // Stalls are classified once a steal sample after them exists.
        pending.retain(|e| {
            if last_sample < e.end_ns + STEAL_AFTER_NS {
                return true;
            }
            let mut r = classify(e, &samples, base_ns);
            r.safe_stop_followed = followed(e, safe_stop_ns);
            stall_event(&mut events, &r, e.start_ns);
            stalls.push(r);
            false
        });
        match rx.try_recv() {
            Ok(ToReporter::Status(s)) => print_status(&s, &events.take_note()),
            Ok(ToReporter::Interval(mut set)) => {
                logs.append(&set);
                set.reset();
                let _ = empty.try_send(set);
            }
            Ok(ToReporter::Stall(e)) => pending.push(e),
            Ok(ToReporter::SafeStop(at_ns, t)) => {
                safe_stop_ns = Some(at_ns);
                let text = format!(
                    "SAFE STOP at {:.3} s: {}{} (value {}, limit {})",
                    ns_to_s(at_ns.saturating_sub(base_ns)),
                    t.reason.name(),
                    t.process
                        .map(|p| format!(" of {}", p.name()))
                        .unwrap_or_default(),
                    t.value,
                    t.limit
                );
                let fields = serde_json::json!({
                    "reason": t.reason.name(),
                    "process": t.process.map(|p| p.name()),
                    "axis": t.axis,
                    "value": t.value,
                    "limit": t.limit,
                });
                events.emit(at_ns, "safe-stop", &text, fields);
            }
            Ok(ToReporter::Event(at_ns, e)) => {
                let text = describe_event(ns_to_s(at_ns.saturating_sub(base_ns)), &e);
                events.emit(at_ns, e.kind(), &text, e.fields());
            }
            Err(TryRecvError::Empty) => {
                std::thread::sleep(std::time::Duration::from_millis(POLL_MS))
            }
            Err(TryRecvError::Disconnected) => {
                if let Some(s) = steal_now(user_hz) {
                    samples.push_back(s);
                }
                for e in &pending {
                    let mut r = classify(e, &samples, base_ns);
                    r.safe_stop_followed = followed(e, safe_stop_ns);
                    stall_event(&mut events, &r, e.start_ns);
                    stalls.push(r);
                }
                let note = events.take_note();
                if !note.is_empty() {
                    rt::say!("supervisor:{note}");
                }
                return Reported {
                    logs,
                    stalls,
                    events_complete: events.file_ok(),
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_of_a_second_counts_its_states_and_starts_a_new_window() {
        let cfg = robot_config::Config::default();
        let mut obs = Observer::new(&cfg);
        for k in 1..=3u64 {
            let mut s = ipc_types::PlantState::new();
            s.seq = k;
            s.tick_ns = k * 1_000_000;
            s.wake_ns = s.tick_ns + 40_000 * k;
            s.missed_commands = k;
            obs.on_state(&s);
        }
        let st = Status::of(&mut obs, 1.0);
        assert_eq!((st.states, st.worst_wake_ns, st.missed), (3, 120_000, 3));
        assert!(st.worst_wake_so_far_ns >= 119_000);
        let st = Status::of(&mut obs, 2.0);
        assert_eq!((st.states, st.worst_wake_ns), (0, 0));
        assert!(st.worst_wake_so_far_ns >= 119_000);
    }
}
