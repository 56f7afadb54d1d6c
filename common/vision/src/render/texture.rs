//! Grey textures of the room's surfaces, generated from a seed, stored with their mip pyramid
//! so that a pixel far away samples the texture averaged over its footprint (no aliasing).
//!
//! The default texture is a *dead-leaves* image (random occluding shapes whose sizes follow a
//! power law), the classic model of natural-image statistics: it has edges, corners and blobs at
//! every scale from centimetres to metres, so features can be found whatever the distance. On
//! top: 1/f noise inside the shapes, short strokes, and a fine grain.

use serde::{Deserialize, Serialize};
use trifocal_geometry::synthetic::SeededRng;

/// What the room's surfaces look like (TOML: `"dead-leaves"`, `"checker"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TextureKind {
    /// Natural-image-like: shapes of 4 cm - 2.5 m, 1/f noise, strokes, grain.
    DeadLeaves,
    /// A checkerboard of 1 m squares (grey 60 / 190): a test pattern with known edges.
    Checker,
}

/// Side of a checker square, m.
pub const CHECKER_SQUARE_M: f64 = 1.0;
/// The checker's two grey levels (the square whose index sum is even is dark).
pub const CHECKER_GREYS: [u8; 2] = [60, 190];

/// One level of the pyramid.
#[derive(Clone, Debug)]
struct Level {
    w: usize,
    h: usize,
    /// The largest texel coordinates, as floats (the clamps of every lookup).
    max_x: f32,
    max_y: f32,
    data: Vec<u8>,
}

impl Level {
    /// Bilinear sample at continuous texel coordinates of this level (texel (i, j) centred on
    /// (i + 0.5, j + 0.5)), clamped at the edges.
    #[inline(always)]
    fn bilinear(&self, u: f32, v: f32) -> f32 {
        let x = (u - 0.5).clamp(0.0, self.max_x);
        let y = (v - 0.5).clamp(0.0, self.max_y);
        // Non-negative: the cast floors.
        let (x0, y0) = (x as usize, y as usize);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let x1 = (x0 + 1).min(self.w - 1);
        let r0 = y0 * self.w;
        let r1 = (y0 + 1).min(self.h - 1) * self.w;
        let d = &self.data;
        let a = f32::from(d[r0 + x0]) + fx * (f32::from(d[r0 + x1]) - f32::from(d[r0 + x0]));
        let b = f32::from(d[r1 + x0]) + fx * (f32::from(d[r1 + x1]) - f32::from(d[r1 + x0]));
        a + fy * (b - a)
    }

    /// The next coarser level: 2 x 2 box average (an odd last row/column is averaged with
    /// itself).
    fn half(&self) -> Level {
        let (w, h) = (self.w.div_ceil(2), self.h.div_ceil(2));
        let mut data = Vec::with_capacity(w * h);
        for j in 0..h {
            let (r0, r1) = (2 * j, (2 * j + 1).min(self.h - 1));
            for i in 0..w {
                let (c0, c1) = (2 * i, (2 * i + 1).min(self.w - 1));
                let s = u32::from(self.data[r0 * self.w + c0])
                    + u32::from(self.data[r0 * self.w + c1])
                    + u32::from(self.data[r1 * self.w + c0])
                    + u32::from(self.data[r1 * self.w + c1]);
                data.push(((s + 2) / 4) as u8);
            }
        }
        Level::new(w, h, data)
    }

    fn new(w: usize, h: usize, data: Vec<u8>) -> Level {
        Level {
            w,
            h,
            max_x: (w - 1) as f32,
            max_y: (h - 1) as f32,
            data,
        }
    }
}

/// A surface's texture: `size_m` of the surface at `texel_m` per texel, and its pyramid.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Texels per metre.
    per_texel: f32,
    levels: Vec<Level>,
}

impl Texture {
    /// Texels a texture of `size_m` at `texel_m` needs (level 0 only).
    pub fn texels(size_m: (f64, f64), texel_m: f64) -> u64 {
        let w = (size_m.0 / texel_m).ceil().max(1.0);
        let h = (size_m.1 / texel_m).ceil().max(1.0);
        (w * h) as u64
    }

