//! Five-bar kinematics: motors at A1 and A2, chain A1-A3-A0 (links 1, 3) with the elbow A3 to the
//! left, chain A2-A4-A0 (links 2, 4) with the elbow A4 to the right, A0 above the base.

use crate::{M2, V2};

/// Unit vector at angle `a`.
pub fn unit(a: f64) -> V2 {
    V2::new(a.cos(), a.sin())
}

/// `v` rotated by +90 degrees.
pub fn perp(v: V2) -> V2 {
    V2::new(-v.y, v.x)
}

/// One serial chain: base joint B, active link of length `la` along the unit vector `active_dir`,
/// passive link of length `lb` along `passive_dir`, ending at A0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainPose {
    pub active_dir: V2,
    pub passive_dir: V2,
    /// The elbow (A3 or A4).
    pub elbow: V2,
    /// d[active', passive']/dx': the links' angular velocities are `rate * x'`.
    pub rate: M2,
}

impl ChainPose {
    /// Absolute angle of the active link (the motor angle), rad.
    pub fn active(&self) -> f64 {
        self.active_dir.y.atan2(self.active_dir.x)
    }
    /// Absolute angle of the passive link, rad.
    pub fn passive(&self) -> f64 {
        self.passive_dir.y.atan2(self.passive_dir.x)
    }
}

/// The pose of both chains at one Cartesian position of A0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub x: V2,
    pub chain: [ChainPose; 2],
}

impl Pose {
    /// Active joint angles q = (q1, q2).
    pub fn q(&self) -> [f64; 2] {
        [self.chain[0].active(), self.chain[1].active()]
    }
    /// Jq = dq/dx (active joints): q' = Jq x'. Its inverse is J = dx/dq; motor torques are J^T u.
    pub fn active_jacobian(&self) -> M2 {
        let r0 = self.chain[0].rate.row(0);
        let r1 = self.chain[1].rate.row(0);
        M2::new(r0[0], r0[1], r1[0], r1[1])
    }
}

/// The five-bar geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FiveBar {
    /// Motor positions A1, A2.
    pub base: [V2; 2],
    /// Active link lengths (l1, l2) and passive link lengths (l3, l4).
    pub active_len: [f64; 2],
    pub passive_len: [f64; 2],
}

/// Elbow side: +1 to the left of the base-to-A0 line (A3), -1 to the right (A4).
const ELBOW_SIDE: [f64; 2] = [1.0, -1.0];

/// How close to a folded or stretched chain (sin of the angle between its links) still counts as inside
/// the workspace.
const SINGULAR_SIN: f64 = 0.05;

impl FiveBar {
    pub fn from_config(r: &robot_config::Robot) -> FiveBar {
        FiveBar {
            base: [V2::zeros(), V2::new(r.base_width, 0.0)],
            active_len: [r.link_length[0], r.link_length[1]],
            passive_len: [r.link_length[2], r.link_length[3]],
        }
    }

    /// Inverse kinematics with the velocity map of each chain; `None` outside the workspace or near a
    /// singular (folded or stretched) chain.
    pub fn inverse(&self, x: V2) -> Option<Pose> {
        let mut chain = [ChainPose {
            active_dir: V2::zeros(),
            passive_dir: V2::zeros(),
            elbow: V2::zeros(),
            rate: M2::zeros(),
        }; 2];
        for i in 0..2 {
            let (la, lb) = (self.active_len[i], self.passive_len[i]);
            // The elbow is where the circles |E - B| = la and |x - E| = lb meet, on its side.
            let d = x - self.base[i];
            let dist = d.norm();
            if dist <= 1e-9 {
                return None;
            }
            let along = (la * la - lb * lb + dist * dist) / (2.0 * dist);
            let h2 = la * la - along * along;
            if h2 < 0.0 {
                return None;
            }
            let dir = d / dist;
            let elbow = self.base[i] + along * dir + ELBOW_SIDE[i] * h2.sqrt() * perp(dir);
            let active_dir = (elbow - self.base[i]) / la;
            let passive_dir = (x - elbow) / lb;
            let sin_between = active_dir.x * passive_dir.y - active_dir.y * passive_dir.x;
            if sin_between.abs() < SINGULAR_SIN {
                return None;
            }
            // x' = la qa' n(qa) + lb qb' n(qb)  =>  [qa'; qb'] = A^-1 x'
            let a = M2::from_columns(&[la * perp(active_dir), lb * perp(passive_dir)]);
            chain[i] = ChainPose {
                active_dir,
                passive_dir,
                elbow,
                rate: a.try_inverse()?,
            };
        }
        Some(Pose { x, chain })
    }

