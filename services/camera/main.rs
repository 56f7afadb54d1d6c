//! `trifocal-camera`, the synthetic camera: the scenario's scene through its camera model,
//! seen from the plant's ground-truth pose: ideal features (`camera.output = "features"`), or
//! the rendered world as images for the tracker (`"images"`). The camera harness publishes the
//! target view (or image) once, then one frame per plant step (lockstep) or per tick of
//! `timing.period_s` (realtime), as docs/CONTRACT.md asks of any camera process.

use std::process::ExitCode;

use trifocal_geometry::camera::Camera;
use trifocal_msgs::source;
use trifocal_pipeline::camera::SyntheticCamera;
use trifocal_pipeline::image_camera::ImageCamera;
use trifocal_pipeline::scenario::CameraOutput;
use trifocal_runtime::camera::{CameraService, Exposure, FrameSource, Shot, SourceOutput};
use trifocal_runtime::service::{self, ServiceContext, ServiceError};

/// Counts heap allocations, to prove the steady state makes none (`steady_<service>.txt`).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn main() -> ExitCode {
    service::main::<CameraService<Synthetic>>()
}

/// The in-process runner's cameras: the same frames, the same images.
enum Synthetic {
    Features(Box<SyntheticCamera>),
    Images(Box<ImageCamera>),
}

/// A shot of the other kind than the source's output: the harness's bug, not the user's.
fn wrong_shot() -> ServiceError {
    "internal: the camera harness asked for a shot of the other kind".into()
}

impl FrameSource for Synthetic {
    const NAME: &'static str = "camera";
    const SOURCE: u32 = source::SYNTHETIC_CAMERA;

    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let scenario = &ctx.scenario;
        let camera = Camera::new(&scenario.camera)?;
        Ok(match scenario.camera.output {
            CameraOutput::Features => {
                Self::Features(Box::new(SyntheticCamera::new(scenario, camera)))
            }
            CameraOutput::Images => Self::Images(Box::new(ImageCamera::new(scenario, camera)?)),
        })
    }

    fn output(&self) -> SourceOutput {
        match self {
            Self::Features(_) => SourceOutput::Features,
            Self::Images(c) => SourceOutput::Images {
                width: c.camera().width(),
                height: c.camera().height(),
            },
        }
    }

    fn frames(&self) -> Option<u64> {
        match self {
            Self::Features(_) => None,
            Self::Images(c) => c.frames(),
        }
    }

    fn target(&mut self, shot: Shot<'_>) -> Result<(), ServiceError> {
        match (self, shot) {
            (Self::Features(c), Shot::Features(view)) => c.render_target(view),
            (Self::Images(c), Shot::Image(mut image)) => c.render_target(&mut image)?,
            _ => return Err(wrong_shot()),
        }
        Ok(())
    }

    fn capture(&mut self, e: &Exposure, shot: Shot<'_>) -> Result<(), ServiceError> {
        match (self, shot) {
            (Self::Features(c), Shot::Features(frame)) => c.render(e.pose, e.seq, e.time_s, frame),
            (Self::Images(c), Shot::Image(mut image)) => {
                c.render(e.pose, e.seq, e.time_s, &mut image)?
            }
            _ => return Err(wrong_shot()),
        }
        Ok(())
    }
}
