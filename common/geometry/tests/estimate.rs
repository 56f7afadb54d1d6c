//! Analytic tensors, incidence and linear estimation against independently computed data
//! (`data/tensors.json`) and against the SVD of the full stacked system.

use glam::DVec3;
use proptest::prelude::*;
use trifocal_geometry::estimate::{
    BearingTriplet, EstimationError, MAX_TRIPLETS, TensorEstimator, UnknownSet, View,
    estimate_by_svd,
};
use trifocal_geometry::synthetic::{Layout, SeededRng, ThreeViews, random_points};
use trifocal_geometry::tensor::{PlanarPose, TrifocalTensor};

mod support;
use support::{exact_triplet, median, pose, tensor_cases, views};

/// Largest element difference after scaling both to unit norm with the same sign.
fn distance_up_to_scale(a: &TrifocalTensor, b: &TrifocalTensor) -> f64 {
    let (fa, fb) = (a.to_flat(), b.to_flat());
    let (na, nb) = (a.frobenius_norm(), b.frobenius_norm());
    let dot: f64 = fa.iter().zip(&fb).map(|(x, y)| x * y).sum();
    let s = dot.signum();
    fa.iter()
        .zip(&fb)
        .map(|(x, y)| (x / na - s * y / nb).abs())
        .fold(0.0, f64::max)
}

#[test]
fn analytic_tensor_matches_reference() {
    for c in tensor_cases() {
        let t = TrifocalTensor::from_planar_poses(pose(c.c1), pose(c.c2), c.virtual_height_m);
        let reference = TrifocalTensor::from_array(c.t);
        let scale = reference.frobenius_norm();
        for n in 0..27 {
            let (a, b) = (t.to_flat()[n], reference.to_flat()[n]);
            assert!(
                (a - b).abs() < 1e-12 * scale,
                "{}: element {n}: {a} vs {b}",
                c.name
            );
        }
    }
}

#[test]
fn planar_tensor_has_the_twelve_elements_of_eq4() {
    let t = TrifocalTensor::from_planar_poses(
        PlanarPose::new(4.77, -9.77, 0.698),
        PlanarPose::new(4.0, -9.0, 0.4),
        0.0,
    );
    let set = UnknownSet::Planar12.flat_indices();
    for (n, v) in t.to_flat().iter().enumerate() {
        assert_eq!(*v != 0.0, set.contains(&n), "element {n} = {v}");
    }
    let c1 = PlanarPose::new(4.77, -9.77, 0.698);
    let (tx1, ty1) = c1.translation();
    assert!((t.t313() + tx1).abs() < 1e-12 && (t.t323() + ty1).abs() < 1e-12);
    // With a virtual height exactly the 7 elements outside the 20-set are zero.
    let v = TrifocalTensor::from_planar_poses(c1, PlanarPose::new(4.0, -9.0, 0.4), 1.5);
    let set = UnknownSet::Virtual20.flat_indices();
    for (n, x) in v.to_flat().iter().enumerate() {
        assert_eq!(*x != 0.0, set.contains(&n), "element {n} = {x}");
    }
    assert!((v.t113() - 1.5 * 0.698f64.cos()).abs() < 1e-12);
}

#[test]
fn reference_bearings_satisfy_the_incidence_relation() {
    for c in tensor_cases() {
        let t = TrifocalTensor::from_array(c.t);
        for tr in c.triplets() {
            let r = t.incidence_residual(tr.target, tr.c1, tr.c2);
            assert!(r < 1e-12, "{}: residual {r}", c.name);
        }
        // The paper's eq. 3 as printed (C1 carrying index i) does not hold.
        let tr = c.triplets()[0];
        assert!(
            t.incidence_residual(tr.c1, tr.c2, tr.target) > 1e-6,
            "{}",
            c.name
        );
    }
}

#[test]
fn estimates_recover_reference_tensors() {
    let mut est = TensorEstimator::new();
    for c in tensor_cases() {
        let truth = TrifocalTensor::from_array(c.t);
        let triplets = c.triplets();
        let sets: &[UnknownSet] = if c.virtual_height_m == 0.0 {
            &[UnknownSet::Planar12, UnknownSet::Virtual20]
        } else {
            &[UnknownSet::Virtual20, UnknownSet::All27]
        };
        for &set in sets {
            let e = est.estimate(&triplets, set).unwrap();
            let d = distance_up_to_scale(&e.tensor, &truth);
            assert!(d < 1e-9, "{} {set:?}: {d}", c.name);
            assert!(
                e.rms_residual < 1e-9,
                "{} {set:?}: {}",
                c.name,
                e.rms_residual
            );
            assert!(
                e.singular_ratio < 1e-6,
                "{} {set:?}: {}",
                c.name,
                e.singular_ratio
            );
        }
    }
}

/// `n` noisy C1 and C2 bearings of ring points seen through the hypercatadioptric camera at
/// 0.5 px, with the exact target bearings at height `tz`.
fn noisy_scene(
    rng: &mut SeededRng,
    n: usize,
    c1: PlanarPose,
    c2: PlanarPose,
    tz: f64,
) -> Vec<BearingTriplet> {
    let views = ThreeViews {
        tz,
        exact_target: true,
        ..views(c1, c2)
    };
    views.scene(rng, n, Layout::PAPER_RING)
}

