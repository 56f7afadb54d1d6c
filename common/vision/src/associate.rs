//! Wide-baseline association of two views of the plane-moving robot: descriptor matching (ratio
//! test and cross-check) and its verification by the **planar-motion essential matrix**.
//!
//! Two views that differ by a motion in the plane and a turn about the vertical axis (robot
//! frame: x lateral, y forward, z up) satisfy `b2ᵀ E b1 = 0` for every scene point's unit
//! bearings, with `E = [t]ₓ R`, `R = Rz(θ)`, `t = (tx, ty, 0)`:
//!
//! ```text
//!     | 0  0  a |      a =  ty           c = tx sin θ - ty cos θ
//! E = | 0  0  b |      b = -tx           d = tx cos θ + ty sin θ
//!     | c  d  0 |
//! ```
//!
//! Four unknowns up to scale, linear in the bearings (`a x2 z1 + b y2 z1 + c z2 x1 + d z2 y1 = 0`):
//! three correspondences give a model, so RANSAC needs few samples. The residual of a pair is
//! its angular distance to the two epipolar planes (the larger one), so one threshold works for
//! any camera model.

use glam::DVec3;
use nalgebra::{Matrix4, SymmetricEigen};
use thiserror::Error;
use trifocal_geometry::synthetic::SeededRng;
use trifocal_geometry::tensor::PlanarPose;

/// The planar-motion essential matrix `[[0,0,a],[0,0,b],[c,d,0]]`, unit norm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarEssential {
    pub abcd: [f64; 4],
}

/// Fewest correspondences a model needs.
pub const MIN_SAMPLE: usize = 3;

impl PlanarEssential {
    /// The model of two views at world poses `view1`, `view2` (for tests and ground truth):
    /// `R = Rz(phi1 - phi2)`, `t = Rz(phi2)ᵀ (C1 - C2)`.
    pub fn from_poses(view1: PlanarPose, view2: PlanarPose) -> Option<Self> {
        let (s2, c2) = view2.phi.sin_cos();
        let (dx, dy) = (view1.x - view2.x, view1.y - view2.y);
        let (tx, ty) = (c2 * dx + s2 * dy, -s2 * dx + c2 * dy);
        let (s, c) = (view1.phi - view2.phi).sin_cos();
        Self::normalised([ty, -tx, tx * s - ty * c, tx * c + ty * s])
    }

    fn normalised(abcd: [f64; 4]) -> Option<Self> {
        let n = abcd.iter().map(|v| v * v).sum::<f64>().sqrt();
        (n.is_finite() && n > 1e-12).then(|| Self {
            abcd: abcd.map(|v| v / n),
        })
    }

    /// `E b1` (the epipolar plane's normal in view 2) and `Eᵀ b2` (in view 1).
    fn normals(&self, b1: DVec3, b2: DVec3) -> (DVec3, DVec3) {
        let [a, b, c, d] = self.abcd;
        let e_b1 = DVec3::new(a * b1.z, b * b1.z, c * b1.x + d * b1.y);
        let et_b2 = DVec3::new(c * b2.z, d * b2.z, a * b2.x + b * b2.y);
        (e_b1, et_b2)
    }

    /// Angular distance (rad) of the pair from its epipolar planes: the root mean square of
    /// the two views' (bearings unit). Infinite when a bearing lies on the epipole's axis,
    /// where the plane is undefined.
    pub fn residual(&self, b1: DVec3, b2: DVec3) -> f64 {
        let (n2, n1) = self.normals(b1, b2);
        let (l2, l1) = (n2.length(), n1.length());
        if !(l1 > 1e-12 && l2 > 1e-12) {
            return f64::INFINITY;
        }
        let r2 = (b2.dot(n2) / l2).abs().min(1.0).asin();
        let r1 = (b1.dot(n1) / l1).abs().min(1.0).asin();
        ((r1 * r1 + r2 * r2) * 0.5).sqrt()
    }

