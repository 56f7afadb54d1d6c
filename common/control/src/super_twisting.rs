//! Discrete super-twisting auxiliary control, one instance per output channel.
//!
//! After input-output linearisation each error obeys `e' = v_aux` plus what the linearisation
//! misses (model error, the lag of the psi filter, sampling). Super-twisting is a second-order
//! sliding mode that rejects such Lipschitz disturbances with a continuous command (no
//! discontinuous `sign` reaches the wheels directly, only its integral), which is why the paper
//! uses it. Discretised at the control period Ts (METHOD.md 3.10):
//!
//! ```text
//! v_aux = -k1 |e|^0.5 sign(e) + z,      z <- z - k2 sign(e) Ts
//! ```
//!
//! Gains are small on purpose: the jitter of v grows like `k1^2 Ts / |alpha|` with |alpha| ~ 0.1.

use serde::{Deserialize, Serialize};

/// Gains of the two channels (index 0: xi1 / v, index 1: xi2 / w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SuperTwistingGains {
    /// Proportional (square-root) gains.
    pub k1: [f64; 2],
    /// Integral gains.
    pub k2: [f64; 2],
}

impl Default for SuperTwistingGains {
    /// The working gains of METHOD.md 3.10: k1 = (0.03, 0.05), k2 = (0.001, 0.002).
    fn default() -> Self {
        Self {
            k1: [0.03, 0.05],
            k2: [0.001, 0.002],
        }
    }
}

/// `sign` with `sign(0) = 0` (`f64::signum` returns 1 for +0, which would make z drift at rest).
fn sign(e: f64) -> f64 {
    if e > 0.0 {
        1.0
    } else if e < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// One super-twisting channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuperTwisting {
    /// Gain of the `|e|^0.5` term.
    pub k1: f64,
    /// Gain of the integrator.
    pub k2: f64,
    z: f64,
    frozen: bool,
    /// What the last update added to z (taken back by [`SuperTwisting::undo_integration`]).
    last_dz: f64,
}

impl SuperTwisting {
    /// A channel with zero integrator state, not frozen.
    pub const fn new(k1: f64, k2: f64) -> Self {
        Self {
            k1,
            k2,
            z: 0.0,
            frozen: false,
            last_dz: 0.0,
        }
    }

    /// One sample: returns `v_aux` for the coming period and advances `z` (unless frozen).
    ///
    /// Implicit (backward Euler) discretisation of the algorithm (Brogliato, Polyakov and
    /// Efimov, IEEE TAC 2020): `v_aux` and `z` are evaluated at the error predicted for the end
    /// of the period, `e+ = e + Ts v_aux`, with `sign` set-valued at 0. Why: the explicit form
    /// (`sign(e)` of the sample) never settles; it chatters in a band of ~`k1^2 Ts^2` around 0,
    /// which at the end of a run is a limit cycle of ~2 mm in y and 0.01 deg in heading. The
    /// implicit form has a closed-form solution, is identical far from 0 up to `O(k1 Ts)` and
    /// lands on `e+ = 0` once `|e + Ts z| <= k2 Ts^2`, where `sign` takes the value in [-1, 1]
    /// that does so.
    pub fn update(&mut self, e: f64, ts: f64) -> f64 {
        let k2 = if self.frozen { 0.0 } else { self.k2 };
        // Where the error would be with the integrator's push alone.
        let a = e + ts * self.z;
        let band = k2 * ts * ts;
        let (e_next, s) = if a.abs() <= band {
            (0.0, if band > 0.0 { a / band } else { 0.0 })
        } else {
            // |e+| + Ts k1 sqrt|e+| = |a| - band, a quadratic in r = sqrt|e+|.
            let b = a.abs() - band;
            let h1 = ts * self.k1;
            let r = 2.0 * b / (h1 + (h1 * h1 + 4.0 * b).sqrt());
            (sign(a) * r * r, sign(a))
        };
        self.last_dz = -k2 * s * ts;
        self.z += self.last_dz;
        (e_next - e) / ts
    }

    /// Takes back the last update's integration (anti-windup): the command it went into was
    /// clipped by the limits, so the error it integrated was not the law's to remove, and
    /// integrating it would only wind z up for the saturation's end. Call it in the same step.
    pub fn undo_integration(&mut self) {
        self.z -= self.last_dz;
        self.last_dz = 0.0;
    }

    /// Zeroes the integrator.
    pub fn reset(&mut self) {
        self.z = 0.0;
        self.last_dz = 0.0;
    }

