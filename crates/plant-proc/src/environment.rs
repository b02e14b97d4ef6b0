//! The environment the robot touches: (3) f_e = -(K_e x + D_e x'), anchored at A1, and the stiff wall
//! of the wall scenario.

use robot_config::{Environment, Wall};

use crate::V2;

/// The environment's force on the robot (3), N.
pub fn environment_force(e: &Environment, x: V2, v: V2) -> V2 {
    V2::new(
        -(e.stiffness[0] * x.x + e.damping[0] * v.x),
        -(e.stiffness[1] * x.y + e.damping[1] * v.y),
    )
}

/// The wall's force on the robot once it is in place (`at_s`) and the robot is beyond it: it only
/// pushes back (never pulls), N.
pub fn wall_force(w: &Wall, x: V2, v: V2, t: f64) -> V2 {
    if t >= w.at_s && x.y > w.y {
        V2::new(0.0, (-w.stiffness * (x.y - w.y) - w.damping * v.y).min(0.0))
    } else {
        V2::zeros()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_environment_is_a_spring_and_damper_to_the_origin() {
        let e = Environment::default();
        let f = environment_force(&e, V2::new(0.1, 0.5), V2::new(1.0, 0.0));
        assert!((f.x - -(0.8 * 0.1 + 0.5)).abs() < 1e-15);
        assert!((f.y - -(0.8 * 0.5)).abs() < 1e-15);
    }

    #[test]
    fn the_wall_pushes_back_only_beyond_it_and_after_it_appears() {
        let w = Wall {
            at_s: 2.0,
            y: 0.62,
            stiffness: 2e4,
            damping: 0.0,
            sensed: true,
        };
        assert_eq!(
            wall_force(&w, V2::new(0.0, 0.63), V2::zeros(), 1.0),
            V2::zeros()
        );
        assert_eq!(
            wall_force(&w, V2::new(0.0, 0.61), V2::zeros(), 3.0),
            V2::zeros()
        );
        let f = wall_force(&w, V2::new(0.0, 0.63), V2::zeros(), 3.0);
        assert!((f.y + 200.0).abs() < 1e-9 && f.x == 0.0);
        // Moving away fast never makes it pull.
        let d = Wall { damping: 1e4, ..w };
        assert_eq!(
            wall_force(&d, V2::new(0.0, 0.621), V2::new(0.0, -1.0), 3.0).y,
            0.0
        );
    }
}
