//! The deterministic in-process lockstep simulation: the plant driver, controller and estimator cores
//! wired exactly as the processes are (same period, the command answering state k applied over period
//! k -> k+1 by the same `PlantDriver` as plant-proc, with its command hold, command timeout and miss
//! counting; the estimator draining every buffered state at its own rate; the newest profile used from
//! the next period on), watched by the supervisor's own data triggers (`triggers::SafetyMonitor` on
//! every state and command, and the plant's own brake): the first trigger is the run's `trip`, and the
//! plant brakes on it as the real stack's would, unless the run is told to run on for study.

use controller_proc::{AdmittanceController, ControllerInput, ControllerOutput};
use estimator_proc::{EnvironmentEstimator, ImpedanceSelector};
use ipc_types::{BrakeCause, ControlCommand, DriveMode, ImpedanceProfile, PlantState};
use plant_proc::driver::{CommandIn, PlantDriver, TickIn};
use plant_proc::{Plant, V2};
use robot_config::{Config, EstimatorMethod};
use triggers::{SafetyMonitor, Trip, Warnings};

/// What the run does when a trigger trips.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnTrip {
    /// As the real stack: the plant brakes (commanded) and the run ends once it is held.
    Stop,
    /// The trip is recorded and the run goes on, the plant driven as before (for study).
    RunOn,
}

/// A whole lockstep run.
#[derive(Clone, Debug)]
pub struct Run {
    pub records: Vec<Record>,
    /// The first trigger that tripped (with the simulated time of its data), if any.
    pub trip: Option<Trip>,
    /// The triggers' warnings over the run.
    pub warnings: Warnings,
}

/// Every signal of one period (the columns of `timeseries.csv`).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Record {
    pub t: f64,
    pub x_d_x: f64,
    pub x_d_y: f64,
    pub x_r_x: f64,
    pub x_r_y: f64,
    pub x_x: f64,
    pub x_y: f64,
    pub e_r_x: f64,
    pub e_r_y: f64,
    pub e_d_x: f64,
    pub e_d_y: f64,
    pub u_x: f64,
    pub u_y: f64,
    pub f_e_x: f64,
    pub f_e_y: f64,
    pub f_d_x: f64,
    pub f_d_y: f64,
    pub k_hat_x: f64,
    pub k_hat_y: f64,
    pub d_hat_x: f64,
    pub d_hat_y: f64,
    /// The other estimator method, run on the same samples for comparison (not in the loop).
    pub k_hat_alt_x: f64,
    pub k_hat_alt_y: f64,
    pub d_hat_alt_x: f64,
    pub d_hat_alt_y: f64,
    pub k_d_x: f64,
    pub k_d_y: f64,
    pub d_d_x: f64,
    pub d_d_y: f64,
    pub w_x: f64,
    pub w_y: f64,
    pub tde_error_x: f64,
    pub tde_error_y: f64,
    /// Impedance error e_im (Fig. 7), N.
    pub e_im_x: f64,
    pub e_im_y: f64,
    pub tau_1: f64,
    pub tau_2: f64,
    /// 1 when motor 1 / 2 was at its torque limit over the period.
    pub saturated_1: u8,
    pub saturated_2: u8,
    /// 0 running, 1 braking, 2 held.
    pub mode: u8,
}

/// The cores as a recorded run left them at one state, for a re-simulation from there
/// (`stack-tools replay --resim`): the drive resumed at that state, the controller and estimator
/// replayed up to it, the profile in force, and the states the estimator had not drained yet.
pub struct Resumed {
    pub driver: PlantDriver,
    pub controller: AdmittanceController,
    pub estimator: EnvironmentEstimator,
    pub profile: ImpedanceProfile,
    /// Oldest first; fewer than one estimator period.
    pub pending: Vec<PlantState>,
}

/// The three cores in lockstep.
pub struct Lockstep {
    driver: PlantDriver,
    controller: AdmittanceController,
    estimator: EnvironmentEstimator,
    shadow: EnvironmentEstimator,
    selector: ImpedanceSelector,
    profile: ImpedanceProfile,
    pending: Vec<PlantState>,
    decimation: usize,
    state: PlantState,
    k: u64,
    triggers: SafetyMonitor,
    on_trip: OnTrip,
    trip: Option<Trip>,
    command: ControlCommand,
}