    /// Freezes (or releases) the integrator. Channel 1 is frozen during the in-place rotation:
    /// v is forced to 0 there, so integrating its error would only wind up.
    pub fn set_frozen(&mut self, frozen: bool) {
        self.frozen = frozen;
    }

    /// Whether the integrator is frozen.
    pub fn is_frozen(&self) -> bool {
        self.frozen
    }

    /// Sets the integrator state (a restored checkpoint).
    pub fn set_z(&mut self, z: f64) {
        self.z = z;
        self.last_dz = 0.0;
    }

    /// Integrator state z.
    pub fn z(&self) -> f64 {
        self.z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_conventions() {
        let (k1, k2, ts) = (0.03, 0.001, 0.3);
        let mut st = SuperTwisting::new(k1, k2);
        let u = st.update(0.04, ts);
        assert!(u < 0.0, "positive error pushes down");
        assert!((st.z() + k2 * ts).abs() < 1e-18, "integrator moves down");
        // The implicit law: v_aux = -k1 sqrt|e+| sign(e+) + z+ at e+ = e + Ts v_aux.
        let e_next: f64 = 0.04 + ts * u;
        assert!((u - (-k1 * e_next.sqrt() + st.z())).abs() < 1e-15);
        // Far from 0 it is the explicit law up to O(k1 Ts).
        assert!((u - (-k1 * 0.04f64.sqrt() - k2 * ts)).abs() < k1 * k1 * ts);
        let mut st = SuperTwisting::new(k1, k2);
        assert!(st.update(-0.04, ts) > 0.0);
        assert!(st.z() > 0.0);
        let mut st = SuperTwisting::new(k1, k2);
        assert_eq!(st.update(0.0, ts), 0.0);
        assert_eq!(st.z(), 0.0);
    }

    /// The explicit discretisation chatters in a band of ~1e-4 around 0 for ever (a limit
    /// cycle: the run's last millimetres); the implicit one lands on e = 0 and stays.
    #[test]
    fn settles_without_chattering() {
        let g = SuperTwistingGains::default();
        for ch in 0..2 {
            let ts = 0.3;
            let mut st = SuperTwisting::new(g.k1[ch], g.k2[ch]);
            let mut e = 0.5;
            for _ in 0..3000 {
                let u = st.update(e, ts);
                e += ts * u;
            }
            assert!(e.abs() < 1e-12, "channel {ch}: |e| = {e:e} after 900 s");
            assert!(st.z().abs() < 1e-9, "channel {ch}: z = {:e}", st.z());
        }
    }

    #[test]
    fn an_undone_integration_leaves_z_as_it_was() {
        let mut st = SuperTwisting::new(0.05, 0.002);
        st.update(0.3, 0.3);
        let z = st.z();
        st.update(0.3, 0.3);
        assert!(st.z() < z);
        st.undo_integration();
        assert_eq!(st.z(), z);
        st.undo_integration();
        assert_eq!(st.z(), z, "only the last update is taken back");
    }

    #[test]
    fn freeze_and_reset() {
        let mut st = SuperTwisting::new(0.05, 0.002);
        st.set_frozen(true);
        for _ in 0..10 {
            st.update(1.0, 0.3);
        }
        assert_eq!(st.z(), 0.0);
        st.set_frozen(false);
        st.update(1.0, 0.3);
        assert!(st.z() < 0.0);
        st.reset();
        assert_eq!(st.z(), 0.0);
    }

    /// Discrete plant `e_{k+1} = e_k + Ts (v_aux + d(t))`, with a constant plus slowly varying
    /// disturbance well inside what k2 can reject: e reaches a small band around 0 (the
    /// discrete chattering band, of order `k1^2 Ts^2`, i.e. 1e-4 to 2e-4 here, against e(0) =
    /// 0.5).
    #[test]
    fn drives_disturbed_integrator_to_zero() {
        let g = SuperTwistingGains::default();
        for ch in 0..2 {
            let ts = 0.3;
            let mut st = SuperTwisting::new(g.k1[ch], g.k2[ch]);
            let mut e = 0.5;
            let mut worst_tail: f64 = 0.0;
            let n = 4000;
            for k in 0..n {
                let t = k as f64 * ts;
                let d = 0.3 * g.k2[ch] * (1.0 + 0.5 * (0.01 * t).sin());
                let u = st.update(e, ts);
                e += ts * (u + d);
                if k > n - 300 {
                    worst_tail = worst_tail.max(e.abs());
                }
            }
            assert!(worst_tail < 1e-3, "channel {ch}: tail |e| = {worst_tail}");
        }
    }
}
