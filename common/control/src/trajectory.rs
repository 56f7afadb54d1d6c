//! Desired output trajectories, the choice of initial-motion plan, and the psi filter
//! (METHOD.md sections 3.7 and 3.9).
//!
//! The outputs are `xi1 = alpha (x sin phi - y cos phi)` (longitudinal) and `xi2 = -tan(phi)`
//! (heading). Driving both to 0 leaves the lateral position x as zero dynamics; it is corrected
//! by making the heading track `xi2d = K psi`, with `psi = atan(x/y)` the bearing of the robot
//! seen from the target: with K > 1 the robot turns past the line of sight and joins the
//! target's axis before it arrives.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Cosine decay from `start` at `t0` to 0 at `t_end` (the paper's xi1d, restartable):
/// returns `(value, derivative)`. Before `t0` it holds `start`; after `t_end` it is 0.
///
/// Why a cosine: it starts and ends with zero slope, so v starts from rest (the rate limits are
/// not hit) and arrives at rest at the fixed horizon.
pub fn cosine_decay(t: f64, t0: f64, t_end: f64, start: f64) -> (f64, f64) {
    if t <= t0 {
        return (start, 0.0);
    }
    if t >= t_end {
        return (0.0, 0.0);
    }
    let span = t_end - t0;
    let a = PI * (t - t0) / span;
    (
        0.5 * start * (1.0 + a.cos()),
        -0.5 * start * PI / span * a.sin(),
    )
}

/// Smooth (cosine) blend from `from` to `to` over `[0, dur]`: `(value, derivative)`.
/// Used for xi2d during the in-place rotation; zero slope at both ends, so w starts and ends
/// at rest.
pub fn cosine_blend(t: f64, dur: f64, from: f64, to: f64) -> (f64, f64) {
    if t <= 0.0 {
        return (from, 0.0);
    }
    if t >= dur {
        return (to, 0.0);
    }
    let a = PI * t / dur;
    (
        from + (to - from) * 0.5 * (1.0 - a.cos()),
        (to - from) * 0.5 * PI / dur * a.sin(),
    )
}

/// End fade of xi2d as a function of `rho = |t2| / |t2(0)|` (the normalised distance to the
/// goal): `(fade, d fade / d rho)`.
///
/// Why: psi = atan(x/y) is 0/0 at the goal, so `K psi` becomes meaningless in the last few
/// centimetres. By then the lateral error has been absorbed, and the heading only has to reach
/// 0. Choice: a C1 smoothstep from 0 at `rho = lo` (default 0.5%) to 1 at `rho = hi`
/// (default 1%); unlike a linear ramp its derivative is continuous, so the feed-forward of the
/// fade (`K psi fade'(rho) rho'`) does not jump.
pub fn end_fade(rho: f64, lo: f64, hi: f64) -> (f64, f64) {
    if rho >= hi {
        return (1.0, 0.0);
    }
    if rho <= lo {
        return (0.0, 0.0);
    }
    let s = (rho - lo) / (hi - lo);
    (s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s) / (hi - lo))
}

/// First-order low-pass of psi, discretised exactly at Ts (`a = 1 - exp(-Ts/Tc)`) and seeded
/// with psi(0), so that xi2d(0) is not pulled towards 0 at start.
///
/// Why: near the goal psi is a ratio of two small, noisy numbers; the filter (and the end fade)
/// keep its jitter out of w. Its lag is harmless because psi' is fed forward from the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PsiFilter {
    a: f64,
    state: f64,
}

impl PsiFilter {
    /// A filter of time constant `tc` (s) sampled at `ts` (s), seeded with `psi0`.
    /// `tc <= 0` gives a pass-through.
    pub fn new(tc: f64, ts: f64, psi0: f64) -> Self {
        let a = if tc > 0.0 {
            1.0 - (-ts / tc).exp()
        } else {
            1.0
        };
        Self { a, state: psi0 }
    }

    /// Feeds one sample and returns the filtered value.
    pub fn update(&mut self, psi: f64) -> f64 {
        self.state += self.a * (psi - self.state);
        self.state
    }

    /// Current filtered value.
    pub fn value(&self) -> f64 {
        self.state
    }
}

