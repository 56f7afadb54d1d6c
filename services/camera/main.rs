//! `trifocal-camera`, the synthetic camera: the scenario's scene through its camera model (ideal
//! features, or with `camera.output = "images"` rendered images and the tracker),
//! seen from the plant's ground-truth pose. The camera harness publishes the target view once,
//! then one `FeatureFrame` per plant step (lockstep) or per tick of `timing.period_s`
//! (realtime), as docs/CONTRACT.md asks of any camera process.

use std::process::ExitCode;

use trifocal_geometry::camera::Camera;
use trifocal_msgs::source;
use trifocal_pipeline::frame::FeatureFrame;
use trifocal_pipeline::runner::CameraStage;
use trifocal_runtime::camera::{CameraService, Exposure, FrameSource};
use trifocal_runtime::service::{self, ServiceContext, ServiceError};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main::<CameraService<Synthetic>>()
}

/// The in-process runner's camera stage, in either mode: the same frames.
struct Synthetic(CameraStage);

impl FrameSource for Synthetic {
    const NAME: &'static str = "camera";
    const SOURCE: u32 = source::SYNTHETIC_CAMERA;

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let scenario = &ctx.scenario;
        Ok(Self(CameraStage::new(
            scenario,
            Camera::new(&scenario.camera)?,
        )?))
    }

    fn target_view(&mut self, view: &mut FeatureFrame) -> Result<(), ServiceError> {
        Ok(self.0.render_target(view)?)
    }

    fn capture(&mut self, e: &Exposure, frame: &mut FeatureFrame) -> Result<(), ServiceError> {
        Ok(self.0.render(e.pose, e.seq, e.time_s, frame)?)
    }

    fn stop(&mut self, run_dir: Option<&std::path::Path>) -> Result<(), ServiceError> {
        if let (Some(dir), Some(images)) = (run_dir, self.0.images()) {
            images.write(dir)?;
        }
        Ok(())
    }
}
