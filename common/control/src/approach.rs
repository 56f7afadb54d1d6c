//! The approach phase: how a start beside the target reaches the law's domain
//! (docs/METHOD.md 3.12, "Starts beside the target: the approach phase").
//!
//! The law of [`crate::controller`] needs the robot roughly behind or in front of the target
//! (|psi| < ~50 deg): psi = atan(x/y) wraps at y = 0, and the heading K psi would have to pass
//! 90 deg. From a start beside the target the approach first drives, on the estimated pose alone,
//! to a waypoint inside that domain and turns to the heading the law wants there; the law then
//! starts as if that instant were t = 0.
//!
//! Everything comes from the measured tensor: [`crate::Measurement::pose`] reads the heading over the
//! full circle and the position from `(T331, T332)` and alpha. Three stages:
//!
//! 1. **Plan** (once): for each side `s` (-1 behind the target, +1 in front of it) a waypoint
//!    `W_s = s rW (sin psi_s, cos psi_s)` with `psi_s = s sign(x0) psiW`, on the start's lateral
//!    side; driving forwards or in reverse, whichever needs less rotation (turning to face `W`,
//!    then at `W` to the law's heading); cost = distance / vA + rotation / wA; the cheaper side
//!    wins.
//! 2. **Go**: a unicycle point-to-point law towards `W` whose speed fades with the heading
//!    error, so the robot turns before it drives. It ends when the robot enters the cone
//!    |psi| < psiE on side `s`, reaches or passes `W`, or stalls (then `W` is pulled towards the
//!    target and the leg re-planned; the third stall ends the stage).
//! 3. **Turn**: in place (v = 0, so psi does not change) to `phi* = -atan(K* psi)`, the heading
//!    from which eq. 10 with K0 = K* turns the robot onto the target's axis (handing over after
//!    30 s at most).
//!
//! An optional heading limit (for cameras that see their scene only while facing it) makes the
//! plan prefer legs whose travel heading stays within it and the go stage steer within it.

use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use crate::limits::Limits;
use crate::measurement::PoseEstimate;
use crate::unicycle::wrap;

/// When the approach runs (TOML: `"auto"`, `"on"`, `"off"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ApproachMode {
    /// When the start is beside the target: |psi0| > `psi_trigger`.
    Auto,
    /// Always (a start already in the cone goes straight to the turn).
    On,
    /// Never: the method as published.
    Off,
}

/// Parameters of the approach (scenario table `[approach]`). Angles in radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ApproachParams {
    pub mode: ApproachMode,
    /// psiA: [`ApproachMode::Auto`] triggers when |psi0| exceeds it (default 45 deg).
    pub psi_trigger: f64,
    /// psiW: the waypoints' angle from the target's axis (default 20 deg).
    pub psi_waypoint: f64,
    /// rW: their distance from the target, m (default 6).
    pub r_waypoint: f64,
    /// vA: top speed, m/s (default 0.4).
    pub v_max: f64,
    /// wA: top turn rate, rad/s (default 15 deg/s).
    pub w_max: f64,
    /// kvA: speed per metre to the waypoint, 1/s (default 0.3).
    pub kv: f64,
    /// kwA: turn rate per radian of heading error, 1/s (default 1). The controller caps it at
    /// 1/Ts: a larger gain would overshoot the heading every period.
    pub kw: f64,
    /// tolA: the waypoint is reached within this distance, m (default 0.15).
    pub tolerance: f64,
    /// psiE: the go stage ends inside the cone |psi| < psiE on the waypoint's side (default
    /// 25 deg).
    pub psi_enter: f64,
    /// stallA: a go stage that has not come 5 cm closer within this time stalls, s (default 10).
    pub stall_s: f64,
    /// accA: |dv/dt| bound, m/s^2 (default 0.2).
    pub a_max: f64,
    /// alA: |dw/dt| bound, rad/s^2 (default 20 deg/s^2).
    pub alpha_max: f64,
    /// The turn ends within this heading error (default 0.5 deg).
    pub turn_tolerance: f64,
    /// After an approach ending at t_B the xi1 cosine runs over [t_B, max(tau, t_B + this)], s
    /// (default 40).
    pub min_law_s: f64,
    /// Largest |phi| the approach may plan for (default 180 deg = any). A perspective camera
    /// sees its scene only while it faces it: a smaller bound makes the plan prefer the legs
    /// that keep the heading within it and caps the heading the go stage steers to.
    pub heading_limit: f64,
}

