//! `trifocal-control`: the virtual target and the control law. For every frame it joins the
//! `FeatureFrame`, its `TensorEstimate` and the plant's `Odometry`, runs the control stage and
//! publishes the `ReferenceViews` the stage announces, the frame's `Telemetry` and its
//! `VelocityCommand` (docs/CONTRACT.md, "One lockstep step").

use std::process::ExitCode;
use std::time::Instant;

use trifocal_msgs::{self as msgs, Header, source, tensor_status};
use trifocal_pipeline::control_stage::ControlStage;
use trifocal_pipeline::frame::{FeatureFrame, ViewSet};
use trifocal_pipeline::runner::{Failure, control_stage};
use trifocal_pipeline::scenario::TimingMode;
use trifocal_runtime::convert::{
    command_to_msg, estimate_from_msg, failure_to_msg, frame_from_msg, odometry_from_msg,
    references_to_msg, target_view_from_msg, telemetry_to_msg, too_few_visible_to_msg,
};
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{
    self, ServiceContext, ServiceError, SteadyState, Wake, latency_histogram, record_ns,
};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main("control", run)
}

fn run(ctx: &ServiceContext) -> Result<(), ServiceError> {
    let scenario = &ctx.scenario;
    let lockstep = scenario.timing.mode == TimingMode::Lockstep;
    let node = ctx.domain.node("control")?;
    // Only estimates wake control (below); the others are read then, and cost their
    // publishers no wake-up.
    let target_views = Subscriber::<msgs::TargetView>::polled(&node, 1)?;
    let frames = Subscriber::<msgs::FeatureFrame>::polled(&node, 2)?;
    let estimates = Subscriber::<msgs::TensorEstimate>::new(&node, 4)?;
    let odometry = Subscriber::<msgs::Odometry>::polled(&node, 4)?;
    let references = Publisher::<msgs::ReferenceViews>::new(&node)?;
    let telemetry = Publisher::<msgs::Telemetry>::new(&node)?;
    let commands = Publisher::<msgs::VelocityCommand>::new(&node)?;
    let failures = Publisher::<msgs::RunFailure>::new(&node)?;

    let mut stage: Option<ControlStage> = None;
    let mut frame = FeatureFrame::new(0, 0.0);
    let mut frame_header: Option<Header> = None;
    let mut estimate: Option<msgs::TensorEstimate> = None;
    let mut odo: Option<msgs::Odometry> = None;
    let mut latency = latency_histogram();
    let mut steady = SteadyState::new(scenario);
    let mut ended = false;
    let mut steps = 0u64;
    let mut bad_input = None;

    // Woken by estimates only. Frame n is in our queue before its estimate exists (the tensor
    // service receives it after the camera's send has delivered it to us); odometry n before
    // frame n (the plant publishes it before the pose the camera renders frame n from); the
    // target view before frame 0. So one wake-up per frame, on the loop's critical path.
    //
    // The one exception: the tensor service can take frame n while the camera's send is still
    // delivering it to the other subscribers, and answer before frame n is in our queue. Then
    // an estimate waits for its frame, and a short recheck picks the frame up.
    let mut recheck = None;
    let mut rechecks = 0;
    let mut done: Option<u64> = None; // the last frame handled
    // The first pass does not wait: an estimate may be queued already.
    let mut first = true;
    while std::mem::take(&mut first)
        || service::wait_on(estimates.listener(), recheck)? != Wake::Stop
    {
        recheck = None;
        // History (the reference views) for subscribers that connected since the last wake-up.
        references.update_connections()?;
        // The target view has history: drain it on every wake-up, whatever woke us.
        target_views.drain(|m| {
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
                    stage = Some(control_stage(scenario, view));
                }
                Err(e) => bad_input = Some(format!("target view: {e}")),
            }
        })?;
        frames.drain(|m| {
            if let Err(e) = frame_from_msg(m, &mut frame) {
                // A broken publisher (len beyond the capacity): an empty frame, skipped as an
                // invalid one, as the tensor service answers it.
                tracing::debug!(seq = m.header.seq, "frame skipped: {e}");
            }
            frame_header = Some(m.header);
        })?;
        estimates.drain(|m| estimate = Some(*m))?;
        odometry.drain(|m| odo = Some(*m))?;
        // An estimate newer than every frame in hand: its frame is on its way (see above).
        // Recheck every millisecond, for at most 100 ms (a frame lost in realtime never comes).
        let waiting = estimate.as_ref().is_some_and(|e| {
            done.is_none_or(|d| e.header.seq > d)
                && frame_header.is_none_or(|h| h.seq < e.header.seq)
        });
        if waiting && !ended && rechecks < 100 {
            rechecks += 1;
            recheck = Some(std::time::Instant::now() + std::time::Duration::from_millis(1));
        } else {
            rechecks = 0;
        }
        if let Some(e) = bad_input.take() {
            return Err(e.into());
        }
        let (Some(control), Some(header), Some(est), Some(reading)) = (
            stage.as_mut(),
            frame_header,
            estimate.as_ref(),
            odo.as_ref(),
        ) else {
            continue;
        };
        let seq = header.seq;
        if ended || est.header.seq != seq || (lockstep && reading.header.seq != seq) {
            continue; // not all of this frame's inputs yet
        }
        steady.frame(seq);
        let start = Instant::now();
        frame_header = None;
        done = Some(seq);
        let out_header = Header::new(seq, header.capture_ns, source::CONTROL);
        let tensor = match estimate_from_msg(est, frame.time_s) {
            Ok(t) => t,
            Err(code) if code.0 == tensor_status::INVALID_FRAME => None,
            Err(code) => {
                // The tensor service has reported what ends the run; nothing to command.
                tracing::debug!(seq, "no estimate: {code}");
                continue;
            }
        };
        if !lockstep
            && control.expected_refs().is_some()
            && tensor.is_none_or(|t| Some(t.refs_seq) != control.expected_refs())
        {
            // Realtime: this frame was estimated before the new reference views reached the
            // tensor service. Skip it; the plant keeps the last command.
            tracing::debug!(seq, "estimate from other reference views, frame skipped");
            continue;
        }
        let distance_m = odometry_from_msg(reading).distance_m;
        match control.step(&frame, distance_m, tensor.as_ref()) {
            Ok(out) => {
                if let Some(refs) = &out.references {
                    let mut converted = Ok(());
                    references.send(|m| converted = references_to_msg(refs, out_header, m))?;
                    converted?;
                    tracing::info!(refs_seq = refs.seq, kind = ?refs.kind, points = refs.target.len(), "reference views published");
                }
                // Reference views (above) before the command, so they reach the tensor service
                // before the frame the command leads to; the command before the telemetry,
                // which only the recorder reads: it is off the loop's critical path.
                commands.send(|m| command_to_msg(&out.command, out_header, m))?;
                telemetry.send(|m| telemetry_to_msg(&out.telemetry, out.phase, out_header, m))?;
                steps += 1;
            }
            Err(e) => {
                ended = true;
                match Failure::from_control(e) {
                    Ok(failure) => {
                        tracing::warn!("the run ends: {failure}");
                        failures.send(|m| failure_to_msg(&failure, out_header, m))?;
                    }
                    Err(cannot_start) => {
                        tracing::error!("{cannot_start}");
                        let trifocal_pipeline::runner::RunError::TooFewVisible { got, need } =
                            cannot_start
                        else {
                            return Err(cannot_start.into());
                        };
                        failures.send(|m| too_few_visible_to_msg(got, need, out_header, m))?;
                    }
                }
            }
        }
        record_ns(&mut latency, start.elapsed().as_nanos() as u64);
    }
    tracing::info!(steps, "control stopping");
    steady.save(ctx.run_dir.as_deref(), "control")?;
    service::save_histogram(ctx.run_dir.as_deref(), "control", &latency)
}
