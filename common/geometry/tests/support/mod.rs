//! Helpers shared by the integration tests (`mod support;`): the reference tensors of
//! `data/tensors.json`, the hypercatadioptric camera, the L2-like start, noisy ring scenes seen
//! from the target, C1 and C2, and small statistics. Not every test uses every helper.
#![allow(dead_code)]

use serde::Deserialize;
use trifocal_geometry::DVec3;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::estimate::BearingTriplet;
use trifocal_geometry::synthetic::{
    Layout, PAPER_HEIGHTS, SeededRng, ThreeViews, bearing, random_points,
};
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

/// An L2-like configuration: C1 = (4, -9, 40 deg), C2 one metre straight ahead of it.
pub fn l2_poses() -> (PlanarPose, PlanarPose) {
    let c1 = PlanarPose::new(4.0, -9.0, 40f64.to_radians());
    (c1, c1.ahead(1.0))
}

/// The paper's hypercatadioptric camera.
pub fn camera() -> Camera {
    Camera::new(&Calibration::paper_hypercatadioptric()).unwrap()
}

/// Pixel noise of the noisy scenes (px, per coordinate).
pub const NOISE_PX: f64 = 0.5;

/// `n` seeded points of the paper's omnidirectional scene.
pub fn ring_points(rng: &mut SeededRng, n: usize) -> Vec<DVec3> {
    random_points(rng, n, Layout::PAPER_RING, PAPER_HEIGHTS)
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

/// The hypercatadioptric camera at `NOISE_PX` looking at a real target (height 0).
pub fn views(c1: PlanarPose, c2: PlanarPose) -> ThreeViews {
    ThreeViews::new(camera(), c1, c2, NOISE_PX)
}

/// The median (upper median for even lengths); sorts `v`.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