    /// Forward kinematics from the active joint angles; `None` when the elbows are out of reach.
    pub fn forward(&self, q: [f64; 2]) -> Option<V2> {
        let e0 = self.base[0] + self.active_len[0] * unit(q[0]);
        let e1 = self.base[1] + self.active_len[1] * unit(q[1]);
        let (r0, r1) = (self.passive_len[0], self.passive_len[1]);
        let d = e1 - e0;
        let dist = d.norm();
        if dist <= 1e-12 || dist > r0 + r1 || dist < (r0 - r1).abs() {
            return None;
        }
        let a = (r0 * r0 - r1 * r1 + dist * dist) / (2.0 * dist);
        let h = (r0 * r0 - a * a).max(0.0).sqrt();
        let mid = e0 + d * (a / dist);
        // A0 lies to the left of A3 -> A4 (above the base): rotate d by +90 degrees.
        let perp = V2::new(-d.y, d.x) / dist;
        Some(mid + h * perp)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn robot() -> FiveBar {
        FiveBar::from_config(&robot_config::Robot::default())
    }

    /// Points of the disc of radius 0.15 m around the trajectory's centre.
    pub(crate) fn workspace_points() -> Vec<V2> {
        let mut v = Vec::new();
        for i in 0..=12 {
            for j in 0..=12 {
                let p = V2::new(-0.075 + 0.3 * i as f64 / 12.0, 0.40 + 0.3 * j as f64 / 12.0);
                if (p - V2::new(0.075, 0.55)).norm() <= 0.15 {
                    v.push(p);
                }
            }
        }
        v
    }

    #[test]
    fn elbows_are_on_their_sides() {
        let p = robot().inverse(V2::new(0.075, 0.55)).unwrap();
        assert!(p.chain[0].elbow.x < 0.0, "A3 to the left");
        assert!(p.chain[1].elbow.x > 0.15, "A4 to the right");
        for c in &p.chain {
            assert!(c.elbow.y > 0.0);
        }
    }

    #[test]
    fn forward_inverts_inverse_over_the_workspace() {
        let r = robot();
        for x in workspace_points() {
            let p = r.inverse(x).expect("inside the workspace");
            let back = r.forward(p.q()).unwrap();
            assert!((back - x).norm() < 1e-12, "{x:?} -> {back:?}");
            for (i, c) in p.chain.iter().enumerate() {
                let len = (x - c.elbow).norm();
                assert!((len - r.passive_len[i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn jacobians_equal_finite_differences() {
        let r = robot();
        let h = 1e-7;
        for x in workspace_points() {
            let p = r.inverse(x).unwrap();
            for k in 0..2 {
                let mut dx = V2::zeros();
                dx[k] = h;
                let pp = r.inverse(x + dx).unwrap();
                let pm = r.inverse(x - dx).unwrap();
                for i in 0..2 {
                    let da = (pp.chain[i].active() - pm.chain[i].active()) / (2.0 * h);
                    let db = (pp.chain[i].passive() - pm.chain[i].passive()) / (2.0 * h);
                    assert!((da - p.chain[i].rate[(0, k)]).abs() < 1e-6);
                    assert!((db - p.chain[i].rate[(1, k)]).abs() < 1e-6);
                }
            }
            // J = dx/dq from the forward map, and Jq J = I.
            let q = p.q();
            let mut j = M2::zeros();
            for k in 0..2 {
                let mut qp = q;
                let mut qm = q;
                qp[k] += h;
                qm[k] -= h;
                let d = (r.forward(qp).unwrap() - r.forward(qm).unwrap()) / (2.0 * h);
                j.set_column(k, &d);
            }
            let prod = p.active_jacobian() * j;
            assert!((prod - M2::identity()).norm() < 1e-5, "{prod}");
        }
    }
}
