//! `VelocityCommand`, `Odometry` and `GroundTruthPose`: the robot's motion.

use trifocal_geometry::tensor::PlanarPose;
use trifocal_msgs::{self as msgs, Header};
use trifocal_pipeline::frame::VelocityCommand;

pub use trifocal_pipeline::frame::OdometryReading;

/// A command into a `VelocityCommand` (`header.seq` = `command.frame_seq`).
pub fn command_to_msg(command: &VelocityCommand, header: Header, out: &mut msgs::VelocityCommand) {
    out.header = Header {
        seq: command.frame_seq,
        ..header
    };
    out.v_mps = command.v;
    out.w_radps = command.w;
}

/// A `VelocityCommand` back into the plant's input (`frame_seq` = `header.seq`).
pub fn command_from_msg(msg: &msgs::VelocityCommand) -> VelocityCommand {
    VelocityCommand {
        frame_seq: msg.header.seq,
        v: msg.v_mps,
        w: msg.w_radps,
    }
}

/// An odometry reading into an `Odometry` message.
pub fn odometry_to_msg(reading: &OdometryReading, header: Header, out: &mut msgs::Odometry) {
    out.header = header;
    out.distance_m = reading.distance_m;
    out.v_mps = reading.v_mps;
    out.w_radps = reading.w_radps;
    out.heading_rad = reading.heading_rad;
}

/// An `Odometry` message back into a reading.
pub fn odometry_from_msg(msg: &msgs::Odometry) -> OdometryReading {
    OdometryReading {
        distance_m: msg.distance_m,
        v_mps: msg.v_mps,
        w_radps: msg.w_radps,
        heading_rad: msg.heading_rad,
    }
}

/// The plant's true pose, and the command it applies from then on, into a `GroundTruthPose`.
pub fn pose_to_msg(
    pose: &PlanarPose,
    applied: &VelocityCommand,
    header: Header,
    out: &mut msgs::GroundTruthPose,
) {
    out.header = header;
    out.x_m = pose.x;
    out.y_m = pose.y;
    out.phi_rad = pose.phi;
    out.v_mps = applied.v;
    out.w_radps = applied.w;
}

/// A `GroundTruthPose` back into a pose.
pub fn pose_from_msg(msg: &msgs::GroundTruthPose) -> PlanarPose {
    PlanarPose::new(msg.x_m, msg.y_m, msg.phi_rad)
}

/// Where a `GroundTruthPose` puts the robot at `at_ns` (CLOCK_MONOTONIC): its pose at
/// `header.capture_ns` moved on with the command it carries (exact for a unicycle whose
/// command stays constant in between). Earlier instants return the pose itself.
pub fn pose_at(msg: &msgs::GroundTruthPose, at_ns: u64) -> PlanarPose {
    let dt = at_ns.saturating_sub(msg.header.capture_ns) as f64 * 1e-9;
    trifocal_pipeline::plant::integrate(pose_from_msg(msg), msg.v_mps, msg.w_radps, dt)
}
