//! The feature tracker of the image path: what turns images into the identified features the
//! tensor needs.
//!
//! 1. **Teach** ([`ImageTracker::teach`]): SIFT keypoints of the target image; a keypoint's
//!    index is its teach id, the id every later observation of it carries.
//! 2. **Start** ([`ImageTracker::start`]): the initial image's keypoints are matched with the
//!    teach ones over the wide baseline and checked with one planar motion
//!    ([`crate::associate`]); the pairs kept (at most `max_tracks`, strongest teach
//!    keypoints first) start one track each at the initial keypoint, under the teach id.
//! 3. **Follow** ([`ImageTracker::track`]): every later frame, each track is aligned with its
//!    template from the initial image ([`crate::track`]: no drift from chaining frames).
//!
//! Wrong associations that survive the check are expected (a few per cent): the tensor stage
//! estimates robustly on image runs.

use glam::DVec2;
use thiserror::Error;
use trifocal_geometry::camera::Camera;

use crate::associate::{AssociateError, VerifySettings, associate};
use crate::detect::{DetectError, Detector, Features, Resolution};
use crate::image::{ImageError, ImageView};
use crate::track::{FeatureTracker, TrackError, TrackSettings};

/// How the tracker detects, associates and follows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerSettings {
    /// Where SIFT's scale space starts: [`Resolution::Double`] finds ~3x the keypoints (the
    /// association's figures in the README), at ~4x the cost, once per run.
    pub resolution: Resolution,
    /// Lowe's ratio test of the descriptor matching.
    pub ratio: f32,
    /// Inlier threshold of the planar check, px (at the camera's focal length).
    pub threshold_px: f64,
    /// Most tracks (the capacity of a feature frame).
    pub max_tracks: usize,
    /// Fewest associated features a start needs.
    pub min_shared: usize,
    /// Seed of the check's sampling.
    pub seed: u64,
    pub track: TrackSettings,
}

impl Default for TrackerSettings {
    fn default() -> Self {
        Self {
            resolution: Resolution::Double,
            ratio: 0.8,
            threshold_px: 1.5,
            max_tracks: 256,
            min_shared: 12,
            seed: 1,
            track: TrackSettings::default(),
        }
    }
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum TrackerError {
    #[error(transparent)]
    Image(#[from] ImageError),
    #[error(transparent)]
    Detect(#[from] DetectError),
    #[error(transparent)]
    Track(#[from] TrackError),
    #[error(
        "the teach image has {got} keypoints, at least {need} are needed (a flat, black, \
         saturated or very blurred image?)"
    )]
    TeachTooPoor { got: usize, need: usize },
    #[error("no teach image yet")]
    NotTaught,
    #[error("the initial image cannot be associated with the teach image: {0}")]
    Association(AssociateError),
    #[error(
        "the initial image shares only {got} features with the teach image ({candidates} \
         candidate matches, {keypoints} keypoints), at least {need} are needed: is the start \
         too far from the target, or the scene too different?"
    )]
    TooFewShared {
        got: usize,
        need: usize,
        candidates: usize,
        keypoints: usize,
    },
    #[error("frame of {got:?}, the tracker follows images of {want:?}")]
    Size { got: (u32, u32), want: (u32, u32) },
}

/// What the start found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartReport {
    /// Keypoints of the initial image.
    pub keypoints: usize,
    /// Descriptor matches with the teach image before the planar check.
    pub candidates: usize,
    /// Matches the planar check kept.
    pub verified: usize,
    /// Tracks started (at most `max_tracks` of the verified).
    pub tracks: usize,
}

/// Teach, start, follow.
pub struct ImageTracker {
    camera: Camera,
    settings: TrackerSettings,
    detector: Detector,
    teach: Option<Features>,
    tracks: FeatureTracker,
    /// The teach ids tracked, in start order.
    ids: Vec<u32>,
}

impl ImageTracker {
    pub fn new(camera: Camera, settings: TrackerSettings) -> Result<Self, TrackerError> {
        Ok(Self {
            camera,
            settings,
            detector: Detector::new(settings.resolution),
            teach: None,
            tracks: FeatureTracker::new(settings.track)?,
            ids: Vec::new(),
        })
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    fn expect_size(&self, image: &ImageView<'_>) -> Result<(), TrackerError> {
        let want = (self.camera.width(), self.camera.height());
        let got = (image.width(), image.height());
        if got != want {
            return Err(TrackerError::Size { got, want });
        }
        Ok(())
    }

    /// Detects the teach keypoints in the target image; returns how many.
    pub fn teach(&mut self, image: &ImageView<'_>) -> Result<usize, TrackerError> {
        self.expect_size(image)?;
        let features = self.detector.detect(image)?;
        if features.len() < self.settings.min_shared {
            return Err(TrackerError::TeachTooPoor {
                got: features.len(),
                need: self.settings.min_shared,
            });
        }
        let n = features.len();
        self.teach = Some(features);
        Ok(n)
    }

    /// The teach keypoints and descriptors.
    pub fn teach_features(&self) -> Option<&Features> {
        self.teach.as_ref()
    }

    /// Associates the initial image with the teach image and starts the tracks there.
    pub fn start(&mut self, image: &ImageView<'_>) -> Result<StartReport, TrackerError> {
        self.expect_size(image)?;
        let teach = self.teach.as_ref().ok_or(TrackerError::NotTaught)?;
        let initial = self.detector.detect(image)?;
        let verify = VerifySettings::for_focal(
            self.camera.f_px(),
            self.settings.threshold_px,
            self.settings.seed,
        );
        let too_few = |got, candidates| TrackerError::TooFewShared {
            got,
            need: self.settings.min_shared,
            candidates,
            keypoints: initial.len(),
        };
        let association =
            match associate(&self.camera, teach, &initial, self.settings.ratio, &verify) {
                Ok(a) => a,
                Err(AssociateError::TooFewMatches { got, .. }) => return Err(too_few(0, got)),
                Err(e) => return Err(TrackerError::Association(e)),
            };
        if association.pairs.len() < self.settings.min_shared {
            return Err(too_few(association.pairs.len(), association.candidates));
        }
        // The strongest teach keypoints first: they are the likeliest to be seen again.
        let mut pairs = association.pairs.clone();
        pairs.sort_by(|a, b| {
            teach.keypoints[b.0]
                .response
                .total_cmp(&teach.keypoints[a.0].response)
        });
        pairs.truncate(self.settings.max_tracks);
        self.ids = pairs.iter().map(|&(t, _)| t as u32).collect();
        let started = self.tracks.start(
            image,
            pairs
                .iter()
                .map(|&(t, i)| (t as u32, initial.keypoints[i].pixel)),
        )?;
        Ok(StartReport {
            keypoints: initial.len(),
            candidates: association.candidates,
            verified: association.pairs.len(),
            tracks: started,
        })
    }

    /// The teach keypoints of the started tracks: `(teach id, pixel in the target image)`.
    pub fn target_features(&self) -> impl Iterator<Item = (u32, DVec2)> + '_ {
        let teach = self.teach.as_ref();
        self.ids
            .iter()
            .filter_map(move |&id| teach.map(|t| (id, t.keypoints[id as usize].pixel)))
    }

