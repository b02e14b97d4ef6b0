//! The TDE adaptive robust admittance control law (30)-(31) and the one-step-late TDE error (33).

use ipc_types::ImpedanceProfile;
use robot_config::Config;

use crate::admittance::AdmittanceFilter;
use crate::robust::RobustTerm;
use robot_config::Reference;

/// One plant sample as the controller sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerInput {
    /// Simulated time of the sample, s.
    pub t: f64,
    pub x: [f64; 2],
    pub v: [f64; 2],
    /// Measured interaction force f_h (= f_e), N.
    pub f_h: [f64; 2],
}

impl ControllerInput {
    pub fn is_finite(&self) -> bool {
        std::iter::once(&self.t)
            .chain(&self.x)
            .chain(&self.v)
            .chain(&self.f_h)
            .all(|v| v.is_finite())
    }
}

/// The command and every internal signal worth watching.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ControllerOutput {
    /// Cartesian force command u (30), N.
    pub u: [f64; 2],
    /// TDE error eps_(k-1) (33), m/s^2 (0 on the first step).
    pub tde_error: [f64; 2],
    /// W_ii (36), m/s^2.
    pub adaptive_gain: [f64; 2],
    /// e_r = x_r - x (25), m.
    pub admittance_error: [f64; 2],
    /// r = e_r' + K e_r (26), m/s.
    pub filtered_error: [f64; 2],
    /// x_r (23), m.
    pub admittance_trajectory: [f64; 2],
    /// x_d, m.
    pub desired_trajectory: [f64; 2],
    /// f_d (5), N.
    pub desired_force: [f64; 2],
    /// The bracket of (30), x_r'' + K e_r' + K_1 r + rho, m/s^2.
    pub commanded_acceleration: [f64; 2],
}

/// The time-delay line of (31): the previous period's command, force, velocity and bracket.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DelayLine {
    u: [f64; 2],
    f_h: [f64; 2],
    v: [f64; 2],
    a_cmd: [f64; 2],
    primed: bool,
}

/// The controller of one robot (both axes; every gain is diagonal).
#[derive(Clone, Debug)]
pub struct AdmittanceController {
    reference: Reference,
    m_bar: [f64; 2],
    k: [f64; 2],
    k1: [f64; 2],
    period: f64,
    admittance: [AdmittanceFilter; 2],
    robust: [RobustTerm; 2],
    delay: DelayLine,
}

