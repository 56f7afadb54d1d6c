//! Headings phi1, phi2 from a planar tensor: least squares against reference tensors, random
//! poses and noisy estimates, and the paper's eq. 6 shown failing where it must.

use std::f64::consts::PI;

use proptest::prelude::*;
use trifocal_geometry::angles::{
    AnglesError, angle_difference, paper_eq6_angles, planar_angles, planar_angles_fit,
};
use trifocal_geometry::estimate::{TensorEstimator, UnknownSet};
use trifocal_geometry::synthetic::SeededRng;
use trifocal_geometry::tensor::{Element, PlanarPose, TrifocalTensor};

mod support;
use support::{l2_poses, median, ring_points, tensor_cases, views};

/// Both headings within `tol` (wrapped differences).
fn assert_angles(name: &str, got: (f64, f64), want: (f64, f64), tol: f64) {
    let e1 = angle_difference(got.0, want.0);
    let e2 = angle_difference(got.1, want.1);
    assert!(
        e1.abs() < tol && e2.abs() < tol,
        "{name}: phi1 {} vs {} (err {e1:e}), phi2 {} vs {} (err {e2:e})",
        got.0,
        want.0,
        got.1,
        want.1
    );
}

#[test]
fn least_squares_recovers_reference_angles_in_any_scale() {
    for case in tensor_cases() {
        let t = TrifocalTensor::from_array(case.t);
        // The reference angles are the poses' headings.
        assert_eq!((case.phi1, case.phi2), (case.c1[2], case.c2[2]));
        let want = (case.phi1, case.phi2);
        let fit = planar_angles_fit(&t).unwrap();
        assert_angles(&case.name, (fit.angles.phi1, fit.angles.phi2), want, 1e-9);
        assert!(fit.relative_residual < 1e-12, "{}: {fit:?}", case.name);
        assert!(fit.unit_deviation() < 1e-12, "{}: {fit:?}", case.name);

        // Normalised by either candidate (when non-zero), and with a negative scale.
        for scaled in [
            t.normalised_by(Element::T313).ok(),
            t.normalised_by(Element::T323).ok(),
            Some(t.scaled(-3.7e-3)),
        ]
        .into_iter()
        .flatten()
        {
            let a = planar_angles(&scaled).unwrap();
            assert_angles(&case.name, (a.phi1, a.phi2), want, 1e-9);
        }
    }
}

#[test]
fn least_squares_recovers_angles_from_noise_free_estimates() {
    let mut estimator = TensorEstimator::new();
    for case in tensor_cases() {
        let triplets = case.triplets();
        // The virtual-height cases have the 8 extra elements of eq. 5; the angles only read the
        // planar ones, which do not depend on the height.
        let set = if case.virtual_height_m == 0.0 {
            UnknownSet::Planar12
        } else {
            UnknownSet::Virtual20
        };
        let est = estimator.estimate(&triplets, set).unwrap();
        let a = planar_angles(&est.tensor).unwrap();
        assert_angles(&case.name, (a.phi1, a.phi2), (case.phi1, case.phi2), 1e-9);
    }
}

#[test]
fn paper_eq6_loses_sign_and_quadrant() {
    for case in tensor_cases() {
        let t = TrifocalTensor::from_array(case.t);
        let eq6 = paper_eq6_angles(&t).expect("no reference case is perpendicular");
        let (phi1, phi2) = (case.phi1, case.phi2);
        let representable = phi1.abs() <= std::f64::consts::FRAC_PI_2 && phi2 >= 0.0;
        let e1 = angle_difference(eq6.phi1, phi1).abs();
        let e2 = angle_difference(eq6.phi2, phi2).abs();
        if representable {
            assert!(e1 < 1e-9 && e2 < 1e-9, "{}: eq. 6 {eq6:?}", case.name);
        } else {
            // arcsin folds phi1 into [-90, 90] deg (120 -> 60), arccos returns |phi2|.
            assert!(
                e1.max(e2) > 0.5,
                "{}: eq. 6 should fail, {eq6:?}",
                case.name
            );
        }
        match case.name.as_str() {
            // phi2 = -50 deg: arccos returns +50 deg.
            "case6" => {
                assert!(e1 < 1e-9);
                assert!((eq6.phi2 - phi2.abs()).abs() < 1e-9);
            }
            // phi1 = 120 deg -> 60 deg, phi2 = -100 deg -> +100 deg.
            "case7" => {
                assert!((eq6.phi1 - (std::f64::consts::PI - phi1)).abs() < 1e-9);
                assert!((eq6.phi2 - phi2.abs()).abs() < 1e-9);
            }
            _ => assert!(representable, "{}: expected eq. 6 to hold", case.name),
        }
    }
}

