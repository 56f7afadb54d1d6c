//! Images of the scenario's world through a camera model.
//!
//! Each image element is the camera model's lift of its centre, turned into the world by the
//! robot's heading and cast into the room; the ray samples the hit surface's texture filtered
//! over the element's footprint (trilinear in the texture's pyramid: the texture's own
//! anti-aliasing). Where an edge between surfaces (a wall's corner, the floor's edge, the walls'
//! top against the sky) crosses the element, it is the average of `supersampling`² rays
//! instead (the geometry's anti-aliasing). Then an optional lighting gain and blur, and sensor
//! noise. What depends only on the pixel (the rays) is computed once: a frame costs one
//! rotation, one box intersection and one trilinear lookup per element, a few more at edges.
//!
//! Deterministic: the world is a function of its seed, the noise of a frame a function of
//! (seed, frame number, element).

mod room;
mod texture;

pub use room::{Block, Hit, MAX_BLOCKS, Room, Surface};
pub use texture::{CHECKER_GREYS, CHECKER_SQUARE_M, Texture, TextureKind};

use glam::{DVec2, Vec2, Vec3};
use serde::{Deserialize, Serialize};
use thiserror::Error;
use trifocal_geometry::camera::Camera;
use trifocal_geometry::tensor::PlanarPose;

use crate::image::{ImageError, ImageViewMut};

/// The world's settings: the room, the blocks standing in it and what their surfaces look like.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldSettings {
    pub room: Room,
    /// At most [`MAX_BLOCKS`].
    pub blocks: Vec<Block>,
    pub texture: TextureKind,
    /// Texel size on the surfaces, m.
    pub texel_m: f64,
}

impl Default for WorldSettings {
    fn default() -> Self {
        Self {
            room: Room::DEFAULT,
            blocks: Vec::new(),
            texture: TextureKind::DeadLeaves,
            texel_m: 0.01,
        }
    }
}

/// Most texels (all surfaces, level 0) a world may hold: 64 M, 85 MB with the pyramids. A
/// larger room or finer texel is refused before anything is allocated.
pub const MAX_WORLD_TEXELS: u64 = 64 << 20;

/// How the camera turns light into grey levels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorSettings {
    /// Rays per element along each axis (1 = no anti-aliasing), in 1..=4.
    pub supersampling: u32,
    /// Standard deviation of the sensor noise, grey levels (0 = none).
    pub noise_grey: f64,
    /// Lighting gain: every grey level is multiplied by it before the noise (1 = as textured).
    pub gain: f64,
    /// Standard deviation of a Gaussian blur (defocus), px (0 = none).
    pub blur_px: f64,
}

impl Default for SensorSettings {
    fn default() -> Self {
        Self {
            supersampling: 2,
            noise_grey: 2.0,
            gain: 1.0,
            blur_px: 0.0,
        }
    }
}

/// Largest blur sigma, px: beyond it the image holds nothing to track.
pub const MAX_BLUR_PX: f64 = 10.0;
/// Most rays per element along each axis.
pub const MAX_SUPERSAMPLING: u32 = 4;
/// Largest sensor noise, grey levels.
pub const MAX_NOISE_GREY: f64 = 64.0;
/// Largest lighting gain.
pub const MAX_GAIN: f64 = 16.0;

/// Grey level of the sky at the zenith and at the horizon.
const SKY_GREY: (f32, f32) = (235.0, 205.0);
/// An element is supersampled when an edge between surfaces lies within this many of its
/// footprints from its centre ray's hit (its corners are ~0.7 footprint away).
const EDGE_FOOTPRINTS: f32 = 1.5;
/// Closest distance (m) of the cameras to a wall.
pub const WALL_MARGIN_M: f64 = 0.1;

