//! The in-process lockstep runner: camera -> tensor -> control -> plant by function calls, in
//! simulated time, deterministic for a given scenario and seed.

use std::time::Instant;

use hdrhistogram::Histogram;
use trifocal_geometry::camera::{CalibrationError, Camera};
use trifocal_geometry::estimate::EstimationError;
use trifocal_geometry::robust::RobustConfig;
use trifocal_geometry::tensor::PlanarPose;

use crate::camera::SyntheticCamera;
use crate::control_stage::{
    ControlSettings, ControlStage, ControlStageError, StepPhase, Telemetry,
};
use crate::frame::{Feature, FeatureFrame, TensorStageError, VelocityCommand, ViewSet};
use crate::plant::Plant;
use crate::scenario::{RobustMode, Scenario};
use crate::tensor_stage::TensorStage;

/// Fewest points the start and target views must share: T(0) has 12 unknowns... and needs 3
/// triplets at the very least, but a usable estimate under noise needs far more.
pub const MIN_VISIBLE_POINTS: usize = 12;

/// One row of `steps.csv`: the pose at the frame's capture and what control did with it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRecord {
    pub seq: u64,
    pub pose: PlanarPose,
    pub command: VelocityCommand,
    pub telemetry: Telemetry,
    pub phase: StepPhase,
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
}

/// Why a run could not start.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RunError {
    #[error("camera: {0}")]
    Camera(#[from] CalibrationError),
    #[error(
        "impossible scenario: only {got} of the scene's points are visible in both the target \
         view and from the start, at least {need} are needed"
    )]
    TooFewVisible { got: usize, need: usize },
}

/// Per-stage processing times (ns) of a run, and the end-to-end time from the start of the
/// camera's render to the command.
#[derive(Clone, Debug)]
pub struct Latency {
    pub camera: Histogram<u64>,
    pub tensor: Histogram<u64>,
    pub control: Histogram<u64>,
    pub plant: Histogram<u64>,
    pub end_to_end: Histogram<u64>,
}

impl Latency {
    fn new() -> Self {
        let h = || Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds");
        Self {
            camera: h(),
            tensor: h(),
            control: h(),
            plant: h(),
            end_to_end: h(),
        }
    }

