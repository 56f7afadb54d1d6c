//! The virtual target at t = 0 against independently computed reference data (every
//! intermediate, both transfer sources), the wrong source/tensor mix, error handling, the control
//! outputs, and the noise statistics that make the robust source the default.

use proptest::prelude::*;
use serde::Deserialize;
use trifocal_geometry::DVec3;
use trifocal_geometry::estimate::{BearingTriplet, TensorEstimator, UnknownSet, View};
use trifocal_geometry::synthetic::{SeededRng, bearing};
use trifocal_geometry::tensor::{Element, PlanarPose, Transfer, TrifocalTensor};
use trifocal_geometry::virtual_target::{
    InvalidBearing, TransferSource, VirtualTarget, VirtualTargetConfig, VirtualTargetError, outputs,
};

mod support;
use support::{median, pose, ring_points, triplets_from, views};
use trifocal_geometry::tensor::line_angle;

#[derive(Deserialize)]
struct VirtualTargetFile {
    #[allow(dead_code)]
    about: String,
    cases: Vec<Case>,
}

type Tensor = [[[f64; 3]; 3]; 3];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Case {
    case: String,
    d0_m: f64,
    alpha: f64,
    xi1_0: f64,
    xi2_0: f64,
    psi_0: f64,
    c1: [f64; 3],
    c2_0: [f64; 3],
    points_world: Vec<[f64; 3]>,
    bearings_target: Vec<[f64; 3]>,
    bearings_c1: Vec<[f64; 3]>,
    bearings_c2_0: Vec<[f64; 3]>,
    normaliser: String,
    #[serde(rename = "T0_normalised")]
    t0_normalised: Tensor,
    phi1: f64,
    phi2_0: f64,
    tz_normalised: f64,
    virtual_height_m: f64,
    #[serde(rename = "Tbar0_normalised")]
    tbar0_normalised: Tensor,
    #[serde(rename = "Tbar_c1_c3_normalised")]
    tbar_c1_c3_normalised: Tensor,
    virtual_bearings: Vec<[f64; 3]>,
}

impl Case {
    fn triplets(&self) -> Vec<BearingTriplet> {
        triplets_from(
            &self.bearings_target,
            &self.bearings_c1,
            &self.bearings_c2_0,
        )
    }
}

fn cases() -> Vec<Case> {
    let file: VirtualTargetFile = serde_json::from_str(include_str!("data/virtual_target.json"))
        .expect("virtual_target.json parses");
    let names: Vec<&str> = file.cases.iter().map(|c| c.case.as_str()).collect();
    assert_eq!(names, ["L1", "L2", "L3", "T313case"]);
    file.cases
}

fn max_tensor_difference(a: &TrifocalTensor, b: &Tensor) -> f64 {
    let b = TrifocalTensor::from_array(*b);
    a.to_flat()
        .iter()
        .zip(b.to_flat())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn build(
    triplets: &[BearingTriplet],
    d0: f64,
    cfg: &VirtualTargetConfig,
) -> Result<VirtualTarget, VirtualTargetError> {
    let estimate = TensorEstimator::new()
        .estimate(triplets, UnknownSet::Planar12)
        .expect("T(0) estimates");
    VirtualTarget::from_tensor(&estimate.tensor, d0, cfg)
}

fn assert_close(case: &str, what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{case}: {what} = {got} (want {want}, diff {:e})",
        got - want
    );
}

