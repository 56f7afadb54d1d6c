//! The [`Controller`]: one whole regulation, from the first measurement to the end. It decides
//! whether the approach runs first, chooses the plan, tracks the desired trajectories with two
//! super-twisting channels through the linearising law, and saturates every command.

use serde::{Deserialize, Serialize};

use crate::approach::{Approach, ApproachParams, ApproachStage, ApproachStep};
use crate::law::{decouple, psi_rate, t2_norm_rate};
use crate::limits::Limits;
use crate::measurement::Measurement;
use crate::super_twisting::{SuperTwisting, SuperTwistingGains};
use crate::trajectory::{
    Plan, PlanParams, PsiFilter, choose_plan, cosine_blend, cosine_decay, end_fade,
};

/// Which part of the plan produced a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// Approach, go stage: driving to the waypoint (see [`crate::approach`]).
    ApproachGo,
    /// Approach, turn stage: turning in place to the law's heading.
    ApproachTurn,
    /// In-place rotation of [`Plan::RotateThenTrack`] (v = 0).
    Rotate,
    /// Tracking of the xi1 cosine and `xi2d = K psi`, up to tau.
    Track,
    /// After tau: xi1d is 0, xi2d fades to 0 within a tenth of the horizon, and the loop
    /// keeps regulating.
    Hold,
    /// The measurement was non-finite or |phi| reached the singular band near 90 deg: the
    /// command is (0, 0) and the run must be reported as failed.
    Fault,
}

/// One control output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Forward velocity, m/s.
    pub v: f64,
    /// Turn rate, rad/s.
    pub w: f64,
    /// Phase of the plan.
    pub phase: Phase,
    /// Desired xi1.
    pub xi1d: f64,
    /// Desired xi2.
    pub xi2d: f64,
}

/// Errors of [`Controller::new`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// Ts must be positive and finite.
    #[error("control period must be positive, got {0}")]
    BadPeriod(f64),
    /// alpha = 0 makes J singular (and a non-finite alpha is meaningless).
    #[error("scale alpha must be finite and non-zero, got {0}")]
    BadAlpha(f64),
    /// The approach's parameters are out of range ([`ApproachParams::validate`]).
    #[error("{0}")]
    BadApproach(String),
    /// tau (and the law's shortest horizon after an approach) must exceed tau1 (the rotation
    /// must leave time to drive).
    #[error(
        "horizon tau = {tau} and approach.min_law_s = {min_law_s} must be finite and exceed \
         the rotation time tau1 = {tau1}"
    )]
    BadHorizon {
        /// tau.
        tau: f64,
        /// The approach's `min_law_s`.
        min_law_s: f64,
        /// tau1.
        tau1: f64,
    },
    /// [`Controller::restore`] was given words no controller of this version wrote.
    #[error("not a saved controller state: {0}")]
    BadState(String),
}

/// Configuration of a [`Controller`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControllerConfig {
    /// Control period Ts, s (default 0.3).
    pub ts: f64,
    /// Horizon tau of the xi1 cosine, s (default 90).
    pub tau: f64,
    /// Plan choice parameters.
    pub plan: PlanParams,
    /// Super-twisting gains.
    pub gains: SuperTwistingGains,
    /// Time constant of the psi low-pass, s (default 3).
    pub psi_tc: f64,
    /// End fade of xi2d: 0 below `fade_lo`, 1 above `fade_hi` (fractions of |t2(0)|,
    /// defaults 0.005 and 0.01, METHOD.md 3.7). Once xi2d is faded the lateral error is zero
    /// dynamics and stays: noise-free it is the whole final error (L3: 8.3 mm of x at
    /// 2.5%/5%, 3.1 mm at 1.25%/2.5%, 0.9 mm at 0.75%/1.5%, 0.13 mm at 0.5%/1%). A fade this
    /// late needs a clean psi, which the pose filter gives (with raw frames at 0.5 px, 0.5%/1%
    /// turned the perspective L2 heading to 12 deg before the integrator faded with xi2d), and
    /// channel 2's integrator fading with it (see [`Controller::step`]).
    pub fade_lo: f64,
    /// See `fade_lo`.
    pub fade_hi: f64,
    /// Saturation.
    pub limits: Limits,
    /// Fault when `cos^2 phi` drops below this (default `cos^2(85 deg)`).
    pub min_cos2_phi: f64,
    /// The approach phase for starts beside the target.
    pub approach: ApproachParams,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            ts: 0.3,
            tau: 90.0,
            plan: PlanParams::default(),
            gains: SuperTwistingGains::default(),
            psi_tc: 3.0,
            fade_lo: 0.005,
            fade_hi: 0.01,
            limits: Limits::default(),
            min_cos2_phi: 85f64.to_radians().cos().powi(2),
            approach: ApproachParams::default(),
        }
    }
}

