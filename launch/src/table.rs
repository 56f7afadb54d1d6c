//! `trifocal-servo table` and `accuracy`: the README's tables of final errors of the paper's
//! cases (one seed, every variant; several seeds, per case).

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

/// What `trifocal-servo accuracy` was asked.
pub struct AccuracyArgs<'a> {
    pub dir: &'a Path,
    pub seeds: (u64, u64),
    pub only: Option<&'a str>,
    pub threads: Option<usize>,
    pub overrides: &'a [String],
    pub json: Option<&'a Path>,
}

/// The paper's cases (L1-L3 x cameras) over seeds, in process, as Markdown.
pub fn accuracy(args: &AccuracyArgs<'_>) -> anyhow::Result<()> {
    use std::io::IsTerminal;
    let mut cases = Vec::new();
    for case in ["l1", "l2", "l3"] {
        for camera in ["hypercatadioptric", "paracatadioptric", "perspective"] {
            let name = format!("{case}-{camera}");
            if args.only.is_some_and(|only| !name.contains(only)) {
                continue;
            }
            let path = args.dir.join(format!("{name}.toml"));
            cases.push((name, load_scenario(&path, args.overrides)?));
        }
    }
    anyhow::ensure!(!cases.is_empty(), "no case matches --only");
    let seeds: Vec<u64> = (args.seeds.0..=args.seeds.1).collect();
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let terminal = std::io::stderr().is_terminal();
    let results = trifocal_pipeline::accuracy::run_cases(&cases, &seeds, threads, |done, total| {
        if terminal {
            eprint!("\r  {done}/{total} runs");
        }
    });
    if terminal {
        eprintln!();
    }
    println!(
        "seeds {}-{}{}",
        args.seeds.0,
        args.seeds.1,
        if args.overrides.is_empty() {
            String::new()
        } else {
            format!(", --set {}", args.overrides.join(" --set "))
        }
    );
    print!("{}", trifocal_pipeline::accuracy::markdown(&results));
    for c in &results {
        for r in c.runs.iter().filter(|r| r.failure.is_some()) {
            println!(
                "{} seed {}: {}",
                c.case,
                r.seed,
                r.failure.as_deref().unwrap_or_default()
            );
        }
    }
    if let Some(path) = args.json {
        std::fs::write(path, serde_json::to_string_pretty(&results)?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}
