//! The in-process lockstep runner: camera -> tensor -> control -> plant by function calls, in
//! simulated time, deterministic for a given scenario and seed.

use std::ops::ControlFlow;
use std::time::Instant;

use hdrhistogram::Histogram;
use trifocal_geometry::camera::{CalibrationError, Camera};
use trifocal_geometry::estimate::EstimationError;
use trifocal_geometry::robust::RobustConfig;
use trifocal_geometry::tensor::{Element, PlanarPose};

use crate::camera::SyntheticCamera;
use crate::control_stage::{
    ControlSettings, ControlStage, ControlStageError, StepPhase, Telemetry,
};
use crate::frame::{
    Feature, FeatureFrame, ReferenceViews, TensorStageError, VelocityCommand, ViewSet,
};
use crate::image_camera::{ImageCamera, ImageCameraError};
use crate::image_tracking::{ImageTracking, TrackedImages};
use crate::plant::Plant;
use crate::scenario::{CameraOutput, RobustMode, Scenario};
use crate::steps::StepLog;
use crate::tensor_stage::TensorStage;
use trifocal_vision::image::Image;
use trifocal_vision::render::RenderError;
use trifocal_vision::tracker::TrackerError;

pub use crate::control_stage::MIN_VISIBLE_POINTS;

/// One row of `steps.csv`: the pose at the frame's capture and what control did with it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRecord {
    pub seq: u64,
    pub pose: PlanarPose,
    /// Features of the frame (tracked, in an image run) before the tensor's robust choice.
    pub features_tracked: usize,
    /// How well the tensor of this frame was determined, when it was estimated.
    pub tensor: Option<TensorQuality>,
    pub command: VelocityCommand,
    pub telemetry: Telemetry,
    pub phase: StepPhase,
}

/// What the tensor stage says of one estimate (the `TensorEstimate` message's counts).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TensorQuality {
    /// Triplets matched between the frame and both reference views.
    pub matched: usize,
    /// Triplets the estimate used (the inliers when robust).
    pub used: usize,
    /// Smallest over second-smallest singular value of the linear system.
    pub singular_ratio: f64,
    /// RMS over the used triplets of the incidence residual (`TrifocalTensor::incidence_residual`).
    pub rms_residual: f64,
}

impl From<&crate::frame::TensorOutput> for TensorQuality {
    fn from(o: &crate::frame::TensorOutput) -> Self {
        Self {
            matched: o.matched,
            used: o.used,
            singular_ratio: o.singular_ratio,
            rms_residual: o.rms_residual,
        }
    }
}

/// Smallest `|tan(psi) sin(phi) - cos(phi)|` [`StepRecord::estimated_pose`] divides by.
const MIN_ALONG: f64 = 0.05;

impl StepRecord {
    /// The pose in the target frame that this step's measurement implies, given the scale
    /// `alpha` the virtual target recovered (from t = 0 on; `None` before, or where it is not
    /// defined). The telemetry's outputs give it (docs/METHOD.md 3.7): `phi = -atan(xi2)`,
    /// `x = y tan(psi)` and `xi1 = alpha (x sin phi - y cos phi)`: the same pose as the
    /// tensor's `T331`, `T332` give inside the law's domain |phi| < 90 deg. `None` outside the
    /// law's phases and abeam of the goal (the robot beside it, along its own axis).
    pub fn estimated_pose(&self, alpha: f64) -> Option<PlanarPose> {
        // The law's phases only: the approach may turn the robot beyond 90 deg, where
        // -atan(xi2) is the heading half a turn off.
        if !self.phase.is_law() {
            return None;
        }
        let t = &self.telemetry;
        let phi = -t.xi2.atan();
        let (s, c) = phi.sin_cos();
        let tan_psi = t.psi.tan();
        // (x sin phi - y cos phi) / y: near 0 abeam of the goal, where xi1 and this ratio
        // are both ~0 and their quotient is noise.
        let along = tan_psi * s - c;
        if along.is_nan() || along.abs() < MIN_ALONG {
            return None;
        }
        let y = t.xi1 / alpha / along;
        let pose = PlanarPose::new(y * tan_psi, y, phi);
        [pose.x, pose.y, pose.phi]
            .iter()
            .all(|v| v.is_finite())
            .then_some(pose)
    }
}