impl Lockstep {
    /// The robot at rest at x_d(0), estimates at their lower bounds.
    pub fn new(cfg: &Config, on_trip: OnTrip) -> Lockstep {
        let controller = AdmittanceController::new(cfg);
        let x0 = controller.reference().at(0.0).x;
        let driver = PlantDriver::new(cfg, V2::new(x0[0], x0[1]));
        let dt = cfg.timing.period_s();
        let estimator = EnvironmentEstimator::new(&cfg.estimator, dt);
        let mut alt = cfg.estimator.clone();
        alt.method = match alt.method {
            EstimatorMethod::Gradient => EstimatorMethod::Rls,
            EstimatorMethod::Rls => EstimatorMethod::Gradient,
        };
        let shadow = EnvironmentEstimator::new(&alt, dt);
        let selector = ImpedanceSelector::new(&cfg.estimator);
        let profile = selector.select(estimator.stiffness(), estimator.damping());
        let decimation = cfg.timing.estimator_decimation() as usize;
        // The state the plant publishes at arming: the robot at rest, one sensor reading.
        let state = *driver.state();
        Lockstep {
            driver,
            controller,
            estimator,
            shadow,
            selector,
            profile,
            pending: Vec::with_capacity(decimation),
            decimation,
            state,
            k: 0,
            triggers: SafetyMonitor::new(cfg),
            on_trip,
            trip: None,
            command: ControlCommand::new(),
        }
    }

    /// The lockstep from `r` on, under `cfg`: the next step answers `r.driver`'s state. The
    /// estimator's shadow (the other method, only recorded) starts afresh, and so do the data
    /// triggers (their warnings' counts and a command-rate's previous command).
    pub fn resume(cfg: &Config, r: Resumed, on_trip: OnTrip) -> Lockstep {
        let mut sim = Lockstep::new(cfg, on_trip);
        sim.state = *r.driver.state();
        sim.k = sim.state.seq;
        sim.driver = r.driver;
        sim.controller = r.controller;
        sim.estimator = r.estimator;
        sim.profile = r.profile;
        sim.pending.extend(r.pending);
        sim
    }

    /// The first trigger that tripped, if any.
    pub fn trip(&self) -> Option<Trip> {
        self.trip
    }

    /// The supervisor's data triggers on this period's state and command (the first trip is kept;
    /// the warnings go on counting).
    fn watch(&mut self, s: &PlantState, out: Option<&ControllerOutput>) {
        let mut trip = self.triggers.on_state(s);
        if let Some(o) = out {
            o.write_to(&mut self.command);
            self.command.seq = s.seq;
            trip = trip.or(self.triggers.on_command(&self.command, s.t));
        }
        if self.trip.is_none() {
            trip = trip.or(triggers::plant_braked_on_its_own(s.brake_cause, s.t));
        }
        while self.triggers.take_notice().is_some() {}
        self.trip = self.trip.or(trip);
    }

    pub fn plant(&self) -> &Plant {
        self.driver.plant()
    }

    /// One period: the controller answers the current state, the estimator runs when its period is
    /// due, the plant integrates the command over one period.
    pub fn step(&mut self) -> (Record, Option<ControllerOutput>) {
        let s = self.state;
        let input = ControllerInput {
            t: s.t,
            x: s.x,
            v: s.v,
            f_h: s.f_sensor,
            u_applied: s.u_applied,
        };
        let out = self.controller.step(&input, &self.profile);
        // A refused step sends no command: the driver holds the last one, counts a miss, times out.
        let command = out.map(|o| CommandIn {
            seq: s.seq,
            u: o.u,
            publish_ns: 0,
        });
        let rec = self.record(&s, out.as_ref());
        self.watch(&s, out.as_ref());
        let brake = match (self.trip, self.on_trip) {
            (Some(_), OnTrip::Stop) => Some(BrakeCause::Commanded),
            _ => None,
        };

        self.pending.push(s);
        if self.pending.len() >= self.decimation {
            for p in self.pending.drain(..) {
                self.estimator.update(p.x, p.v, p.f_sensor);
                self.shadow.update(p.x, p.v, p.f_sensor);
            }
            self.profile = self
                .selector
                .select(self.estimator.stiffness(), self.estimator.damping());
            self.profile.seq = self.k;
        }
        self.state = *self.driver.tick(TickIn {
            command,
            brake,
            supervisor: robot_config::silence::Silence::never(),
            ticks: 1,
        });
        self.k += 1;
        (rec, out)
    }

