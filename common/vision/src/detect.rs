//! Keypoints with descriptors, for the wide-baseline association of the teach image with the
//! initial image (once per run): SIFT, by `kornia-imgproc` (pure Rust; the same keypoints and
//! descriptors as OpenCV's SIFT on the project's rendered images, measured).
//!
//! Keypoint pixels follow the crate's convention (element (i, j) centred on pixel (i, j)),
//! checked against the renderer's ground truth: at the native resolution they need no shift;
//! SIFT's doubled first octave puts them a quarter pixel down-right, which [`Detector`] removes.

use glam::DVec2;
use kornia_imgproc::features::{FirstOctave, SiftConfig, SiftWorkspace, sift_detect_and_compute};
use thiserror::Error;

use crate::image::ImageView;

/// Length of a SIFT descriptor.
pub const DESCRIPTOR_LEN: usize = 128;

/// Where SIFT's scale space starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resolution {
    /// At the image's own resolution: fewer, stronger keypoints, ~4x faster.
    Native,
    /// At twice the resolution (SIFT's and OpenCV's default): ~3x the keypoints, the fine
    /// texture's too.
    Double,
}

/// The shift of a doubled first octave's keypoints (measured against the renderer's ground
/// truth, and documented by kornia as a quarter pixel from its 2x upsampling).
const DOUBLE_OFFSET_PX: f64 = 0.25;

/// One keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Continuous pixel of the camera model.
    pub pixel: DVec2,
    /// Diameter of the neighbourhood the descriptor describes, px.
    pub size: f32,
    /// Dominant gradient orientation, deg.
    pub angle: f32,
    /// Contrast at the extremum.
    pub response: f32,
}

/// The keypoints of an image and their descriptors (same order).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Features {
    pub keypoints: Vec<Keypoint>,
    pub descriptors: Vec<[f32; DESCRIPTOR_LEN]>,
}

impl Features {
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum DetectError {
    #[error("SIFT refused the image: {0}")]
    Sift(String),
}

/// A SIFT detector with its buffers kept between images.
pub struct Detector {
    resolution: Resolution,
    config: SiftConfig,
    workspace: SiftWorkspace,
    grey: Vec<f32>,
}

impl Detector {
    pub fn new(resolution: Resolution) -> Self {
        Self {
            resolution,
            config: SiftConfig::default(),
            workspace: SiftWorkspace::new(),
            grey: Vec::new(),
        }
    }

    /// The keypoints of `image`. A flat (all black, saturated) image has none: not an error
    /// here, the association reports too few matches.
    pub fn detect(&mut self, image: &ImageView<'_>) -> Result<Features, DetectError> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        // The crate reads grey levels 0..255 as f32, rows packed.
        self.grey.clear();
        for j in 0..image.height() {
            self.grey.extend(image.row(j).iter().map(|&v| f32::from(v)));
        }
        let first = match self.resolution {
            Resolution::Native => FirstOctave::Native,
            Resolution::Double => FirstOctave::Double,
        };
        let found = sift_detect_and_compute(
            &mut self.workspace,
            &self.grey,
            w,
            h,
            &self.config,
            first,
            usize::MAX,
            false,
        )
        .map_err(|e| DetectError::Sift(format!("{e:?}")))?;
        let offset = match self.resolution {
            Resolution::Native => 0.0,
            Resolution::Double => DOUBLE_OFFSET_PX,
        };
        let keypoints = found
            .keypoints
            .iter()
            .map(|k| Keypoint {
                pixel: DVec2::new(f64::from(k.x) - offset, f64::from(k.y) - offset),
                size: k.size,
                angle: k.angle,
                response: k.response,
            })
            .collect();
        let descriptors = found
            .descriptors
            .chunks_exact(DESCRIPTOR_LEN)
            .map(|d| d.try_into().expect("chunks of DESCRIPTOR_LEN"))
            .collect();
        Ok(Features {
            keypoints,
            descriptors,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Image;

    #[test]
    fn a_flat_image_has_no_keypoints() {
        let img = Image::new(64, 48).unwrap();
        let f = Detector::new(Resolution::Native)
            .detect(&img.view())
            .unwrap();
        assert!(f.is_empty());
        assert_eq!(f.descriptors.len(), 0);
    }
}
