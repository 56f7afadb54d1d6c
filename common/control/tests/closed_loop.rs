//! Closed loop with an ideal (noise-free, analytic) measurement model and the exact unicycle.
//!
//! The tensor of (virtual target, C1, C2) comes from the geometry crate's analytic form and is
//! normalised by `T_N = T323 = -ty1` (all starts here are behind the target, and T313 = 0 for
//! L1); `tz = tz_norm T_N`, so the normalised tz-elements equal `tz_norm`. The outputs are the
//! geometry crate's `outputs`, so this also checks that the two crates agree on conventions.

use std::f64::consts::PI;
use trifocal_control::{Controller, ControllerConfig, Measurement, Phase, Plan, Pose, integrate};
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
