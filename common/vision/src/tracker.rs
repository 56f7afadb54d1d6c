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
//! 4. **Recover** (in [`ImageTracker::track`], see [`RecoverSettings`]): as the robot nears
//!    the target its view becomes the teach image's, where the initial image's templates fit
//!    less and less (a perspective camera sees the scene ~2x larger at the end) and tracks end.
//!    Each track not yet anchored in the teach image is tried there every few frames: its
//!    teach keypoint's template, aligned where the live tracks around it in the teach image
//!    say it is now. A lost track comes back under its teach id; a live one sheds the error
//!    its re-anchorings kept, and measures from then on where the teach keypoint is, the very
//!    point of the target view.
//!
//! Wrong associations that survive the check are expected (a few per cent): the tensor stage
//! estimates robustly on image runs.

use glam::DVec2;
use thiserror::Error;
use trifocal_geometry::camera::Camera;

use crate::associate::{AssociateError, VerifySettings, associate};
use crate::detect::{DetectError, Detector, Features, Resolution};
use crate::image::{ImageError, ImageView};
use crate::track::{FeatureTracker, Lost, TrackError, TrackSettings, TrackState, scale_within};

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
    pub recover: RecoverSettings,
}

/// How tracks are taken back from the teach image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecoverSettings {
    /// Each track is tried once every this many frames (a share of the tracks every frame,
    /// so the cost is even); 0 never recovers.
    pub every_frames: u32,
    /// The live tracks nearest in the teach image that predict where a track is now (an
    /// affine map of teach pixels to the frame's, by least squares).
    pub neighbours: usize,
    /// The prediction is used only where that map fits its neighbours within this RMS, px:
    /// not across a depth discontinuity, where it does not hold.
    pub max_fit_px: f64,
    /// How far from the prediction a lost track may be found, px.
    pub max_offset_lost_px: f64,
    /// How far from where it is a live track may move when anchored in the teach image, px:
    /// the error its earlier anchors kept, not another point.
    pub max_offset_live_px: f64,
}

