//! `trifocal-tensor`: pairs every `FeatureFrame` with the latest `ReferenceViews` and answers
//! it with exactly one `TensorEstimate` (docs/CONTRACT.md). A failure of the estimate that ends
//! the run (too few triplets, no consensus...) is also published as a `RunFailure`; a frame
//! without a usable feature is answered `INVALID_FRAME`, counted and skipped.

use std::process::ExitCode;
use std::time::Instant;

use trifocal_geometry::camera::Camera;
use trifocal_msgs::{self as msgs, Header, source};
use trifocal_pipeline::frame::{FeatureFrame, ReferenceViews};
use trifocal_pipeline::runner::{Failure, tensor_stage};
use trifocal_runtime::convert::{
    estimate_to_msg, failure_to_msg, frame_from_msg, references_from_msg,
};
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{
    self, ServiceContext, ServiceError, SteadyState, Wake, latency_histogram, record_ns,
};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main("tensor", run)
}

fn run(ctx: &ServiceContext) -> Result<(), ServiceError> {
    let scenario = &ctx.scenario;
    let node = ctx.domain.node("tensor")?;
    let frames = Subscriber::<msgs::FeatureFrame>::new(&node, 2)?;
    // Read before every frame; never a wake-up of its own.
    let references = Subscriber::<msgs::ReferenceViews>::polled(&node, 4)?;
    let estimates = Publisher::<msgs::TensorEstimate>::new(&node)?;
    let failures = Publisher::<msgs::RunFailure>::new(&node)?;

    let mut stage = tensor_stage(scenario, &Camera::new(&scenario.camera)?);
    let mut refs = ReferenceViews::empty();
    let mut frame = FeatureFrame::new(0, 0.0);
    let mut latency = latency_histogram();
    let mut steady = SteadyState::new(scenario);
    let (mut answered, mut invalid, mut rejected_features) = (0u64, 0u64, 0usize);
    let mut failed = false;

    let mut error = None;
    // Woken by frames only: reference views for frame n + 1 are queued before it exists.
    // The first pass does not wait: a frame may be queued already.
    let mut first = true;
    while std::mem::take(&mut first) || service::wait_on(frames.listener(), None)? == Wake::Events {
        // Reference views before every frame: a set control published while handling frame n
        // is queued before frame n + 1 exists, even when frame n + 1 arrives while this loop
        // is still running.
        frames.clear_wakeups()?;
        loop {
            references.drain(|m| match references_from_msg(m, &mut refs) {
                Ok(()) => stage.set_references(refs.clone()),
                Err(e) => error = Some(format!("reference views {}: {e}", m.refs_seq)),
            })?;
            if error.is_some() {
                break;
            }
            let took = frames.take_one(|m| {
                steady.frame(m.header.seq);
                let start = Instant::now();
                let header = Header::new(m.header.seq, m.header.capture_ns, source::TENSOR);
                // A broken publisher's frame (len beyond the capacity) converts to an empty,
                // invalid frame, answered as such.
                let counts = frame_from_msg(m, &mut frame).unwrap_or_else(|e| {
                    tracing::debug!(seq = m.header.seq, "invalid frame: {e}");
                    Default::default()
                });
                rejected_features += counts.skipped();
                let result = stage.step(&frame);
                let held = stage.references().map(|r| (r.seq, r.kind));
                if let Err(e) = &result {
                    match Failure::from_tensor(*e) {
                        None => {
                            invalid += 1;
                            tracing::debug!(seq = m.header.seq, "{e}");
                        }
                        Some(failure) if !failed => {
                            failed = true;
                            tracing::warn!("the run ends: {failure}");
                            let sent = failures.send(|f| failure_to_msg(&failure, header, f));
                            if let Err(e) = sent {
                                error = Some(e.to_string());
                            }
                        }
                        Some(_) => {}
                    }
                }
                let sent = estimates.send(|out| {
                    estimate_to_msg(&result, held, header, out);
                    out.rejected += counts.skipped() as u32;
                });
                if let Err(e) = sent {
                    error = Some(e.to_string());
                }
                answered += 1;
                record_ns(&mut latency, start.elapsed().as_nanos() as u64);
            })?;
            if !took || error.is_some() {
                break;
            }
        }
        if let Some(e) = error.take() {
            return Err(e.into());
        }
    }
    tracing::info!(
        frames = answered,
        invalid_frames = invalid,
        rejected_features,
        "tensor stopping"
    );
    steady.save(ctx.run_dir.as_deref(), "tensor")?;
    service::save_histogram(ctx.run_dir.as_deref(), "tensor", &latency)
}