    /// Generates the texture of a surface of `size_m` (width, height) with `texel_m` per texel.
    /// The caller bounds the size (see `World::new`).
    pub fn generate(kind: TextureKind, size_m: (f64, f64), texel_m: f64, seed: u64) -> Texture {
        let w = (size_m.0 / texel_m).ceil().max(1.0) as usize;
        let h = (size_m.1 / texel_m).ceil().max(1.0) as usize;
        let data = match kind {
            TextureKind::DeadLeaves => dead_leaves(w, h, texel_m, seed),
            TextureKind::Checker => checker(w, h, texel_m),
        };
        let mut levels = vec![Level::new(w, h, data)];
        while levels.last().is_some_and(|l| l.w > 1 || l.h > 1) {
            let next = levels.last().expect("not empty").half();
            levels.push(next);
        }
        Texture {
            per_texel: (1.0 / texel_m) as f32,
            levels,
        }
    }

    /// The texture at surface point `uv_m` averaged over a footprint of `footprint_m` (the side
    /// of the area one sample covers): trilinear between the two pyramid levels around it.
    #[inline]
    pub fn sample(&self, uv_m: [f32; 2], footprint_m: f32) -> f32 {
        let (u, v) = (uv_m[0] * self.per_texel, uv_m[1] * self.per_texel);
        let ratio = footprint_m * self.per_texel;
        if !(ratio > 1.0) {
            return self.levels[0].bilinear(u, v);
        }
        // log2 of a float > 1 from its bits: the exponent is the level, the mantissa (linear
        // in [1, 2)) the blend towards the next one. Exact at powers of two, within 0.09 of a
        // level between them, monotonic, and free of libm calls (this runs for every ray).
        let bits = ratio.to_bits();
        let l0 = ((bits >> 23) as usize).saturating_sub(127);
        let frac = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000) - 1.0;
        if l0 + 1 >= self.levels.len() {
            let last = self.levels.len() - 1;
            let s = pow2_neg(last);
            return self.levels[last].bilinear(u * s, v * s);
        }
        let s0 = pow2_neg(l0);
        let a = self.levels[l0].bilinear(u * s0, v * s0);
        let b = self.levels[l0 + 1].bilinear(u * s0 * 0.5, v * s0 * 0.5);
        a + frac * (b - a)
    }

    /// Level `level` of the pyramid as an image (level 0: one element per texel).
    pub fn level(&self, level: usize) -> crate::image::ImageView<'_> {
        let l = &self.levels[level];
        crate::image::ImageView::new(l.w as u32, l.h as u32, l.w, &l.data)
            .expect("a level holds w x h texels")
    }

    /// Level-0 texel (i, j), for tests.
    pub fn texel(&self, i: usize, j: usize) -> u8 {
        let l = &self.levels[0];
        l.data[j.min(l.h - 1) * l.w + i.min(l.w - 1)]
    }

    /// Level-0 size in texels.
    pub fn size(&self) -> (usize, usize) {
        (self.levels[0].w, self.levels[0].h)
    }

    /// Number of pyramid levels.
    pub fn levels(&self) -> usize {
        self.levels.len()
    }

    /// Mean and standard deviation of level `level`, for tests of the texture's statistics.
    pub fn level_stats(&self, level: usize) -> (f64, f64) {
        let d = &self.levels[level].data;
        let n = d.len() as f64;
        let mean = d.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = d
            .iter()
            .map(|&x| (f64::from(x) - mean).powi(2))
            .sum::<f64>()
            / n;
        (mean, var.sqrt())
    }

    /// Bytes held (all levels).
    pub fn bytes(&self) -> usize {
        self.levels.iter().map(|l| l.data.len()).sum()
    }
}

/// 2^-n for a pyramid level n (< 127), exactly.
#[inline]
fn pow2_neg(n: usize) -> f32 {
    f32::from_bits(((127 - n.min(126)) as u32) << 23)
}

fn checker(w: usize, h: usize, texel_m: f64) -> Vec<u8> {
    let mut data = vec![0u8; w * h];
    for j in 0..h {
        let sj = (((j as f64 + 0.5) * texel_m) / CHECKER_SQUARE_M).floor() as i64;
        for i in 0..w {
            let si = (((i as f64 + 0.5) * texel_m) / CHECKER_SQUARE_M).floor() as i64;
            data[j * w + i] = CHECKER_GREYS[((si + sj) & 1) as usize];
        }
    }
    data
}

/// Shape sizes (half extent), m: from centimetres (seen up close) to metres (seen across the
/// room).
const LEAF_SIZE_M: (f64, f64) = (0.02, 1.25);
/// How many times the shapes cover the surface on average (the later ones on top).
const LEAF_COVERAGE: f64 = 2.5;
/// Amplitude (grey levels) of the 1/f noise at its coarsest scale, and that scale (m).
const NOISE_AMPLITUDE: f32 = 14.0;
const NOISE_COARSEST_M: f64 = 2.56;
/// Short strokes per m², and the fine grain's amplitude (grey levels, uniform).
const STROKES_PER_M2: f64 = 3.0;
const GRAIN: f32 = 5.0;

