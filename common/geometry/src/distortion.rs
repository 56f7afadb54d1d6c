//! Lens distortion on the normalised image plane, in the conventions of OpenCV and Kalibr.
//!
//! A camera model first maps a bearing to its *normalised* point `m` (the perspective model's
//! `(x/z, y/z)` in the camera frame, the unified model's `(x, y)/(z + ζ)`); the distortion
//! moves it to `d = D(m)`; the intrinsic matrix makes the pixel. Projection applies `D`; lifting
//! undoes it by Newton's method with the analytic Jacobian, checked for convergence, so a pixel
//! outside the region where `D` is invertible has no bearing rather than a wrong one.
//!
//! * [`Distortion::Radtan`]: radial-tangential (Brown-Conrady), OpenCV's `k1, k2, p1, p2, k3`,
//!   Kalibr's `radtan`, and the `D = (k1, k2, p1, p2)` of OpenCV contrib's `omnidir` (Mei)
//!   model, where it acts on the unified model's normalised point:
//!   `d = m (1 + k1 r² + k2 r⁴ + k3 r⁶) + (2 p1 x y + p2 (r² + 2x²), p1 (r² + 2y²) + 2 p2 x y)`.
//! * [`Distortion::Equidistant`]: OpenCV's `fisheye` and Kalibr's `equidistant`, for the
//!   perspective model: with `θ = atan r`, `θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)` and
//!   `d = m θd / r`.