impl Default for RecoverSettings {
    fn default() -> Self {
        Self {
            every_frames: 5,
            neighbours: 8,
            max_fit_px: 2.0,
            max_offset_lost_px: 3.0,
            max_offset_live_px: 1.5,
        }
    }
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
            recover: RecoverSettings::default(),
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

/// The smallest standard deviation, px, of the neighbours of [`local_affine`] across their
/// main direction.
const MIN_SPREAD_PX: f64 = 3.0;

/// The affine map `[a11, a12, tx, a21, a22, ty]` of teach pixels to the frame's that the
/// `neighbours` anchors `(teach pixel, pixel)` nearest to `at` in the teach image give (least
/// squares), or `None` where there are too few, they lie along a line, or it does not fit them
/// within `max_fit_px`.
/// An anchor at `at` itself (the track being tried) is left out.
fn local_affine(
    anchors: &[(DVec2, DVec2)],
    nearest: &mut Vec<(f64, usize)>,
    at: DVec2,
    r: &RecoverSettings,
) -> Option<[f64; 6]> {
    nearest.clear();
    nearest.extend(
        anchors
            .iter()
            .enumerate()
            .map(|(i, (t, _))| (t.distance_squared(at), i))
            .filter(|&(d, _)| d > 0.0),
    );
    let k = r.neighbours.max(3);
    if nearest.len() < k {
        return None;
    }
    nearest.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    nearest.truncate(k);
    // Neighbours along a line (an edge of a block) fit any tilt across it: the map would
    // extrapolate blindly there. Their spread must be at least MIN_SPREAD_PX either way.
    let mean = nearest.iter().map(|&(_, i)| anchors[i].0).sum::<DVec2>() / k as f64;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for &(_, i) in nearest.iter() {
        let d = anchors[i].0 - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let (sxx, sxy, syy) = (sxx / k as f64, sxy / k as f64, syy / k as f64);
    let smallest = 0.5 * (sxx + syy - ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt());
    if !(smallest >= MIN_SPREAD_PX * MIN_SPREAD_PX) {
        return None;
    }
    // Centred on `at` for conditioning: x' = A (x - at) + c.
    let mut normal = nalgebra::Matrix3::<f64>::zeros();
    let mut rhs_x = nalgebra::Vector3::<f64>::zeros();
    let mut rhs_y = nalgebra::Vector3::<f64>::zeros();
    for &(_, i) in nearest.iter() {
        let (t, p) = anchors[i];
        let row = nalgebra::Vector3::new(t.x - at.x, t.y - at.y, 1.0);
        normal += row * row.transpose();
        rhs_x += row * p.x;
        rhs_y += row * p.y;
    }
    let inverse = normal.try_inverse()?;
    let (mx, my) = (inverse * rhs_x, inverse * rhs_y);
    let squared: f64 = nearest
        .iter()
        .map(|&(_, i)| {
            let (t, p) = anchors[i];
            let d = t - at;
            let fit = DVec2::new(
                mx[0] * d.x + mx[1] * d.y + mx[2],
                my[0] * d.x + my[1] * d.y + my[2],
            );
            fit.distance_squared(p)
        })
        .sum();
    if !((squared / k as f64).sqrt() <= r.max_fit_px) {
        return None;
    }
    Some([
        mx[0],
        mx[1],
        mx[2] - mx[0] * at.x - mx[1] * at.y,
        my[0],
        my[1],
        my[2] - my[0] * at.x - my[1] * at.y,
    ])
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
    /// Frames tracked since the start.
    frames: u64,
    /// Tracks taken back from the teach image since the start, lost ones and live ones.
    recovered: Recovered,
    /// Buffers of the recovery: live tracks (teach pixel, pixel), distances, candidates.
    anchors: Vec<(DVec2, DVec2)>,
    nearest: Vec<(f64, usize)>,
    candidates: Vec<Candidate>,
}

/// How many tracks [`ImageTracker::track`] took back from the teach image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Recovered {
    /// Tracks that had ended and live again.
    pub lost: u64,
    /// Live tracks anchored in the teach image instead of an earlier frame.
    pub live: u64,
}

/// One recovery attempt.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    id: u32,
    teach_pixel: DVec2,
    predicted: DVec2,
    linear: [f32; 4],
    live: bool,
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
            frames: 0,
            recovered: Recovered::default(),
            anchors: Vec::new(),
            nearest: Vec::new(),
            candidates: Vec::new(),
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
        self.tracks.set_reference(image)?;
        self.teach = Some(features);
        // Tracks started against another teach image carry that one's ids: a new start is
        // needed.
        self.ids.clear();
        self.tracks.clear();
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
        self.frames = 0;
        self.recovered = Recovered::default();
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

    /// Follows the tracks into the next frame, then tries a share of them in the teach image
    /// ([`RecoverSettings`]); returns how many are live.
    pub fn track(&mut self, image: &ImageView<'_>) -> Result<usize, TrackerError> {
        self.expect_size(image)?;
        self.tracks.track(image)?;
        self.frames += 1;
        self.recover()?;
        Ok(self.tracks.live().count())
    }

    /// How many tracks were taken back from the teach image since the start.
    pub fn recovered(&self) -> Recovered {
        self.recovered
    }

