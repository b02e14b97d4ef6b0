//! `replay --resim T`, closed loop: the lockstep simulation started from a recorded run at the first
//! recorded state at or after T. The plant resumes at that state (its time, position, velocity and
//! torques; the sensor noise drawn as far as the run had drawn it), the controller and the estimator
//! as the open-loop replay up to it leaves them, with the profile the recorded controller used there
//! and the states the estimator had not drained yet. Then it runs on, with the recorded config or a
//! changed one, and each state is compared with the recorded state of the same tick.
//!
//! Exact as far as the cores are: the real controller picks a new profile up a tick or more after
//! the estimator published it, the lockstep at the next tick, so a resim departs from its recording
//! by far less than a micrometre over seconds, not by nothing. With sensor noise on, the recorded
//! velocity is a measured one (the true one is not recorded), and the resim starts from it.

use estimator_proc::EnvironmentEstimator;
use ipc_types::{DriveMode, PlantState};
use plant_proc::driver::PlantDriver;
use robot_config::Config;
use serde::Serialize;
use sim::lockstep::{Lockstep, OnTrip, Resumed};

use super::recording::{RecordedState, Recording};
use super::{controller, estimator};

/// What a resim is asked for.
#[derive(Clone, Copy, Debug)]
pub struct ResimOptions {
    /// Where it starts, s of simulated time.
    pub at_s: f64,
    /// How long it runs at most, s (None: to the recording's last state of a running robot).
    pub for_s: Option<f64>,
    /// The distance from the recorded position past which it departs, m.
    pub tolerance_m: f64,
}

/// The first state where the resim is farther from the recording than the tolerance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Departure {
    pub seq: u64,
    pub t: f64,
    /// |x - x_recorded|, m.
    pub deviation_m: f64,
}

/// What a resim found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ResimReport {
    /// The state it started from: its seq and simulated time.
    pub from_seq: u64,
    pub from_t: f64,
    /// Simulated time it ran, s.
    pub simulated_s: f64,
    /// States compared with the recording (a tick the recording lost is not compared).
    pub compared: u64,
    pub tolerance_m: f64,
    /// The largest |x - x_recorded| over the first second and over the whole resim, m.
    pub max_deviation_first_s_m: f64,
    pub max_deviation_m: f64,
    pub departs: Option<Departure>,
    /// The recorded safe stop (reason, simulated time), and the resim's first trip.
    pub recorded_trip: Option<(String, Option<f64>)>,
    pub resim_trip: Option<(String, Option<f64>)>,
}

/// One compared tick, for the side-by-side CSV and plot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResimRow {
    pub seq: u64,
    pub t: f64,
    pub recorded_x: [f64; 2],
    pub resim_x: [f64; 2],
    /// NaN where the recording holds no command for the tick, or the resim sent none.
    pub recorded_u: [f64; 2],
    pub resim_u: [f64; 2],
}

impl sim::plots::Timed for ResimRow {
    fn t(&self) -> f64 {
        self.t
    }
}

/// Why a recording cannot be resimulated from T.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum ResimError {
    #[error("--resim {at_s}: the recording has no state at or after {at_s} s")]
    PastTheEnd { at_s: f64 },
    #[error("--resim {at_s}: the robot was not running at {t} s (seq {seq}): nothing to resume")]
    NotRunning { at_s: f64, t: f64, seq: u64 },
    #[error("--resim {at_s}: the controller cannot be replayed up to it: {why}")]
    Gap { at_s: f64, why: String },
    #[error("--resim {at_s}: no recorded profile in force at {t} s: the controller had none yet")]
    NoProfile { at_s: f64, t: f64 },
}

/// The cores as the recording left them at the first state at or after `at_s`.
fn resumed(rec: &Recording, cfg: &Config, at_s: f64) -> Result<Resumed, ResimError> {
    let (&from, state) = (rec.states.iter())
        .find(|(_, s)| s.input.t >= at_s - 1e-9)
        .ok_or(ResimError::PastTheEnd { at_s })?;
    let t = state.input.t;
    if !state.running {
        return Err(ResimError::NotRunning { at_s, t, seq: from });
    }
    let c = controller::replay_to(rec, cfg, from, false);
    if let Some(g) = c.report.gap {
        return Err(ResimError::Gap { at_s, why: g.why });
    }
    // The profile the recorded controller used at `from`, else the last one it used.
    let then = c.last_profile.map(|p| (p.epoch, p.profile.seq));
    let at = rec.commands.iter().find(|k| k.seq == from);
    let profile = at
        .and_then(|k| rec.profile_used(k.impedance_seq?, then, t))
        .or(c.last_profile.as_ref())
        .ok_or(ResimError::NoProfile { at_s, t })?
        .profile;
    let (_, est, drained) = estimator::replay_to(rec, cfg, from);
    let estimator =
        est.unwrap_or_else(|| EnvironmentEstimator::new(&cfg.estimator, cfg.timing.period_s()));
    let first_pending = drained.map_or(0, |d| d + 1);
    let pending = (rec.states.range(first_pending..from))
        .map(|(_, s)| plant_state(s))
        .collect();
    let held = c.last_command.map_or([0.0; 2], |k| k.output.u);
    let held = if held.iter().all(|u| u.is_finite()) {
        held
    } else {
        [0.0; 2]
    };
    Ok(Resumed {
        driver: PlantDriver::resume(cfg, &plant_state(state), held),
        controller: c.controller,
        estimator,
        profile,
        pending,
    })
}