#[test]
fn perpendicular_translations_are_0_over_0_for_eq6_only() {
    // t1 = -Rz(phi1)^T C1 and t2 = -Rz(phi2)^T C2 perpendicular: C1 on the -y axis heading 0,
    // C2 on the +x axis heading 0.
    let c1 = PlanarPose::new(0.0, -6.0, 0.0);
    let c2 = PlanarPose::new(3.0, 0.0, 0.0);
    let t = TrifocalTensor::from_planar_poses(c1, c2, 0.0);
    assert_eq!(paper_eq6_angles(&t), None);
    let a = planar_angles(&t).unwrap();
    assert_angles("perpendicular", (a.phi1, a.phi2), (0.0, 0.0), 1e-12);

    // Rotated headings, still perpendicular translations.
    let c1 = PlanarPose::new(0.0, -6.0, 0.3);
    let (tx1, ty1) = c1.translation();
    let phi2 = -1.1;
    let c2 = PlanarPose::from_translation(-ty1, tx1, phi2);
    let t = TrifocalTensor::from_planar_poses(c1, c2, 0.0);
    assert_eq!(paper_eq6_angles(&t), None);
    let a = planar_angles(&t).unwrap();
    assert_angles(
        "perpendicular rotated",
        (a.phi1, a.phi2),
        (0.3, phi2),
        1e-12,
    );
}