/// Why a run that started did not reach its end normally.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Failure {
    #[error("features lost at frame {frame_seq}: {got} matched triplets, {need} needed")]
    FeaturesLost {
        frame_seq: u64,
        got: usize,
        need: usize,
    },
    #[error(
        "|phi| reached the singularity of the outputs at 90 deg (frame {frame_seq}, \
         measured phi = {phi_deg:.1} deg)"
    )]
    HeadingLimit { frame_seq: u64, phi_deg: f64 },
    #[error("estimation failed: {0}")]
    Estimation(String),
    #[error("control failed: {0}")]
    Control(String),
    #[error("camera failed: {0}")]
    Camera(String),
    /// The run was ended from outside its stages: the multi-process launcher saw it stall (the
    /// sentence names the silent stage), lost a service, or was asked to stop (SIGINT, SIGTERM,
    /// SIGHUP). The steps before count, as for any failure.
    #[error("{0}")]
    Aborted(String),
    /// A value that must not go on (`guard`): a non-finite tensor estimate or command (the
    /// control stage), or command or pose (the plant). `what` names it with its values, e.g.
    /// `command (v = NaN m/s, w = NaN rad/s)`.
    #[error("the {stage} stage stopped the run at frame {frame_seq}: non-finite {what}")]
    NonFinite {
        stage: String,
        frame_seq: u64,
        what: String,
    },
    /// A finite command beyond the run's bounds ([`crate::guard::CommandBounds`]): stopped
    /// before it left control, or before the plant applied it.
    #[error(
        "the {stage} stage stopped the run at frame {frame_seq}: command beyond the limits: {what}"
    )]
    OutOfLimits {
        stage: String,
        frame_seq: u64,
        what: String,
    },
}

/// Why a run could not start.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RunError {
    #[error("camera: {0}")]
    Camera(#[from] CalibrationError),
    #[error("images: {0}")]
    Render(#[from] RenderError),
    /// The teach directory, the recording played or written (in words: the error is
    /// neither `Clone` nor `PartialEq`, and the services report it as text too).
    #[error("images: {0}")]
    Images(String),
    /// Images: the tracker cannot teach from the target image or associate frame 0 with it
    /// (in both modes the same sentence: the tracker process reports it as text).
    #[error("the camera cannot start: {0}")]
    CameraStart(String),
    #[error(
        "impossible scenario: only {got} of the scene's points are visible in both the target \
         view and from the start, at least {need} are needed"
    )]
    TooFewVisible { got: usize, need: usize },
    /// The steps file could not be created (`steps.csv` of the run directory).
    #[error("cannot create {path}: {message}")]
    Output { path: String, message: String },
}

impl From<ImageCameraError> for RunError {
    fn from(e: ImageCameraError) -> Self {
        match e {
            ImageCameraError::Render(e) => RunError::Render(e),
            other => RunError::Images(other.to_string()),
        }
    }
}

/// The stages of the pipeline, in order: their names in `summary.json`, the `.hgrm` files, the
/// multi-process run's built-in services.
pub const STAGES: [&str; 4] = ["camera", "tensor", "control", "plant"];

/// Processing times (ns) of a run: each stage's (in process) or each process's (multi-process,
/// those that saved one), and the end-to-end time from a frame's capture to its command.
#[derive(Clone, Debug)]
pub struct Latency {
    pub end_to_end: Histogram<u64>,
    /// By stage or process name, in pipeline (start) order.
    pub stages: Vec<(String, Histogram<u64>)>,
}

impl Latency {
    /// No stage yet.
    pub fn new() -> Self {
        Self {
            end_to_end: latency_histogram(),
            stages: Vec::new(),
        }
    }

    /// The histogram of a stage, if it has one.
    pub fn stage(&self, name: &str) -> Option<&Histogram<u64>> {
        self.stages.iter().find(|(n, _)| n == name).map(|(_, h)| h)
    }
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

/// A latency histogram in nanoseconds (1 ns to 60 s, 3 significant digits), as every stage
/// records it, in process and in the services.
pub fn latency_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds")
}

