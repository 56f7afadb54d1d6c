//! What the control reads from one estimate of the virtual tensor Tbar(t): the outputs, the
//! few tensor elements the law needs, and the pose they imply.

use serde::{Deserialize, Serialize};
use trifocal_geometry::tensor::TrifocalTensor;
use trifocal_geometry::virtual_target::outputs;

/// What the control needs from one tensor estimate Tbar(t), normalised by the run's element.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Measurement {
    /// `xi1 = T332`.
    pub xi1: f64,
    /// `xi2 = T132 / T131 = -tan(phi)`.
    pub xi2: f64,
    /// Lateral angle `psi = atan(x/y)` (paper's formula), radians.
    pub psi: f64,
    /// Heading `phi = atan2(T132 / tz_norm, -T131 / tz_norm)` over the full circle, radians
    /// (the approach needs it beyond the law's +-90 deg).
    pub phi: f64,
    /// T131 (`-tz_norm cos phi`).
    pub t131: f64,
    /// T132 (`tz_norm sin phi`).
    pub t132: f64,
    /// T331 (`alpha tx2`).
    pub t331: f64,
    /// T332 (`alpha ty2`).
    pub t332: f64,
    /// `|t2| = |(T331, T332)|`, the normalised distance to the goal.
    pub t2_norm: f64,
}

impl Measurement {
    /// The measurement of a normalised virtual tensor Tbar(t) with tz-elements `tz_norm`.
    pub fn from_tensor(tbar: &TrifocalTensor, tz_norm: f64) -> Self {
        let o = outputs(tbar, tz_norm);
        Self {
            xi1: o.xi1,
            xi2: o.xi2,
            psi: o.psi,
            phi: o.phi,
            t131: tbar.t131(),
            t132: tbar.t132(),
            t331: tbar.t331(),
            t332: tbar.t332(),
            t2_norm: o.t2_norm,
        }
    }

    /// Whether what [`Measurement::pose`] and psi need is finite.
    pub fn pose_is_finite(&self) -> bool {
        [self.phi, self.psi, self.t331, self.t332]
            .iter()
            .all(|v| v.is_finite())
    }

    /// Whether every output the law reads is finite.
    pub(crate) fn is_finite(&self) -> bool {
        [
            self.xi1,
            self.xi2,
            self.psi,
            self.phi,
            self.t131,
            self.t132,
            self.t331,
            self.t332,
            self.t2_norm,
        ]
        .iter()
        .all(|v| v.is_finite())
    }

    /// The pose in the target frame that this measurement and the scale `alpha` imply:
    /// `phi` over the full circle, `(x, y) = -Rz(phi) (T331, T332) / alpha`
    /// (the camera centre of `t2 = -Rz(phi)^T C`).
    pub fn pose(&self, alpha: f64) -> PoseEstimate {
        let (s, c) = self.phi.sin_cos();
        PoseEstimate {
            x: -(c * self.t331 - s * self.t332) / alpha,
            y: -(s * self.t331 + c * self.t332) / alpha,
            phi: self.phi,
        }
    }
}

/// A planar pose estimate in the target frame (m, m, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    pub x: f64,
    pub y: f64,
    pub phi: f64,
}