#[test]
fn reference_cases_reproduce_every_intermediate_for_both_sources() {
    for case in cases() {
        let name = case.case.as_str();
        let triplets = case.triplets();
        for source in [
            TransferSource::InitialTarget,
            TransferSource::InitialCurrent,
        ] {
            let cfg = VirtualTargetConfig {
                tz_norm: case.tz_normalised,
                source,
            };
            let vt = build(&triplets, case.d0_m, &cfg).unwrap();
            assert_eq!(vt.normaliser, Element::parse(&case.normaliser).unwrap());
            assert_eq!(vt.normaliser.to_string(), case.normaliser);
            assert_eq!(vt.source, source);
            let d = max_tensor_difference(&vt.t0, &case.t0_normalised);
            assert!(d < 1e-9, "{name}: T0 differs by {d:e}");
            assert_close(name, "phi1", vt.phi1, case.phi1, 1e-9);
            assert_close(name, "phi2_0", vt.phi2_0, case.phi2_0, 1e-9);
            assert!(vt.angle_fit.relative_residual < 1e-9, "{:?}", vt.angle_fit);
            assert!(vt.angle_fit.unit_deviation() < 1e-9, "{:?}", vt.angle_fit);
            assert_close(name, "alpha", vt.alpha, case.alpha, 1e-9);
            assert!(
                vt.move_angle_error < 1e-9,
                "{name}: {}",
                vt.move_angle_error
            );
            assert_eq!(vt.tz_norm, case.tz_normalised);
            assert_close(
                name,
                "virtual_height_m",
                vt.virtual_height_m,
                case.virtual_height_m,
                1e-7,
            );
            let d = max_tensor_difference(&vt.tbar0, &case.tbar0_normalised);
            assert!(d < 1e-9, "{name}: Tbar0 differs by {d:e}");
            let d = max_tensor_difference(&vt.tbar_c1_c3, &case.tbar_c1_c3_normalised);
            assert!(d < 1e-9, "{name}: Tbar_c1_c3 differs by {d:e}");
            assert_close(name, "xi1_0", vt.xi1_0, case.xi1_0, 1e-9);
            assert_close(name, "xi2_0", vt.xi2_0, case.xi2_0, 1e-9);
            assert_close(name, "psi_0", vt.psi_0, case.psi_0, 1e-9);

            // The metric values behind them: alpha = 1/T_N, xi1 = alpha (x sin phi - y cos phi).
            let (c1, c2) = (pose(case.c1), pose(case.c2_0));
            let (tx1, ty1) = c1.translation();
            let t_n = if vt.normaliser == Element::T313 {
                -tx1
            } else {
                -ty1
            };
            assert_close(name, "alpha = 1/T_N", vt.alpha, 1.0 / t_n, 1e-9);
            let (s, c) = c2.phi.sin_cos();
            assert_close(
                name,
                "xi1_0 metric",
                vt.xi1_0,
                vt.alpha * (c2.x * s - c2.y * c),
                1e-9,
            );
            assert_close(
                name,
                "psi_0 = atan(x/y)",
                vt.psi_0,
                (c2.x / c2.y).atan(),
                1e-9,
            );

            let mut out = vec![
                Transfer {
                    bearing: DVec3::ZERO,
                    ambiguity: f64::NAN
                };
                triplets.len()
            ];
            vt.transfer_all(&triplets, &mut out).unwrap();
            for (n, (t, want)) in out.iter().zip(&case.virtual_bearings).enumerate() {
                let err = line_angle(t.bearing, DVec3::from_array(*want));
                assert!(err < 1e-6, "{name} {source:?} point {n}: {err:e} rad");
                assert!((t.bearing.length() - 1.0).abs() < 1e-12);
                assert!(t.ambiguity < 1e-6, "{name} point {n}: {t:?}");
                // The single-point call agrees with the batch.
                assert_eq!(vt.transfer(&triplets[n]).unwrap(), *t);
            }
        }
    }
}

#[test]
fn any_scale_and_sign_of_t0_gives_the_same_virtual_target() {
    let case = &cases()[1];
    let triplets = case.triplets();
    let est = TensorEstimator::new()
        .estimate(&triplets, UnknownSet::Planar12)
        .unwrap();
    let cfg = VirtualTargetConfig::default();
    let reference = VirtualTarget::from_tensor(&est.tensor, case.d0_m, &cfg).unwrap();
    for s in [-1.0, 1e-6, -4.2e5] {
        let vt = VirtualTarget::from_tensor(&est.tensor.scaled(s), case.d0_m, &cfg).unwrap();
        assert!(max_tensor_difference(&vt.tbar_c1_c3, reference.tbar_c1_c3.as_array()) < 1e-12);
        assert!(max_tensor_difference(&vt.tbar0, reference.tbar0.as_array()) < 1e-12);
        assert!((vt.alpha - reference.alpha).abs() < 1e-12);
    }
}

/// tz_norm only moves the virtual camera (to tz_norm / alpha): the transfers still give the
/// exact bearings of the camera at that height.
#[test]
fn tz_norm_sets_the_virtual_height() {
    let case = &cases()[1];
    let triplets = case.triplets();
    for tz_norm in [-2.0, 0.25, 3.0] {
        for source in [
            TransferSource::InitialTarget,
            TransferSource::InitialCurrent,
        ] {
            let cfg = VirtualTargetConfig { tz_norm, source };
            let vt = build(&triplets, case.d0_m, &cfg).unwrap();
            let height = tz_norm * case.virtual_height_m / case.tz_normalised;
            assert_close(&case.case, "height", vt.virtual_height_m, height, 1e-7);
            let origin = PlanarPose::new(0.0, 0.0, 0.0);
            for (t, p) in triplets.iter().zip(&case.points_world) {
                let want = bearing(origin, height, DVec3::from_array(*p)).unwrap();
                let got = vt.transfer(t).unwrap().bearing;
                assert!(line_angle(got, want) < 1e-6, "tz_norm {tz_norm} {source:?}");
            }
            // The tz-elements of Tbar(0) are tz_norm, and the outputs read them back.
            assert_close(
                &case.case,
                "T223",
                vt.tbar0.t223(),
                tz_norm * vt.phi1.cos(),
                1e-12,
            );
            let out = outputs(&vt.tbar0, tz_norm);
            assert_close(&case.case, "phi", out.phi, vt.phi2_0, 1e-9);
            assert_close(&case.case, "psi", out.psi, vt.psi_0, 1e-9);
        }
    }
}

