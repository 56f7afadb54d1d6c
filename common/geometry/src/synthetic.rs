//! Synthetic scenes: seeded 3D points and the bearings a camera at a planar pose sees of them.
//!
//! Used by the simulated camera, the tests and the benchmarks, so that all of them mean the same
//! thing by "a scene" and "a seed". The generator is PCG-64 (`rand_pcg`), portable across
//! platforms and versions, unlike `StdRng`.

use glam::{DVec2, DVec3};
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::camera::Camera;
use crate::estimate::BearingTriplet;
use crate::tensor::PlanarPose;

/// A seeded, portable random source with the few draws the project needs.
#[derive(Clone, Debug)]
pub struct SeededRng(Pcg64);

impl SeededRng {
    pub fn new(seed: u64) -> Self {
        Self(Pcg64::seed_from_u64(seed))
    }

    /// Uniform in [0, 1), 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in [0, n), n > 0 (Lemire's multiply-shift; the bias is below 2^-32 for
    /// the small n used here).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.0.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Standard normal (Box-Muller; one draw discarded for simplicity and determinism).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Where the scene's points lie, in the target frame (metres; z relative to the cameras' plane).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Layout {
    /// A ring around the target, radius in [r_min, r_max]: what omnidirectional cameras see.
    Ring { r_min: f64, r_max: f64 },
    /// A band ahead of the target, y in [y_min, y_max], |x| < half_width: what a forward
    /// perspective camera sees.
    Band {
        y_min: f64,
        y_max: f64,
        half_width: f64,
    },
}

impl Layout {
    /// The omnidirectional scene of the paper's simulations: a ring 4-22 m around the target.
    pub const PAPER_RING: Layout = Layout::Ring {
        r_min: 4.0,
        r_max: 22.0,
    };
    /// The perspective scene: a band 4-30 m ahead of the target, |x| < 14 m.
    pub const PAPER_BAND: Layout = Layout::Band {
        y_min: 4.0,
        y_max: 30.0,
        half_width: 14.0,
    };
}

/// Heights of the paper's scene points relative to the cameras' plane, metres.
pub const PAPER_HEIGHTS: (f64, f64) = (-0.5, 3.0);

/// Seeded random points with heights in [z_min, z_max].
pub fn random_points(
    rng: &mut SeededRng,
    count: usize,
    layout: Layout,
    z: (f64, f64),
) -> Vec<DVec3> {
    (0..count)
        .map(|_| {
            let (x, y) = match layout {
                Layout::Ring { r_min, r_max } => {
                    // Uniform over the ring's area.
                    let r = (rng.range(r_min * r_min, r_max * r_max)).sqrt();
                    let a = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
                    (r * a.cos(), r * a.sin())
                }
                Layout::Band {
                    y_min,
                    y_max,
                    half_width,
                } => (rng.range(-half_width, half_width), rng.range(y_min, y_max)),
            };
            DVec3::new(x, y, rng.range(z.0, z.1))
        })
        .collect()
}

/// Unit bearing, in the robot frame of a camera at `pose` and height `height`, of the world point
/// `point`: `Rz(phi)^T (X - C)`. `None` when the point is at the camera centre.
pub fn bearing(pose: PlanarPose, height: f64, point: DVec3) -> Option<DVec3> {
    let d = point - DVec3::new(pose.x, pose.y, height);
    let (s, c) = pose.phi.sin_cos();
    let local = DVec3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
    let len = local.length();
    (len > 1e-12).then(|| local / len)
}

/// What a camera at `pose` (and `height`) measures of `point`: the bearing projected to a pixel,
/// perturbed by isotropic Gaussian pixel noise of `noise_px`, and lifted back to a unit bearing.
/// `None` when the point is not visible (behind the camera or mirror, or outside the image) or
/// the noisy pixel does not lift. Draws two normals from `rng` only when the point is visible.
pub fn observe(
    camera: &Camera,
    pose: PlanarPose,
    height: f64,
    point: DVec3,
    noise_px: f64,
    rng: &mut SeededRng,
) -> Option<DVec3> {
    observe_pixel(camera, pose, height, point, noise_px, rng).map(|(_, b)| b)
}

/// [`observe`], also returning the noisy pixel the bearing was lifted from.
pub fn observe_pixel(
    camera: &Camera,
    pose: PlanarPose,
    height: f64,
    point: DVec3,
    noise_px: f64,
    rng: &mut SeededRng,
) -> Option<(DVec2, DVec3)> {
    let pixel = camera.project(bearing(pose, height, point)?)?;
    let noisy = pixel + DVec2::new(rng.normal(), rng.normal()) * noise_px;
    Some((noisy, camera.lift(noisy)?))
}

/// The three views of a tensor through one camera: the target at the origin (height `tz`,
/// heading 0), C1 and C2 at height 0, each with pixel noise.
#[derive(Clone, Copy, Debug)]
pub struct ThreeViews {
    pub camera: Camera,
    pub c1: PlanarPose,
    pub c2: PlanarPose,
    /// Height of the target view (non-zero for a virtual target).
    pub tz: f64,
    /// Pixel noise of C1, C2 and (unless `exact_target`) the target, px per coordinate.
    pub noise_px: f64,
    /// The target bearing is exact: not projected, perturbed or tested for visibility (a virtual
    /// target has no image).
    pub exact_target: bool,
}

impl ThreeViews {
    /// A real target (height 0) seen through `camera` with `noise_px`.
    pub fn new(camera: Camera, c1: PlanarPose, c2: PlanarPose, noise_px: f64) -> Self {
        Self {
            camera,
            c1,
            c2,
            tz: 0.0,
            noise_px,
            exact_target: false,
        }
    }

    /// What the three views measure of `point` ([`observe`], drawing the noise of the target,
    /// C1 and C2 in that order, each when its view sees the point); `None` unless all three
    /// see it.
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

    /// `n` triplets of points drawn one at a time from `layout` (heights [`PAPER_HEIGHTS`])
    /// until all three views have seen `n`.
    pub fn scene(&self, rng: &mut SeededRng, n: usize, layout: Layout) -> Vec<BearingTriplet> {
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let p = random_points(rng, 1, layout, PAPER_HEIGHTS)[0];
            if let Some(t) = self.triplet(rng, p) {
                out.push(t);
            }
        }
        out
    }
}