/// Records `ns` (at least 1); a stall beyond the range is still counted, at the top.
pub fn record_ns(h: &mut Histogram<u64>, ns: u64) {
    h.saturating_record(ns.max(1));
}

/// The images a run leaves for the image-plane plot.
#[derive(Clone, Debug, Default)]
pub struct Images {
    pub target: Vec<Feature>,
    pub initial: Vec<Feature>,
    pub last: Vec<Feature>,
    /// Virtual target bearings (no pixels: many fall outside a perspective image).
    pub virtual_target: Vec<(u32, glam::DVec3)>,
}

/// What the virtual target recovered at t = 0, for the summary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VirtualTargetSummary {
    pub normaliser: Element,
    pub phi1: f64,
    pub phi2_0: f64,
    pub alpha: f64,
    /// Metric height of C3bar above the real cameras, `tz_norm / alpha`.
    pub virtual_height_m: f64,
    /// Points of the virtual target view.
    pub points: usize,
}

/// Everything a finished run produced.
#[derive(Clone, Debug)]
pub struct RunRecord {
    /// Every step, written to `steps.csv` as it came or kept in memory ([`StepLog`]), with a
    /// bounded copy for the plots.
    pub steps: StepLog,
    /// Pose after the last command.
    pub final_pose: PlanarPose,
    pub failure: Option<Failure>,
    pub images: Images,
    pub latency: Latency,
    /// Recovered quantities at t = 0, when the run got that far.
    pub virtual_target: Option<VirtualTargetSummary>,
    /// Wall time of the simulation itself, s.
    pub wall_s: f64,
    /// What the processes of a multi-process run used (`None` in process).
    pub processes: Option<ProcessUse>,
    /// The teach, initial and last images of an image run.
    pub rendered: Option<TrackedImages>,
}

/// CPU time and steady-state heap allocations of the processes of a multi-process run.
#[derive(Clone, Debug, PartialEq)]
pub struct ProcessUse {
    /// (process, CPU time in s: user + system), services first, then the launcher.
    pub per_process: Vec<(String, f64)>,
    /// (service, frames, heap allocations, samples sent) over the second half of the run.
    pub steady_state: Vec<(String, u64, u64, u64)>,
    /// Wall time the services lived (first spawn to the last one reaped), s.
    pub wall_s: f64,
    /// What the recorder wrote, checked against what was sent (a run with a recorder).
    pub recording: Option<RecordingCheck>,
    /// Restarts of the services that may restart (`restart = "on-failure"`), by name (0 for
    /// one that never died), and the frames lost with the dead processes.
    pub restarts: Vec<(String, u32)>,
    pub frames_lost: u64,
}

/// A run's recording (`run.mcap`) against what its processes sent.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingCheck {
    /// The file, in the run directory.
    pub file: String,
    pub bytes: u64,
    /// Per topic: messages written, and messages its publishers say they sent (`None`: a
    /// process of the user's own publishes it, which keeps no count).
    pub topics: Vec<(String, u64, Option<u64>)>,
    /// Why there is no count from the recorder (it died, or was killed), if so.
    pub problem: Option<String>,
}

impl RecordingCheck {
    /// Messages sent that the file lacks.
    pub fn lost(&self) -> u64 {
        self.topics
            .iter()
            .map(|(_, written, sent)| sent.map_or(0, |s| s.saturating_sub(*written)))
            .sum()
    }

    /// Every message sent is in the file, and every topic's count is known.
    pub fn complete(&self) -> bool {
        self.problem.is_none()
            && self
                .topics
                .iter()
                .all(|(_, written, sent)| *sent == Some(*written))
    }
}

/// The tensor stage a scenario asks for: robust when wrong matches are expected (or forced).
pub fn tensor_stage(scenario: &Scenario, camera: &Camera) -> TensorStage {
    // Images: the tracker's wrong associations are expected, a few per cent.
    let robust = match scenario.tracking.robust {
        RobustMode::On => true,
        RobustMode::Off => false,
        RobustMode::Auto => {
            scenario.tracking.wrong_match_rate > 0.0
                || scenario.camera.output == CameraOutput::Images
        }
    };
    let robust = robust.then(|| {
        let sigma = camera.angular_sigma(scenario.noise_px.max(0.05));
        RobustConfig {
            threshold_rad: scenario.tracking.robust_threshold_sigma * sigma,
            seed: scenario.seed,
            ..RobustConfig::default()
        }
    });
    TensorStage::new(robust)
}