impl Default for ApproachParams {
    fn default() -> Self {
        Self {
            mode: ApproachMode::Auto,
            psi_trigger: 45f64.to_radians(),
            psi_waypoint: 20f64.to_radians(),
            r_waypoint: 6.0,
            v_max: 0.4,
            w_max: 15f64.to_radians(),
            kv: 0.3,
            kw: 1.0,
            tolerance: 0.15,
            psi_enter: 25f64.to_radians(),
            stall_s: 10.0,
            a_max: 0.2,
            alpha_max: 20f64.to_radians(),
            turn_tolerance: 0.5f64.to_radians(),
            min_law_s: 40.0,
            heading_limit: PI,
        }
    }
}

impl ApproachMode {
    /// The TOML spelling.
    pub fn label(self) -> &'static str {
        match self {
            ApproachMode::Auto => "auto",
            ApproachMode::On => "on",
            ApproachMode::Off => "off",
        }
    }
}

impl ApproachParams {
    /// Checks what the approach relies on: positive, finite gains, speeds, distances and
    /// times, and angles in range. Returns the first problem.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("r_waypoint", self.r_waypoint),
            ("v_max", self.v_max),
            ("w_max", self.w_max),
            ("kv", self.kv),
            ("kw", self.kw),
            ("tolerance", self.tolerance),
            ("stall_s", self.stall_s),
            ("a_max", self.a_max),
            ("alpha_max", self.alpha_max),
            ("turn_tolerance", self.turn_tolerance),
            ("min_law_s", self.min_law_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("approach {name} = {v} must be positive and finite"));
            }
        }
        let angles = [
            ("psi_trigger", self.psi_trigger, 0.0, FRAC_PI_2),
            (
                "psi_waypoint",
                self.psi_waypoint,
                f64::MIN_POSITIVE,
                FRAC_PI_4,
            ),
            ("psi_enter", self.psi_enter, f64::MIN_POSITIVE, FRAC_PI_4),
            ("heading_limit", self.heading_limit, f64::MIN_POSITIVE, PI),
        ];
        for (name, v, lo, hi) in angles {
            if !(lo..=hi).contains(&v) {
                return Err(format!("approach {name} = {v} rad is outside [{lo}, {hi}]"));
            }
        }
        Ok(())
    }

    /// Whether a run whose first measurement has lateral angle `psi0` starts with the approach.
    pub fn triggers(&self, psi0: f64) -> bool {
        match self.mode {
            ApproachMode::Auto => psi0.abs() > self.psi_trigger,
            ApproachMode::On => true,
            ApproachMode::Off => false,
        }
    }

    /// The slew and magnitude bounds of the approach's commands.
    pub fn limits(&self) -> Limits {
        Limits {
            v_max: self.v_max,
            w_max: self.w_max,
            a_max: self.a_max,
            alpha_max: self.alpha_max,
        }
    }
}

/// The heading at which a robot at `from` drives straight at `to`, forwards (`sig = 1`, along
/// its +y, `(-sin phi, cos phi)`) or in reverse (`sig = -1`).
pub fn travel_heading(from: [f64; 2], to: [f64; 2], sig: f64) -> f64 {
    let (dx, dy) = (sig * (to[0] - from[0]), sig * (to[1] - from[1]));
    (-dx).atan2(dy)
}

/// One leg of the go stage: where to, in which direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// -1: behind the target (y < 0), +1 in front of it.
    pub side: f64,
    /// The waypoint W.
    pub waypoint: [f64; 2],
    /// +1 forwards, -1 in reverse.
    pub sig: f64,
    /// Estimated time: distance / vA + rotation / wA, s.
    pub cost_s: f64,
}

/// The heading the law wants at lateral angle `psi`: `xi2 = K* psi`, i.e. `phi = -atan(K* psi)`.
pub fn law_heading(k_star: f64, psi: f64) -> f64 {
    -(k_star * psi).atan()
}

