//! Joint friction (paper section 5): a torque at each motor, 0.2 q' + 0.4 sign(q') by default.
//!
//! The viscous part is smooth and goes into the RK4 acceleration. The Coulomb part is the set-valued
//! sign (a joint at rest sticks while the torque on it is below the Coulomb level), which no smoothing
//! and no explicit integrator renders faithfully: a smooth sign q' / sqrt(q'^2 + c^2) is stiff for a
//! small c (an RK4 step of 100 us is unstable below c of about 5e-5 rad/s and chatters) and biased
//! for a large one. It is integrated as an impulse at the end of each integration step instead
//! (time-stepping, as rigid-body simulators treat friction): the impulse is the one of the set-valued
//! sign over the step, found exactly for the two coupled joints by [`coulomb_impulse`].

use crate::{M2, V2};
use robot_config::Robot;

/// The viscous friction torque 0.2 q' per joint (the paper's value by default), times `factor` (a
/// friction-step scenario), N m.
pub fn viscous_friction(r: &Robot, factor: f64, qd: V2) -> V2 {
    qd * (factor * r.viscous_friction)
}

/// The Coulomb friction impulse lambda (N m s, per joint) over one step, for the joint rates `qd`
/// the step reached without it, the joint-space mobility `a` = J_q M^-1 J_q^T (SPD) and the impulse
/// limit `limit` = h F_c per joint. The joint rates after the step are qd - a lambda, and each joint
/// obeys the set-valued sign: sliding (rate after nonzero) with lambda = limit sign(rate after), or
/// stuck (rate after 0) with |lambda| <= limit. The nine cases of the two joints (each stuck,
/// sliding forward, sliding back) are tried in turn; `a` is SPD, so exactly one holds (up to
/// round-off at the boundary between two, where both give the same impulse).
pub fn coulomb_impulse(a: M2, qd: V2, limit: V2) -> V2 {
    if limit.iter().all(|l| *l <= 0.0) {
        return V2::zeros();
    }
    let tol = 1e-12 * (1.0 + qd.amax());
    let mut best = (f64::INFINITY, V2::zeros());
    for s0 in [0i8, 1, -1] {
        for s1 in [0i8, 1, -1] {
            let Some(lambda) = case_impulse(a, qd, limit, [s0, s1]) else {
                continue;
            };
            let violation = complementarity_violation(a, qd, limit, [s0, s1], lambda);
            if violation <= tol {
                return lambda;
            }
            if violation < best.0 {
                best = (violation, lambda);
            }
        }
    }
    // Round-off only (the exact solution exists): the least-violating case.
    best.1
}

/// The impulse of one case: `status[i]` 0 stuck (rate after 0), +-1 sliding that way (lambda =
/// +-limit). None when the stuck joints' system is singular.
fn case_impulse(a: M2, qd: V2, limit: V2, status: [i8; 2]) -> Option<V2> {
    let mut lambda = V2::new(
        f64::from(status[0]) * limit[0],
        f64::from(status[1]) * limit[1],
    );
    match (status[0] == 0, status[1] == 0) {
        (false, false) => {}
        (true, true) => lambda = a.try_inverse()? * qd,
        (true, false) => {
            // a00 l0 + a01 l1 = qd0
            if a[(0, 0)] <= 0.0 {
                return None;
            }
            lambda[0] = (qd[0] - a[(0, 1)] * lambda[1]) / a[(0, 0)];
        }
        (false, true) => {
            if a[(1, 1)] <= 0.0 {
                return None;
            }
            lambda[1] = (qd[1] - a[(1, 0)] * lambda[0]) / a[(1, 1)];
        }
    }
    Some(lambda)
}

/// How far `lambda` is from obeying the case `status` (0 when it does): a stuck joint's impulse
/// beyond its limit, a sliding joint whose rate after the step runs against its friction.
fn complementarity_violation(a: M2, qd: V2, limit: V2, status: [i8; 2], lambda: V2) -> f64 {
    let after = qd - a * lambda;
    (0..2)
        .map(|i| match status[i] {
            0 => (lambda[i].abs() - limit[i]).max(0.0),
            s => (-f64::from(s) * after[i]).max(0.0),
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn viscous_friction_opposes_motion_and_scales_with_the_step_factor() {
        let r = Robot::default();
        let f = viscous_friction(&r, 1.0, V2::new(1.0, -2.0));
        assert_eq!(f, V2::new(0.2, -0.4));
        assert_eq!(viscous_friction(&r, 3.0, V2::new(1.0, 0.0)).x, 3.0 * f.x);
    }

    fn mobility() -> M2 {
        M2::new(4.0, -1.5, -1.5, 2.0)
    }

    #[test]
    fn a_joint_too_slow_to_overcome_its_coulomb_impulse_stops() {
        let a = mobility();
        let limit = V2::new(1e-4, 1e-4);
        // Both slow: both stop, with an impulse inside the limit.
        let qd = V2::new(1e-4, -5e-5);
        let l = coulomb_impulse(a, qd, limit);
        assert!((qd - a * l).amax() < 1e-15, "{:?}", qd - a * l);
        assert!(l.iter().zip(&limit).all(|(l, m)| l.abs() <= m + 1e-18));
        // Both fast: both slide, each losing its full impulse.
        let qd = V2::new(1.0, -1.0);
        let l = coulomb_impulse(a, qd, limit);
        assert_eq!(l, V2::new(1e-4, -1e-4));
        // No Coulomb friction: no impulse.
        assert_eq!(coulomb_impulse(a, qd, V2::zeros()), V2::zeros());
    }

    #[test]
    fn one_joint_sticks_while_the_other_slides() {
        let a = mobility();
        let limit = V2::new(1e-4, 1e-4);
        let qd = V2::new(1.0, 5e-5);
        let l = coulomb_impulse(a, qd, limit);
        let after = qd - a * l;
        assert_eq!(l[0], 1e-4);
        assert!(
            after[1].abs() < 1e-15 && l[1].abs() <= 1e-4,
            "{after:?} {l:?}"
        );
    }

    proptest! {
        /// Whatever the rates and the (SPD) mobility, the impulse obeys the set-valued sign, takes
        /// energy out (never in).
        #[test]
        fn the_impulse_obeys_the_sign_law_and_only_dissipates(
            a00 in 0.1f64..10.0, a11 in 0.1f64..10.0, c in -0.95f64..0.95,
            q0 in -1e-3f64..1e-3, q1 in -1e-3f64..1e-3, l0 in 0.0f64..2e-4, l1 in 0.0f64..2e-4,
        ) {
            let off = c * (a00 * a11).sqrt();
            let a = M2::new(a00, off, off, a11);
            let (qd, limit) = (V2::new(q0, q1), V2::new(l0, l1));
            let l = coulomb_impulse(a, qd, limit);
            let after = qd - a * l;
            let tol = 1e-12;
            for i in 0..2 {
                prop_assert!(l[i].abs() <= limit[i] * (1.0 + 1e-9) + 1e-18, "{l:?} {limit:?}");
                if after[i].abs() > tol {
                    prop_assert!((l[i] - limit[i] * after[i].signum()).abs() <= 1e-9 * limit[i] + 1e-18,
                        "joint {i} slides at {} with impulse {} (limit {})", after[i], l[i], limit[i]);
                }
            }
            // Kinetic energy in joint space, 1/2 q'^T a^-1 q', never rises.
            let inv = a.try_inverse().unwrap();
            prop_assert!(after.dot(&(inv * after)) <= qd.dot(&(inv * qd)) * (1.0 + 1e-9) + 1e-24);
        }
    }
}