/// The control stage of a scenario, given the target view p''.
pub fn control_stage(scenario: &Scenario, target_view: ViewSet) -> ControlStage {
    let stage = ControlStage::new(control_settings(scenario), target_view);
    stage.with_nan_commands(scenario.faults.nan_commands.clone())
}

/// The control stage's settings from the scenario.
pub fn control_settings(scenario: &Scenario) -> ControlSettings {
    ControlSettings {
        controller: scenario.controller_config(),
        virtual_target: scenario.virtual_target_config(),
        d0_m: scenario.initial_move.d0_m,
        move_speed_mps: scenario.initial_move.speed_mps,
        still_frames: scenario.references.still_frames,
        estimator: scenario.estimator_params(),
    }
}

/// When a run ends: `t_end_s / Ts` law steps after t = 0; an initial move that does not end
/// within its expected number of steps (+2: the virtual-target frame and t = 0) is a failure.
/// In realtime the camera's ticks jitter and odometry lags the frames by a step, so the move
/// may take a quarter longer (+5 frames) before that. Shared by the in-process runner and
/// the multi-process launcher, which watch the same sequence of steps.
#[derive(Clone, Copy, Debug)]
pub struct RunLength {
    law_steps: u64,
    move_steps: u64,
    t0_seq: Option<u64>,
    /// Inside the approach (the |phi| = 90 deg abort is off).
    approaching: bool,
    /// Steps recorded before this one: the frame number in lockstep; in realtime fewer when
    /// frames were dropped (e.g. those exposed while an image run's frame 0 was associated,
    /// the robot standing still), which the initial move's guard must not count.
    steps_before: u64,
    /// The frames of the recording a replay plays (`images.replay`): the run ends with its
    /// last one, if not before.
    frames: Option<u64>,
}

/// What [`RunLength::after_step`] decided.
#[derive(Clone, Debug, PartialEq)]
pub enum StepVerdict {
    Continue,
    /// The step just recorded was the last one.
    Last,
    Failed(Failure),
}

impl RunLength {
    pub fn new(scenario: &Scenario) -> Self {
        // Counted by the scenario, whose validation bounds them (`scenario::MAX_STEPS`).
        Self {
            law_steps: scenario.law_steps(),
            move_steps: scenario.move_steps(),
            t0_seq: None,
            approaching: false,
            steps_before: 0,
            // A recording that cannot be opened is the camera's error to report.
            frames: scenario
                .images
                .replay
                .as_ref()
                .and_then(|dir| crate::recording::Recording::open(dir).ok())
                .map(|r| r.frames.len() as u64),
        }
    }

    /// Steps a whole run takes, at most.
    pub fn max_steps(&self) -> u64 {
        self.law_steps + self.move_steps + 1
    }

    /// The law's steps (`t_end_s / Ts`) a run can take when it has only `frames` frames (a
    /// replayed recording): `None` when they do not even cover the initial move.
    pub fn law_steps_within(&self, frames: u64) -> Option<u64> {
        frames
            .checked_sub(self.move_steps + 1)
            .filter(|&n| n > 0)
            .map(|n| n.min(self.law_steps))
    }

    /// The frame at which the law started (t = 0), once it has.
    pub fn t0_seq(&self) -> Option<u64> {
        self.t0_seq
    }

    /// Call after recording step `seq` of phase `phase` with its telemetry time `t_s` (NaN
    /// before t = 0) and the plant's pose after applying its command. |phi| reaching 90 deg
    /// ends the run, except during the approach, which may drive at any heading.
    pub fn after_step(
        &mut self,
        seq: u64,
        phase: StepPhase,
        t_s: f64,
        pose_after: PlanarPose,
    ) -> StepVerdict {
        if self.t0_seq.is_none() && t_s == 0.0 {
            self.t0_seq = Some(seq);
        }
        let steps_before = self.steps_before;
        self.steps_before += 1;
        // A skipped frame during the approach is still the approach: it ends at the first step
        // of the law.
        if phase.is_approach() {
            self.approaching = true;
        } else if phase.is_law() {
            self.approaching = false;
        }
        if !self.approaching && pose_after.phi.abs() >= std::f64::consts::FRAC_PI_2 {
            return StepVerdict::Failed(Failure::HeadingLimit {
                frame_seq: seq,
                phi_deg: pose_after.phi.to_degrees(),
            });
        }
        if self.frames.is_some_and(|n| seq + 1 >= n) {
            return StepVerdict::Last;
        }
        match self.t0_seq {
            Some(t0) if seq + 1 - t0 >= self.law_steps => StepVerdict::Last,
            None if steps_before > self.move_steps => StepVerdict::Failed(Failure::Control(
                format!("the initial move did not end after {steps_before} steps"),
            )),
            _ => StepVerdict::Continue,
        }
    }
}

