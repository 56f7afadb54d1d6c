//! Fuzz tests of the scenario loader: arbitrary text, shipped scenarios mutated (bytes changed,
//! lines dropped, numbers replaced by NaN, infinities and huge values), and `--set KEY=VALUE`
//! with every key of the schema and arbitrary values. The loader never panics; a scenario it
//! accepts passes its own checks and builds its camera, controller and scene; a rejection is an
//! error that starts with the file and names the key or the `--set` argument at fault.
//!
//! In CI at a small case count; longer: `PROPTEST_CASES=10000 cargo test --release -p
//! trifocal-pipeline --test fuzz_scenario` (tests/README.md).

use proptest::prelude::*;
use trifocal_pipeline::scenario::{Scenario, ScenarioError};

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(96);
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

const ORIGIN: &str = "fuzz.toml";

const SCENARIOS: [&str; 4] = [
    include_str!("../../../launch/scenarios/l1-perspective.toml"),
    include_str!("../../../launch/scenarios/l2-hypercatadioptric.toml"),
    include_str!("../../../launch/scenarios/l3-paracatadioptric.toml"),
    include_str!("../../../launch/scenarios/l2-perspective.toml"),
];

/// Every dotted key of the shipped scenarios (the schema's keys that a file sets), plus some
/// that are not keys at all.
fn keys() -> Vec<String> {
    fn walk(prefix: &str, table: &toml::Table, out: &mut Vec<String>) {
        for (k, v) in table {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            if let toml::Value::Table(t) = v {
                walk(&key, t, out);
            }
            out.push(key);
        }
    }
    let mut out = Vec::new();
    for text in SCENARIOS {
        walk("", &text.parse::<toml::Table>().unwrap(), &mut out);
    }
    out.extend(
        [
            "timing.mode",
            "timing.period_s",
            "timing.command_timeout_s",
            "faults.nan_frames",
            "faults.empty_frames",
            "services.camera.cpu",
            "services.camera.command",
            "services.camera.subscribes",
            "services.observer.command",
            "services.recorder",
            "approach.mode",
            "camera.output",
            "camera.distortion",
            "world.blocks",
            "no_such_key",
            "camera.no_such_key",
            "a..b",
            "",
            ".",
        ]
        .map(String::from),
    );
    out.sort();
    out.dedup();
    out
}

/// A TOML value (or something that is not one) for a `--set`.
fn value() -> impl Strategy<Value = String> {
    let number = prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("-inf".to_owned()),
        Just("1e308".to_owned()),
        Just("-1e-320".to_owned()),
        Just("0".to_owned()),
        Just("18446744073709551615".to_owned()),
        (-1e3f64..1e3).prop_map(|v| format!("{v:?}")),
    ];
    let leaf = prop_oneof![
        number.clone(),
        "\"\\PC{0,12}\"".prop_map(|s| s),
        Just("true".to_owned()),
        Just("\"realtime\"".to_owned()),
        Just("\"images\"".to_owned()),
    ];
    prop_oneof![
        4 => leaf.clone(),
        2 => proptest::collection::vec(number, 0..5).prop_map(|v| format!("[{}]", v.join(", "))),
        1 => proptest::collection::vec(("[a-z_]{1,8}", leaf), 0..3).prop_map(|kv| {
            let items: Vec<String> = kv.iter().map(|(k, v)| format!("{k} = {v}")).collect();
            format!("{{ {} }}", items.join(", "))
        }),
        1 => "\\PC{0,16}",
    ]
}

/// What every rejection must say: where (the file first) and what (a key or the `--set`).
fn check_error(e: &ScenarioError, sets: &[String]) -> Result<(), TestCaseError> {
    let text = e.to_string();
    prop_assert!(
        text.starts_with(ORIGIN),
        "the file is not named first: {text}"
    );
    prop_assert!(text.len() > ORIGIN.len() + 8, "unclear: {text}");
    if !sets.is_empty() {
        let named = e.key().is_some()
            || e.set_arg().is_some()
            || sets
                .iter()
                .any(|s| text.contains(s.split('=').next().unwrap_or(s)));
        prop_assert!(named, "neither a key nor the --set is named: {text}");
    }
    Ok(())
}

