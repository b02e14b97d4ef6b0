//! The TDE adaptive robust admittance control law (30)-(31) and the one-step-late TDE error (33).

use ipc_types::ImpedanceProfile;
use robot_config::{Config, DesiredForce};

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
    /// The Cartesian force the drive applied over the period that ended at this sample (the
    /// previous command after the torque limit; the holding force in the first sample), N.
    pub u_applied: [f64; 2],
}

impl ControllerInput {
    pub fn is_finite(&self) -> bool {
        std::iter::once(&self.t)
            .chain(&self.x)
            .chain(&self.v)
            .chain(&self.f_h)
            .chain(&self.u_applied)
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
    /// The impedance error of Remark 4 (Fig. 7), e_im = M_d e_d'' + D_d e_d' + K_d e_d + (f_e - f_d)
    /// with the desired trajectory tracking error e_d = x_d - x of (6) and e_d'' by the same backward
    /// difference as the TDE, N. Zero when the robot realises the target impedance (6) exactly.
    pub impedance_error: [f64; 2],
}

impl ControllerOutput {
    /// The command's control fields (u and every signal the supervisor watches) set from this output;
    /// seq, stamps and counters are the caller's.
    pub fn write_to(&self, c: &mut ipc_types::ControlCommand) {
        (c.u, c.tde_error, c.adaptive_gain) = (self.u, self.tde_error, self.adaptive_gain);
        (c.admittance_error, c.admittance_trajectory) =
            (self.admittance_error, self.admittance_trajectory);
        (c.desired_trajectory, c.desired_force) = (self.desired_trajectory, self.desired_force);
        c.filtered_error = self.filtered_error;
    }
}

/// The time-delay line of (31): the previous period's applied force, measured force, velocity and
/// bracket.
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
    desired_force: DesiredForce,
    /// The configured environment (K_e, D_e), for f_d by the model.
    environment: ([f64; 2], [f64; 2]),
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
            desired_force: c.desired_force,
            environment: (cfg.environment.stiffness, cfg.environment.damping),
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
        self.remember_applied(input);
        let xd = self.reference.at(input.t);
        let mut out = ControllerOutput::default();
        for i in 0..2 {
            self.axis(i, input, profile, &xd, &mut out);
        }
        Some(out)
    }

    /// The delay line of (31): what the drive applied in the last period (at the first step, the robot
    /// held at rest before arming: u(-L) is the drive's holding force G(x0) - f_h(x0), x''(-L) = 0, so
    /// N_hat(0) = G(x0)).
    fn remember_applied(&mut self, input: &ControllerInput) {
        if !self.delay.primed {
            self.delay = DelayLine {
                u: input.u_applied,
                f_h: input.f_h,
                v: input.v,
                a_cmd: [0.0; 2],
                primed: true,
            };
        } else {
            // (31) remembers what the drive applied, not what was asked: a torque limit then never
            // winds the estimate up.
            self.delay.u = input.u_applied;
        }
    }

    /// Axis `i` of (5), (23)-(26), (30)-(36), the TDE error (33) and Fig. 7's impedance error.
    fn axis(
        &mut self,
        i: usize,
        input: &ControllerInput,
        profile: &ImpedanceProfile,
        xd: &robot_config::DesiredTrajectory,
        out: &mut ControllerOutput,
    ) {
        let l = self.period;
        // (5): f_d = -(K_e x_d + D_e x_d'), with the configured environment (as printed) or
        // with its estimates (what a real robot knows).
        let (ke, de) = match self.desired_force {
            DesiredForce::Model => (self.environment.0[i], self.environment.1[i]),
            DesiredForce::Estimated => (profile.stiffness_estimate[i], profile.damping_estimate[i]),
        };
        let f_d = -(ke * xd.x[i] + de * xd.v[i]);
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
        // Remark 4's impedance error, with the profile in force.
        out.impedance_error[i] = impedance_error(
            (
                profile.desired_mass[i],
                profile.desired_damping[i],
                profile.desired_stiffness[i],
            ),
            (xd.x[i], xd.v[i], xd.a[i]),
            (input.x[i], input.v[i], acc_measured),
            input.f_h[i] - f_d,
        );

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
}

