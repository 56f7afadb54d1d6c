//! The control service's logic (`trifocal-control`, docs/CONTRACT.md, "One lockstep step"):
//! the join of a frame's `FeatureFrame`, its `TensorEstimate` and the plant's `Odometry`, the
//! control stage's step on them, and its outputs in the order the loop needs: the
//! `ReferenceViews` the stage announces, the `ControlCheckpoint`, the `VelocityCommand`, the
//! `Telemetry`; or the `RunFailure` that ends the run. A task restarted during the run
//! ([`ControlTask::restarted`]) restores a checkpoint first.
//!
//! Inputs are handed over as they arrive, each kind in its own order; only the latest of each
//! is kept. A step is taken for the latest frame once its estimate is in, and in lockstep its
//! odometry too (realtime steps with the latest reading: the plant moves on its own clock).

use trifocal_msgs::{self as msgs, Header, source, tensor_status};
use trifocal_pipeline::control_stage::ControlStage;
use trifocal_pipeline::frame::{FeatureFrame, ViewSet};
use trifocal_pipeline::runner::{Failure, RunError, control_settings, control_stage};
use trifocal_pipeline::scenario::{Scenario, TimingMode};

use super::{Outbox, TaskError};
use crate::convert::{
    RestoredCheckpoint, checkpoint_from_msg, checkpoint_to_msg, command_to_msg, estimate_from_msg,
    failure_to_msg, frame_from_msg, odometry_from_msg, references_to_msg, target_view_from_msg,
    telemetry_to_msg, too_few_visible_to_msg,
};

/// The target the control service logged under before its logic moved here: `TRIFOCAL_LOG`
/// filters and the `target` of `logs/control.jsonl` stay as they were.
const LOG_TARGET: &str = "trifocal_control";

/// Where a control step's outputs go.
pub struct ControlOutboxes<'a> {
    pub references: &'a mut dyn Outbox<msgs::ReferenceViews>,
    pub commands: &'a mut dyn Outbox<msgs::VelocityCommand>,
    pub telemetry: &'a mut dyn Outbox<msgs::Telemetry>,
    pub failures: &'a mut dyn Outbox<msgs::RunFailure>,
    pub checkpoints: &'a mut dyn Outbox<msgs::ControlCheckpoint>,
}

/// A restarted task's way back to where the dead process was.
enum Restore {
    /// No checkpoint yet: no step may be taken (it would start the run over).
    Awaiting,
    /// The checkpoint is in; the stage is rebuilt from it once the target view is.
    Pending(Box<RestoredCheckpoint>),
}

/// The virtual target and the control law between messages.
pub struct ControlTask {
    scenario: Scenario,
    lockstep: bool,
    /// Built from the target view.
    stage: Option<ControlStage>,
    /// The latest frame, converted (a buffer reused: no allocation per frame), and its header
    /// while its step is still to be taken.
    frame: FeatureFrame,
    frame_header: Option<Header>,
    estimate: Option<msgs::TensorEstimate>,
    odo: Option<msgs::Odometry>,
    /// A stage ended the run: nothing more to command.
    ended: bool,
    steps: u64,
    /// The last frame handled.
    done: Option<u64>,
    /// A restarted task until it has restored its checkpoint.
    restore: Option<Restore>,
    /// Lockstep, restored: the checkpointed step's command and telemetry, to send again (the
    /// dead process may have died before it sent them; the plant ignores a command it has
    /// applied already, the launcher one it has recorded).
    resend: Option<Box<RestoredCheckpoint>>,
}

