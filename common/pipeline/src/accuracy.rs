//! Accuracy over seeds: each case (a scenario) run in process once per seed, and its final
//! errors summarised per case (median and max position error, max heading error, how many
//! converged) — `trifocal-servo accuracy`, the README's accuracy table.
//!
//! The seed changes the scene, the target image and the noise: a bound met over ten seeds says
//! more than one lucky run.

use serde::Serialize;

use crate::output::Summary;
use crate::runner::run_in_process;
use crate::scenario::Scenario;
use crate::sweep::{max, median, parallel_map};

/// One run of a case: its seed and final errors, or why it has none.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedRun {
    pub seed: u64,
    /// Final position error, m (NaN when the run failed before its end).
    pub position_m: f64,
    /// Final heading error, deg.
    pub heading_deg: f64,
    pub converged: bool,
    /// The run's failure, or the error that stopped it before its first step.
    pub failure: Option<String>,
}

/// A case over its seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CaseAccuracy {
    pub case: String,
    pub runs: Vec<SeedRun>,
}

impl CaseAccuracy {
    fn finite(&self, f: impl Fn(&SeedRun) -> f64) -> Vec<f64> {
        self.runs.iter().map(f).filter(|v| v.is_finite()).collect()
    }

    /// Median final position error over the runs that ended, m.
    pub fn median_position_m(&self) -> Option<f64> {
        median(self.finite(|r| r.position_m))
    }

    /// Largest final position error over the runs that ended, m.
    pub fn max_position_m(&self) -> Option<f64> {
        max(&self.finite(|r| r.position_m))
    }

    /// Largest final heading error, deg.
    pub fn max_heading_deg(&self) -> Option<f64> {
        max(&self.finite(|r| r.heading_deg))
    }

    pub fn converged(&self) -> usize {
        self.runs.iter().filter(|r| r.converged).count()
    }
}

/// Runs every `(case, scenario)` once per seed (the scenario's `seed` replaced), on `threads`
/// workers; deterministic whatever the number of threads.
pub fn run_cases(
    cases: &[(String, Scenario)],
    seeds: &[u64],
    threads: usize,
    progress: impl Fn(usize, usize) + Sync,
) -> Vec<CaseAccuracy> {
    let jobs: Vec<(usize, u64)> = (0..cases.len())
        .flat_map(|c| seeds.iter().map(move |&s| (c, s)))
        .collect();
    let runs = parallel_map(&jobs, threads, progress, |&(c, seed)| {
        let (name, base) = &cases[c];
        let mut scenario = base.clone();
        scenario.seed = seed;
        match run_in_process(&scenario) {
            Ok(record) => {
                let s = Summary::new(name, &scenario, "in-process", &record);
                SeedRun {
                    seed,
                    position_m: s.final_error.position_m,
                    heading_deg: s.final_error.orientation_deg,
                    converged: s.converged,
                    failure: s.failure,
                }
            }
            Err(e) => SeedRun {
                seed,
                position_m: f64::NAN,
                heading_deg: f64::NAN,
                converged: false,
                failure: Some(e.to_string()),
            },
        }
    });
    let mut out: Vec<CaseAccuracy> = cases
        .iter()
        .map(|(name, _)| CaseAccuracy {
            case: name.clone(),
            runs: Vec::with_capacity(seeds.len()),
        })
        .collect();
    for ((c, _), run) in jobs.iter().zip(runs) {
        out[*c].runs.push(run);
    }
    out
}

/// The cases as a Markdown table: median / max position error, max heading error, converged.
pub fn markdown(cases: &[CaseAccuracy]) -> String {
    let cm = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{:.2}", 100.0 * v));
    let mut s = String::from(
        "| case | median position error, cm | max position error, cm | max heading error, deg | converged |\n\
         | --- | --- | --- | --- | --- |\n",
    );
    for c in cases {
        s += &format!(
            "| {} | {} | {} | {} | {}/{} |\n",
            c.case,
            cm(c.median_position_m()),
            cm(c.max_position_m()),
            c.max_heading_deg()
                .map_or("-".to_owned(), |v| format!("{v:.3}")),
            c.converged(),
            c.runs.len()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, position_m: f64, converged: bool) -> SeedRun {
        SeedRun {
            seed,
            position_m,
            heading_deg: position_m * 10.0,
            converged,
            failure: None,
        }
    }

    #[test]
    fn statistics_skip_runs_that_did_not_end() {
        let c = CaseAccuracy {
            case: "l1".into(),
            runs: vec![
                run(1, 0.01, true),
                run(2, f64::NAN, false),
                run(3, 0.03, true),
            ],
        };
        assert_eq!(c.median_position_m(), Some(0.02));
        assert_eq!(c.max_position_m(), Some(0.03));
        assert_eq!(c.max_heading_deg(), Some(0.3));
        assert_eq!(c.converged(), 2);
        let table = markdown(&[c]);
        assert!(
            table.contains("| l1 | 2.00 | 3.00 | 0.300 | 2/3 |"),
            "{table}"
        );
    }
}
