//! Camera models against reference data (OpenCV omnidir), round trips, visibility and
//! calibration validation.

use std::path::Path;

use proptest::prelude::*;
use serde::Deserialize;
use trifocal_geometry::camera::{Calibration, CalibrationError, Camera, Distortion, ModelKind};
use trifocal_geometry::{DVec2, DVec3};

/// Pixel agreement required against reference data and in round trips.
const PX_TOL: f64 = 1e-9;
/// Per-component agreement of unit bearings.
const BEARING_TOL: f64 = 1e-9;

#[derive(Deserialize)]
struct CamerasFile {
    #[allow(dead_code)]
    about: String,
    cameras: Vec<RefCamera>,
}

#[derive(Deserialize)]
struct RefCamera {
    name: String,
    model: ModelKind,
    zeta: Option<f64>,
    f_px: f64,
    cx: f64,
    cy: f64,
    width: u32,
    height: u32,
    bearings: Vec<[f64; 3]>,
    pixels: Vec<[f64; 2]>,
    not_visible: Vec<[f64; 3]>,
}

impl RefCamera {
    fn calibration(&self) -> Calibration {
        Calibration {
            model: self.model,
            zeta: self.zeta,
            f_px: self.f_px,
            fy_px: None,
            skew_px: 0.0,
            cx: self.cx,
            cy: self.cy,
            width: self.width,
            height: self.height,
            distortion: Distortion::None,
        }
    }
}

#[derive(Deserialize)]
struct OmnidirFile {
    about: String,
    cameras: Vec<OmnidirCamera>,
}

#[derive(Deserialize)]
struct OmnidirCamera {
    xi: f64,
    f_px: f64,
    cx: f64,
    cy: f64,
    width: u32,
    height: u32,
    bearings: Vec<[f64; 3]>,
    pixels: Vec<[f64; 2]>,
}

fn cameras_json() -> CamerasFile {
    serde_json::from_str(include_str!("data/cameras.json")).expect("cameras.json parses")
}

fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

fn v2(a: [f64; 2]) -> DVec2 {
    DVec2::from_array(a)
}

fn assert_px(got: DVec2, want: DVec2, what: &str) {
    let err = (got - want).abs().max_element();
    assert!(err <= PX_TOL, "{what}: pixel {got} != {want} (err {err:e})");
}

fn assert_bearing(got: DVec3, want: DVec3, what: &str) {
    let err = (got - want).abs().max_element();
    assert!(
        err <= BEARING_TOL,
        "{what}: bearing {got} != {want} (err {err:e})"
    );
    assert!((got.length() - 1.0).abs() <= 1e-12, "{what}: not unit");
}

// ---------------------------------------------------------------------------------------------
// Reference data

#[test]
fn cameras_json_project_lift_and_visibility() {
    let file = cameras_json();
    assert_eq!(file.cameras.len(), 4);
    for c in &file.cameras {
        let cam = Camera::new(&c.calibration()).unwrap_or_else(|e| panic!("{}: {e}", c.name));
        assert_eq!(c.bearings.len(), c.pixels.len());
        assert!(!c.bearings.is_empty() && !c.not_visible.is_empty());
        for (i, (&b, &p)) in c.bearings.iter().zip(&c.pixels).enumerate() {
            let what = format!("{} #{i}", c.name);
            let px = cam
                .project(v3(b))
                .unwrap_or_else(|| panic!("{what}: should be visible"));
            assert_px(px, v2(p), &what);
            let back = cam.lift(v2(p)).unwrap_or_else(|| panic!("{what}: no lift"));
            assert_bearing(back, v3(b), &what);
        }
        for (i, &b) in c.not_visible.iter().enumerate() {
            assert_eq!(
                cam.project(v3(b)),
                None,
                "{} not_visible #{i} {b:?} projected",
                c.name
            );
        }
    }
}

#[test]
fn paper_presets_match_reference_cameras() {
    let file = cameras_json();
    let by_name = |name: &str| {
        file.cameras
            .iter()
            .find(|c| c.name == name)
            .unwrap_or_else(|| panic!("{name} missing from cameras.json"))
            .calibration()
    };
    for (preset, name) in [
        (Calibration::paper_perspective(), "perspective"),
        (Calibration::paper_paracatadioptric(), "paracatadioptric"),
        (Calibration::paper_hypercatadioptric(), "hypercatadioptric"),
    ] {
        let reference = by_name(name);
        // serde_json without its `float_roundtrip` feature may parse a float 1 ulp off, so f_px is
        // compared to 1e-15 relative; everything else exactly.
        assert!(
            (preset.f_px - reference.f_px).abs() <= 1e-15 * reference.f_px,
            "{name}"
        );
        assert_eq!(
            Calibration {
                f_px: reference.f_px,
                ..preset.clone()
            },
            reference,
            "{name}"
        );
        preset.validate().unwrap();
        assert_eq!(Camera::new(&preset).unwrap().calibration(), preset);
    }
}

