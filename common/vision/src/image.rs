//! Grey images: an owned [`Image`] and borrowed views with a row stride, the layout an image
//! message carries (rows of `stride` bytes, the first `width` of each used).

use thiserror::Error;

/// Why a buffer is not an image of the stated size.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ImageError {
    #[error("an image needs at least one row and one column, got {width} x {height}")]
    Empty { width: u32, height: u32 },
    #[error("row stride {stride} B is shorter than a row of {width} px")]
    StrideTooSmall { stride: usize, width: u32 },
    #[error(
        "{width} x {height} px with a stride of {stride} B needs {need} B, the buffer has {got}"
    )]
    Truncated {
        width: u32,
        height: u32,
        stride: usize,
        need: usize,
        got: usize,
    },
    #[error("expected a {want_w} x {want_h} image, got {width} x {height}")]
    WrongSize {
        width: u32,
        height: u32,
        want_w: u32,
        want_h: u32,
    },
}

/// Bytes a `width` x `height` mono8 image with `stride` needs: the last row need not be padded.
pub fn required_len(width: u32, height: u32, stride: usize) -> Result<usize, ImageError> {
    if width == 0 || height == 0 {
        return Err(ImageError::Empty { width, height });
    }
    if stride < width as usize {
        return Err(ImageError::StrideTooSmall { stride, width });
    }
    Ok(stride * (height as usize - 1) + width as usize)
}

fn check(width: u32, height: u32, stride: usize, got: usize) -> Result<(), ImageError> {
    let need = required_len(width, height, stride)?;
    if got < need {
        return Err(ImageError::Truncated {
            width,
            height,
            stride,
            need,
            got,
        });
    }
    Ok(())
}

/// A borrowed mono8 image.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a> {
    width: u32,
    height: u32,
    stride: usize,
    data: &'a [u8],
}

