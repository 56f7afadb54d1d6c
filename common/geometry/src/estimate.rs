//! Linear estimation of the trifocal tensor from bearing triplets.
//!
//! Each triplet gives the nine incidence equations `[p_C1]x (sum_i p_target^i T_i) [p_C2]x = 0`,
//! of rank 4, linear in the tensor's elements. Only a chosen set of elements is unknown (the 12
//! planar ones for T(0), the 20 of the virtual tensor for Tbar(t), or all 27); the estimate is
//! the unit null vector of the stacked system restricted to those columns.
//!
//! The fast path never builds the 9N-row system: for one triplet with unit bearings
//! `A^T A = (p p^T) kron (I - p' p'^T) kron (I - p'' p''^T)` (p target, p' C1, p'' C2), so the
//! normal matrix is a sum of products of three small symmetric matrices, computed for the unknown
//! set only, and the estimate is its eigenvector of the smallest eigenvalue. The sum of the
//! squared residuals is `x^T M x`, so the quality figures come for free.

use glam::DVec3;
use nalgebra::{DMatrix, SMatrix, SVector, SymmetricEigen};

use crate::tensor::{Element, TrifocalTensor};

/// Capacity of the estimator: a feature frame carries at most this many points.
pub const MAX_TRIPLETS: usize = 256;

/// One point seen in the three views of the tensor, as bearings (any non-zero length).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct BearingTriplet {
    /// Bearing in the target view (tensor index i).
    pub target: DVec3,
    /// Bearing in C1, the initial view (index j).
    pub c1: DVec3,
    /// Bearing in C2, the current view (index k).
    pub c2: DVec3,
}

impl BearingTriplet {
    pub const fn new(target: DVec3, c1: DVec3, c2: DVec3) -> Self {
        Self { target, c1, c2 }
    }
}

/// Which tensor elements are estimated; the others are held at zero.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum UnknownSet {
    /// The 12 elements of three coplanar cameras (eq. 4): T(0).
    Planar12,
    /// The 20 elements of the virtual-target tensor (eq. 4 + 5): Tbar(t).
    Virtual20,
    /// All 27 elements: a general trifocal tensor.
    All27,
}

const PLANAR12: [usize; 12] = flat_indices([
    (1, 1, 1),
    (1, 1, 2),
    (1, 2, 1),
    (1, 2, 2),
    (2, 1, 1),
    (2, 1, 2),
    (2, 2, 1),
    (2, 2, 2),
    (3, 1, 3),
    (3, 2, 3),
    (3, 3, 1),
    (3, 3, 2),
]);

/// All but T133, T233, T311, T312, T321, T322, T333 (zero for a vertically shifted target).
const VIRTUAL20: [usize; 20] = flat_indices([
    (1, 1, 1),
    (1, 1, 2),
    (1, 1, 3),
    (1, 2, 1),
    (1, 2, 2),
    (1, 2, 3),
    (1, 3, 1),
    (1, 3, 2),
    (2, 1, 1),
    (2, 1, 2),
    (2, 1, 3),
    (2, 2, 1),
    (2, 2, 2),
    (2, 2, 3),
    (2, 3, 1),
    (2, 3, 2),
    (3, 1, 3),
    (3, 2, 3),
    (3, 3, 1),
    (3, 3, 2),
]);

const ALL27: [usize; 27] = {
    let mut a = [0; 27];
    let mut n = 0;
    while n < 27 {
        a[n] = n;
        n += 1;
    }
    a
};

const fn flat_indices<const N: usize>(paper: [(u8, u8, u8); N]) -> [usize; N] {
    let mut out = [0; N];
    let mut n = 0;
    while n < N {
        let (i, j, k) = paper[n];
        out[n] = Element::paper(i, j, k).flat();
        n += 1;
    }
    out
}

impl UnknownSet {
    /// Number of unknowns.
    pub const fn unknowns(self) -> usize {
        self.flat_indices().len()
    }

    /// Flat offsets (`9 i + 3 j + k`) of the unknowns, in increasing order.
    pub const fn flat_indices(self) -> &'static [usize] {
        match self {
            UnknownSet::Planar12 => &PLANAR12,
            UnknownSet::Virtual20 => &VIRTUAL20,
            UnknownSet::All27 => &ALL27,
        }
    }

    /// Fewest triplets that determine the tensor: each adds rank 4, and a tensor up to scale
    /// needs rank `len - 1`, hence 3 / 5 / 7.
    pub const fn minimal_triplets(self) -> usize {
        self.unknowns().div_ceil(4)
    }

    pub fn contains(self, e: Element) -> bool {
        self.flat_indices().contains(&e.flat())
    }
}

