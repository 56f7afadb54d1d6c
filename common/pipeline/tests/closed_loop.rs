//! The whole method in one process on the paper's scenarios: noise-free and noisy runs of L1,
//! L2, L3 with each camera reach the target; the same seed gives the same steps.csv.

mod support;

use support::scenario;
use trifocal_pipeline::output::{Summary, write_steps_csv};
use trifocal_pipeline::runner::{Failure, RunError, RunRecord, run_in_process};
use trifocal_pipeline::scenario::Scenario;

fn run(name: &str, overrides: &[&str]) -> (Scenario, RunRecord) {
    let s = scenario(name, overrides);
    let r = run_in_process(&s).unwrap_or_else(|e| panic!("{name}: {e}"));
    (s, r)
}

const CASES: [&str; 3] = ["l1", "l2", "l3"];
const CAMERAS: [&str; 3] = ["perspective", "paracatadioptric", "hypercatadioptric"];

fn summary(name: &str, s: &Scenario, r: &RunRecord) -> Summary {
    let sum = Summary::new(name, s, "in-process", r);
    eprintln!(
        "{name:32} error {:.4} m {:.4} deg, max |v| {:.3} m/s, failure {:?}",
        sum.final_error.position_m, sum.final_error.orientation_deg, sum.max_abs_v_mps, sum.failure
    );
    sum
}

/// The accuracy requirement the README states ("Results", "Accuracy requirement"): noise-free,
/// every case ends within 1 mm and 0.01 deg; at 0.5 px, every case and seed converges (no
/// failure, within the default tolerance) and ends within 1 cm and 0.05 deg with an
/// omnidirectional camera, 3 cm and 0.2 deg with the perspective one. With raw frames
/// (`estimator.kind = "none"`): 2.5 cm and 0.1 deg, 5 cm and 0.2 deg.
const NOISE_FREE: (f64, f64) = (0.001, 0.01);
const NOISY_OMNI: (f64, f64) = (0.01, 0.05);
const NOISY_PERSPECTIVE: (f64, f64) = (0.03, 0.2);
const RAW_OMNI: (f64, f64) = (0.025, 0.1);
const RAW_PERSPECTIVE: (f64, f64) = (0.05, 0.2);

/// Asserts the requirement `(position m, orientation deg)` and `converged` on one run.
fn assert_meets(label: &str, sum: &Summary, (pos, ori): (f64, f64)) {
    assert_eq!(sum.failure, None, "{label}");
    assert!(
        sum.final_error.position_m <= pos && sum.final_error.orientation_deg <= ori,
        "{label}: {:?} against the requirement {pos} m, {ori} deg",
        sum.final_error
    );
    assert!(
        sum.converged,
        "{label}: not converged: {:?}",
        sum.final_error
    );
}

#[test]
fn noise_free_runs_end_within_a_millimetre() {
    for case in CASES {
        for cam in CAMERAS {
            let name = format!("{case}-{cam}");
            let (s, r) = run(&name, &["noise_px=0"]);
            let sum = summary(&name, &s, &r);
            assert_meets(&name, &sum, NOISE_FREE);
        }
    }
}

/// Every case and camera over seeds 1-3, with `extra` settings, meets the requirement
/// `(omnidirectional, perspective)` at 0.5 px (and no command reaches the 0.5 m/s bound).
fn every_case_meets_the_noisy_requirement(extra: &str, (omni, perspective): RequirementPair) {
    for case in CASES {
        for cam in CAMERAS {
            let requirement = if cam == "perspective" {
                perspective
            } else {
                omni
            };
            for seed in 1..=3 {
                let name = format!("{case}-{cam}");
                let (s, r) = run(&name, &[&format!("seed={seed}"), extra]);
                let label = format!("{name} seed {seed} {extra}");
                let sum = summary(&label, &s, &r);
                assert_meets(&label, &sum, requirement);
                assert!(sum.max_abs_v_mps < 0.5, "{label}: {}", sum.max_abs_v_mps);
            }
        }
    }
}

/// (position m, orientation deg) for the omnidirectional cameras and for the perspective one.
type RequirementPair = ((f64, f64), (f64, f64));

#[test]
fn noisy_runs_meet_the_accuracy_requirement() {
    // The default, named.
    every_case_meets_the_noisy_requirement(
        "estimator.kind=\"ekf\"",
        (NOISY_OMNI, NOISY_PERSPECTIVE),
    );
}