/// Why a world or a frame could not be rendered.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RenderError {
    #[error("world: {0}")]
    World(String),
    #[error("sensor: {0}")]
    Sensor(String),
    #[error(
        "the camera at ({x:.2} m, {y:.2} m) is outside the room or within {WALL_MARGIN_M} m of a wall"
    )]
    OutsideRoom { x: f64, y: f64 },
    #[error(
        "the camera at ({x:.2} m, {y:.2} m) is inside block {block} or within {WALL_MARGIN_M} m of it"
    )]
    InBlock { x: f64, y: f64, block: usize },
    #[error("the pose is not finite")]
    BadPose,
    #[error(transparent)]
    Image(#[from] ImageError),
}

/// The room and its blocks, with their textures.
pub struct World {
    settings: WorldSettings,
    bounds: room::RoomF32,
    blocks: Vec<room::BlockF32>,
    textures: Vec<Texture>,
}

impl World {
    /// Generates the world of `settings` from `seed`. `Err` for an invalid room or texel, or one
    /// that would need more than [`MAX_WORLD_TEXELS`].
    pub fn new(settings: &WorldSettings, seed: u64) -> Result<World, RenderError> {
        settings.room.validate().map_err(RenderError::World)?;
        let texel = settings.texel_m;
        if !(texel.is_finite() && texel > 0.0) {
            return Err(RenderError::World(format!(
                "texel_m = {texel} must be a positive size"
            )));
        }
        if settings.blocks.len() > MAX_BLOCKS {
            return Err(RenderError::World(format!(
                "{} blocks: at most {MAX_BLOCKS}",
                settings.blocks.len()
            )));
        }
        for (k, b) in settings.blocks.iter().enumerate() {
            b.validate(&settings.room)
                .map_err(|e| RenderError::World(format!("block {k}: {e}")))?;
        }
        let room = &settings.room;
        let sizes: Vec<(f64, f64)> = room
            .surface_size_m()
            .into_iter()
            .chain(settings.blocks.iter().map(|b| b.surface_size_m(room)))
            .collect();
        let texels: u64 = sizes.iter().map(|&s| Texture::texels(s, texel)).sum();
        if texels > MAX_WORLD_TEXELS {
            return Err(RenderError::World(format!(
                "the room's surfaces at texel_m = {texel} m need {texels} texels, more than the \
                 {MAX_WORLD_TEXELS} allowed: use a larger texel, a smaller room or fewer blocks"
            )));
        }
        let textures = sizes
            .iter()
            .enumerate()
            .map(|(i, &size)| {
                // One stream per surface: the walls never repeat each other.
                let s =
                    seed ^ (0x7465_7874_7572_6500 + i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
                Texture::generate(settings.texture, size, texel, s)
            })
            .collect();
        Ok(World {
            settings: settings.clone(),
            bounds: settings.room.bounds_f32(),
            blocks: settings.blocks.iter().map(|b| b.to_f32()).collect(),
            textures,
        })
    }

    /// The first hit of the ray from `origin` (plane z = 0) along `dir` of length `len`: the
    /// room's, unless a block stands nearer.
    #[inline]
    fn cast_with_length(&self, origin: Vec2, dir: Vec3, len: f32) -> Hit {
        let mut hit = self.bounds.cast_with_length(origin, dir, len);
        let floor = self.settings.room.floor_z_m as f32;
        let mut t_max = hit.distance_m / len;
        for (k, b) in self.blocks.iter().enumerate() {
            if let Some((t, h)) = b.cast(k as u8, origin, dir, len, t_max, floor) {
                t_max = t;
                hit = h;
            }
        }
        hit
    }

    /// The first hit of the ray from `origin` (plane z = 0) along `dir` (any length, not zero).
    pub fn cast(&self, origin: Vec2, dir: Vec3) -> Hit {
        self.cast_with_length(origin, dir, dir.length())
    }

    /// The world point (target frame) of a surface point, `None` for the sky.
    pub fn point(&self, surface: Surface, uv_m: [f64; 2]) -> Option<[f64; 3]> {
        match surface {
            Surface::Block(k) => {
                let b = self.settings.blocks.get(k as usize)?;
                Some(b.point(&self.settings.room, uv_m))
            }
            _ => self.settings.room.point(surface, uv_m),
        }
    }

    /// `Err` unless a camera at (x, y) stands inside the room and outside every block, at least
    /// [`WALL_MARGIN_M`] from each.
    pub fn check_standpoint(&self, x: f64, y: f64) -> Result<(), RenderError> {
        if !self.room().contains(x, y, WALL_MARGIN_M) {
            return Err(RenderError::OutsideRoom { x, y });
        }
        match self
            .settings
            .blocks
            .iter()
            .position(|b| b.near(x, y, WALL_MARGIN_M))
        {
            Some(block) => Err(RenderError::InBlock { x, y, block }),
            None => Ok(()),
        }
    }

    pub fn room(&self) -> &Room {
        &self.settings.room
    }

    pub fn settings(&self) -> &WorldSettings {
        &self.settings
    }

    /// The texture of a surface (`None` for the sky).
    pub fn texture(&self, surface: Surface) -> Option<&Texture> {
        surface.index().map(|i| &self.textures[i])
    }

    /// Grey level seen along a ray from `origin` (plane z = 0) in world direction `dir`, for a
    /// ray spacing of `spacing_rad`.
    #[inline]
    pub fn radiance(&self, origin: Vec2, dir: Vec3, spacing_rad: f32) -> f32 {
        self.shade(&self.cast(origin, dir), dir, spacing_rad)
    }

    /// The grey level of a ray's hit.
    #[inline]
    fn shade(&self, hit: &Hit, dir: Vec3, spacing_rad: f32) -> f32 {
        match hit.surface.index() {
            Some(i) => {
                // The footprint is stretched by 1/cos along the slant: take the geometric mean of
                // its two sides, between blur (the long side) and aliasing (the short one).
                let footprint =
                    hit.distance_m * spacing_rad * fast_rsqrt(hit.cos_incidence.max(0.05));
                self.textures[i].sample(hit.uv_m.to_array(), footprint)
            }
            None => {
                let elevation = dir.z / dir.length();
                SKY_GREY.1 + (SKY_GREY.0 - SKY_GREY.1) * elevation.clamp(0.0, 1.0)
            }
        }
    }

    /// Bytes held by the textures.
    pub fn bytes(&self) -> usize {
        self.textures.iter().map(Texture::bytes).sum()
    }
}

/// Renders a world through one camera into mono8 images of the camera's size.
pub struct Renderer {
    camera: Camera,
    sensor: SensorSettings,
    seed: u64,
    /// Robot-frame ray through each element's centre.
    centres: Vec<Vec3>,
    /// Robot-frame ray directions at the corners of the supersampling grid:
    /// `(width * ss + 1) x (height * ss + 1)` points. A ray through a sub-element's centre is
    /// the mean of its four corners (exact to second order in the sub-element size).
    corners: Vec<Vec3>,
    /// Angular size of each element (rad): the spacing of the centre rays.
    spacing: Vec<f32>,
    /// Linear grey levels of one frame, before blur and quantisation.
    scratch: Vec<f32>,
    blur: Option<Blur>,
}

impl Renderer {
    /// A renderer for `camera` with `sensor`, its noise seeded by `seed`.
    pub fn new(camera: Camera, sensor: SensorSettings, seed: u64) -> Result<Renderer, RenderError> {
        validate_sensor(&sensor)?;
        let ss = sensor.supersampling as usize;
        let (w, h) = (camera.width() as usize, camera.height() as usize);
        let (cw, ch) = (w * ss + 1, h * ss + 1);
        let mut corners = Vec::with_capacity(cw * ch);
        for cj in 0..ch {
            for ci in 0..cw {
                // Element (i, j) spans [i - 0.5, i + 0.5): grid corner ci sits at ci/ss - 0.5.
                let px = DVec2::new(ci as f64 / ss as f64 - 0.5, cj as f64 / ss as f64 - 0.5);
                let b = camera.lift(px).ok_or_else(|| {
                    RenderError::Sensor(format!("the camera model does not lift pixel {px}"))
                })?;
                corners.push(b.as_vec3());
            }
        }
        let mut spacing = Vec::with_capacity(w * h);
        let mut centres = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let c = |di: usize, dj: usize| corners[(j * ss + dj) * cw + i * ss + di];
                let a = c(0, 0);
                let du = a.angle_between(c(ss, 0));
                let dv = a.angle_between(c(0, ss));
                spacing.push((du * dv).sqrt());
                let px = DVec2::new(i as f64, j as f64);
                let b = camera.lift(px).ok_or_else(|| {
                    RenderError::Sensor(format!("the camera model does not lift pixel {px}"))
                })?;
                centres.push(b.as_vec3());
            }
        }
        Ok(Renderer {
            camera,
            sensor,
            seed,
            centres,
            corners,
            spacing,
            scratch: vec![0.0; w * h],
            blur: (sensor.blur_px > 0.0).then(|| Blur::new(sensor.blur_px, w, h)),
        })
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    pub fn sensor(&self) -> &SensorSettings {
        &self.sensor
    }

