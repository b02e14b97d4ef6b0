//! Checks of a configuration that need the robot model: M_bar against what the sampled TDE loop holds
//! (warnings at start: the supervisor's and `simulate`'s).

use crate::{FiveBarDynamics, V2};
use robot_config::Config;

/// The range of M_bar the sampled TDE loop holds at period L, over the trajectory (docs/DESIGN.md
/// section 7): at least K L lambda_max(M) (below it the delayed estimate cannot keep up), and at
/// most 2 lambda_min(M) / (1 + (w_d / mu) L): the TDE alone holds up to 2 lambda_min(M), and the
/// robust term's gain inside its boundary layer, up to w_d / mu, eats into that margin.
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
    let l = cfg.timing.period_s();
    (k * l * hi, 2.0 * lo / (1.0 + robust_gain(cfg) * l))
}

/// The largest gain of the robust term inside its boundary layer, w_d / mu, 1/s (per m/s of r).
fn robust_gain(cfg: &Config) -> f64 {
    cfg.controller.w_d / cfg.controller.mu
}

/// Warnings (not refusals: the `paper` preset is meant to show the instability) about parameters the
/// loop cannot hold, each naming the condition it crosses.
pub fn stability_warnings(cfg: &Config) -> Vec<String> {
    let (lo, hi) = m_bar_range(cfg);
    let l = cfg.timing.period_s();
    let mut w: Vec<String> = Vec::new();
    for (i, m) in cfg.controller.m_bar.iter().enumerate() {
        if *m < lo {
            w.push(format!(
                "controller.m_bar[{i}] = {m} is below K L lambda_max(M) = {lo:.3} kg, the least the sampled \
                 TDE loop holds at a {} us period: expect a limit cycle in u and the adaptive gain at its bound",
                cfg.timing.period_us
            ));
        } else if *m > hi {
            w.push(format!(
                "controller.m_bar[{i}] = {m} is above 2 lambda_min(M) / (1 + (w_d/mu) L) = {hi:.2} kg, the most \
                 the sampled TDE loop with its robust term holds at a {} us period: expect it to oscillate",
                cfg.timing.period_us
            ));
        }
    }
    let gl = robust_gain(cfg) * l;
    if gl > 1.0 {
        w.push(format!(
            "controller.w_d / controller.mu * L = {gl:.2} is above 1: the robust term alone is unstable at \
             a {} us period (lower w_d or raise mu)",
            cfg.timing.period_us
        ));
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_config::Preset;

    #[test]
    fn default_and_vertical_presets_are_inside_and_the_paper_preset_below() {
        assert!(stability_warnings(&Config::preset(Preset::Default)).is_empty());
        assert!(stability_warnings(&Config::preset(Preset::Vertical)).is_empty());
        let w = stability_warnings(&Config::preset(Preset::Paper));
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].contains("controller.m_bar[0]") && w[0].contains("below K L lambda_max"));
    }

    #[test]
    fn a_strong_robust_term_lowers_the_largest_m_bar_and_is_named() {
        let mut c = Config::preset(Preset::Default);
        c.controller.m_bar = [5.0, 5.0];
        // Without the robust term's share, 5 kg is inside 2 lambda_min(M) (about 6 kg).
        c.controller.w_d = 0.01;
        assert!(
            stability_warnings(&c).is_empty(),
            "{:?}",
            stability_warnings(&c)
        );
        // W/mu = 1000 at 1 kHz: the margin halves and 5 kg is too much.
        c.controller.w_d = 10.0;
        let w = stability_warnings(&c);
        assert!(
            w.iter()
                .any(|s| s.contains("controller.m_bar[0]") && s.contains("above 2 lambda_min")),
            "{w:?}"
        );
        // W/mu L above 1 is named on its own.
        c.controller.m_bar = [0.2, 0.2];
        c.controller.w_d = 20.0;
        let w = stability_warnings(&c);
        assert!(
            w.iter()
                .any(|s| s.contains("controller.w_d / controller.mu * L = 2.00")),
            "{w:?}"
        );
    }
}
