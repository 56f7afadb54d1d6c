//! The tracking stage of the image path: images in, the identified features the tensor needs
//! out (teach ids, pixels, bearings), the same feature frames the ideal synthetic camera
//! produces. The in-process runner and the tracker process (`trifocal-tracker`) both run it:
//! teach from the target image, start on frame 0 (associate it with the teach image: the
//! target view), then follow every frame.

use glam::DVec2;
use trifocal_geometry::camera::Camera;
use trifocal_vision::image::{Image, ImageView};
use trifocal_vision::track::TrackError;
use trifocal_vision::tracker::{ImageTracker, StartReport, TrackerError, TrackerSettings};

use crate::frame::{Feature, FeatureFrame, MAX_FEATURES};
use crate::scenario::{Faults, Scenario};

/// The images a run keeps (the run directory's PNG files) and the features over them.
#[derive(Clone, Debug)]
pub struct TrackedImages {
    /// The teach image at the target.
    pub target: Image,
    /// Frame 0, at the start.
    pub initial: Image,
    /// The last frame tracked.
    pub last: Image,
    /// The features of the target view, of frame 0 and of the last frame.
    pub target_features: Vec<Feature>,
    pub initial_features: Vec<Feature>,
    pub last_features: Vec<Feature>,
}

impl TrackedImages {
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

/// Teaches, starts and tracks; keeps the images a run leaves behind.
pub struct ImageTracking {
    tracker: ImageTracker,
    faults: Faults,
    started: bool,
    images: TrackedImages,
}

impl ImageTracking {
    /// The tracker of a (validated) scenario's camera.
    pub fn new(scenario: &Scenario, camera: Camera) -> Result<Self, TrackerError> {
        let settings = TrackerSettings {
            seed: scenario.seed,
            ..TrackerSettings::default()
        };
        let blank = || Image::new(camera.width(), camera.height());
        Ok(Self {
            tracker: ImageTracker::new(camera, settings)?,
            faults: scenario.faults.clone(),
            started: false,
            images: TrackedImages {
                target: blank()?,
                initial: blank()?,
                last: blank()?,
                target_features: Vec::with_capacity(MAX_FEATURES),
                initial_features: Vec::with_capacity(MAX_FEATURES),
                last_features: Vec::with_capacity(MAX_FEATURES),
            },
        })
    }

    pub fn camera(&self) -> &Camera {
        self.tracker.camera()
    }

    /// Detects the teach features in the target image; returns how many.
    pub fn teach(&mut self, target: &ImageView<'_>) -> Result<usize, TrackerError> {
        let n = self.tracker.teach(target)?;
        copy(target, &mut self.images.target);
        Ok(n)
    }

    /// Whether [`ImageTracking::start`] has succeeded.
    pub fn started(&self) -> bool {
        self.started
    }

    /// Associates frame 0 with the teach image and starts the tracks there: the target view p''
    /// into `view` (the teach features that start a track, under their teach ids).
    pub fn start(
        &mut self,
        initial: &ImageView<'_>,
        view: &mut FeatureFrame,
    ) -> Result<StartReport, TrackerError> {
        let report = self.tracker.start(initial)?;
        copy(initial, &mut self.images.initial);
        view.reset(0, 0.0);
        let camera = *self.tracker.camera();
        fill(view, &camera, self.tracker.target_features());
        self.images.target_features.clear();
        self.images
            .target_features
            .extend_from_slice(view.features());
        self.started = true;
        Ok(report)
    }

    /// Tracks the features of frame `seq` into `frame` (reset to `seq`, `time_s`), with the
    /// scenario's injected faults for that frame. A flat image (black, saturated) gives an empty
    /// frame, which the tensor stage counts and skips; the tracks wait for the next one.
    pub fn track(
        &mut self,
        image: &ImageView<'_>,
        seq: u64,
        time_s: f64,
        frame: &mut FeatureFrame,
    ) -> Result<(), TrackerError> {
        frame.reset(seq, time_s);
        match self.tracker.track(image) {
            Ok(_) => {
                let camera = *self.tracker.camera();
                fill(frame, &camera, self.tracker.features());
            }
            Err(TrackerError::Track(TrackError::FlatImage { .. })) => {}
            Err(e) => return Err(e),
        }
        self.faults.apply(seq, time_s, frame);
        let kept = &mut self.images;
        copy(image, &mut kept.last);
        if seq == 0 {
            kept.initial_features.clear();
            kept.initial_features.extend_from_slice(frame.features());
        }
        // Within the capacity reserved: no allocation per frame.
        kept.last_features.clear();
        kept.last_features.extend_from_slice(frame.features());
        Ok(())
    }

    /// The teach, initial and last images, and their features.
    pub fn images(&self) -> &TrackedImages {
        &self.images
    }
}

/// `from` into `to`. The sizes are the tracker's: it has refused any other.
fn copy(from: &ImageView<'_>, to: &mut Image) {
    crate::image_camera::copy_rows(from, &mut to.view_mut());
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
