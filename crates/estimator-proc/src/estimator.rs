//! Estimation of the environment's stiffness and damping per axis, from f_e = -(k_e x + d_e x').

use robot_config::{EstimatorMethod, EstimatorParams};

/// One axis: w_hat = [k_hat_e, d_hat_e], and the RLS covariance.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Axis {
    w: [f64; 2],
    gamma: [f64; 2],
    p: [[f64; 2]; 2],
}

/// The estimator of both axes.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvironmentEstimator {
    method: EstimatorMethod,
    lower: [f64; 2],
    upper: [f64; 2],
    forgetting: f64,
    p0: f64,
    dt: f64,
    axes: [Axis; 2],
}

impl EnvironmentEstimator {
    /// Estimates start at the lower bounds; `dt` is the sample period of the plant states.
    pub fn new(p: &EstimatorParams, dt: f64) -> Self {
        let lower = [p.stiffness_bounds[0], p.damping_bounds[0]];
        let upper = [p.stiffness_bounds[1], p.damping_bounds[1]];
        let axis = |i: usize| Axis {
            w: lower,
            gamma: [p.gamma_stiffness[i], p.gamma_damping[i]],
            p: [
                [p.rls_initial_covariance, 0.0],
                [0.0, p.rls_initial_covariance],
            ],
        };
        EnvironmentEstimator {
            method: p.method,
            lower,
            upper,
            forgetting: p.rls_forgetting,
            p0: p.rls_initial_covariance,
            dt,
            axes: [axis(0), axis(1)],
        }
    }

    /// Integrates one sample of position `x`, velocity `v` and measured force `f_e`.
    /// Non-finite samples are skipped (returns false).
    pub fn update(&mut self, x: [f64; 2], v: [f64; 2], f_e: [f64; 2]) -> bool {
        if !x.iter().chain(&v).chain(&f_e).all(|c| c.is_finite()) {
            return false;
        }
        for i in 0..2 {
            // (8): phi_i = -[x_i, x_i']
            let phi = [-x[i], -v[i]];
            let a = &mut self.axes[i];
            // (9): f_tilde = f_e,i - phi^T w_hat
            let err = f_e[i] - (phi[0] * a.w[0] + phi[1] * a.w[1]);
            match self.method {
                EstimatorMethod::Gradient => {
                    // (10)-(14): w_hat' = Proj(Gamma phi f_tilde); discrete: integrate, then clip.
                    for j in 0..2 {
                        a.w[j] += self.dt * a.gamma[j] * phi[j] * err;
                    }
                }
                EstimatorMethod::Rls => {
                    let pp = [
                        a.p[0][0] * phi[0] + a.p[0][1] * phi[1],
                        a.p[1][0] * phi[0] + a.p[1][1] * phi[1],
                    ];
                    let denom = self.forgetting + phi[0] * pp[0] + phi[1] * pp[1];
                    let gain = [pp[0] / denom, pp[1] / denom];
                    for j in 0..2 {
                        a.w[j] += gain[j] * err;
                    }
                    for r in 0..2 {
                        for c in 0..2 {
                            a.p[r][c] = (a.p[r][c] - gain[r] * pp[c]) / self.forgetting;
                        }
                    }
                    // Keep P symmetric and bounded (no wind-up while the excitation is poor).
                    let off = 0.5 * (a.p[0][1] + a.p[1][0]);
                    a.p[0][1] = off;
                    a.p[1][0] = off;
                    let cap = self.p0;
                    if a.p[0][0] + a.p[1][1] > 2.0 * cap {
                        a.p = [[cap, 0.0], [0.0, cap]];
                    }
                }
            }
            for j in 0..2 {
                a.w[j] = a.w[j].clamp(self.lower[j], self.upper[j]);
            }
        }
        true
    }

    /// Continues from earlier estimates (a restart), clipped into the box.
    pub fn resume_from(&mut self, stiffness: [f64; 2], damping: [f64; 2]) {
        for i in 0..2 {
            let w = [stiffness[i], damping[i]];
            for j in 0..2 {
                let v = if w[j].is_finite() {
                    w[j]
                } else {
                    self.lower[j]
                };
                self.axes[i].w[j] = v.clamp(self.lower[j], self.upper[j]);
            }
        }
    }

    /// k_hat_e per axis.
    pub fn stiffness(&self) -> [f64; 2] {
        [self.axes[0].w[0], self.axes[1].w[0]]
    }

    /// d_hat_e per axis.
    pub fn damping(&self) -> [f64; 2] {
        [self.axes[0].w[1], self.axes[1].w[1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn run(method: EstimatorMethod) -> EnvironmentEstimator {
        let p = EstimatorParams {
            method,
            ..Default::default()
        };
        let mut e = EnvironmentEstimator::new(&p, 1e-3);
        let w = std::f64::consts::FRAC_PI_3;
        for k in 0..20_000 {
            let t = k as f64 * 1e-3;
            let x = [0.075 + 0.1 * (w * t).sin(), 0.55 + 0.1 * (w * t).cos()];
            let v = [0.1 * w * (w * t).cos(), -0.1 * w * (w * t).sin()];
            let f = [-(0.8 * x[0] + 0.5 * v[0]), -(0.8 * x[1] + 0.5 * v[1])];
            e.update(x, v, f);
        }
        e
    }

    #[test]
    fn gradient_and_rls_converge_on_the_reference_motion() {
        for m in [EstimatorMethod::Gradient, EstimatorMethod::Rls] {
            let e = run(m);
            for i in 0..2 {
                assert!(
                    (e.stiffness()[i] - 0.8).abs() < 0.04,
                    "{m:?} {:?}",
                    e.stiffness()
                );
                assert!(
                    (e.damping()[i] - 0.5).abs() < 0.025,
                    "{m:?} {:?}",
                    e.damping()
                );
            }
        }
    }

    proptest! {
        #[test]
        fn estimates_never_leave_the_box(
            method in prop_oneof![Just(EstimatorMethod::Gradient), Just(EstimatorMethod::Rls)],
            samples in proptest::collection::vec(
                (-1e3f64..1e3, -1e3f64..1e3, -1e4f64..1e4, -1e4f64..1e4, -1e5f64..1e5, -1e5f64..1e5),
                1..200),
        ) {
            let p = EstimatorParams { method, ..Default::default() };
            let mut e = EnvironmentEstimator::new(&p, 1e-3);
            for (x0, x1, v0, v1, f0, f1) in samples {
                e.update([x0, x1], [v0, v1], [f0, f1]);
                for i in 0..2 {
                    prop_assert!((0.1..=1.0).contains(&e.stiffness()[i]));
                    prop_assert!((0.1..=1.0).contains(&e.damping()[i]));
                }
            }
        }
    }
}