impl<'a> ImageView<'a> {
    /// A view of `data` as `height` rows of `stride` bytes, `width` of them pixels.
    pub fn new(width: u32, height: u32, stride: usize, data: &'a [u8]) -> Result<Self, ImageError> {
        check(width, height, stride, data.len())?;
        Ok(Self {
            width,
            height,
            stride,
            data,
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Row `j` (its `width` pixels). Panics if `j >= height`, as slice indexing does.
    pub fn row(&self, j: u32) -> &'a [u8] {
        let start = j as usize * self.stride;
        &self.data[start..start + self.width as usize]
    }

    /// The pixel of column `i`, row `j`.
    pub fn get(&self, i: u32, j: u32) -> u8 {
        self.row(j)[i as usize]
    }

    /// An owned copy with a tight stride.
    pub fn to_image(&self) -> Image {
        let mut data = Vec::with_capacity(self.width as usize * self.height as usize);
        for j in 0..self.height {
            data.extend_from_slice(self.row(j));
        }
        Image {
            width: self.width,
            height: self.height,
            data,
        }
    }

    /// `Err` unless this image is `width` x `height`.
    pub fn expect_size(&self, width: u32, height: u32) -> Result<(), ImageError> {
        if (self.width, self.height) != (width, height) {
            return Err(ImageError::WrongSize {
                width: self.width,
                height: self.height,
                want_w: width,
                want_h: height,
            });
        }
        Ok(())
    }
}

/// A mutable borrowed mono8 image (a loaned message payload, or an [`Image`]'s buffer).
#[derive(Debug)]
pub struct ImageViewMut<'a> {
    width: u32,
    height: u32,
    stride: usize,
    data: &'a mut [u8],
}

impl<'a> ImageViewMut<'a> {
    pub fn new(
        width: u32,
        height: u32,
        stride: usize,
        data: &'a mut [u8],
    ) -> Result<Self, ImageError> {
        check(width, height, stride, data.len())?;
        Ok(Self {
            width,
            height,
            stride,
            data,
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Row `j`, mutable.
    pub fn row_mut(&mut self, j: u32) -> &mut [u8] {
        let start = j as usize * self.stride;
        &mut self.data[start..start + self.width as usize]
    }

    pub fn as_view(&self) -> ImageView<'_> {
        ImageView {
            width: self.width,
            height: self.height,
            stride: self.stride,
            data: self.data,
        }
    }
}

/// An owned mono8 image with a tight stride (`stride = width`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl Image {
    /// A black image. `Err` for a zero size.
    pub fn new(width: u32, height: u32) -> Result<Self, ImageError> {
        let len = required_len(width, height, width as usize)?;
        Ok(Self {
            width,
            height,
            data: vec![0; len],
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn data(&self) -> &[u8] {
        &self.data
    }

    pub fn view(&self) -> ImageView<'_> {
        ImageView {
            width: self.width,
            height: self.height,
            stride: self.width as usize,
            data: &self.data,
        }
    }

    pub fn view_mut(&mut self) -> ImageViewMut<'_> {
        ImageViewMut {
            width: self.width,
            height: self.height,
            stride: self.width as usize,
            data: &mut self.data,
        }
    }

    /// The pixel-wise mean of `images`, rounded to the nearest level: frames of a camera
    /// standing still, whose sensor noise the mean divides by sqrt(N) (a teach from several
    /// frames, as `references.still_frames` averages the other reference views). `Err` for no
    /// image or for images of different sizes.
    pub fn mean(images: &[Image]) -> Result<Image, ImageError> {
        let Some(first) = images.first() else {
            return Err(ImageError::Empty {
                width: 0,
                height: 0,
            });
        };
        let (width, height) = (first.width, first.height);
        let mut sums = vec![0u32; first.data.len()];
        for image in images {
            image.view().expect_size(width, height)?;
            for (sum, &p) in sums.iter_mut().zip(&image.data) {
                *sum += u32::from(p);
            }
        }
        let n = images.len() as u32;
        Ok(Image {
            width,
            height,
            data: sums.iter().map(|&s| ((s + n / 2) / n) as u8).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mean_of_images_is_per_pixel_and_rounded() {
        let image = |levels: [u8; 4]| {
            let mut i = Image::new(2, 2).unwrap();
            i.data.copy_from_slice(&levels);
            i
        };
        let mean = Image::mean(&[image([0, 10, 255, 1]), image([1, 20, 255, 2])]).unwrap();
        // (0 + 1) / 2 = 0.5 rounds up, as (1 + 2) / 2 = 1.5 does.
        assert_eq!(mean.data(), &[1, 15, 255, 2]);
        assert_eq!(
            Image::mean(&[image([7, 8, 9, 10])]).unwrap().data(),
            &[7, 8, 9, 10]
        );
        assert!(matches!(Image::mean(&[]), Err(ImageError::Empty { .. })));
        let other = Image::new(3, 2).unwrap();
        assert!(matches!(
            Image::mean(&[image([0; 4]), other]),
            Err(ImageError::WrongSize { width: 3, .. })
        ));
    }

    #[test]
    fn views_check_their_buffer() {
        assert_eq!(
            ImageView::new(0, 4, 4, &[0; 16]).unwrap_err(),
            ImageError::Empty {
                width: 0,
                height: 4
            }
        );
        assert_eq!(
            ImageView::new(4, 4, 3, &[0; 16]).unwrap_err(),
            ImageError::StrideTooSmall {
                stride: 3,
                width: 4
            }
        );
        // 4 rows of stride 6, the last one unpadded: 3 * 6 + 4 = 22 bytes.
        assert!(ImageView::new(4, 4, 6, &[0; 22]).is_ok());
        let e = ImageView::new(4, 4, 6, &[0; 21]).unwrap_err();
        assert!(
            e.to_string().contains("needs 22 B, the buffer has 21"),
            "{e}"
        );
    }

    #[test]
    fn rows_skip_the_padding() {
        let data: Vec<u8> = (0..22).collect();
        let v = ImageView::new(4, 4, 6, &data).unwrap();
        assert_eq!(v.row(1), &[6, 7, 8, 9]);
        assert_eq!(v.get(3, 3), 21);
        let owned = v.to_image();
        assert_eq!(owned.data().len(), 16);
        assert_eq!(owned.view().row(2), &[12, 13, 14, 15]);
    }
}