/// How far `heading` lies outside `[-limit, limit]`, rad (0 inside).
fn excess(heading: f64, limit: f64) -> f64 {
    (wrap(heading).abs() - limit).max(0.0)
}

/// The better direction to drive from `p` (heading `phi`) to `w` and on to the law's heading
/// there: `(sig, rotation, excess over the heading limit)`. Less excess wins (0 for both when
/// both stay within the limit), then less rotation.
fn best_direction(p: [f64; 2], phi: f64, w: [f64; 2], k_star: f64, limit: f64) -> (f64, f64, f64) {
    let phi_end = law_heading(k_star, (w[0] / w[1]).atan());
    let option = |sig: f64| {
        let phi_a = travel_heading(p, w, sig);
        let rotation = wrap(phi_a - phi).abs() + wrap(phi_end - phi_a).abs();
        (sig, rotation, excess(phi_a, limit))
    };
    let (f, r) = (option(1.0), option(-1.0));
    if (r.2, r.1) < (f.2, f.1) { r } else { f }
}

/// Plans the approach from the estimated start pose (see the module's step 1).
pub fn plan_leg(start: PoseEstimate, p: &ApproachParams, k_star: f64) -> Leg {
    let from = [start.x, start.y];
    let lateral = if start.x < 0.0 { -1.0 } else { 1.0 };
    let leg = |side: f64| {
        let psi_s = side * lateral * p.psi_waypoint;
        let w = [
            side * p.r_waypoint * psi_s.sin(),
            side * p.r_waypoint * psi_s.cos(),
        ];
        let (sig, rotation, excess) = best_direction(from, start.phi, w, k_star, p.heading_limit);
        let dist = (w[0] - from[0]).hypot(w[1] - from[1]);
        let cost_s = dist / p.v_max + rotation / p.w_max;
        (
            Leg {
                side,
                waypoint: w,
                sig,
                cost_s,
            },
            excess,
        )
    };
    let (behind, in_front) = (leg(-1.0), leg(1.0));
    // Less excess over the heading limit wins, then the cheaper leg.
    if (in_front.1, in_front.0.cost_s) < (behind.1, behind.0.cost_s) {
        in_front.0
    } else {
        behind.0
    }
}

/// Which stage of the approach produced a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ApproachStage {
    Go,
    Turn,
}

/// What [`Approach::step`] decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ApproachStep {
    /// Apply `(v, w)` (before the approach's limits).
    Command {
        v: f64,
        w: f64,
        stage: ApproachStage,
    },
    /// The turn is complete: the law takes over with this very measurement.
    Done,
}

/// Progress watch of the go stage: the time and distance of the last 5 cm of progress.
const STALL_PROGRESS_M: f64 = 0.05;
/// A stalled waypoint is pulled this far towards the target.
const STALL_SHRINK: f64 = 0.6;
/// After this many stalls the go stage ends where the robot is (the waypoint would otherwise
/// shrink towards the target itself).
const MAX_STALLS: u32 = 3;
/// While the heading error exceeds this the robot mostly turns (its speed factor
/// `cos^2 e` is below 1/2): no progress is expected, so the stall watch waits.
const TURNING_ERROR: f64 = FRAC_PI_4;
/// A turn that has not settled after this long hands over anyway (the law's plan then starts
/// with a rotation of its own if it needs one).
const TURN_TIMEOUT_S: f64 = 30.0;
/// Below this |v| (m/s) the robot counts as stopped.
const STOPPED_MPS: f64 = 1e-9;
/// The bearing to W is frozen inside this distance, m: close to W it swings with every
/// centimetre of position noise.
const FREEZE_RANGE_M: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    Go {
        /// The heading to W once frozen.
        frozen: Option<f64>,
        /// (time, distance) of the last progress.
        progress: (f64, f64),
    },
    Turn {
        /// When the turn began.
        since: f64,
        /// Sum and count of psi since the robot stopped (psi is constant at v = 0: averaging
        /// removes its noise from phi*).
        psi_sum: f64,
        psi_n: u32,
    },
}

