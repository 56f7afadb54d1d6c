//! Robust estimation for correspondences with wrong matches: MSAC over minimal samples, with a
//! geometric residual in radians and a local optimisation (refits on the inliers).
//!
//! The residual of a triplet is the angle between its C2 bearing and the transfer of its target
//! and C1 bearings into C2 (point-line-point transfer), up to sign. C2 is the current, tracked
//! view, where wrong matches appear; a wrong match in any view moves the transfer away too.

use crate::estimate::{
    BearingTriplet, EstimationError, MAX_TRIPLETS, TensorEstimate, TensorEstimator, UnknownSet,
    validate_triplets,
};
use crate::synthetic::SeededRng;
use crate::tensor::{TrifocalTensor, line_angle};

/// A set of triplet indices below [`MAX_TRIPLETS`], as a fixed-size bit set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct IndexSet {
    bits: [u64; MAX_TRIPLETS / 64],
}

impl IndexSet {
    pub const EMPTY: IndexSet = IndexSet {
        bits: [0; MAX_TRIPLETS / 64],
    };

    pub fn insert(&mut self, i: usize) {
        self.bits[i / 64] |= 1 << (i % 64);
    }

    pub fn contains(&self, i: usize) -> bool {
        i < MAX_TRIPLETS && self.bits[i / 64] & (1 << (i % 64)) != 0
    }

    pub fn len(&self) -> usize {
        self.bits.iter().map(|w| w.count_ones() as usize).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Indices in increasing order.
    pub fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        (0..MAX_TRIPLETS).filter(|&i| self.contains(i))
    }
}

/// Settings of the robust estimator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobustConfig {
    /// Inlier threshold on the transfer residual, radians.
    pub threshold_rad: f64,
    /// Probability of drawing at least one outlier-free sample, which sets the adaptive
    /// number of samples.
    pub confidence: f64,
    /// Hard cap on the samples drawn.
    pub max_samples: usize,
    /// Fewest inliers that make a consensus. A minimal sample always explains itself, so the
    /// estimator never accepts fewer than twice the minimal sample, whatever this says.
    pub min_inliers: usize,
    /// Seed of the sampler: the same data and seed give the same result.
    pub seed: u64,
}

impl RobustConfig {
    /// Settings for bearings with isotropic angular noise `sigma_rad` per view: the transfer
    /// residual combines the noise of three views, so 5 sigma keeps nearly every true match.
    pub fn for_noise(sigma_rad: f64) -> Self {
        Self {
            threshold_rad: (5.0 * sigma_rad).max(1e-6),
            ..Self::default()
        }
    }
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self {
            // 0.5 px at f = 178 px is 2.8 mrad; 5 sigma.
            threshold_rad: 0.014,
            confidence: 0.999,
            max_samples: 500,
            min_inliers: 12,
            seed: 0x7472_6966_6f63_616c,
        }
    }
}

/// The outcome of a robust estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobustEstimate {
    /// The linear estimate refitted on the inliers.
    pub estimate: TensorEstimate,
    /// Triplets whose residual is below the threshold under the final tensor.
    pub inliers: IndexSet,
    /// Minimal samples drawn.
    pub samples: usize,
}

/// Angle (radians, in [0, pi/2]) between the C2 bearing of a triplet and its transfer from the
/// target and C1 bearings: 0 for a true triplet. `PI/2` when the transfer is undetermined.
pub fn transfer_residual(t: &TrifocalTensor, triplet: &BearingTriplet) -> f64 {
    let transferred = t.transfer_to_c2(triplet.target, triplet.c1).bearing;
    let angle = line_angle(transferred, triplet.c2.normalize());
    if angle.is_finite() {
        angle
    } else {
        std::f64::consts::FRAC_PI_2
    }
}

/// The inlier ratio the fit on all triplets may claim when it sets the number of samples
/// (0.95: 27 samples of 5 triplets, 4 of 3, at confidence 0.999).
const MAX_FIRST_INLIER_RATIO: f64 = 0.95;

