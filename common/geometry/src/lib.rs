//! Geometry of trifocal visual servoing, with no inter-process dependency.
//!
//! Conventions (see `docs/METHOD.md`): world frame = target pose C3; robot frame x lateral,
//! y forward, z up; every image measurement is a unit bearing in the robot frame; tensors are
//! indexed `T[i][j][k]` (0-based) over the ordered views (target, C1 initial, C2 current).

// Numerical code: `!(x > 0.0)` is deliberate (it is also true for NaN), and index loops read
// like the formulas they implement.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod angles;
pub mod calibration_file;
pub mod camera;
pub mod distortion;
pub mod estimate;
pub mod robust;
pub mod synthetic;
pub mod tensor;
pub mod virtual_target;

pub use glam::{DVec2, DVec3};
