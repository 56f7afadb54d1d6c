//! `trifocal-servo replay FOLDER`: the vision half of the pipeline on recorded images. The
//! recording (`trifocal_pipeline::recording`) is played by the camera (`images.replay`), the
//! tracker, tensor and control run as in any image run (as processes, or in process), and the
//! plant follows the recorded poses when the recording has them: open loop, the commands are
//! computed and reported but move nothing. The run directory gets what a run writes, and
//! `replay.csv` / `replay.json`: per frame the features tracked and used, the pose recovered
//! from the tensor, the command, and their errors against the ground truth.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use trifocal_pipeline::recording::{Recording, SCENARIO_FILE};
use trifocal_pipeline::replay_report::{ErrorStats, NEAR_GOAL_M, ReplayReport};
use trifocal_pipeline::runner::RunLength;
use trifocal_pipeline::scenario::{CameraOutput, DEFAULT_SCENARIO, TimingMode};
use trifocal_pipeline::teach::Teach;
use trifocal_runtime::graph::Graph;

use crate::run::{Mode, execute, load_scenario};
use crate::teach::load_calibration;

/// What `replay` was asked.
pub struct ReplayOptions {
    pub folder: PathBuf,
    pub teach: Option<PathBuf>,
    pub calibration: Option<PathBuf>,
    pub camera: Option<String>,
    pub scenario: Option<PathBuf>,
    /// At the recorded pace (realtime) rather than as fast as the pipeline goes (lockstep).
    pub recorded_pace: bool,
    pub overrides: Vec<String>,
    pub out: Option<PathBuf>,
}

/// Replays a recording; returns its report.
pub fn replay(o: &ReplayOptions, mode: &Mode) -> anyhow::Result<ReplayReport> {
    let folder = std::path::absolute(&o.folder)?;
    let recording = Recording::open(&folder)?;
    let teach_dir = match &o.teach {
        Some(d) => std::path::absolute(d)?,
        None => recording.teach_dir().with_context(|| {
            format!(
                "{} has no teach/ directory: give --teach DIR (written by `trifocal-servo \
                 teach IMAGE`)",
                folder.display()
            )
        })?,
    };
    let teach = Teach::load(&teach_dir)?;
    let calibration = match &o.calibration {
        Some(file) => load_calibration(file, o.camera.as_deref())?,
        None => teach.calibration.clone(),
    };
    if calibration != teach.calibration {
        bail!(
            "--calibration {} is not the calibration of the teach directory {}: teach again \
             with it",
            o.calibration.as_deref().unwrap_or(Path::new("")).display(),
            teach_dir.display()
        );
    }
    // The recording's own scenario (timing, initial move, control) unless told otherwise.
    let own = folder.join(SCENARIO_FILE);
    let own_scenario = o.scenario.is_none() && own.is_file();
    let base = match &o.scenario {
        Some(s) => s.clone(),
        None if own_scenario => own,
        None => default_scenario(),
    };
    let mut scenario = load_scenario(&base, &o.overrides)
        .with_context(|| format!("the scenario of the replay ({})", base.display()))?;
    scenario.camera.output = CameraOutput::Images;
    scenario.camera.calibration = calibration;
    scenario.images.teach = Some(teach_dir);
    scenario.images.replay = Some(folder.clone());
    scenario.images.record = None;
    scenario.timing.mode = if o.recorded_pace {
        TimingMode::Realtime
    } else {
        TimingMode::Lockstep
    };
    if let Some(period) = recording.period_s()
        && (period - scenario.timing.period_s).abs() > 1e-6 * period
    {
        eprintln!(
            "note: the recording's frames are {period} s apart: timing.period_s = {period} \
             (the scenario said {})",
            scenario.timing.period_s
        );
        scenario.timing.period_s = period;
    }
    // The run ends with the recording's last frame (`RunLength`), if not before: it must
    // at least hold the initial move, which gives the scale.
    let frames = recording.frames.len() as u64;
    let mut lockstep = scenario.clone();
    lockstep.timing.mode = TimingMode::Lockstep;
    lockstep.images = Default::default();
    if RunLength::new(&lockstep).law_steps_within(frames).is_none() {
        bail!(
            "{}: {frames} frames do not cover the initial move ({} m at {} m/s, every {} s): \
             record it from the placement on",
            folder.display(),
            scenario.initial_move.d0_m,
            scenario.initial_move.speed_mps,
            scenario.timing.period_s
        );
    }
    let uneven = recording.uneven_steps(scenario.timing.period_s);
    if uneven > 0 {
        eprintln!(
            "warning: {uneven} of the recording's {} time steps differ from {} s by more than \
             10 % (dropped frames, jitter): the replay takes every frame as one period after \
             the last",
            frames - 1,
            scenario.timing.period_s
        );
    }
    let poses = recording.poses();
    if let Some(first) = poses.as_ref().and_then(|p| p.first()) {
        scenario.start = [first.x, first.y, first.phi.to_degrees()];
    }
    scenario
        .validate()
        .and_then(|()| Graph::check_scenario(&scenario))
        .map_err(|e| anyhow::anyhow!("{}: {}", base.display(), e.message))?;

    let name = format!(
        "replay-{}",
        folder
            .file_name()
            .map_or("recording".into(), |n| n.to_string_lossy())
    );
    let out = o
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&name));
    eprintln!(
        "replaying {} frames of {}{}",
        recording.frames.len(),
        folder.display(),
        if poses.is_some() {
            " (with ground truth: the plant follows it)"
        } else {
            " (no ground truth: the plant integrates the commands, errors are not known)"
        }
    );
    let _claim = crate::rundir::claim_beside(&out, &folder)?;
    let (_, record) = execute(&scenario, &name, &folder.display().to_string(), mode, &out)?;
    let report = ReplayReport::new(&record, poses.as_deref());
    report
        .write(&out)
        .with_context(|| format!("cannot write the replay report into {}", out.display()))?;
    print_report(&report);
    Ok(report)
}

/// The default scenario from the current directory (a checkout's root), else from the
/// checkout this binary was built in.
fn default_scenario() -> PathBuf {
    let here = PathBuf::from(DEFAULT_SCENARIO);
    if here.is_file() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_SCENARIO)
}

fn print_report(r: &ReplayReport) {
    let s = &r.summary;
    println!(
        "  replay: {} frames, {} with a pose from the tensor",
        s.frames, s.estimated
    );
    let line = |what: &str, unit: &str, e: &Option<ErrorStats>| {
        if let Some(e) = e {
            println!(
                "    {what}: median {:.4}{unit}, p95 {:.4}{unit}, max {:.4}{unit} ({} frames)",
                e.median, e.p95, e.max, e.frames
            );
        }
    };
    if s.ground_truth {
        line(
            &format!("position error (farther than {NEAR_GOAL_M} m)"),
            " m",
            &s.position_error_m,
        );
        line("  relative to the distance", "", &s.relative_position_error);
        line("heading error", " deg", &s.heading_error_deg);
        if let (Some(p), Some(h)) = (s.last_position_error_m, s.last_heading_error_deg) {
            println!("    last frame: {p:.4} m, {h:.3} deg");
        }
    } else {
        println!(
            "    no ground truth: the final pose above is the commands integrated from the \
             scenario's start, not a measurement"
        );
    }
    println!("    per frame: replay.csv, summary: replay.json, figure: estimate.png");
}