    /// Least-squares model of `pairs` (at least [`MIN_SAMPLE`]): the smallest eigenvector of the
    /// 4 x 4 normal matrix of the linear constraints. `None` when they do not fix one.
    pub fn fit(pairs: impl IntoIterator<Item = (DVec3, DVec3)>) -> Option<Self> {
        let mut m = Matrix4::<f64>::zeros();
        let mut n = 0;
        for (b1, b2) in pairs {
            let row = nalgebra::Vector4::new(b2.x * b1.z, b2.y * b1.z, b2.z * b1.x, b2.z * b1.y);
            m += row * row.transpose();
            n += 1;
        }
        if n < MIN_SAMPLE {
            return None;
        }
        let eig = SymmetricEigen::new(m);
        let mut order: Vec<usize> = (0..4).collect();
        order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
        // A one-dimensional null space, or the model is not determined.
        let (smallest, next) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]]);
        if !(next > 1e-9 * eig.eigenvalues[order[3]].max(1e-300)) || !smallest.is_finite() {
            return None;
        }
        let v = eig.eigenvectors.column(order[0]);
        Self::normalised([v[0], v[1], v[2], v[3]])
    }

    /// Whether `other` is the same model (up to sign) within `tol` on the unit 4-vector.
    pub fn approx_eq(&self, other: &Self, tol: f64) -> bool {
        let dot: f64 = self.abcd.iter().zip(other.abcd).map(|(a, b)| a * b).sum();
        (1.0 - dot.abs()) < tol
    }
}

/// RANSAC settings of the verification.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerifySettings {
    /// Inlier threshold, rad (the prototype: ~1.5 px converted with the camera's f).
    pub threshold_rad: f64,
    /// Probability of drawing one all-inlier sample, which ends the search early.
    pub confidence: f64,
    pub max_iterations: usize,
    pub seed: u64,
}

impl VerifySettings {
    /// `threshold_px` at focal length `f_px` (the prototype: 1.5 px for SIFT matches, whose
    /// localisation error is ~0.4 px), 99.9 % confidence, at most 2000 samples.
    pub fn for_focal(f_px: f64, threshold_px: f64, seed: u64) -> Self {
        Self {
            threshold_rad: threshold_px / f_px,
            confidence: 0.999,
            max_iterations: 2000,
            seed,
        }
    }
}

/// Why a set of matches could not be verified.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum AssociateError {
    #[error("{got} candidate matches with finite bearings; the planar check needs at least {need}")]
    TooFewMatches { got: usize, need: usize },
    #[error("no motion in the plane explains more than {best} of {total} candidate matches")]
    NoModel { best: usize, total: usize },
}

/// The verified matches: the model and the indices (into the candidates) it explains.
#[derive(Clone, Debug, PartialEq)]
pub struct Verified {
    pub model: PlanarEssential,
    pub inliers: Vec<usize>,
    /// Samples drawn.
    pub iterations: usize,
}

/// Keeps the candidate pairs (bearing in view 1, bearing in view 2) consistent with one planar
/// motion: RANSAC over 3-point samples, then the model refitted to all its inliers and the
/// inliers taken again. Pairs with non-finite bearings are never inliers.
pub fn verify(
    pairs: &[(DVec3, DVec3)],
    settings: &VerifySettings,
) -> Result<Verified, AssociateError> {
    let usable: Vec<usize> = (0..pairs.len())
        .filter(|&i| pairs[i].0.is_finite() && pairs[i].1.is_finite())
        .collect();
    if usable.len() < MIN_SAMPLE {
        return Err(AssociateError::TooFewMatches {
            got: usable.len(),
            need: MIN_SAMPLE,
        });
    }
    let inliers_of = |model: &PlanarEssential| -> Vec<usize> {
        usable
            .iter()
            .copied()
            .filter(|&i| model.residual(pairs[i].0, pairs[i].1) < settings.threshold_rad)
            .collect()
    };
    let mut rng = SeededRng::new(settings.seed);
    let mut best: Option<(PlanarEssential, usize)> = None;
    let mut needed = settings.max_iterations;
    let mut iterations = 0;
    while iterations < needed.min(settings.max_iterations) {
        iterations += 1;
        let mut sample = [0usize; MIN_SAMPLE];
        for k in 0..MIN_SAMPLE {
            loop {
                let pick = usable[rng.below(usable.len())];
                if !sample[..k].contains(&pick) {
                    sample[k] = pick;
                    break;
                }
            }
        }
        let Some(model) = PlanarEssential::fit(sample.iter().map(|&i| pairs[i])) else {
            continue;
        };
        let count = usable
            .iter()
            .filter(|&&i| model.residual(pairs[i].0, pairs[i].1) < settings.threshold_rad)
            .count();
        if best.is_none_or(|(_, c)| count > c) {
            best = Some((model, count));
            let w = count as f64 / usable.len() as f64;
            let p_good = w.powi(MIN_SAMPLE as i32);
            if p_good >= 1.0 {
                needed = iterations;
            } else if p_good > 0.0 {
                let k = (1.0 - settings.confidence).ln() / (1.0 - p_good).ln();
                needed = k.ceil().max(1.0) as usize;
            }
        }
    }
    // A sample explains itself: a model needs at least one more pair.
    let Some((model, count)) = best.filter(|&(_, c)| c > MIN_SAMPLE) else {
        return Err(AssociateError::NoModel {
            best: best.map_or(0, |(_, c)| c),
            total: usable.len(),
        });
    };
    // Refit to every inlier (less noise than three points), then take the inliers again.
    let mut inliers = inliers_of(&model);
    let mut model = model;
    if let Some(refined) = PlanarEssential::fit(inliers.iter().map(|&i| pairs[i])) {
        let again = inliers_of(&refined);
        if again.len() >= count {
            model = refined;
            inliers = again;
        }
    }
    Ok(Verified {
        model,
        inliers,
        iterations,
    })
}