    /// The robot-frame ray through pixel `(u, v)` (continuous coordinates), as the renderer
    /// casts it.
    pub fn ray(&self, pixel: DVec2) -> Option<Vec3> {
        self.camera.lift(pixel).map(|b| b.as_vec3())
    }

    /// Where the ray through `pixel` meets the world seen from `pose`: the surface and the world
    /// point (target frame), `None` for the sky or a pixel that does not lift. The ground truth
    /// of what an image element shows.
    pub fn surface_point(
        &self,
        world: &World,
        pose: PlanarPose,
        pixel: DVec2,
    ) -> Option<(Surface, [f64; 3])> {
        let dir = RobotToWorld::new(pose.phi).apply(self.ray(pixel)?);
        let hit = world.cast(Vec2::new(pose.x as f32, pose.y as f32), dir);
        let p = world.point(hit.surface, [f64::from(hit.uv_m.x), f64::from(hit.uv_m.y)])?;
        Some((hit.surface, p))
    }

    /// Where the scene point seen at `pixel` from `from` appears from `to`: the ground truth of
    /// a tracked or matched feature. `None` for the sky, or a point `to` does not see (outside
    /// its image, or hidden by a block: the room alone is convex, nothing hides it).
    pub fn reproject(
        &self,
        world: &World,
        from: PlanarPose,
        pixel: DVec2,
        to: PlanarPose,
    ) -> Option<DVec2> {
        let (_, p) = self.surface_point(world, from, pixel)?;
        let b = trifocal_geometry::synthetic::bearing(to, 0.0, glam::DVec3::from(p))?;
        if !world.blocks.is_empty() {
            // Hidden when the ray from `to` towards it stops short of it (1 cm and single
            // precision's share of the distance spared).
            let origin = Vec2::new(to.x as f32, to.y as f32);
            let towards = glam::DVec3::from(p) - glam::DVec3::new(to.x, to.y, 0.0);
            let hit = world.cast(origin, towards.as_vec3());
            let d = towards.length() as f32;
            if hit.distance_m < d - 0.01 - 1e-4 * d {
                return None;
            }
        }
        self.camera.project(b)
    }