    fn recover(&mut self) -> Result<(), TrackerError> {
        let r = self.settings.recover;
        let Some(teach) = self.teach.as_ref() else {
            return Ok(());
        };
        if r.every_frames == 0 {
            return Ok(());
        }
        let every = u64::from(r.every_frames);
        // Every id is a teach keypoint's index (`start`); `get` all the same.
        let teach_pixel = |id: u32| teach.keypoints.get(id as usize).map(|k| k.pixel);
        self.anchors.clear();
        self.anchors.extend(
            self.tracks
                .live()
                .filter_map(|t| Some((teach_pixel(t.id)?, t.pixel))),
        );
        self.candidates.clear();
        for (k, track) in self.tracks.tracks().iter().enumerate() {
            let skip = k as u64 % every != self.frames % every
                || (track.is_live() && track.in_reference)
                || track.state == TrackState::Lost(Lost::Rejected);
            if skip {
                continue;
            }
            let Some(at) = teach_pixel(track.id) else {
                continue;
            };
            let Some(map) = local_affine(&self.anchors, &mut self.nearest, at, &r) else {
                continue;
            };
            let linear = [map[0] as f32, map[1] as f32, map[3] as f32, map[4] as f32];
            // Far from the target the teach image's scale is not the frame's: no template of
            // it would align.
            if !scale_within(linear, self.settings.track.max_scale_change) {
                continue;
            }
            let predicted = DVec2::new(
                map[0] * at.x + map[1] * at.y + map[2],
                map[3] * at.x + map[4] * at.y + map[5],
            );
            self.candidates.push(Candidate {
                id: track.id,
                teach_pixel: at,
                predicted: if track.is_live() {
                    track.pixel
                } else {
                    predicted
                },
                linear,
                live: track.is_live(),
            });
        }
        for c in &self.candidates {
            let max_offset = if c.live {
                r.max_offset_live_px
            } else {
                r.max_offset_lost_px
            };
            if self
                .tracks
                .recover(c.id, c.teach_pixel, c.predicted, c.linear, max_offset)?
            {
                if c.live {
                    self.recovered.live += 1;
                } else {
                    self.recovered.lost += 1;
                }
            }
        }
        Ok(())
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

    /// An exact affine map of teach pixels is found from the neighbours; a neighbourhood that
    /// straddles a depth step (half the points moved 5 px more) or has too few points is not
    /// used.
    #[test]
    fn the_local_map_is_the_neighbours_affine_map_or_none() {
        let r = RecoverSettings::default();
        let map = [1.1, -0.05, 12.0, 0.04, 0.95, -7.0];
        let apply = |m: [f64; 6], p: DVec2| {
            DVec2::new(
                m[0] * p.x + m[1] * p.y + m[2],
                m[3] * p.x + m[4] * p.y + m[5],
            )
        };
        let teach: Vec<DVec2> = (0..40)
            .map(|k| DVec2::new(100.0 + 17.0 * (k % 7) as f64, 80.0 + 13.0 * (k / 7) as f64))
            .collect();
        let anchors: Vec<(DVec2, DVec2)> = teach.iter().map(|&t| (t, apply(map, t))).collect();
        let mut nearest = Vec::new();
        let at = DVec2::new(150.0, 110.0);
        let found = local_affine(&anchors, &mut nearest, at, &r).unwrap();
        for (f, m) in found.iter().zip(map) {
            assert!((f - m).abs() < 1e-9, "{found:?} vs {map:?}");
        }
        let stepped: Vec<(DVec2, DVec2)> = anchors
            .iter()
            .enumerate()
            .map(|(k, &(t, p))| (t, p + DVec2::new(5.0 * (k % 2) as f64, 0.0)))
            .collect();
        assert!(local_affine(&stepped, &mut nearest, at, &r).is_none());
        assert!(local_affine(&anchors[..r.neighbours - 1], &mut nearest, at, &r).is_none());
        // Neighbours along a line (every x, one y) do not fix the map across it.
        let line: Vec<(DVec2, DVec2)> = (0..20)
            .map(|k| {
                let t = DVec2::new(100.0 + 9.0 * k as f64, 90.0);
                (t, apply(map, t))
            })
            .collect();
        assert!(local_affine(&line, &mut nearest, at, &r).is_none());
        // The point itself is not its own neighbour.
        let on_anchor = teach[3];
        let found = local_affine(&anchors[..r.neighbours], &mut nearest, on_anchor, &r);
        assert!(found.is_none());
    }
}
