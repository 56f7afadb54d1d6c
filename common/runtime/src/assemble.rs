//! The record of a multi-process run, assembled from the samples of its topics. The launcher
//! feeds it what it reads from the run (a replay of a recording can feed it the same samples);
//! it joins telemetry, commands and ground truth by frame into the steps of `steps.csv`, keeps
//! the images for the plots and what the virtual target recovered, and decides when the run
//! has ended, exactly as the in-process runner would (`RunLength`).

use std::collections::{BTreeMap, VecDeque};

use trifocal_geometry::tensor::PlanarPose;
use trifocal_msgs as msgs;
use trifocal_pipeline::control_stage::{StepPhase, Telemetry};
use trifocal_pipeline::frame::{Feature, FeatureFrame, ReferenceViews, VelocityCommand};
use trifocal_pipeline::runner::{
    Failure, Images, RunError, RunLength, StepRecord, StepVerdict, TensorQuality,
    VirtualTargetSummary,
};
use trifocal_pipeline::scenario::{Scenario, TimingMode};
use trifocal_pipeline::steps::StepLog;

use crate::convert::{
    ReportedEnd, command_from_msg, failure_from_msg, frame_from_msg, pose_at, pose_from_msg,
    references_from_msg, telemetry_from_msg,
};

/// How the run ended, as its topics told it.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// It ran to its end (`None`), or a stage ended it (`Some`): the steps before count.
    Finished(Option<Failure>),
    /// It could not start (e.g. too few points in view).
    CannotStart(RunError),
    /// No command reached the plant in time (lockstep); `detail` names the silent stage.
    Stalled { frame_seq: u64, detail: String },
    /// A sample the contract does not allow (an unknown code).
    Malformed(String),
}

/// Highest frame each stage has published, to name a silent one.
#[derive(Clone, Copy, Debug, Default)]
struct LastSeq {
    frame: Option<u64>,
    estimate: Option<u64>,
    command: Option<u64>,
    pose: Option<u64>,
}

/// The stages of the loop, in its order, each named by the output the launcher watches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Feature frames (the camera, or the tracker of an image camera).
    Camera,
    /// Tensor estimates.
    Tensor,
    /// Velocity commands (and telemetry).
    Control,
    /// Ground-truth poses (and odometry).
    Plant,
}

impl Stage {
    pub const ALL: [Stage; 4] = [Stage::Camera, Stage::Tensor, Stage::Control, Stage::Plant];

    /// The topic of its output.
    pub fn topic(self) -> msgs::Topic {
        use msgs::Message;
        match self {
            Stage::Camera => msgs::FeatureFrame::TOPIC,
            Stage::Tensor => msgs::TensorEstimate::TOPIC,
            Stage::Control => msgs::VelocityCommand::TOPIC,
            Stage::Plant => msgs::GroundTruthPose::TOPIC,
        }
    }

    /// Its usual name, `the tensor service`.
    pub fn label(self) -> &'static str {
        match self {
            Stage::Camera => "the camera",
            Stage::Tensor => "the tensor service",
            Stage::Control => "the control service",
            Stage::Plant => "the plant",
        }
    }
}

/// Samples received from each stage, in [`Stage::ALL`]'s order: compared with an earlier count,
/// the first stage whose count has not moved is the one that went silent (the stages after it
/// starve; in realtime the ones before it go on: the camera ticks on its own clock).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageOutputs([u64; 4]);

impl StageOutputs {
    /// The first stage that sent nothing since `earlier`.
    pub fn first_silent_since(&self, earlier: &StageOutputs) -> Option<Stage> {
        Stage::ALL
            .into_iter()
            .zip(self.0.iter().zip(earlier.0.iter()))
            .find(|(_, (now, then))| now == then)
            .map(|(stage, _)| stage)
    }

    fn count(&mut self, stage: Stage) {
        self.0[stage as usize] += 1;
    }
}

/// Frames kept until their step is recorded (the last one is the final image).
const RECENT_FRAMES: usize = 4;
/// Ground-truth samples kept in realtime, where steps are joined to poses by time.
const POSE_HISTORY: usize = 256;