    /// Follows the tracks into the next frame; returns how many are live.
    pub fn track(&mut self, image: &ImageView<'_>) -> Result<usize, TrackerError> {
        self.expect_size(image)?;
        Ok(self.tracks.track(image)?)
    }

    /// The live tracks after the last frame: `(teach id, pixel)`.
    pub fn features(&self) -> impl Iterator<Item = (u32, DVec2)> + '_ {
        self.tracks.live().map(|t| (t.id, t.pixel))
    }

    /// The tracks themselves (live and lost), for their state and statistics.
    pub fn tracks(&self) -> &FeatureTracker {
        &self.tracks
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Image;
    use crate::render::{Renderer, SensorSettings, World, WorldSettings};
    use trifocal_geometry::camera::Calibration;
    use trifocal_geometry::tensor::PlanarPose;

    fn camera() -> Camera {
        Camera::new(&Calibration::paper_hypercatadioptric()).unwrap()
    }

    fn filled(value: u8) -> Image {
        let mut image = Image::new(800, 600).unwrap();
        let mut view = image.view_mut();
        for j in 0..600 {
            view.row_mut(j).fill(value);
        }
        image
    }

    fn native() -> TrackerSettings {
        TrackerSettings {
            resolution: Resolution::Native,
            ..TrackerSettings::default()
        }
    }

    #[test]
    fn a_black_or_saturated_teach_image_is_refused() {
        for value in [0, 255] {
            let mut t = ImageTracker::new(camera(), native()).unwrap();
            let e = t.teach(&filled(value).view()).unwrap_err();
            assert!(
                matches!(e, TrackerError::TeachTooPoor { got: 0, .. }),
                "{e}"
            );
            assert!(e.to_string().contains("at least 12"), "{e}");
        }
    }

    #[test]
    fn images_of_another_size_are_refused() {
        let mut t = ImageTracker::new(camera(), native()).unwrap();
        let small = Image::new(640, 480).unwrap();
        let e = t.teach(&small.view()).unwrap_err();
        assert_eq!(
            e,
            TrackerError::Size {
                got: (640, 480),
                want: (800, 600)
            }
        );
        assert!(matches!(
            t.start(&filled(128).view()),
            Err(TrackerError::NotTaught)
        ));
    }

    /// A rendered teach image, then a black initial image, then a real start whose frames go
    /// black for one frame: too few shared features is an error; a flat frame leaves the
    /// tracks as they were.
    #[test]
    fn a_black_initial_image_shares_nothing_and_a_black_frame_is_waited_out() {
        let world = World::new(&WorldSettings::default(), 1).unwrap();
        let mut renderer = Renderer::new(camera(), SensorSettings::default(), 1).unwrap();
        let mut image = Image::new(800, 600).unwrap();
        renderer
            .render(&world, PlanarPose::default(), 0, &mut image.view_mut())
            .unwrap();
        let mut t = ImageTracker::new(camera(), native()).unwrap();
        assert!(t.teach(&image.view()).unwrap() > 100);
        match t.start(&filled(0).view()) {
            Err(TrackerError::TooFewShared {
                got: 0, need: 12, ..
            }) => {}
            other => panic!("{other:?}"),
        }
        // Two metres behind the target: plenty shared.
        let start = PlanarPose::new(0.0, -2.0, 0.0);
        renderer
            .render(&world, start, 1, &mut image.view_mut())
            .unwrap();
        let initial = image.clone();
        let report = t.start(&initial.view()).unwrap();
        assert!(report.tracks >= 12, "{report:?}");
        let before: Vec<(u32, DVec2)> = t.features().collect();
        for value in [0, 255] {
            match t.track(&filled(value).view()) {
                Err(TrackerError::Track(TrackError::FlatImage { .. })) => {}
                other => panic!("{other:?}"),
            }
            assert_eq!(t.features().collect::<Vec<_>>(), before);
        }
        assert_eq!(t.track(&initial.view()).unwrap(), before.len());
    }
}
