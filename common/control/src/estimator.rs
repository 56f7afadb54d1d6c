//! The pose filter between the tensor stage and the law: an extended Kalman filter on the
//! robot's pose (x, y, phi) in the target frame, predicted with wheel odometry and corrected
//! with the pose each frame's tensor implies ([`Measurement::pose`]); the law then reads the
//! measurement of the filtered pose ([`Measurement::from_pose`]).
//!
//! Why: every loop frame used raw puts its noise into the commands, and the robot stands
//! nearly still at the end, where a frame's noise is the final error. Odometry is precise over
//! a period (millimetres) and the tensor's pose is unbiased over time (its noise is white from
//! frame to frame), so the filter averages the frames along the motion odometry measures.
//!
//! - The measurement noise is not assumed: it is estimated from consecutive frames, per axis
//!   and exponentially weighted, as half the square of how much more the frame moved than
//!   odometry says the robot did since the last accepted frame (`(z_k - z_last) - odometry`,
//!   whose variance is 2 R plus odometry's over those steps), so the filter weights frames by
//!   what they are worth at the run's noise level, camera and range. Why not from the innovations: a biased prediction (after a
//!   long drive on odometry's scale error) makes them large, a larger R trusts the frames even
//!   less, and the bias stays; at 1 px the filter then ended 5 to 50 cm off in 4 of 100 far
//!   starts. Differences of frames see none of the filter's own error.
//! - An innovation beyond the gate (a squared Mahalanobis distance of 40) is an outlier: it
//!   is counted and not used. After [`FilterParams::max_rejected`] in a row the filter trusts
//!   the frames again (it restarts from the frame), so a wrong prediction cannot lock it out.
//! - The odometry noise covers its systematic errors too (a scale error is not white): the
//!   filter's distance and turn variances grow with the relative `distance_scale` and
//!   `turn_scale` of each step, on top of the per-sqrt(m) noise.

use nalgebra::{Matrix3, Matrix3x2, Vector3};
use serde::{Deserialize, Serialize};

use crate::measurement::PoseEstimate;
use crate::unicycle::wrap;

/// What the filter assumes of odometry and of the frames.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FilterParams {
    /// Standard deviation of a step's distance, m per sqrt(m) driven.
    pub distance_noise_m: f64,
    /// ... and relative to the step's distance (scale error).
    pub distance_scale: f64,
    /// Standard deviation of a step's turn, rad per sqrt(m) driven.
    pub heading_noise_rad: f64,
    /// ... and relative to the step's turn (wheelbase error).
    pub turn_scale: f64,
    /// Squared Mahalanobis distance beyond which a frame is an outlier. Default 40, not the
    /// chi-square 0.999 point (16.27): frames' errors are not white once few features are
    /// left, the innovations then spread wider than S says, and rejected good frames restart
    /// the filter with a jump. From a perspective start that drives past the band of points
    /// (6, -3, -30 deg), 10 of 10 seeds converge with 40, 6 with 16.27; wild frames (a jump
    /// of a metre) lie at thousands.
    pub gate: f64,
    /// Weight of one frame-to-frame difference in the measurement-noise estimate. The estimate
    /// assumes the frames' errors are white from frame to frame: errors that persist (a few
    /// features left, a slowly changing bias) shrink the differences and R comes out low,
    /// which the wide [`FilterParams::gate`] tolerates.
    pub adapt: f64,
    /// Standard deviations the measurement noise starts from: position m, heading rad.
    pub initial_sigma: (f64, f64),
    /// Outliers in a row after which the filter restarts from the frame.
    pub max_rejected: u32,
    /// Standard deviation the pose may wander per step whatever odometry reads, m and rad,
    /// plus [`FilterParams::wander_per_m`] of the step's distance: what the filter does not
    /// model (odometry's correlated errors, a frame bias that changes with the pose). Without
    /// it the filter would grow ever surer of its estimate and deaf to the frames, keeping
    /// whatever bias it had.
    ///
    /// Why most of it per metre: the unmodelled errors come with motion. A robot standing still
    /// at the goal should average many frames (a floor of 0.5 mm averages about 30 frames of
    /// 1.5 cm, a floor of 3 mm only 5: over 40 seeds at 0.5 px the omnidirectional cases ended
    /// at most 1.1 cm off with a 3 mm floor, 0.6-0.7 cm with this one).
    pub wander: (f64, f64),
    /// The wander's share per metre driven in the step: m/m and rad/m.
    pub wander_per_m: (f64, f64),
}

