//! Scenario files: the shipped ones load, overrides work, and every class of bad input gives an
//! error that names the file and the key.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use trifocal_control::ControllerConfig;
use trifocal_geometry::camera::{Calibration, ModelKind};
use trifocal_geometry::synthetic::Layout;
use trifocal_geometry::virtual_target::TransferSource;
use trifocal_pipeline::scenario::{
    DEFAULT_SCENARIO, LayoutKind, Scenario, ScenarioError, ScenarioErrorKind, SourceKind,
};

const SCENARIOS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../launch/scenarios");

const NAMES: [&str; 9] = [
    "l1-perspective",
    "l2-perspective",
    "l3-perspective",
    "l1-paracatadioptric",
    "l2-paracatadioptric",
    "l3-paracatadioptric",
    "l1-hypercatadioptric",
    "l2-hypercatadioptric",
    "l3-hypercatadioptric",
];

fn path(name: &str) -> PathBuf {
    Path::new(SCENARIOS).join(format!("{name}.toml"))
}

fn load(name: &str) -> Scenario {
    Scenario::load(&path(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// A minimal valid scenario: L2 with the hypercatadioptric camera, everything else default.
const MINIMAL: &str = r#"
start = [4, -9, 40]

[camera]
model = "unified"
zeta = 0.9
f_px = 178.13692828863557
cx = 400
cy = 300
width = 800
height = 600
"#;

fn sets(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

fn with(args: &[&str]) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str_with_overrides(MINIMAL, "l2.toml", &sets(args))
}

/// The error of `text`, checking that its message names the file and `key`.
fn err_of(text: &str, key: &str) -> ScenarioError {
    let e = Scenario::from_toml_str(text, "l2.toml").expect_err("must be rejected");
    let msg = e.to_string();
    assert!(msg.starts_with("l2.toml: "), "{msg}");
    assert!(msg.contains(key), "{msg} should name {key}");
    assert_eq!(e.key(), Some(key), "{msg}");
    e
}

/// The error of MINIMAL with `args`, checking that it names the file, the key and the `--set`.
fn set_err(args: &[&str], key: &str) -> ScenarioError {
    let e = with(args).expect_err("must be rejected");
    let msg = e.to_string();
    assert!(msg.starts_with("l2.toml: --set "), "{msg}");
    assert!(msg.contains(key), "{msg} should name {key}");
    e
}

/// MINIMAL with `line` added at the top level (before the tables).
fn top(line: &str) -> String {
    format!("{line}\n{MINIMAL}")
}

/// MINIMAL with `lines` appended (after `[camera]`, so starting with a table header).
fn tail(lines: &str) -> String {
    format!("{MINIMAL}\n{lines}\n")
}

// ---------------------------------------------------------------------------------------------
// The shipped files
// ---------------------------------------------------------------------------------------------

#[test]
fn all_nine_files_load_and_match_the_paper() {
    for name in NAMES {
        let s = load(name);
        let start = match &name[..2] {
            "l1" => [0.0, -11.0, 0.0],
            "l2" => [4.0, -9.0, 40.0],
            "l3" => [-5.0, -13.0, 0.0],
            other => panic!("{other}"),
        };
        assert_eq!(s.start, start, "{name}");
        let (camera, layout) = match &name[3..] {
            "perspective" => (Calibration::paper_perspective(), LayoutKind::Band),
            "paracatadioptric" => (Calibration::paper_paracatadioptric(), LayoutKind::Ring),
            "hypercatadioptric" => (Calibration::paper_hypercatadioptric(), LayoutKind::Ring),
            other => panic!("{other}"),
        };
        assert_eq!(s.camera.calibration, camera, "{name}");
        assert_eq!(s.points.layout, layout, "{name}");
        let expected_layout = match layout {
            LayoutKind::Ring => Layout::PAPER_RING,
            LayoutKind::Band => Layout::PAPER_BAND,
        };
        assert_eq!(s.layout(), expected_layout, "{name}");
        assert_eq!(s.heights(), (-0.5, 3.0), "{name}");
        assert_eq!(s.points.count, 60, "{name}");
        assert_eq!(s.noise_px, 0.5, "{name}");
        assert_eq!(s.seed, 1, "{name}");
        assert_eq!(s.timing.period_s, 0.3, "{name}");
        assert_eq!(s.control.tau_s, 90.0, "{name}");
        assert_eq!(s.t_end_s, 100.0, "{name}");
        assert_eq!(s.virtual_target.source, SourceKind::InitialTarget, "{name}");
        assert!(!s.description.is_empty(), "{name}");
        assert_eq!(s.domain_warning(), None, "{name}");
        s.camera_model().unwrap();
    }
}

#[test]
fn the_default_scenario_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let s = Scenario::load(&root.join(DEFAULT_SCENARIO)).unwrap();
    assert_eq!(s, load("l2-hypercatadioptric"));
}

#[test]
fn the_directory_holds_exactly_the_nine_files() {
    let mut found: Vec<String> = std::fs::read_dir(SCENARIOS)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    found.sort();
    let mut expected: Vec<String> = NAMES.iter().map(|n| format!("{n}.toml")).collect();
    expected.sort();
    assert_eq!(found, expected);
}

#[test]
fn files_round_trip_through_to_toml_string() {
    for name in NAMES {
        let s = load(name);
        let text = s.to_toml_string().unwrap();
        let back = Scenario::from_toml_str(&text, "round-trip.toml")
            .unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
        assert_eq!(back, s, "{name}");
    }
}

#[test]
fn defaults_are_the_documented_ones() {
    let s = Scenario::from_toml_str(MINIMAL, "l2.toml").unwrap();
    assert_eq!(s.seed, 1);
    assert_eq!(s.noise_px, 0.5);
    assert_eq!(s.t_end_s, 100.0);
    assert_eq!(s.points.count, 60);
    assert_eq!(s.points.layout, LayoutKind::Ring);
    assert_eq!(s.virtual_target.source, SourceKind::InitialTarget);
    assert_eq!(s.transfer_source(), TransferSource::InitialTarget);
    assert_eq!(s.timing.period_s, 0.3);
    // The scenario's defaults are the controller's.
    assert_eq!(s.controller_config(), ControllerConfig::default());
}

// ---------------------------------------------------------------------------------------------
// Conversions
// ---------------------------------------------------------------------------------------------

#[test]
fn controller_config_maps_degrees_to_radians() {
    let s = with(&[
        "control.psi0_min_deg=10",
        "control.min_rotation_deg=5",
        "limits.w_max_dps=45",
        "limits.alpha_max_dps2=90",
        "limits.v_max_mps=0.4",
        "limits.a_max_mps2=0.25",
        "timing.period_s=0.1",
        "control.tau_s=60",
        "control.tau1_s=12",
        "control.k_star=3",
        "control.k0_min=1.5",
        "control.k0_max=8",
        "control.k1=[0.04, 0.06]",
        "control.k2=[0.002, 0.003]",
        "control.psi_filter_s=2",
        "control.fade_lo=0.01",
        "control.fade_hi=0.02",
    ])
    .unwrap();
    let c = s.controller_config();
    let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-15, "{a} != {b}");
    close(c.plan.psi0_min, 10f64.to_radians());
    close(c.plan.min_rotation, 5f64.to_radians());
    close(c.limits.w_max, std::f64::consts::FRAC_PI_4);
    close(c.limits.alpha_max, std::f64::consts::FRAC_PI_2);
    assert_eq!(c.limits.v_max, 0.4);
    assert_eq!(c.limits.a_max, 0.25);
    assert_eq!(c.ts, 0.1);
    assert_eq!(c.tau, 60.0);
    assert_eq!(c.plan.tau1, 12.0);
    assert_eq!(c.plan.k_star, 3.0);
    assert_eq!((c.plan.k0_min, c.plan.k0_max), (1.5, 8.0));
    assert_eq!(c.gains.k1, [0.04, 0.06]);
    assert_eq!(c.gains.k2, [0.002, 0.003]);
    assert_eq!(c.psi_tc, 2.0);
    assert_eq!((c.fade_lo, c.fade_hi), (0.01, 0.02));
    assert_eq!(c.min_cos2_phi, ControllerConfig::default().min_cos2_phi);
}

#[test]
fn start_pose_is_in_radians_and_sources_map() {
    let s = load("l2-perspective");
    let p = s.start_pose();
    assert_eq!((p.x, p.y), (4.0, -9.0));
    assert!((p.phi - 40f64.to_radians()).abs() < 1e-15);
    assert!((s.psi0_deg() - (4.0f64 / -9.0).atan().to_degrees()).abs() < 1e-12);

    let s = with(&[
        "virtual_target.source=initial-current",
        "virtual_target.tz_norm=-2",
    ])
    .unwrap();
    assert_eq!(s.transfer_source(), TransferSource::InitialCurrent);
    let vt = s.virtual_target_config();
    assert_eq!(vt.source, TransferSource::InitialCurrent);
    assert_eq!(vt.tz_norm, -2.0);
}

// ---------------------------------------------------------------------------------------------
// Overrides
// ---------------------------------------------------------------------------------------------

#[test]
fn overrides_of_every_kind() {
    let s = Scenario::load_with_overrides(
        &path("l2-hypercatadioptric"),
        &sets(&[
            "start=[4,-9,-40]",                            // array of integers for numbers
            "camera.zeta=0.8",                             // nested float
            "virtual_target.source=initial-current",       // bare word as a string
            "noise_px=0",                                  // integer for a float
            "points.layout=\"band\"",                      // quoted string
            "seed = 7",                                    // spaces around '='
            "tracking={ dropout = 0.1, robust = \"on\" }", // inline table
            "description=a run with spaces",
        ]),
    )
    .unwrap();
    assert_eq!(s.start, [4.0, -9.0, -40.0]);
    assert_eq!(s.camera.zeta, Some(0.8));
    assert_eq!(s.virtual_target.source, SourceKind::InitialCurrent);
    assert_eq!(s.noise_px, 0.0);
    assert_eq!(s.points.layout, LayoutKind::Band);
    assert_eq!(s.seed, 7);
    assert_eq!(s.tracking.dropout, 0.1);
    assert_eq!(s.description, "a run with spaces");
    // Keys of the file not overridden are kept.
    assert_eq!(s.points.count, 60);
    assert_eq!(s.camera.f_px, 178.13692828863557);
}

#[test]
fn overrides_create_missing_tables_and_apply_in_order() {
    // MINIMAL has no [points] or [timing] table.
    let s = with(&["points.count=80", "timing.period_s=0.2", "points.count=100"]).unwrap();
    assert_eq!(s.points.count, 100);
    assert_eq!(s.points.r_max_m, 22.0); // the rest of [points] keeps its defaults
    assert_eq!(s.timing.period_s, 0.2);
}

#[test]
fn override_with_a_perspective_camera_table() {
    let s = with(&[
        "camera={ model = \"perspective\", f_px = 400, cx = 400, cy = 300, width = 800, \
         height = 600 }",
        "points.layout=band",
    ])
    .unwrap();
    assert_eq!(s.camera.calibration, Calibration::paper_perspective());
    assert_eq!(s.camera.model, ModelKind::Perspective);
}

#[test]
fn bad_override_syntax() {
    let e = set_err(&["noise_px"], "noise_px");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::BadOverride { .. }),
        "{e}"
    );
    assert!(e.to_string().contains("KEY=VALUE"), "{e}");

    let e = set_err(&["=1"], "=1");
    assert!(e.to_string().contains("KEY"), "{e}");

    let e = set_err(&["noise_px="], "noise_px");
    assert!(e.to_string().contains("empty"), "{e}");

    let e = set_err(&["points..count=3"], "points..count");
    assert!(e.to_string().contains("dotted key"), "{e}");

    let e = set_err(&["start=[4, -9"], "start");
    assert!(e.to_string().contains("not a valid TOML value"), "{e}");

    // A path through a value that is not a table.
    let e = set_err(&["start.x=1"], "start");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::BadOverride { .. }),
        "{e}"
    );
    assert!(e.to_string().contains("not a table"), "{e}");
    // ... and a table where the schema has a number (MINIMAL has no noise_px: it is created).
    let e = set_err(&["noise_px.x=1"], "noise_px");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::WrongType { .. }),
        "{e}"
    );
}

