//! Closed loop with an ideal (noise-free, analytic) measurement model and the exact unicycle.
//!
//! The tensor of (virtual target, C1, C2) comes from the geometry crate's analytic form and is
//! normalised by `T_N = T323 = -ty1` (all starts here are behind the target, and T313 = 0 for
//! L1); `tz = tz_norm T_N`, so the normalised tz-elements equal `tz_norm`. The outputs are the
//! geometry crate's `outputs`, so this also checks that the two crates agree on conventions.

use std::f64::consts::PI;
use trifocal_control::{
    ApproachMode, ApproachParams, Controller, ControllerConfig, Measurement, Phase, Plan, Pose,
    integrate,
};
use trifocal_geometry::tensor::{Element, TrifocalTensor};

/// Normalised tensor of (virtual target at height tz, C1, C2), built by the geometry crate, and
/// alpha = 1 / T_N.
fn tensor(c1: Pose, c2: Pose, tz_norm: f64) -> (TrifocalTensor, f64) {
    let t_n = -c1.translation().1; // T323 = -t_y1, the normaliser behind the target
    let metric = TrifocalTensor::from_planar_poses(c1, c2, tz_norm * t_n);
    (metric.normalised_by(Element::T323).unwrap(), 1.0 / t_n)
}

fn measure(c1: Pose, c2: Pose, tz_norm: f64) -> Measurement {
    Measurement::from_tensor(&tensor(c1, c2, tz_norm).0, tz_norm)
}

#[test]
fn ideal_model_matches_closed_forms() {
    let c1 = Pose::new(4.0, -9.0, 40f64.to_radians());
    let c2 = Pose::new(2.5, -6.0, -0.3);
    let (t, alpha) = tensor(c1, c2, 1.0);
    let m = measure(c1, c2, 1.0);
    let (x, y, phi) = (c2.x, c2.y, c2.phi);
    assert!((m.xi1 - alpha * (x * phi.sin() - y * phi.cos())).abs() < 1e-14);
    assert!((m.xi2 + phi.tan()).abs() < 1e-14);
    assert!((m.psi - (x / y).atan()).abs() < 1e-14);
    assert!((m.t131 + phi.cos()).abs() < 1e-14 && (m.t132 - phi.sin()).abs() < 1e-14);
    assert!((t.t323() - 1.0).abs() < 1e-15, "normaliser T323 = 1");
    for z in [
        t.t133(),
        t.t233(),
        t.t311(),
        t.t312(),
        t.t321(),
        t.t322(),
        t.t333(),
    ] {
        assert!(
            z.abs() < 1e-15,
            "the 7 elements outside the virtual set vanish"
        );
    }
}

struct Outcome {
    plan: Plan,
    fin: Pose,
    pos_err: f64,
    phi_err_deg: f64,
    v_max: f64,
    w_max_deg: f64,
    max_phi_deg: f64,
}

fn run(start: Pose, tz_norm: f64) -> Outcome {
    let ts: f64 = 0.3;
    let cfg = ControllerConfig::default();
    let c1 = start;
    let mut pose = start.ahead(1.0);
    let (_, alpha) = tensor(c1, pose, tz_norm);
    let mut ctl = Controller::new(cfg, alpha).unwrap();
    let (mut v_max, mut w_max, mut max_phi): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let steps = (100.0 / ts).round() as usize;
    for k in 0..steps {
        let t = k as f64 * ts;
        let cmd = ctl.step(t, measure(c1, pose, tz_norm));
        assert_ne!(cmd.phase, Phase::Fault, "fault at t = {t}");
        if let Plan::RotateThenTrack { .. } = ctl.plan().unwrap()
            && t < 18.0 - 1e-9
        {
            assert_eq!(cmd.phase, Phase::Rotate);
            assert_eq!(cmd.v, 0.0);
        }
        v_max = v_max.max(cmd.v.abs());
        w_max = w_max.max(cmd.w.abs());
        max_phi = max_phi.max(pose.phi.abs());
        pose = integrate(pose, cmd.v, cmd.w, ts);
    }
    let phi_wrapped = (pose.phi + PI).rem_euclid(2.0 * PI) - PI;
    Outcome {
        plan: ctl.plan().unwrap(),
        fin: pose,
        pos_err: pose.x.hypot(pose.y),
        phi_err_deg: phi_wrapped.abs().to_degrees(),
        v_max,
        w_max_deg: w_max.to_degrees(),
        max_phi_deg: max_phi.to_degrees(),
    }
}

