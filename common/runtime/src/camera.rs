//! The camera harness: everything a camera process does but seeing. A camera is a
//! [`FrameSource`], the code that turns a pose into features (a simulated scene) or into an
//! image (a renderer); [`CameraService`] does the rest, as docs/CONTRACT.md asks of any camera
//! process:
//! - publishes on the topics of its output: `FeatureFrame` and `TargetView`, or `image` and
//!   `target_image` (loaned samples the source draws into in place, for the tracker);
//! - publishes the target view (or image) once at start-up and delivers its history to late
//!   subscribers on every wake-up;
//! - stamps every frame's header (seq from 0 without gaps, the exposure's `capture_ns`, the
//!   source id) and publishes it;
//! - lockstep: frame n when the plant's `GroundTruthPose` n arrives, at simulated time n Ts;
//! - realtime: a fixed grid of ticks every `timing.period_s` from the plant's first pose (no
//!   drift; ticks the process slept through are skipped, not fired in a burst), each frame
//!   exposed at the pose the robot has then (`pose_at`).

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_geometry::tensor::PlanarPose;
use trifocal_msgs::image::{IMAGE, TARGET_IMAGE};
use trifocal_msgs::{self as msgs, Header, ImageHeader, Message, monotonic_ns};
use trifocal_pipeline::frame::FeatureFrame;
use trifocal_pipeline::scenario::TimingMode;
use trifocal_vision::image::ImageViewMut;

use crate::convert::{frame_to_msg, pose_at, pose_from_msg, target_view_to_msg};
use crate::ipc::{ImagePublisher, Publisher, Subscriber};
use crate::service::{Service, ServiceContext, ServiceError, Wake, Work};

/// How often a camera waiting for the run to start hands its target view to late subscribers.
const HISTORY_POLL: Duration = Duration::from_millis(50);

/// One exposure the harness asks a [`FrameSource`] for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exposure {
    /// Frame number: 0 is the initial image, at the placement.
    pub seq: u64,
    /// Capture time, s: simulated (seq Ts) in lockstep, since the first frame in realtime.
    pub time_s: f64,
    /// CLOCK_MONOTONIC ns of the exposure.
    pub capture_ns: u64,
    /// Where the robot is at the exposure (the plant's ground truth: simulation).
    pub pose: PlanarPose,
}

/// What a camera publishes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceOutput {
    /// Identified features (`FeatureFrame`, `TargetView`).
    Features,
    /// mono8 images of this size (`image`, `target_image`), for a tracker.
    Images { width: u32, height: u32 },
}