/// The time fade of xi2d after the horizon, as a fraction of the law's horizon (9 s of the
/// paper's 90 s; METHOD.md 3.7).
const HOLD_FADE: f64 = 0.1;

/// Word 0 of [`Controller::save`]: its layout's version.
const STATE_VERSION: f64 = 2.0;

/// Values latched at the first step (t = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Initial {
    t0: f64,
    xi2: f64,
    psi: f64,
    t2_norm: f64,
}

/// The full control law: plan, trajectories, two super-twisting channels and the psi filter.
///
/// Plain data, no allocation, no clock: `step` is a pure function of the state and its inputs,
/// so a replay of the same measurements gives bit-identical commands.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: ControllerConfig,
    alpha: f64,
    st: [SuperTwisting; 2],
    psi: PsiFilter,
    /// Time of the first step (t = 0).
    origin: Option<f64>,
    /// The approach, while it runs.
    approach: Option<Approach>,
    /// When the law took over after an approach, relative to t = 0.
    handover: Option<f64>,
    /// The approach's bounds within the law's.
    approach_limits: Limits,
    /// Values latched when the law starts (t = 0, or the hand-over).
    init: Option<Initial>,
    /// End of the xi1 cosine, relative to the law's start: tau, or after an approach ending at
    /// t_B, `max(tau - t_B, min_law_s)`.
    horizon: f64,
    plan: Option<Plan>,
    /// (start time relative to t0, xi1 at that time) of the xi1 cosine.
    track_start: Option<(f64, f64)>,
    prev: (f64, f64),
    /// The smallest share of `K psi` in xi2d so far (end fade times hold fade): channel 2's
    /// integrator is scaled down with it.
    xi2_share: f64,
}

impl Controller {
    /// A controller for a run with scale `alpha` (from the odometric move, sign included).
    /// The previous command is taken as (0, 0): the robot is at rest at t = 0.
    pub fn new(cfg: ControllerConfig, alpha: f64) -> Result<Self, ControlError> {
        if !(cfg.ts > 0.0 && cfg.ts.is_finite()) {
            return Err(ControlError::BadPeriod(cfg.ts));
        }
        if !(alpha.is_finite() && alpha != 0.0) {
            return Err(ControlError::BadAlpha(alpha));
        }
        let min_law = cfg.approach.min_law_s;
        if !(cfg.tau.is_finite()
            && cfg.tau > cfg.plan.tau1
            && cfg.plan.tau1 >= 0.0
            && min_law.is_finite()
            && min_law > cfg.plan.tau1)
        {
            return Err(ControlError::BadHorizon {
                tau: cfg.tau,
                min_law_s: min_law,
                tau1: cfg.plan.tau1,
            });
        }
        cfg.approach.validate().map_err(ControlError::BadApproach)?;
        let mut cfg = cfg;
        // Beyond 1/Ts the discrete heading loop overshoots every period.
        cfg.approach.kw = cfg.approach.kw.min(1.0 / cfg.ts);
        let g = cfg.gains;
        Ok(Self {
            cfg,
            alpha,
            st: [
                SuperTwisting::new(g.k1[0], g.k2[0]),
                SuperTwisting::new(g.k1[1], g.k2[1]),
            ],
            psi: PsiFilter::new(cfg.psi_tc, cfg.ts, 0.0),
            origin: None,
            approach: None,
            handover: None,
            approach_limits: cfg.approach.limits().tightest(&cfg.limits),
            init: None,
            horizon: cfg.tau,
            plan: None,
            track_start: None,
            prev: (0.0, 0.0),
            xi2_share: 1.0,
        })
    }

    /// Words of [`Controller::save`].
    pub const STATE_WORDS: usize = 34;