/// Parameters of the plan choice (METHOD.md 3.9).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanParams {
    /// Eq. 10 is used only for `k0_min <= K0 <= k0_max` (default 1.5..10). K0 just above 1
    /// heads the robot nearly straight at the target, so the lateral error is corrected late and
    /// under noise it arrives off the axis: below 1.5 the rotation to K* = 2 does better (sweep
    /// of 300 starts around the target over 3 seeds, hypercatadioptric, 0.5 px: 291 -> 297 converged with 1.0 -> 1.5,
    /// no change for the paper's starts).
    pub k0_min: f64,
    /// See `k0_min`.
    pub k0_max: f64,
    /// Eq. 10 needs `|psi0|` above this (rad, default 2 deg): K0 = xi2/psi is 0/0 otherwise.
    pub psi0_min: f64,
    /// Gain K* of the initial-motion plan (default 2).
    pub k_star: f64,
    /// Duration of the in-place rotation (s, default 18).
    pub tau1: f64,
    /// Rotations smaller than this are skipped (rad, default 3 deg).
    pub min_rotation: f64,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            k0_min: 1.5,
            k0_max: 10.0,
            psi0_min: 2f64.to_radians(),
            k_star: 2.0,
            tau1: 18.0,
            min_rotation: 3f64.to_radians(),
        }
    }
}

/// How xi2d is shaped over the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Plan {
    /// Paper eq. 10 from t = 0: `xi2d = k0 psi`, `k0 = xi2(0)/psi(0)` (so e2(0) = 0).
    Eq10 {
        /// K0.
        k0: f64,
    },
    /// Rotate in place (v = 0) for `tau1` from xi2(0) to `k_star psi0`, then track the xi1
    /// cosine restarted from xi1(tau1) over [tau1, tau] with `xi2d = k_star psi`.
    RotateThenTrack {
        /// K*.
        k_star: f64,
        /// Rotation duration, s.
        tau1: f64,
    },
    /// The rotation would be below `min_rotation`: track from t = 0 with `xi2d = k_star psi`
    /// (start L1, psi0 = 0, drives straight as in the paper).
    Straight {
        /// K*.
        k_star: f64,
    },
}

impl Plan {
    /// The gain K of `xi2d = K psi` during tracking.
    pub fn gain(&self) -> f64 {
        match *self {
            Plan::Eq10 { k0 } => k0,
            Plan::RotateThenTrack { k_star, .. } | Plan::Straight { k_star } => k_star,
        }
    }
}

