//! What the control reads from one estimate of the virtual tensor Tbar(t): the outputs, the
//! few tensor elements the law needs, and the pose they imply.

use serde::{Deserialize, Serialize};
use trifocal_geometry::tensor::TrifocalTensor;
use trifocal_geometry::virtual_target::{outputs, outputs_of_elements};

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

    /// The measurement an exact tensor of `pose` would give, for the scale `alpha` and
    /// tz-elements `tz_norm`: the inverse of [`Measurement::pose`] (a filtered pose back into
    /// what the law reads). `T131 = -tz_norm cos phi`, `T132 = tz_norm sin phi`,
    /// `(T331, T332) = -alpha Rz(phi)^T (x, y)`.
    pub fn from_pose(pose: PoseEstimate, alpha: f64, tz_norm: f64) -> Self {
        let (s, c) = pose.phi.sin_cos();
        let t131 = -tz_norm * c;
        let t132 = tz_norm * s;
        let t331 = -alpha * (c * pose.x + s * pose.y);
        let t332 = -alpha * (-s * pose.x + c * pose.y);
        let o = outputs_of_elements([t131, t132, t331, t332], tz_norm);
        Self {
            xi1: o.xi1,
            xi2: o.xi2,
            psi: o.psi,
            phi: o.phi,
            t131,
            t132,
            t331,
            t332,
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

#[cfg(test)]
mod tests {
    use super::*;
    use trifocal_geometry::tensor::{Element, PlanarPose};

    /// A pose's measurement is the measurement of its exact tensor, and `pose` reads it back.
    #[test]
    fn from_pose_is_the_measurement_of_the_poses_tensor() {
        let c1 = PlanarPose::new(4.0, -9.0, 0.7);
        for (x, y, phi) in [(3.0, -8.0, 0.4), (-5.0, -12.0, -0.6), (0.2, 0.3, 2.5)] {
            // Normalised as the pipeline does it (T323 = -t_y1 of the placement is 1).
            let t_n = -c1.translation().1;
            let metric = TrifocalTensor::from_planar_poses(c1, PlanarPose::new(x, y, phi), t_n);
            let tbar = metric.normalised_by(Element::T323).unwrap();
            let m = Measurement::from_tensor(&tbar, 1.0);
            let alpha = 1.0 / t_n;
            let p = m.pose(alpha);
            assert!((p.x - x).abs() < 1e-9 && (p.y - y).abs() < 1e-9, "{p:?}");
            let back = Measurement::from_pose(p, alpha, 1.0);
            for (a, b) in [
                (back.xi1, m.xi1),
                (back.xi2, m.xi2),
                (back.psi, m.psi),
                (back.phi, m.phi),
                (back.t131, m.t131),
                (back.t132, m.t132),
                (back.t331, m.t331),
                (back.t332, m.t332),
                (back.t2_norm, m.t2_norm),
            ] {
                assert!((a - b).abs() < 1e-9, "{back:?} vs {m:?}");
            }
        }
    }
}
