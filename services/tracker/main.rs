//! `trifocal-tracker`: images in, features out (`camera.output = "images"`). It teaches from the
//! camera's target image before it opens its other topics (the run starts only once it can
//! track), associates frame 0 with the teach image and publishes the target view, then tracks
//! every image into a `FeatureFrame` of the same seq and stamps. The tracking is the in-process
//! runner's ([`ImageTracking`]), so a lockstep run gives the same frames, bit for bit.
//!
//! Bad input: a sample whose header and bytes disagree, or an image of another size, is a
//! counted skipped frame (an empty `FeatureFrame`, which the tensor stage counts); a teach
//! image or a frame 0 it cannot start from is a `RunFailure` `CAMERA_START` (the run cannot
//! start); a frame it cannot track otherwise, a `RunFailure` `CAMERA`.

use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_geometry::camera::Camera;
use trifocal_msgs::image::{IMAGE, TARGET_IMAGE};
use trifocal_msgs::{self as msgs, Header, ImageHeader, monotonic_ns, source};
use trifocal_pipeline::frame::FeatureFrame;
use trifocal_pipeline::image_tracking::ImageTracking;
use trifocal_pipeline::runner::Failure;
use trifocal_runtime::convert::{
    camera_start_to_msg, failure_to_msg, frame_to_msg, image_from_msg, target_view_to_msg,
};
use trifocal_runtime::ipc::{ImageSubscriber, Publisher};
use trifocal_runtime::service::{self, Service, ServiceContext, ServiceError, Wake, Work};
use trifocal_vision::tracker::TrackerError;

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main::<Tracker>()
}

/// How often the wait for the teach image looks at the stop flag.
const TEACH_POLL: Duration = Duration::from_millis(100);

struct Tracker {
    images: ImageSubscriber,
    /// Kept open for the run: the graph counts it.
    _target_images: ImageSubscriber,
    run_dir: Option<std::path::PathBuf>,
    /// Taught from the target image (false only when stopped first, or the teach failed).
    taught: bool,
    out: Outlet,
}

/// The tracking and what it publishes (apart from the subscriber whose samples it reads).
struct Outlet {
    frames: Publisher<msgs::FeatureFrame>,
    target: Publisher<msgs::TargetView>,
    failures: Publisher<msgs::RunFailure>,
    tracking: ImageTracking,
    frame: Box<FeatureFrame>,
    /// A failure was published: nothing more to track.
    ended: bool,
    /// Images skipped as unreadable (header and bytes disagree, another size).
    skipped: u64,
    /// When frame 0's association ended (CLOCK_MONOTONIC ns): images exposed before are stale.
    started_ns: u64,
    /// Stale images dropped (realtime: exposed while frame 0 was being associated).
    stale: u64,
    tracked: u64,
}

impl Outlet {
    /// Tells the launcher why the run ends (or cannot start) and stops tracking.
    fn fail(&mut self, failure: Result<Failure, String>, seq: u64) -> Result<(), ServiceError> {
        let header = Header::new(seq, monotonic_ns(), source::TRACKER);
        match &failure {
            Ok(f) => {
                tracing::error!("{f}");
                self.failures.send(|m| failure_to_msg(f, header, m))?;
            }
            Err(reason) => {
                tracing::error!("the camera cannot start: {reason}");
                self.failures
                    .send(|m| camera_start_to_msg(reason, header, m))?;
            }
        }
        self.ended = true;
        Ok(())
    }

    /// One image: frame 0 starts the tracks (and gives the target view), every frame is
    /// tracked into a `FeatureFrame` of its seq and stamps.
    fn image(
        &mut self,
        h: &ImageHeader,
        pixels: &[u8],
        work: &mut Work,
    ) -> Result<(), ServiceError> {
        let seq = h.header.seq;
        // Realtime: the images the camera exposed while frame 0 was being associated (seconds)
        // are stale; the next fresh one is tracked (in lockstep every later image is exposed
        // after the start).
        if h.header.capture_ns < self.started_ns {
            self.stale += 1;
            return Ok(());
        }
        let begun = work.begin(seq);
        let starting = !self.tracking.started();
        match image_from_msg(h, pixels) {
            Err(e) if !self.tracking.started() => {
                return self.fail(Err(format!("frame {seq}: {e}")), seq);
            }
            Err(e) => self.skip(seq, h.time_s, &e.to_string()),
            Ok(image) => {
                if !self.tracking.started() {
                    let mut view = FeatureFrame::new(0, 0.0);
                    let report = match self.tracking.start(&image, &mut view) {
                        Ok(report) => report,
                        // As in process: the start is frame 0's.
                        Err(e) => return self.fail(Err(e.to_string()), seq),
                    };
                    tracing::info!(
                        keypoints = report.keypoints,
                        candidates = report.candidates,
                        verified = report.verified,
                        tracks = report.tracks,
                        seconds = begun.elapsed().as_secs_f64(),
                        "frame {seq} associated with the teach image"
                    );
                    let header = Header::new(0, monotonic_ns(), source::TRACKER);
                    let mut converted = Ok(());
                    self.target.send(|m| {
                        converted = target_view_to_msg(view.features(), header, m);
                    })?;
                    converted?;
                    self.started_ns = monotonic_ns();
                }
                match self.tracking.track(&image, seq, h.time_s, &mut self.frame) {
                    Ok(()) => {}
                    // An image of another size: skipped and counted, as an unreadable one.
                    Err(e @ (TrackerError::Size { .. } | TrackerError::Image(_))) => {
                        self.skip(seq, h.time_s, &e.to_string());
                    }
                    Err(e) => {
                        return self.fail(Ok(Failure::Camera(format!("frame {seq}: {e}"))), seq);
                    }
                }
            }
        }
        let header = Header::new(seq, h.header.capture_ns, source::TRACKER);
        let frame = &*self.frame;
        self.frames.send(|m| frame_to_msg(frame, header, m))?;
        // The start (the association, seconds) is no loop frame: the stage's histogram is
        // the tracking's.
        if !starting {
            work.end(begun);
        }
        self.tracked += 1;
        Ok(())
    }