/// Transferring (p, p'') with Tbar(0), the tensor of (C3bar, C1, C2(0)), puts the target
/// bearing in the slot of the current view: the result is simply wrong.
#[test]
fn transferring_initial_and_target_with_tbar0_is_wrong() {
    for case in cases() {
        let vt = build(&case.triplets(), case.d0_m, &VirtualTargetConfig::default()).unwrap();
        let mut errors: Vec<f64> = case
            .triplets()
            .iter()
            .zip(&case.virtual_bearings)
            .map(|(t, want)| {
                let wrong = vt.tbar0.transfer_to_target(t.c1, t.target);
                line_angle(wrong.bearing, DVec3::from_array(*want)).to_degrees()
            })
            .collect();
        let m = median(&mut errors);
        println!("{}: wrong mix median error {m:.1} deg", case.case);
        assert!(m > 20.0, "{}: median {m} deg", case.case);
    }
}

#[test]
fn bad_inputs_are_clear_errors() {
    let case = &cases()[1];
    let triplets = case.triplets();
    let t0 = TensorEstimator::new()
        .estimate(&triplets, UnknownSet::Planar12)
        .unwrap()
        .tensor;
    let cfg = VirtualTargetConfig::default();
    for d0 in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let err = VirtualTarget::from_tensor(&t0, d0, &cfg).unwrap_err();
        assert!(matches!(err, VirtualTargetError::BadDistance(_)), "{err}");
        assert!(err.to_string().contains("d0"));
    }
    for tz_norm in [0.0, f64::NAN, f64::NEG_INFINITY] {
        let cfg = VirtualTargetConfig {
            tz_norm,
            ..Default::default()
        };
        let err = VirtualTarget::from_tensor(&t0, 1.0, &cfg).unwrap_err();
        assert!(matches!(err, VirtualTargetError::BadTzNorm(_)), "{err}");
    }

    // C1 at the target: T313 = T323 = 0.
    let at_target = TrifocalTensor::from_planar_poses(
        PlanarPose::new(0.0, 0.0, 0.3),
        PlanarPose::new(-0.3, 1.0, 0.3),
        0.0,
    );
    let err = VirtualTarget::from_tensor(&at_target, 1.0, &cfg).unwrap_err();
    assert!(
        matches!(err, VirtualTargetError::NoNormaliser { .. }),
        "{err}"
    );
    for (element, value) in [
        (Element::T323, f64::NAN),
        (Element::paper(1, 2, 1), f64::INFINITY),
        (Element::paper(1, 3, 3), f64::NAN),
    ] {
        let mut flat = t0.to_flat();
        flat[element.flat()] = value;
        let err =
            VirtualTarget::from_tensor(&TrifocalTensor::from_flat(&flat), 1.0, &cfg).unwrap_err();
        match err {
            VirtualTargetError::NonFiniteTensor { element: e, .. } => assert_eq!(e, element),
            _ => panic!("{err}"),
        }
        assert!(err.to_string().contains(&element.to_string()), "{err}");
    }

    // C2(0) at the target: the angles are undetermined.
    let c1 = PlanarPose::new(0.0, -1.0, 0.0);
    let c2_at_target = TrifocalTensor::from_planar_poses(c1, PlanarPose::new(0.0, 0.0, 0.0), 0.0);
    let err = VirtualTarget::from_tensor(&c2_at_target, 1.0, &cfg).unwrap_err();
    assert!(matches!(err, VirtualTargetError::Angles(_)), "{err}");

    // No move (C2(0) = C1): alpha = 0.
    let c1 = pose(case.c1);
    let no_move = TrifocalTensor::from_planar_poses(c1, c1, 0.0);
    let err = VirtualTarget::from_tensor(&no_move, 1.0, &cfg).unwrap_err();
    assert!(matches!(err, VirtualTargetError::BadAlpha(_)), "{err}");

    // A sideways move (the tensor saw no forward motion) is rejected: alpha's sign would be
    // noise.
    let sideways = PlanarPose::new(c1.x + c1.phi.cos(), c1.y + c1.phi.sin(), c1.phi);
    let t = TrifocalTensor::from_planar_poses(c1, sideways, 0.0);
    let err = VirtualTarget::from_tensor(&t, 1.0, &cfg).unwrap_err();
    assert!(
        matches!(
            err,
            VirtualTargetError::BadAlpha(_) | VirtualTargetError::MoveNotAlongHeading { .. }
        ),
        "{err}"
    );
    // A diagonal one, 60 deg off the heading.
    let (s60, c60) = (c1.phi + 60f64.to_radians()).sin_cos();
    let diagonal = PlanarPose::new(c1.x - s60, c1.y + c60, c1.phi);
    let t = TrifocalTensor::from_planar_poses(c1, diagonal, 0.0);
    let err = VirtualTarget::from_tensor(&t, 1.0, &cfg).unwrap_err();
    let VirtualTargetError::MoveNotAlongHeading { angle_deg } = err else {
        panic!("{err}")
    };
    assert!((angle_deg - 60.0).abs() < 1e-6, "{err}");
    // 30 deg off still builds, and says so.
    let (s30, c30) = (c1.phi - 30f64.to_radians()).sin_cos();
    let skewed = PlanarPose::new(c1.x - s30, c1.y + c30, c1.phi);
    let t = TrifocalTensor::from_planar_poses(c1, skewed, 0.0);
    let vt = VirtualTarget::from_tensor(&t, 1.0, &cfg).unwrap();
    assert!((vt.move_angle_error.to_degrees() - 30.0).abs() < 1e-6);

    let vt = VirtualTarget::from_tensor(&t0, case.d0_m, &cfg).unwrap();
    let mut short = vec![
        Transfer {
            bearing: DVec3::ZERO,
            ambiguity: 0.0
        };
        triplets.len() - 1
    ];
    let err = vt.transfer_all(&triplets, &mut short).unwrap_err();
    assert_eq!(
        err,
        VirtualTargetError::OutputLength {
            got: triplets.len() - 1,
            need: triplets.len()
        }
    );
    let mut bad = triplets.clone();
    bad[3].target = DVec3::ZERO;
    bad[5].c1 = DVec3::new(f64::NAN, 0.0, 1.0);
    let mut out = vec![
        Transfer {
            bearing: DVec3::ZERO,
            ambiguity: 0.0
        };
        bad.len()
    ];
    let err = vt.transfer_all(&bad, &mut out).unwrap_err();
    assert_eq!(
        err,
        VirtualTargetError::InvalidBearing {
            index: 3,
            view: View::Target
        }
    );
    assert!(err.to_string().contains("triplet 3"), "{err}");
    assert_eq!(vt.transfer(&bad[5]).unwrap_err(), InvalidBearing(View::C1));
    // The paper's source does not read the target bearing, so triplet 3 is fine for it.
    assert!(
        vt.transfer_with(TransferSource::InitialCurrent, &bad[3])
            .is_ok()
    );
    let err = vt
        .transfer_all_with(TransferSource::InitialCurrent, &bad, &mut out)
        .unwrap_err();
    assert_eq!(
        err,
        VirtualTargetError::InvalidBearing {
            index: 5,
            view: View::C1
        }
    );
}