impl Failure {
    /// The failure a tensor stage error ends the run with (`None` for a skipped frame, which
    /// does not end it).
    pub fn from_tensor(e: TensorStageError) -> Option<Failure> {
        match e {
            TensorStageError::InvalidFrame { .. } => None,
            TensorStageError::Estimation {
                frame_seq,
                source: EstimationError::TooFewTriplets { got, need, .. },
            } => Some(Failure::FeaturesLost {
                frame_seq,
                got,
                need,
            }),
            other => Some(Failure::Estimation(other.to_string())),
        }
    }

    /// The failure a control stage error ends the run with, or the error that means the run
    /// could not start (too few points shared with the target view).
    pub fn from_control(e: ControlStageError) -> Result<Failure, RunError> {
        match e {
            ControlStageError::TooFewVisible { got, need } => {
                Err(RunError::TooFewVisible { got, need })
            }
            // The law refuses to act in the band where xi2 = -tan(phi) is singular.
            ControlStageError::Fault {
                frame_seq,
                measured_phi_deg,
            } if measured_phi_deg.is_finite() => Ok(Failure::HeadingLimit {
                frame_seq,
                phi_deg: measured_phi_deg,
            }),
            ControlStageError::NonFiniteEstimate {
                frame_seq,
                element,
                value,
            } => Ok(Failure::NonFinite {
                stage: "control".to_owned(),
                frame_seq,
                what: format!("tensor estimate ({element} = {value})"),
            }),
            ControlStageError::BadCommand { frame_seq, fault } => {
                Ok(fault.into_failure("control", frame_seq))
            }
            other => Ok(Failure::Control(other.to_string())),
        }
    }
}

impl VirtualTargetSummary {
    /// From the virtual reference views control announced at t = 0 (`None` for real ones).
    pub fn from_references(refs: &ReferenceViews) -> Option<Self> {
        let (Some(normaliser), Some(r)) = (refs.normaliser, refs.recovered) else {
            return None;
        };
        Some(Self {
            normaliser,
            phi1: r.phi1,
            phi2_0: r.phi2_0,
            alpha: r.alpha,
            virtual_height_m: refs.tz_norm / r.alpha,
            points: refs.target.len(),
        })
    }
}

/// Runs a validated scenario in one process, lockstep.
pub fn run_in_process(scenario: &Scenario) -> Result<RunRecord, RunError> {
    run_in_process_with_progress(scenario, |_| ControlFlow::Continue(()))
}

/// [`run_in_process`], calling `progress(t_s)` after every step with the time since t = 0 (NaN
/// before the law starts); `Break(failure)` ends the run there with that failure, the steps so
/// far kept (a run stopped by a signal).
pub fn run_in_process_with_progress(
    scenario: &Scenario,
    progress: impl FnMut(f64) -> ControlFlow<Failure>,
) -> Result<RunRecord, RunError> {
    run_loop(scenario, progress, None, StepLog::in_memory())
}

/// [`run_in_process_with_progress`] writing each step to `steps_csv` as it is taken, in memory
/// only a bounded copy ([`StepLog::writing`]): a run of any length within the scenario's
/// bounds in a fixed memory. The file is whole (flushed) when this returns; an error writing
/// it is in the record's [`StepLog::error`].
pub fn run_in_process_writing(
    scenario: &Scenario,
    progress: impl FnMut(f64) -> ControlFlow<Failure>,
    steps_csv: &std::path::Path,
) -> Result<RunRecord, RunError> {
    let log = StepLog::writing(steps_csv).map_err(|e| RunError::Output {
        path: steps_csv.display().to_string(),
        message: e.to_string(),
    })?;
    run_loop(scenario, progress, None, log)
}

