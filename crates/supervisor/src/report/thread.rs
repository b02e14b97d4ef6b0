//! The report thread (an ordinary thread, off the monitor): prints the status line once a second and
//! every event as it happens, keeps the stall book (`monitor::stall::book`: each host stall
//! classified from where every loop runs, this thread's own lateness, which is the sentinel of its
//! CPU, and the hypervisor's steal time per CPU), and writes the interval histograms into the
//! `.hlog` buffers. It polls its channel every 5 ms on absolute
//! deadlines, so the monitor's `try_send` never takes a lock it shares.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};

use robot_config::units::ns_to_s;

use crate::monitor::exits::signal_name;
use crate::monitor::fault_schedule::FaultAction;
use crate::monitor::metrics::HistogramSet;
use crate::monitor::outbox::{Event, Status, ToReporter};
use crate::monitor::stall::book::StallBook;
use crate::monitor::stall::{Placement, StallKind};
use crate::report::StallRecord;
use crate::report::events::EventLog;
use crate::report::hlog::IntervalLogs;
use crate::report::status_feed::StatusFeed;
use triggers::{Notice, Trip};

impl Event {
    fn kind(&self) -> &'static str {
        match self {
            Event::ChildExited(..) => "child-exited",
            Event::KilledAsHung { .. } => "hung",
            Event::FaultFired(_) => "fault",
            Event::Restart(..) => "restart",
            Event::Notice(Notice::MissedCommandStreak { .. }) => "missed-commands",
            Event::Notice(_) => "warning",
            Event::ShutdownBegan(_) | Event::ChildrenKilled => "phase",
            Event::RealTime(_) => "warning",
            Event::RestartFailed { .. } => "restart-failed",
            Event::GivenUp { .. } => "given-up",
            Event::Decision(_) => "decision",
        }
    }

    /// The event's figures, for tools.
    fn fields(&self) -> serde_json::Value {
        match self {
            Event::ChildExited(p, st, c) => {
                use std::os::unix::process::ExitStatusExt as _;
                serde_json::json!({
                    "process": p.name(), "exit_code": st.code(), "signal": st.signal(),
                    "cause": c.kind(),
                })
            }
            Event::KilledAsHung {
                process,
                silent_ms,
                limit_ms,
            } => serde_json::json!({
                "process": process.name(), "silent_ms": silent_ms, "limit_ms": limit_ms,
            }),
            Event::FaultFired(FaultAction::Signal(p, sig)) => {
                serde_json::json!({"process": p.name(), "signal": sig})
            }
            Event::FaultFired(FaultAction::NanCommands) => {
                serde_json::json!({"process": "controller", "fault": "nan-command"})
            }
            Event::FaultFired(FaultAction::Steal { cpu, for_ns }) => {
                serde_json::json!({"fault": "steal", "cpu": cpu, "for_ms": *for_ns as f64 / 1e6})
            }
            Event::Notice(Notice::TdeErrorWarning { axis, value, level }) => serde_json::json!({
                "warning": "tde_error", "axis": axis, "value": value, "level": level,
            }),
            Event::Notice(Notice::AdaptiveGainWarning { axis, value, level }) => {
                serde_json::json!({
                    "warning": "adaptive_gain", "axis": axis, "value": value, "level": level,
                })
            }
            Event::Notice(Notice::MissedCommandStreak { ticks, ended_sim_s }) => {
                serde_json::json!({"plant_ticks": ticks, "sim_time_s": ended_sim_s})
            }
            Event::Notice(Notice::DriveSaturated { motor, ticks }) => serde_json::json!({
                "warning": "drive_saturated", "motor": motor + 1, "plant_ticks": ticks,
            }),
            Event::Notice(Notice::MissedRateWarning { rate, level }) => serde_json::json!({
                "warning": "missed_rate", "rate": rate, "level": level,
            }),
            Event::RealTime(v) => {
                let (judged, factor, level) = v.parts();
                serde_json::json!({
                    "warning": judged.key(), "value": factor, "level": level,
                })
            }
            Event::RestartFailed {
                process,
                error,
                retry_ms,
            } => serde_json::json!({
                "process": process.name(), "error": error.to_string(), "retry_ms": retry_ms,
            }),
            Event::GivenUp {
                process,
                restarts,
                max,
            } => serde_json::json!({
                "process": process.name(), "restarts": restarts, "max_restarts": max,
            }),
            Event::Restart(process, resume) => serde_json::json!({
                "process": process.name(), "resume": resume.describe(),
            }),
            Event::ShutdownBegan(why) => serde_json::json!({ "why": why.words() }),
            Event::ChildrenKilled => serde_json::Value::Null,
            Event::Decision(d) => d.fields(),
        }
    }
}

const AXES: [&str; 2] = ["x", "y"];

