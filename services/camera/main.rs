//! `trifocal-camera`, the synthetic camera: renders the scenario's scene through its camera
//! model from the plant's ground-truth pose. It publishes the target view once, then one
//! `FeatureFrame` per plant step (lockstep) or per tick of `timing.period_s` (realtime, on a
//! fixed grid from the plant's start), as docs/CONTRACT.md asks of any camera process.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use trifocal_geometry::camera::Camera;
use trifocal_msgs::{self as msgs, Header, Message, monotonic_ns, source};
use trifocal_pipeline::camera::SyntheticCamera;
use trifocal_pipeline::frame::FeatureFrame;
use trifocal_pipeline::scenario::TimingMode;
use trifocal_runtime::convert::{frame_to_msg, pose_at, pose_from_msg, target_view_to_msg};
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{
    self, ServiceContext, ServiceError, SteadyState, Wake, latency_histogram, record_ns,
};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main("camera", run)
}

fn run(ctx: &ServiceContext) -> Result<(), ServiceError> {
    let scenario = &ctx.scenario;
    let ts = scenario.timing.period_s;
    let realtime = scenario.timing.mode == TimingMode::Realtime;
    let node = ctx.domain.node("camera")?;
    let frames = Publisher::<msgs::FeatureFrame>::new(&node)?;
    let target = Publisher::<msgs::TargetView>::new(&node)?;
    let poses = Subscriber::<msgs::GroundTruthPose>::new(&node, 4)?;

    let mut synthetic = SyntheticCamera::new(scenario, Camera::new(&scenario.camera)?);
    let mut frame = FeatureFrame::new(0, 0.0);
    synthetic.render_target(&mut frame);
    let header = Header::new(0, monotonic_ns(), source::SYNTHETIC_CAMERA);
    target.send(|m| {
        target_view_to_msg(frame.features(), header, m)
            .expect("a frame never holds more than MAX_FEATURES features")
    })?;
    tracing::info!(points = frame.len(), "target view published");

    let mut latency = latency_histogram();
    let mut steady = SteadyState::new(scenario);
    let mut shoot = |pose, seq: u64, time_s: f64, capture_ns: u64| {
        steady.frame(seq);
        let start = Instant::now();
        synthetic.render(pose, seq, time_s, &mut frame);
        let header = Header::new(seq, capture_ns, source::SYNTHETIC_CAMERA);
        frames.send(|m| frame_to_msg(&frame, header, m))?;
        record_ns(&mut latency, start.elapsed().as_nanos() as u64);
        tracing::trace!(seq, features = frame.len(), "frame");
        Ok::<_, ServiceError>(())
    };

    let period = Duration::from_secs_f64(ts);
    let mut next_tick: Option<Instant> = None; // realtime: the next exposure, on a fixed grid
    let mut missed_ticks = 0u64;
    let mut next_seq = 0u64;
    let mut latest: Option<msgs::GroundTruthPose> = None;
    let mut first_capture_ns = None;
    let mut pending = Vec::with_capacity(msgs::GroundTruthPose::TOPIC.buffer.min(64));
    // The first pass does not wait: a pose may be queued already.
    let mut first = true;
    loop {
        let wake = if std::mem::take(&mut first) {
            Wake::Events
        } else {
            service::wait_on(poses.listener(), next_tick)?
        };
        // History (the target view) for subscribers that connected since the last wake-up.
        target.update_connections()?;
        match wake {
            Wake::Stop => break,
            Wake::Events => {
                pending.clear();
                poses.drain(|p| {
                    if pending.len() < pending.capacity() {
                        pending.push(*p);
                    }
                    latest = Some(*p);
                })?;
                if realtime {
                    // The first pose (the plant has started): tick from now on.
                    if latest.is_some() {
                        next_tick.get_or_insert_with(Instant::now);
                    }
                    continue;
                }
                // Lockstep: frame n from the pose of frame n, at simulated time n Ts.
                for p in &pending {
                    if p.header.seq == next_seq {
                        let pose = pose_from_msg(p);
                        shoot(pose, next_seq, next_seq as f64 * ts, monotonic_ns())?;
                        next_seq += 1;
                    }
                }
            }
            Wake::Deadline => {
                // Realtime: expose now, from the latest pose moved on to this instant.
                let (Some(p), Some(tick)) = (&latest, next_tick.as_mut()) else {
                    continue;
                };
                let capture_ns = monotonic_ns();
                let first = *first_capture_ns.get_or_insert(capture_ns);
                let time_s = (capture_ns - first) as f64 * 1e-9;
                shoot(pose_at(p, capture_ns), next_seq, time_s, capture_ns)?;
                next_seq += 1;
                // A fixed grid, not "period after the last frame": no drift. Ticks the
                // process slept through are skipped, not fired in a burst.
                *tick += period;
                let now = Instant::now();
                while *tick <= now {
                    *tick += period;
                    missed_ticks += 1;
                }
            }
        }
    }
    if missed_ticks > 0 {
        tracing::warn!(
            missed_ticks,
            "ticks were missed (the camera could not keep up)"
        );
    }
    tracing::info!(frames = next_seq, "camera stopping");
    steady.save(ctx.run_dir.as_deref(), "camera")?;
    service::save_histogram(ctx.run_dir.as_deref(), "camera", &latency)
}