/// [`run_in_process`] with frames on a fixed grid of `period` of wall-clock time (sleeping in
/// between), as a realtime pipeline's camera ticks: the same computation as the pipeline's
/// stages after the same idle time (cold caches, a vCPU woken from sleep), the floor a realtime
/// pipeline's latency is compared with. The simulation is still lockstep.
pub fn run_in_process_paced(
    scenario: &Scenario,
    period: std::time::Duration,
) -> Result<RunRecord, RunError> {
    run_loop(
        scenario,
        |_| ControlFlow::Continue(()),
        Some(period),
        StepLog::in_memory(),
    )
}

fn run_loop(
    scenario: &Scenario,
    mut progress: impl FnMut(f64) -> ControlFlow<Failure>,
    pace: Option<std::time::Duration>,
    mut steps: StepLog,
) -> Result<RunRecord, RunError> {
    let wall = Instant::now();
    let camera = Camera::new(&scenario.camera)?;
    let ts = scenario.timing.period_s;
    let mut source = CameraStage::new(scenario, camera)?;

    // Teach: the target image p'' at C3.
    let mut target_frame = FeatureFrame::new(0, 0.0);
    source.render_target(&mut target_frame)?;
    let target_view = ViewSet::from_frame(&target_frame);

    let mut tensor = tensor_stage(scenario, &camera);
    let mut control = control_stage(scenario, target_view);
    let mut plant = Plant::for_scenario(scenario).map_err(ImageCameraError::from)?;
    let mut length = RunLength::new(scenario);

    let [mut camera_ns, mut tensor_ns, mut control_ns, mut plant_ns] =
        STAGES.map(|_| latency_histogram());
    let mut end_to_end = latency_histogram();
    let mut images = Images {
        target: target_frame.features().to_vec(),
        ..Images::default()
    };
    let mut frame = FeatureFrame::new(0, 0.0);
    let mut failure = None;
    let mut virtual_target = None;

    let mut tick = Instant::now();
    for seq in 0.. {
        if let Some(period) = pace {
            // A fixed grid, as the realtime camera's: no drift from the frames' own time.
            tick += period;
            std::thread::sleep(tick.saturating_duration_since(Instant::now()));
        }
        let capture = Instant::now();
        let pose = plant.pose();
        if let Err(f) = source.render(pose, seq, seq as f64 * ts, &mut frame) {
            failure = Some(f);
            break;
        }
        let rendered = Instant::now();
        if seq == 0 {
            images.initial = frame.features().to_vec();
        }
        let estimate = match tensor.step(&frame) {
            Ok(e) => e,
            Err(e) => match Failure::from_tensor(e) {
                None => None,
                Some(f) => {
                    failure = Some(f);
                    break;
                }
            },
        };
        let estimated = Instant::now();
        let out = match control.step(&frame, &plant.odometry(), estimate.as_ref()) {
            Ok(o) => o,
            Err(e) => {
                failure = Some(Failure::from_control(e)?);
                break;
            }
        };
        let controlled = Instant::now();
        if let Some(refs) = &out.references {
            tensor.set_references(refs.clone());
            if let Some(vt) = VirtualTargetSummary::from_references(refs) {
                images.virtual_target = refs.target.iter().collect();
                virtual_target = Some(vt);
            }
        }
        // The plant checks the command again before the wheels; a refused one ends the run
        // before its step is recorded, as in a multi-process run (no pose follows it).
        if let Err(fault) = plant.step(&out.command, ts) {
            failure = Some(fault.into_failure(seq));
            break;
        }
        let moved = Instant::now();
        steps.push(StepRecord {
            seq,
            pose,
            features_tracked: frame.len(),
            tensor: estimate.as_ref().map(TensorQuality::from),
            command: out.command,
            telemetry: out.telemetry,
            phase: out.phase,
        });
        images.last.clear();
        images.last.extend_from_slice(frame.features());
        record(&mut camera_ns, rendered - capture);
        record(&mut tensor_ns, estimated - rendered);
        record(&mut control_ns, controlled - estimated);
        record(&mut plant_ns, moved - controlled);
        // Frame 0 is the start, not a loop frame (as in the plant service, where an image run's
        // frame 0 carries the tracker's association with the teach image).
        if seq > 0 {
            record(&mut end_to_end, controlled - capture);
        }

        match length.after_step(seq, out.phase, out.telemetry.t_s, plant.pose()) {
            StepVerdict::Continue => {}
            StepVerdict::Last => break,
            StepVerdict::Failed(f) => {
                failure = Some(f);
                break;
            }
        }
        // Asked to stop (a signal): the steps so far are the run's.
        if let ControlFlow::Break(f) = progress(out.telemetry.t_s) {
            failure = Some(f);
            break;
        }
    }
    steps.finish();
    let stages = [camera_ns, tensor_ns, control_ns, plant_ns];
    let latency = Latency {
        end_to_end,
        stages: STAGES.into_iter().map(String::from).zip(stages).collect(),
    };
    Ok(RunRecord {
        steps,
        final_pose: plant.pose(),
        failure,
        images,
        latency,
        virtual_target,
        wall_s: wall.elapsed().as_secs_f64(),
        processes: None,
        rendered: source.into_images(),
    })
}