use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Distortion of the normalised image plane (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Distortion {
    /// An ideal lens: `d = m`.
    #[default]
    None,
    /// Radial-tangential.
    Radtan {
        k1: f64,
        k2: f64,
        p1: f64,
        p2: f64,
        #[serde(default)]
        k3: f64,
    },
    /// Equidistant (fisheye), perspective model only.
    Equidistant { k1: f64, k2: f64, k3: f64, k4: f64 },
}

/// The largest normalised radius [`Distortion::valid_radius`] looks at.
const MAX_RADIUS: f64 = 1e3;

/// Newton iterations of [`Distortion::undistort`], at most.
const MAX_ITERATIONS: usize = 30;
/// Convergence of [`Distortion::undistort`]: the residual `|D(m) - d|`, relative to `1 + |d|`.
const TOLERANCE: f64 = 1e-14;

impl Distortion {
    pub fn is_none(&self) -> bool {
        matches!(self, Distortion::None)
    }

    /// The coefficients, for validation: `(name, value)`.
    pub fn coefficients(&self) -> Vec<(&'static str, f64)> {
        match *self {
            Distortion::None => Vec::new(),
            Distortion::Radtan { k1, k2, p1, p2, k3 } => {
                vec![("k1", k1), ("k2", k2), ("p1", p1), ("p2", p2), ("k3", k3)]
            }
            Distortion::Equidistant { k1, k2, k3, k4 } => {
                vec![("k1", k1), ("k2", k2), ("k3", k3), ("k4", k4)]
            }
        }
    }

    /// The normalised radius up to which the distortion's radial part keeps growing from the
    /// centre: `r (1 + k1 r² + k2 r⁴ + k3 r⁶)` for radtan, `θd(θ)` for equidistant (and
    /// `θ < 90 deg`). Beyond it the map folds back over points nearer the centre (or mirrors
    /// them through it): those rays are not imaged where the formula puts them, and no pixel
    /// lifts there. Infinite for an ideal lens; at most `MAX_RADIUS`.
    pub fn valid_radius(&self) -> f64 {
        let radial = |r: f64| -> f64 {
            match *self {
                Distortion::None => r,
                Distortion::Radtan { k1, k2, k3, .. } => {
                    let r2 = r * r;
                    r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))
                }
                Distortion::Equidistant { k1, k2, k3, k4 } => {
                    let t = r.atan();
                    let t2 = t * t;
                    t * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
                }
            }
        };
        if self.is_none() {
            return f64::INFINITY;
        }
        // Geometric steps of 0.1 %: fine near the centre, and 10^4 evaluations, once.
        let mut r = 1e-6;
        let mut previous = radial(r);
        while r < MAX_RADIUS {
            let next = r * 1.001;
            let value = radial(next);
            if !(value > previous) {
                return r;
            }
            (r, previous) = (next, value);
        }
        MAX_RADIUS
    }

    /// The distorted point `D(m)`.
    #[inline]
    pub fn distort(&self, m: DVec2) -> DVec2 {
        self.distort_with_jacobian(m).0
    }

    /// `D(m)` and its Jacobian `[[dx/dmx, dx/dmy], [dy/dmx, dy/dmy]]` (rows: the distorted
    /// coordinates).
    fn distort_with_jacobian(&self, m: DVec2) -> (DVec2, [[f64; 2]; 2]) {
        let (x, y) = (m.x, m.y);
        match *self {
            Distortion::None => (m, [[1.0, 0.0], [0.0, 1.0]]),
            Distortion::Radtan { k1, k2, p1, p2, k3 } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                // d radial / d r2
                let radial_r2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
                let d = DVec2::new(
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                );
                let j = [
                    [
                        radial + 2.0 * x * x * radial_r2 + 2.0 * p1 * y + 6.0 * p2 * x,
                        2.0 * x * y * radial_r2 + 2.0 * p1 * x + 2.0 * p2 * y,
                    ],
                    [
                        2.0 * x * y * radial_r2 + 2.0 * p1 * x + 2.0 * p2 * y,
                        radial + 2.0 * y * y * radial_r2 + 6.0 * p1 * y + 2.0 * p2 * x,
                    ],
                ];
                (d, j)
            }
            Distortion::Equidistant { k1, k2, k3, k4 } => {
                let r = m.length();
                if r < 1e-12 {
                    // theta_d / r -> 1 at the centre: the identity to first order.
                    return (m, [[1.0, 0.0], [0.0, 1.0]]);
                }
                let theta = r.atan();
                let t2 = theta * theta;
                let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
                let theta_d = theta * poly;
                // d theta_d / d theta, d theta / d r
                let dtd = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
                let dtheta = 1.0 / (1.0 + r * r);
                let s = theta_d / r;
                // d s / d r
                let ds = (dtd * dtheta * r - theta_d) / (r * r);
                let (ux, uy) = (x / r, y / r);
                let j = [
                    [s + x * ds * ux, x * ds * uy],
                    [y * ds * ux, s + y * ds * uy],
                ];
                (m * s, j)
            }
        }
    }

    /// The normalised point `m` with `D(m) = d` within `max_radius` (the
    /// [`Distortion::valid_radius`]), by Newton's method from `m = d`; `None` when it does not
    /// converge there (the pixel is beyond where the distortion is invertible, or the input is
    /// not finite): no ray rather than another ray's.
    pub fn undistort(&self, d: DVec2, max_radius: f64) -> Option<DVec2> {
        if self.is_none() {
            return d.is_finite().then_some(d);
        }
        if !d.is_finite() {
            return None;
        }
        let tolerance = TOLERANCE * (1.0 + d.length());
        let mut m = d;
        for _ in 0..MAX_ITERATIONS {
            let (f, j) = self.distort_with_jacobian(m);
            let e = f - d;
            if !e.is_finite() {
                return None;
            }
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if e.length() <= tolerance {
                // A root beyond the fold (where the map turns back) images another ray.
                return (det > 0.0 && m.length() < max_radius).then_some(m);
            }
            if !(det.abs() > 1e-300) {
                return None;
            }
            let step = DVec2::new(
                (j[1][1] * e.x - j[0][1] * e.y) / det,
                (-j[1][0] * e.x + j[0][0] * e.y) / det,
            );
            m -= step;
        }
        let (f, j) = self.distort_with_jacobian(m);
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        ((f - d).length() <= tolerance * 1e3 && det > 0.0 && m.length() < max_radius).then_some(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cases() -> [Distortion; 3] {
        [
            Distortion::Radtan {
                k1: -0.28,
                k2: 0.07,
                p1: 1.2e-3,
                p2: -8e-4,
                k3: 0.0,
            },
            Distortion::Radtan {
                k1: 0.12,
                k2: -0.03,
                p1: -5e-4,
                p2: 3e-4,
                k3: 0.004,
            },
            Distortion::Equidistant {
                k1: 0.05,
                k2: -0.01,
                k3: 0.002,
                k4: -2e-4,
            },
        ]
    }

    /// The Jacobian is that of `distort` (central differences).
    #[test]
    fn the_jacobian_is_the_derivative() {
        for d in cases() {
            for m in [
                DVec2::new(0.3, -0.2),
                DVec2::new(-0.7, 0.45),
                DVec2::new(0.01, 0.02),
            ] {
                let (_, j) = d.distort_with_jacobian(m);
                let h = 1e-6;
                for (c, e) in [DVec2::X, DVec2::Y].into_iter().enumerate() {
                    let num = (d.distort(m + e * h) - d.distort(m - e * h)) / (2.0 * h);
                    assert!((num.x - j[0][c]).abs() < 1e-7, "{d:?} {m} {num} {j:?}");
                    assert!((num.y - j[1][c]).abs() < 1e-7, "{d:?} {m} {num} {j:?}");
                }
            }
        }
    }

    /// Undistorting a distorted point gives the point back, over a disc of radius 1
    /// (a perspective field of view of 90 deg).
    #[test]
    fn undistort_inverts_distort() {
        for d in cases() {
            for k in 0..400 {
                let a = f64::from(k) * 0.61;
                let r = f64::from(k % 20) / 20.0;
                let m = DVec2::new(r * a.cos(), r * a.sin());
                let back = d.undistort(d.distort(m), d.valid_radius()).unwrap();
                assert!((back - m).length() < 1e-12, "{d:?} {m} {back}");
            }
        }
    }

    /// Beyond the fold of a strong barrel distortion no point maps there: no answer, not a
    /// wrong one.
    #[test]
    fn a_point_beyond_the_fold_has_no_undistortion() {
        let d = Distortion::Radtan {
            k1: -0.5,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        // x (1 - 0.5 x^2) peaks at x = sqrt(2/3), value 0.544.
        let limit = d.valid_radius();
        assert!((limit - (2.0f64 / 3.0).sqrt()).abs() < 2e-3, "{limit}");
        assert!(d.undistort(DVec2::new(0.6, 0.0), limit).is_none());
        let m = d.undistort(DVec2::new(0.5, 0.0), limit).unwrap();
        assert!(m.x > 0.5 && m.x < limit, "{m}");
        // The mirrored roots (x < 0 for d > 0: the radial factor is negative there) and the
        // roots beyond the fold are not the ray.
        for x in [0.56, 0.9, -0.3] {
            if let Some(m) = d.undistort(DVec2::new(x, 0.0), limit) {
                assert!(m.x * x > 0.0 && m.length() < limit, "{x} -> {m}");
            }
        }
        assert!(d.undistort(DVec2::new(f64::NAN, 0.0), limit).is_none());
        assert_eq!(
            Distortion::None.undistort(DVec2::new(0.6, 0.1), f64::INFINITY),
            Some(DVec2::new(0.6, 0.1))
        );
        // A radial curve that rises, dips and rises again: only its first rise is valid.
        let wavy = Distortion::Radtan {
            k1: -0.6,
            k2: 0.1,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        assert!(wavy.valid_radius() < 1.0, "{}", wavy.valid_radius());
        assert!(
            wavy.undistort(DVec2::new(1.0, 0.0), wavy.valid_radius())
                .is_none()
        );
    }
}