/// A data trigger's warning, in words.
fn describe_notice(at_s: f64, n: &Notice) -> String {
    match n {
        Notice::TdeErrorWarning { axis, value, level } => format!(
            "warning at {at_s:.3} s: TDE error on {} at {value:.3} m/s^2 (10 ms mean), above {level}",
            AXES[*axis]
        ),
        Notice::AdaptiveGainWarning { axis, value, level } => format!(
            "warning at {at_s:.3} s: adaptive gain W on {} at {value:.3}, above {level:.3}",
            AXES[*axis]
        ),
        Notice::MissedCommandStreak { ticks, ended_sim_s } => format!(
            "the plant ran {ticks} ticks in a row on a stale command, until its simulated time \
             {ended_sim_s:.3} s (read at {at_s:.3} s)"
        ),
        Notice::DriveSaturated { motor, ticks } => format!(
            "warning at {at_s:.3} s: motor {} at its torque limit for {ticks} plant ticks: the \
             drive cannot give what the controller asks",
            motor + 1
        ),
        Notice::MissedRateWarning { rate, level } => format!(
            "warning at {at_s:.3} s: the plant ran {:.1} % of its periods on a stale command over \
             the last window, above {:.1} %: the controller is starved",
            rate * 100.0,
            level * 100.0
        ),
    }
}

fn describe_event(at_s: f64, e: &Event) -> String {
    match e {
        Event::ChildExited(p, _, cause) => {
            format!("{} exited at {at_s:.3} s: {}", p.binary(), cause.describe())
        }
        Event::KilledAsHung {
            process,
            silent_ms,
            limit_ms,
        } => format!(
            "{} silent for {silent_ms:.0} ms (limit {limit_ms:.0} ms) at {at_s:.3} s: killed as hung",
            process.binary()
        ),
        Event::FaultFired(FaultAction::Signal(p, sig)) => format!(
            "fault at {at_s:.3} s: {} sent to {}",
            signal_name(*sig),
            p.binary()
        ),
        Event::FaultFired(FaultAction::NanCommands) => {
            format!("fault at {at_s:.3} s: the controller sends NaN commands from now on")
        }
        Event::FaultFired(FaultAction::Steal { cpu, for_ns }) => format!(
            "fault at {at_s:.3} s: CPU {cpu} stolen for {:.0} ms (a SCHED_FIFO 99 busy loop)",
            *for_ns as f64 / 1e6
        ),
        Event::Restart(p, resume) => format!(
            "restarting {} at {at_s:.3} s {}",
            p.binary(),
            resume.describe()
        ),
        Event::Notice(n) => describe_notice(at_s, n),
        Event::RealTime(v) => {
            let (judged, factor, level) = v.parts();
            format!(
                "warning at {at_s:.3} s: {} was {factor:.2} over the last window, below {level}: \
                 it ran {:.0} % of the wall-clock time",
                judged.name(),
                factor * 100.0
            )
        }
        Event::RestartFailed {
            process,
            error,
            retry_ms,
        } => format!(
            "starting {} again failed at {at_s:.3} s: {error}; tried again in {retry_ms:.0} ms",
            process.binary()
        ),
        Event::GivenUp {
            process,
            restarts,
            max,
        } => format!(
            "{} died again at {at_s:.3} s after {restarts} restarts (at most {max} in the window): \
             not started again, the run goes on without it",
            process.binary()
        ),
        Event::ShutdownBegan(why) => format!("shutting down at {at_s:.3} s: {}", why.words()),
        Event::ChildrenKilled => format!(
            "children still running {:.1} s into the shutdown at {at_s:.3} s: killed",
            crate::monitor::phase::SHUTDOWN_KILL_AFTER_NS as f64 / 1e9
        ),
        Event::Decision(d) => d.describe(at_s),
    }
}

/// What the report thread hands back at the end.
pub(crate) struct Reported {
    pub(crate) logs: IntervalLogs,
    pub(crate) stalls: Vec<StallRecord>,
    /// Whether `events.jsonl` was written to the end.
    pub(crate) events_complete: bool,
    /// Its lines in time order, when they were written otherwise (see `EventLog::in_order`).
    pub(crate) events_in_order: Option<Vec<String>>,
}

/// How often the report thread polls its channel, ns (on absolute deadlines: its own lateness is the
/// sentinel of its CPU, for the stall book).
const POLL_NS: u64 = 5_000_000;

