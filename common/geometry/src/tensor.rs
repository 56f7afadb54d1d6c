//! The trifocal tensor of three views (target, C1, C2) and the point transfers it defines.
//!
//! Index order is Hartley-Zisserman's `T_i^{jk}` over the ordered views (**target**, **C1**,
//! **C2**): `i` belongs to the target view, `j` to C1, `k` to C2. Storage is `T[i][j][k]`, 0-based,
//! so the paper's `T_332` is `T[2][2][1]`, read with [`TrifocalTensor::t332`]. The incidence
//! relation that holds for a point seen in the three views is
//! `[p_C1]x (sum_i p_target^i T_i) [p_C2]x = 0` (the paper's eq. 3 as printed swaps the roles).

use std::fmt;

use glam::{DMat3, DVec3};
use nalgebra::{Matrix4x3, SVD};

/// A planar robot pose in the target frame: position (x lateral, y forward) in metres and heading
/// `phi` in radians, counter-clockwise about +z.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PlanarPose {
    pub x: f64,
    pub y: f64,
    pub phi: f64,
}

impl PlanarPose {
    pub const fn new(x: f64, y: f64, phi: f64) -> Self {
        Self { x, y, phi }
    }

    /// The translation `t = -Rz(phi)^T C` of the camera matrix `P = [Rz(phi)^T | t]`, i.e. the
    /// paper's `t_x = -x cos(phi) - y sin(phi)`, `t_y = x sin(phi) - y cos(phi)`.
    pub fn translation(&self) -> (f64, f64) {
        let (s, c) = self.phi.sin_cos();
        (-self.x * c - self.y * s, self.x * s - self.y * c)
    }

    /// Unit direction of travel in the target frame, `(-sin phi, cos phi)`: the robot drives
    /// along its own +y.
    pub fn heading(&self) -> (f64, f64) {
        (-self.phi.sin(), self.phi.cos())
    }

    /// The pose `d` metres straight ahead, same heading (the initial move from C1 to C2(0)).
    pub fn ahead(&self, d: f64) -> Self {
        let (hx, hy) = self.heading();
        Self::new(self.x + hx * d, self.y + hy * d, self.phi)
    }

    /// The pose whose camera has translation `(tx, ty)` and heading `phi` (inverse of
    /// [`PlanarPose::translation`]): `C = -Rz(phi) t`.
    pub fn from_translation(tx: f64, ty: f64, phi: f64) -> Self {
        let (s, c) = phi.sin_cos();
        Self::new(-(c * tx - s * ty), -(s * tx + c * ty), phi)
    }
}

/// One element of the tensor, named as in the paper (1-based `T_ijk`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Element {
    /// 0-based indices (target, C1, C2).
    pub i: u8,
    pub j: u8,
    pub k: u8,
}

impl Element {
    /// The element named `T_ijk` in the paper (1-based indices). Panics on an index outside 1..=3:
    /// use [`Element::parse`] for user input.
    pub const fn paper(i: u8, j: u8, k: u8) -> Self {
        assert!(i >= 1 && i <= 3 && j >= 1 && j <= 3 && k >= 1 && k <= 3);
        Self {
            i: i - 1,
            j: j - 1,
            k: k - 1,
        }
    }

    /// The normaliser candidates of the method: `T313 = -t_x1` and `T323 = -t_y1`.
    pub const T313: Element = Element::paper(3, 1, 3);
    pub const T323: Element = Element::paper(3, 2, 3);

    /// Offset in the flat, row-major `[f64; 27]` layout.
    pub const fn flat(self) -> usize {
        9 * self.i as usize + 3 * self.j as usize + self.k as usize
    }

    /// Parses a paper name such as `"T313"` (case-insensitive `T`, digits 1-3).
    pub fn parse(name: &str) -> Option<Self> {
        let digits = name.strip_prefix(['T', 't'])?.as_bytes();
        match digits {
            [i @ b'1'..=b'3', j @ b'1'..=b'3', k @ b'1'..=b'3'] => {
                Some(Self::paper(i - b'0', j - b'0', k - b'0'))
            }
            _ => None,
        }
    }
}

impl fmt::Display for Element {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "T{}{}{}", self.i + 1, self.j + 1, self.k + 1)
    }
}

/// Why a tensor could not be normalised.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TensorError {
    #[error("cannot normalise by {element}: its value {value:e} is zero or not finite")]
    BadNormaliser { element: Element, value: f64 },
}

/// A trifocal tensor, up to scale unless it was built metrically or normalised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrifocalTensor {
    t: [[[f64; 3]; 3]; 3],
}