    /// The stages by name, in pipeline order.
    pub fn stages(&self) -> [(&'static str, &Histogram<u64>); 4] {
        [
            ("camera", &self.camera),
            ("tensor", &self.tensor),
            ("control", &self.control),
            ("plant", &self.plant),
        ]
    }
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

/// Everything a finished run produced.
#[derive(Clone, Debug)]
pub struct RunRecord {
    pub steps: Vec<StepRecord>,
    /// Pose after the last command.
    pub final_pose: PlanarPose,
    pub failure: Option<Failure>,
    pub images: Images,
    pub latency: Latency,
    /// Recovered quantities at t = 0, when the run got that far.
    pub virtual_target: Option<trifocal_geometry::virtual_target::VirtualTarget>,
    /// Wall time of the simulation itself, s.
    pub wall_s: f64,
}

/// Runs a validated scenario in one process, lockstep.
pub fn run_in_process(scenario: &Scenario) -> Result<RunRecord, RunError> {
    run_in_process_with_progress(scenario, |_| {})
}

/// [`run_in_process`], calling `progress(t_s)` with the time since t = 0 after every law step.
pub fn run_in_process_with_progress(
    scenario: &Scenario,
    mut progress: impl FnMut(f64),
) -> Result<RunRecord, RunError> {
    let wall = Instant::now();
    let camera = Camera::new(&scenario.camera)?;
    let ts = scenario.timing.period_s;
    let mut synthetic = SyntheticCamera::new(scenario, camera);

    // Teach: the target image p'' at C3.
    let mut target_frame = FeatureFrame::new(0, 0.0);
    synthetic.render(PlanarPose::default(), 0, 0.0, &mut target_frame);
    let target_view = ViewSet::from_frame(&target_frame);

    let robust = match scenario.tracking.robust {
        RobustMode::On => true,
        RobustMode::Off => false,
        RobustMode::Auto => scenario.tracking.wrong_match_rate > 0.0,
    };
    let robust = robust.then(|| {
        let sigma = camera.angular_sigma(scenario.noise_px.max(0.05));
        RobustConfig {
            threshold_rad: scenario.tracking.robust_threshold_sigma * sigma,
            seed: scenario.seed,
            ..RobustConfig::default()
        }
    });
    let mut tensor = TensorStage::new(robust);
    let mut control = ControlStage::new(
        ControlSettings {
            controller: scenario.controller_config(),
            virtual_target: scenario.virtual_target_config(),
            d0_m: scenario.initial_move.d0_m,
            move_speed_mps: scenario.initial_move.speed_mps,
        },
        target_view.clone(),
    );
    let mut plant = Plant::new(scenario.start_pose());

    let mut latency = Latency::new();
    let mut images = Images {
        target: target_frame.features().to_vec(),
        ..Images::default()
    };
    let mut frame = FeatureFrame::new(0, 0.0);
    let mut failure = None;
    let law_steps = (scenario.t_end_s / ts).round() as u64;
    let move_steps =
        (scenario.initial_move.d0_m / scenario.initial_move.speed_mps / ts).ceil() as u64 + 2;
    let mut t0_seq = None;
    let mut steps = Vec::with_capacity((law_steps + move_steps + 1) as usize);

    for seq in 0.. {
        let capture = Instant::now();
        let pose = plant.pose();
        synthetic.render(pose, seq, seq as f64 * ts, &mut frame);
        let rendered = Instant::now();
        if seq == 0 {
            images.initial = frame.features().to_vec();
            let shared = frame
                .features()
                .iter()
                .filter(|f| target_view.get(f.track_id).is_some())
                .count();
            if shared < MIN_VISIBLE_POINTS {
                return Err(RunError::TooFewVisible {
                    got: shared,
                    need: MIN_VISIBLE_POINTS,
                });
            }
        }
        let estimate = match tensor.step(&frame) {
            Ok(e) => e,
            Err(e) => {
                failure = Some(estimation_failure(e));
                break;
            }
        };
        let estimated = Instant::now();
        let out = match control.step(&frame, plant.odometry_m(), estimate.as_ref()) {
            Ok(o) => o,
            // The law refuses to act in the band where xi2 = -tan(phi) is singular.
            Err(ControlStageError::Fault {
                frame_seq,
                measured_phi_deg,
            }) if measured_phi_deg.is_finite() => {
                failure = Some(Failure::HeadingLimit {
                    frame_seq,
                    phi_deg: measured_phi_deg,
                });
                break;
            }
            Err(e) => {
                failure = Some(Failure::Control(e.to_string()));
                break;
            }
        };
        let controlled = Instant::now();
        if let Some(refs) = &out.references {
            tensor.set_references(refs.clone());
        }
        if t0_seq.is_none() && out.telemetry.t_s == 0.0 {
            t0_seq = Some(seq);
            images.virtual_target = tensor
                .references()
                .map(|r| r.target.iter().collect())
                .unwrap_or_default();
        }
        steps.push(StepRecord {
            seq,
            pose,
            command: out.command,
            telemetry: out.telemetry,
            phase: out.phase,
        });
        images.last.clear();
        images.last.extend_from_slice(frame.features());
        if t0_seq.is_some() {
            progress(out.telemetry.t_s);
        }
        plant.step(&out.command, ts);
        let moved = Instant::now();
        record(&mut latency.camera, rendered - capture);
        record(&mut latency.tensor, estimated - rendered);
        record(&mut latency.control, controlled - estimated);
        record(&mut latency.plant, moved - controlled);
        record(&mut latency.end_to_end, controlled - capture);

        let phi = plant.pose().phi;
        if phi.abs() >= std::f64::consts::FRAC_PI_2 {
            failure = Some(Failure::HeadingLimit {
                frame_seq: seq,
                phi_deg: phi.to_degrees(),
            });
            break;
        }
        match t0_seq {
            Some(t0) if seq + 1 - t0 >= law_steps => break,
            None if seq > move_steps => {
                failure = Some(Failure::Control(format!(
                    "the initial move did not end after {seq} steps"
                )));
                break;
            }
            _ => {}
        }
    }
    Ok(RunRecord {
        steps,
        final_pose: plant.pose(),
        failure,
        images,
        latency,
        virtual_target: control.virtual_target().cloned(),
        wall_s: wall.elapsed().as_secs_f64(),
    })
}

fn record(h: &mut Histogram<u64>, d: std::time::Duration) {
    // Saturating: a stall longer than the histogram's range is still counted, at its top.
    h.saturating_record(d.as_nanos().max(1) as u64);
}

fn estimation_failure(e: TensorStageError) -> Failure {
    match e {
        TensorStageError::Estimation {
            frame_seq,
            source: EstimationError::TooFewTriplets { got, need, .. },
        } => Failure::FeaturesLost {
            frame_seq,
            got,
            need,
        },
        other => Failure::Estimation(other.to_string()),
    }
}
