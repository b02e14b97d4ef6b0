//! The deterministic in-process lockstep simulation: the plant, controller and estimator cores wired
//! exactly as the processes are (same period, the command of state k applied over period k -> k+1, the
//! estimator draining every buffered state at its own rate, the newest profile used from the next
//! period on).

use controller_proc::{AdmittanceController, ControllerInput, ControllerOutput};
use estimator_proc::{EnvironmentEstimator, ImpedanceSelector};
use ipc_types::ImpedanceProfile;
use plant_proc::{Plant, PlantSample, V2};
use robot_config::{Config, EstimatorMethod};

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
    pub tau_1: f64,
    pub tau_2: f64,
    /// 0 running, 1 braking, 2 held.
    pub mode: u8,
}

/// The three cores in lockstep.
pub struct Lockstep {
    plant: Plant,
    controller: AdmittanceController,
    estimator: EnvironmentEstimator,
    shadow: EnvironmentEstimator,
    selector: ImpedanceSelector,
    profile: ImpedanceProfile,
    pending: Vec<PlantSample>,
    decimation: usize,
    sample: PlantSample,
    k: u64,
}

impl Lockstep {
    /// The robot at rest at x_d(0), estimates at their lower bounds.
    pub fn new(cfg: &Config) -> Lockstep {
        let controller = AdmittanceController::new(cfg);
        let x0 = controller.reference().at(0.0).x;
        let mut plant = Plant::new(cfg, V2::new(x0[0], x0[1]));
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
        let sample = plant.sample_now();
        Lockstep {
            plant,
            controller,
            estimator,
            shadow,
            selector,
            profile,
            pending: Vec::with_capacity(decimation),
            decimation,
            sample,
            k: 0,
        }
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// One period: the controller answers the current state, the estimator runs when its period is
    /// due, the plant integrates the command over one period.
    pub fn step(&mut self) -> (Record, Option<ControllerOutput>) {
        let s = self.sample;
        let input = ControllerInput {
            t: s.t,
            x: [s.x.x, s.x.y],
            v: [s.v.x, s.v.y],
            f_h: [s.f_sensor.x, s.f_sensor.y],
        };
        let out = self.controller.step(&input, &self.profile);
        // A refused step sends no command: the plant holds the last (here: zero) and would time out.
        let u = out.map(|o| o.u).unwrap_or([0.0; 2]);
        let rec = self.record(&s, out.as_ref());

        self.pending.push(s);
        if self.pending.len() >= self.decimation {
            for p in self.pending.drain(..) {
                let (x, v, f) = ([p.x.x, p.x.y], [p.v.x, p.v.y], [p.f_sensor.x, p.f_sensor.y]);
                self.estimator.update(x, v, f);
                self.shadow.update(x, v, f);
            }
            self.profile = self
                .selector
                .select(self.estimator.stiffness(), self.estimator.damping());
            self.profile.seq = self.k;
        }
        self.sample = self.plant.step(u);
        self.k += 1;
        (rec, out)
    }

    fn record(&self, s: &PlantSample, o: Option<&ControllerOutput>) -> Record {
        let o = o.copied().unwrap_or_default();
        let p = &self.profile;
        Record {
            t: s.t,
            x_d_x: o.desired_trajectory[0],
            x_d_y: o.desired_trajectory[1],
            x_r_x: o.admittance_trajectory[0],
            x_r_y: o.admittance_trajectory[1],
            x_x: s.x.x,
            x_y: s.x.y,
            e_r_x: o.admittance_error[0],
            e_r_y: o.admittance_error[1],
            e_d_x: o.desired_trajectory[0] - s.x.x,
            e_d_y: o.desired_trajectory[1] - s.x.y,
            u_x: o.u[0],
            u_y: o.u[1],
            f_e_x: s.f_sensor.x,
            f_e_y: s.f_sensor.y,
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
            tau_1: s.tau[0],
            tau_2: s.tau[1],
            mode: s.mode as u8,
        }
    }

    /// Runs `duration` seconds and returns every period's record.
    pub fn run(cfg: &Config, duration: f64) -> Vec<Record> {
        let mut sim = Lockstep::new(cfg);
        let n = (duration / cfg.timing.period_s()).round() as usize;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            out.push(sim.step().0);
        }
        out
    }
}