#[test]
fn override_of_an_unknown_key() {
    let e = set_err(&["points.cuont=5"], "points.cuont");
    let msg = e.to_string();
    assert!(
        matches!(e.kind(), ScenarioErrorKind::UnknownKey { .. }),
        "{msg}"
    );
    assert!(msg.contains("--set points.cuont=5"), "{msg}");
    assert!(msg.contains("did you mean \"points.count\""), "{msg}");
    assert_eq!(e.set_arg(), Some("points.cuont=5"));

    let e = set_err(&["frobnicate=1"], "frobnicate");
    assert!(e.to_string().contains("valid top-level keys"), "{e}");

    // A new table under an unknown name.
    let e = set_err(&["camra.zeta=1"], "camra");
    assert!(e.to_string().contains("did you mean \"camera\""), "{e}");
}

#[test]
fn override_of_a_wrong_type_or_range_names_the_set() {
    let e = set_err(&["noise_px=abc"], "noise_px");
    let msg = e.to_string();
    assert!(
        msg.starts_with("l2.toml: --set noise_px=abc: noise_px: expected a number"),
        "{msg}"
    );

    let e = set_err(&["camera.zeta=1.5"], "camera.zeta");
    assert_eq!(
        e.to_string(),
        "l2.toml: --set camera.zeta=1.5: camera.zeta = 1.5 is outside [0, 1]"
    );

    // A cross-field check is blamed on the override that set either key.
    let e = set_err(&["points.r_max_m=3"], "points.r_max_m");
    assert!(e.to_string().contains("--set points.r_max_m=3"), "{e}");

    // An unknown enum variant.
    let e = set_err(&["points.layout=square"], "points.layout");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::BadValue { .. }),
        "{e}"
    );

    // Replacing the camera table with an incomplete one.
    let e = set_err(&["camera={ model = \"unified\" }"], "camera.");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::MissingKey { .. }),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------------