#[test]
fn unified_matches_opencv_omnidir() {
    let file: OmnidirFile =
        serde_json::from_str(include_str!("data/omnidir_mei.json")).expect("omnidir_mei.json");
    assert!(file.about.contains("cv2.omnidir.projectPoints"));
    let xis: Vec<f64> = file.cameras.iter().map(|c| c.xi).collect();
    for xi in [0.0, 0.3, 0.6, 0.9, 1.0] {
        assert!(xis.contains(&xi), "no reference camera with xi = {xi}");
    }
    let (mut inside, mut outside) = (0, 0);
    for c in &file.cameras {
        let cam = Camera::unified(c.xi, c.f_px, c.cx, c.cy, c.width, c.height).unwrap();
        assert_eq!(c.bearings.len(), c.pixels.len());
        for (i, (&b, &p)) in c.bearings.iter().zip(&c.pixels).enumerate() {
            let what = format!("xi {} f {} #{i}", c.xi, c.f_px);
            let px = cam
                .project_unbounded(v3(b))
                .unwrap_or_else(|| panic!("{what}: no projection"));
            assert_px(px, v2(p), &what);
            // The bounded projection differs only by the image rectangle.
            if cam.contains(v2(p)) {
                inside += 1;
                assert_eq!(cam.project(v3(b)), Some(px), "{what}");
            } else {
                outside += 1;
                assert_eq!(cam.project(v3(b)), None, "{what}");
            }
            // Every reference bearing is on the cap the model maps one-to-one, so lifting
            // OpenCV's pixel must give the bearing back.
            assert_bearing(cam.lift(v2(p)).unwrap(), v3(b), &what);
        }
    }
    assert!(inside > 0 && outside > 0);
}

/// The paper's eq. 2, written literally; `lift` uses an algebraically identical form without
/// the removable singularity on the horizon.
fn lift_eq2(zeta: f64, m: DVec2) -> DVec3 {
    let r2 = m.length_squared();
    let gamma = (1.0 + (1.0 - zeta * zeta) * r2).sqrt();
    let eta = (-gamma - zeta * r2) / (zeta * zeta * r2 - 1.0);
    let xbar = DVec3::new(m.x, m.y, 1.0 / (1.0 + zeta * eta));
    (1.0 / eta + zeta) * xbar
}

#[test]
fn lift_equals_papers_eq2() {
    let (f, cx, cy) = (180.0, 400.0, 300.0);
    for zeta in [0.0, 0.25, 0.5, 0.9, 1.0] {
        let cam = Camera::unified(zeta, f, cx, cy, 800, 600).unwrap();
        for iu in 0..=40 {
            for iv in 0..=30 {
                let px = DVec2::new(f64::from(iu) * 20.0, f64::from(iv) * 20.0);
                let m = (px - DVec2::new(cx, cy)) / f;
                // Away from eq. 2's singular circle zeta² r² = 1, where it loses precision.
                if (zeta * zeta * m.length_squared() - 1.0).abs() < 1e-3 {
                    continue;
                }
                let want = lift_eq2(zeta, m);
                assert!((want.length() - 1.0).abs() < 1e-9, "eq. 2 is unit");
                assert_bearing(cam.lift(px).unwrap(), want, &format!("zeta {zeta} {px}"));
            }
        }
    }
}