/// Quality figures of an estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TensorEstimate {
    /// The estimate, unit Frobenius norm, sign fixed so its largest element is positive.
    pub tensor: TrifocalTensor,
    /// Smallest over second-smallest singular value of the stacked system: near 0 for a
    /// well-determined tensor, near 1 when the data leave two directions almost equally good.
    pub singular_ratio: f64,
    /// RMS over the triplets of [`TrifocalTensor::incidence_residual`].
    pub rms_residual: f64,
    /// Triplets used.
    pub count: usize,
}

/// The view a bad bearing came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    Target,
    C1,
    C2,
}

impl std::fmt::Display for View {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            View::Target => "target",
            View::C1 => "C1",
            View::C2 => "C2",
        })
    }
}

/// Why no tensor was estimated.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum EstimationError {
    #[error("{got} triplets are too few for {unknowns} unknowns: at least {need} are needed")]
    TooFewTriplets {
        got: usize,
        need: usize,
        unknowns: usize,
    },
    #[error("{got} triplets exceed the estimator's capacity of {capacity}")]
    TooManyTriplets { got: usize, capacity: usize },
    #[error("triplet {index}: the {view} bearing is zero-length or not finite")]
    InvalidBearing { index: usize, view: View },
    #[error(
        "no consensus: the best tensor explains only {inliers} triplets, {need} are needed \
         (too many wrong matches, or a threshold too tight for the noise)"
    )]
    NoConsensus { inliers: usize, need: usize },
    #[error(
        "degenerate configuration: the triplets do not determine the tensor ({})",
        degenerate_detail(*got, *distinct, *need)
    )]
    Degenerate {
        got: usize,
        distinct: usize,
        need: usize,
    },
}

/// Why triplets are degenerate: too few distinct ones, or enough that are numerically too
/// alike (bearings nearly parallel, or on one line or plane) for the system to have a
/// one-dimensional null space.
fn degenerate_detail(got: usize, distinct: usize, need: usize) -> String {
    if distinct < need {
        format!(
            "only {distinct} distinct of {got}; {need} are needed, and not all on one line or \
             plane"
        )
    } else {
        format!(
            "{got} triplets, {distinct} of them distinct, {need} needed: distinct but numerically \
             degenerate, their bearings too nearly parallel or on one line or plane for the \
             linear system to have a one-dimensional null space"
        )
    }
}

/// A reusable estimator: fixed-capacity workspaces, so estimating allocates nothing.
///
/// Create it once and call [`TensorEstimator::estimate`] every frame.
pub struct TensorEstimator {
    work: Box<Workspace>,
}

/// Per-triplet unique entries of the three symmetric 3x3 factors, structure of arrays so the
/// normal-matrix sums run over contiguous memory.
struct Workspace {
    p: [[f64; MAX_TRIPLETS]; 6],
    q1: [[f64; MAX_TRIPLETS]; 6],
    q2: [[f64; MAX_TRIPLETS]; 6],
    n: usize,
}

/// Position of entry (a, b) of a symmetric 3x3 matrix among its 6 unique entries.
const fn sym(a: usize, b: usize) -> usize {
    const MAP: [[usize; 3]; 3] = [[0, 1, 2], [1, 3, 4], [2, 4, 5]];
    MAP[a][b]
}

impl Default for TensorEstimator {
    fn default() -> Self {
        Self::new()
    }
}

impl TensorEstimator {
    pub fn new() -> Self {
        Self {
            work: Box::new(Workspace {
                p: [[0.0; MAX_TRIPLETS]; 6],
                q1: [[0.0; MAX_TRIPLETS]; 6],
                q2: [[0.0; MAX_TRIPLETS]; 6],
                n: 0,
            }),
        }
    }

    /// Estimates the tensor from all triplets.
    pub fn estimate(
        &mut self,
        triplets: &[BearingTriplet],
        set: UnknownSet,
    ) -> Result<TensorEstimate, EstimationError> {
        self.estimate_selected(triplets, 0..triplets.len(), set)
    }