    /// Renders `world` seen from `pose` as frame `frame` (its noise) into `out`, which must be
    /// the camera's size. Allocates nothing.
    pub fn render(
        &mut self,
        world: &World,
        pose: PlanarPose,
        frame: u64,
        out: &mut ImageViewMut<'_>,
    ) -> Result<(), RenderError> {
        let (w, h) = (self.camera.width(), self.camera.height());
        out.as_view().expect_size(w, h)?;
        if !(pose.x.is_finite() && pose.y.is_finite() && pose.phi.is_finite()) {
            return Err(RenderError::BadPose);
        }
        world.check_standpoint(pose.x, pose.y)?;
        let (w, h) = (w as usize, h as usize);
        let ss = self.sensor.supersampling as usize;
        let cw = w * ss + 1;
        let origin = Vec2::new(pose.x as f32, pose.y as f32);
        let to_world = RobotToWorld::new(pose.phi);
        let inv = 1.0 / (ss * ss) as f32;
        let gain = self.sensor.gain as f32;
        let sub_spacing = 1.0 / ss as f32;
        for j in 0..h {
            for i in 0..w {
                let idx = j * w + i;
                let spacing = self.spacing[idx];
                let centre = to_world.apply(self.centres[idx]);
                let hit = world.cast_with_length(origin, centre, 1.0);
                // The element's footprint on the hit surface, along its slant.
                let footprint = hit.distance_m * spacing / hit.cos_incidence.max(0.05);
                let value = if ss == 1 || hit.edge_m > EDGE_FOOTPRINTS * footprint {
                    // One surface under the whole element: its texture, filtered over the
                    // element, is the element's average.
                    world.shade(&hit, centre, spacing)
                } else {
                    // An edge between surfaces (or the sky) crosses the element: average
                    // ss x ss rays.
                    let mut sum = 0.0f32;
                    for b in 0..ss {
                        let r0 = (j * ss + b) * cw + i * ss;
                        let r1 = r0 + cw;
                        for a in 0..ss {
                            let d = self.corners[r0 + a]
                                + self.corners[r0 + a + 1]
                                + self.corners[r1 + a]
                                + self.corners[r1 + a + 1];
                            sum += world.radiance(origin, to_world.apply(d), spacing * sub_spacing);
                        }
                    }
                    sum * inv
                };
                self.scratch[idx] = value * gain;
            }
        }
        if let Some(blur) = self.blur.as_mut() {
            blur.apply(&mut self.scratch, w, h);
        }
        let sigma = self.sensor.noise_grey as f32;
        let key = self.seed ^ frame.wrapping_mul(0xd1b5_4a32_d192_ed03);
        for j in 0..h {
            let row = out.row_mut(j as u32);
            for i in 0..w {
                let idx = j * w + i;
                let mut g = self.scratch[idx];
                if sigma > 0.0 {
                    g += sigma * gaussian(key, idx as u64);
                }
                // Round half up; `as` saturates at 255.
                row[i] = (g.max(0.0) + 0.5) as u8;
            }
        }
        Ok(())
    }
}