    fn record(&self, s: &PlantState, o: Option<&ControllerOutput>) -> Record {
        let o = o.copied().unwrap_or_default();
        let p = &self.profile;
        Record {
            t: s.t,
            x_d_x: o.desired_trajectory[0],
            x_d_y: o.desired_trajectory[1],
            x_r_x: o.admittance_trajectory[0],
            x_r_y: o.admittance_trajectory[1],
            x_x: s.x[0],
            x_y: s.x[1],
            e_r_x: o.admittance_error[0],
            e_r_y: o.admittance_error[1],
            e_d_x: o.desired_trajectory[0] - s.x[0],
            e_d_y: o.desired_trajectory[1] - s.x[1],
            u_x: o.u[0],
            u_y: o.u[1],
            f_e_x: s.f_sensor[0],
            f_e_y: s.f_sensor[1],
            f_d_x: o.desired_force[0],
            f_d_y: o.desired_force[1],
            k_hat_x: p.stiffness_estimate[0],
            k_hat_y: p.stiffness_estimate[1],
            d_hat_x: p.damping_estimate[0],
            d_hat_y: p.damping_estimate[1],
            k_hat_alt_x: self.shadow.stiffness()[0],
            k_hat_alt_y: self.shadow.stiffness()[1],
            d_hat_alt_x: self.shadow.damping()[0],
            d_hat_alt_y: self.shadow.damping()[1],
            k_d_x: p.desired_stiffness[0],
            k_d_y: p.desired_stiffness[1],
            d_d_x: p.desired_damping[0],
            d_d_y: p.desired_damping[1],
            w_x: o.adaptive_gain[0],
            w_y: o.adaptive_gain[1],
            tde_error_x: o.tde_error[0],
            tde_error_y: o.tde_error[1],
            e_im_x: o.impedance_error[0],
            e_im_y: o.impedance_error[1],
            tau_1: s.tau[0],
            tau_2: s.tau[1],
            saturated_1: u8::from(s.saturation_streak[0] > 0),
            saturated_2: u8::from(s.saturation_streak[1] > 0),
            mode: s.mode,
        }
    }

    /// Runs `duration` seconds (under [`OnTrip::Stop`], until the plant is held after a trip) and
    /// returns every period's record, the trip and the warnings.
    pub fn run(cfg: &Config, duration: f64, on_trip: OnTrip) -> Run {
        Lockstep::run_watched(cfg, duration, on_trip, |_| {})
    }

    /// [`Lockstep::run`], telling `each_second` the whole simulated seconds done, once a simulated
    /// second (for a progress bar: it changes nothing of the run).
    pub fn run_watched(
        cfg: &Config,
        duration: f64,
        on_trip: OnTrip,
        mut each_second: impl FnMut(u64),
    ) -> Run {
        let mut sim = Lockstep::new(cfg, on_trip);
        let n = (duration / cfg.timing.period_s()).round() as usize;
        let per_second = (1.0 / cfg.timing.period_s()).round().max(1.0) as usize;
        let mut records = Vec::with_capacity(n);
        for i in 0..n {
            if i % per_second == 0 {
                each_second((i / per_second) as u64);
            }
            let (r, _) = sim.step();
            records.push(r);
            if on_trip == OnTrip::Stop && r.mode == DriveMode::Held.wire() {
                break;
            }
        }
        Run {
            records,
            trip: sim.trip,
            warnings: sim.triggers.warnings,
        }
    }
}
