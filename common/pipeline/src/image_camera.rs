//! The image camera (`camera.output = "images"`): the scenario's world (`[world]`) rendered
//! through the camera model (`[camera]`, `[render]`): the teach image at the target, then one
//! image per frame from the robot's pose. What turns the images into features is
//! [`crate::image_tracking`], in the same process (the in-process runner) or in the tracker
//! process (a multi-process run). The ground truth the renderer knows is never used there.

use trifocal_geometry::camera::Camera;
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::image::ImageViewMut;
use trifocal_vision::render::{RenderError, Renderer, World};

use crate::scenario::Scenario;

/// The noise frame of the teach image (any number no run frame takes).
const TEACH_FRAME: u64 = u64::MAX;

/// Renders the scenario's world.
pub struct ImageCamera {
    world: World,
    renderer: Renderer,
    start: PlanarPose,
}

impl ImageCamera {
    /// The world and renderer of a (validated) scenario: generating the world's textures
    /// takes about a second.
    pub fn new(scenario: &Scenario, camera: Camera) -> Result<Self, RenderError> {
        Ok(Self {
            world: World::new(&scenario.world.settings(), scenario.seed)?,
            renderer: Renderer::new(camera, scenario.render.settings(), scenario.seed)?,
            start: scenario.start_pose(),
        })
    }

    pub fn camera(&self) -> &Camera {
        self.renderer.camera()
    }

    /// The teach image p'': the view from the target pose.
    pub fn render_target(&mut self, image: &mut ImageViewMut<'_>) -> Result<(), RenderError> {
        self.renderer
            .render(&self.world, PlanarPose::default(), TEACH_FRAME, image)
    }

    /// The initial image: frame 0, at the placement.
    pub fn render_initial(&mut self, image: &mut ImageViewMut<'_>) -> Result<(), RenderError> {
        self.render(self.start, 0, image)
    }

    /// Frame `seq`, seen from `pose` (its sensor noise is the frame's).
    pub fn render(
        &mut self,
        pose: PlanarPose,
        seq: u64,
        image: &mut ImageViewMut<'_>,
    ) -> Result<(), RenderError> {
        self.renderer.render(&self.world, pose, seq, image)
    }
}