fn check(name: &str, start: Pose) {
    for tz_norm in [1.0, -1.0] {
        let o = run(start, tz_norm);
        println!(
            "{name} tz_norm {tz_norm:+}: plan {:?}, final position error {:.3e} m, heading error \
             {:.3e} deg, max |v| {:.3} m/s, max |w| {:.2} deg/s, max |phi| {:.1} deg, final (x, y) = ({:.2e}, {:.2e})",
            o.plan, o.pos_err, o.phi_err_deg, o.v_max, o.w_max_deg, o.max_phi_deg, o.fin.x, o.fin.y
        );
        assert!(o.pos_err < 0.01, "{name}: position error {} m", o.pos_err);
        assert!(
            o.phi_err_deg < 0.05,
            "{name}: heading error {} deg",
            o.phi_err_deg
        );
        assert!(o.v_max < 0.5, "{name}: max |v| {}", o.v_max);
    }
}

#[test]
fn l1_reaches_target() {
    check("L1", Pose::new(0.0, -11.0, 0.0));
}

#[test]
fn l2_reaches_target() {
    check("L2", Pose::new(4.0, -9.0, 40f64.to_radians()));
}

#[test]
fn l3_reaches_target() {
    check("L3", Pose::new(-5.0, -13.0, 0.0));
}

#[test]
fn mirrored_l2_with_negative_heading_reaches_target() {
    // (4, -9, -40 deg): K0 ~ -2, the paper's test would choose eq. 10 and end 9.3 m off.
    check("L2'", Pose::new(4.0, -9.0, -40f64.to_radians()));
}

#[test]
fn controller_is_deterministic() {
    let start = Pose::new(-5.0, -13.0, 0.0);
    let go = || {
        let c1 = start;
        let mut pose = Pose::new(-5.0, -12.0, 0.0);
        let (_, alpha) = tensor(c1, pose, 1.0);
        let mut ctl = Controller::new(ControllerConfig::default(), alpha).unwrap();
        let mut trace = [0.0f64; 64];
        for k in 0..333 {
            let cmd = ctl.step(k as f64 * 0.3, measure(c1, pose, 1.0));
            pose = integrate(pose, cmd.v, cmd.w, 0.3);
            trace[k % 64] += cmd.v + 3.0 * cmd.w;
        }
        (
            pose.x.to_bits(),
            pose.y.to_bits(),
            pose.phi.to_bits(),
            trace.map(f64::to_bits),
        )
    };
    assert_eq!(go(), go());
}

/// The ideal tensor normalised as the pipeline does: by T313 or T323, whichever is larger in
/// magnitude (beside the target T323 = -t_y1 can vanish).
fn tensor_any_side(c1: Pose, c2: Pose, tz_norm: f64) -> (TrifocalTensor, f64) {
    let (tx1, ty1) = c1.translation();
    let (element, t_n) = if tx1.abs() > ty1.abs() {
        (Element::T313, -tx1)
    } else {
        (Element::T323, -ty1)
    };
    let metric = TrifocalTensor::from_planar_poses(c1, c2, tz_norm * t_n);
    (metric.normalised_by(element).unwrap(), 1.0 / t_n)
}

struct AroundOutcome {
    fin: Pose,
    phases: Vec<Phase>,
    handover: Option<f64>,
    max_phi_deg: f64,
}

/// 100 s from `start` with the ideal measurement model (initial move of 1 m included).
fn run_around(start: Pose, tz_norm: f64) -> AroundOutcome {
    let ts = 0.3;
    let c1 = start;
    let mut pose = start.ahead(1.0);
    let (_, alpha) = tensor_any_side(c1, pose, tz_norm);
    let mut ctl = Controller::new(ControllerConfig::default(), alpha).unwrap();
    let mut phases: Vec<Phase> = Vec::new();
    let mut max_phi: f64 = 0.0;
    let mut v_prev: f64 = 0.0;
    for k in 0..(100.0 / ts) as usize {
        let m = Measurement::from_tensor(&tensor_any_side(c1, pose, tz_norm).0, tz_norm);
        let cmd = ctl.step(k as f64 * ts, m);
        assert_ne!(cmd.phase, Phase::Fault, "{start:?}: fault at step {k}");
        if phases.last() != Some(&cmd.phase) {
            phases.push(cmd.phase);
        }
        if cmd.phase == Phase::ApproachTurn {
            // In place, once the robot has stopped (its deceleration is rate-limited).
            assert!(
                cmd.v.abs() <= v_prev.abs(),
                "{start:?}: the turn accelerates"
            );
        }
        v_prev = cmd.v;
        max_phi = max_phi.max(pose.phi.abs());
        pose = integrate(pose, cmd.v, cmd.w, ts);
    }
    AroundOutcome {
        fin: pose,
        phases,
        handover: ctl.handover(),
        max_phi_deg: max_phi.to_degrees(),
    }
}