    /// The whole state that changes as the controller runs (integrators, psi filter, time
    /// origin, approach, latched initial values, plan, previous command), exactly, as words for
    /// a checkpoint: [`Controller::restore`] with the same configuration gives a controller
    /// whose next commands are this one's, bit for bit. The layout is this crate's own (word 0
    /// is its version); other processes only keep the words.
    pub fn save(&self) -> [f64; Self::STATE_WORDS] {
        let mut w = [0.0; Self::STATE_WORDS];
        let flag = |present: bool, bit: u32| if present { 1 << bit } else { 0 };
        let flags = flag(self.origin.is_some(), 0)
            | flag(self.approach.is_some(), 1)
            | flag(self.handover.is_some(), 2)
            | flag(self.init.is_some(), 3)
            | flag(self.plan.is_some(), 4)
            | flag(self.track_start.is_some(), 5);
        w[0] = STATE_VERSION;
        w[1] = f64::from(flags);
        w[2] = self.alpha;
        w[3] = self.st[0].z();
        w[4] = self.st[1].z();
        w[5] = f64::from(u8::from(self.st[0].is_frozen()));
        w[6] = f64::from(u8::from(self.st[1].is_frozen()));
        w[7] = self.psi.value();
        w[8] = self.origin.unwrap_or(0.0);
        w[9] = self.handover.unwrap_or(0.0);
        w[10] = self.horizon;
        if let Some(i) = self.init {
            w[11..15].copy_from_slice(&[i.t0, i.xi2, i.psi, i.t2_norm]);
        }
        let plan = match self.plan {
            None => [0.0; 3],
            Some(Plan::Eq10 { k0 }) => [1.0, k0, 0.0],
            Some(Plan::RotateThenTrack { k_star, tau1 }) => [2.0, k_star, tau1],
            Some(Plan::Straight { k_star }) => [3.0, k_star, 0.0],
        };
        w[15..18].copy_from_slice(&plan);
        let (ts0, xi1s) = self.track_start.unwrap_or_default();
        w[18..20].copy_from_slice(&[ts0, xi1s]);
        w[20..22].copy_from_slice(&[self.prev.0, self.prev.1]);
        w[22] = self.xi2_share;
        if let Some(a) = &self.approach {
            let mut words = [0.0; Approach::WORDS];
            a.save(&mut words);
            w[23..].copy_from_slice(&words);
        }
        w
    }

    /// The controller [`Controller::save`] wrote, under the configuration it ran with (the
    /// gains, limits and approach parameters are not in the words). An error for words of
    /// another version or length, or that no controller wrote.
    pub fn restore(cfg: ControllerConfig, words: &[f64]) -> Result<Self, ControlError> {
        let bad = |why: &str| ControlError::BadState(why.to_owned());
        let w: &[f64; Self::STATE_WORDS] = words.try_into().map_err(|_| {
            bad(&format!(
                "{} words, {} expected",
                words.len(),
                Self::STATE_WORDS
            ))
        })?;
        if w[0] != STATE_VERSION {
            return Err(bad(&format!("version {}, {STATE_VERSION} expected", w[0])));
        }
        if !(0.0..64.0).contains(&w[1]) || w[1].fract() != 0.0 {
            return Err(bad(&format!("flags {}", w[1])));
        }
        let flags = w[1] as u32;
        let has = |bit: u32| flags & (1 << bit) != 0;
        let mut c = Self::new(cfg, w[2])?;
        for (i, st) in c.st.iter_mut().enumerate() {
            st.set_z(w[3 + i]);
            st.set_frozen(w[5 + i] == 1.0);
        }
        c.psi = PsiFilter::new(c.cfg.psi_tc, c.cfg.ts, w[7]);
        c.origin = has(0).then_some(w[8]);
        c.handover = has(2).then_some(w[9]);
        c.horizon = w[10];
        c.init = has(3).then_some(Initial {
            t0: w[11],
            xi2: w[12],
            psi: w[13],
            t2_norm: w[14],
        });
        c.plan = match (has(4), w[15]) {
            (false, _) => None,
            (true, 1.0) => Some(Plan::Eq10 { k0: w[16] }),
            (true, 2.0) => Some(Plan::RotateThenTrack {
                k_star: w[16],
                tau1: w[17],
            }),
            (true, 3.0) => Some(Plan::Straight { k_star: w[16] }),
            (true, kind) => return Err(bad(&format!("plan kind {kind}"))),
        };
        c.track_start = has(5).then_some((w[18], w[19]));
        c.prev = (w[20], w[21]);
        if !(0.0..=1.0).contains(&w[22]) {
            return Err(bad(&format!("xi2 share {}", w[22])));
        }
        c.xi2_share = w[22];
        c.approach = if has(1) {
            let words: &[f64; Approach::WORDS] = w[23..]
                .try_into()
                .expect("the approach's words end the state");
            Some(
                Approach::restore(c.cfg.approach, c.cfg.plan.k_star, words)
                    .ok_or_else(|| bad("an approach stage no approach wrote"))?,
            )
        } else {
            None
        };
        Ok(c)
    }

