//! The image camera stage (`camera.output = "images"`): the scenario's world (`[world]`)
//! rendered through the camera model (`[camera]`, `[render]`), and the tracker that turns the
//! images into identified features (teach ids, pixels, bearings), the same feature frames the
//! ideal synthetic camera produces. The ground truth the renderer knows is never used here.

use glam::DVec2;
use thiserror::Error;
use trifocal_geometry::camera::Camera;
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::image::Image;
use trifocal_vision::render::{RenderError, Renderer, World};
use trifocal_vision::track::TrackError;
use trifocal_vision::tracker::{ImageTracker, StartReport, TrackerError, TrackerSettings};

use crate::frame::{Feature, FeatureFrame, MAX_FEATURES};
use crate::scenario::{Faults, Scenario};

/// The noise frame of the teach image (any number no run frame takes).
const TEACH_FRAME: u64 = u64::MAX;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ImageCameraError {
    #[error("render: {0}")]
    Render(#[from] RenderError),
    #[error("tracker: {0}")]
    Tracker(#[from] TrackerError),
}

/// The images a run keeps (the run directory's PNG files).
#[derive(Clone, Debug)]
pub struct RenderedImages {
    /// The teach image at the target.
    pub target: Image,
    /// Frame 0, at the start.
    pub initial: Image,
    /// The last frame rendered.
    pub last: Image,
    /// The features of the target view, of frame 0 and of the last frame.
    pub target_features: Vec<Feature>,
    pub initial_features: Vec<Feature>,
    pub last_features: Vec<Feature>,
}

impl RenderedImages {
    /// The run directory's `image_target.png`, `image_initial.png` and `image_last.png`, and
    /// `tracks_initial.png` and `tracks_last.png`: the initial and last frames with their
    /// tracked features (blue dots) and the target view's (red rings). At the end of a run that
    /// converged, each dot sits in its ring.
    pub fn write(&self, dir: &std::path::Path) -> Result<(), String> {
        for (file, image) in [
            ("image_target.png", &self.target),
            ("image_initial.png", &self.initial),
            ("image_last.png", &self.last),
        ] {
            let path = dir.join(file);
            trifocal_vision::png::write_png(&image.view(), &path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        use trifocal_vision::png::{Mark, Shape, write_png_with_marks};
        let marks = |features: &[Feature]| -> Vec<Mark> {
            self.target_features
                .iter()
                .map(|f| Mark {
                    pixel: f.pixel,
                    colour: [220, 40, 40],
                    shape: Shape::Ring,
                })
                .chain(features.iter().map(|f| Mark {
                    pixel: f.pixel,
                    colour: [40, 90, 255],
                    shape: Shape::Dot,
                }))
                .collect()
        };
        for (file, image, features) in [
            ("tracks_initial.png", &self.initial, &self.initial_features),
            ("tracks_last.png", &self.last, &self.last_features),
        ] {
            let path = dir.join(file);
            write_png_with_marks(&image.view(), &marks(features), &path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        Ok(())
    }
}

/// Renders and tracks.
pub struct ImageCamera {
    world: World,
    renderer: Renderer,
    tracker: ImageTracker,
    start: PlanarPose,
    faults: Faults,
    images: RenderedImages,
}

impl ImageCamera {
    /// The world and renderer of a (validated) scenario: generating the world's textures
    /// takes about a second.
    pub fn new(scenario: &Scenario, camera: Camera) -> Result<Self, ImageCameraError> {
        let world = World::new(&scenario.world.settings(), scenario.seed)?;
        let renderer = Renderer::new(camera, scenario.render.settings(), scenario.seed)?;
        let settings = TrackerSettings {
            seed: scenario.seed,
            ..TrackerSettings::default()
        };
        let blank = || Image::new(camera.width(), camera.height());
        Ok(Self {
            world,
            renderer,
            tracker: ImageTracker::new(camera, settings)?,
            start: scenario.start_pose(),
            faults: scenario.faults.clone(),
            images: RenderedImages {
                target: blank().map_err(RenderError::from)?,
                initial: blank().map_err(RenderError::from)?,
                last: blank().map_err(RenderError::from)?,
                target_features: Vec::with_capacity(MAX_FEATURES),
                initial_features: Vec::with_capacity(MAX_FEATURES),
                last_features: Vec::with_capacity(MAX_FEATURES),
            },
        })
    }

    pub fn camera(&self) -> &Camera {
        self.renderer.camera()
    }

    /// The teach image at the target, then the initial image at the start, associated: the
    /// target view p'' into `frame` (the teach keypoints that start a track, under their teach
    /// ids). The initial image is frame 0's.
    pub fn render_target(
        &mut self,
        frame: &mut FeatureFrame,
    ) -> Result<StartReport, ImageCameraError> {
        let images = &mut self.images;
        self.renderer.render(
            &self.world,
            PlanarPose::default(),
            TEACH_FRAME,
            &mut images.target.view_mut(),
        )?;
        self.tracker.teach(&images.target.view())?;
        self.renderer
            .render(&self.world, self.start, 0, &mut images.initial.view_mut())?;
        let report = self.tracker.start(&images.initial.view())?;
        frame.reset(0, 0.0);
        let camera = *self.renderer.camera();
        fill(frame, &camera, self.tracker.target_features());
        self.images.target_features = frame.features().to_vec();
        Ok(report)
    }

    /// Renders the view from `pose` as frame `seq` and tracks the features into `frame`
    /// (reset to `seq`, `time_s`), with the scenario's injected faults for that frame.
    pub fn render(
        &mut self,
        pose: PlanarPose,
        seq: u64,
        time_s: f64,
        frame: &mut FeatureFrame,
    ) -> Result<(), ImageCameraError> {
        frame.reset(seq, time_s);
        let last = &mut self.images.last;
        self.renderer
            .render(&self.world, pose, seq, &mut last.view_mut())?;
        match self.tracker.track(&last.view()) {
            Ok(_) => {
                let camera = *self.renderer.camera();
                fill(frame, &camera, self.tracker.features());
            }
            // Nothing to see in this frame (black, saturated): an empty frame, which the
            // tensor stage counts and skips; the tracks wait for the next one.
            Err(TrackerError::Track(TrackError::FlatImage { .. })) => {}
            Err(e) => return Err(e.into()),
        }
        self.faults.apply(seq, time_s, frame);
        let kept = &mut self.images;
        if seq == 0 {
            kept.initial_features.clear();
            kept.initial_features.extend_from_slice(frame.features());
        }
        // Within the capacity reserved: no allocation per frame.
        kept.last_features.clear();
        kept.last_features.extend_from_slice(frame.features());
        Ok(())
    }

    /// The teach, initial and last images.
    pub fn images(&self) -> &RenderedImages {
        &self.images
    }
}

/// Appends `(id, pixel)` features with their bearings; pixels the model cannot lift are left
/// out (the frame holds at most its capacity).
fn fill(frame: &mut FeatureFrame, camera: &Camera, features: impl Iterator<Item = (u32, DVec2)>) {
    for (id, pixel) in features {
        if let Some(bearing) = camera.lift(pixel) {
            frame.push(Feature {
                track_id: id,
                pixel,
                bearing,
            });
        }
    }
}
