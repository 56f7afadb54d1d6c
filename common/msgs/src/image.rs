//! Images: a sample whose payload is the pixels, an iceoryx2 dynamic slice of bytes (`[u8]`),
//! with an [`ImageHeader`] as its user header. A camera loans a slice of `stride x height`
//! bytes and writes the pixels in place; subscribers read them in place. Two topics carry
//! images: [`IMAGE`] (a frame every tick) and [`TARGET_IMAGE`] (the teach image, once, kept
//! for late subscribers).

use crate::{Header, PlainOldDataWithoutPadding, Topic, ZeroCopySend, Zeroable};

/// Values of [`ImageHeader::format`].
pub mod pixel_format {
    /// One byte per pixel, grey level 0 (black) - 255 (white).
    pub const MONO8: u32 = 1;
}

/// Largest image a sample may carry: 4096 x 2048 pixels (mono8: 8 MiB); cameras of the
/// method are 800 x 600 to 2048 x 1536.
pub const MAX_IMAGE_WIDTH: u32 = 4096;
pub const MAX_IMAGE_HEIGHT: u32 = 2048;
/// Largest row stride, bytes (a row padded to 4 KiB at most).
pub const MAX_IMAGE_STRIDE: u32 = 4096;

/// The user header of an image sample (56 bytes).
#[repr(C)]
#[derive(
    Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding,
)]
#[type_name("trifocal_servo/ImageHeader/v2")]
pub struct ImageHeader {
    /// `seq` = frame number as for `FeatureFrame` (0 for the teach image), `capture_ns` = the
    /// exposure.
    pub header: Header,
    /// Capture time, s, as `FeatureFrame::time_s`.
    pub time_s: f64,
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from the start of one row to the next, >= width; the slice holds at least
    /// `stride x (height - 1) + width` bytes.
    pub stride: u32,
    /// A [`pixel_format`] value.
    pub format: u32,
}

const _: () = assert!(core::mem::size_of::<ImageHeader>() == 56);
const _: () = assert!(core::mem::align_of::<ImageHeader>() == 8);

/// Why an image sample cannot be read as the image its header announces.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ImageHeaderError {
    UnknownFormat(u32),
    Size { width: u32, height: u32 },
    Stride { stride: u32, width: u32 },
    Truncated { need: usize, got: usize },
}

impl core::fmt::Display for ImageHeaderError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::UnknownFormat(x) => write!(
                f,
                "pixel format {x} is not one this contract knows (1 = mono8)"
            ),
            Self::Size { width, height } => write!(
                f,
                "an image of {width} x {height} px: each side must be 1 to \
                 {MAX_IMAGE_WIDTH} x {MAX_IMAGE_HEIGHT}"
            ),
            Self::Stride { stride, width } => write!(
                f,
                "row stride {stride} B for rows of {width} px: it must be in [width, \
                 {MAX_IMAGE_STRIDE}]"
            ),
            Self::Truncated { need, got } => {
                write!(f, "the image needs {need} B, the sample carries {got}")
            }
        }
    }
}

impl std::error::Error for ImageHeaderError {}

impl ImageHeader {
    /// The header of a mono8 image with a tight stride.
    pub const fn mono8(header: Header, time_s: f64, width: u32, height: u32) -> Self {
        Self {
            header,
            time_s,
            width,
            height,
            stride: width,
            format: pixel_format::MONO8,
        }
    }

    /// Bytes the pixels take: `stride x (height - 1) + width` (0 for an empty image).
    pub const fn payload_len(&self) -> usize {
        if self.height == 0 {
            return 0;
        }
        self.stride as usize * (self.height as usize - 1) + self.width as usize
    }

    /// `Ok` when a payload of `len` bytes holds the image this header announces.
    pub fn check(&self, len: usize) -> Result<(), ImageHeaderError> {
        if self.format != pixel_format::MONO8 {
            return Err(ImageHeaderError::UnknownFormat(self.format));
        }
        if !(1..=MAX_IMAGE_WIDTH).contains(&self.width)
            || !(1..=MAX_IMAGE_HEIGHT).contains(&self.height)
        {
            return Err(ImageHeaderError::Size {
                width: self.width,
                height: self.height,
            });
        }
        if self.stride < self.width || self.stride > MAX_IMAGE_STRIDE {
            return Err(ImageHeaderError::Stride {
                stride: self.stride,
                width: self.width,
            });
        }
        let need = self.payload_len();
        if len < need {
            return Err(ImageHeaderError::Truncated { need, got: len });
        }
        Ok(())
    }
}

// Images are large: no history beyond the teach image, two in a subscriber's queue (a tracker
// takes the latest; an older frame is dropped, never queued up).
/// Every frame, as the camera exposes it.
pub const IMAGE: Topic = Topic {
    name: "image",
    service: "trifocal_servo/image",
    event: "trifocal_servo/image/event",
    history: 0,
    buffer: 2,
    max_publishers: 1,
    max_subscribers: 4,
};

/// The teach image (the view from the target pose), once; kept for a subscriber that connects
/// later.
pub const TARGET_IMAGE: Topic = Topic {
    name: "target_image",
    service: "trifocal_servo/target_image",
    event: "trifocal_servo/target_image/event",
    history: 1,
    buffer: 1,
    max_publishers: 1,
    max_subscribers: 4,
};

/// The image topics.
pub const IMAGE_TOPICS: [Topic; 2] = [IMAGE, TARGET_IMAGE];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_checks_its_payload() {
        let h = ImageHeader::mono8(Header::new(3, 10, 1), 0.9, 800, 600);
        assert_eq!(h.payload_len(), 480_000);
        assert_eq!(h.check(480_000), Ok(()));
        assert_eq!(
            h.check(479_999),
            Err(ImageHeaderError::Truncated {
                need: 480_000,
                got: 479_999
            })
        );
        let padded = ImageHeader { stride: 832, ..h };
        assert_eq!(padded.payload_len(), 832 * 599 + 800);
        for (bad, needle) in [
            (ImageHeader { format: 0, ..h }, "pixel format 0"),
            (ImageHeader { width: 0, ..h }, "0 x 600"),
            (ImageHeader { height: 4000, ..h }, "800 x 4000"),
            (
                ImageHeader {
                    width: 5000,
                    stride: 5000,
                    ..h
                },
                "5000 x 600",
            ),
            (ImageHeader { stride: 799, ..h }, "row stride 799"),
        ] {
            let e = bad.check(10_000_000).unwrap_err();
            assert!(e.to_string().contains(needle), "{e}");
        }
        // The largest image fits.
        let max = ImageHeader::mono8(h.header, 0.0, MAX_IMAGE_WIDTH, MAX_IMAGE_HEIGHT);
        assert_eq!(max.check(4096 * 2048), Ok(()));
    }

    #[test]
    fn image_topics_follow_the_naming_rule() {
        for t in IMAGE_TOPICS {
            assert_eq!(t.service, format!("trifocal_servo/{}", t.name));
            assert_eq!(t.event, format!("{}/event", t.service));
            assert!(t.history <= t.buffer);
            assert_eq!(Topic::by_name(t.name), Some(t));
            assert!(!crate::ALL_TOPICS.contains(&t), "not a fixed-size topic");
        }
    }
}
