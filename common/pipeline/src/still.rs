//! Reference views measured while the robot stands still: each of the three (the target view,
//! the view at C1, T(0) at C2(0)) fixes the virtual target for the whole run, so its noise is a
//! bias that no loop filter removes. Averaged over N still frames it shrinks by ~sqrt(N)
//! (`references.still_frames`, docs/METHOD.md "The reference views").
//!
//! The mean is robust: a feature's bearings farther from their component-wise median than
//! three times their median distance to it (~3.5 sigma of isotropic noise) are left out, so a
//! wrong match in one of the frames does not drag the feature along; a feature seen in fewer
//! than half of the frames is left out of the view.

use glam::DVec3;
use trifocal_geometry::tensor::TrifocalTensor;

use crate::frame::ViewSet;

/// Still frames of one reference view, until there are enough.
#[derive(Clone, Debug)]
pub struct StillViews {
    need: usize,
    views: Vec<ViewSet>,
}

impl StillViews {
    /// Collects `need` views (at least 1).
    pub fn new(need: usize) -> Self {
        let need = need.max(1);
        Self {
            need,
            views: Vec::with_capacity(need),
        }
    }

    /// Adds a frame's view; once `need` views are in, their mean ([`mean_view`]).
    pub fn push(&mut self, view: ViewSet) -> Option<ViewSet> {
        self.views.push(view);
        (self.views.len() >= self.need).then(|| mean_view(&self.views))
    }

    /// Views collected so far.
    pub fn len(&self) -> usize {
        self.views.len()
    }

    pub fn is_empty(&self) -> bool {
        self.views.is_empty()
    }

    /// Forgets the views collected (the robot moved: they are no longer of one pose).
    pub fn clear(&mut self) {
        self.views.clear();
    }
}

/// The robust mean bearing of every feature seen in at least half of `views` (see the module).
/// One view is returned as it is.
pub fn mean_view(views: &[ViewSet]) -> ViewSet {
    match views {
        [] => return ViewSet::default(),
        [one] => return one.clone(),
        _ => {}
    }
    let mut ids: Vec<u32> = views
        .iter()
        .flat_map(|v| v.iter().map(|(id, _)| id))
        .collect();
    ids.sort_unstable();
    ids.dedup();
    let mut samples = Vec::with_capacity(views.len());
    ViewSet::from_pairs(ids.into_iter().filter_map(|id| {
        samples.clear();
        samples.extend(views.iter().filter_map(|v| v.get(id)));
        (2 * samples.len() >= views.len()).then(|| (id, robust_mean(&samples)))
    }))
}