/// MSAC with local optimisation; reusable, allocation-free.
pub struct RobustEstimator {
    config: RobustConfig,
    linear: TensorEstimator,
    rng: SeededRng,
}

impl RobustEstimator {
    pub fn new(config: RobustConfig) -> Self {
        Self {
            config,
            linear: TensorEstimator::new(),
            rng: SeededRng::new(config.seed),
        }
    }

    pub fn config(&self) -> &RobustConfig {
        &self.config
    }

    /// Robust estimate of the tensor's `set` from triplets that may include wrong matches.
    ///
    /// The sampler is re-seeded on every call, so a call depends only on its input.
    pub fn estimate(
        &mut self,
        triplets: &[BearingTriplet],
        set: UnknownSet,
    ) -> Result<RobustEstimate, EstimationError> {
        let n = triplets.len();
        let m = set.minimal_triplets();
        let consensus = self.config.min_inliers.max(2 * m);
        if n > MAX_TRIPLETS {
            return Err(EstimationError::TooManyTriplets {
                got: n,
                capacity: MAX_TRIPLETS,
            });
        }
        if n < m {
            return Err(EstimationError::TooFewTriplets {
                got: n,
                need: m,
                unknowns: set.unknowns(),
            });
        }
        // Validate every bearing up front: residuals are computed for all of them.
        validate_triplets(triplets)?;

        self.rng = SeededRng::new(self.config.seed);
        let th2 = self.config.threshold_rad * self.config.threshold_rad;
        let mut best: Option<Model> = None;
        let mut needed = self.config.max_samples;
        // The fit on every triplet is the first hypothesis. With few wrong matches it is
        // already the answer, and data that barely determine the tensor (a scene mostly on one
        // plane) let a minimal sample, and the refits on its inliers, settle in a wrong
        // solution that explains most triplets and drops exactly those that would tell it
        // apart: measured on a perspective run from images, 100 of 111 triplets and
        // xi1 = -0.112 where the fit on all gave -0.159 with 110 of 111 within the threshold.
        if let Ok(all) = self.linear.estimate_selected(triplets, 0..n, set) {
            let (cost, inliers) = evaluate(&all.tensor, triplets, th2);
            // As if at least 5 % were wrong: wrong matches close enough to pull the fit on
            // all of them within the threshold would otherwise stop the sampling at once.
            let (model, n_samples) = self.polish_new_best(
                triplets,
                set,
                th2,
                (cost, inliers, Some(all)),
                MAX_FIRST_INLIER_RATIO,
            );
            (best, needed) = (Some(model), n_samples);
        }
        let mut samples = 0;
        let mut sample = [0usize; 7];
        while samples < needed.min(self.config.max_samples) {
            samples += 1;
            self.draw(n, &mut sample[..m]);
            let Ok(candidate) =
                self.linear
                    .estimate_selected(triplets, sample[..m].iter().copied(), set)
            else {
                continue; // a degenerate sample
            };
            let (cost, inliers) = evaluate(&candidate.tensor, triplets, th2);
            if best.as_ref().is_none_or(|b| cost < b.cost) {
                let (model, n_samples) =
                    self.polish_new_best(triplets, set, th2, (cost, inliers, None), 1.0);
                (best, needed) = (Some(model), n_samples);
            }
        }
        // A last polish that follows the inlier set to its fixed point whatever the cost does:
        // the refit minimises the algebraic error over the inliers, which is the estimate
        // wanted once the wrong matches are out.
        let best = best.map(|b| self.optimise(triplets, set, th2, b, false));
        match best {
            Some(Model {
                inliers,
                estimate: Some(estimate),
                ..
            }) if inliers.len() >= consensus => Ok(RobustEstimate {
                estimate,
                inliers,
                samples,
            }),
            best => Err(EstimationError::NoConsensus {
                inliers: best.map_or(0, |b| b.inliers.len()),
                need: consensus,
            }),
        }
    }