fn describe_stall(r: &StallRecord) -> String {
    let after = match (r.while_running, r.safe_stop_followed) {
        (true, false) => "nothing tripped",
        (true, true) => "a safe stop followed",
        (false, _) => "during the stop",
    };
    if let Some(p) = &r.injected {
        return format!(
            "{p} stopped {:.1} ms at {:.3} s by the injected fault (SIGSTOP), not the host: {after}",
            r.length_ms, r.at_s
        );
    }
    let what = match (r.kind, r.cpu, r.steal_cpu, r.steal_ms) {
        (StallKind::OneCpu, Some(c), Some(s), Some(ms)) if s == c && ms * 2.0 >= r.length_ms => {
            format!("CPU {c} stalled: the hypervisor took it (steal +{ms:.0} ms)")
        }
        (StallKind::OneCpu, Some(c), _, _) => {
            format!("CPU {c} stalled: a task above the loops held it (no steal)")
        }
        (k, _, Some(s), Some(ms)) if ms >= 1.0 => {
            format!("{} (steal on cpu{s} +{ms:.0} ms)", k.describe())
        }
        (k, _, _, _) => k.describe().to_string(),
    };
    format!(
        "stall {:.1} ms at {:.3} s, {what}, {after}",
        r.length_ms, r.at_s
    )
}

/// A stall at least this long always has its line on stderr, ms. The 2-10 ms stalls of a host that
/// steals come in bursts and are held back past five a second; one of 100 ms is a hundred periods
/// of the 1 kHz loops without motion, never to be lost among them.
pub const STALL_ALWAYS_SAID_MS: f64 = 100.0;

fn stall_event(events: &mut EventLog, r: &StallRecord, at_ns: u64) {
    let mut fields = serde_json::to_value(r).unwrap_or_default();
    if let Some(f) = fields.as_object_mut() {
        f.remove("at_s");
        if let Some(k) = f.remove("kind") {
            f.insert("stall_kind".into(), k);
        }
    }
    // A long or injected stall is never lost in a flood of short ones (a host that steals on its
    // own makes dozens of 2-10 ms stalls a second).
    if r.length_ms >= STALL_ALWAYS_SAID_MS || r.injected.is_some() {
        events.emit_always(at_ns, "stall", &describe_stall(r), fields);
    } else {
        events.emit(at_ns, "stall", &describe_stall(r), fields);
    }
    events.detail(at_ns, &stall_inputs(r));
}

/// What a stall was judged from (`-v`): how late each loop was, the steal time, the fault.
fn stall_inputs(r: &StallRecord) -> String {
    let late: Vec<String> = robot_config::processes::STALL_SOURCES
        .iter()
        .map(|l| format!("{} {:.3} ms", l.name(), r.late_ms[*l]))
        .collect();
    let steal = match (r.steal_cpu, r.steal_ms) {
        (Some(c), Some(ms)) => format!("steal grew most on cpu{c}: +{ms:.3} ms"),
        _ => "no steal sample around it".to_string(),
    };
    format!(
        "stall at {:.3} s judged {} (cpu {}) from: late {}; {steal}; injected stop: {}",
        r.at_s,
        r.kind.name(),
        r.cpu.map_or("none".to_string(), |c| c.to_string()),
        late.join(", "),
        r.injected.as_deref().unwrap_or("none")
    )
}

fn status_line(s: &Status, note: &str) -> String {
    format!(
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
    )
}

pub(crate) fn reporter(
    rx: Receiver<ToReporter>,
    empty: SyncSender<Box<HistogramSet>>,
    base_ns: u64,
    (allowed_cpus, fifo): (Vec<usize>, bool),
    (mut events, mut feed, live_hlogs): (EventLog, StatusFeed, Vec<Option<std::fs::File>>),
    (placement, mut watchdog, horizon): (Placement, super::service::Watchdog, Arc<AtomicU64>),
    ipc: (ipc_types::RunId, std::path::PathBuf),
) -> Reported {
    rt::priority::make_housekeeping_thread(&allowed_cpus, fifo);
    let mut outlets = super::outlet::open_both(&ipc.0, &ipc.1);
    if outlets.is_some() {
        events.forward();
    }
    events.emit(
        base_ns,
        "phase",
        "armed: the run begins",
        serde_json::Value::Null,
    );
    super::service::ready("armed: the run begins");
    let mut r = Reporter {
        events,
        book: StallBook::new(placement, base_ns),
        logs: IntervalLogs::new(base_ns, live_hlogs),
        base_ns,
    };
    let mut deadline = rt::clock::monotonic_ns();
    loop {
        // Read before the channel is drained: every message the monitor sent before it stored
        // this horizon is in the channel now.
        let seen = horizon.load(Ordering::Acquire);
        loop {
            match rx.try_recv() {
                Ok(ToReporter::Status(s)) => {
                    r.status(&s);
                    let now = rt::clock::monotonic_ns();
                    let json = feed.send(now, &s, r.book.stalls.len() as u64);
                    if let Some((_, status, _)) = &mut outlets {
                        status.send(now, &json);
                    }
                }
                Ok(ToReporter::Interval(mut set)) => {
                    r.logs.append(&set);
                    feed.on_interval(&set);
                    set.reset();
                    let _ = empty.try_send(set);
                }
                Ok(m) => r.on_message(m),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return r.finish(),
            }
        }
        r.settle(seen);
        if let Some((_, _, ev)) = &mut outlets {
            for (at_ns, line) in r.events.take_forward() {
                ev.send(at_ns, &line);
            }
        }
        deadline = sleep_to_next_poll(deadline, &mut r.book, &mut watchdog);
    }
}

