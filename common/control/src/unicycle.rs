//! Unicycle kinematics of the robot and their exact zero-order-hold discretisation.
//!
//! Robot frame: x lateral, y forward, heading phi; the robot drives along its own +y, so
//! `x' = -sin(phi) v`, `y' = cos(phi) v`, `phi' = w` (paper eq. 1, METHOD.md section 2).
//!
//! Why exact: the simulated plant applies each command for a whole period Ts = 0.3 s. Euler
//! integration at that step would add an O(v w Ts^2) position error per step, which is the same
//! order as the sub-centimetre accuracy the closed loop is judged on. With (v, w) constant
//! over the step the motion is a circular arc (or a segment), which integrates in closed form.

/// The robot pose: the geometry crate's planar pose (x lateral, y forward, heading phi, in the
/// target frame; the heading is not wrapped, it stays continuous along a run).
pub use trifocal_geometry::tensor::PlanarPose as Pose;

/// A heading `a` wrapped into [-pi, pi) (the plant keeps its heading there; the approach
/// compares headings over the full circle); an angle already inside is returned bit for bit.
pub fn wrap(a: f64) -> f64 {
    use std::f64::consts::PI;
    if (-PI..PI).contains(&a) {
        a
    } else {
        (a + PI).rem_euclid(2.0 * PI) - PI
    }
}

/// `sin(u)/u`, with its Taylor series near 0 (where the quotient would be 0/0).
fn sinc(u: f64) -> f64 {
    if u.abs() < 1e-4 {
        let u2 = u * u;
        1.0 - u2 / 6.0 + u2 * u2 / 120.0
    } else {
        u.sin() / u
    }
}

/// Applies (v, w) for `dt` seconds, exactly.
///
/// Integrating the kinematics with `phi(s) = phi + w s` gives
/// `x(dt) = x + (v/w) (cos(phi + w dt) - cos phi)` and
/// `y(dt) = y + (v/w) (sin(phi + w dt) - sin phi)`. Both differences cancel for small `w dt`,
/// so they are rewritten with the sum-to-product identities: with `h = w dt`,
/// `x += -v dt sinc(h/2) sin(phi + h/2)`, `y += v dt sinc(h/2) cos(phi + h/2)`, which is exact,
/// free of cancellation, and reduces to the straight segment at `w = 0`.
pub fn integrate(pose: Pose, v: f64, w: f64, dt: f64) -> Pose {
    let half = 0.5 * w * dt;
    let chord = v * dt * sinc(half);
    let mid = pose.phi + half;
    Pose {
        x: pose.x - chord * mid.sin(),
        y: pose.y + chord * mid.cos(),
        phi: pose.phi + w * dt,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn rk4(mut p: Pose, v: f64, w: f64, dt: f64, n: usize) -> Pose {
        let f = |q: Pose| (-q.phi.sin() * v, q.phi.cos() * v, w);
        let h = dt / n as f64;
        for _ in 0..n {
            let add = |q: Pose, d: (f64, f64, f64), s: f64| {
                Pose::new(q.x + s * d.0, q.y + s * d.1, q.phi + s * d.2)
            };
            let k1 = f(p);
            let k2 = f(add(p, k1, h / 2.0));
            let k3 = f(add(p, k2, h / 2.0));
            let k4 = f(add(p, k3, h));
            p = Pose::new(
                p.x + h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0),
                p.y + h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1),
                p.phi + h / 6.0 * (k1.2 + 2.0 * k2.2 + 2.0 * k3.2 + k4.2),
            );
        }
        p
    }

    #[test]
    fn straight_line_follows_heading() {
        let p = integrate(Pose::new(1.0, 2.0, PI / 2.0), 0.5, 0.0, 2.0);
        // Heading pi/2 is world -x.
        assert!((p.x - 0.0).abs() < 1e-15 && (p.y - 2.0).abs() < 1e-15);
        let q = integrate(Pose::new(0.0, 0.0, 0.0), 0.3, 0.0, 1.0);
        assert_eq!((q.x, q.y, q.phi), (0.0, 0.3, 0.0));
    }

    #[test]
    fn pure_rotation_stays_in_place() {
        let p = integrate(Pose::new(1.0, -2.0, 0.3), 0.0, 0.7, 0.3);
        assert_eq!((p.x, p.y), (1.0, -2.0));
        assert!((p.phi - (0.3 + 0.21)).abs() < 1e-15);
    }

    #[test]
    fn full_circle_returns_to_start() {
        let start = Pose::new(3.0, -4.0, 0.4);
        let w = 0.2;
        let p = integrate(start, 0.5, w, 2.0 * PI / w);
        assert!((p.x - start.x).abs() < 1e-12 && (p.y - start.y).abs() < 1e-12);
        // Half circle: diameter 2 v / w, to the left of travel.
        let h = integrate(Pose::new(0.0, 0.0, 0.0), 0.5, w, PI / w);
        assert!((h.x + 5.0).abs() < 1e-12 && h.y.abs() < 1e-12);
    }

    #[test]
    fn tiny_turn_rate_matches_series_limit() {
        for w in [1e-12, 1e-9, 1e-6, 3.3e-4, 3.4e-4] {
            let a = integrate(Pose::new(0.1, 0.2, 1.0), 0.4, w, 0.3);
            let b = rk4(Pose::new(0.1, 0.2, 1.0), 0.4, w, 0.3, 50);
            assert!(
                (a.x - b.x).abs() < 1e-14 && (a.y - b.y).abs() < 1e-14,
                "w = {w}"
            );
        }
    }

    proptest! {
        #[test]
        fn matches_fine_rk4(x in -10.0..10.0f64, y in -10.0..10.0f64, phi in -3.0..3.0f64,
                            v in -1.0..1.0f64, w in -1.0..1.0f64, dt in 0.01..2.0f64) {
            let p0 = Pose::new(x, y, phi);
            let a = integrate(p0, v, w, dt);
            let b = rk4(p0, v, w, dt, 400);
            prop_assert!((a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9);
            prop_assert!((a.phi - b.phi).abs() < 1e-12);
        }

        #[test]
        fn two_half_steps_equal_one_step(phi in -3.0..3.0f64, v in -1.0..1.0f64,
                                          w in -2.0..2.0f64, dt in 0.0..3.0f64) {
            let p0 = Pose::new(0.5, -1.5, phi);
            let a = integrate(p0, v, w, dt);
            let b = integrate(integrate(p0, v, w, dt / 2.0), v, w, dt / 2.0);
            prop_assert!((a.x - b.x).abs() < 1e-13 && (a.y - b.y).abs() < 1e-13);
            prop_assert!((a.phi - b.phi).abs() < 1e-13);
        }
    }
}