macro_rules! paper_accessors {
    ($($name:ident = $i:literal $j:literal $k:literal),* $(,)?) => {
        /// Paper-named accessors: `t332()` is the paper's `T_332`.
        impl TrifocalTensor {
            $(
                #[inline]
                pub fn $name(&self) -> f64 {
                    self.t[$i - 1][$j - 1][$k - 1]
                }
            )*
        }
    };
}

paper_accessors!(
    t111 = 1 1 1, t112 = 1 1 2, t113 = 1 1 3, t121 = 1 2 1, t122 = 1 2 2, t123 = 1 2 3,
    t131 = 1 3 1, t132 = 1 3 2, t133 = 1 3 3, t211 = 2 1 1, t212 = 2 1 2, t213 = 2 1 3,
    t221 = 2 2 1, t222 = 2 2 2, t223 = 2 2 3, t231 = 2 3 1, t232 = 2 3 2, t233 = 2 3 3,
    t311 = 3 1 1, t312 = 3 1 2, t313 = 3 1 3, t321 = 3 2 1, t322 = 3 2 2, t323 = 3 2 3,
    t331 = 3 3 1, t332 = 3 3 2, t333 = 3 3 3,
);

/// The result of transferring a point into one view from its two other views.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transfer {
    /// Unit bearing in the destination view, defined up to sign (transfer is projective).
    pub bearing: DVec3,
    /// How well the transfer is determined, in [0, 1]: 0 when the constraints meet in exactly
    /// one direction, near 1 when they do not determine it (degenerate geometry).
    pub ambiguity: f64,
}

impl TrifocalTensor {
    pub const ZERO: TrifocalTensor = TrifocalTensor {
        t: [[[0.0; 3]; 3]; 3],
    };

    pub const fn from_array(t: [[[f64; 3]; 3]; 3]) -> Self {
        Self { t }
    }

    pub const fn as_array(&self) -> &[[[f64; 3]; 3]; 3] {
        &self.t
    }

    /// From the row-major flat layout: offset `9 i + 3 j + k`.
    pub fn from_flat(flat: &[f64; 27]) -> Self {
        let mut t = [[[0.0; 3]; 3]; 3];
        for (n, v) in flat.iter().enumerate() {
            t[n / 9][(n / 3) % 3][n % 3] = *v;
        }
        Self { t }
    }

    pub fn to_flat(&self) -> [f64; 27] {
        let mut flat = [0.0; 27];
        for (n, v) in flat.iter_mut().enumerate() {
            *v = self.t[n / 9][(n / 3) % 3][n % 3];
        }
        flat
    }

    /// Element by 0-based indices.
    #[inline]
    pub fn at(&self, i: usize, j: usize, k: usize) -> f64 {
        self.t[i][j][k]
    }

    #[inline]
    pub fn element(&self, e: Element) -> f64 {
        self.t[e.i as usize][e.j as usize][e.k as usize]
    }

    /// The metric tensor of the target camera at height `tz` above the plane of C1 and C2 (both
    /// expressed in the target frame), heading 0. General form
    /// `T_i^{jk} = A[j][i] b[k] - a[j] B[k][i]` with `A = Rz(phi1)^T`, `a = (t_x1, t_y1, tz)`,
    /// `B = Rz(phi2)^T`, `b = (t_x2, t_y2, tz)`. `tz = 0` gives the 12 elements of the paper's
    /// eq. 4; `tz != 0` adds the 8 of eq. 5.
    pub fn from_planar_poses(c1: PlanarPose, c2: PlanarPose, tz: f64) -> Self {
        let (tx1, ty1) = c1.translation();
        let (tx2, ty2) = c2.translation();
        Self::from_parameters(c1.phi, (tx1, ty1), c2.phi, (tx2, ty2), tz)
    }

    /// The same general form from the parameters the method recovers from an estimated tensor:
    /// headings and translations of C1 and C2 (in any common unit) and the virtual height `tz`
    /// (same unit).
    pub fn from_parameters(phi1: f64, t1: (f64, f64), phi2: f64, t2: (f64, f64), tz: f64) -> Self {
        let rz_t = |phi: f64| {
            let (s, c) = phi.sin_cos();
            // Rz(phi)^T, row-major.
            [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]
        };
        let a_m = rz_t(phi1);
        let b_m = rz_t(phi2);
        let a = [t1.0, t1.1, tz];
        let b = [t2.0, t2.1, tz];
        let mut t = [[[0.0; 3]; 3]; 3];
        for (i, ti) in t.iter_mut().enumerate() {
            for (j, tij) in ti.iter_mut().enumerate() {
                for (k, tijk) in tij.iter_mut().enumerate() {
                    *tijk = a_m[j][i] * b[k] - a[j] * b_m[k][i];
                }
            }
        }
        Self { t }
    }

