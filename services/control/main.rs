//! `trifocal-control`: the virtual target and the control law. For every frame it joins the
//! `FeatureFrame`, its `TensorEstimate` and the plant's `Odometry`, runs the control stage and
//! publishes the `ReferenceViews` the stage announces, the frame's `Telemetry` and its
//! `VelocityCommand` (docs/CONTRACT.md, "One lockstep step").

use std::process::ExitCode;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_msgs::{self as msgs, Header, source, tensor_status};
use trifocal_pipeline::control_stage::ControlStage;
use trifocal_pipeline::frame::{FeatureFrame, ViewSet};
use trifocal_pipeline::runner::{Failure, RunError, control_stage};
use trifocal_pipeline::scenario::{Scenario, TimingMode};
use trifocal_runtime::convert::{
    command_to_msg, estimate_from_msg, failure_to_msg, frame_from_msg, odometry_from_msg,
    references_to_msg, target_view_from_msg, telemetry_to_msg, too_few_visible_to_msg,
};
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{self, Service, ServiceContext, ServiceError, Wake, Work};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main::<Control>()
}

/// Rechecks for the frame of an estimate that came first, and for how long.
const RECHECK: Duration = Duration::from_millis(1);
const MAX_RECHECKS: u32 = 100;

struct Control {
    scenario: Scenario,
    lockstep: bool,
    // Only estimates wake control; the others are read then, and cost their publishers no
    // wake-up.
    target_views: Subscriber<msgs::TargetView>,
    frames: Subscriber<msgs::FeatureFrame>,
    estimates: Subscriber<msgs::TensorEstimate>,
    odometry: Subscriber<msgs::Odometry>,
    references: Publisher<msgs::ReferenceViews>,
    telemetry: Publisher<msgs::Telemetry>,
    commands: Publisher<msgs::VelocityCommand>,
    failures: Publisher<msgs::RunFailure>,
    /// Built from the target view.
    stage: Option<ControlStage>,
    frame: FeatureFrame,
    frame_header: Option<Header>,
    estimate: Option<msgs::TensorEstimate>,
    odo: Option<msgs::Odometry>,
    /// A stage ended the run: nothing more to command.
    ended: bool,
    steps: u64,
    recheck: Option<Instant>,
    rechecks: u32,
    /// The last frame handled.
    done: Option<u64>,
}

impl Service for Control {
    const NAME: &'static str = "control";

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let node = ctx.node()?;
        Ok(Self {
            scenario: ctx.scenario.clone(),
            lockstep: ctx.scenario.timing.mode == TimingMode::Lockstep,
            target_views: Subscriber::polled(&node, 1)?,
            frames: Subscriber::polled(&node, 2)?,
            estimates: Subscriber::new(&node, 4)?,
            odometry: Subscriber::polled(&node, 4)?,
            references: Publisher::new(&node)?,
            telemetry: Publisher::new(&node)?,
            commands: Publisher::new(&node)?,
            failures: Publisher::new(&node)?,
            stage: None,
            frame: FeatureFrame::new(0, 0.0),
            frame_header: None,
            estimate: None,
            odo: None,
            ended: false,
            steps: 0,
            recheck: None,
            rechecks: 0,
            done: None,
        })
    }

    /// Woken by estimates only. Frame n is in our queue before its estimate exists (the tensor
    /// service receives it after the camera's send has delivered it to us); odometry n before
    /// frame n (the plant publishes it before the pose the camera renders frame n from); the
    /// target view before frame 0. So one wake-up per frame, on the loop's critical path.
    fn listener(&self) -> &Listener<ipc::Service> {
        self.estimates.listener()
    }

    /// The one exception: the tensor service can take frame n while the camera's send is
    /// still delivering it to the other subscribers, and answer before frame n is in our
    /// queue. Then an estimate waits for its frame, and a short recheck picks the frame up.
    fn deadline(&self) -> Option<Instant> {
        self.recheck
    }

    fn wake(&mut self, _: Wake, work: &mut Work) -> Result<(), ServiceError> {
        self.recheck = None;
        // History (the reference views) for subscribers that connected since the last wake-up.
        self.references.update_connections()?;
        self.read_inputs()?;
        // An estimate newer than every frame in hand: its frame is on its way. Recheck every
        // millisecond, for at most 100 ms (a frame lost in realtime never comes).
        let waiting = self.estimate.as_ref().is_some_and(|e| {
            self.done.is_none_or(|d| e.header.seq > d)
                && self.frame_header.is_none_or(|h| h.seq < e.header.seq)
        });
        if waiting && !self.ended && self.rechecks < MAX_RECHECKS {
            self.rechecks += 1;
            self.recheck = Some(Instant::now() + RECHECK);
        } else {
            self.rechecks = 0;
        }
        self.step(work)
    }

    fn stop(&mut self, _: &mut Work) -> Result<(), ServiceError> {
        tracing::info!(steps = self.steps, "control stopping");
        Ok(())
    }
}