    /// The plan, once the first measurement has been seen.
    pub fn plan(&self) -> Option<Plan> {
        self.plan
    }

    /// The approach, while it runs.
    pub fn approach(&self) -> Option<&Approach> {
        self.approach.as_ref()
    }

    /// When the law took over from an approach (s after t = 0); `None` without an approach or
    /// while it runs.
    pub fn handover(&self) -> Option<f64> {
        self.handover
    }

    /// The scale alpha it was built with.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// Integrator states (z1, z2) of the two channels.
    pub fn integrators(&self) -> (f64, f64) {
        (self.st[0].z(), self.st[1].z())
    }

    /// One control period. The first call defines t = 0 (its `t` is the time origin) and
    /// decides whether the approach runs first ([`ApproachParams::triggers`]). The law's first
    /// step (t = 0, or the hand-over) latches xi, psi, |t2| and chooses the plan.
    pub fn step(&mut self, t: f64, m: Measurement) -> Command {
        let n = m.t131 * m.t131 + m.t132 * m.t132;
        // The approach needs the pose only (xi2 = -tan(phi) is infinite at |phi| = 90 deg,
        // where the approach may drive); the law needs every output.
        let starts_approach = self.origin.is_none() && self.cfg.approach.triggers(m.psi);
        let approaching = self.approach.is_some() || starts_approach;
        let usable = if approaching {
            m.pose_is_finite()
        } else {
            m.is_finite()
        };
        if !usable || !t.is_finite() || n <= 0.0 {
            return self.fault(0.0, 0.0);
        }
        let origin = *self.origin.get_or_insert_with(|| {
            if starts_approach {
                let start = m.pose(self.alpha);
                self.approach = Some(Approach::new(
                    self.cfg.approach,
                    self.cfg.plan.k_star,
                    start,
                    t,
                ));
            }
            t
        });
        if let Some(approach) = self.approach.as_mut() {
            match approach.step(t, m.pose(self.alpha), m.psi, self.prev.0) {
                ApproachStep::Command { v, w, stage } => {
                    let phase = match stage {
                        ApproachStage::Go => Phase::ApproachGo,
                        ApproachStage::Turn => Phase::ApproachTurn,
                    };
                    let limits = self.approach_limits;
                    return self.output_within(&limits, v, w, phase, f64::NAN, f64::NAN);
                }
                ApproachStep::Done => {
                    // The law restarts here as if this were t = 0.
                    self.approach = None;
                    let t_b = t - origin;
                    self.handover = Some(t_b);
                    self.horizon = (self.cfg.tau - t_b).max(self.cfg.approach.min_law_s);
                    if !m.is_finite() {
                        return self.fault(0.0, 0.0);
                    }
                }
            }
        }
        let cos2 = m.t131 * m.t131 / n;
        let init = match self.init {
            Some(i) => i,
            None => {
                let i = Initial {
                    t0: t,
                    xi2: m.xi2,
                    psi: m.psi,
                    t2_norm: m.t2_norm,
                };
                self.init = Some(i);
                self.psi = PsiFilter::new(self.cfg.psi_tc, self.cfg.ts, m.psi);
                let phi0 = -m.xi2.atan();
                self.plan = Some(choose_plan(m.xi1, m.xi2, m.psi, phi0, &self.cfg.plan));
                i
            }
        };
        // Filter psi on every sample (also while rotating: psi is constant then).
        let psi_f = self.psi.update(m.psi);
        if cos2 < self.cfg.min_cos2_phi {
            return self.fault(m.xi1, m.xi2);
        }
        let plan = self.plan.unwrap_or(Plan::Straight {
            k_star: self.cfg.plan.k_star,
        });
        let tr = t - init.t0;
        let ts = self.cfg.ts;

        if let Plan::RotateThenTrack { k_star, tau1 } = plan
            && tr < tau1
        {
            let (xi2d, xi2d_dot) = cosine_blend(tr, tau1, init.xi2, k_star * init.psi);
            self.st[0].set_frozen(true);
            let v2 = self.st[1].update(m.xi2 - xi2d, ts);
            let w = -cos2 * (xi2d_dot + v2);
            return self.output_law(0.0, w, Phase::Rotate, m.xi1, xi2d);
        }
        self.st[0].set_frozen(false);
        let (ts0, xi1s) = *self.track_start.get_or_insert((tr, m.xi1));
        let (xi1d, xi1d_dot) = cosine_decay(tr, ts0, self.horizon, xi1s);

        // xi2d = K psi_f fade(rho), rho = |t2|/|t2(0)|; its derivative is fed forward from the
        // kinematic model with the previous (applied) v, not from finite differences of psi.
        let k = plan.gain();
        let rho = if init.t2_norm > 0.0 {
            m.t2_norm / init.t2_norm
        } else {
            0.0
        };
        let (fade, dfade) = end_fade(rho, self.cfg.fade_lo, self.cfg.fade_hi);
        let v_prev = self.prev.0;
        let psi_dot = psi_rate(self.alpha, v_prev, m.t331, m.t332);
        let rho_dot = if init.t2_norm > 0.0 {
            t2_norm_rate(self.alpha, v_prev, m.t332, m.t2_norm) / init.t2_norm
        } else {
            0.0
        };
        // In the hold, xi2d also fades with time (over HOLD_FADE of the horizon): a run whose
        // hold begins short of the goal would otherwise chase psi, the ratio of two small
        // numbers, with the late end fade (a 12 s law from 5 m swung 4-6 deg in heading).
        let (hold, dhold) = cosine_blend(tr - self.horizon, HOLD_FADE * self.horizon, 1.0, 0.0);
        // Anti-windup of the fades: channel 2's integrator absorbed what the feed-forward of
        // K psi missed; as that term fades, so does its integral. Without this the heading
        // drifts in the hold while z2 unwinds at k2 (noise-free, starts approached from 15 m
        // ended 0.35 deg off at 100 s; with it 0.0 deg).
        // The share only ever falls: rho jittering in the fade band must not shrink z2 again
        // on every downward flick.
        let share = fade * hold;
        if share < self.xi2_share {
            let z = self.st[1].z();
            self.st[1].set_z(z * share / self.xi2_share);
            self.xi2_share = share;
        }
        let xi2d = k * psi_f * fade * hold;
        let xi2d_dot =
            k * ((psi_dot * fade + psi_f * dfade * rho_dot) * hold + psi_f * fade * dhold);

        let v1 = self.st[0].update(m.xi1 - xi1d, ts);
        let v2 = self.st[1].update(m.xi2 - xi2d, ts);
        let (v, w) = decouple(
            self.alpha,
            m.t131,
            m.t132,
            m.t331,
            xi1d_dot + v1,
            xi2d_dot + v2,
        );
        let phase = if tr >= self.horizon {
            Phase::Hold
        } else {
            Phase::Track
        };
        self.output_law(v, w, phase, xi1d, xi2d)
    }

