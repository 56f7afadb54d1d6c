//! The headings phi1 and phi2 of C1 and C2 from a planar trifocal tensor (docs/METHOD.md, 3.3).
//!
//! The paper's eq. 6 recovers them with arcsin and arccos, which lose the quadrant of phi1 and
//! the sign of phi2, and is 0/0 when t1 is perpendicular to t2. Instead, once the translations
//! `t1 = (tx1, ty1) = -(T313, T323)` and `t2 = (tx2, ty2) = (T331, T332)` are read from the
//! tensor, the 8 other elements of eq. 4 are *linear* in `(c1, s1, c2, s2)` (cosines and sines
//! of phi1, phi2); derived from the general form `T_i^{jk} = A[j][i] b[k] - a[j] B[k][i]`
//! with `A = Rz(phi1)^T`, `B = Rz(phi2)^T`:
//!
//! ```text
//! T111 = tx2 c1           - tx1 c2          |  T211 =            tx2 s1          - tx1 s2
//! T112 = ty2 c1                    + tx1 s2 |  T212 =            ty2 s1 - tx1 c2
//! T121 =         - tx2 s1 - ty1 c2          |  T221 = tx2 c1                     - ty1 s2
//! T122 =         - ty2 s1          + ty1 s2 |  T222 = ty2 c1            - ty1 c2
//! ```
//!
//! Both sides scale with the tensor, so the 8x4 least-squares solution is the same whatever the
//! tensor's scale or sign (normalised or not), and `atan2` gives full-circle angles.

use nalgebra::{SMatrix, SVector};

use crate::tensor::TrifocalTensor;

/// Headings of C1 and C2 in radians, in (-pi, pi].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarAngles {
    pub phi1: f64,
    pub phi2: f64,
}

/// The least-squares angles and how well the tensor agreed with a planar geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleFit {
    pub angles: PlanarAngles,
    /// `|G x - h| / |h|` of the 8x4 system: 0 for an exact planar tensor, of the order of the
    /// tensor's relative error for an estimated one.
    pub relative_residual: f64,
    /// `|(c1, s1)|` of the unconstrained solution: exactly 1 for an exact tensor. Its distance
    /// from 1 is a second, independent measure of the tensor's consistency.
    pub norm1: f64,
    /// `|(c2, s2)|`, as `norm1`.
    pub norm2: f64,
}

impl AngleFit {
    /// `max(|norm1 - 1|, |norm2 - 1|)`.
    pub fn unit_deviation(&self) -> f64 {
        (self.norm1 - 1.0).abs().max((self.norm2 - 1.0).abs())
    }
}

/// Why the angles could not be recovered.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum AnglesError {
    #[error("cannot recover the headings: the tensor has non-finite planar elements")]
    NonFinite,
    #[error(
        "cannot recover the headings: the system is rank-deficient because a translation is \
         (numerically) zero: |t1| = {t1_norm:e}, |t2| = {t2_norm:e} relative to the largest \
         planar element (C1 or C2 at the target pose?)"
    )]
    Degenerate { t1_norm: f64, t2_norm: f64 },
}

/// Smallest accepted ratio of the smallest to the largest singular value of the 8x4 system
/// (about `|t2| / |t1|` or its inverse, see below): below it a translation counts as zero.
const RANK_TOLERANCE: f64 = 1e-9;

/// phi1, phi2 by least squares over the 8 rotation-carrying planar elements (see the module
/// docs). Works in the tensor's own scale: normalised or not, any sign.
pub fn planar_angles(t: &TrifocalTensor) -> Result<PlanarAngles, AnglesError> {
    planar_angles_fit(t).map(|fit| fit.angles)
}