    /// An unreadable image: an empty frame in its place (the tensor stage counts it).
    fn skip(&mut self, seq: u64, time_s: f64, reason: &str) {
        if self.skipped == 0 {
            tracing::warn!(seq, "image skipped: {reason} (further ones are counted)");
        }
        self.skipped += 1;
        self.frame.reset(seq, time_s);
    }
}

impl Service for Tracker {
    const NAME: &'static str = "tracker";

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let scenario = &ctx.scenario;
        let camera = Camera::new(&scenario.camera)?;
        let mut tracking = ImageTracking::new(scenario, camera)?;
        let node = ctx.node()?;
        // The teach image first: the run starts once every port is open, so the other ports
        // open only when the tracker can track.
        let failures = Publisher::<msgs::RunFailure>::new(&node)?;
        let target_images = ImageSubscriber::new(&node, TARGET_IMAGE)?;
        tracing::info!("waiting for the teach image on {}", TARGET_IMAGE.service);
        let mut taught = Ok(false);
        while !trifocal_runtime::domain::termination_requested() {
            let got = target_images.latest(|h, pixels| {
                let image = image_from_msg(h, pixels).map_err(|e| e.to_string())?;
                tracking.teach(&image).map_err(|e| e.to_string())
            })?;
            match got {
                Some(Ok(n)) => {
                    tracing::info!(keypoints = n, "taught from the target image");
                    taught = Ok(true);
                    break;
                }
                Some(Err(reason)) => {
                    taught = Err(reason);
                    break;
                }
                None => {
                    target_images
                        .listener()
                        .timed_wait(|_| {}, TEACH_POLL)
                        .map_err(|e| format!("waiting for the teach image failed: {e:?}"))?;
                }
            }
        }
        let mut tracker = Self {
            images: ImageSubscriber::new(&node, IMAGE)?,
            _target_images: target_images,
            run_dir: ctx.run_dir.clone(),
            taught: false,
            out: Outlet {
                frames: Publisher::new(&node)?,
                target: Publisher::new(&node)?,
                failures,
                tracking,
                frame: Box::new(FeatureFrame::new(0, 0.0)),
                ended: false,
                skipped: 0,
                started_ns: 0,
                stale: 0,
                tracked: 0,
            },
        };
        match taught {
            Ok(taught) => tracker.taught = taught,
            Err(reason) => tracker.out.fail(Err(reason), 0)?,
        }
        Ok(tracker)
    }

    fn listener(&self) -> &Listener<ipc::Service> {
        self.images.listener()
    }

    fn wake(&mut self, _: Wake, work: &mut Work) -> Result<(), ServiceError> {
        let out = &mut self.out;
        // History (the target view) for subscribers that connected since the last wake-up.
        out.target.update_connections()?;
        if !self.taught || out.ended {
            // Consume the wake-ups: nothing more will be tracked.
            self.images.latest(|_, _| ())?;
            return Ok(());
        }
        // The newest image: in lockstep the only one; in realtime older ones are dropped (the
        // frames' seq then has gaps, which the launcher counts).
        self.images
            .latest(|h, pixels| out.image(h, pixels, work))?
            .unwrap_or(Ok(()))
    }

    fn stop(&mut self, _: &mut Work) -> Result<(), ServiceError> {
        let out = &self.out;
        if out.skipped > 0 {
            tracing::warn!(skipped = out.skipped, "unreadable images were skipped");
        }
        tracing::info!(
            frames = out.tracked,
            stale = out.stale,
            "tracker stopping (stale: exposed during frame 0's association, dropped)"
        );
        if let (Some(dir), true) = (&self.run_dir, out.tracking.started()) {
            out.tracking.images().write(dir)?;
        }
        Ok(())
    }
}