impl Default for FilterParams {
    /// Odometry 5 times noisier than the simulated default (`[odometry]`) plus 2% of scale and
    /// 3% of turn; frames of 5 cm and 0.5 deg until their noise is estimated.
    fn default() -> Self {
        Self {
            distance_noise_m: 0.01,
            distance_scale: 0.02,
            heading_noise_rad: 0.5f64.to_radians(),
            turn_scale: 0.03,
            gate: 40.0,
            adapt: 0.05,
            initial_sigma: (0.05, 0.5f64.to_radians()),
            max_rejected: 5,
            wander: (0.0005, 0.005f64.to_radians()),
            wander_per_m: (0.03, 0.3f64.to_radians()),
        }
    }
}

/// What [`PoseFilter::correct`] did with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Correction {
    /// The first frame, or a restart after outliers: the filter is the frame.
    Started,
    Accepted,
    /// Beyond the gate: counted, not used.
    Rejected,
}

/// Smallest variance of the measurement noise, per axis: 0.1 mm and 0.001 deg (noise-free
/// frames must not make the filter singular).
const MIN_R: [f64; 3] = [1e-8, 1e-8, 3e-10];

/// The filter (plain data, no allocation).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseFilter {
    params: FilterParams,
    started: bool,
    x: Vector3<f64>,
    p: Matrix3<f64>,
    /// Estimated variances of the frames' pose, per axis.
    r: Vector3<f64>,
    outliers: u64,
    rejected_in_a_row: u32,
    /// The last accepted frame (set when the filter starts) and how far the prediction moved the
    /// estimate since: the measurement-noise estimate's reference.
    last_frame: Vector3<f64>,
    moved: Vector3<f64>,
}

impl PoseFilter {
    /// Words of [`PoseFilter::save`].
    pub const WORDS: usize = 24;

    pub fn new(params: FilterParams) -> Self {
        let (sp, sh) = params.initial_sigma;
        Self {
            params,
            started: false,
            x: Vector3::zeros(),
            p: Matrix3::zeros(),
            r: Vector3::new(sp * sp, sp * sp, sh * sh),
            outliers: 0,
            rejected_in_a_row: 0,
            last_frame: Vector3::zeros(),
            moved: Vector3::zeros(),
        }
    }

    /// The filtered pose (the last frame's before the first correction).
    pub fn pose(&self) -> PoseEstimate {
        PoseEstimate {
            x: self.x[0],
            y: self.x[1],
            phi: self.x[2],
        }
    }

    /// Frames rejected as outliers so far.
    pub fn outliers(&self) -> u64 {
        self.outliers
    }

    /// The estimated standard deviations of the frames' pose: position (mean of x and y), m,
    /// and heading, rad.
    pub fn frame_sigma(&self) -> (f64, f64) {
        ((0.5 * (self.r[0] + self.r[1])).sqrt(), self.r[2].sqrt())
    }

    /// Moves the estimate by one step of odometry: `ds` m along the heading, `dphi` rad of
    /// turn (the step's chord at its mean heading, as [`crate::integrate`] moves the robot).
    pub fn predict(&mut self, ds: f64, dphi: f64) {
        if !self.started {
            return;
        }
        let q = &self.params;
        let mid = self.x[2] + 0.5 * dphi;
        let (s, c) = mid.sin_cos();
        let step = Vector3::new(-ds * s, ds * c, dphi);
        self.x += step;
        self.x[2] = wrap(self.x[2]);
        self.moved += step;
        let f = Matrix3::new(1.0, 0.0, -ds * c, 0.0, 1.0, -ds * s, 0.0, 0.0, 1.0);
        // Noise of (distance, turn), mapped through their Jacobian.
        let g = Matrix3x2::new(-s, -0.5 * ds * c, c, -0.5 * ds * s, 0.0, 1.0);
        let var_s = q.distance_noise_m.powi(2) * ds.abs() + (q.distance_scale * ds).powi(2);
        let var_phi = q.heading_noise_rad.powi(2) * ds.abs() + (q.turn_scale * dphi).powi(2);
        let n = nalgebra::Matrix2::new(var_s, 0.0, 0.0, var_phi);
        let (wp, wh) = q.wander;
        let (wp_m, wh_m) = q.wander_per_m;
        let (wp, wh) = (wp + wp_m * ds.abs(), wh + wh_m * ds.abs());
        let wander = Matrix3::from_diagonal(&Vector3::new(wp * wp, wp * wp, wh * wh));
        self.p = f * self.p * f.transpose() + g * n * g.transpose() + wander;
    }

