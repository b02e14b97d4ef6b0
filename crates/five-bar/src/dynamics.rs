//! The exact Cartesian dynamics (1) of the five-bar in the coordinate x of A0:
//! M(x) x'' + C(x, x') x' + G(x) = J_q^T tau + f_e.
//!
//! Every link's centre-of-mass velocity and angular velocity is linear in x' (v_c = J_v x',
//! omega = J_w x'), so M = sum m J_v^T J_v + I J_w^T J_w, and the velocity-product term is
//! C x' = sum m J_v^T a_bias + I J_w^T alpha_bias, with the link accelerations at x'' = 0.

use crate::kinematics::{FiveBar, Pose, perp};
use crate::{M2, V2};

/// Mass properties of the four links (1, 2 active; 3, 4 passive) and gravity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FiveBarDynamics {
    pub geometry: FiveBar,
    /// Masses of the active links of chains 1, 2 and of their passive links.
    pub active_mass: [f64; 2],
    pub passive_mass: [f64; 2],
    pub active_inertia: [f64; 2],
    pub passive_inertia: [f64; 2],
    /// Gravity along -y, m/s^2 (0 in the horizontal plane).
    pub g: f64,
}

/// M(x), C(x, x') x', G(x) and J_q at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynamicTerms {
    pub pose: Pose,
    pub mass: M2,
    pub coriolis: V2,
    pub gravity: V2,
}

/// Centre-of-mass velocity Jacobian and bias acceleration of one link.
struct LinkMotion {
    jv: M2,
    jw: nalgebra::RowVector2<f64>,
    a_bias: V2,
    alpha_bias: f64,
}

impl FiveBarDynamics {
    pub fn from_config(r: &robot_config::Robot) -> Self {
        FiveBarDynamics {
            geometry: FiveBar::from_config(r),
            active_mass: [r.link_mass[0], r.link_mass[1]],
            passive_mass: [r.link_mass[2], r.link_mass[3]],
            active_inertia: [r.link_inertia[0], r.link_inertia[1]],
            passive_inertia: [r.link_inertia[2], r.link_inertia[3]],
            g: if r.gravity { r.g } else { 0.0 },
        }
    }

    /// The two links of chain `i` (active, passive) at velocity `v` of A0.
    fn chain_links(&self, pose: &Pose, i: usize, v: V2) -> [LinkMotion; 2] {
        let c = &pose.chain[i];
        let (la, lb) = (self.geometry.active_len[i], self.geometry.passive_len[i]);
        let (ua, ub) = (c.active_dir, c.passive_dir);
        let (na, nb) = (perp(ua), perp(ub));
        let ra = c.rate.row(0).into_owned();
        let rb = c.rate.row(1).into_owned();
        let w = c.rate * v;
        // x'' = 0 = la (alpha_a n_a - w_a^2 u_a) + lb (alpha_b n_b - w_b^2 u_b)
        let alpha = c.rate * (la * w[0] * w[0] * ua + lb * w[1] * w[1] * ub);
        let elbow_acc = la * (alpha[0] * na - w[0] * w[0] * ua);
        [
            LinkMotion {
                jv: (0.5 * la * na) * ra,
                jw: ra,
                a_bias: 0.5 * elbow_acc,
                alpha_bias: alpha[0],
            },
            LinkMotion {
                jv: (la * na) * ra + (0.5 * lb * nb) * rb,
                jw: rb,
                a_bias: elbow_acc + 0.5 * lb * (alpha[1] * nb - w[1] * w[1] * ub),
                alpha_bias: alpha[1],
            },
        ]
    }

    /// M, C x' and G at position `x`, velocity `v`, with a point `payload` mass at A0.
    /// `None` outside the workspace.
    pub fn terms(&self, x: V2, v: V2, payload: f64) -> Option<DynamicTerms> {
        let pose = self.geometry.inverse(x)?;
        let mut mass = M2::identity() * payload;
        let mut coriolis = V2::zeros();
        let mut gravity = V2::new(0.0, payload * self.g);
        for i in 0..2 {
            let links = self.chain_links(&pose, i, v);
            let m = [self.active_mass[i], self.passive_mass[i]];
            let inertia = [self.active_inertia[i], self.passive_inertia[i]];
            for (k, l) in links.iter().enumerate() {
                mass += m[k] * l.jv.transpose() * l.jv + inertia[k] * l.jw.transpose() * l.jw;
                coriolis += m[k] * l.jv.transpose() * l.a_bias
                    + inertia[k] * l.jw.transpose() * l.alpha_bias;
                gravity += m[k] * self.g * l.jv.row(1).transpose();
            }
        }
        Some(DynamicTerms {
            pose,
            mass,
            coriolis,
            gravity,
        })
    }