impl Control {
    /// Everything queued: the target view (history: drained on every wake-up, whatever woke
    /// us), frames, estimates, odometry.
    fn read_inputs(&mut self) -> Result<(), ServiceError> {
        let mut bad_input = None;
        let (stage, scenario) = (&mut self.stage, &self.scenario);
        self.target_views.drain(|m| {
            if stage.is_some() {
                return; // one teach per run (contract v1)
            }
            let mut view = ViewSet::default();
            match target_view_from_msg(m, &mut view) {
                Ok(counts) => {
                    tracing::info!(
                        points = view.len(),
                        skipped = counts.skipped(),
                        "target view"
                    );
                    *stage = Some(control_stage(scenario, view));
                }
                Err(e) => bad_input = Some(format!("target view: {e}")),
            }
        })?;
        let (frame, frame_header) = (&mut self.frame, &mut self.frame_header);
        self.frames.drain(|m| {
            if let Err(e) = frame_from_msg(m, frame) {
                // A broken publisher (len beyond the capacity): an empty frame, skipped as an
                // invalid one, as the tensor service answers it.
                tracing::debug!(seq = m.header.seq, "frame skipped: {e}");
            }
            *frame_header = Some(m.header);
        })?;
        let estimate = &mut self.estimate;
        self.estimates.drain(|m| *estimate = Some(*m))?;
        let odo = &mut self.odo;
        self.odometry.drain(|m| *odo = Some(*m))?;
        match bad_input {
            Some(e) => Err(e.into()),
            None => Ok(()),
        }
    }

    /// The step of the frame whose inputs are all in, if any.
    fn step(&mut self, work: &mut Work) -> Result<(), ServiceError> {
        let (Some(control), Some(header), Some(est), Some(reading)) = (
            self.stage.as_mut(),
            self.frame_header,
            self.estimate.as_ref(),
            self.odo.as_ref(),
        ) else {
            return Ok(());
        };
        let seq = header.seq;
        if self.ended || est.header.seq != seq || (self.lockstep && reading.header.seq != seq) {
            return Ok(()); // not all of this frame's inputs yet
        }
        let begun = work.begin(seq);
        self.frame_header = None;
        self.done = Some(seq);
        let out_header = Header::new(seq, header.capture_ns, source::CONTROL);
        let tensor = match estimate_from_msg(est, self.frame.time_s) {
            Ok(t) => t,
            Err(code) if code.0 == tensor_status::INVALID_FRAME => None,
            Err(code) => {
                // The tensor service has reported what ends the run; nothing to command.
                tracing::debug!(seq, "no estimate: {code}");
                return Ok(());
            }
        };
        if !self.lockstep
            && control.expected_refs().is_some()
            && tensor.is_none_or(|t| Some(t.refs_seq) != control.expected_refs())
        {
            // Realtime: this frame was estimated before the new reference views reached the
            // tensor service. Skip it; the plant keeps the last command.
            tracing::debug!(seq, "estimate from other reference views, frame skipped");
            return Ok(());
        }
        let distance_m = odometry_from_msg(reading).distance_m;
        match control.step(&self.frame, distance_m, tensor.as_ref()) {
            Ok(out) => {
                if let Some(refs) = &out.references {
                    let mut converted = Ok(());
                    self.references
                        .send(|m| converted = references_to_msg(refs, out_header, m))?;
                    converted?;
                    tracing::info!(refs_seq = refs.seq, kind = ?refs.kind, points = refs.target.len(), "reference views published");
                }
                // Reference views (above) before the command, so they reach the tensor service
                // before the frame the command leads to; the command before the telemetry,
                // which only the launcher reads: it is off the loop's critical path.
                self.commands
                    .send(|m| command_to_msg(&out.command, out_header, m))?;
                self.telemetry
                    .send(|m| telemetry_to_msg(&out.telemetry, out.phase, out_header, m))?;
                self.steps += 1;
            }
            Err(e) => {
                self.ended = true;
                match Failure::from_control(e) {
                    Ok(failure) => {
                        tracing::warn!("the run ends: {failure}");
                        self.failures
                            .send(|m| failure_to_msg(&failure, out_header, m))?;
                    }
                    Err(RunError::TooFewVisible { got, need }) => {
                        tracing::error!("{}", RunError::TooFewVisible { got, need });
                        self.failures
                            .send(|m| too_few_visible_to_msg(got, need, out_header, m))?;
                    }
                    Err(cannot_start) => return Err(cannot_start.into()),
                }
            }
        }
        work.end(begun);
        Ok(())
    }
}