/// The plant's state message as recorded (what the cores read of it).
fn plant_state(s: &RecordedState) -> PlantState {
    let mut p = PlantState::new();
    let i = &s.input;
    (p.seq, p.t, p.x, p.v, p.f_sensor, p.u_applied) = (s.seq, i.t, i.x, i.v, i.f_h, i.u_applied);
    (p.tau, p.missed_commands, p.miss_streak) = (s.tau, s.missed_commands, s.miss_streak);
    p.saturation_streak = s.saturation_streak;
    p.mode = if s.running {
        DriveMode::Running.wire()
    } else {
        DriveMode::Braking.wire()
    };
    p
}

/// Resimulates `rec` under `cfg` from `opt.at_s`: what it found, and each compared tick.
pub fn resim(
    rec: &Recording,
    cfg: &Config,
    opt: ResimOptions,
) -> Result<(ResimReport, Vec<ResimRow>), ResimError> {
    let r = resumed(rec, cfg, opt.at_s)?;
    let (from_seq, from_t) = (r.driver.state().seq, r.driver.state().t);
    let mut sim = Lockstep::resume(cfg, r, OnTrip::Stop);
    let last = rec.states.keys().next_back().copied().unwrap_or(from_seq);
    let period = cfg.timing.period_s();
    let steps = opt.for_s.map_or(u64::MAX, |s| (s / period).round() as u64);
    let commands: std::collections::HashMap<u64, [f64; 2]> =
        (rec.commands.iter()).map(|c| (c.seq, c.output.u)).collect();
    let mut report = ResimReport {
        from_seq,
        from_t,
        simulated_s: 0.0,
        compared: 0,
        tolerance_m: opt.tolerance_m,
        max_deviation_first_s_m: 0.0,
        max_deviation_m: 0.0,
        departs: None,
        recorded_trip: (rec.end.safe_stop.as_ref()).map(|s| (s.reason.clone(), s.sim_time_s)),
        resim_trip: None,
    };
    let mut rows = Vec::new();
    for k in 0..steps {
        let seq = from_seq + k;
        if seq > last {
            break;
        }
        let (record, out) = sim.step();
        report.simulated_s = (k + 1) as f64 * period;
        let Some(recorded) = rec.states.get(&seq) else {
            continue;
        };
        // The recorded robot braked (the run's end, or a safe stop): what it did next is the brake's,
        // and the resim's own trip is reported beside the recorded one.
        if !recorded.running {
            break;
        }
        let x = [record.x_x, record.x_y];
        let d = (x[0] - recorded.input.x[0]).hypot(x[1] - recorded.input.x[1]);
        report.compared += 1;
        report.max_deviation_m = report.max_deviation_m.max(d);
        if record.t - from_t < 1.0 {
            report.max_deviation_first_s_m = report.max_deviation_first_s_m.max(d);
        }
        if d > opt.tolerance_m && report.departs.is_none() {
            let t = record.t;
            report.departs = Some(Departure {
                seq,
                t,
                deviation_m: d,
            });
        }
        rows.push(ResimRow {
            seq,
            t: record.t,
            recorded_x: recorded.input.x,
            resim_x: x,
            recorded_u: commands.get(&seq).copied().unwrap_or([f64::NAN; 2]),
            resim_u: out.map_or([f64::NAN; 2], |o| o.u),
        });
        if record.mode == DriveMode::Held.wire() {
            break;
        }
    }
    report.resim_trip = sim
        .trip()
        .map(|t| (format!("{:?}", t.reason), t.sim_time_s));
    Ok((report, rows))
}

impl ResimReport {
    /// The report in words.
    pub fn text(&self) -> String {
        let mut s = format!(
            "resim from seq {} (t {:.3} s): {:.3} s simulated, {} states compared with the \
             recording; |x - x_recorded| at most {:.3e} m over the first second, {:.3e} m in all\n",
            self.from_seq,
            self.from_t,
            self.simulated_s,
            self.compared,
            self.max_deviation_first_s_m,
            self.max_deviation_m
        );
        s += &match &self.departs {
            None => format!("stays within {:.1e} m of the recording\n", self.tolerance_m),
            Some(d) => format!(
                "departs from the recording at seq {} (t {:.4} s, {:.1} s in): {:.3e} m, over \
                 {:.1e} m\n",
                d.seq,
                d.t,
                d.t - self.from_t,
                d.deviation_m,
                self.tolerance_m
            ),
        };
        let trip = |t: &Option<(String, Option<f64>)>| match t {
            None => "none".to_string(),
            Some((r, Some(at))) => format!("{r} at {at:.4} s"),
            Some((r, None)) => r.clone(),
        };
        s += &format!(
            "safe stop: recorded {}, resimulated {}\n",
            trip(&self.recorded_trip),
            trip(&self.resim_trip)
        );
        s
    }
}
