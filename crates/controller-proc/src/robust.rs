//! The robust term (35)-(36): rho_i = w_ii sat(r_i / mu), w_ii' = Proj_[0, w_d](beta_w sat(r_i/mu) r_i).

use robot_config::{ControllerParams, RobustLaw};

/// sat(s): s clipped to [-1, 1].
pub fn sat(s: f64) -> f64 {
    s.clamp(-1.0, 1.0)
}

/// One axis' robust term and its adaptive gain W_ii.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobustTerm {
    law: RobustLaw,
    mu: f64,
    w_d: f64,
    beta_w: f64,
    sign_gain: f64,
    /// W_ii of (36), m/s^2.
    pub adaptive_gain: f64,
}

impl RobustTerm {
    pub fn new(p: &ControllerParams) -> Self {
        RobustTerm {
            law: p.robust_law,
            mu: p.mu,
            w_d: p.w_d,
            beta_w: p.beta_w,
            sign_gain: p.sign_gain,
            adaptive_gain: 0.0,
        }
    }

    /// rho_i (35) for the filtered error `r`, then W_ii advanced by one period `dt` (36).
    pub fn step(&mut self, r: f64, dt: f64) -> f64 {
        let s = sat(r / self.mu);
        match self.law {
            RobustLaw::None => 0.0,
            RobustLaw::Sign => self.sign_gain * if r == 0.0 { 0.0 } else { r.signum() },
            RobustLaw::Literal | RobustLaw::FrozenInBoundaryLayer => {
                let rho = self.adaptive_gain * s;
                let frozen = self.law == RobustLaw::FrozenInBoundaryLayer && r.abs() <= self.mu;
                if !frozen {
                    // The integrand s r is never negative; the projection keeps W in [0, w_d].
                    self.adaptive_gain =
                        (self.adaptive_gain + dt * self.beta_w * s * r).clamp(0.0, self.w_d);
                }
                rho
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(law: RobustLaw) -> ControllerParams {
        ControllerParams {
            robust_law: law,
            ..Default::default()
        }
    }

    #[test]
    fn w_grows_outside_the_layer_and_is_frozen_inside() {
        let mut t = RobustTerm::new(&params(RobustLaw::FrozenInBoundaryLayer));
        t.step(0.005, 1e-3);
        assert_eq!(t.adaptive_gain, 0.0);
        t.step(0.05, 1e-3);
        // beta_w sat(5) r dt = 100 * 1 * 0.05 * 1e-3
        assert!((t.adaptive_gain - 5e-3).abs() < 1e-15);
        let mut l = RobustTerm::new(&params(RobustLaw::Literal));
        l.step(0.005, 1e-3);
        assert!((l.adaptive_gain - 100.0 * 0.5 * 0.005 * 1e-3).abs() < 1e-15);
    }

    #[test]
    fn w_stays_within_its_bound_and_rho_is_w_sat() {
        let mut t = RobustTerm::new(&params(RobustLaw::Literal));
        for _ in 0..100_000 {
            t.step(-1.0, 1e-3);
        }
        assert_eq!(t.adaptive_gain, 5.0);
        assert_eq!(t.step(-0.005, 1e-3), -2.5);
        assert_eq!(
            RobustTerm::new(&params(RobustLaw::None)).step(1.0, 1e-3),
            0.0
        );
        assert_eq!(
            RobustTerm::new(&params(RobustLaw::Sign)).step(-1e-9, 1e-3),
            -1.0
        );
    }
}
