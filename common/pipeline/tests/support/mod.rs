//! What the pipeline's integration tests share.

use std::path::PathBuf;

use trifocal_pipeline::scenario::Scenario;

/// A shipped scenario (`launch/scenarios/NAME.toml`) with `--set` overrides.
pub fn scenario(name: &str, overrides: &[&str]) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/scenarios")
        .join(format!("{name}.toml"));
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Scenario::load_with_overrides(&path, &overrides).unwrap_or_else(|e| panic!("{e}"))
}