#[test]
fn degenerate_and_non_finite_tensors_are_errors() {
    assert!(matches!(
        planar_angles(&TrifocalTensor::ZERO),
        Err(AnglesError::Degenerate { .. })
    ));
    // C2 at the target: t2 = 0.
    let t = TrifocalTensor::from_planar_poses(
        PlanarPose::new(1.0, -8.0, 0.2),
        PlanarPose::new(0.0, 0.0, 0.5),
        0.0,
    );
    let err = planar_angles(&t).unwrap_err();
    let AnglesError::Degenerate { t1_norm, t2_norm } = err else {
        panic!("{err:?}")
    };
    assert!(t1_norm > 0.1 && t2_norm == 0.0, "{err}");
    assert!(err.to_string().contains("rank-deficient"));
    // C1 at the target: t1 = 0.
    let t = TrifocalTensor::from_planar_poses(
        PlanarPose::new(0.0, 0.0, 0.2),
        PlanarPose::new(1.0, -8.0, 0.5),
        0.0,
    );
    assert!(matches!(
        planar_angles(&t),
        Err(AnglesError::Degenerate { .. })
    ));

    let mut flat = TrifocalTensor::from_planar_poses(
        PlanarPose::new(1.0, -8.0, 0.2),
        PlanarPose::new(1.0, -7.0, 0.2),
        0.0,
    )
    .to_flat();
    for bad in [f64::NAN, f64::INFINITY] {
        // T121 and T323 are read by both methods.
        for n in [Element::paper(1, 2, 1).flat(), Element::T323.flat()] {
            let mut f = flat;
            f[n] = bad;
            assert_eq!(
                planar_angles(&TrifocalTensor::from_flat(&f)),
                Err(AnglesError::NonFinite)
            );
            assert_eq!(paper_eq6_angles(&TrifocalTensor::from_flat(&f)), None);
        }
    }
    // Tiny but valid scales still work: the test is relative.
    flat.iter_mut().for_each(|v| *v *= 1e-200);
    let a = planar_angles(&TrifocalTensor::from_flat(&flat)).unwrap();
    assert_angles("tiny", (a.phi1, a.phi2), (0.2, 0.2), 1e-9);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn least_squares_recovers_random_poses(
        r1 in 0.5f64..30.0, a1 in -3.2f64..3.2, phi1 in -PI..PI,
        r2 in 0.5f64..30.0, a2 in -3.2f64..3.2, phi2 in -PI..PI,
        tz in prop_oneof![Just(0.0), -15.0f64..15.0],
        scale in prop_oneof![-1e3f64..-1e-3, 1e-3f64..1e3],
    ) {
        let c1 = PlanarPose::new(r1 * a1.cos(), r1 * a1.sin(), phi1);
        let c2 = PlanarPose::new(r2 * a2.cos(), r2 * a2.sin(), phi2);
        let t = TrifocalTensor::from_planar_poses(c1, c2, tz).scaled(scale);
        let fit = planar_angles_fit(&t).unwrap();
        prop_assert!(angle_difference(fit.angles.phi1, phi1).abs() < 1e-9, "{fit:?}");
        prop_assert!(angle_difference(fit.angles.phi2, phi2).abs() < 1e-9, "{fit:?}");
        prop_assert!(fit.unit_deviation() < 1e-9, "{fit:?}");
        // Eq. 6, where it is defined, agrees with sin phi1 and cos phi2 (all it can see).
        if let Some(eq6) = paper_eq6_angles(&t) {
            let (tx1, ty1) = c1.translation();
            let (tx2, ty2) = c2.translation();
            let cos_t1_t2 = (tx1 * tx2 + ty1 * ty2) / (r1 * r2);
            if cos_t1_t2.abs() > 1e-3 {
                prop_assert!((eq6.phi1.sin() - phi1.sin()).abs() < 1e-6);
                prop_assert!((eq6.phi2.cos() - phi2.cos()).abs() < 1e-6);
            }
        }
    }
}

/// 200 seeded trials of an L2-like start with 60 points and 0.5 px noise on every view (through
/// the hypercatadioptric model): the least-squares headings of the Planar12 estimate of T(0)
/// stay within a fraction of a degree.
#[test]
fn noisy_estimates_give_sub_degree_headings() {
    let (c1, c2) = l2_poses();
    let views = views(c1, c2);
    let mut estimator = TensorEstimator::new();
    let (mut err1, mut err2, mut unit_dev) = (Vec::new(), Vec::new(), Vec::new());
    let mut eq6_failures = 0;
    for trial in 0..200u64 {
        let mut rng = SeededRng::new(0x5eed_0000 + trial);
        let points = ring_points(&mut rng, 60);
        let (triplets, _) = views.observe_all(&mut rng, &points);
        assert!(
            triplets.len() >= 50,
            "trial {trial}: {} visible",
            triplets.len()
        );
        let est = estimator.estimate(&triplets, UnknownSet::Planar12).unwrap();
        let fit = planar_angles_fit(&est.tensor).unwrap();
        err1.push(angle_difference(fit.angles.phi1, c1.phi).abs().to_degrees());
        err2.push(angle_difference(fit.angles.phi2, c2.phi).abs().to_degrees());
        unit_dev.push(fit.unit_deviation());
        if paper_eq6_angles(&est.tensor).is_none() {
            eq6_failures += 1;
        }
    }
    let (m1, m2, mu) = (median(&mut err1), median(&mut err2), median(&mut unit_dev));
    let (max1, max2) = (err1[err1.len() - 1], err2[err2.len() - 1]);
    println!(
        "median |phi1 err| {m1:.4} deg (max {max1:.3}), median |phi2 err| {m2:.4} deg \
         (max {max2:.3}), median ||(c,s)| - 1| {mu:.2e}, eq. 6 undefined in {eq6_failures}/200"
    );
    assert!(m1 < 0.3 && m2 < 0.3, "median errors {m1} {m2} deg");
}