proptest! {
    /// The outputs of an exact virtual-target tensor are the pose's: xi1 = alpha (x sin phi -
    /// y cos phi), xi2 = -tan phi, phi over the full circle, psi = atan(x/y).
    #[test]
    fn outputs_match_the_pose(
        x1 in -10.0f64..10.0, y1 in -15.0f64..-3.0, phi1 in -1.0f64..1.0,
        x in -8.0f64..8.0, y in -15.0f64..-0.5, phi in -3.1f64..3.1,
        tz_norm in prop_oneof![-3.0f64..-0.1, 0.1f64..3.0],
    ) {
        let c1 = PlanarPose::new(x1, y1, phi1);
        let c2 = PlanarPose::new(x, y, phi);
        let (tx1, ty1) = c1.translation();
        let (normaliser, t_n) = if tx1.abs() > ty1.abs() {
            (Element::T313, -tx1)
        } else {
            (Element::T323, -ty1)
        };
        // Normalising puts tz / T_N into the tz-elements, so choose the metric tz that makes
        // them tz_norm.
        let tbar = TrifocalTensor::from_planar_poses(c1, c2, tz_norm * t_n)
            .normalised_by(normaliser)
            .unwrap();
        let alpha = 1.0 / t_n;
        let out = outputs(&tbar, tz_norm);
        let (s, c) = phi.sin_cos();
        prop_assert!((out.xi1 - alpha * (x * s - y * c)).abs() < 1e-9);
        prop_assert!((out.xi2 + phi.tan()).abs() < 1e-6 * (1.0 + phi.tan().powi(2)));
        prop_assert!((out.phi - phi).abs() < 1e-9);
        prop_assert!((out.psi - (x / y).atan()).abs() < 1e-9);
        prop_assert!((out.t2_norm - alpha.abs() * x.hypot(y)).abs() < 1e-9);
    }
}

