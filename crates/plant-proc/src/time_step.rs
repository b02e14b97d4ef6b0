//! One integration step of the robot with its set-valued Coulomb friction: RK4 of the smooth
//! dynamics between two half steps of the friction impulse (Strang splitting, second order while the
//! joints slide), and the step taken again in [`FRICTION_EVENT_SPLIT`] parts where a joint comes to
//! rest, breaks away or reverses (the sign's switch resolved to a tenth of the step). With it, ten
//! times more steps change no figure of the `default` or `paper` preset by more than 0.5 %
//! (docs/RESULTS.md).

use crate::friction::coulomb_impulse;
use crate::integrator::rk4;
use crate::{M2, V2};

/// A step in which a joint comes to rest, breaks away or reverses is taken again in this many parts.
pub const FRICTION_EVENT_SPLIT: u32 = 10;

/// What the friction impulse needs of one position: J_q and M^-1 (they depend on the position and
/// the payload only, so the end of one step is the start of the next).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub jq: M2,
    pub m_inv: M2,
}

/// The robot as the step sees it.
pub trait Dynamics {
    /// x'' of the smooth dynamics (everything but the Coulomb friction) at (x, v, t).
    fn acceleration(&self, x: V2, v: V2, t: f64) -> Option<V2>;
    /// J_q and M^-1 at position `x` and time `t` (None outside the workspace).
    fn frame(&self, x: V2, t: f64) -> Option<Frame>;
    /// The Coulomb friction torque of each joint at time `t`, N m.
    fn coulomb_level(&self, t: f64) -> f64;
}

/// The state after a step and the frame at its end.
pub type Stepped = (V2, V2, Frame);

/// One step of `h` from (x, v, t), whose frame is `frame`, resolving a friction event in
/// [`FRICTION_EVENT_SPLIT`] parts.
pub fn step(d: &impl Dynamics, x: V2, v: V2, t: f64, h: f64, frame: Frame) -> Option<Stepped> {
    let (out, event) = split_step(d, x, v, t, h, frame)?;
    if !event {
        return Some(out);
    }
    let k = FRICTION_EVENT_SPLIT;
    let hk = h / f64::from(k);
    let mut s = (x, v, frame);
    for j in 0..k {
        (s, _) = split_step(d, s.0, s.1, t + f64::from(j) * hk, hk, s.2)?;
    }
    Some(s)
}

/// One Strang step: half the friction impulse, RK4 of the smooth dynamics, the other half; and
/// whether a joint came to rest, broke away or reversed within it.
///
/// A joint that friction holds over the whole step (at rest at its start, and the whole step's
/// impulse takes all the rate the step gave it) does not move: the end impulse takes that rate (up to
/// the whole step's h F_c), and the position is projected back onto its rest (RK4 moved it by the
/// push it integrated before the impulse could act, a creep of h^2 q'' / 2 per step otherwise).
fn split_step(
    d: &impl Dynamics,
    x: V2,
    v: V2,
    t: f64,
    h: f64,
    frame: Frame,
) -> Option<(Stepped, bool)> {
    let start = impulse(frame, v, h * d.coulomb_level(t), [false; 2]);
    let (mut x1, v1) = rk4(x, start.v, t, h, |x, v, t| d.acceleration(x, v, t))?;
    let mut end_frame = d.frame(x1, t + h)?;
    let end_level = h * d.coulomb_level(t + h);
    // Held: at rest at the start, and the whole step's impulse takes all the step gave it.
    let would_stick = impulse(end_frame, v1, end_level, [false; 2]).sticks;
    let held = [0, 1].map(|i| start.sticks[i] && would_stick[i]);
    if held == [true; 2] {
        // Both joints held: the robot stays where it was.
        (x1, end_frame) = (x, frame);
    } else if held.contains(&true) {
        let dq = frame.jq * (x1 - x);
        let undo = V2::new(
            if held[0] { dq[0] } else { 0.0 },
            if held[1] { dq[1] } else { 0.0 },
        );
        x1 -= frame.jq.try_inverse()? * undo;
        end_frame = d.frame(x1, t + h)?;
    }
    let end = impulse(end_frame, v1, end_level, held);
    // A joint at rest reads a rate of round-off, whose sign means nothing.
    let reversed = |i: usize| !start.sticks[i] && !end.sticks[i] && start.qd[i] * end.qd[i] < 0.0;
    let event = (0..2).any(|i| start.sticks[i] != end.sticks[i] || reversed(i));
    end.v
        .iter()
        .all(|c| c.is_finite())
        .then_some(((x1, end.v, end_frame), event))
}