/// Mean of unit vectors without those far from their component-wise median.
fn robust_mean(samples: &[DVec3]) -> DVec3 {
    let component = |f: fn(&DVec3) -> f64| median(samples.iter().map(f).collect());
    let centre =
        DVec3::new(component(|b| b.x), component(|b| b.y), component(|b| b.z)).normalize_or_zero();
    let distance = |b: &DVec3| (*b - centre).length();
    let spread = median(samples.iter().map(distance).collect());
    let kept = samples.iter().filter(|b| distance(b) <= 3.0 * spread);
    let sum: DVec3 = kept.copied().sum();
    sum.normalize_or_zero()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The mean of tensor estimates of one still pose: each scaled to unit Frobenius norm, with the
/// sign of the first (an estimate is defined up to scale and sign), then averaged. `None`
/// without estimates or when one is zero or not finite. One estimate is returned as it is.
pub fn mean_tensor(tensors: &[TrifocalTensor]) -> Option<TrifocalTensor> {
    if let [one] = tensors {
        return one.to_flat().iter().all(|x| x.is_finite()).then_some(*one);
    }
    let first = tensors.first()?.to_flat();
    let mut sum = [0.0; 27];
    for t in tensors {
        let flat = t.to_flat();
        let norm = t.frobenius_norm();
        if !(norm.is_finite() && norm > 0.0) {
            return None;
        }
        let dot: f64 = flat.iter().zip(&first).map(|(a, b)| a * b).sum();
        let s = dot.signum() / norm;
        for (acc, x) in sum.iter_mut().zip(flat) {
            *acc += s * x;
        }
    }
    let n = tensors.len() as f64;
    Some(TrifocalTensor::from_flat(&sum.map(|x| x / n)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use trifocal_geometry::synthetic::SeededRng;

    fn noisy(rng: &mut SeededRng, b: DVec3, sigma: f64) -> DVec3 {
        (b + sigma * DVec3::new(rng.normal(), rng.normal(), rng.normal())).normalize()
    }

    /// Ten frames of 0.002 rad noise: the mean's error is ~1/sqrt(10) of one frame's, a wrong
    /// match in one frame is ignored and a feature seen in 4 of 10 frames is dropped.
    #[test]
    fn the_mean_of_still_views_shrinks_noise_and_ignores_outliers() {
        let mut rng = SeededRng::new(7);
        let truth: Vec<DVec3> = (0..40)
            .map(|i| DVec3::new((i as f64).cos(), (i as f64).sin(), 0.3).normalize())
            .collect();
        let sigma = 0.002;
        let mut still = StillViews::new(10);
        let mut single_err = 0.0;
        let mut mean = None;
        for frame in 0..10 {
            let view = ViewSet::from_pairs(truth.iter().enumerate().filter_map(|(id, &b)| {
                if id == 5 && frame >= 4 {
                    return None; // seen in 4 frames of 10
                }
                let b = if id == 9 && frame == 3 {
                    DVec3::new(0.0, 0.0, 1.0) // a wrong match
                } else {
                    noisy(&mut rng, b, sigma)
                };
                Some((id as u32, b))
            }));
            if frame == 0 {
                single_err = rms_error(&view, &truth);
            }
            assert!(mean.is_none());
            mean = still.push(view);
        }
        let mean = mean.expect("ten views are enough");
        assert_eq!(still.len(), 10);
        assert!(mean.get(5).is_none(), "seen in fewer than half the frames");
        assert_eq!(mean.len(), 39);
        assert!(
            (mean.get(9).unwrap() - truth[9]).length() < 3.0 * sigma,
            "the wrong match is left out"
        );
        let mean_err = rms_error(&mean, &truth);
        assert!(
            mean_err < 0.5 * single_err,
            "mean {mean_err:e} vs one frame {single_err:e}"
        );
    }

    fn rms_error(view: &ViewSet, truth: &[DVec3]) -> f64 {
        let (sum, n) = view
            .iter()
            .filter(|(id, _)| *id != 9)
            .fold((0.0, 0), |(s, n), (id, b)| {
                (s + (b - truth[id as usize]).length_squared(), n + 1)
            });
        (sum / f64::from(n)).sqrt()
    }

    #[test]
    fn one_view_is_its_own_mean() {
        let view = ViewSet::from_pairs([(3, DVec3::X), (8, DVec3::new(0.0, 0.6, 0.8))]);
        assert_eq!(StillViews::new(1).push(view.clone()), Some(view));
    }

    #[test]
    fn the_mean_tensor_ignores_scale_and_sign() {
        let flat: [f64; 27] = std::array::from_fn(|i| (i as f64 * 0.7).sin());
        let t = TrifocalTensor::from_flat(&flat);
        let m = mean_tensor(&[t.scaled(2.0), t.scaled(-0.5), t.scaled(1e-3)]).unwrap();
        let expect = t.scaled(1.0 / t.frobenius_norm());
        for (a, b) in m.to_flat().iter().zip(expect.to_flat()) {
            assert!((a - b).abs() < 1e-15);
        }
        assert!(mean_tensor(&[]).is_none());
        assert_eq!(mean_tensor(&[t.scaled(3.0)]), Some(t.scaled(3.0)));
        assert!(mean_tensor(&[t, t.scaled(0.0)]).is_none());
    }
}