/// What the report thread keeps: the event log, the stall book and the interval logs.
struct Reporter {
    events: EventLog,
    book: StallBook,
    logs: IntervalLogs,
    base_ns: u64,
}

impl Reporter {
    fn status(&mut self, s: &Status) {
        let line = status_line(s, &self.events.take_note());
        let at_ns = self.base_ns + robot_config::units::s_to_ns(s.armed_s);
        self.events.say_at(at_ns, line);
        super::service::status(&format!(
            "running {:.0} s: {} Hz, {} missed commands",
            s.armed_s, s.states, s.missed
        ));
    }

    /// A safe stop, a stall or an event of the monitor.
    fn on_message(&mut self, m: ToReporter) {
        match m {
            ToReporter::Stall(e) => self.book.pending.push(e),
            ToReporter::SafeStop(at_ns, t) => {
                self.book.safe_stop_ns = Some(at_ns);
                safe_stop_event(&mut self.events, self.base_ns, at_ns, &t);
                super::service::status(&format!("SAFE STOP: {}", t.reason_name()));
            }
            ToReporter::Event(at_ns, e) => {
                let text = describe_event(ns_to_s(at_ns.saturating_sub(self.base_ns)), &e);
                if matches!(e, Event::ShutdownBegan(_)) {
                    super::service::stopping(&text);
                }
                if matches!(e, Event::Decision(_)) {
                    self.events.decision(at_ns, &text, e.fields());
                } else {
                    self.events.emit(at_ns, e.kind(), &text, e.fields());
                }
            }
            ToReporter::Status(_) | ToReporter::Interval(_) => {}
        }
    }

    /// The stalls whose steal sample has come, judged; then the lines of stderr whose turn has
    /// come: before the monitor's horizon `seen` and before every stall still to be judged.
    fn settle(&mut self, seen: u64) {
        for (at_ns, r) in self.book.settle(false) {
            stall_event(&mut self.events, &r, at_ns);
        }
        let judging = self.book.pending.iter().map(|e| e.start_ns).min();
        let horizon = judging.map_or(seen, |j| j.min(seen));
        self.events.say_due(horizon, rt::clock::monotonic_ns());
    }

    /// The monitor is gone: every stall settled and said, every line said in order, the held-back
    /// note printed, what was reported.
    fn finish(mut self) -> Reported {
        for (at_ns, r) in self.book.settle(true) {
            stall_event(&mut self.events, &r, at_ns);
        }
        self.events.say_all();
        let held = self.events.take_held();
        if !held.is_empty() {
            rt::say!(
                "supervisor: lines of the run's last second not printed (they are in events.jsonl): {}",
                held.join(", ")
            );
        }
        Reported {
            logs: self.logs,
            stalls: self.book.stalls,
            events_complete: self.events.file_ok(),
            events_in_order: self.events.in_order(),
        }
    }
}

/// Sleeps to the next poll on absolute deadlines (a late wake-up is this CPU's stall, seen by the
/// sentinel) and feeds the watchdog; the deadline slept to.
fn sleep_to_next_poll(
    deadline: u64,
    book: &mut StallBook,
    watchdog: &mut super::service::Watchdog,
) -> u64 {
    let now = rt::clock::monotonic_ns();
    let next = if deadline + POLL_NS > now {
        deadline + POLL_NS
    } else {
        now + POLL_NS
    };
    rt::clock::sleep_until_ns(next);
    let woke = rt::clock::monotonic_ns();
    book.on_wake(next, woke);
    watchdog.poll(woke);
    next
}

fn safe_stop_event(events: &mut EventLog, base_ns: u64, at_ns: u64, t: &Trip) {
    let text = format!(
        "SAFE STOP at {:.3} s: {}{}{}",
        ns_to_s(at_ns.saturating_sub(base_ns)),
        t.reason_name(),
        t.process
            .map(|p| format!(" of {}", p.name()))
            .unwrap_or_default(),
        Trip::value_text(t.value, t.limit)
    );
    // `value` is rounded as every number of an event; `value_exact` and `sim_time_s` (the data's
    // simulated time, to the microsecond: its tick) are what a replay compares its trip with.
    let fields = serde_json::json!({
        "reason": t.reason_name(),
        "process": t.process.map(|p| p.name()),
        "axis": t.axis,
        "value": t.value,
        "value_exact": format!("{:?}", t.value),
        "limit": t.limit,
        "sim_time_s": t.sim_time_s,
    });
    events.emit(at_ns, "safe-stop", &text, fields);
}
