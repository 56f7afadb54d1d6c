//! `trifocal-camera`, the synthetic camera: renders the scenario's scene through its camera
//! model from the plant's ground-truth pose. It publishes the target view once, then one
//! `FeatureFrame` per plant step (lockstep) or per tick of `timing.period_s` (realtime), as
//! docs/CONTRACT.md asks of any camera process.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use trifocal_geometry::camera::Camera;
use trifocal_msgs::{self as msgs, Header, Message, monotonic_ns, source};
use trifocal_pipeline::camera::SyntheticCamera;
use trifocal_pipeline::frame::FeatureFrame;
use trifocal_pipeline::scenario::TimingMode;
use trifocal_runtime::convert::{frame_to_msg, pose_at, pose_from_msg, target_view_to_msg};
use trifocal_runtime::ipc::{Publisher, Subscriber};
use trifocal_runtime::service::{self, ServiceContext, ServiceError, latency_histogram, record_ns};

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
    let mut shoot = |pose, seq: u64, time_s: f64, capture_ns: u64| {
        let start = Instant::now();
        synthetic.render(pose, seq, time_s, &mut frame);
        let header = Header::new(seq, capture_ns, source::SYNTHETIC_CAMERA);
        frames.send(|m| frame_to_msg(&frame, header, m))?;
        record_ns(&mut latency, start.elapsed().as_nanos() as u64);
        tracing::trace!(seq, features = frame.len(), "frame");
        Ok::<_, ServiceError>(())
    };

    let waitset = service::waitset()?;
    let pose_guard = waitset.attach_notification(poses.listener())?;
    let tick = if realtime {
        Some(waitset.attach_interval(Duration::from_secs_f64(ts))?)
    } else {
        None
    };
    let mut next_seq = 0u64;
    let mut latest: Option<msgs::GroundTruthPose> = None;
    let mut first_capture_ns = None;
    let mut pending = Vec::with_capacity(msgs::GroundTruthPose::TOPIC.buffer.min(64));
    service::run_waitset(&waitset, |id| {
        // History (the target view) for subscribers that connected since the last wake-up.
        target.update_connections()?;
        if id.has_event_from(&pose_guard) {
            pending.clear();
            poses.drain(|p| {
                if pending.len() < pending.capacity() {
                    pending.push(*p);
                }
                latest = Some(*p);
            })?;
            if !realtime {
                // Lockstep: frame n from the pose of frame n, at simulated time n Ts.
                for p in &pending {
                    if p.header.seq == next_seq {
                        shoot(
                            pose_from_msg(p),
                            next_seq,
                            next_seq as f64 * ts,
                            monotonic_ns(),
                        )?;
                        next_seq += 1;
                    }
                }
            }
        }
        if tick.as_ref().is_some_and(|t| id.has_event_from(t)) {
            // Realtime: expose now, from the latest pose moved on to this instant.
            if let Some(p) = &latest {
                let capture_ns = monotonic_ns();
                let first = *first_capture_ns.get_or_insert(capture_ns);
                let time_s = (capture_ns - first) as f64 * 1e-9;
                shoot(pose_at(p, capture_ns), next_seq, time_s, capture_ns)?;
                next_seq += 1;
            }
        }
        Ok(())
    })?;
    tracing::info!(frames = next_seq, "camera stopping");
    service::save_histogram(ctx.run_dir.as_deref(), "camera", &latency)
}