#[test]
fn lift_is_regular_on_the_horizon() {
    // Pixels on the circle zeta² r² = 1, where eq. 2's eta is infinite: the ray is horizontal.
    for zeta in [0.5, 0.9, 1.0] {
        let f = 100.0;
        let cam = Camera::unified(zeta, f, 400.0, 300.0, 800, 600).unwrap();
        for k in 0..8 {
            let a = f64::from(k) * std::f64::consts::FRAC_PI_4;
            let px = DVec2::new(400.0, 300.0) + DVec2::from_angle(a) * (f / zeta);
            let b = cam.lift(px).unwrap();
            assert!(b.z.abs() < 1e-12, "zeta {zeta}: bz = {}", b.z);
            assert_bearing(b, DVec3::new(a.cos(), a.sin(), 0.0), "horizon");
            assert_px(cam.project(b).unwrap(), px, "horizon");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Conventions and visibility

#[test]
fn perspective_axes() {
    let cam = Camera::new(&Calibration::paper_perspective()).unwrap();
    assert_eq!(cam.project(DVec3::Y), Some(DVec2::new(400.0, 300.0)));
    // Scale does not matter.
    assert_eq!(cam.project(DVec3::Y * 1e-3), Some(DVec2::new(400.0, 300.0)));
    let right = cam.project(DVec3::new(0.1, 1.0, 0.0)).unwrap();
    assert_px(right, DVec2::new(440.0, 300.0), "robot +x is image +u");
    let up = cam.project(DVec3::new(0.0, 1.0, 0.1)).unwrap();
    assert_px(up, DVec2::new(400.0, 260.0), "robot +z is image -v");
    assert_bearing(
        cam.lift(DVec2::new(400.0, 300.0)).unwrap(),
        DVec3::Y,
        "axis",
    );
    // Behind, and on the image plane.
    assert_eq!(cam.project(-DVec3::Y), None);
    assert_eq!(cam.project_unbounded(-DVec3::Y), None);
    assert_eq!(cam.project_unbounded(DVec3::new(1.0, 0.0, 0.3)), None);
}

#[test]
fn unified_axes() {
    let cam = Camera::new(&Calibration::paper_hypercatadioptric()).unwrap();
    assert_eq!(cam.project(DVec3::Z), Some(DVec2::new(400.0, 300.0)));
    assert_bearing(
        cam.lift(DVec2::new(400.0, 300.0)).unwrap(),
        DVec3::Z,
        "axis",
    );
    let b = DVec3::new(0.6, 0.0, -0.8);
    let want = DVec2::new(400.0 + cam.f_px() * 0.6 / (0.9 - 0.8), 300.0);
    assert_px(
        cam.project_unbounded(b).unwrap(),
        want,
        "u = f bx/(bz+zeta) + cx",
    );
    let b = DVec3::new(0.0, 0.6, 0.8);
    let want = DVec2::new(400.0, 300.0 + cam.f_px() * 0.6 / 1.7);
    assert_px(cam.project(b).unwrap(), want, "v = f by/(bz+zeta) + cy");
}

#[test]
fn unified_rejects_points_behind_the_second_centre() {
    // bz + zeta < 0: the formula lands inside the image, on the pixel of another ray.
    let cam = Camera::unified(0.5, 50.0, 400.0, 300.0, 800, 600).unwrap();
    let b = DVec3::new(0.2, 0.1, -0.9).normalize();
    assert!(b.z + 0.5 < 0.0);
    assert_eq!(cam.project(b), None);
    assert_eq!(cam.project_unbounded(b), None);
    // The pixel the formula would give lifts to a different bearing, on the visible cap.
    let m = DVec2::new(b.x, b.y) / (b.z + 0.5);
    let other = cam.lift(DVec2::new(400.0, 300.0) + 50.0 * m).unwrap();
    assert!(other.z > -0.5 && (other - b).length() > 0.1);

    // Exactly on the cap boundary (the image of infinity), for each zeta in (0, 1].
    for zeta in [0.3, 0.9, 1.0] {
        let cam = Camera::unified(zeta, 200.0, 400.0, 300.0, 800, 600).unwrap();
        let s = (1.0 - zeta * zeta).sqrt();
        assert_eq!(cam.project_unbounded(DVec3::new(s, 0.0, -zeta)), None);
        assert_eq!(cam.project_unbounded(-DVec3::Z), None);
    }
    // zeta = 0 is a pinhole looking along +z: the lower hemisphere and the horizon are unseen.
    let pinhole = Camera::unified(0.0, 200.0, 400.0, 300.0, 800, 600).unwrap();
    assert_eq!(pinhole.project_unbounded(DVec3::X), None);
    assert_eq!(pinhole.project_unbounded(DVec3::new(0.0, 0.1, -1.0)), None);
    assert_eq!(pinhole.project(DVec3::Z), Some(DVec2::new(400.0, 300.0)));
}

#[test]
fn image_bounds_are_half_open() {
    let cam = Camera::perspective(100.0, 0.0, 0.0, 640, 480).unwrap();
    assert!(cam.contains(DVec2::new(0.0, 0.0)));
    assert!(cam.contains(DVec2::new(639.999, 479.999)));
    assert!(!cam.contains(DVec2::new(640.0, 10.0)));
    assert!(!cam.contains(DVec2::new(10.0, 480.0)));
    assert!(!cam.contains(DVec2::new(-1e-12, 10.0)));
    assert!(!cam.contains(DVec2::NAN));
    // The principal point at the corner: the optical axis itself is visible, left of it is not.
    assert_eq!(cam.project(DVec3::Y), Some(DVec2::ZERO));
    assert_eq!(cam.project(DVec3::new(-0.01, 1.0, 0.0)), None);
    assert!(cam.project_unbounded(DVec3::new(-0.01, 1.0, 0.0)).is_some());
}

#[test]
fn lift_outside_the_image() {
    // Trackers can leave the frame by a fraction of a pixel; lift still answers.
    for cal in [
        Calibration::paper_perspective(),
        Calibration::paper_paracatadioptric(),
        Calibration::paper_hypercatadioptric(),
    ] {
        let cam = Camera::new(&cal).unwrap();
        for px in [
            DVec2::new(-0.5, 10.0),
            DVec2::new(800.5, 599.5),
            DVec2::new(-3000.0, 5000.0),
        ] {
            let b = cam.lift(px).unwrap();
            assert_px(cam.project_unbounded(b).unwrap(), px, "outside");
            assert_eq!(cam.project(b), None);
        }
    }
}

#[test]
fn degenerate_inputs_give_none() {
    let cams = [
        Camera::new(&Calibration::paper_perspective()).unwrap(),
        Camera::new(&Calibration::paper_paracatadioptric()).unwrap(),
        Camera::new(&Calibration::paper_hypercatadioptric()).unwrap(),
        Camera::unified(0.0, 300.0, 400.0, 300.0, 800, 600).unwrap(),
    ];
    let bad_bearings = [
        DVec3::ZERO,
        DVec3::NAN,
        DVec3::new(0.0, f64::NAN, 1.0),
        DVec3::new(0.0, 1.0, f64::NAN),
        DVec3::new(f64::INFINITY, 1.0, 1.0),
        DVec3::new(0.0, f64::INFINITY, 0.0),
        DVec3::new(0.0, 0.0, f64::NEG_INFINITY),
        DVec3::INFINITY,
    ];
    let bad_pixels = [
        DVec2::NAN,
        DVec2::new(f64::NAN, 300.0),
        DVec2::new(400.0, f64::NAN),
        DVec2::new(f64::INFINITY, 300.0),
        DVec2::new(400.0, f64::NEG_INFINITY),
    ];
    for cam in cams {
        for b in bad_bearings {
            assert_eq!(cam.project(b), None, "{b}");
            assert_eq!(cam.project_unbounded(b), None, "{b}");
        }
        for p in bad_pixels {
            assert_eq!(cam.lift(p), None, "{p}");
        }
        // Extreme but finite inputs never panic; any answer is finite (and unit for lift).
        for b in [
            DVec3::splat(f64::MAX),
            DVec3::new(f64::MIN_POSITIVE / 4.0, 5e-324, 1e-310),
            DVec3::new(1e300, 1e-300, -1e300),
        ] {
            if let Some(px) = cam.project_unbounded(b) {
                assert!(px.is_finite());
            }
        }
        for p in [
            DVec2::splat(f64::MAX),
            DVec2::new(f64::MIN, 0.0),
            DVec2::new(1e200, -1e200),
        ] {
            if let Some(b) = cam.lift(p) {
                assert!(b.is_finite() && (b.length() - 1.0).abs() < 1e-12);
            }
        }
    }
    // Huge and tiny but finite bearings are directions like any other.
    let cam = cams[0];
    assert_eq!(
        cam.project(DVec3::new(0.0, 1e300, 0.0)),
        cam.project(DVec3::Y)
    );
    assert_eq!(
        cam.project(DVec3::new(0.0, 1e-310, 0.0)),
        cam.project(DVec3::Y)
    );
}

#[test]
fn angular_sigma_is_sigma_over_f() {
    let cam = Camera::new(&Calibration::paper_perspective()).unwrap();
    assert_eq!(cam.angular_sigma(1.0), 1.0 / 400.0);
    // It is the exact local scale at a perspective principal point.
    let a = cam.lift(DVec2::new(400.0, 300.0)).unwrap();
    let b = cam.lift(DVec2::new(400.001, 300.0)).unwrap();
    // atan2 form: acos loses half the digits at small angles.
    let angle = a.cross(b).length().atan2(a.dot(b));
    let want = cam.angular_sigma(0.001);
    assert!((angle - want).abs() < 1e-9 * want, "{angle} vs {want}");
}

#[test]
fn accessors() {
    let cam = Camera::unified(0.9, 178.0, 401.0, 299.0, 800, 600).unwrap();
    assert_eq!(cam.model(), ModelKind::Unified);
    assert_eq!(cam.zeta(), Some(0.9));
    assert_eq!(cam.f_px(), 178.0);
    assert_eq!(cam.principal_point(), DVec2::new(401.0, 299.0));
    assert_eq!((cam.width(), cam.height()), (800, 600));
    let p = Camera::perspective(400.0, 400.0, 300.0, 800, 600).unwrap();
    assert_eq!(p.model(), ModelKind::Perspective);
    assert_eq!(p.zeta(), None);
    assert_eq!(p.calibration(), Calibration::paper_perspective());
}

// ---------------------------------------------------------------------------------------------
// Property tests

/// A random valid camera: either model; zeta often exactly 0 or 1; principal point anywhere in
/// (or slightly outside) the image. Images up to 2000 px with f >= 50 keep every pixel within
/// 40 focal lengths, where a unit bearing still pins its pixel to well below 1e-9 px.
fn any_camera() -> impl Strategy<Value = Camera> {
    let zeta = prop_oneof![
        1 => Just(None),
        1 => Just(Some(0.0)),
        1 => Just(Some(1.0)),
        4 => (0.0..=1.0f64).prop_map(Some),
    ];
    (
        zeta,
        50.0..800.0f64,
        16u32..2000,
        16u32..2000,
        -0.1..1.1f64,
        -0.1..1.1f64,
    )
        .prop_map(|(zeta, f, w, h, sx, sy)| {
            let (cx, cy) = (sx * f64::from(w), sy * f64::from(h));
            match zeta {
                None => Camera::perspective(f, cx, cy, w, h),
                Some(z) => Camera::unified(z, f, cx, cy, w, h),
            }
            .expect("valid by construction")
        })
}

/// A direction uniform on the sphere, at a random scale (bearings need not be unit).
fn any_bearing() -> impl Strategy<Value = DVec3> {
    (-1.0..=1.0f64, 0.0..std::f64::consts::TAU, -6i32..6).prop_map(|(z, phi, e)| {
        let s = (1.0 - z * z).sqrt();
        DVec3::new(s * phi.cos(), s * phi.sin(), z) * 10f64.powi(e)
    })
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<u64>().prop_map(f64::from_bits),
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        -1e4..1e4f64,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn lift_inverts_project(cam in any_camera(), bearings in prop::collection::vec(any_bearing(), 32)) {
        for b in bearings {
            if let Some(px) = cam.project(b) {
                prop_assert!(cam.contains(px));
                let back = cam.lift(px).expect("visible pixels lift");
                let want = b.normalize();
                let err = (back - want).abs().max_element();
                prop_assert!(err <= BEARING_TOL, "{cam:?} {b} -> {px} -> {back} (err {err:e})");
            }
        }
    }

    #[test]
    fn project_inverts_lift(cam in any_camera(), fracs in prop::collection::vec((0.0..1.0f64, 0.0..1.0f64), 32)) {
        for (fu, fv) in fracs {
            let px = DVec2::new(fu * f64::from(cam.width()), fv * f64::from(cam.height()));
            if !cam.contains(px) {
                continue; // fu * width can round up to width
            }
            let b = cam.lift(px).expect("every finite pixel has a ray");
            prop_assert!((b.length() - 1.0).abs() <= 1e-12);
            let back = cam.project(b).expect("a lifted image pixel is visible");
            let err = (back - px).abs().max_element();
            prop_assert!(err <= PX_TOL, "{cam:?} {px} -> {b} -> {back} (err {err:e})");
        }
    }

    #[test]
    fn never_panics(cam in any_camera(), x in any_f64(), y in any_f64(), z in any_f64()) {
        let b = DVec3::new(x, y, z);
        if let Some(px) = cam.project_unbounded(b) {
            prop_assert!(px.is_finite());
            prop_assert_eq!(cam.project(b).is_some(), cam.contains(px));
        } else {
            prop_assert_eq!(cam.project(b), None);
        }
        if let Some(l) = cam.lift(DVec2::new(x, y)) {
            prop_assert!(l.is_finite() && (l.length() - 1.0).abs() <= 1e-12);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Calibration parsing and validation

const UNIFIED_TOML: &str = "model = \"unified\"\nzeta = 0.9\nf_px = 178.1\ncx = 400\ncy = 300\nwidth = 800\nheight = 600\n";

/// A valid unified calibration with one line replaced (or removed, for an empty replacement).
fn unified_with(key: &str, line: &str) -> String {
    UNIFIED_TOML
        .lines()
        .map(|l| {
            if l.split('=').next().unwrap().trim() == key {
                line
            } else {
                l
            }
        })
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("\n")
}

fn toml_err(s: &str) -> String {
    Calibration::from_toml_str(s)
        .expect_err("should be rejected")
        .to_string()
}

#[test]
fn toml_parses_with_integer_floats() {
    let cal = Calibration::from_toml_str(UNIFIED_TOML).unwrap();
    assert_eq!(
        cal,
        Calibration {
            model: ModelKind::Unified,
            zeta: Some(0.9),
            f_px: 178.1,
            fy_px: None,
            skew_px: 0.0,
            cx: 400.0,
            cy: 300.0,
            width: 800,
            height: 600,
            distortion: Distortion::None,
        }
    );
    // Integers for every float, including zeta = 1 and the focal length.
    let cal = Calibration::from_toml_str(&unified_with("zeta", "zeta = 1").replace("178.1", "210"))
        .unwrap();
    assert_eq!((cal.zeta, cal.f_px), (Some(1.0), 210.0));
    let p = Calibration::from_toml_str(
        "model = \"perspective\"\nf_px = 400\ncx = 400.0\ncy = 300\nwidth = 800\nheight = 600",
    )
    .unwrap();
    assert_eq!(p, Calibration::paper_perspective());
}

#[test]
fn toml_round_trip() {
    for cal in [
        Calibration::paper_perspective(),
        Calibration::paper_paracatadioptric(),
        Calibration::paper_hypercatadioptric(),
    ] {
        let text = toml::to_string(&cal).unwrap();
        assert_eq!(Calibration::from_toml_str(&text).unwrap(), cal, "{text}");
        // Perspective files carry no zeta at all.
        assert_eq!(
            text.contains("zeta"),
            cal.model == ModelKind::Unified,
            "{text}"
        );
    }
}

#[test]
fn validation_errors_name_the_field() {
    let cases = [
        (unified_with("zeta", "zeta = 1.5"), "zeta = 1.5 is outside [0, 1]"),
        (unified_with("zeta", "zeta = -0.1"), "zeta = -0.1 is outside [0, 1]"),
        (unified_with("zeta", "zeta = nan"), "zeta must be finite"),
        (unified_with("zeta", "zeta = inf"), "zeta must be finite"),
        (unified_with("zeta", ""), "zeta is required for the unified model"),
        (unified_with("f_px", "f_px = 0"), "f_px must be > 0 (got 0)"),
        (unified_with("f_px", "f_px = -1"), "f_px must be > 0 (got -1)"),
        (unified_with("f_px", "f_px = -inf"), "f_px must be finite"),
        (unified_with("cx", "cx = nan"), "cx must be finite"),
        (unified_with("cy", "cy = inf"), "cy must be finite"),
        (unified_with("width", "width = 0"), "width must be > 0"),
        (unified_with("height", "height = 0"), "height must be > 0"),
        (
            "model = \"perspective\"\nzeta = 0.5\nf_px = 400\ncx = 400\ncy = 300\nwidth = 800\nheight = 600"
                .to_string(),
            "zeta is not a parameter of the perspective model",
        ),
    ];
    for (text, want) in cases {
        let msg = toml_err(&text);
        assert!(msg.contains(want), "{text:?}: got {msg:?}, want {want:?}");
    }
}

#[test]
fn validation_error_values() {
    let mut cal = Calibration::paper_hypercatadioptric();
    cal.zeta = Some(1.5);
    assert_eq!(cal.validate(), Err(CalibrationError::ZetaOutOfRange(1.5)));
    assert_eq!(
        Camera::new(&cal),
        Err(CalibrationError::ZetaOutOfRange(1.5))
    );
    assert_eq!(
        Camera::unified(0.9, -3.0, 400.0, 300.0, 800, 600)
            .unwrap_err()
            .to_string(),
        "f_px must be > 0 (got -3)"
    );
    let nan = Camera::unified(f64::NAN, 100.0, 400.0, 300.0, 800, 600).unwrap_err();
    assert_eq!(nan.to_string(), "zeta must be finite (got NaN)");
    assert_eq!(nan.field(), Some("zeta"));
    assert_eq!(
        Camera::perspective(f64::NAN, 400.0, 300.0, 800, 600)
            .unwrap_err()
            .field(),
        Some("f_px")
    );
    assert_eq!(
        Camera::perspective(100.0, 400.0, 300.0, 0, 600),
        Err(CalibrationError::EmptyImage("width"))
    );
    assert_eq!(
        Camera::perspective(100.0, 400.0, 300.0, 800, 0)
            .unwrap_err()
            .field(),
        Some("height")
    );
    // zeta = 0 and zeta = 1 are both valid ends of the range.
    assert!(Camera::unified(0.0, 100.0, 400.0, 300.0, 800, 600).is_ok());
    assert!(Camera::unified(1.0, 100.0, 400.0, 300.0, 800, 600).is_ok());
}

#[test]
fn toml_errors_name_the_key() {
    // Unknown key.
    let msg = toml_err(&format!("{UNIFIED_TOML}focal = 3\n"));
    assert!(msg.contains("focal"), "{msg}");
    // Wrong types.
    let msg = toml_err(&unified_with("f_px", "f_px = \"big\""));
    assert!(msg.contains("f_px"), "{msg}");
    let msg = toml_err(&unified_with("width", "width = 800.5"));
    assert!(msg.contains("width"), "{msg}");
    let msg = toml_err(&unified_with("height", "height = -600"));
    assert!(msg.contains("height"), "{msg}");
    let msg = toml_err(&unified_with("model", "model = \"fisheye\""));
    assert!(msg.contains("model") && msg.contains("fisheye"), "{msg}");
    // Missing required key.
    let msg = toml_err(&unified_with("cy", ""));
    assert!(msg.contains("cy"), "{msg}");
    // Not TOML at all.
    let msg = toml_err("model = ");
    assert!(msg.contains("line 1"), "{msg}");
}

#[test]
fn load_names_the_path() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("camera-tests");
    std::fs::create_dir_all(&dir).unwrap();

    let good = dir.join("hyper.toml");
    std::fs::write(&good, UNIFIED_TOML).unwrap();
    assert_eq!(Calibration::load(&good).unwrap().zeta, Some(0.9));

    let bad = dir.join("bad-zeta.toml");
    std::fs::write(&bad, unified_with("zeta", "zeta = 2")).unwrap();
    let err = Calibration::load(&bad).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("bad-zeta.toml") && msg.contains("zeta = 2 is outside"),
        "{msg}"
    );
    assert_eq!(err.field(), Some("zeta"));

    let unknown = dir.join("unknown-key.toml");
    std::fs::write(&unknown, format!("{UNIFIED_TOML}skew = 0\n")).unwrap();
    let msg = Calibration::load(&unknown).unwrap_err().to_string();
    assert!(
        msg.contains("unknown-key.toml") && msg.contains("skew"),
        "{msg}"
    );

    let missing = dir.join("does-not-exist.toml");
    let err = Calibration::load(&missing).unwrap_err();
    assert!(matches!(err, CalibrationError::Io { .. }));
    assert!(err.to_string().contains("does-not-exist.toml"), "{err}");
}

/// One camera of `data/distortion.json` (tools/gen_distortion_vectors.py).
#[derive(Deserialize)]
struct DistortedCase {
    name: String,
    model: ModelKind,
    xi: Option<f64>,
    fx: f64,
    fy: f64,
    skew: f64,
    cx: f64,
    cy: f64,
    width: u32,
    height: u32,
    distortion: Distortion,
    /// In OpenCV's camera frame (x right, y down, z forward; the mirror axis for omnidir).
    bearings: Vec<[f64; 3]>,
    pixels: Vec<[f64; 2]>,
    front: Vec<usize>,
    undistorted: Vec<[f64; 2]>,
}

#[derive(Deserialize)]
struct DistortedFile {
    about: String,
    cases: Vec<DistortedCase>,
}

impl DistortedCase {
    fn calibration(&self) -> Calibration {
        Calibration {
            model: self.model,
            zeta: self.xi,
            f_px: self.fx,
            fy_px: Some(self.fy),
            skew_px: self.skew,
            cx: self.cx,
            cy: self.cy,
            width: self.width,
            height: self.height,
            distortion: self.distortion,
        }
    }

    /// A camera-frame bearing in the robot frame: the unified model's mirror axis is robot +z
    /// as OpenCV's z; the perspective camera looks along robot +y, image v along robot -z.
    fn robot(&self, b: [f64; 3]) -> DVec3 {
        match self.model {
            ModelKind::Unified => v3(b),
            ModelKind::Perspective => DVec3::new(b[0], b[2], -b[1]),
        }
    }
}

fn distorted_cases() -> Vec<DistortedCase> {
    let file: DistortedFile =
        serde_json::from_str(include_str!("data/distortion.json")).expect("distortion.json");
    assert!(file.about.contains("cv2.omnidir.projectPoints"));
    file.cases
}

/// Projection with distortion equals OpenCV's (omnidir, pinhole radtan, fisheye) to 1e-6 px,
/// and lifting OpenCV's pixels gives the normalised points OpenCV's undistortion recovers to
/// 1e-6 px (at the focal length), and the bearings themselves.
#[test]
fn distorted_models_match_opencv() {
    let cases = distorted_cases();
    let kinds: Vec<_> = cases
        .iter()
        .map(|c| (c.model, std::mem::discriminant(&c.distortion)))
        .collect();
    assert!(kinds.len() >= 3);
    for c in &cases {
        let cam = Camera::new(&c.calibration()).unwrap_or_else(|e| panic!("{}: {e}", c.name));
        assert_eq!(cam.calibration(), c.calibration(), "{}", c.name);
        for (i, (&b, &p)) in c.bearings.iter().zip(&c.pixels).enumerate() {
            let what = format!("{} #{i}", c.name);
            let px = cam
                .project_unbounded(c.robot(b))
                .unwrap_or_else(|| panic!("{what}: no projection"));
            assert!(
                (px - v2(p)).length() <= 1e-6,
                "{what}: {px} vs OpenCV {p:?}"
            );
            let lifted = cam.lift(v2(p)).unwrap_or_else(|| panic!("{what}: no ray"));
            assert_bearing(lifted, c.robot(b), &what);
        }
        for (&i, &u) in c.front.iter().zip(&c.undistorted) {
            let lifted = cam.lift(v2(c.pixels[i])).unwrap();
            // Back to OpenCV's camera frame, then its normalised point.
            let cv = match c.model {
                ModelKind::Unified => lifted,
                ModelKind::Perspective => DVec3::new(lifted.x, -lifted.z, lifted.y),
            };
            let m = DVec2::new(cv.x / cv.z, cv.y / cv.z);
            assert!(
                (m - v2(u)).length() * c.fx <= 1e-6,
                "{} #{i}: {m} vs OpenCV {u:?}",
                c.name
            );
        }
    }
}

/// A distortion that folds the image over (coefficients of another model, a sign error) or
/// that the model does not have is refused with the reason; non-finite coefficients too.
#[test]
fn a_distortion_that_cannot_be_undone_is_refused() {
    let base = distorted_cases()
        .into_iter()
        .find(|c| c.name == "pinhole-radtan")
        .unwrap()
        .calibration();
    let folding = Calibration {
        distortion: Distortion::Radtan {
            k1: -0.9,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        },
        ..base.clone()
    };
    let e = Camera::new(&folding).unwrap_err();
    assert_eq!(e.field(), Some("distortion"));
    assert!(e.to_string().contains("cannot be undone at pixel"), "{e}");
    let fisheye_on_a_mirror = Calibration {
        model: ModelKind::Unified,
        zeta: Some(0.9),
        distortion: Distortion::Equidistant {
            k1: 0.0,
            k2: 0.0,
            k3: 0.0,
            k4: 0.0,
        },
        ..base.clone()
    };
    assert!(
        Camera::new(&fisheye_on_a_mirror)
            .unwrap_err()
            .to_string()
            .contains("equidistant")
    );
    let nan = Calibration {
        distortion: Distortion::Radtan {
            k1: f64::NAN,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        },
        ..base.clone()
    };
    assert!(
        Camera::new(&nan)
            .unwrap_err()
            .to_string()
            .contains("k1 must be finite")
    );
    let bad_fy = Calibration {
        fy_px: Some(0.0),
        ..base
    };
    assert_eq!(Camera::new(&bad_fy).unwrap_err().field(), Some("fy_px"));
}

/// The distortion in a calibration file's TOML.
#[test]
fn a_distortion_reads_from_toml() {
    let cal = Calibration::from_toml_str(
        "model = \"perspective\"\nf_px = 402.5\nfy_px = 398.75\ncx = 401\ncy = 299\n\
         width = 800\nheight = 600\n\
         distortion = { kind = \"radtan\", k1 = -0.28, k2 = 0.07, p1 = 0.0012, p2 = -0.0008 }\n",
    )
    .unwrap();
    assert_eq!(
        cal.distortion,
        Distortion::Radtan {
            k1: -0.28,
            k2: 0.07,
            p1: 0.0012,
            p2: -0.0008,
            k3: 0.0
        }
    );
    assert_eq!(cal.fy_px, Some(398.75));
    let e = Calibration::from_toml_str(
        "model = \"perspective\"\nf_px = 400\ncx = 400\ncy = 300\nwidth = 800\nheight = 600\n\
         distortion = { kind = \"radtan\", k1 = -0.28, k9 = 1 }\n",
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("k9") || e.to_string().contains("k2"),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Every pixel of a distorted camera's image lifts to a ray that projects back onto it.
    #[test]
    fn distorted_cameras_round_trip(case in 0..6usize, fracs in prop::collection::vec((0.0..1.0f64, 0.0..1.0f64), 32)) {
        let c = &distorted_cases()[case];
        let cam = Camera::new(&c.calibration()).unwrap();
        for (fu, fv) in fracs {
            let px = DVec2::new(fu * f64::from(cam.width()), fv * f64::from(cam.height()));
            let b = cam.lift(px).expect("every image pixel of a valid calibration has a ray");
            let back = cam.project_unbounded(b).expect("a lifted pixel projects");
            prop_assert!((back - px).length() <= 1e-9, "{} {px} -> {b} -> {back}", c.name);
        }
    }
}

/// The calibrations of `data/distortion.json`, as `cv2.FileStorage` wrote them (YAML and JSON,
/// tools/gen_distortion_vectors.py) and as a Kalibr camchain.yaml holds them, import to the
/// same calibration, whose projections are OpenCV's (`distorted_models_match_opencv`).
#[test]
fn opencv_and_kalibr_files_import_to_the_calibration() {
    use trifocal_geometry::calibration_file::{import, import_str};
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/calibrations");
    let cases = distorted_cases();
    for c in &cases {
        for ext in ["yaml", "json"] {
            let path = data.join(format!("{}.{ext}", c.name));
            let cal = import(&path, None).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(cal, c.calibration(), "{}", path.display());
        }
    }
    let chain = data.join("kalibr-camchain.yaml");
    let case = |name: &str| cases.iter().find(|c| c.name == name).unwrap().calibration();
    assert_eq!(import(&chain, None).unwrap(), case("omnidir-para"));
    assert_eq!(
        import(&chain, Some("cam1")).unwrap(),
        case("pinhole-equidistant")
    );
    let e = import(&chain, Some("cam7")).unwrap_err().to_string();
    assert!(
        e.contains("kalibr-camchain.yaml") && e.contains("no camera \"cam7\""),
        "{e}"
    );
    assert!(e.contains("cam0, cam1"), "{e}");
    // OpenCV 4's header, `%YAML:1.0`, and a single Kalibr camera.
    let old = std::fs::read_to_string(data.join("omnidir-hyper.yaml"))
        .unwrap()
        .replacen("%YAML 1.2", "%YAML:1.0", 1);
    assert_eq!(import_str(&old, None).unwrap(), case("omnidir-hyper"));
    let single = "camera_model: pinhole\nintrinsics: [300.0, 301.5, 400.5, 300.5]\n\
                  distortion_model: equidistant\n\
                  distortion_coeffs: [0.043, -0.011, 0.0021, -0.00023]\nresolution: [800, 600]\n";
    assert_eq!(
        import_str(single, None).unwrap(),
        case("pinhole-equidistant")
    );
}

/// What is not a usable calibration says why, naming the file.
#[test]
fn a_bad_calibration_file_says_what_is_wrong() {
    use trifocal_geometry::calibration_file::{import, import_str};
    let err = |text: &str| import_str(text, None).unwrap_err().to_string();
    assert!(err("").contains("empty"));
    assert!(err("[1, 2").contains("neither OpenCV FileStorage nor Kalibr"));
    assert!(err("image_width: 800\nimage_height: 600\n").contains("no camera matrix"));
    let k = "K: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 400., 0., 400., 0., 400., 300., 0., 0., 1. ]\n";
    assert!(err(k).contains("no image size"));
    let sized = format!("image_width: 800\nimage_height: 600\n{k}");
    assert!(import_str(&sized, None).is_ok());
    assert!(
        err(&format!(
            "{sized}D: [0.1, 0.2, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0]\n"
        ))
        .contains("rational")
    );
    assert!(err(&format!("{sized}xi: 0.9\nD: [0.1, 0.2, 0.0]\n")).contains("omnidir's D"));
    assert!(err(&sized.replace("cols: 3", "cols: 2")).contains("3x2 but holds 9"));
    assert!(err(&sized.replace("800\n", "-5\n")).contains("not an image size"));
    // Validation after import: a mirror parameter out of range is the model's own error.
    assert!(err(&format!("{sized}xi: 1.7\nD: [0.0, 0.0, 0.0, 0.0]\n")).contains("zeta = 1.7"));
    assert!(
        err("camera_model: ds\nintrinsics: [1, 2, 3, 4]\nresolution: [8, 6]\n")
            .contains("not supported")
    );
    assert!(
        err("camera_model: omni\nintrinsics: [1, 2, 3, 4]\nresolution: [8, 6]\n")
            .contains("5 numbers, got 4")
    );
    let missing = import(Path::new("/nonexistent/cam.yaml"), None).unwrap_err();
    assert!(missing.to_string().contains("/nonexistent/cam.yaml"));
}

/// Beyond the fold of a barrel distortion (where `r (1 + k1 r² + ...)` stops growing) the
/// formula would put rays over nearer ones: they are not imaged, and a calibration whose image
/// reaches past a fold inside it (a curve that rises, dips and rises again) is refused.
#[test]
fn rays_beyond_the_fold_are_not_imaged() {
    let barrel = Calibration {
        distortion: Distortion::Radtan {
            k1: -0.28,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        },
        f_px: 800.0,
        ..Calibration::paper_perspective()
    };
    let cam = Camera::new(&barrel).unwrap();
    // r (1 - 0.28 r²) peaks at r = 1.09, at 0.73 (the image's corner is at 0.625); a ray at
    // r = 1.45 (55 deg) would land at 0.60, inside the image, over a nearer ray.
    let beyond = DVec3::new(1.45, 1.0, 0.0);
    assert_eq!(cam.project_unbounded(beyond), None);
    let within = DVec3::new(0.45, 1.0, 0.0);
    let px = cam.project(within).unwrap();
    assert_bearing(cam.lift(px).unwrap(), within.normalize(), "within the fold");
    let wavy = Calibration {
        distortion: Distortion::Radtan {
            k1: -0.6,
            k2: 0.1,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        },
        f_px: 300.0,
        ..Calibration::paper_perspective()
    };
    let e = Camera::new(&wavy).unwrap_err().to_string();
    assert!(e.contains("cannot be undone at pixel"), "{e}");
}

/// A D of 4 coefficients with no xi is a pinhole's radtan or a fisheye's equidistant: refused
/// until the file says which.
#[test]
fn an_ambiguous_opencv_distortion_is_refused_until_named() {
    use trifocal_geometry::calibration_file::import_str;
    let base = "image_width: 800\nimage_height: 600\nK: [400., 0., 400., 0., 400., 300., 0., 0., 1.]\n\
                D: [0.01, -0.002, 0.0001, 0.0002]\n";
    let e = import_str(base, None).unwrap_err().to_string();
    assert!(e.contains("distortion_model: radtan"), "{e}");
    let radtan = import_str(&format!("{base}distortion_model: radtan\n"), None).unwrap();
    assert!(matches!(radtan.distortion, Distortion::Radtan { p2, .. } if p2 == 0.0002));
    let fisheye = import_str(&format!("{base}distortion_model: equidistant\n"), None).unwrap();
    assert!(matches!(fisheye.distortion, Distortion::Equidistant { k4, .. } if k4 == 0.0002));
    let e = import_str(&format!("{base}distortion_model: rational\n"), None).unwrap_err();
    assert!(e.to_string().contains("not supported"), "{e}");
}