/// What an accepted scenario must allow: its derived parts build without a panic.
fn check_accepted(s: &Scenario) -> Result<(), TestCaseError> {
    prop_assert!(s.validate().is_ok());
    let _ = s.camera_model();
    let _ = s.controller_config();
    let _ = s.layout();
    let _ = s.virtual_target_config();
    let _ = s.domain_warning();
    let text = s.to_toml_string();
    prop_assert!(
        text.is_ok(),
        "an accepted scenario does not serialise: {:?}",
        text.err()
    );
    let back = Scenario::from_toml_str(&text.unwrap(), ORIGIN);
    prop_assert!(
        back.is_ok(),
        "its own TOML is refused: {}",
        back.unwrap_err()
    );
    Ok(())
}

fn load(text: &str, sets: &[String]) -> Result<(), TestCaseError> {
    match Scenario::from_toml_str_with_overrides(text, ORIGIN, sets) {
        Ok(s) => check_accepted(&s),
        Err(e) => check_error(&e, sets),
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn any_text_loads_or_is_a_clear_error(text in "\\PC{0,300}") {
        load(&text, &[])?;
    }

    #[test]
    fn mutated_scenarios_load_or_are_clear_errors(
        file in 0..SCENARIOS.len(),
        edits in proptest::collection::vec((any::<usize>(), 0usize..4, any::<u8>()), 1..5),
    ) {
        let mut text = SCENARIOS[file].to_owned();
        for (at, kind, byte) in edits {
            if text.is_empty() {
                break;
            }
            let lines: Vec<&str> = text.lines().collect();
            text = match kind {
                // A line dropped.
                0 => {
                    let i = at % lines.len();
                    lines.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, l)| *l)
                        .collect::<Vec<_>>().join("\n")
                }
                // A number replaced by a nasty one.
                1 => {
                    let nasty = ["nan", "inf", "-inf", "1e308", "-1e308", "0", "-0.0", "1e-320"];
                    let digits: Vec<usize> = text.char_indices()
                        .filter(|(_, c)| c.is_ascii_digit()).map(|(i, _)| i).collect();
                    match digits.get(at % digits.len().max(1)) {
                        Some(&i) => {
                            let end = text[i..].find(|c: char| !(c.is_ascii_digit() || ".eE-+_".contains(c)))
                                .map_or(text.len(), |n| i + n);
                            format!("{}{}{}", &text[..i], nasty[byte as usize % nasty.len()], &text[end..])
                        }
                        None => text.clone(),
                    }
                }
                // The text cut.
                2 => {
                    let mut cut = at % text.len();
                    while !text.is_char_boundary(cut) {
                        cut -= 1;
                    }
                    text[..cut].to_owned()
                }
                // A byte changed (kept valid UTF-8).
                _ => {
                    let mut bytes = text.into_bytes();
                    let i = at % bytes.len();
                    bytes[i] = byte;
                    String::from_utf8_lossy(&bytes).into_owned()
                }
            };
        }
        load(&text, &[])?;
    }

    #[test]
    fn set_overrides_load_or_are_clear_errors(
        file in 0..SCENARIOS.len(),
        sets in proptest::collection::vec((any::<proptest::sample::Index>(), value()), 1..4),
        malformed in proptest::option::of("\\PC{0,20}"),
    ) {
        let keys = keys();
        let mut args: Vec<String> = sets
            .iter()
            .map(|(k, v)| format!("{}={v}", k.get(&keys)))
            .collect();
        // An argument that may not even have the KEY=VALUE form.
        args.extend(malformed);
        load(SCENARIOS[file], &args)?;
    }
}

/// Regression (found by `set_overrides_load_or_are_clear_errors`): a room or block metres to
/// 1e308 across made the texel count overflow (a panic in debug builds, a wrong count in
/// release); it is refused, naming `world.texel_m`.
#[test]
fn a_world_too_large_to_texture_is_refused_not_a_panic() {
    for sets in [
        &["world.x_min_m=-1e308", "world.x_max_m=1e308"][..],
        &[
            "world.y_min_m=-1e300",
            "world.y_max_m=1e300",
            "world.texel_m=1e-300",
        ],
    ] {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let err = Scenario::from_toml_str_with_overrides(SCENARIOS[0], ORIGIN, &sets)
            .expect_err("a room that cannot be textured");
        let text = err.to_string();
        assert!(
            text.contains("world.") && text.starts_with(ORIGIN),
            "{sets:?}: {text}"
        );
    }
    // The case the fuzz test found, for every key it can be given to.
    for key in keys() {
        let sets = vec![format!("{key}=[-1e-320, 1e308]")];
        match Scenario::from_toml_str_with_overrides(SCENARIOS[0], ORIGIN, &sets) {
            Ok(s) => assert!(s.validate().is_ok(), "{key}"),
            Err(e) => assert!(e.to_string().starts_with(ORIGIN), "{key}: {e}"),
        }
    }
}
