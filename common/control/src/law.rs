//! The input-output linearising law (paper section 4.1 with the sign fix of METHOD.md 3.8) and
//! the kinematic rates it feeds forward, as plain functions of the tensor elements.
//!
//! Differentiating the outputs along the kinematics gives
//! `xi1' = -alpha v - T331 w`, `xi2' = -((T131^2 + T132^2)/T131^2) w`, so the errors
//! `e = xi - xi_d` obey `e' = J u - xi_d'` with
//! `J = [[-alpha, -T331], [0, -(T131^2 + T132^2)/T131^2]]` (the paper's eq. 8 prints `+ xi_d'`).
//! Choosing `u = J^-1 (xi_d' + v_aux)` gives `e' = v_aux`, and `J^-1` is the paper's eq. 9.

/// `u = J^-1 r` with `r = xi_d' + v_aux` (paper eq. 9): returns `(v, w)`.
///
/// `cos^2 phi = T131^2 / (T131^2 + T132^2)` is computed from the tensor, so the law never needs
/// phi itself. Singular at alpha = 0 and at |phi| = 90 deg (T131 = 0).
pub fn decouple(alpha: f64, t131: f64, t132: f64, t331: f64, r1: f64, r2: f64) -> (f64, f64) {
    let c2 = t131 * t131 / (t131 * t131 + t132 * t132);
    let w = -c2 * r2;
    let v = -r1 / alpha + t331 * c2 / alpha * r2;
    (v, w)
}

/// psi' from the kinematic model: `psi' = v tx2 / (x^2 + y^2) = alpha v T331 / (T331^2 + T332^2)`.
/// Returns 0 at the goal (`T331 = T332 = 0`), where psi is undefined anyway.
pub fn psi_rate(alpha: f64, v: f64, t331: f64, t332: f64) -> f64 {
    let n = t331 * t331 + t332 * t332;
    if n > 0.0 { alpha * v * t331 / n } else { 0.0 }
}

/// d|t2|/dt from the kinematic model: `|t2| = |alpha| r`, `r' = -v ty2 / r`, hence
/// `d|t2|/dt = -alpha v T332 / |t2|`. Used for the feed-forward of the end fade.
pub fn t2_norm_rate(alpha: f64, v: f64, t332: f64, t2_norm: f64) -> f64 {
    if t2_norm > 0.0 {
        -alpha * v * t332 / t2_norm
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decouple_inverts_j() {
        let (alpha, t131, t132, t331) = (-0.09, -0.8, 0.35, 0.12);
        let (r1, r2) = (0.013, -0.021);
        let (v, w) = decouple(alpha, t131, t132, t331, r1, r2);
        let j22 = -(t131 * t131 + t132 * t132) / (t131 * t131);
        assert!((-alpha * v - t331 * w - r1).abs() < 1e-15);
        assert!((j22 * w - r2).abs() < 1e-15);
    }

    #[test]
    fn psi_rate_matches_kinematics() {
        // psi = atan(x/y) along the exact motion, against the model rate in tensor terms.
        let alpha = -1.0 / 11.0;
        for &(x, y, phi, v) in &[
            (3.0, -8.0, 0.4, 0.2),
            (-5.0, -12.0, -0.6, 0.3),
            (1.0, -2.0, 0.1, -0.1),
        ] {
            let f = |s: f64| {
                let p = crate::integrate(crate::Pose::new(x, y, phi), v, 0.05, s);
                (p.x / p.y).atan()
            };
            let h = 1e-5;
            let num = (f(h) - f(-h)) / (2.0 * h);
            let tx = -x * phi.cos() - y * phi.sin();
            let ty = x * phi.sin() - y * phi.cos();
            let model = psi_rate(alpha, v, alpha * tx, alpha * ty);
            assert!((num - model).abs() < 1e-9, "{num} vs {model}");
            let g = |s: f64| {
                let p = crate::integrate(crate::Pose::new(x, y, phi), v, 0.05, s);
                alpha.abs() * p.x.hypot(p.y)
            };
            let num_r = (g(h) - g(-h)) / (2.0 * h);
            let n = alpha.abs() * x.hypot(y);
            assert!((num_r - t2_norm_rate(alpha, v, alpha * ty, n)).abs() < 1e-9);
        }
    }
}