    /// Estimates the tensor from the triplets at the given indices (a RANSAC sample or an inlier
    /// set). Indices are not checked for repeats: a repeated index only weighs that triplet more.
    pub fn estimate_selected(
        &mut self,
        triplets: &[BearingTriplet],
        indices: impl IntoIterator<Item = usize>,
        set: UnknownSet,
    ) -> Result<TensorEstimate, EstimationError> {
        let w = &mut *self.work;
        w.n = 0;
        let mut indices = indices.into_iter();
        while let Some(index) = indices.next() {
            let t = &triplets[index];
            let (p, p1, p2) =
                unit_triplet(t).map_err(|view| EstimationError::InvalidBearing { index, view })?;
            if w.n == MAX_TRIPLETS {
                return Err(EstimationError::TooManyTriplets {
                    got: MAX_TRIPLETS + 1 + indices.count(),
                    capacity: MAX_TRIPLETS,
                });
            }
            w.push(p, p1, p2);
        }
        let need = set.minimal_triplets();
        if w.n < need {
            return Err(EstimationError::TooFewTriplets {
                got: w.n,
                need,
                unknowns: set.unknowns(),
            });
        }
        let solution = match set {
            UnknownSet::Planar12 => w.solve::<12>(&PLANAR12),
            UnknownSet::Virtual20 => w.solve::<20>(&VIRTUAL20),
            UnknownSet::All27 => w.solve::<27>(&ALL27),
        };
        let n = w.n;
        match solution {
            Some(s) => Ok(TensorEstimate {
                tensor: s.tensor,
                singular_ratio: s.singular_ratio,
                rms_residual: (s.residual_sq / n as f64).sqrt(),
                count: n,
            }),
            None => Err(EstimationError::Degenerate {
                got: n,
                distinct: w.distinct(),
                need,
            }),
        }
    }
}

struct Solution {
    tensor: TrifocalTensor,
    singular_ratio: f64,
    residual_sq: f64,
}

/// Relative size of the second-smallest eigenvalue of the normal matrix below which the null
/// space is not one-dimensional: singular values of the stacked system below ~1e-7 of the
/// largest are numerical noise for unit bearings.
const DEGENERATE_EIGEN_RATIO: f64 = 1e-14;

impl Workspace {
    fn push(&mut self, p: DVec3, p1: DVec3, p2: DVec3) {
        let n = self.n;
        let outer = |v: DVec3| {
            [
                v.x * v.x,
                v.x * v.y,
                v.x * v.z,
                v.y * v.y,
                v.y * v.z,
                v.z * v.z,
            ]
        };
        let proj = |v: DVec3| {
            let o = outer(v);
            [1.0 - o[0], -o[1], -o[2], 1.0 - o[3], -o[4], 1.0 - o[5]]
        };
        for (dst, src) in [
            (&mut self.p, outer(p)),
            (&mut self.q1, proj(p1)),
            (&mut self.q2, proj(p2)),
        ] {
            for e in 0..6 {
                dst[e][n] = src[e];
            }
        }
        self.n += 1;
    }

    /// Normal matrix of the unknowns `idx` (flat offsets).
    #[inline(always)]
    fn normal_matrix<const N: usize>(&self, idx: &[usize; N]) -> SMatrix<f64, N, N> {
        let n = self.n;
        let mut m = SMatrix::<f64, N, N>::zeros();
        for (u, &fu) in idx.iter().enumerate() {
            let (i, j, k) = (fu / 9, (fu / 3) % 3, fu % 3);
            for (v, &fv) in idx.iter().enumerate().take(u + 1) {
                let (i2, j2, k2) = (fv / 9, (fv / 3) % 3, fv % 3);
                let s = triple_dot(
                    &self.p[sym(i, i2)][..n],
                    &self.q1[sym(j, j2)][..n],
                    &self.q2[sym(k, k2)][..n],
                );
                m[(u, v)] = s;
                m[(v, u)] = s;
            }
        }
        m
    }