    /// Corrects the estimate with a frame's pose (non-finite: ignored, `Rejected`).
    pub fn correct(&mut self, z: PoseEstimate) -> Correction {
        let zv = Vector3::new(z.x, z.y, z.phi);
        if !zv.iter().all(|v| v.is_finite()) {
            self.outliers += 1;
            return Correction::Rejected;
        }
        if !self.started || self.rejected_in_a_row >= self.params.max_rejected {
            self.started = true;
            self.rejected_in_a_row = 0;
            self.x = zv;
            self.p = Matrix3::from_diagonal(&self.r);
            self.remember(zv);
            return Correction::Started;
        }
        let mut nu = zv - self.x;
        nu[2] = wrap(nu[2]);
        let s = self.p + Matrix3::from_diagonal(&self.r);
        let Some(s_inv) = s.try_inverse() else {
            self.outliers += 1;
            return Correction::Rejected;
        };
        let d2 = (nu.transpose() * s_inv * nu)[0];
        // A NaN distance (a degenerate S) is an outlier too.
        if d2.is_nan() || d2 > self.params.gate {
            self.outliers += 1;
            self.rejected_in_a_row += 1;
            return Correction::Rejected;
        }
        self.rejected_in_a_row = 0;
        // The frames' noise, from how much more the frame moved than odometry says.
        let mut jump = zv - self.last_frame - self.moved;
        jump[2] = wrap(jump[2]);
        let a = self.params.adapt;
        for i in 0..3 {
            let sample = 0.5 * jump[i] * jump[i];
            self.r[i] = ((1.0 - a) * self.r[i] + a * sample).max(MIN_R[i]);
        }
        self.remember(zv);
        let k = self.p * s_inv;
        self.x += k * nu;
        self.x[2] = wrap(self.x[2]);
        // Joseph form: stays symmetric and positive.
        let i_k = Matrix3::identity() - k;
        self.p =
            i_k * self.p * i_k.transpose() + k * Matrix3::from_diagonal(&self.r) * k.transpose();
        Correction::Accepted
    }

    fn remember(&mut self, frame: Vector3<f64>) {
        self.last_frame = frame;
        self.moved = Vector3::zeros();
    }

    /// The state, exactly, as words for a checkpoint ([`PoseFilter::restore`]).
    pub fn save(&self) -> [f64; Self::WORDS] {
        let mut w = [0.0; Self::WORDS];
        w[0] = f64::from(u8::from(self.started));
        w[1..4].copy_from_slice(self.x.as_slice());
        // All nine entries: rounding leaves P a few ulps from symmetric.
        w[4..13].copy_from_slice(self.p.as_slice());
        w[13..16].copy_from_slice(self.r.as_slice());
        w[16] = self.outliers as f64;
        w[17] = f64::from(self.rejected_in_a_row);
        w[18..21].copy_from_slice(self.last_frame.as_slice());
        w[21..24].copy_from_slice(self.moved.as_slice());
        w
    }

