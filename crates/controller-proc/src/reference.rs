//! The desired trajectory of section 5: x_d = [0.075 + 0.1 sin(pi t / 3), 0.55 + 0.1 cos(pi t / 3)].

/// x_d, x_d', x_d'' at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DesiredTrajectory {
    pub x: [f64; 2],
    pub v: [f64; 2],
    pub a: [f64; 2],
}

/// The reference generator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference {
    centre: [f64; 2],
    amplitude: [f64; 2],
    rate: f64,
}

impl Reference {
    pub fn new(r: &robot_config::Reference) -> Self {
        Reference {
            centre: r.centre,
            amplitude: r.amplitude,
            rate: r.angular_rate,
        }
    }

    /// x_d(t) and its derivatives.
    pub fn at(&self, t: f64) -> DesiredTrajectory {
        let (s, c) = (self.rate * t).sin_cos();
        let (a, w) = (self.amplitude, self.rate);
        DesiredTrajectory {
            x: [self.centre[0] + a[0] * s, self.centre[1] + a[1] * c],
            v: [a[0] * w * c, -a[1] * w * s],
            a: [-a[0] * w * w * s, -a[1] * w * w * c],
        }
    }
}
