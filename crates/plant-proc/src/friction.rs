//! Joint friction (paper section 5): a torque at each motor, viscous plus Coulomb, with the Coulomb
//! sign smoothed near zero speed.

use robot_config::Robot;

use crate::V2;

/// The friction torque 0.2 q' + 0.4 s(q') per joint (the paper's values by default), times `factor`
/// (a friction-step scenario), with the smooth sign s(w) = w / sqrt(w^2 + c^2), c =
/// `robot.coulomb_smoothing` (71 % of the Coulomb torque at q' = c).
pub fn joint_friction(r: &Robot, factor: f64, qd: V2) -> V2 {
    qd.map(|w| {
        factor
            * (r.viscous_friction * w
                + r.coulomb_friction * w
                    / (w * w + r.coulomb_smoothing * r.coulomb_smoothing).sqrt())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn friction_opposes_motion_and_reaches_its_coulomb_level() {
        let r = Robot::default();
        let f = joint_friction(&r, 1.0, V2::new(1.0, -1.0));
        // At 1 rad/s the smooth sign is within 1e-4 of 1: 0.2 + 0.4.
        assert!((f.x - 0.6).abs() < 1e-4 && (f.y + 0.6).abs() < 1e-4);
        assert_eq!(joint_friction(&r, 1.0, V2::zeros()), V2::zeros());
        let half = joint_friction(&r, 1.0, V2::new(r.coulomb_smoothing, 0.0)).x;
        let coulomb = r.coulomb_friction / 2f64.sqrt();
        assert!((half - (r.viscous_friction * r.coulomb_smoothing + coulomb)).abs() < 1e-12);
        assert_eq!(joint_friction(&r, 2.0, V2::new(1.0, 0.0)).x, 2.0 * f.x);
    }
}