    /// `T_i` as a matrix with rows `j` (C1) and columns `k` (C2).
    pub fn slice(&self, i: usize) -> DMat3 {
        let s = &self.t[i];
        DMat3::from_cols(
            DVec3::new(s[0][0], s[1][0], s[2][0]),
            DVec3::new(s[0][1], s[1][1], s[2][1]),
            DVec3::new(s[0][2], s[1][2], s[2][2]),
        )
    }

    /// `sum_i p_target^i T_i` (rows `j`, columns `k`).
    pub fn contract_target(&self, target: DVec3) -> DMat3 {
        self.slice(0) * target.x + self.slice(1) * target.y + self.slice(2) * target.z
    }

    /// The incidence matrix `[p_C1]x (sum_i p_target^i T_i) [p_C2]x`, zero for a true triplet.
    pub fn incidence(&self, target: DVec3, c1: DVec3, c2: DVec3) -> DMat3 {
        skew(c1) * self.contract_target(target) * skew(c2)
    }

    /// Scale-free incidence residual: the Frobenius norm of [`TrifocalTensor::incidence`] with
    /// unit bearings and the tensor scaled to unit Frobenius norm. This is the quantity the
    /// linear estimators minimise (summed in squares). Returns NaN for zero inputs.
    pub fn incidence_residual(&self, target: DVec3, c1: DVec3, c2: DVec3) -> f64 {
        let m = self.incidence(target.normalize(), c1.normalize(), c2.normalize());
        let sq = m.x_axis.length_squared() + m.y_axis.length_squared() + m.z_axis.length_squared();
        sq.sqrt() / self.frobenius_norm()
    }

    pub fn frobenius_norm(&self) -> f64 {
        self.t
            .iter()
            .flatten()
            .flatten()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt()
    }

    pub fn scaled(&self, s: f64) -> Self {
        let mut t = self.t;
        t.iter_mut().flatten().flatten().for_each(|v| *v *= s);
        Self { t }
    }

    /// The tensor divided by one of its elements (the method's common scale across frames).
    pub fn normalised_by(&self, e: Element) -> Result<Self, TensorError> {
        let value = self.element(e);
        // Relative test: an element 1e-12 of the tensor's norm is numerically zero.
        if !value.is_finite() || value.abs() <= 1e-12 * self.frobenius_norm() || value == 0.0 {
            return Err(TensorError::BadNormaliser { element: e, value });
        }
        Ok(self.scaled(1.0 / value))
    }