/// Raw frames (`estimator.kind = "none"`, the law reading every frame's tensor) still meet the
/// looser requirement the project had before the pose filter.
#[test]
fn raw_frames_meet_the_looser_requirement() {
    every_case_meets_the_noisy_requirement("estimator.kind=\"none\"", (RAW_OMNI, RAW_PERSPECTIVE));
}

/// The odometry error model at three times its defaults.
fn three_times_the_odometry_errors() -> Vec<String> {
    let d = trifocal_pipeline::scenario::OdometryErrors::default();
    vec![
        format!("odometry.scale_error={}", 3.0 * d.scale_error),
        format!("odometry.turn_scale_error={}", 3.0 * d.turn_scale_error),
        format!("odometry.drift_deg_per_m={}", 3.0 * d.drift_deg_per_m),
        format!("odometry.distance_noise_m={}", 3.0 * d.distance_noise_m),
        format!("odometry.heading_noise_deg={}", 3.0 * d.heading_noise_deg),
    ]
}

/// Odometry three times as wrong as the default model (scale, wheelbase, drift, noise): the
/// scale and every step come from it, and every case still meets the requirement.
#[test]
fn odometry_three_times_as_wrong_as_the_default_still_meets_the_requirement() {
    let sets = three_times_the_odometry_errors();
    for case in CASES {
        for (cam, requirement) in [
            ("hypercatadioptric", NOISY_OMNI),
            ("perspective", NOISY_PERSPECTIVE),
        ] {
            for seed in 1..=2 {
                let name = format!("{case}-{cam}");
                let seed_set = format!("seed={seed}");
                let mut all: Vec<&str> = sets.iter().map(String::as_str).collect();
                all.push(&seed_set);
                let (s, r) = run(&name, &all);
                let label = format!("{name} seed {seed}, 3x odometry errors");
                assert_meets(&label, &summary(&label, &s, &r), requirement);
            }
        }
    }
}

/// With odometry three times as wrong as the default the pose filter (the default) ends no
/// farther off than the raw frames do (median over the cases and seeds, 10% of slack).
#[test]
fn with_bad_odometry_the_pose_filter_does_no_worse_than_raw_frames() {
    let ekf = "estimator.kind=\"ekf\"";
    let x3 = three_times_the_odometry_errors();
    let median_error = |kind: &str| {
        let mut errors = Vec::new();
        for case in CASES {
            for cam in ["hypercatadioptric", "perspective"] {
                for seed in 1..=3 {
                    let name = format!("{case}-{cam}");
                    let seed_set = format!("seed={seed}");
                    let mut sets: Vec<&str> = x3.iter().map(String::as_str).collect();
                    sets.extend([seed_set.as_str(), kind]);
                    let (s, r) = run(&name, &sets);
                    let sum = summary(&name, &s, &r);
                    assert!(
                        sum.converged,
                        "{name} seed {seed} {kind}: {:?}",
                        sum.final_error
                    );
                    errors.push(sum.final_error.position_m);
                }
            }
        }
        errors.sort_by(f64::total_cmp);
        errors[errors.len() / 2]
    };
    let (filtered, raw) = (median_error(ekf), median_error("estimator.kind=\"none\""));
    assert!(
        filtered <= 1.1 * raw,
        "3x odometry errors: median {filtered} m with the filter, {raw} m without"
    );
}

/// The reference views averaged over 30 still frames (the default) end closer than one frame
/// each, over seeds: the median final error of the omnidirectional cases shrinks.
#[test]
fn averaged_reference_views_end_closer_than_single_frames() {
    let median_error = |still: &str| {
        let mut errors = Vec::new();
        for case in CASES {
            for seed in 1..=3 {
                let name = format!("{case}-hypercatadioptric");
                let (s, r) = run(&name, &[&format!("seed={seed}"), still]);
                errors.push(summary(&name, &s, &r).final_error.position_m);
            }
        }
        errors.sort_by(f64::total_cmp);
        errors[errors.len() / 2]
    };
    let single = median_error("references.still_frames=1");
    let averaged = median_error("references.still_frames=30");
    assert!(
        averaged < 0.85 * single,
        "median final error {averaged} m averaged over 30 still frames, {single} m from one"
    );
}