/// 1/sqrt(x) for x in [0.05, 1] to 0.2 %: the bit-level first guess and one Newton step. It
/// only chooses a pyramid level, where 0.2 % is 0.003 of a level.
#[inline]
fn fast_rsqrt(x: f32) -> f32 {
    let y = f32::from_bits(0x5f37_5a86 - (x.to_bits() >> 1));
    y * (1.5 - 0.5 * x * y * y)
}

/// Robot frame -> world: Rz(phi) (docs/METHOD.md, "Frames and kinematics").
struct RobotToWorld {
    sin: f32,
    cos: f32,
}

impl RobotToWorld {
    fn new(phi: f64) -> Self {
        let (sin, cos) = (phi as f32).sin_cos();
        Self { sin, cos }
    }

    #[inline]
    fn apply(&self, d: Vec3) -> Vec3 {
        Vec3::new(
            self.cos * d.x - self.sin * d.y,
            self.sin * d.x + self.cos * d.y,
            d.z,
        )
    }
}

fn validate_sensor(s: &SensorSettings) -> Result<(), RenderError> {
    let bad = |m: String| Err(RenderError::Sensor(m));
    if !(1..=MAX_SUPERSAMPLING).contains(&s.supersampling) {
        return bad(format!(
            "supersampling = {} must be in 1..={MAX_SUPERSAMPLING}",
            s.supersampling
        ));
    }
    if !(s.noise_grey.is_finite() && (0.0..=MAX_NOISE_GREY).contains(&s.noise_grey)) {
        return bad(format!(
            "noise_grey = {} must be in [0, {MAX_NOISE_GREY}] grey levels",
            s.noise_grey
        ));
    }
    if !(s.gain.is_finite() && s.gain > 0.0 && s.gain <= MAX_GAIN) {
        return bad(format!("gain = {} must be in (0, {MAX_GAIN}]", s.gain));
    }
    if !(s.blur_px.is_finite() && (0.0..=MAX_BLUR_PX).contains(&s.blur_px)) {
        return bad(format!(
            "blur_px = {} must be in [0, {MAX_BLUR_PX}] px",
            s.blur_px
        ));
    }
    Ok(())
}