    /// Transfers a point seen in C1 and C2 into the target view: every pair of lines (one through
    /// the C1 point, one through the C2 point) maps to a target line `l_i = l'_j l''_k T_i^{jk}`
    /// through the target point. Four pairs from two orthonormal great circles per point give a
    /// 4x3 system whose smallest right singular vector is the transferred bearing. Lines are not
    /// rescaled: their norms carry how well each pair determines the point. Non-finite input
    /// gives a NaN bearing with ambiguity 1.
    pub fn transfer_to_target(&self, c1: DVec3, c2: DVec3) -> Transfer {
        let (l1a, l1b) = lines_through(c1);
        let (l2a, l2b) = lines_through(c2);
        let slices = [self.slice(0), self.slice(1), self.slice(2)];
        let line = |l1: DVec3, l2: DVec3| {
            DVec3::new(
                l1.dot(slices[0] * l2),
                l1.dot(slices[1] * l2),
                l1.dot(slices[2] * l2),
            )
        };
        let rows = [
            line(l1a, l2a),
            line(l1a, l2b),
            line(l1b, l2a),
            line(l1b, l2b),
        ];
        let undetermined = Transfer {
            bearing: DVec3::NAN,
            ambiguity: 1.0,
        };
        if !rows.iter().all(|r| r.is_finite()) {
            return undetermined;
        }
        // SVD of the 4x3 system itself (not of its Gram matrix, which squares the condition
        // number: the paper's source has a 1 m baseline and needs the precision). The iteration
        // cap only guards against the unexpected; it converges in a few sweeps.
        let m = Matrix4x3::from_fn(|r, c| rows[r][c]);
        let Some(svd) = SVD::try_new(m, false, true, 5.0 * f64::EPSILON, 1000) else {
            return undetermined;
        };
        let Some(v_t) = svd.v_t else {
            return undetermined;
        };
        // nalgebra does not sort singular values.
        let s = svd.singular_values;
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| s[a].total_cmp(&s[b]));
        let row = v_t.row(order[0]);
        Transfer {
            bearing: DVec3::new(row[0], row[1], row[2]).normalize(),
            ambiguity: if s[order[1]] > 0.0 {
                s[order[0]] / s[order[1]]
            } else {
                1.0
            },
        }
    }

    /// Transfers a point seen in the target view and C1 into C2 (point-line-point transfer):
    /// for a line `l'` through the C1 point, `x^k = p^i l'_j T_i^{jk}`. Two orthonormal lines give
    /// two estimates; the one along the epipolar line of the point vanishes, so they are combined
    /// by the dominant direction of their span (weighted by their norms).
    pub fn transfer_to_c2(&self, target: DVec3, c1: DVec3) -> Transfer {
        let m = self.contract_target(target).transpose();
        let (la, lb) = lines_through(c1);
        let xa = m * la;
        let xb = m * lb;
        // Dominant eigenvector of [xa xb][xa xb]^T through the 2x2 Gram matrix.
        let (g11, g12, g22) = (xa.dot(xa), xa.dot(xb), xb.dot(xb));
        let half_tr = 0.5 * (g11 + g22);
        let disc = (0.25 * (g11 - g22) * (g11 - g22) + g12 * g12).sqrt();
        let (big, small) = (half_tr + disc, half_tr - disc);
        // Eigenvector of the larger eigenvalue of [[g11, g12], [g12, g22]].
        let (a, b) = if g11 >= g22 {
            (big - g22, g12)
        } else {
            (g12, big - g11)
        };
        let x = xa * a + xb * b;
        let len = x.length();
        if !(len > 0.0) || !big.is_finite() {
            return Transfer {
                bearing: DVec3::NAN,
                ambiguity: 1.0,
            };
        }
        Transfer {
            bearing: x / len,
            ambiguity: (small.max(0.0) / big).sqrt(),
        }
    }
}

/// `[a]x`, the matrix of the cross product `a x .`.
pub fn skew(a: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, a.z, -a.y),
        DVec3::new(-a.z, 0.0, a.x),
        DVec3::new(a.y, -a.x, 0.0),
    )
}

/// Angle between two bearings taken as lines through the centre, in [0, pi/2]: transferred
/// bearings are defined up to sign. Precise near 0 (atan2 of cross and dot, not acos).
pub fn line_angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b).abs())
}

/// Two orthonormal great circles through the bearing `p`, as their unit normals (homogeneous
/// lines through `p`). Unlike the paper's horizontal/vertical image lines these never degenerate,
/// whatever the direction of `p`.
pub fn lines_through(p: DVec3) -> (DVec3, DVec3) {
    let p = p.normalize();
    let a = p.any_orthonormal_vector();
    (a, p.cross(a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accessors_follow_paper_names() {
        let mut flat = [0.0; 27];
        for (n, v) in flat.iter_mut().enumerate() {
            *v = n as f64;
        }
        let t = TrifocalTensor::from_flat(&flat);
        assert_eq!(t.t332(), t.at(2, 2, 1));
        assert_eq!(t.t111(), 0.0);
        assert_eq!(t.t333(), 26.0);
        assert_eq!(t.element(Element::T313), t.t313());
        assert_eq!(Element::parse("T323"), Some(Element::T323));
        assert_eq!(Element::parse("T340"), None);
        assert_eq!(Element::T313.to_string(), "T313");
        assert_eq!(t.to_flat(), flat);
    }

    #[test]
    fn pose_translation_round_trips() {
        let p = PlanarPose::new(4.0, -9.0, 0.7);
        let (tx, ty) = p.translation();
        let q = PlanarPose::from_translation(tx, ty, p.phi);
        assert!((q.x - p.x).abs() < 1e-12 && (q.y - p.y).abs() < 1e-12);
    }

    #[test]
    fn normalising_by_zero_is_an_error() {
        let t = TrifocalTensor::from_planar_poses(
            PlanarPose::new(0.0, -11.0, 0.0),
            PlanarPose::new(0.0, -10.0, 0.0),
            0.0,
        );
        // L1: t_x1 = 0, so T313 = 0 and only T323 can normalise.
        assert!(t.normalised_by(Element::T313).is_err());
        let n = t.normalised_by(Element::T323).unwrap();
        assert_eq!(n.t323(), 1.0);
    }
}
