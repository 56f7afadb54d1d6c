//! The control stage: the initial odometric move, the virtual target at t = 0, and the control
//! law afterwards (docs/METHOD.md, "The run, phase by phase").

use trifocal_control::{
    Controller, ControllerConfig, FilterParams, Measurement, Phase, PoseFilter, wrap,
};
use trifocal_geometry::estimate::BearingTriplet;
use trifocal_geometry::virtual_target::{
    TransferSource, VirtualTarget, VirtualTargetConfig, VirtualTargetError,
};

use crate::frame::{
    FeatureFrame, FrameFault, OdometryReading, Recovered, ReferenceKind, ReferenceViews,
    TensorOutput, VelocityCommand, ViewSet,
};
use crate::guard::{CommandBounds, CommandFault};
use crate::still::{StillViews, mean_tensor};
use trifocal_geometry::tensor::TrifocalTensor;

/// Fewest points the start and target views must share: T(0) has 12 unknowns... and needs 3
/// triplets at the very least, but a usable estimate under noise needs far more.
pub const MIN_VISIBLE_POINTS: usize = 12;

/// Transfers less determined than this (the ratio of the two smallest singular values of the
/// 4x3 line system) are left out of the virtual target: the point is nearly degenerate.
const MAX_TRANSFER_AMBIGUITY: f64 = 0.5;

/// The phase of a step, as `steps.csv` names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepPhase {
    /// Standing still at C1: the view at the placement is averaged over still frames.
    Still,
    /// Open-loop straight move from C1 until odometry reports d0.
    InitialMove,
    /// At C2(0): the real reference views are out, T(0) is awaited.
    VirtualTarget,
    /// The approach for starts beside the target: driving to the waypoint, then turning in
    /// place to the law's heading.
    ApproachGo,
    ApproachTurn,
    /// The law's phases.
    Rotate,
    Track,
    Hold,
    /// The frame was invalid ([`FeatureFrame::fault`]): skipped, the previous command held.
    Skipped,
}

impl StepPhase {
    /// Whether the step belongs to the approach (METHOD.md 3.12).
    pub fn is_approach(self) -> bool {
        matches!(self, StepPhase::ApproachGo | StepPhase::ApproachTurn)
    }

    /// Whether the step belongs to the law (t >= 0, after any approach).
    pub fn is_law(self) -> bool {
        matches!(self, StepPhase::Rotate | StepPhase::Track | StepPhase::Hold)
    }

    pub fn label(self) -> &'static str {
        match self {
            StepPhase::Still => "still",
            StepPhase::InitialMove => "initial-move",
            StepPhase::VirtualTarget => "virtual-target",
            StepPhase::ApproachGo => "approach-go",
            StepPhase::ApproachTurn => "approach-turn",
            StepPhase::Rotate => "rotate",
            StepPhase::Track => "track",
            StepPhase::Hold => "hold",
            StepPhase::Skipped => "skipped",
        }
    }
}

/// What control reports with every command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Telemetry {
    /// Time since t = 0; NaN before (the initial move).
    pub t_s: f64,
    pub xi1: f64,
    pub xi2: f64,
    pub xi1d: f64,
    pub xi2d: f64,
    /// The measured psi (unfiltered), rad.
    pub psi: f64,
    /// Triplets the tensor estimate used.
    pub features_used: usize,
}

impl Telemetry {
    const NONE: Telemetry = Telemetry {
        t_s: f64::NAN,
        xi1: f64::NAN,
        xi2: f64::NAN,
        xi1d: f64::NAN,
        xi2d: f64::NAN,
        psi: f64::NAN,
        features_used: 0,
    };
}

/// One control step's output.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlOutput {
    pub command: VelocityCommand,
    pub phase: StepPhase,
    /// New reference views for the tensor stage, when this step announces them.
    pub references: Option<ReferenceViews>,
    pub telemetry: Telemetry,
}

