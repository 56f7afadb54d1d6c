//! The closed loop driven from rendered images (`camera.output = "images"`), in one process:
//! the world rendered through the camera model, SIFT association at the start, the drift-free
//! tracker every frame. Runs reach the target as feature-mode runs do; a start the teach image
//! cannot be associated with is refused with the numbers.

mod support;

use support::scenario;
use trifocal_pipeline::output::Summary;
use trifocal_pipeline::runner::{RunError, run_in_process};

/// Runs `name` from images with `overrides`; prints and returns the summary.
fn image_run(name: &str, overrides: &[&str]) -> Summary {
    let mut all = vec!["camera.output=images"];
    all.extend_from_slice(overrides);
    let s = scenario(name, &all);
    let r = run_in_process(&s).unwrap_or_else(|e| panic!("{name}: {e}"));
    let label = format!("{name} {}", overrides.join(" "));
    let sum = Summary::new(&label, &s, "in-process", &r);
    let rendered = r.rendered.as_ref().expect("an image run keeps its images");
    assert_eq!(rendered.last.width(), s.camera.width);
    eprintln!(
        "{label:40} error {:.4} m {:.4} deg, failure {:?}, camera p50 {:.1} ms",
        sum.final_error.position_m,
        sum.final_error.orientation_deg,
        sum.failure,
        r.latency
            .stage("camera")
            .map_or(0.0, |h| h.value_at_quantile(0.5) as f64 / 1e6)
    );
    sum
}

/// Every run converges within the scenario's tolerance (5 cm, 1 deg by default).
fn converges(name: &str, overrides: &[&str]) -> Summary {
    let sum = image_run(name, overrides);
    assert_eq!(sum.failure, None, "{name} {overrides:?}");
    assert!(sum.converged, "{name} {overrides:?}: {:?}", sum.final_error);
    sum
}

#[test]
fn a_hypercatadioptric_run_from_images_converges() {
    converges("l1-hypercatadioptric", &["seed=1"]);
}

#[test]
fn a_paracatadioptric_run_from_images_converges() {
    converges("l2-paracatadioptric", &["seed=2"]);
}

#[test]
fn a_start_that_shares_too_few_features_with_the_teach_image_is_refused() {
    // Facing a side wall, a perspective camera sees nothing of the target view.
    let s = scenario(
        "l1-perspective",
        &[
            "camera.output=images",
            "start=[0, -11, 85]",
            "approach.mode=off",
        ],
    );
    match run_in_process(&s) {
        Err(e @ RunError::CameraStart(_)) => {
            let msg = e.to_string();
            assert!(msg.contains("shares only"), "{msg}");
            assert!(msg.contains("at least 12"), "{msg}");
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(r) => panic!("ran: {:?}", r.failure),
    }
}

/// The perspective camera from L3: its scene near the target is mostly the wall ahead, on
/// which the loop's tensor is barely determined (the robust estimator used to settle in a wrong
/// solution there, 0.5-2 m from the target); the tracker takes its tracks back from the teach
/// image.
#[test]
fn a_perspective_run_from_images_converges_from_l3() {
    converges("l3-perspective", &["seed=1"]);
}

/// The README's tables: every camera, L1-L3 x 3 seeds (~8 min in release).
#[test]
#[ignore = "about 8 minutes; run with cargo test --release -p trifocal-pipeline --test image_runs -- --ignored --nocapture"]
fn every_start_and_camera_from_images() {
    let mut failed = Vec::new();
    for camera in ["hypercatadioptric", "paracatadioptric", "perspective"] {
        for case in ["l1", "l2", "l3"] {
            for seed in 1..=3 {
                let name = format!("{case}-{camera}");
                let seed = format!("seed={seed}");
                let sum = image_run(&name, &[&seed]);
                if !(sum.converged && sum.failure.is_none()) {
                    failed.push(format!("{name} {seed}"));
                }
            }
        }
    }
    assert!(failed.is_empty(), "did not converge: {failed:?}");
}