/// Where a [`FrameSource`] puts what it sees: the features of a frame, or the pixels of a
/// loaned image sample (written in place: no copy of the frame is made).
#[derive(Debug)]
pub enum Shot<'a> {
    Features(&'a mut FeatureFrame),
    Image(ImageViewMut<'a>),
}

/// What a camera sees; the [`CameraService`] does everything else.
pub trait FrameSource: Sized {
    /// The service's name (log, latency files).
    const NAME: &'static str;
    /// `Header::source` of its samples (`trifocal_msgs::source`).
    const SOURCE: u32;

    /// Sets the source up for a run.
    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError>;

    /// What it publishes; every [`Shot`] it is given is of this kind.
    fn output(&self) -> SourceOutput;

    /// The view from the target pose (the teach image p''), published once.
    fn target(&mut self, shot: Shot<'_>) -> Result<(), ServiceError>;

    /// Exposes one frame; a feature frame is reset to the exposure's seq and time first.
    fn capture(&mut self, exposure: &Exposure, shot: Shot<'_>) -> Result<(), ServiceError>;

    /// How many frames the source has, when it has an end (a recording): the harness
    /// publishes none past it (the run ends there, or stalls and says so).
    fn frames(&self) -> Option<u64> {
        None
    }

    /// At the end of the run: what the source leaves in the run directory (if there is one).
    fn stop(&mut self, _run_dir: Option<&std::path::Path>) -> Result<(), ServiceError> {
        Ok(())
    }
}

/// The ports of a camera's output (one per process, built once: its size does not matter).
#[allow(clippy::large_enum_variant)]
enum Outlet {
    Features {
        frames: Publisher<msgs::FeatureFrame>,
        target: Publisher<msgs::TargetView>,
        frame: Box<FeatureFrame>,
    },
    Images {
        frames: ImagePublisher,
        target: ImagePublisher,
    },
}

/// A source's shot drawn into a loaned image sample: `header` gets the exposure's stamps.
fn shoot_image<S: FrameSource>(
    source: &mut S,
    exposure: &Exposure,
    header: &mut ImageHeader,
    pixels: &mut [u8],
) -> Result<(), ServiceError> {
    header.header = Header::new(exposure.seq, exposure.capture_ns, S::SOURCE);
    header.time_s = exposure.time_s;
    let view = ImageViewMut::new(header.width, header.height, header.stride as usize, pixels)?;
    source.capture(exposure, Shot::Image(view))
}

/// A camera process around a [`FrameSource`].
pub struct CameraService<S: FrameSource> {
    source: S,
    outlet: Outlet,
    poses: Subscriber<msgs::GroundTruthPose>,
    run_dir: Option<std::path::PathBuf>,
    ts: f64,
    realtime: bool,
    period: Duration,
    /// Realtime: the next exposure, on a fixed grid from the plant's first pose.
    next_tick: Option<Instant>,
    missed_ticks: u64,
    next_seq: u64,
    latest: Option<msgs::GroundTruthPose>,
    first_capture_ns: Option<u64>,
    /// Lockstep: the poses of one wake-up, in order (fixed capacity: no allocation per frame).
    pending: Vec<msgs::GroundTruthPose>,
}

impl<S: FrameSource> CameraService<S> {
    fn shoot(&mut self, exposure: Exposure, work: &mut Work) -> Result<(), ServiceError> {
        if let Some(frames) = self.source.frames()
            && exposure.seq >= frames
        {
            // Said once; the exposures after it find the same end.
            if exposure.seq == frames {
                tracing::info!(frames, "the source has no more frames: none published");
                self.next_seq += 1;
            }
            return Ok(());
        }
        let begun = work.begin(exposure.seq);
        let header = Header::new(exposure.seq, exposure.capture_ns, S::SOURCE);
        match &mut self.outlet {
            Outlet::Features { frames, frame, .. } => {
                frame.reset(exposure.seq, exposure.time_s);
                self.source.capture(&exposure, Shot::Features(frame))?;
                let frame = &**frame;
                frames.send(|m| frame_to_msg(frame, header, m))?;
                tracing::trace!(seq = exposure.seq, features = frame.len(), "frame");
            }
            Outlet::Images { frames, .. } => {
                let source = &mut self.source;
                frames.send(|h, pixels| shoot_image(source, &exposure, h, pixels))??;
                tracing::trace!(seq = exposure.seq, "image");
            }
        }
        work.end(begun);
        self.next_seq += 1;
        Ok(())
    }
}

impl<S: FrameSource> Service for CameraService<S> {
    const NAME: &'static str = S::NAME;

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let scenario = &ctx.scenario;
        // The source first (a renderer builds its world, for a second or so): the run starts
        // when every port is open, so it must not start before the camera can shoot.
        let mut source = S::new(ctx)?;
        let node = ctx.node()?;
        let header = Header::new(0, monotonic_ns(), S::SOURCE);
        let outlet = match source.output() {
            SourceOutput::Features => {
                let mut view = FeatureFrame::new(0, 0.0);
                source.target(Shot::Features(&mut view))?;
                let frames = Publisher::new(&node)?;
                let target = Publisher::<msgs::TargetView>::new(&node)?;
                let mut converted = Ok(());
                target.send(|m| converted = target_view_to_msg(view.features(), header, m))?;
                converted?;
                tracing::info!(points = view.len(), "target view published");
                Outlet::Features {
                    frames,
                    target,
                    frame: Box::new(FeatureFrame::new(0, 0.0)),
                }
            }
            SourceOutput::Images { width, height } => {
                let frames = ImagePublisher::new(&node, IMAGE, width, height)?;
                let target = ImagePublisher::new(&node, TARGET_IMAGE, width, height)?;
                target.send(|h, pixels| {
                    h.header = header;
                    let view = ImageViewMut::new(h.width, h.height, h.stride as usize, pixels)?;
                    source.target(Shot::Image(view))
                })??;
                tracing::info!(width, height, "target image published");
                Outlet::Images { frames, target }
            }
        };
        let poses = Subscriber::new(&node, 4)?;
        Ok(Self {
            source,
            outlet,
            poses,
            run_dir: ctx.run_dir.clone(),
            ts: scenario.timing.period_s,
            realtime: scenario.timing.mode == TimingMode::Realtime,
            period: Duration::from_secs_f64(scenario.timing.period_s),
            next_tick: None,
            missed_ticks: 0,
            next_seq: 0,
            latest: None,
            first_capture_ns: None,
            pending: Vec::with_capacity(msgs::GroundTruthPose::TOPIC.buffer.min(64)),
        })
    }

    fn listener(&self) -> &Listener<ipc::Service> {
        self.poses.listener()
    }

    /// Realtime: the next tick. Before the plant's first pose: a wake-up every
    /// [`HISTORY_POLL`], to hand the target view (or image) to subscribers that connect after
    /// it was published (iceoryx2 delivers history on `update_connections`, which `wake`
    /// calls): a tracker still starting when a replaying camera, which builds no world, has
    /// published its teach image would otherwise never get it, and the run would never start.
    fn deadline(&self) -> Option<Instant> {
        match (self.next_tick, self.latest) {
            (Some(tick), _) => Some(tick),
            (None, None) => Some(Instant::now() + HISTORY_POLL),
            (None, Some(_)) => None,
        }
    }

    fn wake(&mut self, wake: Wake, work: &mut Work) -> Result<(), ServiceError> {
        // History (the target view) for subscribers that connected since the last wake-up.
        match &self.outlet {
            Outlet::Features { target, .. } => target.update_connections()?,
            Outlet::Images { target, .. } => target.update_connections()?,
        }
        match wake {
            Wake::Events => {
                self.pending.clear();
                let (pending, latest) = (&mut self.pending, &mut self.latest);
                self.poses.drain(|p| {
                    if pending.len() < pending.capacity() {
                        pending.push(*p);
                    }
                    *latest = Some(*p);
                })?;
                if self.realtime {
                    // The first pose (the plant has started): tick from now on.
                    if self.latest.is_some() {
                        self.next_tick.get_or_insert_with(Instant::now);
                    }
                    return Ok(());
                }
                // Lockstep: frame n from the pose of frame n, at simulated time n Ts.
                for i in 0..self.pending.len() {
                    let p = self.pending[i];
                    // The pose of the frame just exposed, again: the plant resumes a run whose
                    // stage was restarted with that frame in flight (lost with the dead
                    // process). Expose it once more, under the same seq.
                    if p.header.seq + 1 == self.next_seq {
                        tracing::warn!(seq = p.header.seq, "frame exposed again (resume)");
                        self.next_seq = p.header.seq;
                    }
                    if p.header.seq == self.next_seq {
                        let seq = self.next_seq;
                        let exposure = Exposure {
                            seq,
                            time_s: seq as f64 * self.ts,
                            capture_ns: monotonic_ns(),
                            pose: pose_from_msg(&p),
                        };
                        self.shoot(exposure, work)?;
                    }
                }
            }
            Wake::Deadline => {
                // Realtime: expose now, from the latest pose moved on to this instant.
                let (Some(p), Some(_)) = (self.latest, self.next_tick) else {
                    return Ok(());
                };
                let capture_ns = monotonic_ns();
                let first = *self.first_capture_ns.get_or_insert(capture_ns);
                let exposure = Exposure {
                    seq: self.next_seq,
                    time_s: (capture_ns - first) as f64 * 1e-9,
                    capture_ns,
                    pose: pose_at(&p, capture_ns),
                };
                self.shoot(exposure, work)?;
                // A fixed grid, not "period after the last frame": no drift. Ticks the
                // process slept through are skipped, not fired in a burst.
                if let Some(tick) = self.next_tick.as_mut() {
                    *tick += self.period;
                    let now = Instant::now();
                    while *tick <= now {
                        *tick += self.period;
                        self.missed_ticks += 1;
                    }
                }
            }
            Wake::Stop => {}
        }
        Ok(())
    }

    fn stop(&mut self, _work: &mut Work) -> Result<(), ServiceError> {
        if self.missed_ticks > 0 {
            tracing::warn!(
                missed_ticks = self.missed_ticks,
                "ticks were missed (the camera could not keep up)"
            );
        }
        tracing::info!(frames = self.next_seq, "camera stopping");
        self.source.stop(self.run_dir.as_deref())
    }
}
