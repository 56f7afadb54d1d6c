//! No NaN reaches the wheels: a command that is not finite is stopped in control, and the run
//! ends with a failure that names it, the stage and the frame (before: the plant integrated
//! NaN, the summary said `final pose (NaN m, NaN m, NaN deg)` with no failure).

use trifocal_pipeline::runner::{Failure, run_in_process};
use trifocal_pipeline::scenario::{DEFAULT_SCENARIO, Scenario};

fn default_scenario() -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(DEFAULT_SCENARIO);
    Scenario::load(&path).unwrap()
}

#[test]
fn an_overflowing_law_ends_the_run_in_control_before_a_nan_command_is_applied() {
    for seed in [1, 2, 3] {
        let mut s = default_scenario();
        s.seed = seed;
        // Built in code, past the validated range: the law overflows (v, w NaN at ~frame 35).
        s.virtual_target.tz_norm = 1e300;
        let run = run_in_process(&s).unwrap();
        let Some(Failure::NonFinite {
            stage,
            frame_seq,
            what,
        }) = &run.failure
        else {
            panic!("seed {seed}: {:?}", run.failure);
        };
        assert_eq!(stage, "control", "seed {seed}");
        assert!(
            what.starts_with("command (v = NaN") || what.starts_with("tensor estimate"),
            "{what}"
        );
        // The steps end before the frame that failed; every one of them, and the robot, finite.
        assert_eq!(run.steps.last().unwrap().seq + 1, *frame_seq, "seed {seed}");
        assert!(
            run.steps
                .iter()
                .all(|st| st.command.v.is_finite() && st.command.w.is_finite())
        );
        let p = run.final_pose;
        assert!(
            p.x.is_finite() && p.y.is_finite() && p.phi.is_finite(),
            "{p:?}"
        );
        let text = run.failure.as_ref().unwrap().to_string();
        assert!(
            text.starts_with(&format!(
                "the control stage stopped the run at frame {frame_seq}: non-finite "
            )),
            "{text}"
        );
    }
}
