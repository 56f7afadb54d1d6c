//! Robust estimation with wrong matches: the inliers are found and the tensor is as accurate as
//! the estimate from clean data.

use glam::DVec3;
use trifocal_geometry::angles::{angle_difference, planar_angles};
use trifocal_geometry::camera::{Calibration, Camera as CameraModel};
use trifocal_geometry::estimate::{
    BearingTriplet, EstimationError, TensorEstimator, UnknownSet, View,
};
use trifocal_geometry::robust::{RobustConfig, RobustEstimator, transfer_residual};
use trifocal_geometry::synthetic::{Layout, SeededRng, ThreeViews, observe};
use trifocal_geometry::tensor::{Element, PlanarPose, TrifocalTensor};

mod support;
use support::{NOISE_PX, camera, exact_triplet, l2_poses, median, ring_points, views};

/// `n` noisy triplets (target at height `tz`); the first `wrong` get the C2 bearing of another
/// random point (a wrong match in the tracked view).
fn scene(rng: &mut SeededRng, n: usize, wrong: usize, tz: f64) -> Vec<BearingTriplet> {
    let (c1, c2) = l2_poses();
    let views = ThreeViews {
        tz,
        ..views(c1, c2)
    };
    let mut out = views.scene(rng, n, Layout::PAPER_RING);
    for triplet in out.iter_mut().take(wrong) {
        loop {
            let q = ring_points(rng, 1)[0];
            if let Some(b) = observe(&views.camera, c2, 0.0, q, NOISE_PX, rng) {
                triplet.c2 = b;
                break;
            }
        }
    }
    out
}

fn phi_error(t: &TrifocalTensor) -> f64 {
    let (c1, c2) = l2_poses();
    let a = planar_angles(t).unwrap();
    angle_difference(a.phi1, c1.phi)
        .abs()
        .max(angle_difference(a.phi2, c2.phi).abs())
}

#[test]
fn residual_is_zero_for_true_triplets_and_large_for_wrong_ones() {
    let (c1, c2) = l2_poses();
    let truth = TrifocalTensor::from_planar_poses(c1, c2, 0.0);
    let mut rng = SeededRng::new(1);
    let pts = ring_points(&mut rng, 50);
    let exact: Vec<_> = pts.iter().map(|&p| exact_triplet(c1, c2, 0.0, p)).collect();
    for t in &exact {
        assert!(transfer_residual(&truth, t) < 1e-9);
    }
    let mut wrong = 0;
    for k in 0..exact.len() {
        let mut t = exact[k];
        t.c2 = exact[(k + 7) % exact.len()].c2;
        if transfer_residual(&truth, &t) > 0.05 {
            wrong += 1;
        }
    }
    assert!(wrong >= 48, "only {wrong} of 50 swapped matches stand out");
}

/// The check: 30% wrong matches among 60 points at 0.5 px; the robust tensor is as
/// accurate as the clean linear estimate (median phi error within 2x).
#[test]
fn thirty_percent_wrong_matches_are_rejected() {
    let mut rng = SeededRng::new(2026);
    let mut linear = TensorEstimator::new();
    let mut robust =
        RobustEstimator::new(RobustConfig::for_noise(camera().angular_sigma(NOISE_PX)));
    let (mut clean_err, mut robust_err, mut naive_err) = (Vec::new(), Vec::new(), Vec::new());
    let (mut missed, mut kept) = (0, 0);
    for _ in 0..60 {
        let data = scene(&mut rng, 60, 18, 0.0);
        // The clean estimate uses the 42 true matches only.
        let clean = linear.estimate(&data[18..], UnknownSet::Planar12).unwrap();
        clean_err.push(phi_error(&clean.tensor));
        naive_err.push(phi_error(
            &linear.estimate(&data, UnknownSet::Planar12).unwrap().tensor,
        ));
        let r = robust.estimate(&data, UnknownSet::Planar12).unwrap();
        robust_err.push(phi_error(&r.estimate.tensor));
        missed += (0..18).filter(|&k| r.inliers.contains(k)).count();
        kept += (18..60).filter(|&k| r.inliers.contains(k)).count();
    }
    let (clean, rob, naive) = (
        median(&mut clean_err),
        median(&mut robust_err),
        median(&mut naive_err),
    );
    eprintln!(
        "median phi error: clean {:.4} deg, robust {:.4} deg, naive {:.3} deg; \
         wrong matches accepted: {missed} of {}; true matches kept: {kept} of {}",
        clean.to_degrees(),
        rob.to_degrees(),
        naive.to_degrees(),
        60 * 18,
        60 * 42
    );
    assert!(rob <= 2.0 * clean, "robust {rob} vs clean {clean}");
    assert!(
        naive > 5.0 * clean,
        "the wrong matches should ruin a plain estimate"
    );
    assert!(
        missed * 50 < 60 * 18,
        "{missed} wrong matches accepted as inliers"
    );
    assert!(kept * 10 > 60 * 42 * 9, "only {kept} true matches kept");
}

#[test]
fn robust_virtual_tensor_rejects_wrong_matches() {
    let mut rng = SeededRng::new(77);
    let mut robust =
        RobustEstimator::new(RobustConfig::for_noise(camera().angular_sigma(NOISE_PX)));
    let (c1, c2) = l2_poses();
    let truth = TrifocalTensor::from_planar_poses(c1, c2, -9.5);
    let data = scene(&mut rng, 60, 18, -9.5);
    let r = robust.estimate(&data, UnknownSet::Virtual20).unwrap();
    assert!((0..18).all(|k| !r.inliers.contains(k)), "{:?}", r.inliers);
    assert!(r.inliers.len() >= 38);
    let t = r
        .estimate
        .tensor
        .normalised_by(trifocal_geometry::tensor::Element::T323)
        .unwrap();
    let truth = truth
        .normalised_by(trifocal_geometry::tensor::Element::T323)
        .unwrap();
    assert!(
        (t.t332() - truth.t332()).abs() < 0.02,
        "{} vs {}",
        t.t332(),
        truth.t332()
    );
}