/// The approach's state: a plain value, stepped once per control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    params: ApproachParams,
    k_star: f64,
    leg: Leg,
    stage: Stage,
    /// Re-plans after stalls.
    stalls: u32,
}

impl Approach {
    /// An approach from the estimated start pose at time `t` (s).
    pub fn new(params: ApproachParams, k_star: f64, start: PoseEstimate, t: f64) -> Self {
        let leg = plan_leg(start, &params, k_star);
        let rho = (leg.waypoint[0] - start.x).hypot(leg.waypoint[1] - start.y);
        Self {
            params,
            k_star,
            leg,
            stage: Stage::Go {
                frozen: None,
                progress: (t, rho),
            },
            stalls: 0,
        }
    }

    /// The current leg.
    pub fn leg(&self) -> Leg {
        self.leg
    }

    /// How many times the go stage stalled and was re-planned.
    pub fn stalls(&self) -> u32 {
        self.stalls
    }

    /// Words of [`Approach::save`].
    pub(crate) const WORDS: usize = 11;

    /// The state that changes as the approach runs (the leg, the stalls, the stage), as words
    /// for a checkpoint; the parameters are the configuration's.
    pub(crate) fn save(&self, out: &mut [f64; Self::WORDS]) {
        let leg = self.leg;
        let (stage, a, b, c, d) = match self.stage {
            Stage::Go { frozen, progress } => (
                1.0,
                if frozen.is_some() { 1.0 } else { 0.0 },
                frozen.unwrap_or(0.0),
                progress.0,
                progress.1,
            ),
            Stage::Turn {
                since,
                psi_sum,
                psi_n,
            } => (2.0, since, psi_sum, f64::from(psi_n), 0.0),
        };
        *out = [
            leg.side,
            leg.waypoint[0],
            leg.waypoint[1],
            leg.sig,
            leg.cost_s,
            f64::from(self.stalls),
            stage,
            a,
            b,
            c,
            d,
        ];
    }

    /// The approach [`Approach::save`] wrote, with the configuration's parameters; `None` for
    /// words no approach wrote.
    pub(crate) fn restore(
        params: ApproachParams,
        k_star: f64,
        w: &[f64; Self::WORDS],
    ) -> Option<Self> {
        let count = |x: f64| {
            ((0.0..=f64::from(u32::MAX)).contains(&x) && x.fract() == 0.0).then_some(x as u32)
        };
        let stage = if w[6] == 1.0 {
            Stage::Go {
                frozen: (w[7] == 1.0).then_some(w[8]),
                progress: (w[9], w[10]),
            }
        } else if w[6] == 2.0 {
            Stage::Turn {
                since: w[7],
                psi_sum: w[8],
                psi_n: count(w[9])?,
            }
        } else {
            return None;
        };
        Some(Self {
            params,
            k_star,
            leg: Leg {
                side: w[0],
                waypoint: [w[1], w[2]],
                sig: w[3],
                cost_s: w[4],
            },
            stage,
            stalls: count(w[5])?,
        })
    }

    /// One period at time `t` with the pose estimate `p`, the measured lateral angle `psi` and
    /// the previously applied forward speed `v_prev`.
    pub fn step(&mut self, t: f64, p: PoseEstimate, psi: f64, v_prev: f64) -> ApproachStep {
        if let Stage::Go { frozen, progress } = self.stage {
            match self.go(t, p, frozen, progress) {
                Some(command) => return command,
                None => {
                    self.stage = Stage::Turn {
                        since: t,
                        psi_sum: 0.0,
                        psi_n: 0,
                    }
                }
            }
        }
        let a = self.params;
        let Stage::Turn {
            since,
            psi_sum,
            psi_n,
        } = &mut self.stage
        else {
            unreachable!("the go stage returned or switched to the turn");
        };
        let stopped = v_prev.abs() < STOPPED_MPS;
        // While the robot still rolls to a stop psi moves: use the latest value until then.
        let psi_ref = if stopped {
            *psi_sum += psi;
            *psi_n += 1;
            *psi_sum / f64::from(*psi_n)
        } else {
            psi
        };
        let target = law_heading(self.k_star, psi_ref);
        let e = wrap(target - p.phi);
        if stopped && (e.abs() < a.turn_tolerance || t - *since > TURN_TIMEOUT_S) {
            return ApproachStep::Done;
        }
        ApproachStep::Command {
            v: 0.0,
            w: (a.kw * e).clamp(-a.w_max, a.w_max),
            stage: ApproachStage::Turn,
        }
    }

