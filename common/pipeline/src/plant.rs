//! The simulated robot: a unicycle that applies each command for one period, integrated
//! exactly, and its wheel odometry (the distance driven, signed). In a replay of a recording
//! with ground truth (`images.replay`) it follows the recorded poses instead: the run is open
//! loop, the commands are computed and reported but drive nothing.

pub use trifocal_control::integrate;
use trifocal_control::wrap;
use trifocal_geometry::tensor::PlanarPose;

use crate::frame::VelocityCommand;
use crate::recording::{Recording, RecordingError};
use crate::scenario::Scenario;

#[derive(Clone, Debug, PartialEq)]
pub struct Plant {
    pose: PlanarPose,
    odometry_m: f64,
    replay: Option<Replay>,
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
            odometry_m: 0.0,
            replay: None,
        }
    }

    /// The scenario's robot: at its start, or following the ground truth of the recording it
    /// replays (a recording without poses: the commands move a simulated robot from `start`).
    pub fn for_scenario(scenario: &Scenario) -> Result<Self, RecordingError> {
        let Some(dir) = &scenario.images.replay else {
            return Ok(Self::new(scenario.start_pose()));
        };
        Ok(match Recording::open(dir)?.poses() {
            Some(poses) => Self::replaying(poses, scenario.timing.period_s),
            None => Self::new(scenario.start_pose()),
        })
    }

    /// A robot at `poses[0]` that moves to `poses[k]` after `k` periods of `period_s`.
    pub fn replaying(poses: Vec<PlanarPose>, period_s: f64) -> Self {
        Self {
            pose: poses[0],
            odometry_m: 0.0,
            replay: Some(Replay {
                poses,
                period_s,
                elapsed_s: 0.0,
                frame: 0,
            }),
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

    /// Distance driven along the heading since the placement, m (forward positive).
    pub fn odometry_m(&self) -> f64 {
        self.odometry_m
    }

    /// Applies `command` for `dt` seconds. The heading is kept in [-180, 180) deg (the
    /// approach may turn the robot all the way round). A replaying plant moves to the
    /// recorded pose of the frame `dt` later instead (the last one after the recording), and
    /// its odometry counts the recorded motion along the heading.
    pub fn step(&mut self, command: &VelocityCommand, dt: f64) {
        let Some(r) = &mut self.replay else {
            self.pose = integrate(self.pose, command.v, command.w, dt);
            self.pose.phi = wrap(self.pose.phi);
            self.odometry_m += command.v * dt;
            return;
        };
        r.elapsed_s += dt;
        let frame = ((r.elapsed_s / r.period_s).round() as usize).min(r.poses.len() - 1);
        for k in r.frame..frame {
            let (from, to) = (r.poses[k], r.poses[k + 1]);
            // Along the mean heading of the step (an arc's chord), as wheel odometry counts it.
            let mid = PlanarPose::new(from.x, from.y, from.phi + 0.5 * wrap(to.phi - from.phi));
            let (mx, my) = mid.heading();
            self.odometry_m += (to.x - from.x) * mx + (to.y - from.y) * my;
        }
        r.frame = r.frame.max(frame);
        self.pose = r.poses[r.frame];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        p.step(&stop, 0.3);
        assert_eq!(p.pose(), poses[1]);
        // Two periods at once (realtime: a late command): both steps are counted.
        p.step(&stop, 0.6);
        assert_eq!(p.pose(), poses[3]);
        assert!((p.odometry_m() - 0.2).abs() < 1e-12, "{}", p.odometry_m());
        // Past the end: the last pose.
        p.step(&stop, 0.3);
        assert_eq!(p.pose(), poses[3]);

        // Facing -x (phi = 90 deg): forward is -x, backward +x.
        let half_pi = std::f64::consts::FRAC_PI_2;
        let poses = vec![
            PlanarPose::new(2.0, 1.0, half_pi),
            PlanarPose::new(1.7, 1.0, half_pi),
            PlanarPose::new(1.8, 1.0, half_pi),
        ];
        let mut p = Plant::replaying(poses, 0.1);
        p.step(&stop, 0.1);
        assert!((p.odometry_m() - 0.3).abs() < 1e-12, "{}", p.odometry_m());
        p.step(&stop, 0.1);
        assert!((p.odometry_m() - 0.2).abs() < 1e-12, "{}", p.odometry_m());
        assert!(p.is_replaying() && !Plant::new(PlanarPose::default()).is_replaying());
    }
}