    /// A new best hypothesis `(cost, inliers, estimate)`, polished at once (LO-RANSAC: so
    /// that the inlier ratio that sets the number of samples is that of a refined model, not
    /// of a noisy minimal fit, which matters most for 20 unknowns from 5 triplets), and the
    /// samples that ratio, at most `max_ratio`, needs.
    fn polish_new_best(
        &mut self,
        triplets: &[BearingTriplet],
        set: UnknownSet,
        th2: f64,
        (cost, inliers, estimate): (f64, IndexSet, Option<TensorEstimate>),
        max_ratio: f64,
    ) -> (Model, usize) {
        let model = self.optimise(
            triplets,
            set,
            th2,
            Model {
                cost,
                inliers,
                estimate,
            },
            true,
        );
        let ratio = (model.inliers.len() as f64 / triplets.len() as f64).min(max_ratio);
        let needed = samples_needed(ratio, set.minimal_triplets(), self.config.confidence);
        (model, needed)
    }

    /// Local optimisation: refit on the inliers until the set stops changing (and, with
    /// `only_downhill`, while the cost does not rise).
    fn optimise(
        &mut self,
        triplets: &[BearingTriplet],
        set: UnknownSet,
        th2: f64,
        mut model: Model,
        only_downhill: bool,
    ) -> Model {
        for _ in 0..4 {
            if model.inliers.len() < set.minimal_triplets() {
                break;
            }
            let Ok(refit) = self
                .linear
                .estimate_selected(triplets, model.inliers.iter(), set)
            else {
                break;
            };
            let (cost, inliers) = evaluate(&refit.tensor, triplets, th2);
            if only_downhill && cost > model.cost && model.estimate.is_some() {
                break;
            }
            let settled = inliers == model.inliers;
            model = Model {
                cost,
                inliers,
                estimate: Some(refit),
            };
            if settled {
                break;
            }
        }
        model
    }

    /// `out.len()` distinct indices below `n`.
    fn draw(&mut self, n: usize, out: &mut [usize]) {
        for s in 0..out.len() {
            out[s] = loop {
                let c = self.rng.below(n);
                if !out[..s].contains(&c) {
                    break c;
                }
            };
        }
    }
}

/// A candidate of the search: its MSAC cost, inliers, and the refit on them once there is one.
struct Model {
    cost: f64,
    inliers: IndexSet,
    estimate: Option<TensorEstimate>,
}

/// MSAC cost (squared residuals truncated at the threshold) and the inliers.
fn evaluate(t: &TrifocalTensor, triplets: &[BearingTriplet], th2: f64) -> (f64, IndexSet) {
    let mut cost = 0.0;
    let mut inliers = IndexSet::EMPTY;
    for (i, tr) in triplets.iter().enumerate() {
        let r = transfer_residual(t, tr);
        let r2 = r * r;
        if r2 < th2 {
            inliers.insert(i);
            cost += r2;
        } else {
            cost += th2;
        }
    }
    (cost, inliers)
}

/// Samples for `confidence` of drawing one all-inlier sample of size `m` at inlier ratio `w`.
fn samples_needed(w: f64, m: usize, confidence: f64) -> usize {
    let all_inliers = w.powi(m as i32);
    if all_inliers >= 1.0 {
        return 1;
    }
    if all_inliers <= 0.0 {
        return usize::MAX;
    }
    let k = (1.0 - confidence).ln() / (1.0 - all_inliers).ln();
    k.ceil().max(1.0) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_set_counts_and_iterates() {
        let mut s = IndexSet::EMPTY;
        for i in [0, 63, 64, 200, 255] {
            s.insert(i);
        }
        assert_eq!(s.len(), 5);
        assert!(s.contains(64) && !s.contains(65) && !s.contains(1000));
        assert_eq!(s.iter().collect::<Vec<_>>(), vec![0, 63, 64, 200, 255]);
    }

    #[test]
    fn sample_count_follows_the_inlier_ratio() {
        assert_eq!(samples_needed(1.0, 3, 0.99), 1);
        // 70% inliers, samples of 3, 99%: log(0.01) / log(1 - 0.343) = 10.9.
        assert_eq!(samples_needed(0.7, 3, 0.99), 11);
        assert_eq!(samples_needed(0.0, 3, 0.99), usize::MAX);
    }
}