/// The camera stage of a scenario: ideal features of the point scene, or rendered images and
/// the tracker.
pub enum CameraStage {
    Features(Box<SyntheticCamera>),
    Images(Box<ImageStage>),
}

/// The image path in one process: the camera renders into `image`, the tracking stage reads
/// it (in a multi-process run the image travels from the camera process to the tracker's).
pub struct ImageStage {
    camera: ImageCamera,
    tracking: ImageTracking,
    image: Image,
}

impl CameraStage {
    pub fn new(scenario: &Scenario, camera: Camera) -> Result<Self, RunError> {
        Ok(match scenario.camera.output {
            CameraOutput::Features => {
                Self::Features(Box::new(SyntheticCamera::new(scenario, camera)))
            }
            CameraOutput::Images => Self::Images(Box::new(ImageStage {
                camera: ImageCamera::new(scenario, camera)?,
                tracking: ImageTracking::new(scenario, camera)
                    .map_err(|e| RunError::CameraStart(e.to_string()))?,
                image: Image::new(camera.width(), camera.height()).map_err(RenderError::from)?,
            })),
        })
    }

    /// The target view p'' into `frame`. Images: the teach image, and frame 0 associated with
    /// it (an error when they share too few features).
    pub fn render_target(&mut self, frame: &mut FeatureFrame) -> Result<(), RunError> {
        match self {
            Self::Features(c) => c.render_target(frame),
            Self::Images(s) => {
                let start = |e: TrackerError| RunError::CameraStart(e.to_string());
                s.camera.render_target(&mut s.image.view_mut())?;
                s.tracking.teach(&s.image.view()).map_err(start)?;
                s.camera.render_initial(&mut s.image.view_mut())?;
                s.tracking.start(&s.image.view(), frame).map_err(start)?;
            }
        }
        Ok(())
    }

    /// Frame `seq` from `pose`; an image that cannot be rendered or tracked ends the run.
    pub fn render(
        &mut self,
        pose: PlanarPose,
        seq: u64,
        time_s: f64,
        frame: &mut FeatureFrame,
    ) -> Result<(), Failure> {
        match self {
            Self::Features(c) => {
                c.render(pose, seq, time_s, frame);
                Ok(())
            }
            Self::Images(s) => {
                let failed =
                    |e: &dyn std::fmt::Display| Failure::Camera(format!("frame {seq}: {e}"));
                s.camera
                    .render(pose, seq, time_s, &mut s.image.view_mut())
                    .map_err(|e| failed(&e))?;
                s.tracking
                    .track(&s.image.view(), seq, time_s, frame)
                    .map_err(|e| failed(&e))
            }
        }
    }

    fn into_images(self) -> Option<TrackedImages> {
        match self {
            Self::Features(_) => None,
            Self::Images(s) => Some(s.tracking.images().clone()),
        }
    }
}

fn record(h: &mut Histogram<u64>, d: std::time::Duration) {
    record_ns(h, d.as_nanos() as u64);
}