    /// One period of the go stage: its command, or `None` when it ends (the cone is entered,
    /// the waypoint reached or passed, or it stalled too often).
    fn go(
        &mut self,
        t: f64,
        p: PoseEstimate,
        frozen: Option<f64>,
        mut progress: (f64, f64),
    ) -> Option<ApproachStep> {
        let a = self.params;
        let here = [p.x, p.y];
        let mut w = self.leg.waypoint;
        let mut rho = (w[0] - p.x).hypot(w[1] - p.y);
        let in_cone = p.y * self.leg.side > 0.0 && (p.x / p.y).atan().abs() < a.psi_enter;
        let passed = frozen.is_some_and(|h| {
            let (dx, dy) = (-h.sin() * self.leg.sig, h.cos() * self.leg.sig);
            (w[0] - p.x) * dx + (w[1] - p.y) * dy <= 0.0
        });
        if in_cone || rho < a.tolerance || passed {
            return None;
        }
        let mut frozen = frozen;
        if rho < progress.1 - STALL_PROGRESS_M {
            progress = (t, rho);
        } else if t - progress.0 > a.stall_s {
            if self.stalls + 1 >= MAX_STALLS {
                return None;
            }
            // Pull W towards the target and re-plan the direction from here.
            w = [w[0] * STALL_SHRINK, w[1] * STALL_SHRINK];
            let (sig, _, _) = best_direction(here, p.phi, w, self.k_star, a.heading_limit);
            self.leg.waypoint = w;
            self.leg.sig = sig;
            self.stalls += 1;
            rho = (w[0] - p.x).hypot(w[1] - p.y);
            progress = (t, rho);
            frozen = None;
        }
        let sig = self.leg.sig;
        let frozen =
            frozen.or_else(|| (rho < FREEZE_RANGE_M).then(|| travel_heading(here, w, sig)));
        let heading = frozen
            .unwrap_or_else(|| travel_heading(here, w, sig))
            .clamp(-a.heading_limit, a.heading_limit);
        let e = wrap(heading - p.phi);
        if e.abs() > TURNING_ERROR {
            // Turning, not driving: no progress is due yet.
            progress.0 = t;
        }
        self.stage = Stage::Go { frozen, progress };
        let speed = a.v_max.min(a.kv * rho + 0.05) * e.cos().max(0.0).powi(2);
        Some(ApproachStep::Command {
            v: sig * speed,
            w: (a.kw * e).clamp(-a.w_max, a.w_max),
            stage: ApproachStage::Go,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deg(d: f64) -> f64 {
        d.to_radians()
    }

    #[test]
    fn wrap_and_travel_heading() {
        assert!((wrap(deg(190.0)) - deg(-170.0)).abs() < 1e-12);
        assert!((wrap(deg(-190.0)) - deg(170.0)).abs() < 1e-12);
        // Straight ahead along +y is heading 0; along -x is +90 deg.
        assert!(travel_heading([0.0, 0.0], [0.0, 5.0], 1.0).abs() < 1e-15);
        assert!((travel_heading([0.0, 0.0], [-5.0, 0.0], 1.0) - deg(90.0)).abs() < 1e-15);
        // In reverse towards -y the robot faces +y.
        assert!(travel_heading([0.0, 0.0], [0.0, -5.0], -1.0).abs() < 1e-15);
    }

    #[test]
    fn plan_picks_side_and_direction() {
        let p = ApproachParams::default();
        // Beside the target on +x, slightly behind, facing +y: the waypoint behind on +x,
        // reached in reverse (the robot keeps facing roughly +y).
        let leg = plan_leg(
            PoseEstimate {
                x: 10.0,
                y: -1.0,
                phi: 0.0,
            },
            &p,
            2.0,
        );
        assert_eq!(leg.side, -1.0);
        assert!(leg.waypoint[0] > 0.0 && leg.waypoint[1] < 0.0);
        assert!((leg.waypoint[0].hypot(leg.waypoint[1]) - 6.0).abs() < 1e-12);
        assert!(((leg.waypoint[0] / leg.waypoint[1]).atan() + deg(20.0)).abs() < 1e-12);
        assert_eq!(leg.sig, -1.0);
        // Slightly in front on -x: the front waypoint on -x.
        let leg = plan_leg(
            PoseEstimate {
                x: -10.0,
                y: 1.5,
                phi: deg(-10.0),
            },
            &p,
            2.0,
        );
        assert_eq!(leg.side, 1.0);
        assert!(leg.waypoint[0] < 0.0 && leg.waypoint[1] > 0.0);
    }

    #[test]
    fn heading_limit_prefers_legs_that_keep_facing_forward() {
        let p = ApproachParams {
            heading_limit: deg(60.0),
            ..ApproachParams::default()
        };
        for x in [-11.0, -7.0, 7.0, 11.0] {
            for phi in [-70.0, 0.0, 70.0] {
                let start = PoseEstimate {
                    x,
                    y: 0.5,
                    phi: deg(phi),
                };
                let leg = plan_leg(start, &p, 2.0);
                let h = travel_heading([start.x, start.y], leg.waypoint, leg.sig);
                assert!(
                    h.abs() <= deg(60.0),
                    "x {x} phi {phi}: heading {}",
                    h.to_degrees()
                );
            }
        }
    }

    fn at(x: f64, y: f64, phi_deg: f64) -> PoseEstimate {
        PoseEstimate {
            x,
            y,
            phi: deg(phi_deg),
        }
    }

    /// The heading that drives from `from` straight at the current waypoint.
    fn leg_heading(a: &Approach, from: PoseEstimate) -> f64 {
        travel_heading([from.x, from.y], a.leg().waypoint, a.leg().sig)
    }

    fn command(step: ApproachStep) -> (f64, f64, ApproachStage) {
        match step {
            ApproachStep::Command { v, w, stage } => (v, w, stage),
            ApproachStep::Done => panic!("unexpected hand-over"),
        }
    }

    #[test]
    fn a_robot_that_makes_no_progress_stalls_and_pulls_the_waypoint_in() {
        let p = ApproachParams::default();
        let start = at(12.0, -1.0, 0.0);
        let mut a = Approach::new(p, 2.0, start, 0.0);
        let w0 = a.leg().waypoint;
        // The robot stays where it is, facing the way it should drive: no progress.
        let still = PoseEstimate {
            phi: leg_heading(&a, start),
            ..start
        };
        let mut t = 0.0;
        while a.stalls() == 0 {
            let (v, _, stage) = command(a.step(t, still, 0.0, 0.0));
            assert_eq!(stage, ApproachStage::Go);
            assert!(v != 0.0);
            t += 0.3;
            assert!(t < p.stall_s + 1.0, "no stall after {t} s");
        }
        assert!(t > p.stall_s);
        let w1 = a.leg().waypoint;
        assert!((w1[0] - 0.6 * w0[0]).abs() < 1e-12 && (w1[1] - 0.6 * w0[1]).abs() < 1e-12);
        // Stalling again and again ends the go stage instead of shrinking W to the target.
        while let (_, _, ApproachStage::Go) = command(a.step(t, still, 0.0, 0.0)) {
            t += 0.3;
            assert!(t < 10.0 * p.stall_s, "the go stage never ended");
        }
        assert_eq!(a.stalls(), MAX_STALLS - 1);
    }

    #[test]
    fn turning_in_place_is_no_stall() {
        let p = ApproachParams::default();
        // Facing away from the waypoint: the robot turns for a long time before it drives.
        let start = at(12.0, -1.0, 0.0);
        let mut a = Approach::new(p, 2.0, start, 0.0);
        let away = PoseEstimate {
            phi: wrap(leg_heading(&a, start) + deg(120.0)),
            ..start
        };
        for k in 0..100 {
            command(a.step(f64::from(k) * 0.3, away, 0.0, 0.0));
        }
        assert_eq!(a.stalls(), 0);
    }

    #[test]
    fn the_go_stage_ends_at_or_past_the_waypoint() {
        let p = ApproachParams::default();
        let start = at(12.0, -1.0, 0.0);
        // Reaching W (within tolA).
        let mut a = Approach::new(p, 2.0, start, 0.0);
        let w = a.leg().waypoint;
        let near = at(w[0] + 0.1, w[1], 0.0);
        assert_eq!(command(a.step(0.3, near, -0.3, 0.2)).2, ApproachStage::Turn);
        // Passing it: inside 1 m the heading is frozen; a pose beyond W along it ends the stage.
        let mut a = Approach::new(p, 2.0, start, 0.0);
        let sig = a.leg().sig;
        let before = at(w[0] + 0.6, w[1] + 0.3, 0.0);
        let h = travel_heading([before.x, before.y], w, sig);
        assert_eq!(command(a.step(0.3, before, -0.3, 0.2)).2, ApproachStage::Go);
        let (dx, dy) = (-h.sin() * sig, h.cos() * sig);
        let beyond = at(w[0] + 0.3 * dx, w[1] + 0.3 * dy, 0.0);
        assert!((w[0] - beyond.x).hypot(w[1] - beyond.y) > p.tolerance);
        assert_eq!(
            command(a.step(0.6, beyond, -0.3, 0.2)).2,
            ApproachStage::Turn
        );
    }

    #[test]
    fn the_go_stage_steers_within_the_heading_limit() {
        let p = ApproachParams {
            heading_limit: deg(35.0),
            ..ApproachParams::default()
        };
        let start = at(12.0, 1.0, 35.0);
        let mut a = Approach::new(p, 2.0, start, 0.0);
        let h = leg_heading(&a, start);
        assert!(
            h.abs() > deg(35.0),
            "the straight line needs {} deg",
            h.to_degrees()
        );
        // At the bound, on the side of the straight line: no turn, full speed.
        let at_bound = PoseEstimate {
            phi: deg(35.0).copysign(h),
            ..start
        };
        let (v, w, _) = command(a.step(0.3, at_bound, 0.0, 0.0));
        assert!(w.abs() < 1e-12, "{w}");
        assert!((v.abs() - p.v_max).abs() < 1e-12, "{v}");
    }

    /// The approach on the exact pose drives an exact unicycle from beside the target into the
    /// law's domain, at the law's heading, with v = 0.
    #[test]
    fn reaches_the_cone_and_turns_to_the_law_heading() {
        let p = ApproachParams::default();
        let limits = p.limits();
        for &(x, y, phi) in &[
            (10.0, 0.0, 0.0),
            (-8.0, 2.0, 60.0),
            (12.0, -3.0, -75.0),
            (-6.0, -1.0, 30.0),
            (5.0, 4.0, 80.0),
        ] {
            let mut pose = crate::Pose::new(x, y, deg(phi));
            let est = |q: crate::Pose| PoseEstimate {
                x: q.x,
                y: q.y,
                phi: q.phi,
            };
            let mut a = Approach::new(p, 2.0, est(pose), 0.0);
            let mut prev = (0.0, 0.0);
            let ts = 0.3;
            let mut done = None;
            for k in 0..400 {
                let t = k as f64 * ts;
                let psi = (pose.x / pose.y).atan();
                match a.step(t, est(pose), psi, prev.0) {
                    ApproachStep::Done => {
                        done = Some(t);
                        break;
                    }
                    ApproachStep::Command { v, w, .. } => {
                        prev = limits.apply(v, w, prev, ts);
                        pose = crate::integrate(pose, prev.0, prev.1, ts);
                    }
                }
            }
            let t = done.unwrap_or_else(|| panic!("start ({x}, {y}, {phi}): no hand-over"));
            let psi = (pose.x / pose.y).atan();
            assert!(
                psi.abs() < deg(26.0),
                "({x}, {y}, {phi}): psi {}",
                psi.to_degrees()
            );
            assert!(wrap(pose.phi - law_heading(2.0, psi)).abs() < deg(0.5));
            assert!(t < 70.0, "({x}, {y}, {phi}): hand-over at {t} s");
            assert_eq!(prev.0, 0.0);
        }
    }
}
