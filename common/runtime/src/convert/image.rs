//! Image samples <-> `trifocal_vision::image` views: a received image is read in place, after
//! its header has been checked against the bytes the sample carries.

use trifocal_msgs::{ImageHeader, ImageHeaderError};
use trifocal_vision::image::ImageView;

/// The image a received sample carries, borrowed from the sample: `Err` when its header and its
/// bytes disagree (unknown format, absurd size, a stride below the width, a truncated slice).
pub fn image_from_msg<'a>(
    header: &ImageHeader,
    pixels: &'a [u8],
) -> Result<ImageView<'a>, ImageHeaderError> {
    header.check(pixels.len())?;
    Ok(
        ImageView::new(header.width, header.height, header.stride as usize, pixels)
            .expect("ImageHeader::check is ImageView's check and more"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use trifocal_msgs::Header;

    #[test]
    fn a_received_image_is_read_in_place_once_checked() {
        let pixels: Vec<u8> = (0..=255).cycle().take(64 * 48).collect();
        let h = ImageHeader::mono8(Header::new(1, 2, 3), 0.3, 64, 48);
        let view = image_from_msg(&h, &pixels).unwrap();
        assert_eq!(view.get(10, 1), pixels[64 + 10]);
        assert!(std::ptr::eq(view.row(0).as_ptr(), pixels.as_ptr()));
        let e = image_from_msg(&h, &pixels[..100]).unwrap_err();
        assert_eq!(
            e,
            ImageHeaderError::Truncated {
                need: 3072,
                got: 100
            }
        );
        let e = image_from_msg(&ImageHeader { format: 7, ..h }, &pixels).unwrap_err();
        assert_eq!(e, ImageHeaderError::UnknownFormat(7));
    }
}