/// The velocity after a friction impulse, the joint rates after it, and whether each joint would
/// stick over a whole step.
struct Impulse {
    v: V2,
    qd: V2,
    sticks: [bool; 2],
}

/// The Coulomb friction impulse at one end of a step whose whole impulse limit is `level` (h F_c,
/// N m s), by the set-valued sign (see `friction`): half of it for each joint, or all of it for a
/// joint `held` over the step. Whether a joint would stick is judged on the whole step's impulse
/// (the impulse of h would bring it to rest): half a step's alone would see it flicker on a joint
/// that friction holds against a torque between F_c / 2 and F_c.
fn impulse(f: Frame, v: V2, level: f64, held: [bool; 2]) -> Impulse {
    let qd = f.jq * v;
    if level <= 0.0 {
        return Impulse {
            v,
            qd,
            sticks: [false; 2],
        };
    }
    let mobility = f.jq * f.m_inv * f.jq.transpose();
    let whole = coulomb_impulse(mobility, qd, V2::repeat(level));
    let limit = V2::new(
        if held[0] { level } else { 0.5 * level },
        if held[1] { level } else { 0.5 * level },
    );
    let lambda = if limit == V2::repeat(level) {
        whole
    } else {
        coulomb_impulse(mobility, qd, limit)
    };
    let after = v - f.m_inv * (f.jq.transpose() * lambda);
    Impulse {
        v: after,
        qd: f.jq * after,
        sticks: [0, 1].map(|i| whole[i].abs() < level * (1.0 - 1e-9)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two uncoupled unit inertias on joints = coordinates, pushed by a constant torque.
    struct Blocks {
        push: V2,
        coulomb: f64,
    }

    impl Dynamics for Blocks {
        fn acceleration(&self, _: V2, _: V2, _: f64) -> Option<V2> {
            Some(self.push)
        }
        fn frame(&self, _: V2, _: f64) -> Option<Frame> {
            Some(Frame {
                jq: M2::identity(),
                m_inv: M2::identity(),
            })
        }
        fn coulomb_level(&self, _: f64) -> f64 {
            self.coulomb
        }
    }

    fn run(d: &Blocks, v0: V2, h: f64, steps: usize) -> (V2, V2) {
        let mut s = (V2::zeros(), v0, d.frame(V2::zeros(), 0.0).unwrap());
        for k in 0..steps {
            s = step(d, s.0, s.1, k as f64 * h, h, s.2).unwrap();
        }
        (s.0, s.1)
    }

    #[test]
    fn a_push_below_the_coulomb_level_never_moves_a_joint_at_rest() {
        let d = Blocks {
            push: V2::new(0.3, -0.39),
            coulomb: 0.4,
        };
        let (x, v) = run(&d, V2::zeros(), 1e-4, 10_000);
        assert!(x.amax() < 1e-12 && v.amax() < 1e-12, "{x:?} {v:?}");
    }

    /// A block sliding at v0 against friction F with a push P < F stops at v0^2 / (2 (F - P)) and
    /// stays; one with P > F breaks away and accelerates at P - F (its break-away resolved to a
    /// tenth of a step: a rate error of h F / 20 at most).
    #[test]
    fn a_sliding_joint_stops_where_the_sign_law_says_and_a_strong_push_breaks_away() {
        let d = Blocks {
            push: V2::new(0.1, 0.6),
            coulomb: 0.4,
        };
        let (x, v) = run(&d, V2::new(0.03, 0.0), 1e-4, 5_000);
        let stop = 0.03f64.powi(2) / (2.0 * (0.4 - 0.1));
        assert!((x.x - stop).abs() < 1e-7, "{} vs {stop}", x.x);
        assert!(v.x.abs() < 1e-12);
        let t = 0.5;
        assert!(
            (v.y - (0.6 - 0.4) * t).abs() <= 1e-4 * 0.4 / 20.0,
            "{}",
            v.y
        );
        assert!((x.y - 0.5 * (0.6 - 0.4) * t * t).abs() < 1e-6, "{}", x.y);
    }
}
