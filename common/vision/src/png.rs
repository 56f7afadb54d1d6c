//! Images as PNG files: a run directory's rendered frames, recorded images read back. Grey
//! (8-bit) is written, or grey with coloured marks over it (RGB); grey, grey + alpha, RGB and RGBA of 8 bits are read (colour as luma,
//! Rec. 601), with a size limit so that a hostile file cannot ask for gigabytes.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use thiserror::Error;

use crate::image::{Image, ImageView};

/// Largest image read, pixels (the contract's largest image is 2048 x 1536).
pub const MAX_READ_PIXELS: u64 = 4096 * 4096;

#[derive(Debug, Error)]
pub enum PngError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a PNG this project reads: {reason}")]
    Decode { path: String, reason: String },
    #[error("{path}: cannot write the PNG: {reason}")]
    Encode { path: String, reason: String },
}

/// Writes `image` as an 8-bit grey PNG.
pub fn write_png(image: &ImageView<'_>, path: &Path) -> Result<(), PngError> {
    let rows = (0..image.height()).map(|j| image.row(j));
    encode(
        path,
        image.width(),
        image.height(),
        png::ColorType::Grayscale,
        rows,
    )
}

/// Writes 8-bit rows of `colour` as a PNG, streamed.
fn encode<'a>(
    path: &Path,
    width: u32,
    height: u32,
    colour: png::ColorType,
    rows: impl Iterator<Item = &'a [u8]>,
) -> Result<(), PngError> {
    let shown = path.display().to_string();
    let file = File::create(path).map_err(|source| PngError::Io {
        path: shown.clone(),
        source,
    })?;
    let encode = |e: png::EncodingError| PngError::Encode {
        path: shown.clone(),
        reason: e.to_string(),
    };
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
    encoder.set_color(colour);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(encode)?;
    let mut stream = writer.stream_writer().map_err(encode)?;
    for row in rows {
        std::io::Write::write_all(&mut stream, row).map_err(|source| PngError::Io {
            path: shown.clone(),
            source,
        })?;
    }
    stream.finish().map_err(encode)
}

/// A mark drawn over an image by [`write_png_with_marks`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mark {
    /// Continuous pixel of its centre.
    pub pixel: glam::DVec2,
    pub colour: [u8; 3],
    pub shape: Shape,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// A filled disc of radius 2 px.
    Dot,
    /// A ring of radius 6 px.
    Ring,
}

/// Writes `image` as an RGB PNG with `marks` drawn over it (marks outside the image are left
/// out): features over the frame they were found in.
pub fn write_png_with_marks(
    image: &ImageView<'_>,
    marks: &[Mark],
    path: &Path,
) -> Result<(), PngError> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for j in 0..image.height() {
        rgb.extend(image.row(j).iter().flat_map(|&v| [v, v, v]));
    }
    for m in marks {
        let (r_in, r_out): (f64, f64) = match m.shape {
            Shape::Dot => (-1.0, 2.0),
            Shape::Ring => (5.0, 6.5),
        };
        let (cx, cy) = (m.pixel.x, m.pixel.y);
        if !(cx.is_finite() && cy.is_finite()) {
            continue;
        }
        let reach = r_out.ceil() as i64;
        for dj in -reach..=reach {
            for di in -reach..=reach {
                let (i, j) = (cx.round() as i64 + di, cy.round() as i64 + dj);
                if i < 0 || j < 0 || i >= w as i64 || j >= h as i64 {
                    continue;
                }
                let d = ((i as f64 - cx).powi(2) + (j as f64 - cy).powi(2)).sqrt();
                if d > r_in && d <= r_out {
                    let at = (j as usize * w + i as usize) * 3;
                    rgb[at..at + 3].copy_from_slice(&m.colour);
                }
            }
        }
    }
    encode(
        path,
        image.width(),
        image.height(),
        png::ColorType::Rgb,
        rgb.chunks_exact(w * 3),
    )
}

/// Reads a PNG as a grey image.
pub fn read_png(path: &Path) -> Result<Image, PngError> {
    let shown = path.display().to_string();
    let decode = |reason: String| PngError::Decode {
        path: shown.clone(),
        reason,
    };
    let file = File::open(path).map_err(|source| PngError::Io {
        path: shown.clone(),
        source,
    })?;
    let mut decoder = png::Decoder::new_with_limits(
        BufReader::new(file),
        png::Limits {
            bytes: (MAX_READ_PIXELS * 4) as usize,
        },
    );
    // 16-bit samples become 8-bit, palettes become RGB.
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().map_err(|e| decode(e.to_string()))?;
    let (w, h) = (reader.info().width, reader.info().height);
    if u64::from(w) * u64::from(h) > MAX_READ_PIXELS {
        return Err(decode(format!(
            "{w} x {h} px is more than the {MAX_READ_PIXELS} pixels read"
        )));
    }
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| decode(e.to_string()))?;
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => return Err(decode(format!("colour type {other:?}"))),
    };
    let mut image = Image::new(w, h).map_err(|e| decode(e.to_string()))?;
    let mut out = image.view_mut();
    for j in 0..h {
        let src = &buf[j as usize * info.line_size..][..w as usize * channels];
        let row = out.row_mut(j);
        for (i, px) in src.chunks_exact(channels).enumerate() {
            row[i] = match channels {
                1 | 2 => px[0],
                _ => {
                    let y = 0.299 * f32::from(px[0])
                        + 0.587 * f32::from(px[1])
                        + 0.114 * f32::from(px[2]);
                    (y + 0.5) as u8
                }
            };
        }
    }
    Ok(image)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory for one test, removed when dropped.
    struct TempDir(std::path::PathBuf);

    impl TempDir {
        fn new(test: &str) -> Self {
            let d =
                std::env::temp_dir().join(format!("trifocal-png-{test}-{}", std::process::id()));
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }

        fn join(&self, name: &str) -> std::path::PathBuf {
            self.0.join(name)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn a_grey_image_survives_the_round_trip() {
        let mut img = Image::new(37, 11).unwrap();
        {
            let mut v = img.view_mut();
            for j in 0..11 {
                for (i, p) in v.row_mut(j).iter_mut().enumerate() {
                    *p = (i * 7 + j as usize * 13) as u8;
                }
            }
        }
        let dir = TempDir::new("round");
        let path = dir.join("round.png");
        write_png(&img.view(), &path).unwrap();
        assert_eq!(read_png(&path).unwrap(), img);
    }

    #[test]
    fn colour_is_read_as_luma_and_garbage_is_an_error() {
        let dir = TempDir::new("rgb");
        let path = dir.join("rgb.png");
        {
            let file = File::create(&path).unwrap();
            let mut e = png::Encoder::new(BufWriter::new(file), 2, 1);
            e.set_color(png::ColorType::Rgb);
            e.set_depth(png::BitDepth::Eight);
            let mut w = e.write_header().unwrap();
            w.write_image_data(&[255, 0, 0, 0, 0, 255]).unwrap();
        }
        let img = read_png(&path).unwrap();
        assert_eq!(img.data(), &[76, 29]);
        let bad = dir.join("bad.png");
        std::fs::write(&bad, b"not a png at all").unwrap();
        let e = read_png(&bad).unwrap_err();
        assert!(
            e.to_string().contains("not a PNG this project reads"),
            "{e}"
        );
        let e = read_png(&dir.join("missing.png")).unwrap_err();
        assert!(matches!(e, PngError::Io { .. }), "{e}");
        // A truncated file.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.join("cut.png");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        assert!(read_png(&cut).is_err());
    }
}