impl ControlTask {
    /// No stage until the target view arrives; lockstep or realtime from `scenario.timing.mode`.
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            scenario: scenario.clone(),
            lockstep: scenario.timing.mode == TimingMode::Lockstep,
            stage: None,
            frame: FeatureFrame::new(0, 0.0),
            frame_header: None,
            estimate: None,
            odo: None,
            ended: false,
            steps: 0,
            done: None,
            restore: None,
            resend: None,
        }
    }

    /// A task for a control process started again during the run: it takes no step until it
    /// has the checkpoint of the dead one ([`ControlTask::checkpoint`]) and the target view,
    /// then goes on from the checkpoint's step (frames up to it are ignored).
    pub fn restarted(scenario: &Scenario) -> Self {
        Self {
            restore: Some(Restore::Awaiting),
            ..Self::new(scenario)
        }
    }

    /// A `ControlCheckpoint`: restored by a [`ControlTask::restarted`] task that awaits one
    /// (the first that comes: the launcher's copy of the dead process's last), ignored
    /// otherwise (a task reads its own back). A malformed one is an error.
    pub fn checkpoint(&mut self, m: &msgs::ControlCheckpoint) -> Result<(), TaskError> {
        if !matches!(self.restore, Some(Restore::Awaiting)) {
            return Ok(());
        }
        let restored = checkpoint_from_msg(m)
            .map_err(|e| TaskError::BadInput(format!("control checkpoint: {e}")))?;
        self.restore = Some(Restore::Pending(Box::new(restored)));
        self.restore_stage()
    }

    /// Awaiting a checkpoint, or holding one until the target view comes.
    pub fn restoring(&self) -> bool {
        self.restore.is_some()
    }

    /// Rebuilds the stage from a pending checkpoint once the target view has built it.
    fn restore_stage(&mut self) -> Result<(), TaskError> {
        let (Some(Restore::Pending(cp)), Some(stage)) = (&self.restore, &self.stage) else {
            return Ok(());
        };
        let restored = ControlStage::restore(
            control_settings(&self.scenario),
            stage.target().clone(),
            &cp.as_stage(),
        )
        .map_err(|e| TaskError::BadInput(e.to_string()))?
        .with_nan_commands(self.scenario.faults.nan_commands.clone());
        tracing::info!(
            target: LOG_TARGET,
            seq = cp.seq,
            steps = cp.steps,
            stage = ?cp.stage,
            "restored from the checkpoint of the step of frame {}",
            cp.seq
        );
        self.stage = Some(restored);
        self.done = Some(cp.seq);
        self.steps = cp.steps;
        if let Some(Restore::Pending(cp)) = self.restore.take()
            && self.lockstep
        {
            self.resend = Some(cp);
        }
        Ok(())
    }

    /// Lockstep, just restored: sends the checkpointed step's command and telemetry again
    /// (`true`), so that a plant still waiting for that command gets it. A service calls it on
    /// every wake-up, before [`ControlTask::step`].
    pub fn resend(&mut self, out: &mut ControlOutboxes<'_>) -> Result<bool, TaskError> {
        let Some(cp) = self.resend.take() else {
            return Ok(false);
        };
        let header = Header::new(cp.seq, cp.capture_ns, source::CONTROL);
        out.commands.send_with(&mut |m| cp.command(header, m))?;
        out.telemetry.send_with(&mut |m| cp.telemetry(header, m))?;
        tracing::info!(
            target: LOG_TARGET,
            seq = cp.seq,
            "the checkpointed step's command and telemetry sent again"
        );
        Ok(true)
    }

    /// The target view p'', which builds the control stage: one teach per run (contract v1),
    /// later views are ignored. A malformed one is an error and builds nothing.
    pub fn target_view(&mut self, m: &msgs::TargetView) -> Result<(), TaskError> {
        if self.stage.is_some() {
            return Ok(());
        }
        let mut view = ViewSet::default();
        let counts = target_view_from_msg(m, &mut view)
            .map_err(|e| TaskError::BadInput(format!("target view: {e}")))?;
        tracing::info!(
            target: LOG_TARGET,
            points = view.len(),
            skipped = counts.skipped(),
            "target view"
        );
        self.stage = Some(control_stage(&self.scenario, view));
        self.restore_stage()
    }

    /// A frame: the latest one replaces any earlier frame whose step was not taken. A frame
    /// not newer than the last one handled is ignored (a lockstep resume exposes the frame in
    /// flight again, which this task may have stepped already).
    pub fn frame(&mut self, m: &msgs::FeatureFrame) {
        if self.done.is_some_and(|d| m.header.seq <= d) {
            return;
        }
        if let Err(e) = frame_from_msg(m, &mut self.frame) {
            // A broken publisher (len beyond the capacity): an empty frame, skipped as an
            // invalid one, as the tensor service answers it.
            tracing::debug!(target: LOG_TARGET, seq = m.header.seq, "frame skipped: {e}");
        }
        self.frame_header = Some(m.header);
    }

    /// A tensor estimate: the latest one is kept.
    pub fn estimate(&mut self, m: &msgs::TensorEstimate) {
        self.estimate = Some(*m);
    }

    /// An odometry reading: the latest one is kept.
    pub fn odometry(&mut self, m: &msgs::Odometry) {
        self.odo = Some(*m);
    }

    /// An estimate newer than every frame in hand: its frame is on its way (the service
    /// rechecks). The tensor service can answer frame n before the camera's send has put it in
    /// control's queue. `false` once the run has ended: no step is awaited any more.
    pub fn waiting_for_frame(&self) -> bool {
        !self.ended
            && self.restore.is_none()
            && self.estimate.as_ref().is_some_and(|e| {
                self.done.is_none_or(|d| e.header.seq > d)
                    && self.frame_header.is_none_or(|h| h.seq < e.header.seq)
            })
    }

    /// The frame whose inputs are all in (target view, frame, its estimate and, in lockstep,
    /// its odometry), if any: [`ControlTask::step`] would take it. A service calls it to begin
    /// the frame's latency timing (and steady-state count) just before the step, and ends the
    /// timing when `step` returns `Some`; a frame consumed without output (a realtime skip, an
    /// estimate that already ended the run) is counted but not timed.
    pub fn ready(&self) -> Option<u64> {
        let (Some(_), Some(header), Some(est), Some(reading)) = (
            self.stage.as_ref(),
            self.frame_header,
            self.estimate.as_ref(),
            self.odo.as_ref(),
        ) else {
            return None;
        };
        let seq = header.seq;
        let ready = !self.ended
            && self.restore.is_none()
            && est.header.seq == seq
            && (!self.lockstep || reading.header.seq == seq);
        ready.then_some(seq)
    }

    /// The step of the frame whose inputs are all in, if any: returns the frame's seq when a
    /// step (or the failure that ended the run) was sent, `None` when nothing was ready or the
    /// ready frame was consumed without output (see [`ControlTask::ready`]). Outputs in the
    /// service's order: reference views (when the stage announces a set), then the
    /// checkpoint, the command, the telemetry; or a failure.
    ///
    /// Reference views go before the command so that they reach the tensor service before the
    /// frame the command leads to; the checkpoint before the command, so that whatever the
    /// plant acts on is checkpointed; the command before the telemetry, which only the
    /// launcher reads: it is off the loop's critical path.
    pub fn step(&mut self, out: &mut ControlOutboxes<'_>) -> Result<Option<u64>, TaskError> {
        let Some(seq) = self.ready() else {
            return Ok(None);
        };
        let (Some(control), Some(header), Some(est), Some(reading)) = (
            self.stage.as_mut(),
            self.frame_header.take(),
            self.estimate.as_ref(),
            self.odo.as_ref(),
        ) else {
            unreachable!("ready() found every input");
        };
        self.done = Some(seq);
        let out_header = Header::new(seq, header.capture_ns, source::CONTROL);
        let tensor = match estimate_from_msg(est, self.frame.time_s) {
            Ok(t) => t,
            Err(code) if code.0 == tensor_status::INVALID_FRAME => None,
            Err(code) => {
                // The tensor service has reported what ends the run; nothing to command.
                tracing::debug!(target: LOG_TARGET, seq, "no estimate: {code}");
                return Ok(None);
            }
        };
        if !self.lockstep
            && control.expected_refs().is_some()
            && tensor.is_none_or(|t| Some(t.refs_seq) != control.expected_refs())
        {
            // Realtime: this frame was estimated before the new reference views reached the
            // tensor service. Skip it; the plant keeps the last command.
            tracing::debug!(
                target: LOG_TARGET,
                seq,
                "estimate from other reference views, frame skipped"
            );
            return Ok(None);
        }
        let odometry = odometry_from_msg(reading);
        match control.step(&self.frame, &odometry, tensor.as_ref()) {
            Ok(step) => {
                if let Some(refs) = &step.references {
                    let mut converted = Ok(());
                    out.references
                        .send_with(&mut |m| converted = references_to_msg(refs, out_header, m))?;
                    converted?;
                    tracing::info!(
                        target: LOG_TARGET,
                        refs_seq = refs.seq,
                        kind = ?refs.kind,
                        points = refs.target.len(),
                        "reference views published"
                    );
                }
                self.steps += 1;
                // Before the command: whatever the plant has acted on is checkpointed (a
                // restarted control sends the command and telemetry of its checkpoint again).
                let (checkpoint, steps) = (control.checkpoint(), self.steps);
                let telemetry = (&step.telemetry, step.phase);
                out.checkpoints.send_with(&mut |m| {
                    checkpoint_to_msg(&checkpoint, steps, telemetry, out_header, m)
                })?;
                out.commands
                    .send_with(&mut |m| command_to_msg(&step.command, out_header, m))?;
                out.telemetry.send_with(&mut |m| {
                    telemetry_to_msg(&step.telemetry, step.phase, out_header, m)
                })?;
            }
            Err(e) => {
                self.ended = true;
                match Failure::from_control(e) {
                    Ok(failure) => {
                        tracing::warn!(target: LOG_TARGET, "the run ends: {failure}");
                        out.failures
                            .send_with(&mut |m| failure_to_msg(&failure, out_header, m))?;
                    }
                    Err(RunError::TooFewVisible { got, need }) => {
                        tracing::error!(
                            target: LOG_TARGET,
                            "{}",
                            RunError::TooFewVisible { got, need }
                        );
                        out.failures
                            .send_with(&mut |m| too_few_visible_to_msg(got, need, out_header, m))?;
                    }
                    Err(cannot_start) => return Err(cannot_start.into()),
                }
            }
        }
        Ok(Some(seq))
    }

    /// Steps taken (commands sent).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// A stage ended the run (a failure was sent, or control could not start): no more steps.
    /// For a replay, which stops feeding a run that has ended.
    pub fn ended(&self) -> bool {
        self.ended
    }
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;

    use trifocal_geometry::tensor::TrifocalTensor;
    use trifocal_msgs::{Message, failure_kind, reference_kind};
    use trifocal_pipeline::control_stage::StepPhase;
    use trifocal_pipeline::frame::{OdometryReading, TensorOutput};

    use super::*;
    use crate::convert::{MAX_FEATURES, estimate_to_msg, phase_code};
    use crate::task::testing::{
        bits, capture_ns, frame, odometry, scenario, synthetic_camera, target_view,
    };

    type Log = RefCell<Vec<(&'static str, u64)>>;

    /// A replay's outbox that also writes every send (outbox, seq) into one log shared by the
    /// four: the order across outboxes is part of what a step promises.
    struct Logged<'a, M> {
        name: &'static str,
        log: &'a Log,
        sent: Vec<M>,
    }

    impl<M: Message> Outbox<M> for Logged<'_, M> {
        fn send_with(&mut self, fill: &mut dyn FnMut(&mut M)) -> Result<(), TaskError> {
            self.sent.send_with(fill)?;
            let seq = self.sent.last().unwrap().header().seq;
            self.log.borrow_mut().push((self.name, seq));
            Ok(())
        }
    }

    struct Outs<'a> {
        log: &'a Log,
        references: Logged<'a, msgs::ReferenceViews>,
        commands: Logged<'a, msgs::VelocityCommand>,
        telemetry: Logged<'a, msgs::Telemetry>,
        failures: Logged<'a, msgs::RunFailure>,
        checkpoints: Logged<'a, msgs::ControlCheckpoint>,
    }

    impl<'a> Outs<'a> {
        fn new(log: &'a Log) -> Self {
            fn logged<'a, M>(name: &'static str, log: &'a Log) -> Logged<'a, M> {
                Logged {
                    name,
                    log,
                    sent: Vec::new(),
                }
            }
            Self {
                log,
                references: logged("references", log),
                commands: logged("commands", log),
                telemetry: logged("telemetry", log),
                failures: logged("failures", log),
                checkpoints: logged("checkpoints", log),
            }
        }

        fn step(&mut self, task: &mut ControlTask) -> Option<u64> {
            task.step(&mut ControlOutboxes {
                references: &mut self.references,
                commands: &mut self.commands,
                telemetry: &mut self.telemetry,
                failures: &mut self.failures,
                checkpoints: &mut self.checkpoints,
            })
            .unwrap()
        }

        /// What was sent since the last call, in order.
        fn take_log(&self) -> Vec<(&'static str, u64)> {
            std::mem::take(&mut *self.log.borrow_mut())
        }
    }

    /// The estimate of frame `seq` made before any reference views (the initial move).
    fn no_references(seq: u64) -> msgs::TensorEstimate {
        let mut m = msgs::TensorEstimate::zeroed();
        estimate_to_msg(
            &Ok(None),
            None,
            Header::new(seq, capture_ns(seq), source::TENSOR),
            &mut m,
        );
        m
    }

    /// A tensor estimate of frame `seq` from the reference views `refs_seq`.
    fn estimate_from(seq: u64, refs_seq: u64, tensor: TrifocalTensor) -> msgs::TensorEstimate {
        let output = TensorOutput {
            frame_seq: seq,
            frame_time_s: 0.0,
            refs_seq,
            kind: trifocal_pipeline::frame::ReferenceKind::Real,
            tensor,
            matched: 40,
            used: 40,
            rejected: 0,
            singular_ratio: 0.1,
            rms_residual: 1e-6,
        };
        let mut m = msgs::TensorEstimate::zeroed();
        let header = Header::new(seq, capture_ns(seq), source::TENSOR);
        estimate_to_msg(&Ok(Some(output)), None, header, &mut m);
        m
    }

    /// A task taught the scenario's target view, and the in-process stage built from the same.
    struct Setup {
        scenario: Scenario,
        camera: trifocal_pipeline::camera::SyntheticCamera,
        task: ControlTask,
        in_process: ControlStage,
    }

    fn setup(sets: &[&str]) -> Setup {
        let scenario = scenario(sets);
        let mut camera = synthetic_camera(&scenario);
        let (teach, m) = target_view(&mut camera);
        let mut task = ControlTask::new(&scenario);
        task.target_view(&m).unwrap();
        let in_process = control_stage(&scenario, ViewSet::from_frame(&teach));
        Setup {
            scenario,
            camera,
            task,
            in_process,
        }
    }

    #[test]
    fn a_lockstep_step_joins_frame_estimate_and_odometry_n_and_sends_refs_command_telemetry() {
        let Setup {
            scenario,
            mut camera,
            mut task,
            mut in_process,
        } = setup(&[]);
        let log = Log::default();
        let mut outs = Outs::new(&log);
        let start = scenario.start_pose();
        let d0 = scenario.initial_move.d0_m;

        // Frame 0 and its estimate, but the plant's reading 0 is not in yet: no step.
        let (plain0, frame0) = frame(&mut camera, &scenario, start, 0);
        task.frame(&frame0);
        task.estimate(&no_references(0));
        assert_eq!((task.ready(), outs.step(&mut task)), (None, None));
        task.odometry(&odometry(0, 0.0));
        assert_eq!(task.ready(), Some(0));
        assert_eq!(outs.step(&mut task), Some(0));
        // The initial move: a command and its telemetry, no reference views.
        assert_eq!(
            outs.take_log(),
            [("checkpoints", 0), ("commands", 0), ("telemetry", 0)]
        );
        let expected = in_process
            .step(&plain0, &OdometryReading::at(0.0), None)
            .unwrap();
        let sent = outs.commands.sent[0];
        assert_eq!(
            bits([sent.v_mps, sent.w_radps]),
            bits([expected.command.v, expected.command.w])
        );
        assert_eq!(
            (sent.header.capture_ns, sent.header.source),
            (capture_ns(0), source::CONTROL)
        );
        assert_eq!(outs.step(&mut task), None, "frame 0 is done");

        // Frame 1 at the end of the move; the reading 0 is not frame 1's: no step in lockstep.
        let (plain1, frame1) = frame(&mut camera, &scenario, start.ahead(d0), 1);
        task.frame(&frame1);
        task.estimate(&no_references(1));
        assert_eq!(outs.step(&mut task), None);
        assert!(outs.take_log().is_empty());
        task.odometry(&odometry(1, d0));
        assert_eq!(outs.step(&mut task), Some(1));
        // The move is over: the real reference views first, then the checkpoint, the command
        // (stop) and the telemetry.
        assert_eq!(
            outs.take_log(),
            [
                ("references", 1),
                ("checkpoints", 1),
                ("commands", 1),
                ("telemetry", 1)
            ]
        );
        let expected = in_process
            .step(&plain1, &OdometryReading::at(d0), None)
            .unwrap();
        let refs = outs.references.sent[0];
        let announced = expected.references.unwrap();
        assert_eq!(
            (refs.refs_seq, refs.kind),
            (announced.seq, reference_kind::REAL)
        );
        assert_eq!(refs.target_len as usize, announced.target.len());
        let sent = outs.commands.sent[1];
        assert_eq!(
            bits([sent.v_mps, sent.w_radps]),
            bits([expected.command.v, expected.command.w])
        );
        let telemetry = outs.telemetry.sent[1];
        assert_eq!(telemetry.phase, phase_code(StepPhase::VirtualTarget));
        assert_eq!(telemetry.phase, phase_code(expected.phase));
        assert_eq!(task.steps(), 2);
        assert!(outs.failures.sent.is_empty() && !task.ended());
    }

    #[test]
    fn an_estimate_before_its_frame_waits_for_the_frame() {
        let Setup {
            scenario,
            mut camera,
            mut task,
            ..
        } = setup(&[]);
        let (_, frame0) = frame(&mut camera, &scenario, scenario.start_pose(), 0);
        task.odometry(&odometry(0, 0.0));
        task.estimate(&no_references(0));
        assert!(task.waiting_for_frame());
        assert_eq!(task.ready(), None);
        task.frame(&frame0);
        assert!(!task.waiting_for_frame());
        assert_eq!(task.ready(), Some(0));
    }

    /// The task after the initial move's last step (frame 0 at d0: the real reference views 1
    /// are out), and the outboxes with that step's outputs cleared.
    fn past_the_move<'a>(s: &mut Setup, log: &'a Log) -> Outs<'a> {
        let mut outs = Outs::new(log);
        let d0 = s.scenario.initial_move.d0_m;
        let (_, frame0) = frame(&mut s.camera, &s.scenario, s.scenario.start_pose(), 0);
        s.task.frame(&frame0);
        s.task.estimate(&no_references(0));
        s.task.odometry(&odometry(0, d0));
        assert_eq!(outs.step(&mut s.task), Some(0));
        assert_eq!(outs.take_log()[0], ("references", 0));
        outs
    }

    #[test]
    fn realtime_skips_frames_estimated_against_other_reference_views() {
        let mut s = setup(&["timing.mode=realtime"]);
        let log = Log::default();
        let mut outs = past_the_move(&mut s, &log);
        let pose = s.scenario.start_pose().ahead(s.scenario.initial_move.d0_m);
        let truth = TrifocalTensor::from_planar_poses(s.scenario.start_pose(), pose, 0.0);
        // Frame 1 estimated before the views reached the tensor service, frame 2 against views
        // that are not the expected ones (1): both skipped, nothing sent, the plant keeps the
        // last command. Realtime steps with the latest reading, whatever its seq.
        for (seq, estimate) in [(1, no_references(1)), (2, estimate_from(2, 7, truth))] {
            let (_, m) = frame(&mut s.camera, &s.scenario, pose, seq);
            s.task.frame(&m);
            s.task.estimate(&estimate);
            assert_eq!(s.task.ready(), Some(seq));
            assert_eq!(outs.step(&mut s.task), None);
            assert!(outs.take_log().is_empty());
            assert_eq!(s.task.ready(), None, "the skipped frame is consumed");
        }
        assert_eq!(s.task.steps(), 1);
        assert!(!s.task.ended());
    }

    #[test]
    fn lockstep_ends_the_run_on_a_frame_without_an_estimate_from_the_current_views() {
        // The frame realtime skips is, in lockstep, a broken pipeline: the run ends.
        let mut s = setup(&[]);
        let log = Log::default();
        let mut outs = past_the_move(&mut s, &log);
        let pose = s.scenario.start_pose().ahead(s.scenario.initial_move.d0_m);
        let (_, m) = frame(&mut s.camera, &s.scenario, pose, 1);
        s.task.frame(&m);
        s.task.estimate(&no_references(1));
        s.task.odometry(&odometry(1, s.scenario.initial_move.d0_m));
        assert_eq!(outs.step(&mut s.task), Some(1));
        assert_eq!(outs.take_log(), [("failures", 1)]);
        let failure = outs.failures.sent[0];
        assert_eq!(
            (failure.kind, failure.header.source),
            (failure_kind::CONTROL, source::CONTROL)
        );
        assert!(s.task.ended());
        // Nothing more: no step, no recheck.
        let (_, m) = frame(&mut s.camera, &s.scenario, pose, 2);
        s.task.frame(&m);
        s.task.estimate(&no_references(3));
        s.task.odometry(&odometry(2, 0.0));
        assert!(!s.task.waiting_for_frame());
        assert_eq!((s.task.ready(), outs.step(&mut s.task)), (None, None));
    }

    #[test]
    fn a_non_finite_estimate_ends_the_run_with_a_named_failure_and_no_command() {
        // The check is the control stage's, so the service and the in-process run share it.
        let mut s = setup(&[]);
        let log = Log::default();
        let mut outs = past_the_move(&mut s, &log);
        let d0 = s.scenario.initial_move.d0_m;
        let pose = s.scenario.start_pose().ahead(d0);
        let mut flat =
            TrifocalTensor::from_planar_poses(s.scenario.start_pose(), pose, 0.0).to_flat();
        flat[24] = f64::NAN; // T331
        let (_, m) = frame(&mut s.camera, &s.scenario, pose, 1);
        s.task.frame(&m);
        s.task
            .estimate(&estimate_from(1, 1, TrifocalTensor::from_flat(&flat)));
        s.task.odometry(&odometry(1, d0));
        assert_eq!(outs.step(&mut s.task), Some(1));
        assert_eq!(outs.take_log(), [("failures", 1)]);
        let failure = outs.failures.sent[0];
        assert_eq!(
            (failure.kind, failure.header.source, failure.header.seq),
            (failure_kind::NON_FINITE, source::CONTROL, 1)
        );
        assert_eq!(failure.text(), "tensor estimate (T331 = NaN)");
        assert!(s.task.ended() && outs.commands.sent.len() == 1);
    }

    #[test]
    fn a_start_that_sees_nothing_ends_the_run_as_impossible() {
        let Setup { mut task, .. } = setup(&[]);
        let log = Log::default();
        let mut outs = Outs::new(&log);
        let mut empty = msgs::FeatureFrame::zeroed();
        empty.header = Header::new(0, capture_ns(0), source::SYNTHETIC_CAMERA);
        task.frame(&empty);
        task.estimate(&no_references(0));
        task.odometry(&odometry(0, 0.0));
        assert_eq!(outs.step(&mut task), Some(0));
        let failure = outs.failures.sent[0];
        assert_eq!(
            (failure.kind, failure.got),
            (failure_kind::TOO_FEW_VISIBLE, 0)
        );
        assert!(task.ended() && outs.commands.sent.is_empty());
    }

    #[test]
    fn one_teach_per_run_and_a_malformed_one_is_an_error() {
        let scenario = scenario(&[]);
        let mut camera = synthetic_camera(&scenario);
        let (_, good) = target_view(&mut camera);
        let mut bad = good;
        bad.len = MAX_FEATURES as u32 + 1;
        let mut task = ControlTask::new(&scenario);
        let e = task.target_view(&bad).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "target view: len = {} exceeds the capacity of {MAX_FEATURES}",
                MAX_FEATURES + 1
            )
        );
        task.target_view(&good).unwrap();
        // Taught: a later view, even a malformed one, is ignored.
        task.target_view(&bad).unwrap();
    }
}