/// Chooses the plan from the initial outputs (METHOD.md 3.9).
///
/// 1. If `|psi0| > psi0_min` and `k0_min <= K0 = xi2_0/psi0 <= k0_max`, eq. 10 already turns
///    the robot past the line of sight in the right direction: use it. (The paper's test
///    `|phi0| > |psi0|` ignores the sign of K0 and fails from (4, -9, -40 deg).)
/// 2. Otherwise the heading must first be brought to `xi2 = K* psi0`, i.e. to the heading
///    `phi* = -atan(K* psi0)` (since `xi2 = -tan phi`). The rotation that needs is
///    `|phi* - phi0|` (both in (-90, 90) deg, so no wrap-around). Below `min_rotation` it is
///    skipped ([`Plan::Straight`]), else [`Plan::RotateThenTrack`].
///
/// `xi1_0` is not needed by the rule; it is taken so that the signature names the full
/// initial state (and a future rule may use it).
pub fn choose_plan(_xi1_0: f64, xi2_0: f64, psi_0: f64, phi_0: f64, p: &PlanParams) -> Plan {
    if psi_0.abs() > p.psi0_min {
        let k0 = xi2_0 / psi_0;
        if (p.k0_min..=p.k0_max).contains(&k0) {
            return Plan::Eq10 { k0 };
        }
    }
    let phi_star = -(p.k_star * psi_0).atan();
    if (phi_star - phi_0).abs() < p.min_rotation {
        Plan::Straight { k_star: p.k_star }
    } else {
        Plan::RotateThenTrack {
            k_star: p.k_star,
            tau1: p.tau1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn num_deriv(f: impl Fn(f64) -> f64, t: f64) -> f64 {
        let h = 1e-6;
        (f(t + h) - f(t - h)) / (2.0 * h)
    }

    #[test]
    fn cosine_decay_values_and_derivative() {
        assert_eq!(cosine_decay(0.0, 0.0, 90.0, 2.0), (2.0, 0.0));
        assert!((cosine_decay(45.0, 0.0, 90.0, 2.0).0 - 1.0).abs() < 1e-15);
        assert_eq!(cosine_decay(95.0, 0.0, 90.0, 2.0), (0.0, 0.0));
        for t in [1.0, 20.0, 50.0, 89.0] {
            let d = cosine_decay(t, 18.0, 90.0, -1.3).1;
            let n = num_deriv(|s| cosine_decay(s, 18.0, 90.0, -1.3).0, t.max(19.0));
            let d2 = cosine_decay(t.max(19.0), 18.0, 90.0, -1.3).1;
            assert!((d2 - n).abs() < 1e-8);
            if t < 18.0 {
                assert_eq!(d, 0.0);
            }
        }
    }

    #[test]
    fn blend_and_fade_derivatives() {
        for t in [0.5, 5.0, 9.0, 17.5] {
            let n = num_deriv(|s| cosine_blend(s, 18.0, 0.1, -0.8).0, t);
            assert!((cosine_blend(t, 18.0, 0.1, -0.8).1 - n).abs() < 1e-8);
        }
        assert_eq!(cosine_blend(18.0, 18.0, 0.1, -0.8).0, -0.8);
        for r in [0.026, 0.03, 0.0375, 0.049] {
            let n = num_deriv(|s| end_fade(s, 0.025, 0.05).0, r);
            assert!((end_fade(r, 0.025, 0.05).1 - n).abs() < 1e-5);
        }
        assert_eq!(end_fade(0.2, 0.025, 0.05), (1.0, 0.0));
        assert_eq!(end_fade(0.01, 0.025, 0.05), (0.0, 0.0));
    }

    #[test]
    fn psi_filter_is_seeded_and_converges() {
        let mut f = PsiFilter::new(3.0, 0.3, 0.4);
        assert!((f.update(0.4) - 0.4).abs() < 1e-15);
        for _ in 0..200 {
            f.update(0.0);
        }
        assert!(f.value().abs() < 1e-8);
        // After one time constant (10 samples) a step is 63% through.
        let mut f = PsiFilter::new(3.0, 0.3, 0.0);
        for _ in 0..10 {
            f.update(1.0);
        }
        assert!((f.value() - (1.0 - (-1f64).exp())).abs() < 1e-12);
    }

    /// The plan for the paper's starts, measured at C2(0) = start + 1 m ahead.
    #[test]
    fn plans_for_paper_starts() {
        let p = PlanParams::default();
        let at = |x: f64, y: f64, phi_deg: f64| {
            let phi = phi_deg.to_radians();
            let (x, y) = (x - phi.sin(), y + phi.cos());
            choose_plan(0.0, -phi.tan(), (x / y).atan(), phi, &p)
        };
        assert_eq!(at(0.0, -11.0, 0.0), Plan::Straight { k_star: 2.0 });
        assert!(matches!(at(4.0, -9.0, 40.0), Plan::Eq10 { k0 } if (2.0..2.3).contains(&k0)));
        assert_eq!(
            at(-5.0, -13.0, 0.0),
            Plan::RotateThenTrack {
                k_star: 2.0,
                tau1: 18.0
            }
        );
        // The paper's test would pick eq. 10 here (K0 ~ -2): we must not.
        assert!(matches!(at(4.0, -9.0, -40.0), Plan::RotateThenTrack { .. }));
        // Already at the heading K* psi0 asks for: no rotation.
        let psi0 = 0.2f64;
        let phi0 = -(2.0 * psi0).atan() + 1f64.to_radians();
        assert!(matches!(
            choose_plan(
                0.0,
                -phi0.tan(),
                psi0,
                phi0,
                &PlanParams { k0_max: 1.5, ..p }
            ),
            Plan::Straight { .. }
        ));
    }
}