/// Mutual nearest neighbours under the L2 distance that also pass Lowe's ratio test (the best
/// distance below `ratio` times the second best, in both directions): pairs `(index in a,
/// index in b)`, sorted by index in `a`. Brute force: `a.len() x b.len()` distances.
pub fn match_descriptors<const D: usize>(
    a: &[[f32; D]],
    b: &[[f32; D]],
    ratio: f32,
) -> Vec<(usize, usize)> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let best = |from: &[[f32; D]], to: &[[f32; D]]| -> Vec<Option<usize>> {
        from.iter()
            .map(|x| {
                let (mut d1, mut d2, mut i1) = (f32::INFINITY, f32::INFINITY, usize::MAX);
                for (j, y) in to.iter().enumerate() {
                    let d = l2_squared(x, y);
                    if d < d1 {
                        (d2, d1, i1) = (d1, d, j);
                    } else if d < d2 {
                        d2 = d;
                    }
                }
                // Squared distances: compare with the squared ratio. A lone candidate passes.
                (i1 != usize::MAX && (d2.is_infinite() || d1 < ratio * ratio * d2)).then_some(i1)
            })
            .collect()
    };
    let ab = best(a, b);
    let ba = best(b, a);
    ab.iter()
        .enumerate()
        .filter_map(|(i, j)| j.filter(|&j| ba[j] == Some(i)).map(|j| (i, j)))
        .collect()
}

/// Squared L2 distance, with eight partial sums so that the compiler vectorises it (a single
/// running sum is a serial chain: float addition is not associative).
#[inline]
fn l2_squared<const D: usize>(a: &[f32; D], b: &[f32; D]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            let d = x[k] - y[k];
            acc[k] += d * d;
        }
    }
    let tail: f32 = ra.iter().zip(rb).map(|(p, q)| (p - q) * (p - q)).sum();
    acc.iter().sum::<f32>() + tail
}

/// The association of two views' features: pairs of keypoint indices (view 1, view 2) that
/// match by descriptor and agree with one planar motion.
#[derive(Clone, Debug, PartialEq)]
pub struct Association {
    pub pairs: Vec<(usize, usize)>,
    /// Descriptor matches before the geometric check.
    pub candidates: usize,
    pub model: PlanarEssential,
}

