//! `trifocal-servo table`: the README's table of final errors of the paper's cases.

use std::path::Path;

use trifocal_pipeline::output::Summary;
use trifocal_pipeline::runner::run_in_process;

use crate::run::load_scenario;

/// L1-L3 x cameras x {0, 0.5 px} x {robust, paper-literal} virtual target, in process, as
/// Markdown.
pub fn table(dir: &Path, seed: u64) -> anyhow::Result<()> {
    println!(
        "| start | camera | noise | virtual target | position error | heading error | max abs v | result |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for case in ["l1", "l2", "l3"] {
        for camera in ["perspective", "paracatadioptric", "hypercatadioptric"] {
            let path = dir.join(format!("{case}-{camera}.toml"));
            for noise in ["0", "0.5"] {
                for (label, source) in [
                    ("robust", "initial-target"),
                    ("paper-literal", "initial-current"),
                ] {
                    let overrides = [
                        format!("noise_px={noise}"),
                        format!("seed={seed}"),
                        format!("virtual_target.source=\"{source}\""),
                    ];
                    let scenario = load_scenario(&path, &overrides)?;
                    let name = format!("{case}-{camera}");
                    let cells = match run_in_process(&scenario) {
                        Ok(record) => {
                            let s = Summary::new(&name, &scenario, "in-process", &record);
                            let result = match (&s.failure, s.converged) {
                                // Pipes would split the Markdown cell.
                                (Some(f), _) => f.replace('|', "\\|"),
                                (None, true) => "converged".into(),
                                (None, false) => "not converged".into(),
                            };
                            format!(
                                "{:.1} cm | {:.3} deg | {:.2} m/s | {result}",
                                100.0 * s.final_error.position_m,
                                s.final_error.orientation_deg,
                                s.max_abs_v_mps
                            )
                        }
                        Err(e) => format!("- | - | - | {e}"),
                    };
                    println!(
                        "| {} | {camera} | {noise} px | {label} | {cells} |",
                        case.to_uppercase()
                    );
                }
            }
        }
    }
    Ok(())
}
