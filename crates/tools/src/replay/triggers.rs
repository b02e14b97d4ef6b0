//! The supervisor's data triggers replayed: the recorded states, commands and profiles, in the order
//! the monitor read them (the recording's), fed to the same `triggers::SafetyMonitor` (and the
//! profile check) the monitor runs, up to the recorded safe stop or the shutdown; the first trip and
//! the warnings compared with the recorded ones. The answered state's simulated time that arms the
//! TDE trigger is looked up as the monitor does (its last 64 states).

use ipc_types::{ControlCommand, ImpedanceProfile, PlantState};
use robot_config::Config;
use serde::Serialize;
use triggers::{SafetyMonitor, StopReason, Trip};

use super::recording::{Recorded, RecordedStop, Recording};

/// The reasons a data trigger gives (the others are the timing triggers' and the processes').
const DATA_REASONS: [StopReason; 5] = [
    StopReason::TdeErrorSaturated,
    StopReason::AdaptiveGainSaturated,
    StopReason::CommandDeadlineMissed,
    StopReason::CommandRateLow,
    StopReason::NonFiniteValue,
];

/// A trip as a replay compares it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TripSeen {
    pub reason: String,
    pub axis: Option<u64>,
    /// Exactly (Rust's shortest text).
    pub value: String,
    /// The simulated time of the data that tripped it, to the microsecond.
    pub sim_time_s: Option<f64>,
}

/// What the data triggers' replay found.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TriggerReplay {
    /// States, commands and profiles fed, up to the recorded stop or shutdown.
    pub messages: u64,
    /// The recorded safe stop, when it is a data trigger's; the replayed first trip.
    pub recorded: Option<TripSeen>,
    pub replayed: Option<TripSeen>,
    /// The recorded stop when it is not a data trigger's (a death, a hang, a timing trigger): the
    /// replay then must not trip before it.
    pub recorded_other: Option<String>,
    /// Warnings by kind (tde_error, adaptive_gain, drive_saturated, missed_rate): recorded, replayed.
    pub warnings: Vec<(String, u64, u64)>,
    /// Whether the trip and every warning count agree.
    pub equal: bool,
    /// Why not comparable, when the recording cannot say (a stop event of an older recorder).
    pub note: Option<String>,
}

fn micro(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}

fn seen(t: &Trip) -> TripSeen {
    TripSeen {
        reason: t.reason_name(),
        axis: t.axis.map(|a| a as u64),
        value: format!("{:?}", t.value),
        sim_time_s: t.sim_time_s.map(micro),
    }
}

fn recorded_seen(s: &RecordedStop) -> Option<TripSeen> {
    Some(TripSeen {
        reason: s.reason.clone(),
        axis: s.axis,
        value: s.value_exact.clone()?,
        sim_time_s: s.sim_time_s,
    })
}

/// Replays the data triggers of `rec` with `cfg`.
pub fn replay(rec: &Recording, cfg: &Config) -> TriggerReplay {
    let mut m = SafetyMonitor::new(cfg);
    let until = rec.end.running_until().unwrap_or(u64::MAX);
    let mut ring = [(u64::MAX, 0.0); 64];
    let mut last_t: Option<f64> = None;
    let mut r = TriggerReplay::default();
    let mut first: Option<Trip> = None;
    for msg in &rec.order {
        if msg.log_time() > until {
            break;
        }
        let trip = match *msg {
            Recorded::State(seq, _) => {
                let st = &rec.states[&seq];
                ring[(seq % 64) as usize] = (seq, st.input.t);
                last_t = Some(st.input.t);
                m.on_state(&plant_state(rec, seq))
            }
            Recorded::Command(i, _) => {
                let c = &rec.commands[i];
                let (seq, answered_t) = ring[(c.seq % 64) as usize];
                let t = if seq == c.seq {
                    answered_t
                } else {
                    last_t.unwrap_or(0.0)
                };
                m.on_command(&command(c), t)
            }
            Recorded::Profile(i, _) => profile_trip(&rec.profiles[i].profile),
        };
        r.messages += 1;
        first = first.or(trip);
    }
    r.replayed = first.as_ref().map(seen);
    let stop = rec.end.safe_stop.as_ref();
    let data_stop = stop.filter(|s| DATA_REASONS.iter().any(|d| d.name(None) == s.reason));
    r.recorded_other = stop
        .filter(|_| data_stop.is_none())
        .map(|s| s.reason.clone());
    r.recorded = data_stop.and_then(recorded_seen);
    if data_stop.is_some() && r.recorded.is_none() {
        r.note = Some("the recorded safe stop does not carry its exact value".into());
    }
    let w = &m.warnings;
    r.warnings = [
        ("tde_error", w.tde_error_warnings),
        ("adaptive_gain", w.adaptive_gain_warnings),
        ("drive_saturated", w.drive_saturation_warnings),
        ("missed_rate", w.missed_rate_warnings),
    ]
    .map(|(k, n)| {
        let recorded = (rec.end.warnings.iter())
            .filter(|(at, w)| *at <= until && w == k)
            .count() as u64;
        (k.to_string(), recorded, n)
    })
    .to_vec();
    r.equal =
        r.recorded == r.replayed && r.note.is_none() && r.warnings.iter().all(|(_, a, b)| a == b);
    r
}

/// The observer's profile check: a profile the admittance cannot use is a non-finite value.
fn profile_trip(p: &ImpedanceProfile) -> Option<Trip> {
    (!p.is_usable()).then(|| {
        Trip::of(StopReason::NonFiniteValue, robot_config::Process::Estimator).values(f64::NAN, 0.0)
    })
}

/// The recorded state `seq` with every field the triggers read.
fn plant_state(rec: &Recording, seq: u64) -> PlantState {
    let r = &rec.states[&seq];
    let mut s = PlantState::new();
    (s.seq, s.t, s.x, s.v) = (seq, r.input.t, r.input.x, r.input.v);
    (s.f_sensor, s.tau, s.u_applied) = (r.input.f_h, r.tau, r.input.u_applied);
    (s.missed_commands, s.miss_streak) = (r.missed_commands, r.miss_streak);
    s.saturation_streak = r.saturation_streak;
    s
}

/// The recorded command with every field the triggers read.
fn command(r: &super::recording::RecordedCommand) -> ControlCommand {
    let mut c = ControlCommand::new();
    r.output.write_to(&mut c);
    c.seq = r.seq;
    c
}
