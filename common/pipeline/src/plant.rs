//! The simulated robot: a unicycle that applies each command for one period, integrated
//! exactly, and its wheel odometry (the distance driven, signed, the turn, and the rates of
//! the last step) with a differential drive's errors (`[odometry]`: scale, wheelbase, drift, noise;
//! seeded, so both runners read the same). In a replay of a recording
//! with ground truth (`images.replay`) it follows the recorded poses instead: the run is open
//! loop, the commands are computed and reported but drive nothing.

pub use trifocal_control::integrate;
use trifocal_control::wrap;
use trifocal_geometry::tensor::PlanarPose;

use crate::frame::{OdometryReading, VelocityCommand};
use crate::guard::{CommandBounds, CommandFault};
use crate::recording::{Recording, RecordingError};
use crate::scenario::{OdometryErrors, Scenario};
use trifocal_geometry::synthetic::SeededRng;

#[derive(Clone, Debug)]
pub struct Plant {
    pose: PlanarPose,
    /// What odometry reads: since the placement, and over the last step.
    odometry: OdometryReading,
    /// The odometry's errors and their noise draws (`None`: it reads the true motion).
    errors: Option<(OdometryErrors, SeededRng)>,
    replay: Option<Replay>,
    /// What a command may be ([`Plant::for_scenario`]'s); without, only finite is checked.
    bounds: Option<CommandBounds>,
}

/// Why the plant refused to move: the last check before the wheels.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PlantFault {
    #[error(transparent)]
    Command(#[from] CommandFault),
    /// Integrating a valid command gave a non-finite pose (the pose is left as it was).
    #[error("non-finite pose (x = {x} m, y = {y} m, phi = {phi} rad)")]
    NonFinitePose { x: f64, y: f64, phi: f64 },
}

impl PlantFault {
    /// The failure that ends the run, at the frame whose command the plant was applying.
    pub fn into_failure(self, frame_seq: u64) -> crate::runner::Failure {
        match self {
            PlantFault::Command(fault) => fault.into_failure("plant", frame_seq),
            PlantFault::NonFinitePose { x, y, phi } => crate::runner::Failure::NonFinite {
                stage: "plant".to_owned(),
                frame_seq,
                what: format!("pose (x = {x} m, y = {y} m, phi = {phi} rad)"),
            },
        }
    }
}

/// The recorded poses a replaying plant follows, frame by frame.
#[derive(Clone, Debug, PartialEq)]
struct Replay {
    poses: Vec<PlanarPose>,
    period_s: f64,
    /// Time since frame 0, s (the plant's steps).
    elapsed_s: f64,
    frame: usize,
}

impl Plant {
    /// The robot placed at `start` (C1).
    pub fn new(start: PlanarPose) -> Self {
        Self {
            pose: start,
            odometry: OdometryReading::default(),
            errors: None,
            replay: None,
            bounds: None,
        }
    }

    /// The same robot whose odometry has `errors`, its noise drawn from `seed`.
    pub fn with_odometry_errors(self, errors: &OdometryErrors, seed: u64) -> Self {
        Self {
            errors: (!errors.is_exact()).then(|| (errors.clone(), SeededRng::new(seed))),
            ..self
        }
    }

    /// The scenario's robot: at its start, or following the ground truth of the recording it
    /// replays (a recording without poses: the commands move a simulated robot from `start`).
    pub fn for_scenario(scenario: &Scenario) -> Result<Self, RecordingError> {
        let plant = match &scenario.images.replay {
            None => Self::new(scenario.start_pose()),
            Some(dir) => match Recording::open(dir)?.poses() {
                Some(poses) => Self::replaying(poses, scenario.timing.period_s),
                None => Self::new(scenario.start_pose()),
            },
        };
        // A replay's wheels read the recorded motion with the same errors, drawn from the same
        // seed: the recorded run's initial move ended where its odometry read d0, and so does
        // the replay's.
        let plant = plant.with_odometry_errors(&scenario.odometry, scenario.seed ^ 0x0d0_e7e2_5eed);
        Ok(Self {
            bounds: Some(CommandBounds::for_scenario(scenario)),
            ..plant
        })
    }

