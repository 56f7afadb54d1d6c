//! Starts beside the target (issue 6): the approach takes the robot into the law's domain, the
//! law finishes the job; steps.csv names the phases; the approach can be forced on or off; and
//! the sweep over starts all around the target meets its success rates.

mod support;

use support::scenario;
use trifocal_pipeline::control_stage::StepPhase;
use trifocal_pipeline::output::Summary;
use trifocal_pipeline::runner::{RunRecord, run_in_process};
use trifocal_pipeline::scenario::Scenario;
use trifocal_pipeline::sweep::{self, OutcomeKind, StartDistribution, run_sweep};

fn run(name: &str, overrides: &[&str]) -> (Scenario, RunRecord, Summary) {
    let s = scenario(name, overrides);
    let r = run_in_process(&s).unwrap_or_else(|e| panic!("{name}: {e}"));
    let sum = Summary::new(name, &s, "in-process", &r);
    eprintln!(
        "{name} {overrides:?}: error {:.4} m {:.4} deg, approach {:?}, failure {:?}",
        sum.final_error.position_m, sum.final_error.orientation_deg, sum.approach, sum.failure
    );
    (s, r, sum)
}

/// The phases of a run in order, each once per stretch.
fn phase_sequence(r: &RunRecord) -> Vec<&'static str> {
    let mut seq: Vec<&'static str> = Vec::new();
    for s in &r.steps {
        if seq.last() != Some(&s.phase.label()) {
            seq.push(s.phase.label());
        }
    }
    seq
}

#[test]
fn starts_beside_the_target_converge_through_the_approach() {
    for cam in ["hypercatadioptric", "paracatadioptric"] {
        let name = format!("l2-{cam}");
        for start in ["[10, 0, 0]", "[-8, 3, 60]", "[6, -1, -75]", "[-12, -2, 30]"] {
            let (s, r, sum) = run(&name, &[&format!("start={start}")]);
            assert!(
                sum.converged,
                "{name} from {start}: {:?} {:?}",
                sum.final_error, sum.failure
            );
            assert_eq!(s.domain_warning(), None, "the approach covers {start}");
            let phases = phase_sequence(&r);
            assert_eq!(
                &phases[..5],
                &[
                    "still",
                    "initial-move",
                    "virtual-target",
                    "approach-go",
                    "approach-turn"
                ],
                "{start}: {phases:?}"
            );
            assert!(
                phases[5..]
                    .iter()
                    .all(|p| ["rotate", "track", "hold"].contains(p)),
                "{start}: {phases:?}"
            );
            let a = sum.approach.expect("the summary reports the approach");
            let t_b = a.handover_s.expect("the law took over");
            // Go and turn fill t = 0 .. t_B, one step per period.
            assert!((a.go_s + a.turn_s - t_b).abs() < 1e-6, "{a:?}");
            assert!(a.path_m > 1.0, "{a:?}");
            // The law's telemetry restarts its desired outputs at the hand-over.
            let first_law = r
                .steps
                .iter()
                .find(|s| s.telemetry.t_s == t_b)
                .expect("a step at t_B");
            assert!(matches!(
                first_law.phase,
                StepPhase::Track | StepPhase::Rotate
            ));
            assert!(first_law.telemetry.xi1d.is_finite());
        }
    }
}

#[test]
fn the_approach_can_be_switched_off_or_forced_on() {
    // Off: the published method, from beside the target, fails.
    let (s, r, sum) = run(
        "l2-hypercatadioptric",
        &["start=[10, 0, 0]", "approach.mode=off"],
    );
    assert!(!sum.converged);
    assert!(s.domain_warning().is_some());
    assert!(!phase_sequence(&r).contains(&"approach-go"));
    assert!(sum.approach.is_none());
    // On: an in-domain start (the paper's L2) takes the approach too and still converges.
    let (_, r, sum) = run("l2-hypercatadioptric", &["approach.mode=on"]);
    assert!(sum.converged, "{:?}", sum.final_error);
    assert!(phase_sequence(&r).contains(&"approach-turn"));
}

#[test]
fn in_domain_runs_do_not_use_the_approach() {
    for case in ["l1", "l2", "l3"] {
        let (_, r, sum) = run(&format!("{case}-hypercatadioptric"), &[]);
        assert!(sum.approach.is_none());
        assert!(!phase_sequence(&r).contains(&"approach-go"));
    }
}

/// The acceptance sweep: 100 starts all around the target (5-15 m, any bearing, |phi| < 80
/// deg), start seeds 1-3, L2 scene: at least 99 converge at 0.5 px and 97 at 1 px, for both
/// omnidirectional cameras (measured: 100 in each). (`trifocal-servo sweep
/// launch/scenarios/l2-hypercatadioptric.toml --starts 100 --seed S [--set noise_px=1]` gives
/// the same counts.)
#[test]
fn sweep_all_around_the_target_meets_the_success_rates() {
    for seed in 1..=3 {
        let starts = sweep::starts(&StartDistribution::default(), 100, seed);
        for cam in ["hypercatadioptric", "paracatadioptric"] {
            for (noise, need) in [(0.5, 99), (1.0, 97)] {
                let base = scenario(&format!("l2-{cam}"), &[&format!("noise_px={noise}")]);
                let outcomes = run_sweep(&base, &starts, 2, |_, _| {});
                let report = sweep::report(&outcomes);
                let failed: Vec<String> = outcomes
                    .iter()
                    .filter(|o| o.kind != OutcomeKind::Converged)
                    .map(|o| format!("#{} {:?} {}", o.index, o.start, o.kind.label()))
                    .collect();
                eprintln!(
                    "start seed {seed}, {cam} {noise} px: {} of 100 converged (inside {}/{}, outside {}/{}); failed {failed:?}",
                    report.converged,
                    report.inside_domain.converged,
                    report.inside_domain.total,
                    report.outside_domain.converged,
                    report.outside_domain.total
                );
                assert!(
                    report.converged >= need,
                    "start seed {seed}, {cam} at {noise} px: {} of 100 converged, {need} needed; failed {failed:?}",
                    report.converged
                );
                assert_eq!(report.errors, 0, "every start can run");
            }
        }
    }
}

#[test]
fn skipped_frames_during_the_approach_keep_it_going() {
    // From this start the go stage drives with |phi| > 90 deg from frame 64 on (with 10
    // still frames per reference: 18 before t = 0); frames 78-80 are broken. A skipped frame
    // belongs to the approach: no heading abort, and the summary counts it in the approach's
    // time.
    let start = "start=[13.381, 0.3543, -44.64]";
    let (_, r, sum) = run(
        "l2-hypercatadioptric",
        &[
            start,
            "references.still_frames=10",
            "faults.nan_frames=[78, 79, 80]",
        ],
    );
    assert_eq!(sum.failure, None);
    let skipped: Vec<_> = r
        .steps
        .iter()
        .filter(|s| s.phase == StepPhase::Skipped)
        .collect();
    assert_eq!(skipped.len(), 3);
    assert!(
        skipped
            .iter()
            .all(|s| s.pose.phi.abs() > 90f64.to_radians())
    );
    let a = sum.approach.expect("approached");
    let t_b = a.handover_s.expect("the law took over");
    assert!((a.go_s + a.turn_s - t_b).abs() < 1e-6, "{a:?}");
    // The plant keeps the heading in [-180, 180) deg.
    assert!(
        r.steps
            .iter()
            .all(|s| s.pose.phi.abs() <= std::f64::consts::PI)
    );
}