/// The run as the topics show it.
pub struct RunAssembler {
    lockstep: bool,
    length: RunLength,
    start_pose: PlanarPose,
    telemetry: BTreeMap<u64, (Telemetry, StepPhase, u64)>,
    commands: BTreeMap<u64, VelocityCommand>,
    /// The tensor's quality by frame, until the frame's step is recorded.
    estimates: BTreeMap<u64, TensorQuality>,
    /// Lockstep: ground truth by frame.
    poses_by_seq: BTreeMap<u64, msgs::GroundTruthPose>,
    /// Realtime: the latest ground-truth samples, in order.
    pose_history: VecDeque<msgs::GroundTruthPose>,
    steps: StepLog,
    next_seq: u64,
    dropped: u64,
    /// Failures reported since the last [`RunAssembler::advance`], applied there.
    reported: Vec<(u64, u32, ReportedEnd)>,
    malformed: Option<String>,
    /// A stage ended the run at this frame: steps before it count.
    failure_at: Option<(u64, Failure)>,
    outcome: Option<Outcome>,
    final_pose: Option<PlanarPose>,
    images: Images,
    virtual_target: Option<VirtualTargetSummary>,
    last_seq: LastSeq,
    outputs: StageOutputs,
    recent_frames: VecDeque<(u64, Vec<Feature>)>,
    plain: FeatureFrame,
    refs: ReferenceViews,
}

/// What a finished assembly holds.
pub struct Assembled {
    /// Finished (its file flushed, when it writes one).
    pub steps: StepLog,
    /// The pose after the last step (the start pose when there was none).
    pub final_pose: PlanarPose,
    pub images: Images,
    pub virtual_target: Option<VirtualTargetSummary>,
    /// Frames control skipped (realtime only).
    pub dropped: u64,
}