// Bad files: every class names the file and the key
// ---------------------------------------------------------------------------------------------

#[test]
fn unknown_keys_top_level_and_nested() {
    let e = err_of(&top("nosie_px = 1"), "nosie_px");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::UnknownKey { .. }),
        "{e}"
    );
    assert!(e.to_string().contains("did you mean \"noise_px\""), "{e}");
    assert!(e.to_string().contains("(line 1)"), "{e}");

    let e = err_of(&tail("[points]\ncuont = 60"), "points.cuont");
    assert!(
        e.to_string()
            .starts_with("l2.toml: unknown key \"points.cuont\""),
        "{e}"
    );
    assert!(
        e.to_string().contains("did you mean \"points.count\""),
        "{e}"
    );
    let line = tail("[points]\ncuont = 60")
        .lines()
        .position(|l| l.starts_with("cuont"))
        .unwrap()
        + 1;
    assert!(e.to_string().contains(&format!("(line {line})")), "{e}");

    // A key in the wrong table.
    let e = err_of(&top("zeta = 0.9"), "zeta");
    assert!(
        e.to_string().contains("did you mean \"camera.zeta\""),
        "{e}"
    );

    // An unknown key in the camera table and an unknown table.
    err_of(
        &MINIMAL.replace("width = 800", "widht = 800"),
        "camera.widht",
    );
    let e = err_of(&tail("[robot]\nwheel_m = 0.1"), "robot");
    assert!(e.to_string().contains("valid top-level keys"), "{e}");
}

#[test]
fn missing_keys() {
    let e = err_of(&MINIMAL.replace("start = [4, -9, 40]", ""), "start");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::MissingKey { .. }),
        "{e}"
    );
    assert!(
        e.to_string().starts_with("l2.toml: missing key \"start\""),
        "{e}"
    );

    err_of("start = [4, -9, 40]\n", "camera");
    err_of(
        &MINIMAL.replace("f_px = 178.13692828863557", ""),
        "camera.f_px",
    );
    // zeta is required for the unified model (a validation error keyed camera.zeta).
    err_of(&MINIMAL.replace("zeta = 0.9", ""), "camera.zeta");
}

