//! `trifocal-servo run`: one scenario, in this process or as the services of its graph, and its
//! run directory.

use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::Context;
use trifocal_pipeline::output::Summary;
use trifocal_pipeline::report::write_run_dir;
use trifocal_pipeline::runner::{Failure, RunRecord, run_in_process_writing};
use trifocal_pipeline::scenario::{Scenario, TimingMode};
use trifocal_runtime::graph::{Graph, RECORDER};

use crate::multi;

/// How `run` executes the stages.
pub enum Mode {
    InProcess,
    MultiProcess { domain: String },
}

impl Mode {
    fn label(&self) -> &'static str {
        match self {
            Mode::InProcess => "in-process",
            Mode::MultiProcess { .. } => "multi-process",
        }
    }
}

/// A scenario file with its overrides, checked whole: its ranges and its process graph. Every
/// verb reads scenarios this way, so a file a run refuses is refused by a sweep too.
pub fn load_scenario(path: &Path, overrides: &[String]) -> anyhow::Result<Scenario> {
    Ok(Scenario::load_checked(
        path,
        overrides,
        &Graph::check_scenario,
    )?)
}

/// The scenario's name: its file's stem.
pub fn scenario_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scenario".into())
}

/// An in-process run stopped by a signal (its run directory is written first).
#[derive(Debug, thiserror::Error)]
#[error(
    "interrupted: the run stopped at its current step ({})",
    trifocal_runtime::signals::signal_name(*signal)
)]
pub struct Interrupted {
    pub signal: i32,
}

/// What `run` records besides the run directory's usual files.
#[derive(Clone, Copy, Debug, Default)]
pub struct Recording {
    /// The frames of an image run, into `OUT/recording` (`images.record`).
    pub images: bool,
    /// Every message, into `OUT/run.mcap` (the recorder service).
    pub messages: bool,
}

/// Runs a scenario and writes its run directory; `Ok(converged)`.
pub fn run(
    path: &Path,
    mode: &Mode,
    overrides: &[String],
    out: Option<PathBuf>,
    recording: Recording,
) -> anyhow::Result<bool> {
    let name = scenario_name(path);
    let out = out.unwrap_or_else(|| PathBuf::from("runs").join(&name));
    let mut overrides = overrides.to_vec();
    if recording.messages {
        if matches!(mode, Mode::InProcess) {
            anyhow::bail!(
                "--record records the messages between the services; an in-process run has \
                 none: drop --in-process"
            );
        }
        overrides.push(format!("services.{RECORDER}={{}}"));
    }
    if recording.images {
        let dir = std::path::absolute(out.join(RECORDING_DIR))
            .with_context(|| format!("cannot resolve {}", out.display()))?;
        let value = toml::Value::String(dir.to_string_lossy().into_owned());
        overrides.push(format!("images.record={value}"));
    }
    let scenario = load_scenario(path, &overrides)?;
    let _claim = crate::rundir::claim(&out)?;
    let (summary, _) = execute(&scenario, &name, &path.display().to_string(), mode, &out)?;
    Ok(summary.converged)
}

/// Where `run --record-images` records, in the run directory.
pub const RECORDING_DIR: &str = "recording";

