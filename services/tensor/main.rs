//! `trifocal-tensor`: pairs every `FeatureFrame` with the latest `ReferenceViews` and answers
//! it with exactly one `TensorEstimate` (docs/CONTRACT.md). What it answers is
//! `trifocal_runtime::task::TensorTask`'s; this binary moves samples between its ports and the
//! task, and times every frame.

use std::process::ExitCode;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_msgs as msgs;
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{self, Service, ServiceContext, ServiceError, Wake, Work};
use trifocal_runtime::task::TensorTask;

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
    task: TensorTask,
}

impl Service for Tensor {
    const NAME: &'static str = "tensor";

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let node = ctx.node()?;
        Ok(Self {
            frames: Subscriber::new(&node, 2)?,
            references: Subscriber::polled(&node, 4)?,
            estimates: Publisher::new(&node)?,
            failures: Publisher::new(&node)?,
            task: TensorTask::new(&ctx.scenario)?,
        })
    }

    /// Woken by frames only: reference views for frame n + 1 are queued before it exists.
    fn listener(&self) -> &Listener<ipc::Service> {
        self.frames.listener()
    }

    fn wake(&mut self, _: Wake, work: &mut Work) -> Result<(), ServiceError> {
        self.frames.clear_wakeups()?;
        let Self {
            frames,
            references,
            estimates,
            failures,
            task,
        } = self;
        loop {
            // Reference views before every frame: a set control published while handling
            // frame n is queued before frame n + 1 exists, even when frame n + 1 arrives while
            // this loop is still running. A malformed set does not stop the others.
            let mut bad = None;
            references.drain(|m| {
                if let Err(e) = task.references(m) {
                    bad = Some(e);
                }
            })?;
            if let Some(e) = bad {
                return Err(e.into());
            }
            let mut answered = Ok(());
            let took = frames.take_one(|m| {
                // The frame's span: conversion, estimate and sends.
                let begun = work.begin(m.header.seq);
                answered = task.frame(m, estimates, failures);
                work.end(begun);
            })?;
            answered?;
            if !took {
                return Ok(());
            }
        }
    }

    fn stop(&mut self, _: &mut Work) -> Result<(), ServiceError> {
        let counts = self.task.counts();
        tracing::info!(
            frames = counts.answered,
            invalid_frames = counts.invalid,
            rejected_features = counts.rejected_features,
            "tensor stopping"
        );
        Ok(())
    }
}
