//! `trifocal-servo`: the launcher. `trifocal-servo run SCENARIO.toml` runs the pipeline as
//! separate processes over iceoryx2 (`--in-process`: in this process, lockstep) and writes the
//! run directory (summary.json, steps.csv, latency histograms, plots); `sweep`, `table` and
//! `bench` measure the method and the pipeline. This file is the command line; each verb is a
//! module of its own.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench;
mod contract;
mod multi;
mod render;
mod replay;
mod replay_mcap;
mod run;
mod rundir;
mod sweep;
mod table;
mod teach;

/// Exit status of a run that finished but did not converge (or failed on the way).
const EXIT_NOT_CONVERGED: u8 = 3;
/// Exit status of an error: bad scenario, impossible scenario, I/O, a service that died.
const EXIT_ERROR: u8 = 2;
/// Exit status after a signal that stops the run: 128 + its number, as shells report it (130
/// Ctrl-C / SIGINT, 143 SIGTERM, 129 SIGHUP).
fn exit_interrupted(signal: i32) -> u8 {
    u8::try_from(128 + signal).unwrap_or(130)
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

/// Where a run's stages execute (`run`, `replay`).
#[derive(clap::Args)]
struct Execution {
    /// Run the stages in this process (lockstep, simulated time) instead of as services.
    #[arg(long)]
    in_process: bool,
    /// The iceoryx2 domain of a multi-process run (`default`: iceoryx2's default config).
    #[arg(long, default_value = trifocal_runtime::domain::DEFAULT_DOMAIN, value_parser = parse_domain)]
    domain: String,
}

/// A domain name is checked with the command line, so that a bad one is the option's error
/// (clap's usage error, exit 2), not an error of the scenario file being run.
fn parse_domain(name: &str) -> Result<String, String> {
    trifocal_runtime::domain::Domain::new(name)
        .map(|_| name.to_string())
        .map_err(|e| e.to_string())
}

impl Execution {
    fn mode(self) -> run::Mode {
        if self.in_process {
            run::Mode::InProcess
        } else {
            run::Mode::MultiProcess {
                domain: self.domain,
            }
        }
    }
}

/// Where `replay run.mcap` starts.
#[derive(Clone, Copy, Debug, Default, clap::ValueEnum)]
enum FromStage {
    /// The recorded frames into the tensor stage.
    #[default]
    Tensor,
    /// The recorded estimates into control.
    Control,
}

impl From<FromStage> for trifocal_runtime::replay::FromStage {
    fn from(f: FromStage) -> Self {
        match f {
            FromStage::Tensor => Self::Tensor,
            FromStage::Control => Self::Control,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario and write its run directory.
    Run {
        /// The scenario file (see docs/SCENARIOS.md; the paper's cases are in launch/scenarios/).
        scenario: PathBuf,
        #[command(flatten)]
        execution: Execution,
        /// Override a scenario key with a TOML value, e.g. --set noise_px=0 --set start=[4,-9,40].
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Run directory (default: runs/<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Record an image run's frames, poses and teach directory into OUT/recording (what
        /// `replay` plays; `images.record` in the scenario).
        #[arg(long)]
        record_images: bool,
        /// Record every message of the run into OUT/run.mcap (the recorder service,
        /// `[services.recorder]` in the scenario): `replay` and `info` read it, Foxglove shows it.
        #[arg(long)]
        record: bool,
    },
    /// The teach step of a real camera: detect the features of the image taken at the target
    /// pose and write the teach directory (teach.toml, target.png, keypoints.bin and teach.png,
    /// what was kept) that image runs and `replay` read (docs/CONTRACT.md section 3).
    Teach {
        /// The teach image (PNG, grey or colour), at the calibration's resolution; several
        /// images taken with the robot standing still at the target are averaged pixel by
        /// pixel first (their noise / sqrt(N), as `references.still_frames` averages the other
        /// reference views; 10-30 frames).
        #[arg(required = true, num_args = 1..)]
        image: Vec<PathBuf>,
        /// The camera's calibration: OpenCV FileStorage YAML/JSON, Kalibr camchain.yaml, or a
        /// scenario / teach / calibration TOML (its [camera]).
        #[arg(long)]
        calibration: PathBuf,
        /// Which camera of a Kalibr chain (default cam0).
        #[arg(long)]
        camera: Option<String>,
        /// Free text kept in the teach file.
        #[arg(long, default_value = "")]
        description: String,
        /// The teach directory (default: runs/teach-<image name>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Play a recording again. A run's messages (RUN_DIR/run.mcap of `run --record`): the
    /// recorded frames through the tensor and control stages in this process, compared with
    /// what the services sent, and the run directory regenerated from the recording (exit 0
    /// when every message is reproduced, 3 when some differ). A recorded image folder
    /// (frames.csv or *.png, e.g. OUT/recording of `run --record-images`): through the
    /// tracker, tensor and control, the pose recovered from the tensor and the commands, per
    /// frame, against the recording's ground truth.
    Replay {
        /// The recording: a run.mcap, or an image folder.
        folder: PathBuf,
        /// run.mcap: where the replay starts (`tensor`: from the recorded frames; `control`:
        /// from the recorded estimates).
        #[arg(long, value_enum)]
        from_stage: Option<FromStage>,
        /// The teach directory (default: FOLDER/teach).
        #[arg(long)]
        teach: Option<PathBuf>,
        /// The camera's calibration (default: the teach file's); must be the teach's.
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Which camera of a Kalibr chain.
        #[arg(long)]
        camera: Option<String>,
        /// The scenario giving timing, initial move and control (default: FOLDER/scenario.toml,
        /// else the default scenario).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Play at the recorded pace (realtime) instead of as fast as the pipeline goes.
        #[arg(long)]
        recorded_pace: bool,
        #[command(flatten)]
        execution: Execution,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Run directory (default: runs/replay-<folder name>; for a run.mcap: DIR/replay beside
        /// it).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// What a recording (run.mcap) holds: its topics, message counts, time span, the recorded
    /// run's scenario and, from the summary.json beside it, how the run ended.
    Info {
        /// The recording.
        file: PathBuf,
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
    /// What the simulated camera sees: the scenario's world rendered at the target and at the
    /// start, as PNG files.
    Render {
        /// The scenario file (its `[world]`, `[camera]` and `[render]` tables).
        scenario: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Output directory (default: runs/render-<scenario name>).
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
        /// Measure one part only.
        #[arg(long, value_enum)]
        only: Option<bench::Part>,
    },
    /// The receiving end of one bench hop (started by `bench`).
    #[command(hide = true)]
    BenchPeer {
        #[arg(long, value_enum)]
        transport: bench::Transport,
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
        /// An image of WIDTHxHEIGHT instead of a feature frame.
        #[arg(long)]
        image: Option<String>,
    },
    /// The message contract as JSON, from the Rust types (for bindings in other languages:
    /// apis/python); with --scene, what a simulated feature camera needs to render a scenario.
    Contract {
        /// Print the scene of this scenario (points, camera, noise, reference views) instead.
        #[arg(long)]
        scene: Option<PathBuf>,
        #[arg(long = "set", value_name = "KEY=VALUE", requires = "scene")]
        overrides: Vec<String>,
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
    /// Final errors of the paper's cases over several seeds, in process: per case the median
    /// and max position error, the max heading error and how many converged (Markdown, and
    /// every run as JSON with --json).
    Accuracy {
        /// Folder of the scenario files `l{1,2,3}-{perspective,paracatadioptric,hypercatadioptric}.toml`.
        #[arg(long, default_value = "launch/scenarios")]
        scenarios: PathBuf,
        /// Seeds FIRST-LAST (inclusive).
        #[arg(long, default_value = "1-10", value_parser = parse_seeds)]
        seeds: (u64, u64),
        /// Only the cases whose name contains this (e.g. `hyper`, `l3-`).
        #[arg(long)]
        only: Option<String>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Applied to every case, e.g. `--set noise_px=0`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Also write every run's result to this JSON file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// `FIRST-LAST` seeds, inclusive.
fn parse_seeds(text: &str) -> Result<(u64, u64), String> {
    let (a, b) = text.split_once('-').unwrap_or((text, text));
    let parse = |t: &str| {
        t.trim()
            .parse::<u64>()
            .map_err(|e| format!("`{t}` is not a seed: {e}"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if a > b || b - a >= 10_000 {
        return Err(format!("seeds {a}-{b}: FIRST <= LAST, at most 10000 seeds"));
    }
    Ok((a, b))
}

/// Exit 0 when a run converged (a replay reproduced its recording), else 3.
fn success_or_3(ok: bool) -> ExitCode {
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_NOT_CONVERGED)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            scenario,
            execution,
            overrides,
            out,
            record_images,
            record,
        } => {
            let mode = execution.mode();
            let recording = run::Recording {
                images: record_images,
                messages: record,
            };
            run::run(&scenario, &mode, &overrides, out, recording).map(success_or_3)
        }
        Command::Teach {
            image,
            calibration,
            camera,
            description,
            out,
        } => teach::teach(&image, &calibration, camera.as_deref(), &description, out)
            .map(|_| ExitCode::SUCCESS),
        Command::Replay {
            folder,
            from_stage,
            teach,
            calibration,
            camera,
            scenario,
            recorded_pace,
            execution,
            overrides,
            out,
        } if folder.is_file() => {
            let image_only = [
                ("--teach", teach.is_some()),
                ("--calibration", calibration.is_some()),
                ("--camera", camera.is_some()),
                ("--scenario", scenario.is_some()),
                ("--recorded-pace", recorded_pace),
                ("--in-process", execution.in_process),
                ("--set", !overrides.is_empty()),
            ];
            match image_only.iter().find(|(_, given)| *given) {
                Some((flag, _)) => Err(anyhow::anyhow!(
                    "{flag} is for an image folder; {} is a file, a run.mcap replayed in this \
                     process with the scenario it recorded (only --from-stage and --out apply)",
                    folder.display()
                )),
                None => replay_mcap::replay(&folder, from_stage.unwrap_or_default().into(), out),
            }
            .map(success_or_3)
        }
        Command::Replay {
            folder,
            from_stage: Some(_),
            ..
        } => Err(anyhow::anyhow!(
            "--from-stage is for a run.mcap; {} is an image folder, played from the camera",
            folder.display()
        )),
        Command::Info { file } => replay_mcap::info(&file).map(|()| ExitCode::SUCCESS),
        Command::Replay {
            folder,
            from_stage: None,
            teach,
            calibration,
            camera,
            scenario,
            recorded_pace,
            execution,
            overrides,
            out,
        } => {
            let options = replay::ReplayOptions {
                folder,
                teach,
                calibration,
                camera,
                scenario,
                recorded_pace,
                overrides,
                out,
            };
            // Open loop: nothing to converge; a run that ended early (features lost ...) exits 3.
            replay::replay(&options, &execution.mode()).map(|r| {
                if r.summary.failure.is_none() {
                    ExitCode::SUCCESS
                } else {
                    ExitCode::from(EXIT_NOT_CONVERGED)
                }
            })
        }
        Command::Render {
            scenario,
            overrides,
            out,
        } => render::render(&scenario, &overrides, out).map(|_| ExitCode::SUCCESS),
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
            let dist = trifocal_pipeline::sweep::StartDistribution {
                distance_m: distance,
                bearing_deg: bearing,
                heading_deg: heading,
            };
            sweep::sweep(&scenario, &overrides, &dist, starts, seed, threads, out)
                .map(|()| ExitCode::SUCCESS)
        }
        Command::Bench {
            scenario,
            out,
            frames,
            hop_period_us,
            only,
        } => bench::run(&bench::BenchOptions {
            scenario,
            out: out.unwrap_or_else(bench::default_out),
            frames,
            hop_period: std::time::Duration::from_micros(hop_period_us),
            only,
        })
        .map(|()| ExitCode::SUCCESS),
        Command::BenchPeer {
            transport,
            domain,
            socket,
            count,
            cpu,
            period_us,
            out,
            image,
        } => {
            // As a service: SIGTERM / SIGINT / SIGHUP end its wait (`wait_on`) cleanly.
            trifocal_runtime::domain::install_signal_handler();
            let period = std::time::Duration::from_micros(period_us);
            image
                .as_deref()
                .map_or(Ok(bench::Payload::Frame), bench::Payload::parse_image)
                .and_then(|payload| {
                    bench::peer(
                        transport, payload, &domain, &socket, count, cpu, period, &out,
                    )
                })
                .map(|()| ExitCode::SUCCESS)
        }
        Command::Contract { scene, overrides } => {
            contract::print(scene.as_deref(), &overrides).map(|()| ExitCode::SUCCESS)
        }
        Command::Table { scenarios, seed } => {
            table::table(&scenarios, seed).map(|()| ExitCode::SUCCESS)
        }
        Command::Accuracy {
            scenarios,
            seeds,
            only,
            threads,
            overrides,
            json,
        } => table::accuracy(&table::AccuracyArgs {
            dir: &scenarios,
            seeds,
            only: only.as_deref(),
            threads,
            overrides: &overrides,
            json: json.as_deref(),
        })
        .map(|()| ExitCode::SUCCESS),
    };
    result.unwrap_or_else(|e| {
        if let Some(interrupted @ multi::LaunchError::Interrupted { signal }) =
            e.downcast_ref::<multi::LaunchError>()
        {
            eprintln!("{interrupted}");
            return ExitCode::from(exit_interrupted(*signal));
        }
        if let Some(interrupted) = e.downcast_ref::<run::Interrupted>() {
            eprintln!("{interrupted}");
            return ExitCode::from(exit_interrupted(interrupted.signal));
        }
        eprintln!("error: {}", chain(&e));
        ExitCode::from(EXIT_ERROR)
    })
}

/// An error with its causes, `context: error: cause`, each said once: many errors already end
/// with their cause's own words.
fn chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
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