    /// Dispatches to a copy of [`Workspace::solve_portable`] compiled for AVX2 + FMA when the
    /// CPU has them (about twice as fast), so that a portable build still runs fast.
    fn solve<const N: usize>(&self, idx: &[usize; N]) -> Option<Solution> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the features were detected on this CPU just above.
            return unsafe { self.solve_avx2(idx) };
        }
        self.solve_portable(idx)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn solve_avx2<const N: usize>(&self, idx: &[usize; N]) -> Option<Solution> {
        self.solve_portable(idx)
    }

    #[inline(always)]
    fn solve_portable<const N: usize>(&self, idx: &[usize; N]) -> Option<Solution> {
        let m = self.normal_matrix(idx);
        let (x, l1, l2) = smallest_eigenpair(&m)?;
        Some(Solution {
            tensor: to_tensor(idx, x.as_slice()),
            singular_ratio: (l1 / l2).sqrt(),
            residual_sq: l1,
        })
    }

    /// Triplets that differ from all earlier ones (exact comparison of the unit bearings); only
    /// computed to explain a degenerate configuration.
    fn distinct(&self) -> usize {
        let key = |t: usize| -> [f64; 18] {
            let mut k = [0.0; 18];
            for e in 0..6 {
                k[e] = self.p[e][t];
                k[6 + e] = self.q1[e][t];
                k[12 + e] = self.q2[e][t];
            }
            k
        };
        (0..self.n)
            .filter(|&t| (0..t).all(|s| key(s) != key(t)))
            .count()
    }
}