    /// A robot at `poses[0]` that moves to `poses[k]` after `k` periods of `period_s`.
    pub fn replaying(poses: Vec<PlanarPose>, period_s: f64) -> Self {
        Self {
            pose: poses[0],
            odometry: OdometryReading::default(),
            errors: None,
            replay: Some(Replay {
                poses,
                period_s,
                elapsed_s: 0.0,
                frame: 0,
            }),
            bounds: None,
        }
    }

    /// Whether it follows a recording (the commands move nothing).
    pub fn is_replaying(&self) -> bool {
        self.replay.is_some()
    }

    /// Ground truth (simulation only).
    pub fn pose(&self) -> PlanarPose {
        self.pose
    }

    /// Everything odometry reads (the `Odometry` message): distance and turn since the
    /// placement, and the rates of the last step.
    pub fn odometry(&self) -> OdometryReading {
        self.odometry
    }

    /// Whether `command` may drive the robot: finite, and within the scenario's bounds
    /// ([`CommandBounds::check`], the check control made before sending it).
    pub fn check(&self, command: &VelocityCommand) -> Result<(), CommandFault> {
        match &self.bounds {
            Some(bounds) => bounds.check(command),
            None if command.v.is_finite() && command.w.is_finite() => Ok(()),
            None => Err(CommandFault::NonFinite {
                v: command.v,
                w: command.w,
            }),
        }
    }

    /// Applies `command` for `dt` seconds, once [`Plant::check`] accepts it (else nothing
    /// moves). The heading is kept in [-180, 180) deg (the approach may turn the robot all the
    /// way round). A replaying plant moves to the recorded pose of the frame `dt` later instead
    /// (the last one after the recording), and its odometry counts the recorded motion along
    /// the heading. A pose that would not be finite is refused too (the robot stays).
    pub fn step(&mut self, command: &VelocityCommand, dt: f64) -> Result<(), PlantFault> {
        self.check(command)?;
        let Some(r) = &mut self.replay else {
            let mut pose = integrate(self.pose, command.v, command.w, dt);
            pose.phi = wrap(pose.phi);
            let (ds, dphi) = match &mut self.errors {
                None => (command.v * dt, command.w * dt),
                Some((e, rng)) => odometry_read(e, rng, command.v * dt, command.w * dt),
            };
            let odometry_m = self.odometry.distance_m + ds;
            let finite = [pose.x, pose.y, pose.phi, odometry_m];
            if !finite.iter().all(|v| v.is_finite()) {
                return Err(PlantFault::NonFinitePose {
                    x: pose.x,
                    y: pose.y,
                    phi: pose.phi,
                });
            }
            self.pose = pose;
            self.read(ds, dphi, dt);
            return Ok(());
        };
        r.elapsed_s += dt;
        let frame = ((r.elapsed_s / r.period_s).round() as usize).min(r.poses.len() - 1);
        let (mut ds_sum, mut dphi_sum) = (0.0, 0.0);
        for k in r.frame..frame {
            let (from, to) = (r.poses[k], r.poses[k + 1]);
            // Along the mean heading of the step (an arc's chord), as wheel odometry counts it.
            let dphi = wrap(to.phi - from.phi);
            let mid = PlanarPose::new(from.x, from.y, from.phi + 0.5 * dphi);
            let (mx, my) = mid.heading();
            let ds = (to.x - from.x) * mx + (to.y - from.y) * my;
            let (ds, dphi) = match &mut self.errors {
                None => (ds, dphi),
                Some((e, rng)) => odometry_read(e, rng, ds, dphi),
            };
            (ds_sum, dphi_sum) = (ds_sum + ds, dphi_sum + dphi);
        }
        r.frame = r.frame.max(frame);
        self.pose = r.poses[r.frame];
        self.read(ds_sum, dphi_sum, dt);
        Ok(())
    }