#[test]
fn same_seed_same_steps_csv() {
    let csv = |seed: &str| {
        let (_, r) = run("l2-hypercatadioptric", &[seed]);
        let mut out = Vec::new();
        write_steps_csv(&mut out, &r.steps).unwrap();
        out
    };
    let a = csv("seed=7");
    assert_eq!(a, csv("seed=7"));
    assert_ne!(a, csv("seed=8"));
}

#[test]
fn phases_follow_the_method() {
    let (_, r) = run("l3-hypercatadioptric", &["noise_px=0"]);
    let labels: Vec<&str> = r.steps.iter().map(|s| s.phase.label()).collect();
    let count_from =
        |from: usize, label: &str| labels[from..].iter().take_while(|l| **l == label).count();
    // The view at C1 is the mean of 30 still frames: 29 steps stand still, the 30th moves.
    let still = count_from(0, "still");
    assert_eq!(still, 29);
    // 1 m at 0.1 m/s and Ts = 0.3 s: 34 steps of the move, then 30 still frames at C2(0)
    // (the first announces the real reference views, the 31st frame there is t = 0).
    let moves = count_from(still, "initial-move");
    assert_eq!(moves, 34);
    let at_c2 = count_from(still + moves, "virtual-target");
    assert_eq!(at_c2, 30);
    let t0_index = still + moves + at_c2;
    // L3 starts with psi0 = 21 deg and phi0 = 0: the plan rotates first.
    assert_eq!(labels[t0_index], "rotate");
    assert!(labels.contains(&"track") && labels.contains(&"hold"));
    let t0 = &r.steps[t0_index];
    assert_eq!(t0.telemetry.t_s, 0.0);
    // The odometric move ends where odometry reads d0 = 1 m: 1 m / (1 + scale_error) ahead
    // of the start, give or take its noise (0.002 m per sqrt(m)).
    let c2 = t0.pose;
    let driven = (c2.x + 5.0).hypot(c2.y + 13.0);
    assert!((driven - 1.0 / 1.005).abs() < 0.006, "{driven} m");
    assert!((driven - 1.0).abs() > 1e-3, "odometry reads the truth");
}

#[test]
fn the_paper_literal_source_runs_and_is_reported() {
    // As the paper measures them: each reference view from one frame.
    let (s, r) = run(
        "l2-hypercatadioptric",
        &[
            "virtual_target.source=\"initial-current\"",
            "references.still_frames=1",
        ],
    );
    let sum = summary("l2 paper-literal", &s, &r);
    assert!(sum.virtual_target.is_some());
    // METHOD.md 3.5: at 0.5 px the paper's transfer from single frames puts the goal decimetres
    // to metres off. The run itself goes to its end (L2 hypercatadioptric, seed 1: 46 cm, "not
    // converged", no failure): a run that fails for another reason is not this result.
    assert_eq!(sum.failure, None, "{:?}", sum.final_error);
    assert!(!sum.converged, "{:?}", sum.final_error);
    assert!(
        sum.final_error.position_m > 5.0 * s.tolerance.position_m,
        "{:?}",
        sum.final_error
    );
}

#[test]
fn too_few_visible_points_is_a_clear_error() {
    let s = scenario("l2-perspective", &["points.count=12", "start=[4, -9, 80]"]);
    match run_in_process(&s) {
        Err(RunError::TooFewVisible { got, need: 12 }) => assert!(got < 12),
        other => panic!("expected TooFewVisible, got {other:?}"),
    }
}

#[test]
fn losing_the_scene_is_reported_as_a_failure() {
    // A perspective camera turning away from the band of points while the published law
    // manoeuvres from beside the target; the approach, which keeps |phi| within
    // approach.heading_limit_deg, keeps the scene in view and converges from the same start
    // (10 of 10 seeds with the pose filter's default gate).
    for seed in ["seed=1", "seed=2", "seed=3"] {
        let (_, r) = run(
            "l2-perspective",
            &["start=[6, -3, -30]", "approach.mode=off", seed],
        );
        assert!(
            matches!(r.failure, Some(Failure::FeaturesLost { .. })),
            "{seed}: {:?}",
            r.failure
        );
        let (s, r) = run("l2-perspective", &["start=[6, -3, -30]", seed]);
        assert!(
            summary("l2-perspective approach", &s, &r).converged,
            "{seed}"
        );
    }
}