/// `sum a[t] b[t] c[t]` with independent partial sums, so that it vectorises (a plain float
/// `sum()` is evaluated strictly in order and does not).
#[inline(always)]
fn triple_dot(a: &[f64], b: &[f64], c: &[f64]) -> f64 {
    const LANES: usize = 8;
    let mut acc = [0.0; LANES];
    let (ac, bc, cc) = (
        a.chunks_exact(LANES),
        b.chunks_exact(LANES),
        c.chunks_exact(LANES),
    );
    let tail: f64 = ac
        .remainder()
        .iter()
        .zip(bc.remainder())
        .zip(cc.remainder())
        .map(|((a, b), c)| a * b * c)
        .sum();
    for ((a, b), c) in ac.zip(bc).zip(cc) {
        for l in 0..LANES {
            acc[l] += a[l] * b[l] * c[l];
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// Width of the block used by [`smallest_eigenpair`].
const BLOCK: usize = 4;
/// Cap on the inverse iterations; each divides the error of the null vector by about
/// `lambda_2 / lambda_1`, which is 1e2..1e10 for usable data, so 2-4 are typical.
const MAX_ITERATIONS: usize = 16;

/// The eigenvector of the smallest eigenvalue of the positive semi-definite `m`, that eigenvalue
/// and the second smallest, by block inverse iteration: Cholesky of `m + delta I` once, then
/// `X <- orth((m + delta I)^-1 X)` until the leading column settles, and one Rayleigh-Ritz step
/// on the 4-column block. Several times cheaper than a full eigendecomposition (~20 us at
/// 20x20) and as exact for the null vector; the second eigenvalue is a Ritz value, accurate to
/// the spread of the eigenvalues clustered with it. `None` when the null space is not
/// one-dimensional (degenerate data).
#[inline(always)]
fn smallest_eigenpair<const N: usize>(
    m: &SMatrix<f64, N, N>,
) -> Option<(SVector<f64, N>, f64, f64)> {
    let scale = m.trace();
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    // The shift keeps the factorisation positive definite when m is exactly singular (noise-free
    // data); it changes no eigenvector and slows convergence only while lambda_2 >> delta.
    let delta = 1e-13 * scale;
    let chol = Cholesky::<N>::new(m, delta)?;
    // A fixed, full-rank start: any block not orthogonal to the null vector converges.
    // Stored by rows, so that the triangular solves run on all four columns at once.
    let mut x = [[0.0; BLOCK]; N];
    for (r, row) in x.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            let h = ((r as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((c as u64 + 1) << 32))
                .wrapping_mul(0xBF58_476D_1CE4_E5B9);
            *v = (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        }
    }
    orthonormalise(&mut x);
    for _ in 0..MAX_ITERATIONS {
        let previous: [f64; N] = std::array::from_fn(|r| x[r][0]);
        chol.solve_in_place(&mut x);
        orthonormalise(&mut x);
        let change: f64 = (0..N).map(|r| previous[r] * x[r][0]).sum();
        if 1.0 - change.abs() < 1e-15 {
            break;
        }
    }
    // Rayleigh-Ritz on the block: refines the null vector and yields lambda_2.
    let mut h = nalgebra::Matrix4::<f64>::zeros();
    for r in 0..N {
        let mut mx = [0.0; BLOCK];
        for (s, xs) in x.iter().enumerate() {
            let v = m[(r, s)];
            for c in 0..BLOCK {
                mx[c] += v * xs[c];
            }
        }
        for a in 0..BLOCK {
            for b in 0..BLOCK {
                h[(a, b)] += x[r][a] * mx[b];
            }
        }
    }
    let ritz = SymmetricEigen::new(h);
    let mut order = [0, 1, 2, 3];
    order.sort_by(|&a, &b| ritz.eigenvalues[a].total_cmp(&ritz.eigenvalues[b]));
    let w = ritz.eigenvectors.column(order[0]);
    let best = SVector::<f64, N>::from_fn(|r, _| (0..BLOCK).map(|c| w[c] * x[r][c]).sum());
    let (l1, l2) = (
        ritz.eigenvalues[order[0]].max(0.0),
        ritz.eigenvalues[order[1]].max(0.0),
    );
    if !(l2 > DEGENERATE_EIGEN_RATIO * scale) || !best.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some((best.normalize(), l1, l2))
}

/// Cholesky factor of `m + delta I` on plain arrays: the generic nalgebra solves cost several
/// times more at these sizes, and this code is compiled inside the AVX2 path.
struct Cholesky<const N: usize> {
    /// Lower triangle, row-major.
    l: [[f64; N]; N],
}

impl<const N: usize> Cholesky<N> {
    #[inline(always)]
    fn new(m: &SMatrix<f64, N, N>, delta: f64) -> Option<Self> {
        let mut l = [[0.0; N]; N];
        for r in 0..N {
            for c in 0..=r {
                let mut s = m[(r, c)] + if r == c { delta } else { 0.0 };
                for q in 0..c {
                    s -= l[r][q] * l[c][q];
                }
                if r == c {
                    if !(s > 0.0) {
                        return None;
                    }
                    l[r][r] = s.sqrt();
                } else {
                    l[r][c] = s / l[c][c];
                }
            }
        }
        Some(Self { l })
    }

    /// `X <- (L L^T)^-1 X` for a block stored by rows (the four columns vectorise).
    #[inline(always)]
    fn solve_in_place(&self, x: &mut [[f64; BLOCK]; N]) {
        let l = &self.l;
        for r in 0..N {
            let mut s = x[r];
            for q in 0..r {
                for c in 0..BLOCK {
                    s[c] -= l[r][q] * x[q][c];
                }
            }
            x[r] = s.map(|v| v / l[r][r]);
        }
        for r in (0..N).rev() {
            let mut s = x[r];
            for q in r + 1..N {
                for c in 0..BLOCK {
                    s[c] -= l[q][r] * x[q][c];
                }
            }
            x[r] = s.map(|v| v / l[r][r]);
        }
    }
}

/// Modified Gram-Schmidt on the columns of a block stored by rows.
#[inline(always)]
fn orthonormalise<const N: usize>(x: &mut [[f64; BLOCK]; N]) {
    for c in 0..BLOCK {
        for p in 0..c {
            let d: f64 = x.iter().map(|row| row[p] * row[c]).sum();
            x.iter_mut().for_each(|row| row[c] -= d * row[p]);
        }
        let len = x.iter().map(|row| row[c] * row[c]).sum::<f64>().sqrt();
        if len > 0.0 {
            x.iter_mut().for_each(|row| row[c] /= len);
        }
    }
}

/// Checks that every bearing of every triplet is finite and non-zero.
pub fn validate_triplets(triplets: &[BearingTriplet]) -> Result<(), EstimationError> {
    for (index, t) in triplets.iter().enumerate() {
        unit_triplet(t).map_err(|view| EstimationError::InvalidBearing { index, view })?;
    }
    Ok(())
}

/// The triplet's unit bearings, or the view of the first bad one.
fn unit_triplet(t: &BearingTriplet) -> Result<(DVec3, DVec3, DVec3), View> {
    Ok((
        unit(t.target).ok_or(View::Target)?,
        unit(t.c1).ok_or(View::C1)?,
        unit(t.c2).ok_or(View::C2)?,
    ))
}

fn unit(v: DVec3) -> Option<DVec3> {
    let len = v.length();
    (len.is_finite() && len > 1e-300).then(|| v / len)
}

/// Scatters the unknowns into a tensor, unit norm, largest element positive (a deterministic
/// sign: the null vector's sign is arbitrary).
fn to_tensor(idx: &[usize], x: &[f64]) -> TrifocalTensor {
    let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
    let largest = x
        .iter()
        .copied()
        .fold(0.0f64, |a, v| if v.abs() > a.abs() { v } else { a });
    let s = largest.signum() / norm;
    let mut flat = [0.0; 27];
    for (&f, &v) in idx.iter().zip(x) {
        flat[f] = v * s;
    }
    TrifocalTensor::from_flat(&flat)
}

/// Reference estimate by the SVD of the full stacked system (9 rows per triplet, unit bearings):
/// slow and allocating, for tests and benchmarks of the fast path.
pub fn estimate_by_svd(
    triplets: &[BearingTriplet],
    set: UnknownSet,
) -> Result<TensorEstimate, EstimationError> {
    let idx = set.flat_indices();
    let need = set.minimal_triplets();
    if triplets.len() < need {
        return Err(EstimationError::TooFewTriplets {
            got: triplets.len(),
            need,
            unknowns: set.unknowns(),
        });
    }
    let rows = 9 * triplets.len();
    let mut a = DMatrix::<f64>::zeros(rows, idx.len());
    for (t, tr) in triplets.iter().enumerate() {
        let (p, p1, p2) =
            unit_triplet(tr).map_err(|view| EstimationError::InvalidBearing { index: t, view })?;
        let (s1, s2) = (crate::tensor::skew(p1), crate::tensor::skew(p2));
        // Row (a, b) of the incidence matrix: coefficient of T_ijk is p^i [p1]x_(a j) [p2]x_(k b).
        for ra in 0..3 {
            for rb in 0..3 {
                for (u, &f) in idx.iter().enumerate() {
                    let (i, j, k) = (f / 9, (f / 3) % 3, f % 3);
                    a[(9 * t + 3 * ra + rb, u)] = p[i] * s1.col(j)[ra] * s2.col(rb)[k];
                }
            }
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t.expect("requested");
    let s = &svd.singular_values;
    let mut order: Vec<usize> = (0..s.len()).collect();
    order.sort_by(|&x, &y| s[x].total_cmp(&s[y]));
    let x: Vec<f64> = v_t.row(order[0]).iter().copied().collect();
    let residual_sq: f64 = s[order[0]] * s[order[0]];
    Ok(TensorEstimate {
        tensor: to_tensor(idx, &x),
        singular_ratio: s[order[0]] / s[order[1]],
        rms_residual: (residual_sq / triplets.len() as f64).sqrt(),
        count: triplets.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{Layout, SeededRng, ThreeViews};
    use crate::tensor::PlanarPose;

    /// The AVX2 + FMA copy and the portable code give bit-identical estimates: every sum has
    /// its order fixed in the source (no fused multiply-add is introduced without fast-math),
    /// so a run means the same thing on every x86-64 CPU.
    ///
    /// On a CPU without AVX2 + FMA there is nothing to compare: the test says so on stderr
    /// (`cargo test -- --nocapture` shows it), and fails instead when `TRIFOCAL_REQUIRE_AVX2`
    /// is set (a CI machine known to have them must not skip it silently).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn simd_and_portable_paths_agree_bit_for_bit() {
        if !(std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma"))
        {
            assert!(
                std::env::var_os("TRIFOCAL_REQUIRE_AVX2").is_none(),
                "TRIFOCAL_REQUIRE_AVX2 is set but this CPU lacks AVX2 or FMA"
            );
            eprintln!(
                "SKIPPED simd_and_portable_paths_agree_bit_for_bit: this CPU lacks AVX2 or FMA, \
                 so the AVX2 path is neither used nor compared"
            );
            return;
        }
        let camera =
            crate::camera::Camera::new(&crate::camera::Calibration::paper_hypercatadioptric())
                .unwrap();
        let views = ThreeViews {
            tz: -9.5,
            exact_target: true,
            ..ThreeViews::new(
                camera,
                PlanarPose::new(4.0, -9.0, 0.7),
                PlanarPose::new(3.0, -6.0, 0.4),
                0.5,
            )
        };
        let mut est = TensorEstimator::new();
        for seed in 0..20 {
            let triplets = views.scene(&mut SeededRng::new(seed), 100, Layout::PAPER_RING);
            let _ = est.estimate(&triplets, UnknownSet::Virtual20).unwrap();
            let w = &*est.work;
            let portable = w.solve_portable(&VIRTUAL20).unwrap();
            // SAFETY: the features were detected above.
            let simd = unsafe { w.solve_avx2(&VIRTUAL20) }.unwrap();
            assert_eq!(
                portable.tensor.to_flat().map(f64::to_bits),
                simd.tensor.to_flat().map(f64::to_bits)
            );
            assert_eq!(portable.residual_sq.to_bits(), simd.residual_sq.to_bits());
        }
    }
}