/// A standard normal draw for element `idx` of a frame keyed by `key`: a hash of both (no state,
/// so any element can be drawn in any order), the sum of four uniforms scaled to unit variance
/// (Irwin-Hall; within 0.01 of a Gaussian's quantiles inside 3 sigma).
#[inline]
fn gaussian(key: u64, idx: u64) -> f32 {
    let mut z = key.wrapping_add(idx.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    let u = |k: u32| ((z >> (16 * k)) & 0xffff) as f32 * (1.0 / 65536.0);
    // Mean 2, variance 4/12 = 1/3.
    (u(0) + u(1) + u(2) + u(3) - 2.0) * 3f32.sqrt()
}

/// A separable Gaussian blur with its kernel and row buffer kept between frames.
struct Blur {
    kernel: Vec<f32>,
    tmp: Vec<f32>,
}

impl Blur {
    fn new(sigma: f64, w: usize, h: usize) -> Blur {
        let radius = (3.0 * sigma).ceil() as i64;
        let mut kernel: Vec<f32> = (-radius..=radius)
            .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp() as f32)
            .collect();
        let total: f32 = kernel.iter().sum();
        kernel.iter_mut().for_each(|k| *k /= total);
        Blur {
            kernel,
            tmp: vec![0.0; w * h],
        }
    }

    fn apply(&mut self, img: &mut [f32], w: usize, h: usize) {
        let r = (self.kernel.len() / 2) as i64;
        let clamp = |x: i64, n: usize| x.clamp(0, n as i64 - 1) as usize;
        for j in 0..h {
            for i in 0..w {
                let mut s = 0.0;
                for (k, &kv) in self.kernel.iter().enumerate() {
                    s += kv * img[j * w + clamp(i as i64 + k as i64 - r, w)];
                }
                self.tmp[j * w + i] = s;
            }
        }
        for j in 0..h {
            for i in 0..w {
                let mut s = 0.0;
                for (k, &kv) in self.kernel.iter().enumerate() {
                    s += kv * self.tmp[clamp(j as i64 + k as i64 - r, h) * w + i];
                }
                img[j * w + i] = s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fast_inverse_square_root_is_close() {
        for k in 0..=100 {
            let x = 0.05 + 0.0095 * k as f32;
            let rel = (fast_rsqrt(x) * x.sqrt() - 1.0).abs();
            assert!(rel < 2e-3, "{x}: {rel}");
        }
    }

    #[test]
    fn the_noise_is_unit_normal() {
        let n = 200_000u64;
        let draws: Vec<f64> = (0..n).map(|i| f64::from(gaussian(42, i))).collect();
        let mean = draws.iter().sum::<f64>() / n as f64;
        let var = draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
        let beyond_2 = draws.iter().filter(|d| d.abs() > 2.0).count() as f64 / n as f64;
        // A Gaussian: 4.55 %.
        assert!((beyond_2 - 0.0455).abs() < 0.006, "{beyond_2}");
    }

    #[test]
    fn bad_sensor_settings_are_refused() {
        let cam =
            Camera::new(&trifocal_geometry::camera::Calibration::paper_perspective()).unwrap();
        for (s, needle) in [
            (
                SensorSettings {
                    supersampling: 0,
                    ..Default::default()
                },
                "supersampling",
            ),
            (
                SensorSettings {
                    gain: f64::NAN,
                    ..Default::default()
                },
                "gain",
            ),
            (
                SensorSettings {
                    blur_px: 50.0,
                    ..Default::default()
                },
                "blur_px",
            ),
        ] {
            let e = Renderer::new(cam, s, 1).err().unwrap();
            assert!(e.to_string().contains(needle), "{e}");
        }
    }
}
