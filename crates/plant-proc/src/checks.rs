//! Checks of a configuration that need the robot model: M_bar against what the sampled TDE loop holds.

use crate::{FiveBarDynamics, V2};
use robot_config::Config;

/// The range of M_bar the sampled TDE loop holds at period L: roughly K L lambda_max(M) to
/// 2 lambda_min(M) over the trajectory (docs/DESIGN.md section 7), and the eigenvalue extremes.
pub fn m_bar_range(cfg: &Config) -> (f64, f64) {
    let m = FiveBarDynamics::from_config(&cfg.robot);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for k in 0..64 {
        let d =
            cfg.reference
                .at(k as f64 / 64.0 * 2.0 * std::f64::consts::PI
                    / cfg.reference.angular_rate.max(1e-9));
        if let Some(t) = m.terms(V2::new(d.x[0], d.x[1]), V2::zeros(), 0.0) {
            let e = t.mass.symmetric_eigenvalues();
            lo = lo.min(e.min());
            hi = hi.max(e.max());
        }
    }
    let k = cfg.controller.k[0].max(cfg.controller.k[1]);
    (k * cfg.timing.period_s() * hi, 2.0 * lo)
}

/// Warnings (not refusals: the `paper` preset is meant to show the instability) about parameters the
/// loop cannot hold.
pub fn stability_warnings(cfg: &Config) -> Vec<String> {
    let (lo, hi) = m_bar_range(cfg);
    cfg.controller
        .m_bar
        .iter()
        .enumerate()
        .filter(|(_, m)| **m < lo || **m > hi)
        .map(|(i, m)| {
            format!(
                "controller.m_bar[{i}] = {m} is outside the range the sampled TDE loop holds at a {} us period \
                 (about {lo:.3} to {hi:.2} kg): expect a limit cycle in u and the adaptive gain at its bound",
                cfg.timing.period_us
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_preset_is_inside_and_paper_preset_outside() {
        assert!(stability_warnings(&Config::preset(robot_config::Preset::Default)).is_empty());
        let w = stability_warnings(&Config::preset(robot_config::Preset::Paper));
        assert_eq!(w.len(), 2);
        assert!(w[0].contains("controller.m_bar[0]"));
    }
}