/// Remark 4's impedance error of one axis, e_im = M_d e_d'' + D_d e_d' + K_d e_d + (f_e - f_d), with
/// e_d = x_d - x (6), N: zero where the robot realises the target impedance
/// M_d e_d'' + D_d e_d' + K_d e_d = -(f_e - f_d). `impedance` is (M_d, D_d, K_d), `desired` and
/// `actual` are (position, velocity, acceleration) of x_d and x.
pub fn impedance_error(
    impedance: (f64, f64, f64),
    desired: (f64, f64, f64),
    actual: (f64, f64, f64),
    force_error: f64,
) -> f64 {
    let (m_d, d_d, k_d) = impedance;
    let e_d = desired.0 - actual.0;
    let e_d_dot = desired.1 - actual.1;
    let e_d_ddot = desired.2 - actual.2;
    m_d * e_d_ddot + d_d * e_d_dot + k_d * e_d + force_error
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

    /// A point mass `mass` x'' = u + f_h with the force held over each period (exact integration),
    /// f_h of the environment sampled at the start of the period; the controller in the loop.
    /// Returns per step: the controller's output and the plant's acceleration over the period.
    fn run_point_mass(mass: [f64; 2], steps: usize) -> Vec<(ControllerOutput, [f64; 2])> {
        let cfg = Config::default();
        let mut c = AdmittanceController::new(&cfg);
        let l = cfg.timing.period_s();
        let (mut x, mut v) = ([0.075, 0.65], [0.0, 0.0]);
        let f_env = |x: [f64; 2], v: [f64; 2]| [-0.8 * x[0] - 0.5 * v[0], -0.8 * x[1] - 0.5 * v[1]];
        // Held at rest before arming: the holding force balances the environment.
        let mut applied = f_env(x, v).map(|f| -f);
        let mut out = Vec::with_capacity(steps);
        for k in 0..steps {
            let f_h = f_env(x, v);
            let inp = ControllerInput {
                t: k as f64 * l,
                x,
                v,
                f_h,
                u_applied: applied,
            };
            let o = c.step(&inp, &profile()).unwrap();
            let mut acc = [0.0; 2];
            for i in 0..2 {
                acc[i] = (o.u[i] + f_h[i]) / mass[i];
                x[i] += v[i] * l + 0.5 * acc[i] * l * l;
                v[i] += acc[i] * l;
            }
            applied = o.u;
            out.push((o, acc));
        }
        out
    }

    /// On the nominal model M_bar x'' = u + f_h, TDE is exact: eps = 0 from the first step on.
    #[test]
    fn tde_error_vanishes_on_the_nominal_model() {
        let m = Config::default().controller.m_bar;
        for (k, (o, _)) in run_point_mass(m, 2000).iter().enumerate() {
            assert!(
                o.tde_error.iter().all(|e| e.abs() < 1e-9),
                "k {k}: {:?}",
                o.tde_error
            );
        }
    }

    /// With a plant 5x heavier than M_bar the TDE is not exact: N = (m - M_bar) x'', and (33) says
    /// eps_k = a_cmd(k-1) - x''(k-1) = (N(k-1) - N(k-2)) / M_bar = (m / M_bar - 1)(x''(k-1) - x''(k-2)).
    #[test]
    fn tde_error_under_a_model_mismatch_is_the_change_of_n_over_one_period() {
        let m_bar = Config::default().controller.m_bar;
        let mass = [5.0 * m_bar[0], 5.0 * m_bar[1]];
        let run = run_point_mass(mass, 3000);
        let mut largest: f64 = 0.0;
        for k in 2..run.len() {
            for i in 0..2 {
                let expected = (mass[i] / m_bar[i] - 1.0) * (run[k - 1].1[i] - run[k - 2].1[i]);
                let eps = run[k].0.tde_error[i];
                assert!(
                    (eps - expected).abs() <= 1e-9 * (1.0 + expected.abs()),
                    "k {k} axis {i}: eps {eps}, (33) says {expected}"
                );
                largest = largest.max(eps.abs());
            }
        }
        assert!(largest > 1e-3, "the mismatch left no TDE error ({largest})");
    }

    /// Under a force limit the drive applies less than was asked. A TDE that remembers what was
    /// applied keeps its estimate N_hat exact on the nominal model (N = 0) while saturated; one that
    /// remembered the command would take the clipped part for a disturbance and wind up (the bug
    /// this guards against). N_hat = u + f_h - M_bar a_cmd by (30).
    #[test]
    fn the_tde_remembers_the_applied_force_not_the_command() {
        let cfg = Config::default();
        let m = cfg.controller.m_bar;
        let l = cfg.timing.period_s();
        let limit = 0.05;
        let run = |feed_command: bool| {
            let mut c = AdmittanceController::new(&cfg);
            let (mut x, mut v) = ([0.075, 0.65], [0.0, 0.0]);
            let (mut applied, mut asked) = ([0.0; 2], [0.0; 2]);
            let (mut clipped, mut worst) = (0, 0.0f64);
            for k in 0..3000 {
                let inp = ControllerInput {
                    t: k as f64 * l,
                    x,
                    v,
                    f_h: [0.0; 2],
                    u_applied: if feed_command { asked } else { applied },
                };
                let o = c.step(&inp, &profile()).unwrap();
                for i in 0..2 {
                    let n_hat = o.u[i] - m[i] * o.commanded_acceleration[i];
                    worst = worst.max(n_hat.abs());
                }
                asked = o.u;
                applied = o.u.map(|u| u.clamp(-limit, limit));
                clipped += usize::from(applied != asked);
                for i in 0..2 {
                    let a = applied[i] / m[i];
                    x[i] += v[i] * l + 0.5 * a * l * l;
                    v[i] += a * l;
                }
            }
            (clipped, worst)
        };
        let (clipped, worst) = run(false);
        assert!(clipped > 10, "the limit never clipped ({clipped})");
        assert!(worst < 1e-9, "N_hat under clipping reached {worst} N");
        let (_, worst_cmd) = run(true);
        assert!(
            worst_cmd > 1e-2,
            "feeding the command changed nothing ({worst_cmd} N)"
        );
    }

    /// Remark 4: where the robot realises the target impedance (6) exactly, e_im is zero. The robot is
    /// driven along x = x_d - e_d with e_d = A sin(w t), and the sensor reads the force that makes (6)
    /// hold with the controller's own derivatives (e_d' from the measured velocity, e_d'' from its
    /// backward difference): e_im = 0 to round-off. With e_d = x - x_d (the flipped sign) the same
    /// run gives 2 (f_e - f_d), which this also fails on.
    #[test]
    fn the_impedance_error_vanishes_where_the_target_impedance_holds() {
        let mut cfg = Config::default();
        cfg.controller.desired_force = DesiredForce::Model;
        let (ke, de) = (cfg.environment.stiffness, cfg.environment.damping);
        let mut c = AdmittanceController::new(&cfg);
        let p = profile();
        let l = cfg.timing.period_s();
        let (amp, w) = ([0.004, -0.003], [2.0, 3.0]);
        let mut v_prev: Option<[f64; 2]> = None;
        let mut largest_force_error: f64 = 0.0;
        for k in 0..3000 {
            let t = k as f64 * l;
            let xd = c.reference().at(t);
            let mut inp = ControllerInput {
                t,
                x: [0.0; 2],
                v: [0.0; 2],
                f_h: [0.0; 2],
                u_applied: [0.0; 2],
            };
            let mut f_d = [0.0; 2];
            for i in 0..2 {
                let e = amp[i] * (w[i] * t).sin();
                let e_dot = amp[i] * w[i] * (w[i] * t).cos();
                inp.x[i] = xd.x[i] - e;
                inp.v[i] = xd.v[i] - e_dot;
                let acc = v_prev.map_or(0.0, |vp| (inp.v[i] - vp[i]) / l);
                let e_ddot = xd.a[i] - acc;
                f_d[i] = -(ke[i] * xd.x[i] + de[i] * xd.v[i]);
                let (m_d, d_d, k_d) = (
                    p.desired_mass[i],
                    p.desired_damping[i],
                    p.desired_stiffness[i],
                );
                // (6): M_d e_d'' + D_d e_d' + K_d e_d = -(f_e - f_d)
                inp.f_h[i] = f_d[i] - (m_d * e_ddot + d_d * e_dot + k_d * e);
                largest_force_error = largest_force_error.max((inp.f_h[i] - f_d[i]).abs());
            }
            v_prev = Some(inp.v);
            let o = c.step(&inp, &p).unwrap();
            for i in 0..2 {
                assert!(
                    (o.desired_force[i] - f_d[i]).abs() < 1e-12,
                    "f_d of axis {i}"
                );
                assert!(
                    o.impedance_error[i].abs() < 1e-9,
                    "k {k} axis {i}: e_im {} where (6) holds (f_e - f_d = {})",
                    o.impedance_error[i],
                    inp.f_h[i] - f_d[i]
                );
            }
        }
        // Not vacuous: the force error the flipped sign would double is there.
        assert!(largest_force_error > 0.03, "{largest_force_error}");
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
            u_applied: [0.0; 2],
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