    /// The filter [`PoseFilter::save`] wrote, under the same parameters; `None` for words no
    /// filter wrote.
    pub fn restore(params: FilterParams, w: &[f64]) -> Option<Self> {
        let w: &[f64; Self::WORDS] = w.try_into().ok()?;
        if !w.iter().all(|v| v.is_finite()) || !(w[0] == 0.0 || w[0] == 1.0) {
            return None;
        }
        Some(Self {
            params,
            started: w[0] == 1.0,
            x: Vector3::new(w[1], w[2], w[3]),
            p: Matrix3::from_column_slice(&w[4..13]),
            r: Vector3::new(w[13], w[14], w[15]),
            outliers: w[16] as u64,
            rejected_in_a_row: w[17] as u32,
            last_frame: Vector3::new(w[18], w[19], w[20]),
            moved: Vector3::new(w[21], w[22], w[23]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unicycle::{Pose, integrate};
    use trifocal_geometry::synthetic::SeededRng;

    /// A robot driving an arc towards the target, odometry 1% long with noise, frames of 2 cm
    /// and 0.3 deg of white noise: the filtered pose is much closer to the truth than the
    /// frames, it learns the frames' noise, and a few wild frames are rejected and counted.
    #[test]
    fn the_filter_beats_the_frames_and_rejects_wild_ones() {
        let mut rng = SeededRng::new(5);
        let mut f = PoseFilter::new(FilterParams::default());
        let mut truth = Pose::new(2.0, -8.0, 0.2);
        let (sigma_p, sigma_h) = (0.02, 0.3f64.to_radians());
        let (mut raw_sq, mut filtered_sq, mut n) = (0.0, 0.0, 0);
        for k in 0..300 {
            let (v, w) = (0.1, -0.002);
            let next = integrate(truth, v, w, 0.3);
            let ds = 1.01 * v * 0.3 + 0.002 * (v * 0.3f64).sqrt() * rng.normal();
            f.predict(ds, w * 0.3);
            truth = next;
            let wild = k % 50 == 25;
            let z = PoseEstimate {
                x: truth.x + sigma_p * rng.normal() + if wild { 1.0 } else { 0.0 },
                y: truth.y + sigma_p * rng.normal(),
                phi: truth.phi + sigma_h * rng.normal(),
            };
            let c = f.correct(z);
            assert_eq!(c == Correction::Rejected, wild, "frame {k}: {c:?}");
            if k >= 100 && !wild {
                raw_sq += (z.x - truth.x).powi(2) + (z.y - truth.y).powi(2);
                let e = f.pose();
                filtered_sq += (e.x - truth.x).powi(2) + (e.y - truth.y).powi(2);
                n += 1;
            }
        }
        let (raw, filtered) = ((raw_sq / n as f64).sqrt(), (filtered_sq / n as f64).sqrt());
        assert!(
            filtered < 0.4 * raw,
            "filtered {filtered} m rms, frames {raw} m"
        );
        assert_eq!(f.outliers(), 6);
        let (sp, sh) = f.frame_sigma();
        assert!((sp / sigma_p - 1.0).abs() < 0.35, "position noise {sp}");
        assert!((sh / sigma_h - 1.0).abs() < 0.35, "heading noise {sh}");
    }

    /// Frames that disagree with the prediction for longer than a glitch restart the filter
    /// there (a wrong odometry cannot lock the frames out).
    #[test]
    fn a_lasting_jump_restarts_the_filter() {
        let mut f = PoseFilter::new(FilterParams::default());
        let at = |x: f64| PoseEstimate {
            x,
            y: -5.0,
            phi: 0.0,
        };
        assert_eq!(f.correct(at(0.0)), Correction::Started);
        for _ in 0..20 {
            f.predict(0.0, 0.0);
            assert_eq!(f.correct(at(0.0)), Correction::Accepted);
        }
        for _ in 0..5 {
            f.predict(0.0, 0.0);
            assert_eq!(f.correct(at(2.0)), Correction::Rejected);
        }
        f.predict(0.0, 0.0);
        assert_eq!(f.correct(at(2.0)), Correction::Started);
        assert_eq!(f.pose().x, 2.0);
        assert_eq!(f.outliers(), 5);
    }

    #[test]
    fn save_and_restore_give_the_same_filter() {
        let mut f = PoseFilter::new(FilterParams::default());
        f.correct(PoseEstimate {
            x: 1.0,
            y: -4.0,
            phi: 0.1,
        });
        f.predict(0.03, 0.001);
        f.correct(PoseEstimate {
            x: 1.01,
            y: -3.97,
            phi: 0.1,
        });
        let g = PoseFilter::restore(FilterParams::default(), &f.save()).unwrap();
        assert_eq!(g, f);
        assert!(PoseFilter::restore(FilterParams::default(), &[0.0; 3]).is_none());
        assert!(
            PoseFilter::restore(FilterParams::default(), &[f64::NAN; PoseFilter::WORDS]).is_none()
        );
    }

    #[test]
    fn non_finite_frames_are_rejected() {
        let mut f = PoseFilter::new(FilterParams::default());
        let bad = PoseEstimate {
            x: f64::NAN,
            y: 0.0,
            phi: 0.0,
        };
        assert_eq!(f.correct(bad), Correction::Rejected);
        assert_eq!(f.outliers(), 1);
    }
}