    /// Odometry reads a step of `ds` m and `dphi` rad that took `dt` s.
    fn read(&mut self, ds: f64, dphi: f64, dt: f64) {
        let o = &mut self.odometry;
        o.distance_m += ds;
        o.heading_rad += dphi;
        (o.v_mps, o.w_radps) = if dt > 0.0 {
            (ds / dt, dphi / dt)
        } else {
            (0.0, 0.0)
        };
    }
}

/// What odometry reads of a step that drove `ds` m and turned `dphi` rad: the distance scaled
/// by `1 + scale_error` with noise of `distance_noise_m sqrt|ds|`, the turn scaled by
/// `1 + turn_scale_error` with `drift_deg_per_m |ds|` and noise of `heading_noise_deg sqrt|ds|`.
fn odometry_read(e: &OdometryErrors, rng: &mut SeededRng, ds: f64, dphi: f64) -> (f64, f64) {
    let root = ds.abs().sqrt();
    let (n_s, n_phi) = (rng.normal(), rng.normal());
    let read_ds = (1.0 + e.scale_error) * ds + e.distance_noise_m * root * n_s;
    let read_dphi = (1.0 + e.turn_scale_error) * dphi
        + (e.drift_deg_per_m * ds.abs() + e.heading_noise_deg * root * n_phi).to_radians();
    (read_ds, read_dphi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Odometry reads the motion with the model's scale, drift and noise: 10 m straight at a
    /// 1% scale error read 10.1 m give or take the noise, the heading drifts 0.2 deg/m, the
    /// same seed reads the same, and exact odometry reads the truth.
    #[test]
    fn odometry_reads_the_motion_with_its_errors() {
        let errors = OdometryErrors {
            scale_error: 0.01,
            turn_scale_error: 0.05,
            drift_deg_per_m: 0.2,
            distance_noise_m: 0.002,
            heading_noise_deg: 0.1,
        };
        // The turn odometry read over the drive, and its rate agrees with it step by step.
        let drive = |plant: &mut Plant, v: f64, w: f64, n: usize| {
            let before = plant.odometry().heading_rad;
            for _ in 0..n {
                let heading = plant.odometry().heading_rad;
                plant
                    .step(&VelocityCommand { frame_seq: 0, v, w }, 0.1)
                    .unwrap();
                let o = plant.odometry();
                assert!((o.w_radps * 0.1 - (o.heading_rad - heading)).abs() < 1e-12);
            }
            plant.odometry().heading_rad - before
        };
        let start = PlanarPose::new(0.0, 0.0, 0.0);
        let mut p = Plant::new(start).with_odometry_errors(&errors, 9);
        let turned = drive(&mut p, 0.5, 0.0, 200);
        assert!((p.pose().y - 10.0).abs() < 1e-9, "the robot drives true");
        assert!((p.odometry().distance_m - 10.1).abs() < 5.0 * 0.002 * 10f64.sqrt());
        assert!((turned.to_degrees() - 2.0).abs() < 5.0 * 0.1 * 10f64.sqrt());
        let mut q = Plant::new(start).with_odometry_errors(&errors, 9);
        drive(&mut q, 0.5, 0.0, 200);
        assert_eq!(q.odometry().distance_m, p.odometry().distance_m, "seeded");
        // In place: the turn is read 5% long, with no path to drift or be noisy over.
        let mut r = Plant::new(start).with_odometry_errors(&errors, 9);
        let turned = drive(&mut r, 0.0, 0.5, 20);
        assert!((turned - 1.05).abs() < 1e-12, "{turned}");
        let mut exact = Plant::new(start).with_odometry_errors(&OdometryErrors::NONE, 9);
        drive(&mut exact, 0.5, 0.1, 50);
        let truth = Plant::new(start);
        assert!(exact.errors.is_none() && truth.errors.is_none());
        assert!((exact.odometry().distance_m - 2.5).abs() < 1e-12);
    }

    #[test]
    fn the_plant_refuses_a_non_finite_or_excessive_command_and_a_non_finite_pose() {
        let scenario = Scenario::from_toml_str(
            "start = [4, -9, 40]\n[camera]\nmodel = \"unified\"\nzeta = 0.9\nf_px = 178\n\
             cx = 400\ncy = 300\nwidth = 800\nheight = 600\n",
            "l2.toml",
        )
        .unwrap();
        let mut p = Plant::for_scenario(&scenario).unwrap();
        let start = p.pose();
        let cmd = |v: f64, w: f64| VelocityCommand { frame_seq: 3, v, w };
        let w_max = 30f64.to_radians();
        for bad in [cmd(f64::NAN, 0.0), cmd(0.1, f64::INFINITY)] {
            let e = p.step(&bad, 0.3).unwrap_err();
            assert!(
                matches!(e, PlantFault::Command(CommandFault::NonFinite { .. })),
                "{e}"
            );
        }
        for bad in [cmd(0.51, 0.0), cmd(0.0, -w_max * 1.001)] {
            let e = p.step(&bad, 0.3).unwrap_err();
            assert!(
                matches!(e, PlantFault::Command(CommandFault::OutOfLimits { .. })),
                "{e}"
            );
        }
        assert_eq!(
            (p.pose(), p.odometry().distance_m),
            (start, 0.0),
            "a refused command moves nothing"
        );
        p.step(&cmd(0.5, w_max), 0.3).unwrap();
        assert_ne!(p.pose(), start);
        // A valid command over an absurd time: the pose would not be finite.
        let before = p.pose();
        let e = p.step(&cmd(0.5, 0.0), f64::INFINITY).unwrap_err();
        assert!(matches!(e, PlantFault::NonFinitePose { .. }), "{e}");
        assert_eq!(p.pose(), before);
        let failure = e.into_failure(3).to_string();
        assert!(
            failure.starts_with("the plant stage stopped the run at frame 3: non-finite pose"),
            "{failure}"
        );
        // Without a scenario (no bounds), only finiteness.
        let mut free = Plant::new(start);
        free.step(&cmd(5.0, 0.0), 0.1).unwrap();
        assert!(free.step(&cmd(f64::NAN, 0.0), 0.1).is_err());
    }

    #[test]
    fn a_replaying_plant_follows_the_recorded_poses_and_counts_their_distance() {
        // Straight ahead along +y at phi = 0, then a turn on the spot.
        let poses = vec![
            PlanarPose::new(0.0, -5.0, 0.0),
            PlanarPose::new(0.0, -4.9, 0.0),
            PlanarPose::new(0.0, -4.8, 0.0),
            PlanarPose::new(0.0, -4.8, 0.3),
        ];
        let mut p = Plant::replaying(poses.clone(), 0.3);
        let stop = VelocityCommand {
            frame_seq: 0,
            v: 0.0,
            w: 0.0,
        };
        assert_eq!(p.pose(), poses[0]);
        p.step(&stop, 0.3).unwrap();
        assert_eq!(p.pose(), poses[1]);
        // Two periods at once (realtime: a late command): both steps are counted.
        p.step(&stop, 0.6).unwrap();
        assert_eq!(p.pose(), poses[3]);
        assert!(
            (p.odometry().distance_m - 0.2).abs() < 1e-12,
            "{}",
            p.odometry().distance_m
        );
        // Past the end: the last pose.
        p.step(&stop, 0.3).unwrap();
        assert_eq!(p.pose(), poses[3]);

        // Facing -x (phi = 90 deg): forward is -x, backward +x.
        let half_pi = std::f64::consts::FRAC_PI_2;
        let poses = vec![
            PlanarPose::new(2.0, 1.0, half_pi),
            PlanarPose::new(1.7, 1.0, half_pi),
            PlanarPose::new(1.8, 1.0, half_pi),
        ];
        let mut p = Plant::replaying(poses, 0.1);
        p.step(&stop, 0.1).unwrap();
        assert!(
            (p.odometry().distance_m - 0.3).abs() < 1e-12,
            "{}",
            p.odometry().distance_m
        );
        p.step(&stop, 0.1).unwrap();
        assert!(
            (p.odometry().distance_m - 0.2).abs() < 1e-12,
            "{}",
            p.odometry().distance_m
        );
        assert!(p.is_replaying() && !Plant::new(PlanarPose::default()).is_replaying());
    }
}
