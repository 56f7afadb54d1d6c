//! Helpers shared by the integration tests (`mod support;`): the reference tensors of
//! `data/tensors.json`, the hypercatadioptric camera, the L2-like start, noisy ring scenes seen
//! from the target, C1 and C2, and small statistics. Not every test uses every helper.
#![allow(dead_code)]

use serde::Deserialize;
use trifocal_geometry::DVec3;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::estimate::BearingTriplet;
use trifocal_geometry::synthetic::{Layout, SeededRng, bearing, observe, random_points};
use trifocal_geometry::tensor::PlanarPose;

/// One case of `data/tensors.json`.
#[derive(Deserialize)]
pub struct TensorCase {
    pub name: String,
    pub c1: [f64; 3],
    pub c2: [f64; 3],
    pub virtual_height_m: f64,
    #[serde(rename = "T")]
    pub t: [[[f64; 3]; 3]; 3],
    pub bearings_target: Vec<[f64; 3]>,
    pub bearings_c1: Vec<[f64; 3]>,
    pub bearings_c2: Vec<[f64; 3]>,
    pub phi1: f64,
    pub phi2: f64,
}

impl TensorCase {
    /// The case's exact bearing triplets.
    pub fn triplets(&self) -> Vec<BearingTriplet> {
        triplets_from(&self.bearings_target, &self.bearings_c1, &self.bearings_c2)
    }
}

#[derive(Deserialize)]
struct TensorsFile {
    cases: Vec<TensorCase>,
}

/// The seven reference cases of `data/tensors.json`.
pub fn tensor_cases() -> Vec<TensorCase> {
    let file: TensorsFile =
        serde_json::from_str(include_str!("../data/tensors.json")).expect("tensors.json parses");
    assert_eq!(file.cases.len(), 7);
    file.cases
}

/// Triplets from parallel lists of target, C1 and C2 bearings.
pub fn triplets_from(target: &[[f64; 3]], c1: &[[f64; 3]], c2: &[[f64; 3]]) -> Vec<BearingTriplet> {
    (0..target.len())
        .map(|n| {
            BearingTriplet::new(
                DVec3::from_array(target[n]),
                DVec3::from_array(c1[n]),
                DVec3::from_array(c2[n]),
            )
        })
        .collect()
}

/// A pose from its JSON form `[x, y, phi]`.
pub fn pose(p: [f64; 3]) -> PlanarPose {
    PlanarPose::new(p[0], p[1], p[2])
}

/// The pose `d` metres straight ahead of `pose`, same heading.
pub fn ahead(pose: PlanarPose, d: f64) -> PlanarPose {
    PlanarPose::new(
        pose.x - pose.phi.sin() * d,
        pose.y + pose.phi.cos() * d,
        pose.phi,
    )
}

/// An L2-like configuration: C1 = (4, -9, 40 deg), C2 one metre straight ahead of it.
pub fn l2_poses() -> (PlanarPose, PlanarPose) {
    let c1 = PlanarPose::new(4.0, -9.0, 40f64.to_radians());
    (c1, ahead(c1, 1.0))
}

/// The paper's hypercatadioptric camera.
pub fn camera() -> Camera {
    Camera::new(&Calibration::paper_hypercatadioptric()).unwrap()
}

/// Pixel noise of the noisy scenes (px, per coordinate).
pub const NOISE_PX: f64 = 0.5;

/// `n` seeded points in the ring the omnidirectional scenes use: radius 4-22 m, height -0.5-3 m.
pub fn ring_points(rng: &mut SeededRng, n: usize) -> Vec<DVec3> {
    random_points(
        rng,
        n,
        Layout::Ring {
            r_min: 4.0,
            r_max: 22.0,
        },
        (-0.5, 3.0),
    )
}

/// The exact triplet of `point`: the target at the origin (height `tz`, heading 0), C1 and C2
/// at height 0.
pub fn exact_triplet(c1: PlanarPose, c2: PlanarPose, tz: f64, point: DVec3) -> BearingTriplet {
    BearingTriplet::new(
        bearing(PlanarPose::default(), tz, point).unwrap(),
        bearing(c1, 0.0, point).unwrap(),
        bearing(c2, 0.0, point).unwrap(),
    )
}

/// Three views through one camera with pixel noise: the target at the origin (height `tz`,
/// heading 0), C1 and C2 at height 0.
pub struct Views {
    pub camera: Camera,
    pub c1: PlanarPose,
    pub c2: PlanarPose,
    /// Height of the target view.
    pub tz: f64,
    /// Pixel noise of C1, C2 and (unless `exact_target`) the target.
    pub noise_px: f64,
    /// The target bearing is exact: not projected, perturbed or tested for visibility.
    pub exact_target: bool,
}

impl Views {
    /// The hypercatadioptric camera at `NOISE_PX`, the target noisy at height 0.
    pub fn new(c1: PlanarPose, c2: PlanarPose) -> Self {
        Self {
            camera: camera(),
            c1,
            c2,
            tz: 0.0,
            noise_px: NOISE_PX,
            exact_target: false,
        }
    }

    /// What the three views measure of `point` (`synthetic::observe`, drawing the noise of the
    /// target, C1 and C2 in that order, each when its view sees the point); `None` unless all
    /// three see it.
    pub fn triplet(&self, rng: &mut SeededRng, point: DVec3) -> Option<BearingTriplet> {
        let origin = PlanarPose::default();
        let target = if self.exact_target {
            bearing(origin, self.tz, point)
        } else {
            observe(&self.camera, origin, self.tz, point, self.noise_px, rng)
        };
        let b1 = observe(&self.camera, self.c1, 0.0, point, self.noise_px, rng);
        let b2 = observe(&self.camera, self.c2, 0.0, point, self.noise_px, rng);
        Some(BearingTriplet::new(target?, b1?, b2?))
    }

    /// The triplets of those of `points` that all three views see, and those points.
    pub fn observe_all(
        &self,
        rng: &mut SeededRng,
        points: &[DVec3],
    ) -> (Vec<BearingTriplet>, Vec<DVec3>) {
        let mut triplets = Vec::with_capacity(points.len());
        let mut visible = Vec::with_capacity(points.len());
        for &p in points {
            if let Some(t) = self.triplet(rng, p) {
                triplets.push(t);
                visible.push(p);
            }
        }
        (triplets, visible)
    }

    /// `n` triplets of ring points, drawn one at a time until all three views have seen `n`.
    pub fn ring_scene(&self, rng: &mut SeededRng, n: usize) -> Vec<BearingTriplet> {
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let p = ring_points(rng, 1)[0];
            if let Some(t) = self.triplet(rng, p) {
                out.push(t);
            }
        }
        out
    }
}

/// The median (upper median for even lengths); sorts `v`.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Angle between two bearings taken as lines (transferred bearings have no sign).
pub fn line_angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b).abs())
}
