//! The synthetic camera stage: a seeded scene of 3D points seen through a camera model, with
//! pixel noise, visibility, and optional dropout and wrong-match injection. Tracking is ideal
//! (a point keeps its index as track id) except for the injected faults.

use glam::{DVec2, DVec3};
use trifocal_geometry::camera::Camera;
use trifocal_geometry::synthetic::{SeededRng, observe_pixel, random_points};
use trifocal_geometry::tensor::PlanarPose;

use crate::frame::{Feature, FeatureFrame, MAX_FEATURES, ViewSet};
use crate::scenario::{Faults, Scenario};
use crate::still::mean_view;

/// Height of the real cameras above the plane the scene's heights are measured from.
const CAMERA_HEIGHT: f64 = 0.0;

/// Renders feature frames of a fixed synthetic scene.
pub struct SyntheticCamera {
    camera: Camera,
    points: Vec<DVec3>,
    noise_px: f64,
    dropout: f64,
    wrong_match_rate: f64,
    faults: Faults,
    /// Renders the target view is averaged over (`references.still_frames`).
    still_frames: usize,
    /// Noise and fault draws, separate from the scene's stream so that changing the noise
    /// leaves the scene as it was.
    rng: SeededRng,
}

impl SyntheticCamera {
    /// The scene and camera of a (validated) scenario.
    pub fn new(scenario: &Scenario, camera: Camera) -> Self {
        let mut scene_rng = SeededRng::new(scenario.seed);
        let p = &scenario.points;
        let points = random_points(
            &mut scene_rng,
            p.count.min(MAX_FEATURES),
            scenario.layout(),
            (p.z_min_m, p.z_max_m),
        );
        Self {
            camera,
            points,
            noise_px: scenario.noise_px,
            dropout: scenario.tracking.dropout,
            wrong_match_rate: scenario.tracking.wrong_match_rate,
            faults: scenario.faults.clone(),
            still_frames: scenario.references.still_frames,
            rng: SeededRng::new(scenario.seed ^ 0x6e6f_6973_6521_5eed),
        }
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The scene's points in the target frame.
    pub fn points(&self) -> &[DVec3] {
        &self.points
    }

    /// Renders the teach view p'' at the target pose C3 (no injected faults): each feature's
    /// robust mean over `references.still_frames` renders ([`mean_view`]), as a teach step
    /// averages the frames of a robot standing at the target. Its pixel is the plain mean of
    /// its renders' pixels (the stages downstream use the bearings).
    pub fn render_target(&mut self, frame: &mut FeatureFrame) {
        self.render_clean(PlanarPose::default(), 0, 0.0, frame);
        if self.still_frames <= 1 {
            return;
        }
        let mut views = vec![ViewSet::from_frame(frame)];
        let mut pixels: Vec<(u32, DVec2, u32)> = frame
            .features()
            .iter()
            .map(|f| (f.track_id, f.pixel, 1))
            .collect();
        let mut shot = FeatureFrame::new(0, 0.0);
        for _ in 1..self.still_frames {
            self.render_clean(PlanarPose::default(), 0, 0.0, &mut shot);
            views.push(ViewSet::from_frame(&shot));
            for f in shot.features() {
                if let Some(p) = pixels.iter_mut().find(|p| p.0 == f.track_id) {
                    p.1 += f.pixel;
                    p.2 += 1;
                }
            }
        }
        let mean = mean_view(&views);
        frame.reset(0, 0.0);
        for (id, bearing) in mean.iter() {
            if let Some(&(_, sum, n)) = pixels.iter().find(|p| p.0 == id) {
                frame.push(Feature {
                    track_id: id,
                    pixel: sum / f64::from(n),
                    bearing,
                });
            }
        }
    }

    /// Renders the view from `pose` into `frame` (reset to `seq`, `time_s`), with the
    /// scenario's injected faults for that frame number.
    pub fn render(&mut self, pose: PlanarPose, seq: u64, time_s: f64, frame: &mut FeatureFrame) {
        self.render_clean(pose, seq, time_s, frame);
        self.faults.apply(seq, time_s, frame);
    }

    fn render_clean(&mut self, pose: PlanarPose, seq: u64, time_s: f64, frame: &mut FeatureFrame) {
        frame.reset(seq, time_s);
        for (id, &point) in self.points.iter().enumerate() {
            let Some((pixel, bearing)) = observe_pixel(
                &self.camera,
                pose,
                CAMERA_HEIGHT,
                point,
                self.noise_px,
                &mut self.rng,
            ) else {
                continue;
            };
            if self.dropout > 0.0 && self.rng.uniform() < self.dropout {
                continue;
            }
            let mut feature = Feature {
                track_id: id as u32,
                pixel,
                bearing,
            };
            if self.wrong_match_rate > 0.0 && self.rng.uniform() < self.wrong_match_rate {
                // The tracker latched onto another point: its measurement under this id.
                let other = self.points[self.rng.below(self.points.len())];
                if let Some((pixel, bearing)) = observe_pixel(
                    &self.camera,
                    pose,
                    CAMERA_HEIGHT,
                    other,
                    self.noise_px,
                    &mut self.rng,
                ) {
                    feature.pixel = pixel;
                    feature.bearing = bearing;
                }
            }
            frame.push(feature);
        }
    }
}