#[test]
fn fast_path_equals_svd_of_the_full_system() {
    let mut est = TensorEstimator::new();
    let mut rng = SeededRng::new(11);
    let c1 = PlanarPose::new(4.0, -9.0, 0.7);
    let c2 = PlanarPose::new(3.3, -8.2, 0.6);
    for (set, tz) in [
        (UnknownSet::Planar12, 0.0),
        (UnknownSet::Virtual20, -9.5),
        (UnknownSet::All27, -9.5),
    ] {
        for n in [set.minimal_triplets() + 2, 20, 60, MAX_TRIPLETS] {
            let triplets = noisy_scene(&mut rng, n, c1, c2, tz);
            let fast = est.estimate(&triplets, set).unwrap();
            let svd = estimate_by_svd(&triplets, set).unwrap();
            let d = distance_up_to_scale(&fast.tensor, &svd.tensor);
            assert!(d < 1e-9, "{set:?} N={n}: {d}");
            assert!(
                (fast.rms_residual - svd.rms_residual).abs() <= 1e-6 * svd.rms_residual,
                "{set:?} N={n}: rms {} vs {}",
                fast.rms_residual,
                svd.rms_residual
            );
            assert!(
                (fast.singular_ratio - svd.singular_ratio).abs() <= 0.05 * svd.singular_ratio,
                "{set:?} N={n}: ratio {} vs {}",
                fast.singular_ratio,
                svd.singular_ratio
            );
            // Same tensor, same deterministic sign.
            assert_eq!(
                fast.tensor.to_flat().map(f64::signum),
                svd.tensor.to_flat().map(f64::signum)
            );
        }
    }
}

#[test]
fn the_estimator_reuses_its_workspace_across_calls() {
    let mut est = TensorEstimator::new();
    let mut rng = SeededRng::new(3);
    let a = noisy_scene(
        &mut rng,
        60,
        PlanarPose::new(0.0, -11.0, 0.0),
        PlanarPose::new(0.0, -10.0, 0.0),
        0.0,
    );
    let b = noisy_scene(
        &mut rng,
        20,
        PlanarPose::new(-5.0, -13.0, 0.0),
        PlanarPose::new(-5.0, -12.0, 0.0),
        0.0,
    );
    let first = est.estimate(&a, UnknownSet::Planar12).unwrap();
    let _ = est.estimate(&b, UnknownSet::Planar12).unwrap();
    assert_eq!(est.estimate(&a, UnknownSet::Planar12).unwrap(), first);
}

#[test]
fn planar_unknowns_beat_the_general_tensor_on_coplanar_views() {
    // METHOD.md 3.1: at 0.5 px the 12-unknown T(0) is several times more accurate than the
    // 27-unknown estimate.
    let mut est = TensorEstimator::new();
    let mut rng = SeededRng::new(5);
    let c1 = PlanarPose::new(4.0, -9.0, 0.7);
    let c2 = c1.ahead(1.0);
    let truth = TrifocalTensor::from_planar_poses(c1, c2, 0.0);
    let (mut e12, mut e27) = (Vec::new(), Vec::new());
    for _ in 0..40 {
        let triplets = noisy_scene(&mut rng, 50, c1, c2, 0.0);
        e12.push(distance_up_to_scale(
            &est.estimate(&triplets, UnknownSet::Planar12)
                .unwrap()
                .tensor,
            &truth,
        ));
        e27.push(distance_up_to_scale(
            &est.estimate(&triplets, UnknownSet::All27).unwrap().tensor,
            &truth,
        ));
    }
    let (m12, m27) = (median(&mut e12), median(&mut e27));
    assert!(
        m12 * 2.0 < m27,
        "median errors: 12 unknowns {m12}, 27 unknowns {m27}"
    );
}

#[test]
fn too_few_triplets_is_an_error() {
    let mut est = TensorEstimator::new();
    let c = &tensor_cases()[1];
    let triplets = c.triplets();
    for set in [
        UnknownSet::Planar12,
        UnknownSet::Virtual20,
        UnknownSet::All27,
    ] {
        let need = set.minimal_triplets();
        let err = est.estimate(&triplets[..need - 1], set).unwrap_err();
        assert_eq!(
            err,
            EstimationError::TooFewTriplets {
                got: need - 1,
                need,
                unknowns: set.unknowns()
            }
        );
        assert!(err.to_string().contains("too few"), "{err}");
        assert!(
            est.estimate(&triplets[..need], set).is_ok(),
            "{set:?} minimal sample"
        );
    }
    assert_eq!(
        [
            UnknownSet::Planar12,
            UnknownSet::Virtual20,
            UnknownSet::All27
        ]
        .map(UnknownSet::minimal_triplets),
        [3, 5, 7]
    );
}

