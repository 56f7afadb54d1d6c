//! `trifocal-servo`: the launcher. `trifocal-servo run SCENARIO.toml` runs the pipeline as
//! separate processes over iceoryx2 (`--in-process`: in this process, lockstep) and writes the
//! run directory (summary.json, steps.csv, latency histograms, plots).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod bench;
mod multi;

use clap::{Parser, Subcommand};
use trifocal_pipeline::output::Summary;
use trifocal_pipeline::report::write_run_dir;
use trifocal_pipeline::runner::{run_in_process, run_in_process_with_progress};
use trifocal_pipeline::scenario::{Scenario, TimingMode};
use trifocal_pipeline::sweep::{self, StartDistribution};
use trifocal_runtime::graph::Graph;

/// Exit status of a run that finished but did not converge (or failed on the way).
const EXIT_NOT_CONVERGED: u8 = 3;
/// Exit status of an error: bad scenario, impossible scenario, I/O, a service that died.
const EXIT_ERROR: u8 = 2;
/// Exit status after Ctrl-C (128 + SIGINT, as shells report it).
const EXIT_INTERRUPTED: u8 = 130;

/// How `run` executes the stages.
enum Mode {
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

/// Why `run` produced no summary.
enum RunFailed {
    Interrupted,
    Error(String),
}

impl From<String> for RunFailed {
    fn from(e: String) -> Self {
        RunFailed::Error(e)
    }
}

#[derive(Parser)]
#[command(
    name = "trifocal-servo",
    version,
    about = "Image-based pose regulation of a wheeled robot with the trifocal tensor and a virtual target"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario and write its run directory.
    Run {
        /// The scenario file (see docs/SCENARIOS.md; the paper's cases are in launch/scenarios/).
        scenario: PathBuf,
        /// Run the stages in this process (lockstep, simulated time) instead of as services.
        #[arg(long)]
        in_process: bool,
        /// The iceoryx2 domain of a multi-process run (`default`: iceoryx2's default config).
        #[arg(long, default_value = trifocal_runtime::domain::DEFAULT_DOMAIN)]
        domain: String,
        /// Override a scenario key with a TOML value, e.g. --set noise_px=0 --set start=[4,-9,40].
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Run directory (default: runs/<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run many random starts around the target (in-process, on all cores) and measure the
    /// success rate: one steps CSV per start, sweep.csv and sweep.json.
    Sweep {
        /// The scenario every start shares (scene, camera, noise, control); only `start` varies.
        scenario: PathBuf,
        /// Number of starts.
        #[arg(long, default_value_t = 100)]
        starts: usize,
        /// Seed of the start distribution (start i depends only on this seed and i).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Distance from the target, m: MIN,MAX.
        #[arg(long, default_value = "5,15", value_parser = parse_range)]
        distance: (f64, f64),
        /// Bearing around the target, deg (0 = behind it, towards +x positive): MIN,MAX.
        #[arg(long, default_value = "-180,180", value_parser = parse_range, allow_hyphen_values = true)]
        bearing: (f64, f64),
        /// Start heading, deg (0 = facing the target's forward axis): MIN,MAX.
        #[arg(long, default_value = "-80,80", value_parser = parse_range, allow_hyphen_values = true)]
        heading: (f64, f64),
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Output directory (default: runs/sweep-<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Latency harness: the in-process chain, the multi-process pipeline in realtime under each
    /// CPU placement, and raw iceoryx2 and Unix-socket hops, in one go (several minutes for the
    /// default 10,000 frames: each pipeline run takes frames x 10 ms).
    Bench {
        /// The scenario (scene, camera) every configuration shares.
        #[arg(long, default_value = "launch/scenarios/l2-hypercatadioptric.toml")]
        scenario: PathBuf,
        /// Output directory (default: runs/bench).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Frames (and hop samples) per configuration.
        #[arg(long, default_value_t = 10_000)]
        frames: u64,
        /// Period of the raw hops, microseconds.
        #[arg(long, default_value_t = bench::HOP_PERIOD_US)]
        hop_period_us: u64,
        /// Measure one part only: in-process, pipeline or hops.
        #[arg(long)]
        only: Option<String>,
    },
    /// The receiving end of one bench hop (started by `bench`).
    #[command(hide = true)]
    BenchPeer {
        #[arg(long)]
        transport: String,
        #[arg(long)]
        domain: String,
        #[arg(long)]
        socket: PathBuf,
        #[arg(long)]
        count: u64,
        #[arg(long)]
        cpu: usize,
        #[arg(long)]
        period_us: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Final errors of the paper's cases: L1-L3 x cameras x {0, 0.5 px} x {robust,
    /// paper-literal} virtual target, in-process, as a Markdown table.
    Table {
        /// Folder of the scenario files `l{1,2,3}-{perspective,paracatadioptric,hypercatadioptric}.toml`.
        #[arg(long, default_value = "launch/scenarios")]
        scenarios: PathBuf,
        /// Seed of every run.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            scenario,
            in_process,
            domain,
            overrides,
            out,
        } => {
            let mode = if in_process {
                Mode::InProcess
            } else {
                Mode::MultiProcess { domain }
            };
            match run(&scenario, &mode, &overrides, out) {
                Ok(true) => ExitCode::SUCCESS,
                Ok(false) => ExitCode::from(EXIT_NOT_CONVERGED),
                Err(RunFailed::Interrupted) => {
                    eprintln!("interrupted: every service was stopped");
                    ExitCode::from(EXIT_INTERRUPTED)
                }
                Err(RunFailed::Error(e)) => {
                    eprintln!("error: {e}");
                    ExitCode::from(EXIT_ERROR)
                }
            }
        }
        Command::Bench {
            scenario,
            out,
            frames,
            hop_period_us,
            only,
        } => match bench::run(&bench::BenchOptions {
            scenario,
            out: out.unwrap_or_else(bench::default_out),
            frames,
            hop_period: std::time::Duration::from_micros(hop_period_us),
            only,
        }) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(EXIT_ERROR)
            }
        },
        Command::BenchPeer {
            transport,
            domain,
            socket,
            count,
            cpu,
            period_us,
            out,
        } => match bench::Transport::from_arg(&transport).and_then(|t| {
            let period = std::time::Duration::from_micros(period_us);
            bench::peer(t, &domain, &socket, count, cpu, period, &out)
        }) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("bench-peer: {e}");
                ExitCode::from(EXIT_ERROR)
            }
        },
        Command::Sweep {
            scenario,
            starts,
            seed,
            distance,
            bearing,
            heading,
            threads,
            overrides,
            out,
        } => {
            let dist = StartDistribution {
                distance_m: distance,
                bearing_deg: bearing,
                heading_deg: heading,
            };
            match sweep(&scenario, &overrides, &dist, starts, seed, threads, out) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(EXIT_ERROR)
                }
            }
        }
        Command::Table { scenarios, seed } => match table(&scenarios, seed) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(EXIT_ERROR)
            }
        },
    }
}

fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("expected MIN,MAX, got {s:?}"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<f64>()
            .map_err(|e| format!("{v:?} is not a number: {e}"))
    };
    Ok((parse(a)?, parse(b)?))
}

fn scenario_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scenario".into())
}

fn sweep(
    path: &Path,
    overrides: &[String],
    dist: &StartDistribution,
    n: usize,
    seed: u64,
    threads: Option<usize>,
    out: Option<PathBuf>,
) -> Result<(), String> {
    let base = Scenario::load_with_overrides(path, overrides).map_err(|e| e.to_string())?;
    dist.validate()?;
    let name = scenario_name(path);
    let out = out.unwrap_or_else(|| PathBuf::from("runs").join(format!("sweep-{name}")));
    let starts_dir = out.join("starts");
    std::fs::create_dir_all(&starts_dir)
        .map_err(|e| format!("cannot create {}: {e}", starts_dir.display()))?;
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
        std::fs::write(&p, bytes).map_err(|e| format!("cannot write {}: {e}", p.display()))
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
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    write(out.join("sweep.json"), json.as_bytes())?;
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

/// The README's table of final errors.
fn table(dir: &Path, seed: u64) -> Result<(), String> {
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
                    let scenario = Scenario::load_with_overrides(&path, &overrides)
                        .map_err(|e| e.to_string())?;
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

/// Runs a scenario; `Ok(converged)`.
fn run(
    path: &Path,
    mode: &Mode,
    overrides: &[String],
    out: Option<PathBuf>,
) -> Result<bool, RunFailed> {
    let scenario = Scenario::load_checked(path, overrides, &Graph::check_scenario)
        .map_err(|e| e.to_string())?;
    let name = scenario_name(path);
    if let Some(w) = scenario.domain_warning() {
        eprintln!("warning: {w}");
    }
    let out = out.unwrap_or_else(|| PathBuf::from("runs").join(&name));
    std::fs::create_dir_all(&out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;

    let record = match mode {
        Mode::InProcess => {
            if scenario.timing.mode == TimingMode::Realtime {
                eprintln!(
                    "warning: timing.mode = realtime applies to multi-process runs; in-process runs are lockstep"
                );
            }
            eprintln!("running {name} in-process ...");
            let terminal = std::io::stderr().is_terminal();
            let t_end = scenario.t_end_s;
            let mut shown = f64::NEG_INFINITY;
            let record = run_in_process_with_progress(&scenario, |t| {
                // A progress line on a terminal, redrawn every simulated 10 s.
                if terminal && t - shown >= 10.0 {
                    shown = t;
                    eprint!("\r  t = {t:5.1} s of {t_end} s");
                }
            })
            .map_err(|e| format!("{}: {e}", path.display()))?;
            if terminal {
                eprintln!();
            }
            record
        }
        Mode::MultiProcess { domain } => {
            let timing = match scenario.timing.mode {
                TimingMode::Lockstep => "lockstep",
                TimingMode::Realtime => "realtime",
            };
            eprintln!("running {name} as services ({timing}, domain `{domain}`) ...");
            match multi::run_multi_process(&scenario, domain, &out) {
                Ok(record) => record,
                Err(multi::LaunchError::Interrupted) => return Err(RunFailed::Interrupted),
                Err(e) => return Err(format!("{}: {e}", path.display()).into()),
            }
        }
    };
    let summary = Summary::new(&name, &scenario, mode.label(), &record);
    write_run_dir(&out, &name, &scenario, &summary, &record).map_err(|e| e.to_string())?;
    print_summary(&summary, &out);
    Ok(summary.converged)
}

fn print_summary(s: &Summary, out: &Path) {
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
    println!("  run directory: {}", out.display());
}
