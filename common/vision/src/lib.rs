//! The image path of trifocal visual servoing, with no inter-process dependency.
//!
//! * [`image`]: grey images and borrowed views of them (the layout of an image message).
//! * [`detect`]: SIFT keypoints and descriptors (the once-per-run association's input).
//! * [`associate`]: wide-baseline matching of two views (descriptors, then the planar-motion
//!   essential matrix in RANSAC).
//! * [`png`](mod@png): images as PNG files, written and read.
//! * [`render`]: the scenario's world (a textured room) seen through a camera model, pixel by
//!   pixel, by casting each pixel's ray (the model's lift) into it: the ground truth that the
//!   feature tracker is tested against.
//! * [`track`]: features followed from frame to frame without drift (affine alignment with each
//!   feature's template from its anchor image).
//! * [`tracker`]: teach, associate, follow: images in, identified features (teach id, pixel)
//!   out.
//!
//! Pixel coordinates are the camera model's (`trifocal_geometry::camera`), with OpenCV's
//! convention for where an image element sits: element `(column i, row j)` is centred on the
//! continuous pixel `(i, j)` and covers `[i - 0.5, i + 0.5) x [j - 0.5, j + 0.5)`. A feature
//! found at element coordinates is therefore lifted as is, with no half-pixel shift.

// Numerical code: `!(x > 0.0)` is deliberate (it is also true for NaN), and index loops over
// pixels read like the formulas they implement.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod associate;
pub mod detect;
pub mod image;
pub mod png;
mod pyramid;
pub mod render;
pub mod track;
pub mod tracker;