/// 50 seeded trials per reference start (200 in all), 60 points in a ring 4-22 m at 0.5 px: the
/// robust source's virtual bearings are much closer to the true virtual camera's than the
/// paper's.
#[test]
fn robust_source_is_at_least_5x_more_accurate_under_noise() {
    let target = PlanarPose::new(0.0, 0.0, 0.0);
    let mut estimator = TensorEstimator::new();
    let (mut all_robust, mut all_paper) = (Vec::new(), Vec::new());
    let mut max_move_angle = 0.0f64;
    for (n, case) in cases().iter().enumerate() {
        let views = views(pose(case.c1), pose(case.c2_0));
        let (mut robust, mut paper, mut heights) = (Vec::new(), Vec::new(), Vec::new());
        for trial in 0..50u64 {
            let mut rng = SeededRng::new(0x7a49_e700 + 1000 * n as u64 + trial);
            let points = ring_points(&mut rng, 60);
            let (triplets, visible) = views.observe_all(&mut rng, &points);
            assert!(triplets.len() >= 50, "{} trial {trial}", case.case);
            let t0 = estimator
                .estimate(&triplets, UnknownSet::Planar12)
                .unwrap()
                .tensor;
            let vt = VirtualTarget::from_tensor(&t0, case.d0_m, &VirtualTargetConfig::default())
                .unwrap();
            heights.push(vt.virtual_height_m);
            max_move_angle = max_move_angle.max(vt.move_angle_error);
            for (t, &p) in triplets.iter().zip(&visible) {
                // The truth: the virtual camera of the noise-free run.
                let truth = bearing(target, case.virtual_height_m, p).unwrap();
                let r = vt.transfer_with(TransferSource::InitialTarget, t).unwrap();
                let q = vt.transfer_with(TransferSource::InitialCurrent, t).unwrap();
                robust.push(line_angle(r.bearing, truth).to_degrees());
                paper.push(line_angle(q.bearing, truth).to_degrees());
            }
        }
        let (mr, mp) = (median(&mut robust), median(&mut paper));
        let mh = median(&mut heights);
        println!(
            "{}: median virtual-bearing error robust {mr:.4} deg, paper {mp:.4} deg \
             (ratio {:.1}); median virtual height {mh:.3} m (true {:.3})",
            case.case,
            mp / mr,
            case.virtual_height_m
        );
        all_robust.extend(robust);
        all_paper.extend(paper);
    }
    let (mr, mp) = (median(&mut all_robust), median(&mut all_paper));
    println!(
        "all: robust {mr:.4} deg, paper {mp:.4} deg, ratio {:.1}; largest move angle error \
         {:.2} deg",
        mp / mr,
        max_move_angle.to_degrees()
    );
    // The tensor sees the 1 m move nearly along the heading even at 0.5 px.
    assert!(max_move_angle < 10f64.to_radians());
    assert!(5.0 * mr <= mp, "robust {mr} deg vs paper {mp} deg");
}

/// At the goal psi = atan(x/y) is 0/0: the outputs give 0 there (what the end fade gives xi2d),
/// not NaN, so a law that lands on the goal exactly does not fault; next to it psi is atan(x/y).
#[test]
fn psi_is_zero_exactly_at_the_goal_and_atan_x_over_y_beside_it() {
    let c1 = PlanarPose::new(-5.0, -13.0, 0.0);
    for phi in [0.0, 0.3, -1.2] {
        let at_goal = TrifocalTensor::from_planar_poses(c1, PlanarPose::new(0.0, 0.0, phi), 1.0);
        let out = outputs(&at_goal, 1.0);
        assert_eq!(out.psi, 0.0, "phi {phi}");
        assert!((out.phi - phi).abs() < 1e-12);
        let (x, y) = (1e-6, -3e-6);
        let beside = TrifocalTensor::from_planar_poses(c1, PlanarPose::new(x, y, phi), 1.0);
        let psi = outputs(&beside, 1.0).psi;
        assert!((psi - (x / y).atan()).abs() < 1e-9, "phi {phi}: {psi}");
    }
}