#[test]
fn same_input_same_result() {
    let mut rng = SeededRng::new(5);
    let data = scene(&mut rng, 60, 18, 0.0);
    let mut robust = RobustEstimator::new(RobustConfig::default());
    let a = robust.estimate(&data, UnknownSet::Planar12).unwrap();
    let b = robust.estimate(&data, UnknownSet::Planar12).unwrap();
    assert_eq!(a, b);
}

#[test]
fn bad_input_is_a_clear_error() {
    let mut rng = SeededRng::new(6);
    let mut data = scene(&mut rng, 20, 0, 0.0);
    let mut robust = RobustEstimator::new(RobustConfig::default());
    assert!(matches!(
        robust.estimate(&data[..2], UnknownSet::Planar12),
        Err(EstimationError::TooFewTriplets {
            got: 2,
            need: 3,
            ..
        })
    ));
    data[9].target = DVec3::new(0.0, f64::NAN, 1.0);
    assert_eq!(
        robust.estimate(&data, UnknownSet::Planar12).unwrap_err(),
        EstimationError::InvalidBearing {
            index: 9,
            view: View::Target
        }
    );
    // Nothing but wrong matches: no consensus, not a garbage tensor.
    let mut rng = SeededRng::new(8);
    let garbage: Vec<_> = (0..40)
        .map(|_| {
            let mut r = || DVec3::new(rng.normal(), rng.normal(), rng.normal());
            BearingTriplet::new(r(), r(), r())
        })
        .collect();
    let mut strict = RobustEstimator::new(RobustConfig::for_noise(1e-4));
    assert!(matches!(
        strict.estimate(&garbage, UnknownSet::Planar12),
        Err(EstimationError::NoConsensus { .. })
    ));
}

/// A perspective camera near the end of a run from L3 sees mostly the wall ahead (one plane)
/// and a few points at other depths, which alone tell the tensor's solutions apart. Minimal
/// samples drawn from the wall, and the refits on their inliers, settle in a wrong tensor that
/// explains ~90 % of the triplets (measured on a run from rendered images: xi1 = -0.112 for
/// -0.159); the fit on every triplet is right, and the estimator must find it, and still reject
/// a few wrong matches close to the truth. Over 100 such scenes (tracker-like 0.1 px noise, the
/// run's 0.5 px threshold) xi1 is within 0.01 every time.
#[test]
fn a_scene_mostly_on_one_plane_keeps_the_points_that_tell_the_solutions_apart() {
    let camera = CameraModel::new(&Calibration::paper_perspective()).unwrap();
    let c1 = PlanarPose::new(-5.0, -13.0, 0.0);
    let c2 = PlanarPose::new(-0.05, -2.06, -6.35f64.to_radians());
    let tz = -13.12;
    let views = ThreeViews {
        tz,
        exact_target: true,
        ..ThreeViews::new(camera, c1, c2, 0.1)
    };
    let truth = TrifocalTensor::from_planar_poses(c1, c2, tz)
        .normalised_by(Element::T323)
        .unwrap();
    let config = RobustConfig::for_noise(camera.angular_sigma(0.5));
    let threshold = config.threshold_rad;
    let mut robust = RobustEstimator::new(config);
    let mut rng = SeededRng::new(271);
    let mut errors = Vec::new();
    let mut wrong_kept = 0;
    for _ in 0..100 {
        // The wall at y = 14 m, and the faces of blocks 6-12 m ahead.
        let mut points: Vec<DVec3> = (0..90)
            .map(|_| DVec3::new(rng.range(-9.0, 9.0), 14.0, rng.range(-0.5, 2.5)))
            .collect();
        points.extend((0..20).map(|_| {
            DVec3::new(
                rng.range(-6.0, 4.5),
                rng.range(5.5, 12.0),
                rng.range(-0.5, 1.5),
            )
        }));
        let (mut data, _) = views.observe_all(&mut rng, &points);
        // Five wrong matches close to the truth (their C2 bearing turned by twice the
        // threshold), near enough to pull a fit on all triplets towards them.
        let turn = 2.0 * threshold;
        for t in data.iter_mut().take(5) {
            let (s, c) = turn.sin_cos();
            t.c2 = DVec3::new(c * t.c2.x - s * t.c2.y, s * t.c2.x + c * t.c2.y, t.c2.z);
        }
        let r = robust.estimate(&data, UnknownSet::Virtual20).unwrap();
        wrong_kept += (0..5).filter(|&k| r.inliers.contains(k)).count();
        let t = r.estimate.tensor.normalised_by(Element::T323).unwrap();
        errors.push((t.t332() - truth.t332()).abs());
    }
    let worst = errors.iter().copied().fold(0.0, f64::max);
    let off = errors.iter().filter(|&&e| e > 0.01).count();
    eprintln!(
        "xi1 error: worst {worst:.4}, {off} of 100 beyond 0.01; {wrong_kept} of 500 wrong \
         matches kept"
    );
    assert_eq!(off, 0, "xi1 off by {worst} (truth {})", truth.t332());
    assert!(wrong_kept <= 10, "{wrong_kept} of 500 wrong matches kept");
}
