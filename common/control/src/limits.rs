//! The bounds every command is clamped to: magnitude and rate of (v, w).

use serde::{Deserialize, Serialize};

/// Velocity and acceleration limits applied to every command.
///
/// Defaults: `v_max` 0.5 m/s and `w_max` 30 deg/s are within what a small indoor differential
/// drive does and well above what the 90 s plans need (~0.2-0.3 m/s, a few deg/s); `a_max`
/// 0.5 m/s^2 and `alpha_max` 60 deg/s^2 (0.15 m/s and 18 deg/s per 0.3 s step) only clip
/// transients, e.g. a spike of the measured tensor, so they rarely act in a healthy run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// |v| bound, m/s.
    pub v_max: f64,
    /// |w| bound, rad/s.
    pub w_max: f64,
    /// |dv/dt| bound, m/s^2.
    pub a_max: f64,
    /// |dw/dt| bound, rad/s^2.
    pub alpha_max: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            v_max: 0.5,
            w_max: 30f64.to_radians(),
            a_max: 0.5,
            alpha_max: 60f64.to_radians(),
        }
    }
}

impl Limits {
    /// The tighter of two sets of bounds, bound by bound.
    pub fn tightest(&self, other: &Limits) -> Limits {
        Limits {
            v_max: self.v_max.min(other.v_max),
            w_max: self.w_max.min(other.w_max),
            a_max: self.a_max.min(other.a_max),
            alpha_max: self.alpha_max.min(other.alpha_max),
        }
    }

    /// Clamps `(v, w)` to the bounds, and its change from `prev` to the rate bounds times `ts`.
    /// The rate limit is applied after the magnitude limit and `prev` is within bounds, so the
    /// result satisfies both.
    pub fn apply(&self, v: f64, w: f64, prev: (f64, f64), ts: f64) -> (f64, f64) {
        let v = v.clamp(-self.v_max, self.v_max);
        let w = w.clamp(-self.w_max, self.w_max);
        let dv = self.a_max * ts;
        let dw = self.alpha_max * ts;
        (
            v.clamp(prev.0 - dv, prev.0 + dv),
            w.clamp(prev.1 - dw, prev.1 + dw),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_clamp_magnitude_and_rate() {
        let l = Limits::default();
        let (v, w) = l.apply(2.0, -3.0, (0.0, 0.0), 0.3);
        assert!((v - 0.15).abs() < 1e-15);
        assert!((w + 18f64.to_radians()).abs() < 1e-15);
        let (v, _) = l.apply(2.0, 0.0, (0.45, 0.0), 0.3);
        assert_eq!(v, 0.5);
    }
}