#[test]
fn bad_bearings_are_named() {
    let mut est = TensorEstimator::new();
    let mut triplets = tensor_cases()[0].triplets();
    triplets[4].c1 = DVec3::new(f64::NAN, 0.0, 1.0);
    let err = est.estimate(&triplets, UnknownSet::Planar12).unwrap_err();
    assert_eq!(
        err,
        EstimationError::InvalidBearing {
            index: 4,
            view: View::C1
        }
    );
    assert_eq!(
        err.to_string(),
        "triplet 4: the C1 bearing is zero-length or not finite"
    );
    triplets[4].c1 = DVec3::ZERO;
    assert!(matches!(
        est.estimate(&triplets, UnknownSet::Planar12),
        Err(EstimationError::InvalidBearing { index: 4, .. })
    ));
    triplets[4] = triplets[5];
    triplets[7].target = DVec3::splat(f64::INFINITY);
    assert_eq!(
        est.estimate(&triplets, UnknownSet::Planar12).unwrap_err(),
        EstimationError::InvalidBearing {
            index: 7,
            view: View::Target
        }
    );
}

#[test]
fn duplicate_points_are_a_clear_error() {
    let mut est = TensorEstimator::new();
    let triplets = tensor_cases()[1].triplets();
    // Three triplets, two of them the same point: only two distinct, three needed.
    let dup = [triplets[0], triplets[1], triplets[1]];
    let err = est.estimate(&dup, UnknownSet::Planar12).unwrap_err();
    assert_eq!(
        err,
        EstimationError::Degenerate {
            got: 3,
            distinct: 2,
            need: 3
        }
    );
    assert!(err.to_string().contains("only 2 distinct of 3"), "{err}");
    // The same point repeated with enough distinct others is fine (it only weighs more).
    let mut more = triplets.clone();
    more.push(triplets[0]);
    assert!(est.estimate(&more, UnknownSet::Planar12).is_ok());
}

#[test]
fn distinct_but_numerically_degenerate_triplets_are_not_called_too_few() {
    // One point seen 20 times, each time a hair apart (a virtual camera far above the scene
    // sees every point like this): every triplet distinct, together no tensor.
    let mut est = TensorEstimator::new();
    let t = tensor_cases()[1].triplets()[0];
    let near: Vec<BearingTriplet> = (0..20)
        .map(|k| {
            let e = k as f64 * 1e-13;
            BearingTriplet::new(
                t.target + DVec3::new(e, -e, 0.0),
                t.c1,
                t.c2 + DVec3::splat(e),
            )
        })
        .collect();
    let err = est.estimate(&near, UnknownSet::Virtual20).unwrap_err();
    let EstimationError::Degenerate {
        got,
        distinct,
        need,
    } = err
    else {
        panic!("{err}");
    };
    assert_eq!((got, distinct), (20, 20));
    assert!(distinct >= need);
    let text = err.to_string();
    assert!(!text.contains("only 20 distinct of 20"), "{text}");
    assert!(
        text.contains(
            "20 triplets, 20 of them distinct, 5 needed: distinct but numerically degenerate"
        ),
        "{text}"
    );
}

#[test]
fn capacity_is_enforced() {
    let mut est = TensorEstimator::new();
    let t = tensor_cases()[0].triplets();
    let many: Vec<_> = t.iter().cycle().take(MAX_TRIPLETS + 3).copied().collect();
    assert_eq!(
        est.estimate(&many, UnknownSet::Planar12).unwrap_err(),
        EstimationError::TooManyTriplets {
            got: MAX_TRIPLETS + 3,
            capacity: MAX_TRIPLETS
        }
    );
}

fn arb_pose() -> impl Strategy<Value = PlanarPose> {
    (-15.0..15.0f64, -15.0..15.0f64, -3.1..3.1f64).prop_map(|(x, y, p)| PlanarPose::new(x, y, p))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Noise-free: every unknown set recovers the analytic tensor to ~1e-9.
    #[test]
    fn noise_free_estimates_are_exact(
        c1 in arb_pose(), c2 in arb_pose(), tz in prop_oneof![Just(0.0), -12.0..-0.5f64, 0.5..12.0f64],
        seed in any::<u64>(), n in 12usize..80,
    ) {
        prop_assume!((c1.x - c2.x).hypot(c1.y - c2.y) > 0.3);
        prop_assume!(c1.x.hypot(c1.y) > 0.3 && c2.x.hypot(c2.y) > 0.3);
        let mut rng = SeededRng::new(seed);
        let pts = random_points(&mut rng, n, Layout::Ring { r_min: 20.0, r_max: 40.0 }, (-3.0, 6.0));
        let triplets: Vec<_> = pts.iter().map(|&p| exact_triplet(c1, c2, tz, p)).collect();
        let truth = TrifocalTensor::from_planar_poses(c1, c2, tz);
        let mut est = TensorEstimator::new();
        let sets: &[UnknownSet] = if tz == 0.0 { &[UnknownSet::Planar12] } else { &[UnknownSet::Virtual20, UnknownSet::All27] };
        for &set in sets {
            let e = est.estimate(&triplets, set).unwrap();
            let d = distance_up_to_scale(&e.tensor, &truth);
            prop_assert!(d < 1e-8, "{:?}: {}", set, d);
        }
    }
}