impl AdmittanceController {
    pub fn new(cfg: &Config) -> Self {
        let c = &cfg.controller;
        AdmittanceController {
            reference: cfg.reference.clone(),
            m_bar: c.m_bar,
            k: c.k,
            k1: c.k1,
            period: cfg.timing.period_s(),
            admittance: [AdmittanceFilter::default(); 2],
            robust: [RobustTerm::new(c); 2],
            delay: DelayLine {
                u: [0.0; 2],
                f_h: [0.0; 2],
                v: [0.0; 2],
                a_cmd: [0.0; 2],
                primed: false,
            },
        }
    }

    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// One period: the command that answers `input`, with the newest impedance `profile`.
    /// `None` (and no state change) when the input holds a non-finite value.
    pub fn step(
        &mut self,
        input: &ControllerInput,
        profile: &ImpedanceProfile,
    ) -> Option<ControllerOutput> {
        if !input.is_finite() || !profile.is_usable() {
            return None;
        }
        if !self.delay.primed {
            // Seed the delay line as if the robot had been held at rest: N_hat(0) = 0.
            self.delay = DelayLine {
                u: input.f_h.map(|f| -f),
                f_h: input.f_h,
                v: input.v,
                a_cmd: [0.0; 2],
                primed: true,
            };
        }
        let l = self.period;
        let xd = self.reference.at(input.t);
        let mut out = ControllerOutput::default();
        for i in 0..2 {
            // (5): f_d = -(K_e x_d + D_e x_d') with the estimated environment.
            let f_d =
                -(profile.stiffness_estimate[i] * xd.x[i] + profile.damping_estimate[i] * xd.v[i]);
            // (23)-(24)
            let xr = self.admittance[i].step(
                (xd.x[i], xd.v[i], xd.a[i]),
                f_d - input.f_h[i],
                profile.desired_mass[i],
                profile.desired_damping[i],
                profile.desired_stiffness[i],
                l,
            );
            // (25)-(26)
            let e_r = xr.x - input.x[i];
            let e_r_dot = xr.v - input.v[i];
            let r = e_r_dot + self.k[i] * e_r;
            // (35)-(36)
            let rho = self.robust[i].step(r, l);
            // (30): bracket in acceleration units
            let a_cmd = xr.a + self.k[i] * e_r_dot + self.k1[i] * r + rho;
            // (31): N_hat = u(t-L) + f_h(t-L) - M_bar x''(t-L), x'' by backward difference
            let acc_measured = (input.v[i] - self.delay.v[i]) / l;
            let n_hat = self.delay.u[i] + self.delay.f_h[i] - self.m_bar[i] * acc_measured;
            let u = self.m_bar[i] * a_cmd + n_hat - input.f_h[i];
            // (33), measurable one step late
            out.tde_error[i] = self.delay.a_cmd[i] - acc_measured;

            out.u[i] = u;
            out.adaptive_gain[i] = self.robust[i].adaptive_gain;
            out.admittance_error[i] = e_r;
            out.filtered_error[i] = r;
            out.admittance_trajectory[i] = xr.x;
            out.desired_trajectory[i] = xd.x[i];
            out.desired_force[i] = f_d;
            out.commanded_acceleration[i] = a_cmd;

            self.delay.u[i] = u;
            self.delay.f_h[i] = input.f_h[i];
            self.delay.v[i] = input.v[i];
            self.delay.a_cmd[i] = a_cmd;
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile() -> ImpedanceProfile {
        let mut p = ImpedanceProfile::new();
        p.stiffness_estimate = [0.8; 2];
        p.damping_estimate = [0.5; 2];
        p.desired_stiffness = [12.5; 2];
        p.desired_damping = [4.66; 2];
        p.desired_mass = [1.0; 2];
        p
    }

    /// On a pure double integrator M_bar x'' = u + f_h, TDE is exact: eps = 0 after the first step.
    #[test]
    fn tde_error_vanishes_on_the_nominal_model() {
        let cfg = Config::default();
        let mut c = AdmittanceController::new(&cfg);
        let m = cfg.controller.m_bar;
        let (mut x, mut v) = ([0.075, 0.65], [0.0, 0.0]);
        let l = cfg.timing.period_s();
        for k in 0..2000 {
            let f_h = [-0.8 * x[0] - 0.5 * v[0], -0.8 * x[1] - 0.5 * v[1]];
            let inp = ControllerInput {
                t: k as f64 * l,
                x,
                v,
                f_h,
            };
            let out = c.step(&inp, &profile()).unwrap();
            if k > 1 {
                for i in 0..2 {
                    assert!(out.tde_error[i].abs() < 1e-6, "k {k}: {:?}", out.tde_error);
                }
            }
            for i in 0..2 {
                // Force held over the period; f_h sampled (as the TDE assumes).
                let a = (out.u[i] + f_h[i]) / m[i];
                x[i] += v[i] * l + 0.5 * a * l * l;
                v[i] += a * l;
            }
        }
    }

    #[test]
    fn non_finite_input_is_refused_without_state_change() {
        let cfg = Config::default();
        let mut c = AdmittanceController::new(&cfg);
        let bad = ControllerInput {
            t: 0.0,
            x: [f64::NAN, 0.5],
            v: [0.0; 2],
            f_h: [0.0; 2],
        };
        assert!(c.step(&bad, &profile()).is_none());
        let mut p = profile();
        p.desired_mass[0] = 0.0;
        let good = ControllerInput {
            x: [0.075, 0.65],
            ..bad
        };
        assert!(c.step(&good, &p).is_none());
        assert!(c.step(&good, &profile()).is_some());
    }
}
