//! `trifocal-control`: the virtual target and the control law. For every frame it joins the
//! `FeatureFrame`, its `TensorEstimate` and the plant's `Odometry`, runs the control stage and
//! publishes the `ReferenceViews` the stage announces, the frame's `Telemetry` and its
//! `VelocityCommand` (docs/CONTRACT.md, "One lockstep step"). The join and the step are
//! `trifocal_runtime::task::ControlTask`'s; this binary moves samples between its ports and the
//! task, times the steps and rechecks for a frame that is late.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_msgs as msgs;
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{self, Service, ServiceContext, ServiceError, Wake, Work};
use trifocal_runtime::task::{ControlOutboxes, ControlTask};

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
    // Only estimates wake control; the others are read then, and cost their publishers no
    // wake-up.
    target_views: Subscriber<msgs::TargetView>,
    frames: Subscriber<msgs::FeatureFrame>,
    estimates: Subscriber<msgs::TensorEstimate>,
    odometry: Subscriber<msgs::Odometry>,
    /// The launcher's copy of the dead process's last checkpoint, for a restarted control
    /// (and our own, which the task ignores).
    restore: Subscriber<msgs::ControlCheckpoint>,
    references: Publisher<msgs::ReferenceViews>,
    telemetry: Publisher<msgs::Telemetry>,
    commands: Publisher<msgs::VelocityCommand>,
    failures: Publisher<msgs::RunFailure>,
    checkpoints: Publisher<msgs::ControlCheckpoint>,
    task: ControlTask,
    recheck: Option<Instant>,
    rechecks: u32,
}

impl Service for Control {
    const NAME: &'static str = "control";

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let node = ctx.node()?;
        // Started again by the launcher during the run: go on from the checkpoint it hands over.
        let task = if std::env::var_os(service::RESTORE_ENV).is_some() {
            tracing::info!("restarted: waiting for the checkpoint");
            ControlTask::restarted(&ctx.scenario)
        } else {
            ControlTask::new(&ctx.scenario)
        };
        Ok(Self {
            target_views: Subscriber::polled(&node, 1)?,
            frames: Subscriber::polled(&node, 2)?,
            estimates: Subscriber::new(&node, 4)?,
            odometry: Subscriber::polled(&node, 4)?,
            restore: Subscriber::polled(&node, 1)?,
            references: Publisher::new(&node)?,
            telemetry: Publisher::new(&node)?,
            commands: Publisher::new(&node)?,
            failures: Publisher::new(&node)?,
            checkpoints: Publisher::new(&node)?,
            task,
            recheck: None,
            rechecks: 0,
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
        // Recheck every millisecond, for at most 100 ms (a frame lost in realtime never comes).
        if self.task.waiting_for_frame() && self.rechecks < MAX_RECHECKS {
            self.rechecks += 1;
            self.recheck = Some(Instant::now() + RECHECK);
        } else {
            self.rechecks = 0;
        }
        // Restored from a checkpoint: its step's command and telemetry again, first.
        self.task.resend(&mut ControlOutboxes {
            references: &mut self.references,
            commands: &mut self.commands,
            telemetry: &mut self.telemetry,
            failures: &mut self.failures,
            checkpoints: &mut self.checkpoints,
        })?;
        // The step's span, as the task documents: from the moment its inputs are all in to
        // its last send; a frame consumed without output is counted, not timed.
        let Some(seq) = self.task.ready() else {
            return Ok(());
        };
        let begun = work.begin(seq);
        let mut out = ControlOutboxes {
            references: &mut self.references,
            commands: &mut self.commands,
            telemetry: &mut self.telemetry,
            failures: &mut self.failures,
            checkpoints: &mut self.checkpoints,
        };
        if self.task.step(&mut out)?.is_some() {
            work.end(begun);
        }
        Ok(())
    }

    fn stop(&mut self, _: &mut Work) -> Result<(), ServiceError> {
        tracing::info!(steps = self.task.steps(), "control stopping");
        Ok(())
    }
}

impl Control {
    /// Everything queued: the target view (history: drained on every wake-up, whatever woke
    /// us), frames, estimates, odometry. A malformed target view is reported after the rest
    /// was read.
    fn read_inputs(&mut self) -> Result<(), ServiceError> {
        let task = &mut self.task;
        let mut bad_input = None;
        // The checkpoint before the target view: either may come first, the task restores
        // once it has both.
        if task.restoring() {
            self.restore.drain(|m| {
                if let Err(e) = task.checkpoint(m) {
                    bad_input = Some(e);
                }
            })?;
        } else {
            // Our own checkpoints: nothing to do with them, only the queue to keep short.
            self.restore.drain(|_| {})?;
        }
        self.target_views.drain(|m| {
            if let Err(e) = task.target_view(m) {
                bad_input = Some(e);
            }
        })?;
        self.frames.drain(|m| task.frame(m))?;
        self.estimates.drain(|m| task.estimate(m))?;
        self.odometry.drain(|m| task.odometry(m))?;
        match bad_input {
            Some(e) => Err(e.into()),
            None => Ok(()),
        }
    }
}
