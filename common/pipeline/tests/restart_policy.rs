//! `[services.<name>] restart`, `max_restarts`, `restart_backoff_s`: defaults, ranges, and the
//! services that may restart, each rejection naming its key.

use trifocal_pipeline::scenario::{
    DEFAULT_MAX_RESTARTS, DEFAULT_RESTART_BACKOFF_S, Restart, RestartPolicy, Scenario,
};

fn with(sets: &[&str]) -> Result<Scenario, String> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/scenarios/l2-hypercatadioptric.toml");
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scenario::load_with_overrides(&path, &sets).map_err(|e| e.to_string())
}

fn rejected(sets: &[&str], words: &[&str]) {
    let e = with(sets).expect_err("must be rejected");
    for w in words {
        assert!(e.contains(w), "{e:?} should say {w:?}");
    }
}

#[test]
fn restart_is_off_unless_asked_and_on_failure_takes_the_defaults() {
    let s = with(&[]).unwrap();
    assert!(s.services.iter().all(|(_, spec)| spec.restart().is_none()));
    let s = with(&["services.control.restart=\"never\""]).unwrap();
    assert_eq!(
        s.services.get("control").unwrap().restart,
        Some(RestartPolicy::Never)
    );
    assert_eq!(s.services.get("control").unwrap().restart(), None);
    let s = with(&["services.tensor.restart=\"on-failure\""]).unwrap();
    assert_eq!(
        s.services.get("tensor").unwrap().restart(),
        Some(Restart {
            max_restarts: DEFAULT_MAX_RESTARTS,
            backoff_s: DEFAULT_RESTART_BACKOFF_S
        })
    );
    let s = with(&[
        "services.control.restart=\"on-failure\"",
        "services.control.max_restarts=7",
        "services.control.restart_backoff_s=0",
    ])
    .unwrap();
    assert_eq!(
        s.services.get("control").unwrap().restart(),
        Some(Restart {
            max_restarts: 7,
            backoff_s: 0.0
        })
    );
    // The resolved scenario (what the services read) keeps the policy.
    let text = s.to_toml_string().unwrap();
    let back = Scenario::from_toml_str(&text, "resolved").unwrap();
    assert_eq!(back.services, s.services);
}

#[test]
fn bad_restart_settings_are_rejected_naming_the_key() {
    rejected(
        &["services.control.restart=\"always\""],
        &["services.control.restart", "on-failure"],
    );
    // Only the stages that recover their state.
    for name in ["camera", "plant", "observer"] {
        let set = format!("services.{name}.restart=\"on-failure\"");
        rejected(
            &[&set],
            &[&format!("services.{name}.restart"), "tensor and control"],
        );
    }
    rejected(
        &["services.tensor.max_restarts=2"],
        &["services.tensor.max_restarts", "services.tensor.restart"],
    );
    rejected(
        &["services.tensor.restart_backoff_s=1"],
        &["services.tensor.restart_backoff_s", "on-failure"],
    );
    for bad in ["0", "101"] {
        let set = format!("services.tensor.max_restarts={bad}");
        rejected(
            &["services.tensor.restart=\"on-failure\"", &set],
            &["services.tensor.max_restarts", "1 to 100"],
        );
    }
    for bad in ["-0.1", "10.5"] {
        let set = format!("services.control.restart_backoff_s={bad}");
        rejected(
            &["services.control.restart=\"on-failure\"", &set],
            &["services.control.restart_backoff_s", "0 to 10 s"],
        );
    }
    for bad in ["nan", "inf"] {
        let set = format!("services.control.restart_backoff_s={bad}");
        rejected(
            &["services.control.restart=\"on-failure\"", &set],
            &["services.control.restart_backoff_s"],
        );
    }
}
