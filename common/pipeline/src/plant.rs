//! The simulated robot: a unicycle that applies each command for one period, integrated
//! exactly, and its wheel odometry (the distance driven, signed).

pub use trifocal_control::integrate;
use trifocal_control::wrap;
use trifocal_geometry::tensor::PlanarPose;

use crate::frame::VelocityCommand;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plant {
    pose: PlanarPose,
    odometry_m: f64,
}

impl Plant {
    /// The robot placed at `start` (C1).
    pub fn new(start: PlanarPose) -> Self {
        Self {
            pose: start,
            odometry_m: 0.0,
        }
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
    /// approach may turn the robot all the way round).
    pub fn step(&mut self, command: &VelocityCommand, dt: f64) {
        self.pose = integrate(self.pose, command.v, command.w, dt);
        self.pose.phi = wrap(self.pose.phi);
        self.odometry_m += command.v * dt;
    }
}
