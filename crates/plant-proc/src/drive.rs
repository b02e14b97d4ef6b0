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

/// Motor torques for the Cartesian force `u` at `pose`: tau = J^T u with J = dx/dq = J_q^-1, clipped
/// to the limit; and the Cartesian force they apply, J_q^T tau.
pub fn motor_torques(pose: &Pose, u: [f64; 2], limit: f64) -> (V2, V2) {
    let jq: M2 = pose.active_jacobian();
    let tau = jq
        .transpose()
        .try_inverse()
        .map(|jt_inv| clip_torque(jt_inv * V2::new(u[0], u[1]), limit))
        .unwrap_or_else(V2::zeros);
    (tau, jq.transpose() * tau)
}

/// The controlled stop's torque: joint damping, clipped to the motor limits.
pub fn brake_torque(qd: V2, damping: f64, limit: f64) -> V2 {
    clip_torque(-damping * qd, limit)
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
            brake_torque(V2::new(0.5, -5.0), 20.0, 20.0),
            V2::new(-10.0, 20.0)
        );
    }
}
