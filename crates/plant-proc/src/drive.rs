//! The drive: motor torques from the Cartesian command (tau = J^T u, clipped to the motor limits), the
//! check that keeps invalid commands from the motors, and the brake's damping torque.

use crate::kinematics::Pose;
use crate::{M2, V2};

/// Whether a command may reach the motors: finite and within `max_force` on each axis.
pub fn command_is_valid(u: [f64; 2], max_force: f64) -> bool {
    u.iter().all(|c| c.is_finite() && c.abs() <= max_force)
}

/// Each torque clipped to +-`limit`, N m.
pub fn clip_torque(tau: V2, limit: f64) -> V2 {
    tau.map(|t| t.clamp(-limit, limit))
}

/// What the motors do for one Cartesian force command at one pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorTorques {
    /// The torques applied, N m: tau = J^T u with J = dx/dq = J_q^-1, clipped to the limit.
    pub tau: V2,
    /// The Cartesian force they apply, J_q^T tau, N.
    pub applied: V2,
    /// Whether motor i asked for more than its limit (the torque was clipped).
    pub saturated: [bool; 2],
}

/// The motor torques for the Cartesian force `u` at `pose`, within `limit` (f64::INFINITY: an
/// unlimited drive).
pub fn motor_torques(pose: &Pose, u: [f64; 2], limit: f64) -> MotorTorques {
    let jq: M2 = pose.active_jacobian();
    let asked = jq
        .transpose()
        .try_inverse()
        .map(|jt_inv| jt_inv * V2::new(u[0], u[1]))
        .unwrap_or_else(V2::zeros);
    let tau = clip_torque(asked, limit);
    MotorTorques {
        tau,
        applied: jq.transpose() * tau,
        saturated: [asked[0].abs() > limit, asked[1].abs() > limit],
    }
}

/// The controlled stop's torque: joint damping plus the torque `hold` that carries the robot's
/// weight (zero in the horizontal plane), clipped to the motor limits. The robot decelerates
/// instead of falling; once still, the holding brake takes over (`DriveMode::Held`).
pub fn brake_torque(qd: V2, damping: f64, limit: f64, hold: V2) -> V2 {
    clip_torque(hold - damping * qd, limit)
}

/// The motor torques that carry the Cartesian load `g` (the gravity term G(x) of (1)) at `pose`:
/// J_q^T tau = g.
pub fn holding_torque(pose: &Pose, g: V2) -> V2 {
    pose.active_jacobian()
        .transpose()
        .try_inverse()
        .map_or_else(V2::zeros, |jt_inv| jt_inv * g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_commands_are_refused_and_torques_clipped() {
        assert!(command_is_valid([1.0, -200.0], 200.0));
        assert!(!command_is_valid([f64::NAN, 0.0], 200.0));
        assert!(!command_is_valid([0.0, f64::INFINITY], 200.0));
        assert!(!command_is_valid([200.1, 0.0], 200.0));
        assert_eq!(
            clip_torque(V2::new(30.0, -30.0), 20.0),
            V2::new(20.0, -20.0)
        );
        assert_eq!(
            brake_torque(V2::new(0.5, -5.0), 20.0, 20.0, V2::zeros()),
            V2::new(-10.0, 20.0)
        );
        assert_eq!(
            brake_torque(V2::zeros(), 20.0, 20.0, V2::new(3.0, -30.0)),
            V2::new(3.0, -20.0)
        );
    }
}