#[test]
fn wrong_types() {
    let e = err_of(&tail("[points]\ncount = \"many\""), "points.count");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::WrongType { .. }),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("points.count: expected an integer, found a string"),
        "{e}"
    );
    err_of(&tail("[points]\ncount = -3"), "points.count");
    err_of(&tail("[points]\ncount = 60.0"), "points.count");
    err_of(&top("noise_px = \"low\""), "noise_px");
    err_of(&top("seed = 1.5"), "seed");
    let e = err_of(&MINIMAL.replace("[4, -9, 40]", "[4, -9]"), "start");
    assert!(e.to_string().contains("an array of 3 numbers"), "{e}");
    err_of(&MINIMAL.replace("[4, -9, 40]", "[4, -9, \"40\"]"), "start");
    err_of(&MINIMAL.replace("[4, -9, 40]", "4"), "start");
    err_of(&top("points = 3"), "points");
    err_of(&tail("[control]\nk1 = [0.03]"), "control.k1");
    err_of(
        &MINIMAL.replace("width = 800", "width = -800"),
        "camera.width",
    );
    // Right type, wrong value: serde's message, with the key.
    let e = err_of(&tail("[points]\nlayout = \"square\""), "points.layout");
    assert!(e.to_string().contains("square"), "{e}");
    err_of(&tail("[tracking]\nrobust = \"maybe\""), "tracking.robust");
    err_of(
        &tail("[virtual_target]\nsource = \"target\""),
        "virtual_target.source",
    );
    err_of(
        &MINIMAL.replace("\"unified\"", "\"fisheye\""),
        "camera.model",
    );
}

