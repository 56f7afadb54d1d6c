//! The approach phase: how a start beside the target reaches the law's domain
//! (docs/METHOD.md, "Starts beside the target").
//!
//! The law of [`crate::law`] needs the robot roughly behind or in front of the target
//! (|psi| < ~50 deg): psi = atan(x/y) wraps at y = 0, and the heading K psi would have to pass
//! 90 deg. From a start beside the target the approach first drives, on the estimated pose alone,
//! to a waypoint inside that domain and turns to the heading the law wants there; the law then
//! starts as if that instant were t = 0.
//!
//! Everything comes from the measured tensor: [`Measurement::pose`] reads the heading over the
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
//!    target and the leg re-planned).
//! 3. **Turn**: in place (v = 0, so psi does not change) to `phi* = -atan(K* psi)`, the heading
//!    from which eq. 10 with K0 = K* turns the robot onto the target's axis.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::law::{Limits, Measurement};

/// `a` wrapped into [-pi, pi).
pub fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// When the approach runs.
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
    /// kwA: turn rate per radian of heading error, 1/s (default 1).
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

impl ApproachParams {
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

/// A planar pose estimate in the target frame (m, m, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    pub x: f64,
    pub y: f64,
    pub phi: f64,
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

/// The best direction to drive from `p` (heading `phi`) to `w` and on to the law's heading
/// there: `(sig, rotation, peak |heading|)`.
fn best_direction(p: [f64; 2], phi: f64, w: [f64; 2], k_star: f64, limit: f64) -> (f64, f64, bool) {
    let phi_end = law_heading(k_star, (w[0] / w[1]).atan());
    let option = |sig: f64| {
        let phi_a = travel_heading(p, w, sig);
        let rotation = wrap(phi_a - phi).abs() + wrap(phi_end - phi_a).abs();
        (sig, rotation, wrap(phi_a).abs() <= limit)
    };
    let (f, r) = (option(1.0), option(-1.0));
    // A direction within the heading limit beats one outside it; then less rotation wins.
    match (f.2, r.2) {
        (true, false) => f,
        (false, true) => r,
        _ if r.1 < f.1 => r,
        _ => f,
    }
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
        let (sig, rotation, within) = best_direction(from, start.phi, w, k_star, p.heading_limit);
        let dist = (w[0] - from[0]).hypot(w[1] - from[1]);
        let cost_s = dist / p.v_max + rotation / p.w_max;
        (
            Leg {
                side,
                waypoint: w,
                sig,
                cost_s,
            },
            within,
        )
    };
    let (behind, in_front) = (leg(-1.0), leg(1.0));
    match (behind.1, in_front.1) {
        (true, false) => behind.0,
        (false, true) => in_front.0,
        _ if in_front.0.cost_s < behind.0.cost_s => in_front.0,
        _ => behind.0,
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

    /// One period at time `t` with the pose estimate `p`, the measured lateral angle `psi` and
    /// the previously applied forward speed `v_prev`.
    pub fn step(&mut self, t: f64, p: PoseEstimate, psi: f64, v_prev: f64) -> ApproachStep {
        let a = self.params;
        if let Stage::Go { frozen, progress } = self.stage {
            let w = self.leg.waypoint;
            let rho = (w[0] - p.x).hypot(w[1] - p.y);
            let in_cone = p.y * self.leg.side > 0.0 && (p.x / p.y).atan().abs() < a.psi_enter;
            let passed = frozen.is_some_and(|h| {
                let (dx, dy) = (-h.sin() * self.leg.sig, h.cos() * self.leg.sig);
                (w[0] - p.x) * dx + (w[1] - p.y) * dy <= 0.0
            });
            if in_cone || rho < a.tolerance || passed {
                self.stage = Stage::Turn {
                    psi_sum: 0.0,
                    psi_n: 0,
                };
            } else {
                let mut progress = progress;
                if rho < progress.1 - STALL_PROGRESS_M {
                    progress = (t, rho);
                } else if t - progress.0 > a.stall_s {
                    // Pull W towards the target and re-plan the direction from here.
                    let w = [w[0] * STALL_SHRINK, w[1] * STALL_SHRINK];
                    let (sig, _, _) =
                        best_direction([p.x, p.y], p.phi, w, self.k_star, a.heading_limit);
                    self.leg.waypoint = w;
                    self.leg.sig = sig;
                    self.stalls += 1;
                    let rho = (w[0] - p.x).hypot(w[1] - p.y);
                    self.stage = Stage::Go {
                        frozen: None,
                        progress: (t, rho),
                    };
                    return self.step(t, p, psi, v_prev);
                }
                let w = self.leg.waypoint;
                let frozen = frozen.or_else(|| {
                    (rho < FREEZE_RANGE_M).then(|| travel_heading([p.x, p.y], w, self.leg.sig))
                });
                self.stage = Stage::Go { frozen, progress };
                let heading = frozen.unwrap_or_else(|| travel_heading([p.x, p.y], w, self.leg.sig));
                let heading = heading.clamp(-a.heading_limit, a.heading_limit);
                let e = wrap(heading - p.phi);
                let speed = a.v_max.min(a.kv * rho + 0.05) * e.cos().max(0.0).powi(2);
                return ApproachStep::Command {
                    v: self.leg.sig * speed,
                    w: (a.kw * e).clamp(-a.w_max, a.w_max),
                    stage: ApproachStage::Go,
                };
            }
        }
        let Stage::Turn { psi_sum, psi_n } = &mut self.stage else {
            unreachable!("the go stage returned or switched to the turn");
        };
        // While the robot still rolls to a stop psi moves: use the latest value until v = 0.
        let psi_ref = if v_prev == 0.0 {
            *psi_sum += psi;
            *psi_n += 1;
            *psi_sum / f64::from(*psi_n)
        } else {
            psi
        };
        let target = law_heading(self.k_star, psi_ref);
        let e = wrap(target - p.phi);
        if v_prev == 0.0 && e.abs() < a.turn_tolerance {
            return ApproachStep::Done;
        }
        ApproachStep::Command {
            v: 0.0,
            w: (a.kw * e).clamp(-a.w_max, a.w_max),
            stage: ApproachStage::Turn,
        }
    }
}

impl Measurement {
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
