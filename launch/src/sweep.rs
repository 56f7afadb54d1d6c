//! `trifocal-servo sweep`: many random starts around the target, in process on all cores, and
//! their success rate (sweep.csv, sweep.json, a steps CSV per start).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::Context;
use trifocal_pipeline::sweep::{self, StartDistribution};

use crate::run::{load_scenario, scenario_name};

pub fn sweep(
    path: &Path,
    overrides: &[String],
    dist: &StartDistribution,
    n: usize,
    seed: u64,
    threads: Option<usize>,
    out: Option<PathBuf>,
) -> anyhow::Result<()> {
    let base = load_scenario(path, overrides)?;
    dist.validate().map_err(anyhow::Error::msg)?;
    let name = scenario_name(path);
    let out = out.unwrap_or_else(|| PathBuf::from("runs").join(format!("sweep-{name}")));
    let starts_dir = out.join("starts");
    std::fs::create_dir_all(&starts_dir)
        .with_context(|| format!("cannot create {}", starts_dir.display()))?;
    let threads = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let starts = sweep::starts(dist, n, seed);
    let terminal = std::io::stderr().is_terminal();
    eprintln!("sweeping {n} starts of {name} on {threads} threads ...");
    let outcomes = sweep::run_sweep(&base, &starts, threads, |done, total| {
        if terminal {
            eprint!("\r  {done}/{total} starts");
        }
    });
    if terminal {
        eprintln!();
    }
    let write = |p: PathBuf, bytes: &[u8]| {
        std::fs::write(&p, bytes).with_context(|| format!("cannot write {}", p.display()))
    };
    for o in &outcomes {
        if !o.steps_csv.is_empty() {
            write(
                starts_dir.join(format!("start-{:04}.csv", o.index)),
                &o.steps_csv,
            )?;
        }
    }
    write(
        out.join("sweep.csv"),
        sweep::sweep_csv(&outcomes).as_bytes(),
    )?;
    let report = sweep::report(&outcomes);
    write(
        out.join("sweep.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    println!(
        "{name}: {} of {} starts converged ({:.0}%); inside the verified domain (|psi0| < 50 deg) {} of {}, outside {} of {}",
        report.converged,
        report.total,
        100.0 * report.success_rate,
        report.inside_domain.converged,
        report.inside_domain.total,
        report.outside_domain.converged,
        report.outside_domain.total,
    );
    println!("  results: {}", out.display());
    Ok(())
}
