//! The duality-principle impedance selector (21)-(22).

use ipc_types::ImpedanceProfile;
use robot_config::EstimatorParams;

/// Chooses the desired robot impedance from the estimated environment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImpedanceSelector {
    alpha1: f64,
    zeta: [f64; 2],
    m_d: [f64; 2],
}

impl ImpedanceSelector {
    pub fn new(p: &EstimatorParams) -> Self {
        ImpedanceSelector {
            alpha1: p.alpha1,
            zeta: p.zeta,
            m_d: p.m_d,
        }
    }

    /// (21) k_d,i = alpha_1 / k_hat_e,i; (22) d_d,i = 2 zeta_i sqrt(m_d,i (k_d,i + k_hat_e,i)) - d_hat_e,i,
    /// clipped at >= 0. Fills the estimate and impedance fields of a profile.
    pub fn select(&self, stiffness: [f64; 2], damping: [f64; 2]) -> ImpedanceProfile {
        let mut p = ImpedanceProfile::new();
        for i in 0..2 {
            let k_d = self.alpha1 / stiffness[i];
            let d_d = 2.0 * self.zeta[i] * (self.m_d[i] * (k_d + stiffness[i])).sqrt() - damping[i];
            p.stiffness_estimate[i] = stiffness[i];
            p.damping_estimate[i] = damping[i];
            p.desired_stiffness[i] = k_d;
            p.desired_damping[i] = d_d.max(0.0);
            p.desired_mass[i] = self.m_d[i];
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_of_21_and_22() {
        let s = ImpedanceSelector::new(&EstimatorParams::default());
        let p = s.select([0.8, 0.4], [0.5, 0.2]);
        assert!((p.desired_stiffness[0] - 12.5).abs() < 1e-12);
        assert!((p.desired_stiffness[1] - 25.0).abs() < 1e-12);
        let d0 = 2.0 * 0.707 * (12.5f64 + 0.8).sqrt() - 0.5;
        assert!((p.desired_damping[0] - d0).abs() < 1e-12);
        assert!(p.is_usable());
    }

    #[test]
    fn desired_damping_is_non_negative_over_the_whole_box() {
        let params = EstimatorParams::default();
        let s = ImpedanceSelector::new(&params);
        let n = 50;
        for i in 0..=n {
            for j in 0..=n {
                let k = 0.1 + 0.9 * i as f64 / n as f64;
                let d = 0.1 + 0.9 * j as f64 / n as f64;
                let p = s.select([k, k], [d, d]);
                assert!(p.desired_damping.iter().all(|v| *v >= 0.0));
                // and not merely by the clip: the formula itself is positive on the box
                let raw = 2.0 * 0.707 * (10.0 / k + k).sqrt() - d;
                assert!(raw > 0.0);
            }
        }
    }
}
