//! The robot's motion: the [`VelocityCommand`] control sends, the plant's [`Odometry`] and the
//! simulation's [`GroundTruthPose`].

use crate::Header;
use crate::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};

/// A velocity command for the plant. Topic [`crate::topic::VELOCITY_COMMAND`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/VelocityCommand/v2")]
pub struct VelocityCommand {
    /// `seq` and `capture_ns` = those of the frame the command was computed from.
    pub header: Header,
    /// Forward speed along the robot's +y, m/s.
    pub v_mps: f64,
    /// Turn rate about +z (counter-clockwise seen from above), rad/s.
    pub w_radps: f64,
}

/// Wheel odometry of the plant. Topic [`crate::topic::ODOMETRY`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/Odometry/v2")]
pub struct Odometry {
    /// `seq` = the frame this reading is the state at (0 at the placement; after applying the
    /// command of frame n, n + 1); `capture_ns` = the command's (0 for seq 0).
    pub header: Header,
    /// Path length driven since the placement as the wheels read it (signed: reversing
    /// decreases it), m. Not the truth: the simulated plant adds the errors of `[odometry]`.
    pub distance_m: f64,
    /// Forward speed over the last step as the wheels read it, m/s.
    pub v_mps: f64,
    /// Turn rate over the last step as the wheels read it, rad/s.
    pub w_radps: f64,
    /// Turn since the placement as the wheels read it (counter-clockwise positive, not
    /// wrapped), rad: a filter predicts a step's turn from two readings, whatever time passed
    /// between them.
    pub heading_rad: f64,
}

/// The robot's true pose, simulation only. Topic [`crate::topic::GROUND_TRUTH_POSE`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/GroundTruthPose/v2")]
pub struct GroundTruthPose {
    /// `seq` as for [`Odometry`]: the frame to be rendered at this pose; `capture_ns` = the
    /// CLOCK_MONOTONIC instant at which the robot is at this pose.
    pub header: Header,
    /// Position in the world frame (= target pose C3), m.
    pub x_m: f64,
    pub y_m: f64,
    /// Heading: the robot's +y is world (-sin phi, cos phi), rad.
    pub phi_rad: f64,
    /// The command the plant applies from `header.capture_ns` on: with it a subscriber
    /// extrapolates the pose to a later instant (the realtime camera, to its exposure time).
    pub v_mps: f64,
    pub w_radps: f64,
}
