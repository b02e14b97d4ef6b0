//! The report thread (an ordinary thread, off the monitor): prints the status line once a second and
//! each host stall as it happens, samples the hypervisor's steal time per CPU to tell a stalled vCPU
//! from a process that did not run, and writes the interval histograms into the `.hlog` buffers. It
//! polls its channel, so the monitor's `try_send` never takes a lock it shares.

use std::collections::VecDeque;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};

use robot_config::units::{ns_to_ms, ns_to_s};

use crate::fault_schedule::FaultAction;
use crate::hlog::IntervalLogs;
use crate::metrics::{HistogramSet, Metric};
use crate::observer::Observer;
use crate::report::StallRecord;
use crate::safety::Trip;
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
        }
    }
}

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
}

/// How often steal time is sampled, and how long after a stall the sample that closes it is taken.
const POLL_MS: u64 = 20;
const STEAL_AFTER_NS: u64 = 30_000_000;
/// Steal samples kept (about 4 s).
const STEAL_KEPT: usize = 200;
/// Stall lines printed per second at most; the others are counted in the next status line (the
/// report lists them all).
const STALL_LINES_PER_S: u32 = 5;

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

fn print_stall(r: &StallRecord) {
    rt::say!(
        "supervisor: stall {:.1} ms at {:.2} s, {}{}, {}",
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
    );
}

/// Prints stall lines, at most [`STALL_LINES_PER_S`] per status second.
#[derive(Default)]
struct StallLines {
    printed: u32,
    unprinted: u32,
}

impl StallLines {
    fn show(&mut self, r: &StallRecord) {
        if self.printed < STALL_LINES_PER_S {
            self.printed += 1;
            print_stall(r);
        } else {
            self.unprinted += 1;
        }
    }
    /// The note for the status line, and a new second.
    fn take_note(&mut self) -> String {
        let n = std::mem::take(&mut self.unprinted);
        self.printed = 0;
        if n > 0 {
            format!("  (+{n} more stalls, in the report)")
        } else {
            String::new()
        }
    }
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
    record: Option<SyncSender<crate::recorder::Rec>>,
) -> Reported {
    // Every event also goes to the recording's events channel (a dropped one is the recorder's loss).
    let event = |at_ns: u64, kind: &str, text: String| {
        if let Some(r) = &record {
            let json = serde_json::json!({
                "at_s": ns_to_s(at_ns.saturating_sub(base_ns)),
                "kind": kind,
                "text": text,
            });
            let _ = r.try_send(crate::recorder::Rec::Event(at_ns, json.to_string()));
        }
    };
    rt::priority::make_housekeeping_thread(&allowed_cpus, fifo);
    let user_hz = rt::sys::clock_ticks_per_s();
    let mut logs = IntervalLogs::new(base_ns);
    let mut samples: VecDeque<StealSample> = VecDeque::with_capacity(STEAL_KEPT + 1);
    let mut pending: Vec<StallEvent> = Vec::new();
    let mut stalls = Vec::new();
    let mut last_sample = 0u64;
    let mut lines = StallLines::default();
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
            lines.show(&r);
            stalls.push(r);
            false
        });
        match rx.try_recv() {
            Ok(ToReporter::Status(s)) => print_status(&s, &lines.take_note()),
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
                rt::say!("supervisor: {text}");
                event(at_ns, "safe-stop", text);
            }
            Ok(ToReporter::Event(at_ns, e)) => {
                let text = describe_event(ns_to_s(at_ns.saturating_sub(base_ns)), &e);
                rt::say!("supervisor: {text}");
                event(at_ns, e.kind(), text);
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
                    lines.show(&r);
                    stalls.push(r);
                }
                return Reported { logs, stalls };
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