/// Runs a loaded scenario (`origin` names it in errors), writes the run directory `out` (which
/// the caller has claimed, [`crate::rundir::claim`]) and prints the summary. A multi-process run
/// the launcher ended (a stall, a dead service, a signal) writes its run directory too, with the
/// steps so far and the failure, then returns the error that sets the exit status.
pub fn execute(
    scenario: &Scenario,
    name: &str,
    origin: &str,
    mode: &Mode,
    out: &Path,
) -> anyhow::Result<(Summary, RunRecord)> {
    if let Some(w) = scenario.domain_warning() {
        eprintln!("warning: {w}");
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;

    let mut aborted = None;
    let record = match mode {
        Mode::InProcess => {
            if scenario.timing.mode == TimingMode::Realtime {
                eprintln!(
                    "warning: timing.mode = realtime applies to multi-process runs; in-process runs are lockstep"
                );
            }
            // SIGINT, SIGTERM, SIGHUP end the run after its current step, which is kept.
            trifocal_runtime::domain::install_signal_handler();
            eprintln!("running {name} in-process ...");
            let terminal = std::io::stderr().is_terminal();
            let t_end = scenario.t_end_s;
            let mut shown = f64::NEG_INFINITY;
            // Each step is written to steps.csv as it is taken: a fixed memory at any length.
            let progress = |t: f64| {
                // A progress line on a terminal, redrawn every simulated 10 s.
                if terminal && t - shown >= 10.0 {
                    shown = t;
                    eprint!("\r  t = {t:5.1} s of {t_end} s");
                }
                match trifocal_runtime::signals::termination_signal() {
                    Some(signal) => {
                        ControlFlow::Break(Failure::Aborted(Interrupted { signal }.to_string()))
                    }
                    None => ControlFlow::Continue(()),
                }
            };
            let record = run_in_process_writing(scenario, progress, &out.join("steps.csv"))
                .with_context(|| origin.to_owned())?;
            if terminal {
                eprintln!();
            }
            if let Some(signal) = trifocal_runtime::signals::termination_signal() {
                aborted = Some(anyhow::Error::new(Interrupted { signal }));
            }
            record
        }
        Mode::MultiProcess { domain } => {
            let timing = match scenario.timing.mode {
                TimingMode::Lockstep => "lockstep",
                TimingMode::Realtime => "realtime",
            };
            eprintln!("running {name} as services ({timing}, domain `{domain}`) ...");
            let run = multi::run_multi_process(scenario, domain, out)
                .with_context(|| origin.to_owned())?;
            aborted = run.aborted.map(anyhow::Error::new);
            run.record
        }
    };
    let summary = Summary::new(name, scenario, mode.label(), &record);
    write_run_dir(out, name, scenario, &summary, &record)?;
    print_summary(&summary, out);
    if let Some(e) = aborted {
        return Err(e.context(origin.to_owned()));
    }
    Ok((summary, record))
}

pub(crate) fn print_summary(s: &Summary, out: &Path) {
    println!(
        "{} ({}, {} px, seed {}): {} steps, final pose ({:.4} m, {:.4} m, {:.3} deg)",
        s.scenario,
        s.camera,
        s.noise_px,
        s.seed,
        s.steps,
        s.final_pose.x_m,
        s.final_pose.y_m,
        s.final_pose.phi_deg
    );
    println!(
        "  final error {:.4} m, {:.3} deg: {}",
        s.final_error.position_m,
        s.final_error.orientation_deg,
        if s.converged {
            "converged"
        } else {
            "NOT converged"
        }
    );
    if let Some(f) = &s.failure {
        println!("  failure: {f}");
    }
    if let Some(a) = &s.approach {
        let handover = a
            .handover_s
            .map_or("never".to_owned(), |t| format!("at t = {t:.1} s"));
        println!(
            "  approach: {:.1} s to the waypoint ({:.2} m driven), {:.1} s turning; the law took \
             over {handover}",
            a.go_s, a.path_m, a.turn_s
        );
    }
    println!(
        "  max |v| {:.3} m/s, max |w| {:.2} deg/s; end-to-end p50 {:.1} us, max {:.1} us (budget {} s)",
        s.max_abs_v_mps,
        s.max_abs_w_dps,
        s.latency_us.end_to_end.p50,
        s.latency_us.end_to_end.max,
        s.budget_s
    );
    if let Some(cpu) = &s.cpu {
        println!(
            "  CPU of the services {:.3} s over their {:.3} s of life ({:.2}% of one core)",
            cpu.services_s, cpu.wall_s, cpu.services_percent_of_one_core
        );
    }
    if let Some(r) = &s.recording {
        let verdict = match (&r.problem, r.complete, r.lost) {
            (Some(p), _, _) => format!("incomplete: {p}"),
            (None, true, _) => "every message sent is in it".to_owned(),
            (None, false, 0) => "counts of a process of your own are unknown".to_owned(),
            (None, false, lost) => format!("{lost} messages sent are not in it"),
        };
        println!(
            "  recording: {} ({} messages, {:.1} MB): {verdict}",
            out.join(&r.file).display(),
            r.messages,
            r.bytes as f64 / 1e6
        );
    }
    if let Some(r) = s.restarts.as_ref().filter(|r| r.total > 0) {
        let each: Vec<String> = r
            .per_service
            .iter()
            .filter(|(_, n)| **n > 0)
            .map(|(name, n)| format!("{name} {n}"))
            .collect();
        println!(
            "  restarts: {} ({}), {} frames lost",
            r.total,
            each.join(", "),
            r.frames_lost
        );
    }
    println!("  run directory: {}", out.display());
}
