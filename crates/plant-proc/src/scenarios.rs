//! Disturbance scenarios that act through the physics, each switched on at a time: a payload at A0, a
//! friction step, sensor noise (the wall is in `environment`).

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};
use robot_config::{Scenario, SensorNoise};

use crate::V2;

/// Payload mass at A0 at time `t`, kg.
pub fn payload_at(s: &Scenario, t: f64) -> f64 {
    match &s.payload {
        Some(p) if t >= p.at_s => p.mass_kg,
        _ => 0.0,
    }
}

/// The friction multiplier at time `t`.
pub fn friction_factor_at(s: &Scenario, t: f64) -> f64 {
    match &s.friction {
        Some(f) if t >= f.at_s => f.factor,
        _ => 1.0,
    }
}

/// Seeded Gaussian noise on the measured force and velocity.
pub struct Noise {
    rng: StdRng,
    force: Normal<f64>,
    velocity: Normal<f64>,
}

impl Noise {
    pub fn new(n: &SensorNoise) -> Noise {
        Noise {
            rng: StdRng::seed_from_u64(n.seed),
            force: Normal::new(0.0, n.force_std).expect("validated std"),
            velocity: Normal::new(0.0, n.velocity_std).expect("validated std"),
        }
    }

    /// Adds one draw to each axis of the force and the velocity reading.
    pub fn apply(&mut self, f_sensor: &mut V2, v: &mut V2) {
        for i in 0..2 {
            f_sensor[i] += self.force.sample(&mut self.rng);
            v[i] += self.velocity.sample(&mut self.rng);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_config::{FrictionStep, PayloadStep};

    #[test]
    fn steps_switch_on_at_their_time() {
        let s = Scenario {
            payload: Some(PayloadStep {
                at_s: 1.0,
                mass_kg: 0.5,
            }),
            friction: Some(FrictionStep {
                at_s: 2.0,
                factor: 3.0,
            }),
            ..Default::default()
        };
        assert_eq!((payload_at(&s, 0.99), payload_at(&s, 1.0)), (0.0, 0.5));
        assert_eq!(
            (friction_factor_at(&s, 1.99), friction_factor_at(&s, 2.0)),
            (1.0, 3.0)
        );
    }
}
