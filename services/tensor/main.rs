//! `trifocal-tensor`: pairs every `FeatureFrame` with the latest `ReferenceViews` and answers
//! it with exactly one `TensorEstimate` (docs/CONTRACT.md). A failure of the estimate that ends
//! the run (too few triplets, no consensus...) is also published as a `RunFailure`; a frame
//! without a usable feature is answered `INVALID_FRAME`, counted and skipped.

use std::process::ExitCode;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_geometry::camera::Camera;
use trifocal_msgs::{self as msgs, Header, source};
use trifocal_pipeline::frame::{FeatureFrame, ReferenceViews};
use trifocal_pipeline::runner::{Failure, tensor_stage};
use trifocal_pipeline::tensor_stage::TensorStage;
use trifocal_runtime::convert::{
    estimate_to_msg, failure_to_msg, frame_from_msg, references_from_msg,
};
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{self, Service, ServiceContext, ServiceError, Wake, Work};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main::<Tensor>()
}

struct Tensor {
    frames: Subscriber<msgs::FeatureFrame>,
    /// Read before every frame; never a wake-up of its own.
    references: Subscriber<msgs::ReferenceViews>,
    estimates: Publisher<msgs::TensorEstimate>,
    failures: Publisher<msgs::RunFailure>,
    stage: TensorStage,
    refs: ReferenceViews,
    frame: FeatureFrame,
    answered: u64,
    invalid: u64,
    rejected_features: usize,
    failed: bool,
}

impl Service for Tensor {
    const NAME: &'static str = "tensor";

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let scenario = &ctx.scenario;
        let node = ctx.node()?;
        Ok(Self {
            frames: Subscriber::new(&node, 2)?,
            references: Subscriber::polled(&node, 4)?,
            estimates: Publisher::new(&node)?,
            failures: Publisher::new(&node)?,
            stage: tensor_stage(scenario, &Camera::new(&scenario.camera)?),
            refs: ReferenceViews::empty(),
            frame: FeatureFrame::new(0, 0.0),
            answered: 0,
            invalid: 0,
            rejected_features: 0,
            failed: false,
        })
    }

    /// Woken by frames only: reference views for frame n + 1 are queued before it exists.
    fn listener(&self) -> &Listener<ipc::Service> {
        self.frames.listener()
    }

    fn wake(&mut self, _: Wake, work: &mut Work) -> Result<(), ServiceError> {
        self.frames.clear_wakeups()?;
        let mut error = None;
        loop {
            // Reference views before every frame: a set control published while handling
            // frame n is queued before frame n + 1 exists, even when frame n + 1 arrives while
            // this loop is still running.
            let (stage, refs) = (&mut self.stage, &mut self.refs);
            self.references
                .drain(|m| match references_from_msg(m, refs) {
                    Ok(()) => stage.set_references(refs.clone()),
                    Err(e) => error = Some(format!("reference views {}: {e}", m.refs_seq)),
                })?;
            if error.is_some() {
                break;
            }
            let took = self.frames.take_one(|m| {
                let begun = work.begin(m.header.seq);
                let header = Header::new(m.header.seq, m.header.capture_ns, source::TENSOR);
                // A broken publisher's frame (len beyond the capacity) converts to an empty,
                // invalid frame, answered as such.
                let counts = frame_from_msg(m, &mut self.frame).unwrap_or_else(|e| {
                    tracing::debug!(seq = m.header.seq, "invalid frame: {e}");
                    Default::default()
                });
                self.rejected_features += counts.skipped();
                let result = self.stage.step(&self.frame);
                let held = self.stage.references().map(|r| (r.seq, r.kind));
                if let Err(e) = &result {
                    match Failure::from_tensor(*e) {
                        None => {
                            self.invalid += 1;
                            tracing::debug!(seq = m.header.seq, "{e}");
                        }
                        Some(failure) if !self.failed => {
                            self.failed = true;
                            tracing::warn!("the run ends: {failure}");
                            let sent = self.failures.send(|f| failure_to_msg(&failure, header, f));
                            if let Err(e) = sent {
                                error = Some(e.to_string());
                            }
                        }
                        Some(_) => {}
                    }
                }
                let sent = self.estimates.send(|out| {
                    estimate_to_msg(&result, held, header, out);
                    out.rejected += counts.skipped() as u32;
                });
                if let Err(e) = sent {
                    error = Some(e.to_string());
                }
                self.answered += 1;
                work.end(begun);
            })?;
            if !took || error.is_some() {
                break;
            }
        }
        match error {
            Some(e) => Err(e.into()),
            None => Ok(()),
        }
    }

    fn stop(&mut self, _: &mut Work) -> Result<(), ServiceError> {
        tracing::info!(
            frames = self.answered,
            invalid_frames = self.invalid,
            rejected_features = self.rejected_features,
            "tensor stopping"
        );
        Ok(())
    }
}