/// [`planar_angles`] with its quality figures.
pub fn planar_angles_fit(t: &TrifocalTensor) -> Result<AngleFit, AnglesError> {
    let (tx1, ty1) = (-t.t313(), -t.t323());
    let (tx2, ty2) = (t.t331(), t.t332());
    // Right-hand side, in the order of the rows of G below.
    let h = SVector::<f64, 8>::from([
        t.t111(),
        t.t112(),
        t.t121(),
        t.t122(),
        t.t211(),
        t.t212(),
        t.t221(),
        t.t222(),
    ]);
    if !(h.iter().all(|v| v.is_finite()) && [tx1, ty1, tx2, ty2].iter().all(|v| v.is_finite())) {
        return Err(AnglesError::NonFinite);
    }
    // Work on the tensor scaled by its largest planar element: the solution does not change,
    // the tolerances below become relative, and nothing overflows or underflows.
    let scale = [tx1, ty1, tx2, ty2]
        .iter()
        .chain(h.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 {
        return Err(AnglesError::Degenerate {
            t1_norm: 0.0,
            t2_norm: 0.0,
        });
    }
    let (tx1, ty1, tx2, ty2) = (tx1 / scale, ty1 / scale, tx2 / scale, ty2 / scale);
    let h = h / scale;
    let (t1_sq, t2_sq) = (tx1 * tx1 + ty1 * ty1, tx2 * tx2 + ty2 * ty2);
    let degenerate = AnglesError::Degenerate {
        t1_norm: t1_sq.sqrt(),
        t2_norm: t2_sq.sqrt(),
    };
    // G^T G has the eigenvalues (|t1|^2 + |t2|^2) +- sqrt((|t1|^2 - |t2|^2)^2 + |t1|^2 |t2|^2),
    // each twice; their product is 3 |t1|^2 |t2|^2, which gives the small one without
    // cancellation. Their ratio is the system's squared condition number.
    let big = (t1_sq + t2_sq) + ((t1_sq - t2_sq).powi(2) + t1_sq * t2_sq).sqrt();
    let small = 3.0 * t1_sq * t2_sq / big;
    if !(big > 0.0 && (small / big).sqrt() > RANK_TOLERANCE) {
        return Err(degenerate);
    }
    // Columns: c1, s1, c2, s2.
    #[rustfmt::skip]
    let g = SMatrix::<f64, 8, 4>::from_row_slice(&[
        tx2,  0.0, -tx1,  0.0, // T111
        ty2,  0.0,  0.0,  tx1, // T112
        0.0, -tx2, -ty1,  0.0, // T121
        0.0, -ty2,  0.0,  ty1, // T122
        0.0,  tx2,  0.0, -tx1, // T211
        0.0,  ty2, -tx1,  0.0, // T212
        tx2,  0.0,  0.0, -ty1, // T221
        ty2,  0.0, -ty1,  0.0, // T222
    ]);
    // Householder QR: a fixed number of steps (no iteration to converge), and stable for this
    // well-conditioned system. (nalgebra's SVD::try_new with eps = f64::EPSILON returned wrong
    // singular values here, for G's repeated singular values.)
    let qr = g.qr();
    let x = qr
        .r()
        .solve_upper_triangular(&(qr.q().transpose() * h))
        .ok_or(degenerate)?;
    let (c1, s1, c2, s2) = (x[0], x[1], x[2], x[3]);
    let norm1 = c1.hypot(s1);
    let norm2 = c2.hypot(s2);
    let h_norm = h.norm();
    if !(norm1 > 0.0 && norm2 > 0.0 && h_norm > 0.0) {
        // Only reachable when all 8 rotation elements vanish, which no rotation allows.
        return Err(degenerate);
    }
    Ok(AngleFit {
        angles: PlanarAngles {
            phi1: s1.atan2(c1),
            phi2: s2.atan2(c2),
        },
        relative_residual: (g * x - h).norm() / h_norm,
        norm1,
        norm2,
    })
}

/// Rounding allowance on eq. 6's ratios before they count as outside [-1, 1]: an exact tensor
/// with phi2 = 0 gives cos phi2 = 1 + 1 ulp.
const EQ6_RATIO_SLACK: f64 = 1e-12;

/// The paper's eq. 6, literally, for comparison only:
/// `phi1 = arcsin((T323 T212 - T313 T121) / D)`, `phi2 = arccos((T332 T121 + T331 T212) / D)`
/// with `D = T323 T332 + T313 T331 = -(t1 . t2)`. arcsin confines phi1 to [-90, 90] deg and
/// arccos returns |phi2|, so it is wrong for |phi1| > 90 deg or phi2 < 0.
///
/// `None` when D is (numerically) zero (t1 perpendicular to t2, or a zero translation), when an
/// input is not finite, or when a ratio falls outside [-1, 1] by more than rounding.
pub fn paper_eq6_angles(t: &TrifocalTensor) -> Option<PlanarAngles> {
    let den = t.t323() * t.t332() + t.t313() * t.t331();
    let num1 = t.t323() * t.t212() - t.t313() * t.t121();
    let num2 = t.t332() * t.t121() + t.t331() * t.t212();
    let t1_sq = t.t313().powi(2) + t.t323().powi(2);
    let t2_sq = t.t331().powi(2) + t.t332().powi(2);
    // D = -|t1| |t2| cos(angle between them): 0/0 when that cosine is at rounding level.
    if !(den.is_finite() && num1.is_finite() && num2.is_finite())
        || den.abs() <= 1e-12 * (t1_sq * t2_sq).sqrt()
    {
        return None;
    }
    let ratio = |num: f64| {
        let r = num / den;
        (r.abs() <= 1.0 + EQ6_RATIO_SLACK).then(|| r.clamp(-1.0, 1.0))
    };
    Some(PlanarAngles {
        phi1: ratio(num1)?.asin(),
        phi2: ratio(num2)?.acos(),
    })
}

/// `a - b` wrapped into (-pi, pi]: the signed difference of two headings.
pub fn angle_difference(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}