    /// The law's command within the limits, with anti-windup: a channel whose command the
    /// limits clipped takes back this step's integration (channel 0 drives v, channel 1 w).
    fn output_law(&mut self, v: f64, w: f64, phase: Phase, xi1d: f64, xi2d: f64) -> Command {
        let c = self.output(v, w, phase, xi1d, xi2d);
        if c.v != v {
            self.st[0].undo_integration();
        }
        if c.w != w {
            self.st[1].undo_integration();
        }
        c
    }

    fn output(&mut self, v: f64, w: f64, phase: Phase, xi1d: f64, xi2d: f64) -> Command {
        let limits = self.cfg.limits;
        self.output_within(&limits, v, w, phase, xi1d, xi2d)
    }

    fn output_within(
        &mut self,
        limits: &Limits,
        v: f64,
        w: f64,
        phase: Phase,
        xi1d: f64,
        xi2d: f64,
    ) -> Command {
        let (v, w) = limits.apply(v, w, self.prev, self.cfg.ts);
        self.prev = (v, w);
        Command {
            v,
            w,
            phase,
            xi1d,
            xi2d,
        }
    }

    fn fault(&mut self, xi1d: f64, xi2d: f64) -> Command {
        self.prev = (0.0, 0.0);
        Command {
            v: 0.0,
            w: 0.0,
            phase: Phase::Fault,
            xi1d,
            xi2d,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_config() {
        let c = ControllerConfig::default();
        assert!(Controller::new(c, 0.0).is_err());
        assert!(Controller::new(ControllerConfig { ts: 0.0, ..c }, -0.1).is_err());
        assert!(Controller::new(ControllerConfig { tau: 10.0, ..c }, -0.1).is_err());
        assert!(Controller::new(c, -0.1).is_ok());
    }

    #[test]
    fn faults_on_bad_measurement() {
        let mut c = Controller::new(ControllerConfig::default(), -0.1).unwrap();
        let m = Measurement {
            xi1: f64::NAN,
            ..Default::default()
        };
        assert_eq!(c.step(0.0, m).phase, Phase::Fault);
    }
}