/// Why control stopped the run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ControlStageError {
    #[error("the virtual target could not be built: {0}")]
    VirtualTarget(#[from] VirtualTargetError),
    #[error("only {got} points could be transferred into the virtual target, {need} are needed")]
    TooFewVirtualPoints { got: usize, need: usize },
    #[error(
        "impossible scenario: only {got} of the scene's points are visible in both the target \
         view and from the start, at least {need} are needed"
    )]
    TooFewVisible { got: usize, need: usize },
    #[error("the controller could not be set up: {0}")]
    Controller(#[from] trifocal_control::ControlError),
    #[error(
        "frame {frame_seq}: no tensor estimate from the current reference views \
         (expected refs {expected}, got {got:?})"
    )]
    MissingEstimate {
        frame_seq: u64,
        expected: u64,
        got: Option<u64>,
    },
    #[error(
        "frame {frame_seq}: the controller faulted (measured phi = {measured_phi_deg:.1} deg: \
         non-finite, or in the singular band near 90 deg)"
    )]
    Fault {
        frame_seq: u64,
        /// The heading the tensor measured, NaN when the measurement was not finite.
        measured_phi_deg: f64,
    },
    /// The tensor estimate of the frame has a non-finite element: nothing can be measured.
    #[error("frame {frame_seq}: non-finite tensor estimate ({element} = {value})")]
    NonFiniteEstimate {
        frame_seq: u64,
        element: trifocal_geometry::tensor::Element,
        value: f64,
    },
    /// The command computed is not finite or beyond the limits ([`CommandBounds::check`]): it
    /// is not sent, and the run ends.
    #[error("frame {frame_seq}: {fault}")]
    BadCommand { frame_seq: u64, fault: CommandFault },
    #[error("the control checkpoint cannot be restored: {0}")]
    BadCheckpoint(String),
}

/// Words of the law's state in a [`StageCheckpoint`]: [`Controller::save`], then
/// [`PoseFilter::save`] and the odometry distance and turn the filter last predicted from.
pub const CONTROLLER_STATE_WORDS: usize = Controller::STATE_WORDS + PoseFilter::WORDS + 2;

/// Where the filter's words sit in the law's state.
const FILTER_WORDS: std::ops::Range<usize> =
    Controller::STATE_WORDS..Controller::STATE_WORDS + PoseFilter::WORDS;

/// Which part of the run a [`StageCheckpoint`] was taken in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CheckpointStage {
    InitialMove,
    AwaitT0 { refs_seq: u64 },
    Tracking { refs_seq: u64, t0_s: f64 },
}

/// Everything a [`ControlStage`] needs to go on after a restart, borrowed from it (taken every
/// step: no copy of the initial view).
#[derive(Clone, Copy, Debug)]
pub struct StageCheckpoint<'a> {
    pub stage: CheckpointStage,
    pub next_refs_seq: u64,
    /// The last command (held over a skipped frame), (v, w).
    pub last: (f64, f64),
    /// The view at the placement, until the law runs (it is no longer needed then).
    pub initial: Option<&'a ViewSet>,
    /// The law's state (the controller's and the pose filter's), once it runs.
    pub controller: Option<[f64; CONTROLLER_STATE_WORDS]>,
}

/// Settings of the stage, from the scenario.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlSettings {
    pub controller: ControllerConfig,
    pub virtual_target: VirtualTargetConfig,
    /// Length of the initial move, m.
    pub d0_m: f64,
    /// Its speed, m/s.
    pub move_speed_mps: f64,
    /// Still frames the view at C1 and T(0) at C2(0) are each averaged over (1: one frame).
    pub still_frames: usize,
    /// The pose filter between the tensor and the law (`None`: each frame used raw).
    pub estimator: Option<FilterParams>,
}

enum State {
    InitialMove,
    AwaitT0 { refs_seq: u64 },
    Tracking { refs_seq: u64, t0_s: f64 },
}

/// The virtual target and controller of a run.
pub struct ControlStage {
    settings: ControlSettings,
    target: ViewSet,
    initial: Option<ViewSet>,
    /// Still frames at C1 (until `initial` is their mean), then at C2(0) (the current views).
    still: StillViews,
    /// T(0) of each still frame at C2(0).
    t0_estimates: Vec<TrifocalTensor>,
    state: State,
    next_refs_seq: u64,
    vt: Option<VirtualTarget>,
    controller: Option<Controller>,
    /// The pose filter, once the law runs with one, and the odometry (distance, turn) it last
    /// predicted from.
    filter: Option<(PoseFilter, (f64, f64))>,
    /// The last command sent, held over a skipped frame (none yet: stand still).
    last: (f64, f64),
    /// What a command may be before it leaves the stage.
    bounds: CommandBounds,
    /// Frames whose command is made NaN before the check (`faults.nan_commands`).
    nan_commands: Vec<u64>,
}