/// Matches `view1` with `view2` (ratio test `ratio` and cross-check), lifts the matched pixels
/// through `camera` and keeps the pairs one planar motion explains.
pub fn associate(
    camera: &trifocal_geometry::camera::Camera,
    view1: &crate::detect::Features,
    view2: &crate::detect::Features,
    ratio: f32,
    settings: &VerifySettings,
) -> Result<Association, AssociateError> {
    let matches = match_descriptors(&view1.descriptors, &view2.descriptors, ratio);
    let lift = |p: glam::DVec2| camera.lift(p).unwrap_or(DVec3::NAN);
    let pairs: Vec<(DVec3, DVec3)> = matches
        .iter()
        .map(|&(i, j)| {
            (
                lift(view1.keypoints[i].pixel),
                lift(view2.keypoints[j].pixel),
            )
        })
        .collect();
    let verified = verify(&pairs, settings)?;
    Ok(Association {
        pairs: verified.inliers.iter().map(|&k| matches[k]).collect(),
        candidates: matches.len(),
        model: verified.model,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use trifocal_geometry::synthetic::bearing;

    /// World points in a ring around the origin, seen from two poses; `outliers` of the pairs
    /// replaced by random bearings. Returns the pairs and which ones are true.
    fn scene(
        view1: PlanarPose,
        view2: PlanarPose,
        n: usize,
        outliers: f64,
        noise_rad: f64,
        seed: u64,
    ) -> (Vec<(DVec3, DVec3)>, Vec<bool>) {
        let mut rng = SeededRng::new(seed);
        let mut pairs = Vec::new();
        let mut truth = Vec::new();
        let jitter = |rng: &mut SeededRng, b: DVec3| {
            (b + DVec3::new(rng.normal(), rng.normal(), rng.normal()) * noise_rad).normalize()
        };
        while pairs.len() < n {
            let (r, a) = (rng.range(4.0, 20.0), rng.range(0.0, std::f64::consts::TAU));
            let p = DVec3::new(r * a.cos(), r * a.sin(), rng.range(-0.5, 3.0));
            let (Some(b1), Some(b2)) = (bearing(view1, 0.0, p), bearing(view2, 0.0, p)) else {
                continue;
            };
            if rng.uniform() < outliers {
                let random = DVec3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
                pairs.push((jitter(&mut rng, b1), random));
                truth.push(false);
            } else {
                pairs.push((jitter(&mut rng, b1), jitter(&mut rng, b2)));
                truth.push(true);
            }
        }
        (pairs, truth)
    }

    #[test]
    fn exact_pairs_satisfy_the_model_of_their_poses() {
        let (v1, v2) = (PlanarPose::default(), PlanarPose::new(4.0, -9.0, 0.7));
        let e = PlanarEssential::from_poses(v1, v2).unwrap();
        let (pairs, _) = scene(v1, v2, 50, 0.0, 0.0, 1);
        for (b1, b2) in &pairs {
            assert!(e.residual(*b1, *b2) < 1e-12);
        }
        // Three of them give the model back.
        let fitted = PlanarEssential::fit(pairs[..3].iter().copied()).unwrap();
        assert!(fitted.approx_eq(&e, 1e-12), "{fitted:?} vs {e:?}");
    }

    #[test]
    fn ransac_keeps_the_true_pairs_among_many_outliers() {
        let f_px = 178.0;
        for (seed, (v2, outliers)) in [
            (PlanarPose::new(4.0, -9.0, 0.7), 0.3),
            (PlanarPose::new(0.0, -11.0, 0.0), 0.5),
            (PlanarPose::new(-5.0, -13.0, -0.3), 0.6),
        ]
        .into_iter()
        .enumerate()
        {
            let v1 = PlanarPose::default();
            // 0.5 px of noise per axis in each view; the residual mixes both views' noise,
            // so the threshold is 5 sigma of one.
            let noise = 0.5 / f_px;
            let (pairs, truth) = scene(v1, v2, 300, outliers, noise, seed as u64);
            let settings = VerifySettings::for_focal(f_px, 2.5, seed as u64);
            let v = verify(&pairs, &settings).unwrap();
            let true_total = truth.iter().filter(|&&t| t).count();
            let kept_true = v.inliers.iter().filter(|&&i| truth[i]).count();
            let precision = kept_true as f64 / v.inliers.len() as f64;
            let recall = kept_true as f64 / true_total as f64;
            // A random bearing can fall near an epipolar plane by chance: a few per cent.
            assert!(precision > 0.95, "seed {seed}: precision {precision}");
            assert!(recall > 0.95, "seed {seed}: recall {recall}");
            let e = PlanarEssential::from_poses(v1, v2).unwrap();
            assert!(v.model.approx_eq(&e, 1e-3), "{:?} vs {e:?}", v.model);
            assert!(v.iterations < settings.max_iterations, "{}", v.iterations);
        }
    }

    #[test]
    fn too_few_or_broken_pairs_are_errors() {
        let b = DVec3::Y;
        let s = VerifySettings::for_focal(200.0, 1.5, 1);
        assert_eq!(
            verify(&[(b, b), (b, DVec3::NAN)], &s),
            Err(AssociateError::TooFewMatches { got: 1, need: 3 })
        );
        // Pure noise: no motion explains it.
        let mut rng = SeededRng::new(4);
        let mut random = || DVec3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
        let pairs: Vec<_> = (0..40).map(|_| (random(), random())).collect();
        match verify(&pairs, &s) {
            Err(AssociateError::NoModel { total, .. }) => assert_eq!(total, 40),
            Ok(v) => assert!(v.inliers.len() < 10, "{}", v.inliers.len()),
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn matching_is_mutual_and_passes_the_ratio_test() {
        let a = [[0.0f32, 0.0], [10.0, 0.0], [5.0, 5.0]];
        // b[0] is a's 0 shifted; b[1] sits between a[1] and a[2] (ambiguous); b[2] near a[1].
        let b = [[0.1f32, 0.0], [7.5, 2.5], [10.0, 0.2]];
        let m = match_descriptors(&a, &b, 0.8);
        assert_eq!(m, vec![(0, 0), (1, 2)]);
        assert!(match_descriptors::<2>(&[], &b, 0.8).is_empty());
    }
}
