//! A run's length is bounded at load: keys each within their range whose combination asks for
//! an absurd number of control steps (or of recorded image bytes) are refused with a message
//! naming the keys, their values and the count (`scenario::MAX_STEPS`, docs/SCENARIOS.md).

use trifocal_pipeline::runner::RunLength;
use trifocal_pipeline::scenario::{MAX_STEPS, Scenario, ScenarioError, ScenarioErrorKind};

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

fn with(args: &[&str]) -> Result<Scenario, ScenarioError> {
    let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    Scenario::from_toml_str_with_overrides(MINIMAL, "l2.toml", &args)
}

/// The rejection of `args`: at `key`, blamed on the last override, its message containing
/// every one of `parts`.
fn rejected(args: &[&str], key: &str, parts: &[&str]) -> String {
    let e = with(args).expect_err(&format!("{args:?} was accepted"));
    assert!(
        matches!(e.kind(), ScenarioErrorKind::Invalid { .. }),
        "{args:?}: {e}"
    );
    assert_eq!(e.key(), Some(key), "{args:?}: {e}");
    assert_eq!(e.set_arg(), args.last().copied(), "{e}");
    let text = e.to_string();
    assert!(text.starts_with("l2.toml: "), "{text}");
    for p in parts {
        assert!(text.contains(p), "{args:?}: {text:?} lacks {p:?}");
    }
    text
}

#[test]
fn a_period_too_short_for_the_run_is_refused_with_the_keys_and_the_step_count() {
    let text = rejected(
        &["timing.period_s=1e-9"],
        "timing.period_s",
        &[
            "t_end_s = 100 s",
            "timing.period_s = 0.000000001 s",
            "100000000000 for t_end_s / timing.period_s",
            &format!("more than the {MAX_STEPS} allowed"),
        ],
    );
    // The initial move's share is counted too (1 m at 0.1 m/s: 10 s, and 2 x 30 still frames).
    assert!(text.contains("10000000062 for the initial move"), "{text}");
    // A period that would overflow an integer count is still a count, not a panic.
    rejected(
        &["t_end_s=3600", "timing.period_s=1e-300"],
        "timing.period_s",
        &["3.600e303 for t_end_s / timing.period_s"],
    );
    // t_end_s is blamed when it is what was overridden last.
    let e = with(&["timing.period_s=0.0005", "t_end_s=3600"]).unwrap_err();
    assert_eq!(e.set_arg(), Some("t_end_s=3600"), "{e}");
    assert!(e.to_string().contains("7200000 for t_end_s"), "{e}");
}

#[test]
fn a_slow_initial_move_is_refused_by_its_duration_or_its_step_count() {
    // 1 m at 1e-9 m/s: 1e9 s of driving (the in-process run asked for 400 GB).
    rejected(
        &["initial_move.speed_mps=1e-9"],
        "initial_move.speed_mps",
        &[
            "initial_move.speed_mps = 0.000000001 m/s",
            "initial_move.d0_m = 1 m",
            "1.000e9 s",
            "more than the 3600 s allowed",
        ],
    );
    // 1000 s of move is fine at the default period, but not at 0.1 ms: the move's steps.
    assert!(with(&["initial_move.speed_mps=0.001"]).is_ok());
    rejected(
        &["initial_move.speed_mps=0.001", "timing.period_s=1e-4"],
        "initial_move.speed_mps",
        &["10000062 for the initial move", "1000000 for t_end_s"],
    );
}

#[test]
fn an_hour_at_one_kilohertz_is_within_the_bound_and_counted_as_the_runner_counts() {
    let s = with(&["t_end_s=3600", "timing.period_s=0.001"]).unwrap();
    assert_eq!(s.law_steps(), 3_600_000);
    // The move's 10 000 steps, the 2 x 30 still frames of the reference views, and 2.
    assert_eq!(s.move_steps(), 10_062);
    assert!(s.max_steps() <= MAX_STEPS);
    assert_eq!(RunLength::new(&s).max_steps(), s.max_steps());
    // Realtime: the move's margin (a quarter and 5 frames) is in the count.
    let r = with(&[
        "t_end_s=3600",
        "timing.period_s=0.001",
        "timing.mode=realtime",
    ])
    .unwrap();
    assert_eq!(r.move_steps(), 10_060 + 2_515 + 5 + 2);
    assert_eq!(RunLength::new(&r).max_steps(), r.max_steps());
    // Just beyond the bound (an hour at 0.86 ms: 4 186 047 + 11 690 + 1 steps): refused.
    rejected(
        &["t_end_s=3600", "timing.period_s=0.00086"],
        "timing.period_s",
        &["4197738 control steps"],
    );
}

#[test]
fn recording_more_image_bytes_than_the_disk_budget_is_refused() {
    let dir = std::env::temp_dir().join("trifocal-bounds-recording-not-created");
    let record = format!("images.record={:?}", dir.display().to_string());
    let base = ["camera.output=images", record.as_str()];
    // The default 333 frames of 800x600 (160 MB) are fine.
    assert!(with(&base).is_ok());
    // An hour at 100 Hz is 360 000 frames and the move's 1062 (+1): 161 GiB.
    let args = [&base[..], &["t_end_s=3600", "timing.period_s=0.01"]].concat();
    let e = with(&args).unwrap_err();
    assert_eq!(e.key(), Some("images.record"), "{e}");
    let text = e.to_string();
    for p in [
        "361063 frames of 800x600 px",
        "161.4 GiB",
        "more than the 64 GiB allowed",
    ] {
        assert!(text.contains(p), "{text:?} lacks {p:?}");
    }
    assert!(!dir.exists());
}