impl ControlStage {
    /// `target`: the target view p'' (the camera's `TargetView`).
    pub fn new(settings: ControlSettings, target: ViewSet) -> Self {
        Self {
            settings,
            target,
            initial: None,
            still: StillViews::new(settings.still_frames),
            t0_estimates: Vec::with_capacity(settings.still_frames),
            state: State::InitialMove,
            next_refs_seq: 1,
            vt: None,
            controller: None,
            filter: None,
            last: (0.0, 0.0),
            bounds: CommandBounds::new(&settings.controller.limits, settings.move_speed_mps),
            nan_commands: Vec::new(),
        }
    }

    /// The commands of these frames made NaN before the stage checks them (a test of the
    /// check: `faults.nan_commands`).
    pub fn with_nan_commands(mut self, frames: Vec<u64>) -> Self {
        self.nan_commands = frames;
        self
    }

    /// The reference views whose estimates the next step needs (`None` during the initial
    /// move, which needs none).
    pub fn expected_refs(&self) -> Option<u64> {
        match self.state {
            State::InitialMove => None,
            State::AwaitT0 { refs_seq } | State::Tracking { refs_seq, .. } => Some(refs_seq),
        }
    }

    /// The state to restart from ([`ControlStage::restore`]), after any step. The virtual
    /// target itself is not in it: the law needs only the reference views' numbers and its
    /// own state from then on. Nor are the still frames of a reference view being averaged:
    /// the robot stands still meanwhile, so a restored stage takes them again.
    pub fn checkpoint(&self) -> StageCheckpoint<'_> {
        let stage = match self.state {
            State::InitialMove => CheckpointStage::InitialMove,
            State::AwaitT0 { refs_seq } => CheckpointStage::AwaitT0 { refs_seq },
            State::Tracking { refs_seq, t0_s } => CheckpointStage::Tracking { refs_seq, t0_s },
        };
        StageCheckpoint {
            stage,
            next_refs_seq: self.next_refs_seq,
            last: self.last,
            initial: match self.state {
                State::Tracking { .. } => None,
                _ => self.initial.as_ref(),
            },
            controller: self.controller.as_ref().map(|c| {
                let mut w = [0.0; CONTROLLER_STATE_WORDS];
                w[..Controller::STATE_WORDS].copy_from_slice(&c.save());
                if let Some((filter, (distance, heading))) = &self.filter {
                    w[FILTER_WORDS].copy_from_slice(&filter.save());
                    w[FILTER_WORDS.end..].copy_from_slice(&[*distance, *heading]);
                }
                w
            }),
        }
    }

    /// The stage a [`ControlStage::checkpoint`] was taken of, with the same settings and
    /// target view: its next steps are the checkpointed stage's, bit for bit.
    /// [`ControlStage::virtual_target`] is `None` after a restore.
    pub fn restore(
        settings: ControlSettings,
        target: ViewSet,
        checkpoint: &StageCheckpoint<'_>,
    ) -> Result<Self, ControlStageError> {
        let mut stage = Self::new(settings, target);
        stage.state = match checkpoint.stage {
            CheckpointStage::InitialMove => State::InitialMove,
            CheckpointStage::AwaitT0 { refs_seq } => State::AwaitT0 { refs_seq },
            CheckpointStage::Tracking { refs_seq, t0_s } => State::Tracking { refs_seq, t0_s },
        };
        stage.next_refs_seq = checkpoint.next_refs_seq;
        stage.last = checkpoint.last;
        stage.initial = checkpoint.initial.cloned();
        if let Some(words) = &checkpoint.controller {
            stage.controller = Some(Controller::restore(
                settings.controller,
                &words[..Controller::STATE_WORDS],
            )?);
            stage.filter = match settings.estimator {
                None => None,
                Some(params) => {
                    let bad = |what: &str| ControlStageError::BadCheckpoint(what.to_owned());
                    let filter = PoseFilter::restore(params, &words[FILTER_WORDS])
                        .ok_or_else(|| bad("not a saved pose filter"))?;
                    let last = (words[FILTER_WORDS.end], words[FILTER_WORDS.end + 1]);
                    if !(last.0.is_finite() && last.1.is_finite()) {
                        return Err(bad("the filter's last odometry reading is not finite"));
                    }
                    Some((filter, last))
                }
            };
        }
        let consistent = match stage.state {
            State::InitialMove => stage.controller.is_none(),
            State::AwaitT0 { .. } => stage.initial.is_some() && stage.controller.is_none(),
            State::Tracking { .. } => stage.controller.is_some(),
        };
        if !consistent {
            return Err(ControlStageError::BadCheckpoint(format!(
                "{:?} with {} initial view and {} controller state",
                checkpoint.stage,
                if stage.initial.is_some() { "an" } else { "no" },
                if stage.controller.is_some() {
                    "a"
                } else {
                    "no"
                },
            )));
        }
        Ok(stage)
    }

    /// The target view p'' the stage was built with.
    pub fn target(&self) -> &ViewSet {
        &self.target
    }

    /// The virtual target, once built (t >= 0).
    pub fn virtual_target(&self) -> Option<&VirtualTarget> {
        self.vt.as_ref()
    }

    /// One step: `frame` is the current image, `odometry` what the wheels read (the distance
    /// driven since the placement, the last step's rates), `estimate` the tensor stage's
    /// output for this frame, if any. An invalid
    /// frame ([`FeatureFrame::fault`]) is skipped: the previous command is held.
    pub fn step(
        &mut self,
        frame: &FeatureFrame,
        odometry: &OdometryReading,
        estimate: Option<&TensorOutput>,
    ) -> Result<ControlOutput, ControlStageError> {
        if let Some(fault) = frame.fault() {
            // Seeing nothing at the placement is no broken frame: the scenario is impossible.
            // (Once still frames of the placement were seen, an empty one is a broken frame.)
            if self.initial.is_none() && self.still.is_empty() && fault == FrameFault::Empty {
                return Err(ControlStageError::TooFewVisible {
                    got: 0,
                    need: MIN_VISIBLE_POINTS,
                });
            }
            let (v, w) = self.last;
            return Ok(ControlOutput {
                command: VelocityCommand {
                    frame_seq: frame.seq,
                    v,
                    w,
                },
                phase: StepPhase::Skipped,
                references: None,
                telemetry: Telemetry::NONE,
            });
        }
        if let Some(e) = estimate {
            let flat = e.tensor.to_flat();
            if let Some((n, &value)) = flat.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(ControlStageError::NonFiniteEstimate {
                    frame_seq: frame.seq,
                    element: trifocal_geometry::tensor::Element {
                        i: (n / 9) as u8,
                        j: (n / 3 % 3) as u8,
                        k: (n % 3) as u8,
                    },
                    value,
                });
            }
        }
        let mut out = self.step_valid(frame, odometry, estimate)?;
        if self.nan_commands.contains(&frame.seq) {
            out.command.v = f64::NAN;
            out.command.w = f64::NAN;
        }
        // The one check before a command leaves control, in process and in the service.
        self.bounds
            .check(&out.command)
            .map_err(|fault| ControlStageError::BadCommand {
                frame_seq: frame.seq,
                fault,
            })?;
        self.last = (out.command.v, out.command.w);
        Ok(out)
    }

    fn step_valid(
        &mut self,
        frame: &FeatureFrame,
        odometry: &OdometryReading,
        estimate: Option<&TensorOutput>,
    ) -> Result<ControlOutput, ControlStageError> {
        let odometry_m = odometry.distance_m;
        let ts = self.settings.controller.ts;
        let stop = VelocityCommand {
            frame_seq: frame.seq,
            v: 0.0,
            w: 0.0,
        };
        match self.state {
            State::InitialMove => {
                if self.initial.is_none() {
                    let view = ViewSet::from_frame(frame);
                    if self.still.is_empty() {
                        self.check_visible(&view)?;
                    }
                    let Some(mean) = self.still.push(view) else {
                        return Ok(ControlOutput {
                            command: stop,
                            phase: StepPhase::Still,
                            references: None,
                            telemetry: Telemetry::NONE,
                        });
                    };
                    self.check_visible(&mean)?;
                    self.still.clear();
                    self.initial = Some(mean);
                }
                let initial = self.initial.as_ref().expect("stored just above");
                let remaining = self.settings.d0_m - odometry_m;
                // The move ends within a millimetre of d0 as odometry reads it (what wheel
                // encoders resolve): the last step is shortened to the remainder, and a noisy
                // odometry leaves a remainder of its noise, which further steps would only chase.
                // The scale uses the distance odometry read, not d0.
                if remaining > 1e-3 {
                    let v = self.settings.move_speed_mps.min(remaining / ts);
                    return Ok(ControlOutput {
                        command: VelocityCommand { v, ..stop },
                        phase: StepPhase::InitialMove,
                        references: None,
                        telemetry: Telemetry::NONE,
                    });
                }
                let refs = ReferenceViews {
                    seq: self.next_refs_seq,
                    kind: ReferenceKind::Real,
                    target: self.target.clone(),
                    initial: initial.clone(),
                    normaliser: None,
                    tz_norm: self.settings.virtual_target.tz_norm,
                    recovered: None,
                };
                self.next_refs_seq += 1;
                self.state = State::AwaitT0 { refs_seq: refs.seq };
                Ok(ControlOutput {
                    command: stop,
                    phase: StepPhase::VirtualTarget,
                    references: Some(refs),
                    telemetry: Telemetry::NONE,
                })
            }
            State::AwaitT0 { refs_seq } => {
                let est = current(estimate, frame.seq, refs_seq)?;
                self.t0_estimates.push(est.tensor);
                let Some(current_view) = self.still.push(ViewSet::from_frame(frame)) else {
                    return Ok(ControlOutput {
                        command: stop,
                        phase: StepPhase::VirtualTarget,
                        references: None,
                        telemetry: Telemetry::NONE,
                    });
                };
                let t0 = mean_tensor(&self.t0_estimates).unwrap_or(est.tensor);
                self.start_law(frame, odometry, &t0, &current_view, est.used)
            }
            State::Tracking { refs_seq, t0_s } => {
                let est = current(estimate, frame.seq, refs_seq)?;
                let raw =
                    Measurement::from_tensor(&est.tensor, self.settings.virtual_target.tz_norm);
                let m = self.filtered(raw, odometry);
                // Stamps are nanoseconds: rounding keeps the lockstep times exact multiples of
                // Ts (no 0.29999999999999893 in steps.csv).
                let t = ((frame.time_s - t0_s) * 1e9).round() / 1e9;
                self.command(frame, t, m, est.used)
            }
        }
    }

    /// The first view at C1 must share enough points with the target view.
    fn check_visible(&self, view: &ViewSet) -> Result<(), ControlStageError> {
        let got = view
            .iter()
            .filter(|(id, _)| self.target.get(*id).is_some())
            .count();
        if got < MIN_VISIBLE_POINTS {
            return Err(ControlStageError::TooFewVisible {
                got,
                need: MIN_VISIBLE_POINTS,
            });
        }
        Ok(())
    }

    /// t = 0: the virtual target from T(0) (the mean of the still frames' estimates at C2(0),
    /// whose mean view is `current`), the virtual reference views, the first command.
    fn start_law(
        &mut self,
        frame: &FeatureFrame,
        odometry: &OdometryReading,
        t0: &TrifocalTensor,
        current: &ViewSet,
        features_used: usize,
    ) -> Result<ControlOutput, ControlStageError> {
        let cfg = self.settings.virtual_target;
        let vt = VirtualTarget::from_tensor(t0, odometry.distance_m, &cfg)?;
        let initial = self
            .initial
            .clone()
            .expect("the initial view is stored at the first frame");
        let virtual_view = ViewSet::from_pairs(initial.iter().filter_map(|(id, p)| {
            let other = match cfg.source {
                TransferSource::InitialTarget => self.target.get(id)?,
                TransferSource::InitialCurrent => current.get(id)?,
            };
            let triplet = BearingTriplet::new(other, p, other);
            let t = vt.transfer(&triplet).ok()?;
            (t.ambiguity < MAX_TRANSFER_AMBIGUITY && t.bearing.is_finite())
                .then_some((id, t.bearing))
        }));
        let need = ReferenceKind::Virtual.unknowns().minimal_triplets();
        if virtual_view.len() < need {
            return Err(ControlStageError::TooFewVirtualPoints {
                got: virtual_view.len(),
                need,
            });
        }
        let refs = ReferenceViews {
            seq: self.next_refs_seq,
            kind: ReferenceKind::Virtual,
            target: virtual_view,
            initial,
            normaliser: Some(vt.normaliser),
            tz_norm: cfg.tz_norm,
            recovered: Some(Recovered {
                alpha: vt.alpha,
                phi1: vt.phi1,
                phi2_0: vt.phi2_0,
            }),
        };
        self.next_refs_seq += 1;
        self.controller = Some(Controller::new(self.settings.controller, vt.alpha)?);
        self.state = State::Tracking {
            refs_seq: refs.seq,
            t0_s: frame.time_s,
        };
        // Tbar(0) is rebuilt exactly from the recovered parameters: the first command needs no
        // second estimate.
        let m = Measurement::from_tensor(&vt.tbar0, cfg.tz_norm);
        self.filter = self.settings.estimator.map(|params| {
            let mut filter = PoseFilter::new(params);
            filter.correct(m.pose(vt.alpha));
            (filter, (odometry.distance_m, odometry.heading_rad))
        });
        self.vt = Some(vt);
        let mut out = self.command(frame, 0.0, m, features_used)?;
        out.references = Some(refs);
        Ok(out)
    }

    /// The measurement the law reads: the frame's, or with the estimator that of the pose
    /// filtered with odometry (predicted over the distance and turn read since the last step,
    /// corrected with the frame's pose; an outlier frame leaves the prediction).
    fn filtered(&mut self, raw: Measurement, odometry: &OdometryReading) -> Measurement {
        let (Some((filter, last)), Some(controller)) =
            (self.filter.as_mut(), self.controller.as_ref())
        else {
            return raw;
        };
        let alpha = controller.alpha();
        // The step's distance and turn from two readings: exact whatever time passed between
        // them (realtime frames are not Ts apart). The turn is wrapped: a driver may publish
        // its heading in [-pi, pi). A reading that is not finite is left out: the next one
        // spans both steps.
        let now = (odometry.distance_m, odometry.heading_rad);
        if now.0.is_finite() && now.1.is_finite() {
            filter.predict(now.0 - last.0, wrap(now.1 - last.1));
            *last = now;
        }
        filter.correct(raw.pose(alpha));
        Measurement::from_pose(filter.pose(), alpha, self.settings.virtual_target.tz_norm)
    }

    fn command(
        &mut self,
        frame: &FeatureFrame,
        t_s: f64,
        m: Measurement,
        features_used: usize,
    ) -> Result<ControlOutput, ControlStageError> {
        let controller = self
            .controller
            .as_mut()
            .expect("the controller exists while tracking");
        let c = controller.step(t_s, m);
        let phase = match c.phase {
            Phase::ApproachGo => StepPhase::ApproachGo,
            Phase::ApproachTurn => StepPhase::ApproachTurn,
            Phase::Rotate => StepPhase::Rotate,
            Phase::Track => StepPhase::Track,
            Phase::Hold => StepPhase::Hold,
            Phase::Fault => {
                return Err(ControlStageError::Fault {
                    frame_seq: frame.seq,
                    measured_phi_deg: m.phi.to_degrees(),
                });
            }
        };
        Ok(ControlOutput {
            command: VelocityCommand {
                frame_seq: frame.seq,
                v: c.v,
                w: c.w,
            },
            phase,
            references: None,
            telemetry: Telemetry {
                t_s,
                xi1: m.xi1,
                xi2: m.xi2,
                xi1d: c.xi1d,
                xi2d: c.xi2d,
                psi: m.psi,
                features_used,
            },
        })
    }
}

/// The estimate for this frame from the expected reference views, or why there is none.
fn current(
    estimate: Option<&TensorOutput>,
    frame_seq: u64,
    refs_seq: u64,
) -> Result<&TensorOutput, ControlStageError> {
    match estimate {
        Some(e) if e.refs_seq == refs_seq && e.frame_seq == frame_seq => Ok(e),
        other => Err(ControlStageError::MissingEstimate {
            frame_seq,
            expected: refs_seq,
            got: other.map(|e| e.refs_seq),
        }),
    }
}