/// Starts all around the target (every 30 deg of bearing, 5 to 15 m, headings -60..60 deg):
/// with exact measurements every one reaches the target within 5 mm and 0.01 deg; those beside it (|psi0| > 45 deg at
/// t = 0) through the approach, the others exactly as without it.
#[test]
fn starts_all_around_the_target_reach_it() {
    let mut approached = 0;
    let mut worst: (f64, f64) = (0.0, 0.0);
    for bearing in (0..12).map(|i| f64::from(i * 30 - 180).to_radians()) {
        for r in [5.0, 10.0, 15.0] {
            for phi in [-60.0f64, 0.0, 60.0] {
                let start = Pose::new(r * bearing.sin(), -r * bearing.cos(), phi.to_radians());
                let at0 = start.ahead(1.0);
                let beside = (at0.x / at0.y).atan().abs() > 45f64.to_radians();
                let o = run_around(start, 1.0);
                let name = format!("start ({:.2}, {:.2}, {phi} deg)", start.x, start.y);
                let pos = o.fin.x.hypot(o.fin.y);
                let ori = ((o.fin.phi + PI).rem_euclid(2.0 * PI) - PI)
                    .abs()
                    .to_degrees();
                worst = (worst.0.max(pos), worst.1.max(ori));
                // 5 mm: once the end fade has set xi2d to 0 the lateral error is zero
                // dynamics (METHOD.md 3.7); the fade at 0.5%/1% of |t2(0)| leaves up to 2.1 mm
                // (at 2.5%/5% it was 2.05 cm), and the integrator fading with it 0.0 deg.
                assert!(
                    pos < 0.005 && ori < 0.01,
                    "{name}: ended {pos} m, {ori} deg off"
                );
                if beside {
                    approached += 1;
                    assert_eq!(
                        &o.phases[..2],
                        &[Phase::ApproachGo, Phase::ApproachTurn],
                        "{name}"
                    );
                    assert!(!o.phases[2..].contains(&Phase::ApproachGo), "{name}");
                    let t_b = o.handover.expect("the law took over");
                    assert!(t_b < 60.0, "{name}: hand-over at {t_b} s");
                } else {
                    assert!(!o.phases.contains(&Phase::ApproachGo), "{name}");
                    assert_eq!(o.handover, None);
                    assert!(o.max_phi_deg < 90.0);
                }
            }
        }
    }
    println!("{approached} of 108 starts approached; worst final error {worst:?} (m, deg)");
    assert!(approached > 30, "the grid must exercise the approach");
}

#[test]
fn the_approach_can_be_forced_on_and_off() {
    // The phase of the first command from `start` (after its 1 m initial move) in `mode`.
    let first = |start: Pose, mode| {
        let config = ControllerConfig {
            approach: ApproachParams {
                mode,
                ..ApproachParams::default()
            },
            ..ControllerConfig::default()
        };
        let (t, alpha) = tensor_any_side(start, start.ahead(1.0), 1.0);
        let m = Measurement::from_tensor(&t, 1.0);
        Controller::new(config, alpha).unwrap().step(0.0, m).phase
    };
    // Beside the target, off: the published law's first command is the law's.
    let beside = Pose::new(10.0, -1.0, 0.0);
    assert!(matches!(
        first(beside, ApproachMode::Off),
        Phase::Rotate | Phase::Track
    ));
    assert_eq!(first(beside, ApproachMode::Auto), Phase::ApproachGo);
    // L2 is inside the domain: auto leaves it alone, on approaches it all the same.
    let l2 = Pose::new(4.0, -9.0, 40f64.to_radians());
    assert_eq!(first(l2, ApproachMode::Auto), Phase::Track);
    assert!(matches!(
        first(l2, ApproachMode::On),
        Phase::ApproachGo | Phase::ApproachTurn
    ));
}

#[test]
fn measured_pose_is_the_true_pose() {
    for &(x, y, phi) in &[
        (10.0, 0.0, 0.0),
        (-8.0, 3.0, 2.5),
        (3.0, -9.0, -1.9),
        (0.5, 12.0, 3.0),
    ] {
        let c1 = Pose::new(x + 1.0, y - 2.0, 0.3);
        let c2 = Pose::new(x, y, phi);
        for tz_norm in [1.0, -1.0, 0.1] {
            let (t, alpha) = tensor_any_side(c1, c2, tz_norm);
            let p = Measurement::from_tensor(&t, tz_norm).pose(alpha);
            assert!((p.x - x).abs() < 1e-12 && (p.y - y).abs() < 1e-12, "{p:?}");
            assert!((p.phi - phi).abs() < 1e-12, "{p:?} vs {phi}");
        }
    }
}

#[test]
fn bad_approach_parameters_are_refused() {
    let mut cfg = ControllerConfig::default();
    cfg.approach.stall_s = -1.0;
    assert!(matches!(
        Controller::new(cfg, -0.1),
        Err(trifocal_control::ControlError::BadApproach(m)) if m.contains("stall_s")
    ));
    let mut cfg = ControllerConfig::default();
    cfg.approach.heading_limit = f64::NAN;
    assert!(Controller::new(cfg, -0.1).is_err());
    let mut cfg = ControllerConfig::default();
    cfg.approach.kw = 50.0;
    let c = Controller::new(cfg, -0.1).unwrap();
    assert_eq!(c.config().approach.kw, 1.0 / 0.3, "kw is capped at 1/Ts");
}
