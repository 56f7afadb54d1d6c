//! Bounds and guards (issue 15): combinations of keys that would make a run absurdly long are
//! refused at load by every verb, in every mode, with one clear error; a non-finite command
//! never reaches the robot, and the run that produced it ends with a named failure and the
//! exit status of any failed run.

mod support;

use std::process::{Command, Output};

use support::{Sandbox, scenario, summary};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_trifocal-servo"))
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// One `error: ...` line naming every one of `parts`, exit 2, and no panic or abort.
fn one_clear_error(o: &Output, parts: &[&str]) {
    let all = text(o);
    assert_eq!(o.status.code(), Some(2), "{all}");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let errors: Vec<&str> = stderr.lines().filter(|l| l.contains("error")).collect();
    assert_eq!(errors.len(), 1, "{all}");
    assert!(errors[0].starts_with("error: "), "{all}");
    for p in parts {
        assert!(errors[0].contains(p), "{:?} lacks {p:?}", errors[0]);
    }
    for bad in ["panicked", "memory allocation", "backtrace"] {
        assert!(!all.contains(bad), "{all}");
    }
}

#[test]
fn an_absurd_run_length_is_refused_at_load_in_process_and_multi_process() {
    let sandbox = Sandbox::new("bounds");
    let l2 = scenario("l2-hypercatadioptric");
    let cases: [(&str, &[&str]); 2] = [
        (
            "initial_move.speed_mps=1e-9",
            &[
                "--set initial_move.speed_mps=1e-9",
                "initial_move.speed_mps = 0.000000001 m/s",
                "initial_move.d0_m = 1 m",
                "more than the 3600 s allowed",
            ],
        ),
        (
            "timing.period_s=1e-9",
            &[
                "--set timing.period_s=1e-9",
                "timing.period_s = 0.000000001 s",
                "t_end_s = 100 s",
                "control steps",
                "more than the 4194304 allowed",
            ],
        ),
    ];
    for (set, parts) in cases {
        let out = sandbox.out("run");
        for mode in [&["--in-process"][..], &["--domain", &sandbox.domain][..]] {
            let o = bin()
                .arg("run")
                .arg(&l2)
                .args(mode)
                .args(["--set", set, "--out"])
                .arg(&out)
                .output()
                .unwrap();
            one_clear_error(&o, parts);
            assert!(
                !out.exists(),
                "{mode:?}: a refused run wrote {}",
                out.display()
            );
        }
    }
    assert!(sandbox.leftovers().is_empty(), "{:?}", sandbox.leftovers());
}

#[test]
fn a_sweep_of_an_absurd_run_length_prints_one_error() {
    let sandbox = Sandbox::new("sweep");
    let out = sandbox.out("sweep");
    let o = bin()
        .arg("sweep")
        .arg(scenario("l2-hypercatadioptric"))
        .args([
            "--starts",
            "4",
            "--threads",
            "2",
            "--set",
            "timing.period_s=1e-9",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    one_clear_error(&o, &["--set timing.period_s=1e-9", "control steps"]);
    assert!(!out.exists());
}

/// A run whose command at frame 20 comes out of the law as NaN (`faults.nan_commands`): control
/// stops it, the run ends with the failure naming the stage, the frame and the values, steps.csv
/// holds the steps before it with a finite pose, and the exit status is a failed run's (3), in
/// process and multi-process (through the `RunFailure` topic) alike.
#[test]
fn a_nan_command_never_reaches_the_robot_and_ends_the_run_with_a_named_failure() {
    let sandbox = Sandbox::new("nan");
    let expected = "the control stage stopped the run at frame 20: non-finite command \
                    (v = NaN m/s, w = NaN rad/s)";
    let mut csvs = Vec::new();
    for (name, mode) in [
        ("in", &["--in-process"][..]),
        ("multi", &["--domain", &sandbox.domain][..]),
    ] {
        let out = sandbox.out(name);
        let o = bin()
            .arg("run")
            .arg(scenario("l2-hypercatadioptric"))
            .args(mode)
            .args(["--set", "faults.nan_commands=[20]", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let all = text(&o);
        assert_eq!(o.status.code(), Some(3), "{name}: {all}");
        assert!(
            all.contains(&format!("failure: {expected}")),
            "{name}: {all}"
        );
        let s = summary(&out);
        assert_eq!(s["failure"], expected, "{name}");
        assert_eq!(s["steps"], 20, "{name}");
        for k in ["x_m", "y_m", "phi_deg"] {
            assert!(
                s["final_pose"][k].as_f64().is_some_and(f64::is_finite),
                "{name}: {s}"
            );
        }
        let csv = support::read(&out.join("steps.csv"));
        assert_eq!(csv.lines().count(), 21, "{name}: header and frames 0-19");
        assert!(csv.lines().last().unwrap().starts_with("19,"), "{name}");
        csvs.push(csv);
    }
    assert_eq!(csvs[0], csvs[1], "the two modes record the same steps");
    assert!(sandbox.leftovers().is_empty(), "{:?}", sandbox.leftovers());
}
