//! The image pyramid the tracker aligns over: a 5-tap binomial filter, then every other
//! element; element `(i, j)` of level `l` sits at pixel `(2^l i, 2^l j)` of the image (the
//! crate's pixel convention at every level).

use crate::image::ImageView;

/// One pyramid level as floats.
#[derive(Clone, Debug, Default)]
pub(crate) struct Plane {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) data: Vec<f32>,
}

impl Plane {
    /// Whether a window of half side `h` (plus one for the bilinear neighbour) around the
    /// point stays inside.
    #[inline]
    pub(crate) fn contains(&self, x: f32, y: f32, reach: f32) -> bool {
        x - reach >= 0.0
            && y - reach >= 0.0
            && x + reach < (self.width - 1) as f32
            && y + reach < (self.height - 1) as f32
    }

    /// Bilinear value at a continuous position; the caller keeps it inside (see
    /// [`Plane::contains`]).
    #[inline]
    pub(crate) fn sample(&self, x: f32, y: f32) -> f32 {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let i = y0 as usize * self.width + x0 as usize;
        let d = &self.data;
        let top = d[i] + fx * (d[i + 1] - d[i]);
        let bottom = d[i + self.width] + fx * (d[i + self.width + 1] - d[i + self.width]);
        top + fy * (bottom - top)
    }
}

/// An image and its reduced copies; buffers are kept between frames of one size.
#[derive(Clone, Debug, Default)]
pub(crate) struct Pyramid {
    pub(crate) levels: Vec<Plane>,
    scratch: Vec<f32>,
}

impl Pyramid {
    pub(crate) fn build(&mut self, image: &ImageView<'_>, levels: usize) {
        let (w, h) = (image.width() as usize, image.height() as usize);
        self.levels.resize_with(levels, Plane::default);
        let base = &mut self.levels[0];
        base.width = w;
        base.height = h;
        base.data.resize(w * h, 0.0);
        for j in 0..h {
            let row = image.row(j as u32);
            for (d, &s) in base.data[j * w..(j + 1) * w].iter_mut().zip(row) {
                *d = f32::from(s);
            }
        }
        for l in 1..levels {
            let (prev, rest) = self.levels.split_at_mut(l);
            reduce(&prev[l - 1], &mut rest[0], &mut self.scratch);
        }
    }
}

/// `dst` = `src` filtered by the binomial kernel (1 4 6 4 1) / 16 in both directions, every
/// other element (borders replicated).
fn reduce(src: &Plane, dst: &mut Plane, scratch: &mut Vec<f32>) {
    let (w, h) = (src.width, src.height);
    let (w2, h2) = (w.div_ceil(2), h.div_ceil(2));
    // Horizontal pass at the kept columns, every row.
    scratch.resize(w2 * h, 0.0);
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    for j in 0..h {
        let row = &src.data[j * w..(j + 1) * w];
        for i2 in 0..w2 {
            let c = (2 * i2) as isize;
            let v = if c >= 2 && (c as usize) + 2 < w {
                let c = c as usize;
                row[c - 2] + 4.0 * row[c - 1] + 6.0 * row[c] + 4.0 * row[c + 1] + row[c + 2]
            } else {
                row[clamp(c - 2, w)]
                    + 4.0 * row[clamp(c - 1, w)]
                    + 6.0 * row[clamp(c, w)]
                    + 4.0 * row[clamp(c + 1, w)]
                    + row[clamp(c + 2, w)]
            };
            scratch[j * w2 + i2] = v;
        }
    }
    dst.width = w2;
    dst.height = h2;
    dst.data.resize(w2 * h2, 0.0);
    for j2 in 0..h2 {
        let c = (2 * j2) as isize;
        let rows = [-2, -1, 0, 1, 2].map(|d| clamp(c + d, h) * w2);
        for i2 in 0..w2 {
            let s = |k: usize| scratch[rows[k] + i2];
            dst.data[j2 * w2 + i2] =
                (s(0) + 4.0 * s(1) + 6.0 * s(2) + 4.0 * s(3) + s(4)) * (1.0 / 256.0);
        }
    }
}