impl RunAssembler {
    /// Steps kept in memory, every one of them.
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_steps(scenario, StepLog::in_memory())
    }

    /// Steps recorded into `steps` (e.g. [`StepLog::writing`] the run directory's
    /// `steps.csv`: a run of any length in a fixed memory).
    pub fn with_steps(scenario: &Scenario, steps: StepLog) -> Self {
        Self {
            lockstep: scenario.timing.mode == TimingMode::Lockstep,
            length: RunLength::new(scenario),
            start_pose: scenario.start_pose(),
            telemetry: BTreeMap::new(),
            commands: BTreeMap::new(),
            estimates: BTreeMap::new(),
            poses_by_seq: BTreeMap::new(),
            pose_history: VecDeque::with_capacity(POSE_HISTORY),
            steps,
            next_seq: 0,
            dropped: 0,
            reported: Vec::new(),
            malformed: None,
            failure_at: None,
            outcome: None,
            final_pose: None,
            images: Images::default(),
            virtual_target: None,
            last_seq: LastSeq::default(),
            outputs: StageOutputs::default(),
            recent_frames: VecDeque::with_capacity(RECENT_FRAMES),
            plain: FeatureFrame::new(0, 0.0),
            refs: ReferenceViews::empty(),
        }
    }

    /// A stage's `RunFailure`. Read failures before the other topics of the same batch:
    /// whatever the stage sent before it is then in hand too. Applied by [`Self::advance`].
    pub fn failure(&mut self, m: &msgs::RunFailure) {
        self.reported
            .push((m.header.seq, m.header.source, failure_from_msg(m)));
    }

    pub fn telemetry(&mut self, m: &msgs::Telemetry) {
        match telemetry_from_msg(m) {
            Ok((t, p)) => {
                self.telemetry
                    .insert(m.header.seq, (t, p, m.header.capture_ns));
            }
            Err(e) => self.malformed = Some(format!("telemetry {}: {e}", m.header.seq)),
        }
    }

    pub fn command(&mut self, m: &msgs::VelocityCommand) {
        self.last_seq.command = self.last_seq.command.max(Some(m.header.seq));
        self.outputs.count(Stage::Control);
        self.commands.insert(m.header.seq, command_from_msg(m));
    }

    pub fn pose(&mut self, m: &msgs::GroundTruthPose) {
        self.last_seq.pose = self.last_seq.pose.max(Some(m.header.seq));
        self.outputs.count(Stage::Plant);
        if self.lockstep {
            self.poses_by_seq.insert(m.header.seq, *m);
        } else {
            if self.pose_history.len() == POSE_HISTORY {
                self.pose_history.pop_front();
            }
            self.pose_history.push_back(*m);
        }
    }

    pub fn reference_views(&mut self, m: &msgs::ReferenceViews) {
        match references_from_msg(m, &mut self.refs) {
            Ok(()) => {
                if let Some(vt) = VirtualTargetSummary::from_references(&self.refs) {
                    self.images.virtual_target = self.refs.target.iter().collect();
                    self.virtual_target = Some(vt);
                }
            }
            Err(e) => self.malformed = Some(format!("reference views: {e}")),
        }
    }

    pub fn target_view(&mut self, m: &msgs::TargetView) {
        self.images.target = m.features().iter().map(feature).collect();
    }

    pub fn frame(&mut self, m: &msgs::FeatureFrame) {
        self.last_seq.frame = self.last_seq.frame.max(Some(m.header.seq));
        self.outputs.count(Stage::Camera);
        if frame_from_msg(m, &mut self.plain).is_err() {
            return;
        }
        if m.header.seq == 0 {
            self.images.initial = self.plain.features().to_vec();
        }
        // The last image is the frame of the last recorded step: keep the newest few frames
        // until their steps are recorded (see `advance`). The oldest buffer is reused: no
        // allocation per frame once they are all held.
        let mut features = match self.recent_frames.len() {
            RECENT_FRAMES => self
                .recent_frames
                .pop_front()
                .map(|(_, f)| f)
                .unwrap_or_default(),
            _ => Vec::new(),
        };
        features.clear();
        features.extend_from_slice(self.plain.features());
        self.recent_frames.push_back((m.header.seq, features));
    }

    pub fn estimate(&mut self, m: &msgs::TensorEstimate) {
        self.last_seq.estimate = self.last_seq.estimate.max(Some(m.header.seq));
        self.outputs.count(Stage::Tensor);
        if m.status == msgs::tensor_status::OK && m.header.seq >= self.next_seq {
            self.estimates.insert(
                m.header.seq,
                TensorQuality {
                    matched: m.matched as usize,
                    used: m.used as usize,
                    singular_ratio: m.singular_ratio,
                    rms_residual: m.rms_residual,
                },
            );
        }
    }

    /// Steps recorded so far.
    pub fn steps_recorded(&self) -> usize {
        self.steps.count() as usize
    }

    /// Samples received from each stage so far.
    pub fn outputs(&self) -> StageOutputs {
        self.outputs
    }

    /// Lockstep: the first stage with nothing for frame `frame_seq` (the plant: no pose after
    /// its command), when one is.
    pub fn silent_at(&self, frame_seq: u64) -> Option<Stage> {
        let l = &self.last_seq;
        let behind = |last: Option<u64>, seq: u64| last.is_none_or(|s| s < seq);
        if behind(l.frame, frame_seq) {
            Some(Stage::Camera)
        } else if behind(l.estimate, frame_seq) {
            Some(Stage::Tensor)
        } else if behind(l.command, frame_seq) {
            Some(Stage::Control)
        } else if behind(l.pose, frame_seq + 1) {
            Some(Stage::Plant)
        } else {
            None
        }
    }

    /// The frame whose step comes next.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// The highest frame a command was seen for, if any.
    pub fn last_command(&self) -> Option<u64> {
        self.last_seq.command
    }

    /// The highest frame seen, if any.
    pub fn last_frame(&self) -> Option<u64> {
        self.last_seq.frame
    }

    /// Frames with no step so far (realtime: skipped by control, or lost with a stage that
    /// died).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Applies the failures reported, records every step whose samples are all in, in order,
    /// and returns how the run ended once it has (once only).
    pub fn advance(&mut self) -> Option<Outcome> {
        if let Some(m) = self.malformed.take() {
            self.outcome.get_or_insert(Outcome::Malformed(m));
        }
        for (seq, from, end) in std::mem::take(&mut self.reported) {
            self.report(seq, from, end);
        }
        self.record_steps();
        self.outcome.take()
    }

    fn report(&mut self, seq: u64, from: u32, end: ReportedEnd) {
        if self.outcome.is_some() || self.failure_at.is_some() {
            return;
        }
        match end {
            ReportedEnd::Failed(f) => self.failure_at = Some((seq, f)),
            ReportedEnd::CannotStart(e) => self.outcome = Some(Outcome::CannotStart(e)),
            ReportedEnd::Stalled {
                frame_seq,
                timeout_s,
            } => {
                // The plant reports it: a command is what it misses.
                let silent = match self.silent_at(frame_seq) {
                    Some(stage @ (Stage::Camera | Stage::Tensor)) => stage.label(),
                    _ => Stage::Control.label(),
                };
                self.outcome = Some(Outcome::Stalled {
                    frame_seq,
                    detail: format!(
                        "{silent} sent nothing for frame {frame_seq}; no command reached the \
                         plant within {timeout_s} s"
                    ),
                });
            }
            ReportedEnd::Unknown { kind, text } => {
                self.failure_at = Some((
                    seq,
                    Failure::Control(format!("failure kind {kind} from source {from}: {text}")),
                ))
            }
        }
    }

    /// The pose at frame `seq` (captured at `capture_ns`) and after its command, when known.
    fn poses_of(&self, seq: u64, capture_ns: u64) -> Option<(PlanarPose, PlanarPose)> {
        if self.lockstep {
            let at = self.poses_by_seq.get(&seq)?;
            let after = self.poses_by_seq.get(&(seq + 1))?;
            Some((pose_from_msg(at), pose_from_msg(after)))
        } else {
            // The first pose after this step's command (not the newest: the launcher reads
            // the topics in batches in realtime).
            let after = self.pose_history.iter().find(|p| p.header.seq > seq)?;
            let at = self
                .pose_history
                .iter()
                .rev()
                .find(|p| p.header.capture_ns <= capture_ns)
                .map_or(self.start_pose, |p| pose_at(p, capture_ns));
            Some((at, pose_from_msg(after)))
        }
    }

    fn record_steps(&mut self) {
        while self.outcome.is_none() {
            let seq = self.next_seq;
            if let Some((at, failure)) = &self.failure_at
                && seq >= *at
            {
                self.final_pose = if self.lockstep {
                    self.poses_by_seq.get(&seq).map(pose_from_msg)
                } else {
                    self.pose_history.back().map(pose_from_msg)
                };
                self.outcome = Some(Outcome::Finished(Some(failure.clone())));
                return;
            }
            let Some(&(telemetry, phase, capture_ns)) = self.telemetry.get(&seq) else {
                // Realtime: control skips frames it cannot use (lockstep never does), and
                // sends nothing once a stage has ended the run.
                if !self.lockstep {
                    let later = self.telemetry.range(seq..).next().map(|(&s, _)| s);
                    let failed_at = self.failure_at.as_ref().map(|(at, _)| *at);
                    if let Some(next) = later.into_iter().chain(failed_at).min() {
                        self.dropped += next - seq;
                        self.next_seq = next;
                        continue;
                    }
                }
                return;
            };
            let Some(&command) = self.commands.get(&seq) else {
                return;
            };
            let Some((pose, after)) = self.poses_of(seq, capture_ns) else {
                return;
            };
            self.telemetry.remove(&seq);
            self.commands.remove(&seq);
            let mut features_tracked = 0;
            if let Some((_, features)) = self.recent_frames.iter().find(|(s, _)| *s == seq) {
                self.images.last.clone_from(features);
                features_tracked = features.len();
            }
            // Older ones belong to frames control skipped (realtime).
            let tensor = self.estimates.remove(&seq);
            self.estimates.retain(|&s, _| s > seq);
            // The pose at this frame is in its step now; the next step starts from the pose
            // after it (seq + 1): nothing older is read again, and a long run holds no more.
            while self
                .poses_by_seq
                .first_key_value()
                .is_some_and(|(&s, _)| s <= seq)
            {
                self.poses_by_seq.pop_first();
            }
            self.steps.push(StepRecord {
                seq,
                pose,
                features_tracked,
                tensor,
                command,
                telemetry,
                phase,
            });
            self.next_seq = seq + 1;
            match self.length.after_step(seq, phase, telemetry.t_s, after) {
                StepVerdict::Continue => {}
                StepVerdict::Last => {
                    self.final_pose = Some(after);
                    self.outcome = Some(Outcome::Finished(None));
                }
                StepVerdict::Failed(f) => {
                    self.final_pose = Some(after);
                    self.outcome = Some(Outcome::Finished(Some(f)));
                }
            }
        }
    }

    /// The newest ground truth received.
    fn latest_pose(&self) -> Option<PlanarPose> {
        let latest = if self.lockstep {
            self.poses_by_seq.last_key_value().map(|(_, p)| p)
        } else {
            self.pose_history.back()
        };
        latest.map(pose_from_msg)
    }

    /// What the run left.
    pub fn finish(mut self) -> Assembled {
        self.steps.finish();
        Assembled {
            // A run ended from outside (a stall, a signal) ends where the plant last said.
            final_pose: self
                .final_pose
                .or_else(|| self.latest_pose())
                .unwrap_or(self.start_pose),
            steps: self.steps,
            images: self.images,
            virtual_target: self.virtual_target,
            dropped: self.dropped,
        }
    }
}

fn feature(f: &msgs::Feature) -> Feature {
    Feature {
        track_id: f.track_id,
        pixel: glam::DVec2::from_array(f.pixel),
        bearing: glam::DVec3::from_array(f.bearing),
    }
}