#[test]
fn reaching_the_heading_singularity_is_reported_as_a_failure() {
    // The approach would take this start (|psi0| > 45 deg at t = 0): without it the law drives
    // the heading through 90 deg.
    let (s, r) = run(
        "l2-perspective",
        // One frame per reference view and raw frames: averaged, or filtered, the run loses
        // the band's points first.
        &[
            "start=[9, -9, -40]",
            "approach.mode=off",
            "references.still_frames=1",
            "estimator.kind=\"none\"",
        ],
    );
    assert!(
        matches!(r.failure, Some(Failure::HeadingLimit { .. })),
        "{:?}",
        r.failure
    );
    let sum = Summary::new("l2-perspective", &s, "in-process", &r);
    assert!(!sum.converged);
    assert!(sum.failure.unwrap().contains("90 deg"));
}

#[test]
fn starts_outside_the_domain_are_warned_about() {
    assert!(
        scenario(
            "l2-hypercatadioptric",
            &["start=[8, -4, 0]", "approach.mode=off"]
        )
        .domain_warning()
        .is_some()
    );
    for case in CASES {
        assert_eq!(
            scenario(&format!("{case}-hypercatadioptric"), &[]).domain_warning(),
            None
        );
    }
}

#[test]
fn wrong_matches_need_the_robust_estimator() {
    let (s, r) = run("l2-hypercatadioptric", &["tracking.wrong_match_rate=0.1"]);
    let robust = summary("l2 10% wrong matches, robust", &s, &r);
    assert!(
        robust.converged,
        "{:?} {:?}",
        robust.final_error, robust.failure
    );
    let (s, r) = run(
        "l2-hypercatadioptric",
        &["tracking.wrong_match_rate=0.1", "tracking.robust=\"off\""],
    );
    // Without the robust estimator the run does not converge: with raw frames it ends on the
    // heading singularity; the pose filter gates many of the wrong tensors, but not enough,
    // and the robot ends metres off.
    let plain = summary("l2 10% wrong matches, linear", &s, &r);
    assert!(!plain.converged);
    assert!(plain.final_error.position_m > 1.0 || plain.failure.is_some());
}

#[test]
fn dropped_features_are_tolerated() {
    let (s, r) = run("l2-hypercatadioptric", &["tracking.dropout=0.3"]);
    let sum = summary("l2 30% dropout", &s, &r);
    assert!(sum.converged, "{:?} {:?}", sum.final_error, sum.failure);
    // Features come and go: the number used varies from frame to frame.
    let used: std::collections::BTreeSet<usize> =
        r.steps.iter().map(|s| s.telemetry.features_used).collect();
    assert!(used.len() > 5);
}

/// The initial move of 1 m at 0.5 m/s takes 100 frames of 20 ms: lockstep allows the
/// virtual-target frame and t = 0 after it; realtime (jittering ticks, odometry a step behind)
/// a quarter more before the move counts as stuck.
#[test]
fn an_initial_move_that_does_not_end_is_a_failure_after_its_allowance() {
    use trifocal_geometry::tensor::PlanarPose;
    use trifocal_pipeline::control_stage::StepPhase;
    use trifocal_pipeline::runner::{RunLength, StepVerdict};
    let moving = |mode: &str| {
        let s = scenario(
            "l2-hypercatadioptric",
            &[
                &format!("timing.mode=\"{mode}\""),
                "timing.period_s=0.02",
                "initial_move.speed_mps=0.5",
            ],
        );
        let mut length = RunLength::new(&s);
        (0..)
            .find(|&seq| {
                let verdict =
                    length.after_step(seq, StepPhase::InitialMove, f64::NAN, PlanarPose::default());
                match verdict {
                    StepVerdict::Continue => false,
                    StepVerdict::Failed(Failure::Control(text)) => {
                        assert!(text.contains("initial move did not end"), "{text}");
                        true
                    }
                    other => panic!("{other:?}"),
                }
            })
            .unwrap()
    };
    // 100 steps of the move and 2 x 30 still frames (the reference views), then the margin.
    assert_eq!(moving("lockstep"), 163);
    assert_eq!(moving("realtime"), 160 + 40 + 5 + 3);
}