#[test]
fn syntax_errors_name_the_file_and_line() {
    let e = Scenario::from_toml_str("start = [4, -9, 40\n", "l2.toml").unwrap_err();
    assert!(matches!(e.kind(), ScenarioErrorKind::Syntax { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.starts_with("l2.toml: invalid TOML"), "{msg}");
    assert!(msg.contains("line 1"), "{msg}");
}

#[test]
fn unreadable_file() {
    let e = Scenario::load(Path::new("/nonexistent/l9.toml")).unwrap_err();
    assert!(matches!(e.kind(), ScenarioErrorKind::Io { .. }), "{e}");
    assert!(e.to_string().contains("/nonexistent/l9.toml"), "{e}");
}

#[test]
fn start_checks() {
    let e = err_of(&MINIMAL.replace("[4, -9, 40]", "[0, 0, 10]"), "start");
    assert!(
        e.to_string().contains("is at the target: nothing to do"),
        "{e}"
    );
    let e = err_of(&MINIMAL.replace("[4, -9, 40]", "[4, -9, 95]"), "start");
    assert!(e.to_string().contains("(-90, 90)"), "{e}");
    err_of(&MINIMAL.replace("[4, -9, 40]", "[4, nan, 0]"), "start");
    // Tiny but non-zero offsets are fine.
    Scenario::from_toml_str(&MINIMAL.replace("[4, -9, 40]", "[0, -0.01, 0]"), "l2.toml").unwrap();
}

#[test]
fn range_checks_of_every_section() {
    let cases: &[(&str, &str)] = &[
        // top level
        ("noise_px=11", "noise_px"),
        ("noise_px=-0.1", "noise_px"),
        ("t_end_s=0", "t_end_s"),
        ("t_end_s=4000", "t_end_s"),
        ("t_end_s=inf", "t_end_s"),
        // camera
        ("camera.zeta=1.5", "camera.zeta"),
        ("camera.f_px=0", "camera.f_px"),
        ("camera.cx=nan", "camera.cx"),
        ("camera.height=0", "camera.height"),
        // points
        ("points.count=11", "points.count"),
        ("points.count=257", "points.count"),
        ("points.r_min_m=0", "points.r_min_m"),
        ("points.r_min_m=30", "points.r_min_m"),
        ("points.y_min_m=40", "points.y_min_m"),
        ("points.half_width_m=0", "points.half_width_m"),
        ("points.z_min_m=3", "points.z_min_m"),
        // tracking
        ("tracking.dropout=0.6", "tracking.dropout"),
        (
            "tracking.wrong_match_rate=-0.1",
            "tracking.wrong_match_rate",
        ),
        (
            "tracking.robust_threshold_sigma=0",
            "tracking.robust_threshold_sigma",
        ),
        // initial move
        ("initial_move.d0_m=0", "initial_move.d0_m"),
        ("initial_move.d0_m=11", "initial_move.d0_m"),
        ("initial_move.speed_mps=3", "initial_move.speed_mps"),
        // virtual target
        ("virtual_target.tz_norm=0", "virtual_target.tz_norm"),
        ("virtual_target.tz_norm=nan", "virtual_target.tz_norm"),
        // control
        ("control.tau_s=10", "control.tau1_s"),
        ("control.tau1_s=-1", "control.tau1_s"),
        ("control.k_star=0", "control.k_star"),
        ("control.k0_min=0", "control.k0_min"),
        ("control.k0_max=1.2", "control.k0_min"),
        ("control.psi0_min_deg=-1", "control.psi0_min_deg"),
        ("control.min_rotation_deg=90", "control.min_rotation_deg"),
        ("control.k1=[0.03, -0.05]", "control.k1"),
        ("control.k2=[nan, 0.002]", "control.k2"),
        ("control.psi_filter_s=0", "control.psi_filter_s"),
        ("control.fade_lo=0.06", "control.fade_lo"),
        ("control.fade_lo=-0.01", "control.fade_lo"),
        ("control.fade_hi=1.5", "control.fade_hi"),
        // reference views, odometry
        ("references.still_frames=0", "references.still_frames"),
        ("references.still_frames=101", "references.still_frames"),
        ("odometry.scale_error=0.5", "odometry.scale_error"),
        ("odometry.turn_scale_error=nan", "odometry.turn_scale_error"),
        ("odometry.drift_deg_per_m=-11", "odometry.drift_deg_per_m"),
        (
            "odometry.distance_noise_m=-0.001",
            "odometry.distance_noise_m",
        ),
        (
            "odometry.heading_noise_deg=inf",
            "odometry.heading_noise_deg",
        ),
        // approach
        ("approach.trigger_psi_deg=91", "approach.trigger_psi_deg"),
        ("approach.waypoint_psi_deg=0", "approach.waypoint_psi_deg"),
        (
            "approach.waypoint_distance_m=0",
            "approach.waypoint_distance_m",
        ),
        ("approach.v_max_mps=-1", "approach.v_max_mps"),
        ("approach.w_max_dps=0", "approach.w_max_dps"),
        ("approach.kv=0", "approach.kv"),
        ("approach.kw=nan", "approach.kw"),
        (
            "approach.waypoint_tolerance_m=0",
            "approach.waypoint_tolerance_m",
        ),
        ("approach.enter_psi_deg=50", "approach.enter_psi_deg"),
        ("approach.stall_s=0", "approach.stall_s"),
        ("approach.a_max_mps2=0", "approach.a_max_mps2"),
        ("approach.alpha_max_dps2=-1", "approach.alpha_max_dps2"),
        (
            "approach.turn_tolerance_deg=0",
            "approach.turn_tolerance_deg",
        ),
        ("approach.min_law_s=10", "control.tau1_s"),
        ("approach.heading_limit_deg=0", "approach.heading_limit_deg"),
        // limits
        ("limits.v_max_mps=0", "limits.v_max_mps"),
        ("limits.w_max_dps=-30", "limits.w_max_dps"),
        ("limits.a_max_mps2=0", "limits.a_max_mps2"),
        ("limits.alpha_max_dps2=0", "limits.alpha_max_dps2"),
        // timing
        ("timing.period_s=0", "timing.period_s"),
        ("timing.period_s=11", "timing.period_s"),
        // tolerance
        ("tolerance.position_m=0", "tolerance.position_m"),
        ("tolerance.orientation_deg=-1", "tolerance.orientation_deg"),
    ];
    for (arg, key) in cases {
        let e = set_err(&[arg], key);
        assert!(
            matches!(e.kind(), ScenarioErrorKind::Invalid { .. }),
            "{arg}: {e}"
        );
        assert_eq!(e.key(), Some(*key), "{arg}: {e}");
        assert_eq!(e.set_arg(), Some(*arg), "{e}");
    }
    // The edges of the ranges are accepted.
    with(&[
        "noise_px=10",
        "t_end_s=3600",
        "points.count=12",
        "tracking.dropout=0.5",
        "initial_move.d0_m=10",
        "initial_move.speed_mps=2",
        "control.tau1_s=0",
        "control.k0_max=1.5",
        "control.fade_lo=0",
        "control.fade_hi=1",
        "control.k1=[0, 0]",
        "timing.period_s=10",
        "virtual_target.tz_norm=-1",
        "approach.trigger_psi_deg=90",
        "approach.waypoint_psi_deg=45",
        "approach.enter_psi_deg=45",
        "approach.heading_limit_deg=180",
        "approach.min_law_s=18.5",
    ])
    .unwrap();
    let e = set_err(&["approach.mode=sometimes"], "approach.mode");
    assert!(e.to_string().contains("sometimes"), "{e}");
    with(&["points.count=256", "camera.zeta=0", "seed=0"]).unwrap();
}

#[test]
fn range_errors_from_the_file_give_the_line() {
    let text = MINIMAL.replace("zeta = 0.9", "zeta = 1.5");
    let e = err_of(&text, "camera.zeta");
    let line = text.lines().position(|l| l.starts_with("zeta")).unwrap() + 1;
    assert_eq!(
        e.to_string(),
        format!("l2.toml: camera.zeta = 1.5 is outside [0, 1] (line {line})")
    );
    // A perspective camera with a zeta.
    let text = MINIMAL.replace("\"unified\"", "\"perspective\"");
    err_of(&text, "camera.zeta");
}

#[test]
fn load_names_the_path() {
    let dir = std::env::temp_dir().join(format!("scenario-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad-l2.toml");
    std::fs::write(&file, tail("[points]\ncuont = 60")).unwrap();
    let e = Scenario::load(&file).unwrap_err();
    assert!(e.to_string().contains("bad-l2.toml"), "{e}");
    assert!(e.to_string().contains("points.cuont"), "{e}");
    let e = Scenario::load_with_overrides(&path("l1-perspective"), &sets(&["noise_px=abc"]))
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("l1-perspective.toml: --set noise_px=abc"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Domain warning
// ---------------------------------------------------------------------------------------------

#[test]
fn domain_warning_beside_the_target() {
    // With the approach (the default) a start beside the target is in the domain.
    for start in ["[8, -1, 0]", "[5, 0, 0]", "[-9, 4, 0]", "[12, -9, 0]"] {
        let arg = format!("start={start}");
        assert_eq!(with(&[&arg]).unwrap().domain_warning(), None, "{start}");
    }
    // Without it, or with a trigger above |psi0|, the start is warned about.
    let s = with(&["start=[8, -1, 0]", "approach.mode=off"]).unwrap();
    let w = s
        .domain_warning()
        .expect("a start beside the target must be warned about");
    assert!(w.contains("beside the target"), "{w}");
    assert!(w.contains("verified domain"), "{w}");
    assert!(w.contains("may fail"), "{w}");
    assert!(w.contains("approach.mode = \"off\""), "{w}");
    let s = with(&["start=[8, -1, 0]", "approach.trigger_psi_deg=90"]).unwrap();
    assert!(s.domain_warning().is_some());

    for start in ["[5, 0, 0]", "[-9, 4, 0]", "[12, -9, 0]"] {
        let arg = format!("start={start}");
        let s = with(&[&arg, "approach.mode=off"]).unwrap();
        assert!(s.domain_warning().is_some(), "{start}");
    }
    // In front of the target, and just inside the domain.
    for start in ["[2, 8, 0]", "[-10, -9, 0]"] {
        let arg = format!("start={start}");
        let s = with(&[&arg]).unwrap();
        assert_eq!(s.domain_warning(), None, "{start}");
    }
}

#[test]
fn domain_warning_for_a_perspective_camera_facing_away() {
    let s = Scenario::load_with_overrides(&path("l2-perspective"), &sets(&["start=[4,-9,70]"]))
        .unwrap();
    let w = s.domain_warning().unwrap();
    assert!(w.contains("facing away"), "{w}");
    // The same start with an omnidirectional camera is fine.
    let s =
        Scenario::load_with_overrides(&path("l2-paracatadioptric"), &sets(&["start=[4,-9,70]"]))
            .unwrap();
    assert_eq!(s.domain_warning(), None);
    // A perspective camera with the ring scene.
    let s = Scenario::load_with_overrides(&path("l1-perspective"), &sets(&["points.layout=ring"]))
        .unwrap();
    assert!(s.domain_warning().unwrap().contains("ring"));
}

// ---------------------------------------------------------------------------------------------
// Round trip of random valid values
// ---------------------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn keys_round_trip(
        x in -20.0f64..20.0,
        y in -20.0f64..-0.5,
        phi in -89.0f64..89.0,
        seed in 0u64..u64::MAX / 2,
        noise in 0.0f64..10.0,
        zeta in 0.0f64..=1.0,
        count in 12usize..=256,
        band in any::<bool>(),
        current in any::<bool>(),
        period in 0.01f64..10.0,
        k1 in prop::array::uniform2(0.0f64..1.0),
    ) {
        let s = with(&[
            &format!("start=[{x:?}, {y:?}, {phi:?}]"),
            &format!("seed={seed}"),
            &format!("noise_px={noise:?}"),
            &format!("camera.zeta={zeta:?}"),
            &format!("points.count={count}"),
            &format!("points.layout={}", if band { "band" } else { "ring" }),
            &format!(
                "virtual_target.source={}",
                if current { "initial-current" } else { "initial-target" }
            ),
            &format!("timing.period_s={period:?}"),
            &format!("control.k1=[{:?}, {:?}]", k1[0], k1[1]),
        ])
        .unwrap();
        prop_assert_eq!(s.start, [x, y, phi]);
        prop_assert_eq!(s.seed, seed);
        prop_assert_eq!(s.noise_px, noise);
        prop_assert_eq!(s.camera.zeta, Some(zeta));
        prop_assert_eq!(s.points.count, count);
        prop_assert_eq!(s.timing.period_s, period);
        prop_assert_eq!(s.control.k1, k1);
        let text = s.to_toml_string().unwrap();
        let back = Scenario::from_toml_str(&text, "round-trip.toml").unwrap();
        prop_assert_eq!(back, s);
    }
}

// ---------------------------------------------------------------------------------------------
// The process graph's declarations
// ---------------------------------------------------------------------------------------------

#[test]
fn services_tables_and_the_short_form() {
    let s = Scenario::from_toml_str(
        &tail(
            "[services.camera]\ncommand = [\"python3\", \"cam.py\"]\nargs = [\"--device\", \"0\"]\n\
             env = { CAM_GAIN = \"2\" }\ncpu = 1\nsubscribes = []\n\n\
             [services.observer]\ncommand = \"my-observer\"\nsubscribes = [\"telemetry\"]",
        ),
        "l2.toml",
    )
    .unwrap();
    let camera = s.services.get("camera").unwrap();
    assert_eq!(
        camera.command.as_deref(),
        Some(&["python3".to_owned(), "cam.py".to_owned()][..])
    );
    assert_eq!(camera.args, ["--device", "0"]);
    assert_eq!(camera.env["CAM_GAIN"], "2");
    assert_eq!(camera.cpu, Some(1));
    assert_eq!(camera.subscribes, Some(vec![]));
    assert_eq!(camera.publishes, None); // the built-in camera's
    let observer = s.services.get("observer").unwrap();
    assert_eq!(observer.command, Some(vec!["my-observer".to_owned()]));
    assert_eq!(observer.subscribes, Some(vec!["telemetry".to_owned()]));
    // Written out and read back as it was.
    let back = Scenario::from_toml_str(&s.to_toml_string().unwrap(), "round-trip.toml").unwrap();
    assert_eq!(back, s);

    // `services.camera = "..."` is short for its command.
    let s = with(&["services.camera=my-camera"]).unwrap();
    assert_eq!(
        s.services.get("camera").unwrap().command,
        Some(vec!["my-camera".to_owned()])
    );
    // The short form in the file, a key of its table from the command line.
    let s = Scenario::from_toml_str_with_overrides(
        &top("services = { camera = \"my-camera\" }"),
        "l2.toml",
        &sets(&["services.camera.cpu=1"]),
    )
    .unwrap();
    let camera = s.services.get("camera").unwrap();
    assert_eq!(camera.command, Some(vec!["my-camera".to_owned()]));
    assert_eq!(camera.cpu, Some(1));
    // No [services]: nothing declared, every built-in as it is.
    assert!(with(&[]).unwrap().services.is_empty());
}

#[test]
fn bad_services_name_the_key() {
    for (arg, key) in [
        ("services.camera.command=[]", "services.camera.command"),
        ("services.camera.command=[\"\"]", "services.camera.command"),
        ("services.camera.cpu=1024", "services.camera.cpu"),
        ("services.cam.env={ \"A=B\" = \"1\" }", "services.cam.env"),
    ] {
        let e = set_err(&[arg], key);
        assert!(
            matches!(e.kind(), ScenarioErrorKind::Invalid { .. }),
            "{arg}: {e}"
        );
        assert_eq!(e.key(), Some(key), "{arg}: {e}");
    }
    // A name that cannot name a log file.
    err_of(&tail("[services.\"a b\"]\ncpu = 0"), "services.a b");
    let e = set_err(&["services.camera.cpu=-1"], "services.camera.cpu");
    assert!(
        matches!(e.kind(), ScenarioErrorKind::WrongType { .. }),
        "{e}"
    );
    let e = set_err(&["services.camera=5"], "services.camera");
    assert!(
        e.to_string()
            .contains("a service table, or its command as a string"),
        "{e}"
    );
    let e = set_err(&["services.camera.publish=[]"], "services.camera.publish");
    assert!(
        e.to_string()
            .contains("did you mean \"services.camera.publishes\""),
        "{e}"
    );
    // The old per-service CPU table says where its keys went.
    let e = err_of(
        &tail("[services.affinity]\ncamera = 0"),
        "services.affinity.camera",
    );
    assert!(
        e.to_string()
            .contains("did you mean \"services.camera.cpu\""),
        "{e}"
    );
}

#[test]
fn a_check_of_the_callers_is_reported_like_a_range_check() {
    let check = |s: &Scenario| match s.services.get("camera") {
        Some(c) if c.subscribes.as_ref().is_some_and(|t| t.is_empty()) => {
            Err(trifocal_pipeline::scenario::InvalidValue::new(
                "services.camera.subscribes",
                "services.camera.subscribes: the check says no",
            )
            .with_related("timing.mode"))
        }
        _ => Ok(()),
    };
    let text = tail("[services.camera]\nsubscribes = []");
    let e = Scenario::from_toml_str_checked(&text, "l2.toml", &[], &check).unwrap_err();
    let line = text
        .lines()
        .position(|l| l.starts_with("subscribes"))
        .unwrap()
        + 1;
    assert_eq!(
        e.to_string(),
        format!("l2.toml: services.camera.subscribes: the check says no (line {line})")
    );
    // Blamed on the override of a related key.
    let e =
        Scenario::from_toml_str_checked(&text, "l2.toml", &sets(&["timing.mode=lockstep"]), &check)
            .unwrap_err();
    assert_eq!(e.set_arg(), Some("timing.mode=lockstep"));
    Scenario::from_toml_str_checked(MINIMAL, "l2.toml", &[], &check).unwrap();
}

#[test]
fn the_world_and_its_rendering_are_checked_and_mapped() {
    let s = with(&[
        "world.x_min_m=-8",
        "world.texture=\"checker\"",
        "render.noise_grey=0",
        "render.supersampling=1",
    ])
    .unwrap();
    let w = s.world.settings();
    assert_eq!(w.room.x_min_m, -8.0);
    assert!(w.blocks.is_empty());
    let furnished = with(&["world.blocks=[{ x_m = [-1, 1], y_m = [6, 7], top_z_m = 2 }]"]).unwrap();
    assert_eq!(
        furnished.world.settings().blocks,
        [trifocal_vision::render::Block {
            x_m: [-1.0, 1.0],
            y_m: [6.0, 7.0],
            top_z_m: 2.0
        }]
    );
    assert_eq!(w.texture, trifocal_vision::render::TextureKind::Checker);
    assert_eq!(s.render.settings().noise_grey, 0.0);
    for (set, needle) in [
        (
            "world.x_min_m=20",
            "world.x_min_m = 20 must be < world.x_max_m = 15",
        ),
        ("world.floor_z_m=0.2", "world.floor_z_m = 0.2 is outside"),
        // An absurd but finite texel: terabytes of texture, refused with the way out.
        (
            "world.texel_m=1e-5",
            "use a larger texel, a smaller room or fewer blocks",
        ),
        (
            "render.supersampling=9",
            "render.supersampling = 9 is outside [1, 4]",
        ),
        ("render.gain=0", "render.gain = 0 is outside (0, 16]"),
        (
            "render.blur_px=nan",
            "render.blur_px = NaN must be a finite number",
        ),
        ("world.texture=\"bricks\"", "world.texture"),
        (
            "world.blocks=[{ x_m = [-1, 1], y_m = [5, 4], top_z_m = 2 }]",
            "world.blocks[0]: x_m = [-1, 1], y_m = [5, 4]: a block needs x0 < x1 and y0 < y1",
        ),
        (
            "world.blocks=[{ x_m = [-1, 1], y_m = [4, 5], top_z_m = 2 }, { x_m = [10, 20], y_m = [4, 5], top_z_m = 2 }]",
            "world.blocks[1]: x_m = [10, 20], y_m = [4, 5] is not inside the room",
        ),
        (
            "world.blocks=[{ x_m = [-1, 1], y_m = [4, 5], top_z_m = -0.2 }]",
            "world.blocks[0]: top_z_m = -0.2: a block rises above the cameras",
        ),
        (
            "world.blocks=[{ x_m = [3, 5], y_m = [-10, -8], top_z_m = 2 }]",
            "world.blocks[0]: the start (4 m, -9 m) is inside the block",
        ),
        (
            "world.blocks=[{ x_m = [-1, 1], y_m = [-0.05, 1], top_z_m = 2 }]",
            "world.blocks[0]: the target (the origin) is inside the block",
        ),
        (
            "world.blocks=[{ x_m = [-1, 1], y_m = [4, 5], top = 2 }]",
            "unknown key \"world.blocks.top\"; valid keys in [world.blocks]: x_m, y_m, top_z_m",
        ),
    ] {
        let e = with(&[set]).expect_err(set);
        assert!(e.to_string().contains(needle), "{set}: {e}");
    }
}

// ---------------------------------------------------------------------------------------------
// camera.output
// ---------------------------------------------------------------------------------------------

#[test]
fn camera_output_is_features_unless_images_are_asked_for() {
    use trifocal_pipeline::scenario::CameraOutput;
    assert_eq!(with(&[]).unwrap().camera.output, CameraOutput::Features);
    let s = with(&["camera.output=images"]).unwrap();
    assert_eq!(s.camera.output, CameraOutput::Images);
    // The calibration around it is read as before.
    assert_eq!(s.camera.width, 800);
    let e = set_err(&["camera.output=pixels"], "camera.output");
    assert!(e.to_string().contains("features"), "{e}");
    // A calibration error still names its key.
    set_err(&["camera.widht=800"], "camera.widht");
}

#[test]
fn injected_tracking_faults_are_refused_for_image_runs() {
    for key in ["tracking.dropout", "tracking.wrong_match_rate"] {
        let e = set_err(&["camera.output=images", &format!("{key}=0.1")], key);
        assert!(e.to_string().contains("camera.output"), "{e}");
        assert!(with(&[&format!("{key}=0.1")]).is_ok());
    }
}

/// `[camera] calibration = "FILE"` reads another tool's calibration (OpenCV FileStorage,
/// Kalibr) relative to the scenario file, in place of the calibration keys; the scenario then
/// holds it key by key (a run records it so), and it reads back equal.
#[test]
fn a_camera_calibration_file_gives_the_calibration() {
    let data =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../geometry/tests/data/calibrations");
    let dir = std::env::temp_dir().join(format!("trifocal-calibration-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(data.join("omnidir-hyper.yaml"), dir.join("mirror.yaml")).unwrap();
    std::fs::copy(data.join("kalibr-camchain.yaml"), dir.join("camchain.yaml")).unwrap();
    let scenario = |camera: &str| {
        let path = dir.join("run.toml");
        std::fs::write(
            &path,
            format!("start = [4, -9, 40]\n\n[camera]\n{camera}\n"),
        )
        .unwrap();
        Scenario::load(&path)
    };
    let s = scenario("calibration = \"mirror.yaml\"\noutput = \"images\"").unwrap();
    assert_eq!(s.camera.model, ModelKind::Unified);
    assert_eq!(s.camera.zeta, Some(0.9));
    assert_eq!(s.camera.fy_px, Some(176.5));
    assert_eq!(s.camera.skew_px, 0.75);
    assert!(!s.camera.distortion.is_none());
    let back = Scenario::from_toml_str(&s.to_toml_string().unwrap(), "recorded.toml").unwrap();
    assert_eq!(back, s);
    let chain = scenario("calibration = \"camchain.yaml\"\ncalibration_camera = \"cam1\"").unwrap();
    assert_eq!(chain.camera.model, ModelKind::Perspective);
    assert_eq!(chain.camera.width, 800);
    // The file and the keys both: one or the other.
    let e = scenario("calibration = \"mirror.yaml\"\nf_px = 180")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("camera.calibration") && e.contains("camera.f_px"),
        "{e}"
    );
    assert!(e.contains("keep one or the other"), "{e}");
    let e = scenario("calibration = \"missing.yaml\"")
        .unwrap_err()
        .to_string();
    assert!(e.contains("run.toml") && e.contains("missing.yaml"), "{e}");
    let e = scenario("calibration_camera = \"cam1\"\nmodel = \"perspective\"\nf_px = 400\ncx = 400\ncy = 300\nwidth = 800\nheight = 600")
        .unwrap_err()
        .to_string();
    assert!(e.contains("set camera.calibration too"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
