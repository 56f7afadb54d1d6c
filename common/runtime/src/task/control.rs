//! The control service's logic (`trifocal-control`, docs/CONTRACT.md, "One lockstep step"):
//! the join of a frame's `FeatureFrame`, its `TensorEstimate` and the plant's `Odometry`, the
//! control stage's step on them, and its outputs in the order the loop needs: the
//! `ReferenceViews` the stage announces, the `VelocityCommand`, the `Telemetry`; or the
//! `RunFailure` that ends the run.
//!
//! Inputs are handed over as they arrive, each kind in its own order; only the latest of each
//! is kept. A step is taken for the latest frame once its estimate is in, and in lockstep its
//! odometry too (realtime steps with the latest reading: the plant moves on its own clock).

use trifocal_msgs::{self as msgs, Header, source, tensor_status};
use trifocal_pipeline::control_stage::ControlStage;
use trifocal_pipeline::frame::{FeatureFrame, ViewSet};
use trifocal_pipeline::runner::{Failure, RunError, control_stage};
use trifocal_pipeline::scenario::{Scenario, TimingMode};

use super::{Outbox, TaskError};
use crate::convert::{
    command_to_msg, estimate_from_msg, failure_to_msg, frame_from_msg, odometry_from_msg,
    references_to_msg, target_view_from_msg, telemetry_to_msg, too_few_visible_to_msg,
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
        }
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
        Ok(())
    }

    /// A frame: the latest one replaces any earlier frame whose step was not taken.
    pub fn frame(&mut self, m: &msgs::FeatureFrame) {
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
        let ready =
            !self.ended && est.header.seq == seq && (!self.lockstep || reading.header.seq == seq);
        ready.then_some(seq)
    }

    /// The step of the frame whose inputs are all in, if any: returns the frame's seq when a
    /// step (or the failure that ended the run) was sent, `None` when nothing was ready or the
    /// ready frame was consumed without output (see [`ControlTask::ready`]). Outputs in the
    /// service's order: reference views (when the stage announces a set), then the command,
    /// then the telemetry; or a failure.
    ///
    /// Reference views go before the command so that they reach the tensor service before the
    /// frame the command leads to; the command before the telemetry, which only the launcher
    /// reads: it is off the loop's critical path.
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
        let distance_m = odometry_from_msg(reading).distance_m;
        match control.step(&self.frame, distance_m, tensor.as_ref()) {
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
                out.commands
                    .send_with(&mut |m| command_to_msg(&step.command, out_header, m))?;
                out.telemetry.send_with(&mut |m| {
                    telemetry_to_msg(&step.telemetry, step.phase, out_header, m)
                })?;
                self.steps += 1;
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