    /// Potential energy of the links (and payload) in gravity, J.
    pub fn potential_energy(&self, pose: &Pose, payload: f64) -> f64 {
        let mut e = payload * self.g * pose.x.y;
        for i in 0..2 {
            let c = &pose.chain[i];
            let la = self.geometry.active_len[i];
            let lb = self.geometry.passive_len[i];
            let ya = self.geometry.base[i].y + 0.5 * la * c.active_dir.y;
            let yb = c.elbow.y + 0.5 * lb * c.passive_dir.y;
            e += self.g * (self.active_mass[i] * ya + self.passive_mass[i] * yb);
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(gravity: bool) -> FiveBarDynamics {
        let r = robot_config::Robot {
            gravity,
            ..Default::default()
        };
        FiveBarDynamics::from_config(&r)
    }

    use crate::kinematics::tests::workspace_points as points;

    #[test]
    fn mass_matrix_is_symmetric_positive_definite() {
        let m = model(false);
        for x in points() {
            let t = m.terms(x, V2::zeros(), 0.0).unwrap();
            assert!((t.mass - t.mass.transpose()).norm() < 1e-12);
            let eig = t.mass.symmetric_eigenvalues();
            assert!(eig.min() > 0.1, "{x:?}: {eig:?}");
        }
    }

    /// C x' from the Christoffel symbols of M, by central differences of M.
    #[test]
    fn coriolis_equals_christoffel_form() {
        let m = model(false);
        let h = 1e-6;
        let dm = |x: V2, k: usize| {
            let mut d = V2::zeros();
            d[k] = h;
            (m.terms(x + d, V2::zeros(), 0.0).unwrap().mass
                - m.terms(x - d, V2::zeros(), 0.0).unwrap().mass)
                / (2.0 * h)
        };
        for x in points() {
            for v in [V2::new(0.3, -0.2), V2::new(-0.1, 0.4), V2::new(0.05, 0.05)] {
                let t = m.terms(x, v, 0.0).unwrap();
                let d = [dm(x, 0), dm(x, 1)];
                let mut c = V2::zeros();
                for i in 0..2 {
                    for j in 0..2 {
                        for k in 0..2 {
                            c[i] +=
                                0.5 * (d[k][(i, j)] + d[j][(i, k)] - d[i][(j, k)]) * v[j] * v[k];
                        }
                    }
                }
                let scale = t.coriolis.norm().max(1e-3);
                assert!(
                    (c - t.coriolis).norm() / scale < 1e-5,
                    "{x:?} {v:?}: {c} vs {}",
                    t.coriolis
                );
            }
        }
    }

    /// M(x) at the trajectory's centre (0.075, 0.55), derived a second way from Table 1 and not from
    /// the code under test: the elbows by circle intersection written out here, every link's centre
    /// of mass and angle from them, velocities by central differences in time, the kinetic energy
    /// T = sum m |v_c|^2 / 2 + I w^2 / 2 = x'^T M x' / 2, and M by polarisation.
    #[test]
    fn the_mass_matrix_matches_an_independent_derivation_from_table_1() {
        let (l, base) = (0.5_f64, 0.15_f64);
        let m = [4.859, 4.859, 1.423, 4.053];
        let inertia = [0.128, 0.128, 0.0327, 0.093];
        // Link centres (x, y) and angles: [link 1, link 2, link 3, link 4] at end point p.
        let links = |p: (f64, f64)| -> [(f64, f64, f64); 4] {
            let elbow = |b: (f64, f64), side: f64| {
                let (dx, dy) = (p.0 - b.0, p.1 - b.1);
                let d = dx.hypot(dy);
                let along = d / 2.0; // equal link lengths
                let h = (l * l - along * along).sqrt();
                let (ux, uy) = (dx / d, dy / d);
                (
                    b.0 + along * ux - side * h * uy,
                    b.1 + along * uy + side * h * ux,
                )
            };
            let a3 = elbow((0.0, 0.0), 1.0);
            let a4 = elbow((base, 0.0), -1.0);
            let link = |from: (f64, f64), to: (f64, f64)| {
                (
                    (from.0 + to.0) / 2.0,
                    (from.1 + to.1) / 2.0,
                    (to.1 - from.1).atan2(to.0 - from.0),
                )
            };
            [
                link((0.0, 0.0), a3),
                link((base, 0.0), a4),
                link(a3, p),
                link(a4, p),
            ]
        };
        let kinetic = |v: (f64, f64)| {
            let h = 1e-6;
            let (x0, y0) = (0.075, 0.55);
            let fwd = links((x0 + h * v.0, y0 + h * v.1));
            let back = links((x0 - h * v.0, y0 - h * v.1));
            (0..4)
                .map(|k| {
                    let vx = (fwd[k].0 - back[k].0) / (2.0 * h);
                    let vy = (fwd[k].1 - back[k].1) / (2.0 * h);
                    let w = (fwd[k].2 - back[k].2) / (2.0 * h);
                    0.5 * m[k] * (vx * vx + vy * vy) + 0.5 * inertia[k] * w * w
                })
                .sum::<f64>()
        };
        let (t1, t2, t12) = (
            kinetic((1.0, 0.0)),
            kinetic((0.0, 1.0)),
            kinetic((1.0, 1.0)),
        );
        let expected = M2::new(2.0 * t1, t12 - t1 - t2, t12 - t1 - t2, 2.0 * t2);
        let got = model(false)
            .terms(V2::new(0.075, 0.55), V2::zeros(), 0.0)
            .unwrap()
            .mass;
        assert!(
            (got - expected).abs().max() < 1e-6,
            "M(x0) = {got} but Table 1 gives {expected}"
        );
    }

    #[test]
    fn gravity_is_gradient_of_potential() {
        let m = model(true);
        let h = 1e-6;
        for x in points() {
            let t = m.terms(x, V2::zeros(), 0.3).unwrap();
            for k in 0..2 {
                let mut d = V2::zeros();
                d[k] = h;
                let pe = |x: V2| m.potential_energy(&m.geometry.inverse(x).unwrap(), 0.3);
                let g = (pe(x + d) - pe(x - d)) / (2.0 * h);
                assert!((g - t.gravity[k]).abs() < 1e-5, "{g} vs {}", t.gravity[k]);
            }
        }
    }
}
