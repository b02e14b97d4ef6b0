//! The admittance trajectory (23)-(24): x_r = x_d - x_bar, with
//! M_d x_bar'' + D_d x_bar' + K_d x_bar = f_d - f_h (the paper swaps K_d and D_d).

/// One axis' admittance state, integrated once per period (semi-implicit Euler).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct AdmittanceFilter {
    /// x_bar and x_bar' of (24).
    pub offset: f64,
    pub offset_rate: f64,
}

/// x_r, x_r', x_r'' of one axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdmittanceTrajectory {
    pub x: f64,
    pub v: f64,
    pub a: f64,
}

impl AdmittanceFilter {
    /// The admittance trajectory (23) for the desired motion (x_d, x_d', x_d'') and the force error
    /// `f_d - f_h`, then advances x_bar by one period `dt`.
    pub fn step(
        &mut self,
        desired: (f64, f64, f64),
        force_error: f64,
        m_d: f64,
        d_d: f64,
        k_d: f64,
        dt: f64,
    ) -> AdmittanceTrajectory {
        let acc = (force_error - d_d * self.offset_rate - k_d * self.offset) / m_d;
        let out = AdmittanceTrajectory {
            x: desired.0 - self.offset,
            v: desired.1 - self.offset_rate,
            a: desired.2 - acc,
        };
        self.offset_rate += dt * acc;
        self.offset += dt * self.offset_rate;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Convention-free check: x_r - x_d responds to (f_h - f_d) through 1/(M_d s^2 + D_d s + K_d), so
    /// the robot yields toward the extra force on it, with static gain 1/K_d.
    #[test]
    fn yields_toward_extra_force_with_static_gain_one_over_k_d() {
        let (m_d, d_d, k_d) = (1.0, 4.66, 12.5);
        for extra in [2.0, -3.0] {
            let mut f = AdmittanceFilter::default();
            let mut last = None;
            for k in 0..20_000 {
                // f_d - f_h = -extra: the environment pushes `extra` N harder than desired.
                let tr = f.step((0.3, 0.0, 0.0), -extra, m_d, d_d, k_d, 1e-3);
                if k == 50 {
                    assert_eq!(
                        (tr.x - 0.3).signum(),
                        extra.signum(),
                        "yields toward the force"
                    );
                }
                last = Some(tr);
            }
            let dx = last.unwrap().x - 0.3;
            assert!(
                (dx - extra / k_d).abs() < 1e-6,
                "static gain: {dx} vs {}",
                extra / k_d
            );
        }
    }
}
