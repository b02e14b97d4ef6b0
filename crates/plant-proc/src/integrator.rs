//! The classical fourth-order Runge-Kutta step of x'' = a(x, x', t).

use crate::V2;

/// One RK4 step of length `h` from (x, v) at `t`; None when the acceleration is undefined (out of the
/// workspace) or the result is not finite.
pub fn rk4(
    x: V2,
    v: V2,
    t: f64,
    h: f64,
    accel: impl Fn(V2, V2, f64) -> Option<V2>,
) -> Option<(V2, V2)> {
    let a1 = accel(x, v, t)?;
    let (x2, v2) = (x + 0.5 * h * v, v + 0.5 * h * a1);
    let a2 = accel(x2, v2, t + 0.5 * h)?;
    let (x3, v3) = (x + 0.5 * h * v2, v + 0.5 * h * a2);
    let a3 = accel(x3, v3, t + 0.5 * h)?;
    let (x4, v4) = (x + h * v3, v + h * a3);
    let a4 = accel(x4, v4, t + h)?;
    let xn = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4);
    let vn = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
    (xn.iter().chain(vn.iter()).all(|c| c.is_finite())).then_some((xn, vn))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_harmonic_oscillator_keeps_its_energy_to_fourth_order() {
        // x'' = -x from (1, 0): after 2 pi, back to the start.
        let (mut x, mut v, h) = (V2::new(1.0, 0.0), V2::zeros(), 1e-3);
        let n = (2.0 * std::f64::consts::PI / h).round() as usize;
        for k in 0..n {
            (x, v) = rk4(x, v, k as f64 * h, h, |x, _, _| Some(-x)).unwrap();
        }
        assert!((x.x - 1.0).abs() < 1e-6 && v.x.abs() < 1e-3);
        assert!(rk4(x, v, 0.0, h, |_, _, _| None).is_none());
    }
}