fn dead_leaves(w: usize, h: usize, texel_m: f64, seed: u64) -> Vec<u8> {
    let mut rng = SeededRng::new(seed);
    let mut leaves = vec![128u8; w * h];
    let area_m2 = w as f64 * h as f64 * texel_m * texel_m;
    // Half sizes r with density ~ r^-3 (scale invariance of the dead-leaves model): inverse CDF.
    let (r_lo, r_hi) = LEAF_SIZE_M;
    let (a, b) = (r_lo.powi(-2), r_hi.powi(-2));
    let draw_r = |rng: &mut SeededRng| (a - rng.uniform() * (a - b)).powf(-0.5);
    // Mean shape area under that law: E[r^2] = 2 ln(r_hi/r_lo) / (a - b), times ~3 for the
    // shapes' area per r^2 (rectangles 4 r^2 with aspect, ellipses pi r^2).
    let mean_area = 3.0 * 2.0 * (r_hi / r_lo).ln() / (a - b);
    let count = (LEAF_COVERAGE * area_m2 / mean_area).ceil() as usize;
    let inv = 1.0 / texel_m;
    for _ in 0..count {
        let cx = rng.uniform() * w as f64;
        let cy = rng.uniform() * h as f64;
        let r = draw_r(&mut rng) * inv;
        let aspect = rng.range(0.4, 1.0);
        let grey = rng.range(25.0, 230.0) as u8;
        let angle = rng.range(0.0, std::f64::consts::PI);
        match rng.below(3) {
            0 => fill_rect(&mut leaves, w, h, cx, cy, r, r * aspect, 0.0, grey),
            1 => fill_rect(&mut leaves, w, h, cx, cy, r, r * aspect, angle, grey),
            _ => fill_ellipse(&mut leaves, w, h, cx, cy, r, r * aspect, angle, grey),
        }
    }
    // Strokes: thin rotated bars 10-60 cm long, 1-3 cm wide.
    let strokes = (STROKES_PER_M2 * area_m2).ceil() as usize;
    for _ in 0..strokes {
        let cx = rng.uniform() * w as f64;
        let cy = rng.uniform() * h as f64;
        let half_len = rng.range(0.05, 0.3) * inv;
        let half_wid = rng.range(0.005, 0.015) * inv;
        let angle = rng.range(0.0, std::f64::consts::PI);
        let grey = if rng.uniform() < 0.5 { 15 } else { 240 };
        fill_rect(&mut leaves, w, h, cx, cy, half_len, half_wid, angle, grey);
    }
    // 1/f noise and grain on top, so that no shape is flat.
    let noise = pink_noise(w, h, texel_m, &mut rng);
    let mut grain = SeededRng::new(seed ^ 0x6772_6169_6e00_0001);
    leaves
        .iter()
        .zip(noise)
        .map(|(&leaf, n)| {
            let g = (grain.uniform() as f32 * 2.0 - 1.0) * GRAIN;
            (f32::from(leaf) + n + g).round().clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// Fills a (rotated) rectangle of half sides `hx`, `hy` (texels) centred on (cx, cy).
#[allow(clippy::too_many_arguments)]
fn fill_rect(
    data: &mut [u8],
    w: usize,
    h: usize,
    cx: f64,
    cy: f64,
    hx: f64,
    hy: f64,
    angle: f64,
    grey: u8,
) {
    let (s, c) = angle.sin_cos();
    let ex = hx * c.abs() + hy * s.abs();
    let ey = hx * s.abs() + hy * c.abs();
    for_box(w, h, cx, cy, ex, ey, |i, j, dx, dy| {
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        if lx.abs() <= hx && ly.abs() <= hy {
            data[j * w + i] = grey;
        }
    });
}

#[allow(clippy::too_many_arguments)]
fn fill_ellipse(
    data: &mut [u8],
    w: usize,
    h: usize,
    cx: f64,
    cy: f64,
    ax: f64,
    ay: f64,
    angle: f64,
    grey: u8,
) {
    let (s, c) = angle.sin_cos();
    let e = ax.max(ay);
    let (ix, iy) = (1.0 / (ax * ax), 1.0 / (ay * ay));
    for_box(w, h, cx, cy, e, e, |i, j, dx, dy| {
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        if lx * lx * ix + ly * ly * iy <= 1.0 {
            data[j * w + i] = grey;
        }
    });
}

/// Calls `f(i, j, dx, dy)` for every texel whose centre lies in the box of half extents
/// (ex, ey) around (cx, cy), with its offset from the centre.
fn for_box(
    w: usize,
    h: usize,
    cx: f64,
    cy: f64,
    ex: f64,
    ey: f64,
    mut f: impl FnMut(usize, usize, f64, f64),
) {
    let i0 = (cx - ex - 0.5).ceil().max(0.0) as usize;
    let i1 = ((cx + ex - 0.5).floor().max(-1.0) + 1.0).min(w as f64) as usize;
    let j0 = (cy - ey - 0.5).ceil().max(0.0) as usize;
    let j1 = ((cy + ey - 0.5).floor().max(-1.0) + 1.0).min(h as f64) as usize;
    for j in j0..j1 {
        let dy = j as f64 + 0.5 - cy;
        for i in i0..i1 {
            f(i, j, i as f64 + 0.5 - cx, dy);
        }
    }
}

/// Zero-mean 1/f noise (grey levels): a coarse random grid refined by doubling, each finer
/// octave adding half the amplitude of the one above, down to 4 texels; then bilinear up to
/// the texel grid.
fn pink_noise(w: usize, h: usize, texel_m: f64, rng: &mut SeededRng) -> Vec<f32> {
    // Octave spacing in texels: the coarsest a power of two near NOISE_COARSEST_M.
    let coarsest = ((NOISE_COARSEST_M / texel_m).log2().round().max(2.0)) as u32;
    let mut spacing = 1usize << coarsest;
    let mut amp = NOISE_AMPLITUDE;
    let (mut gw, mut gh) = (w / spacing + 2, h / spacing + 2);
    let mut grid: Vec<f32> = (0..gw * gh).map(|_| (rng.normal() as f32) * amp).collect();
    while spacing > 4 {
        spacing /= 2;
        amp *= 0.5;
        let (nw, nh) = (w / spacing + 2, h / spacing + 2);
        let mut next = vec![0.0f32; nw * nh];
        for j in 0..nh {
            for i in 0..nw {
                let up = bilerp(&grid, gw, gh, i as f32 * 0.5, j as f32 * 0.5);
                next[j * nw + i] = up + (rng.normal() as f32) * amp;
            }
        }
        grid = next;
        (gw, gh) = (nw, nh);
    }
    let s = 1.0 / spacing as f32;
    let mut out = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            out.push(bilerp(&grid, gw, gh, i as f32 * s, j as f32 * s));
        }
    }
    out
}

#[inline]
fn bilerp(grid: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let (x0, y0) = ((x as usize).min(w - 2), (y as usize).min(h - 2));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let r0 = y0 * w;
    let r1 = r0 + w;
    let a = grid[r0 + x0] + fx * (grid[r0 + x0 + 1] - grid[r0 + x0]);
    let b = grid[r1 + x0] + fx * (grid[r1 + x0 + 1] - grid[r1 + x0]);
    a + fy * (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pyramid_halves_down_to_one_texel() {
        let t = Texture::generate(TextureKind::Checker, (3.0, 1.0), 0.01, 1);
        assert_eq!(t.size(), (300, 100));
        // 300 -> 150 -> 75 -> 38 -> 19 -> 10 -> 5 -> 3 -> 2 -> 1: 10 levels.
        assert_eq!(t.levels(), 10);
        // Far away, a texture is its mean grey (exact when the sides are powers of two).
        let t = Texture::generate(TextureKind::Checker, (2.56, 1.28), 0.01, 1);
        let far = t.sample([1.5, 0.5], 10.0);
        let (mean, _) = t.level_stats(0);
        // (Each level rounds to a grey level: within one or two of the mean.)
        assert!((f64::from(far) - mean).abs() < 1.5, "{far} vs {mean}");
    }

    #[test]
    fn up_close_a_sample_is_the_texel() {
        let t = Texture::generate(TextureKind::DeadLeaves, (1.0, 1.0), 0.01, 7);
        for (i, j) in [(3, 5), (50, 50), (99, 0)] {
            let uv = [(i as f32 + 0.5) * 0.01, (j as f32 + 0.5) * 0.01];
            let s = t.sample(uv, 0.005);
            assert!((s - f32::from(t.texel(i, j))).abs() < 1e-3, "{s}");
        }
    }

    #[test]
    fn checker_squares_are_a_metre() {
        let t = Texture::generate(TextureKind::Checker, (3.0, 2.0), 0.01, 1);
        assert_eq!(t.texel(50, 50), CHECKER_GREYS[0]);
        assert_eq!(t.texel(150, 50), CHECKER_GREYS[1]);
        assert_eq!(t.texel(150, 150), CHECKER_GREYS[0]);
    }
}
