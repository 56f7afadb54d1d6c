//! What may reach the robot: a velocity command finite and within the scenario's bounds.
//! [`CommandBounds::check`] is the one check, made twice: by the control stage before a command
//! leaves it (in process and in the control service, which both step a
//! [`ControlStage`](crate::control_stage::ControlStage)), and by the plant before it applies
//! one (in process and in the plant service, which both drive a [`Plant`](crate::plant::Plant)).
//! The controller clamps every command to its limits, but a clamp lets NaN through
//! (`NaN.clamp(a, b)` is NaN): an overflow in the law (a huge `virtual_target.tz_norm`) would
//! otherwise drive the robot, and its pose, to NaN in a run that reports no failure.

use trifocal_control::Limits;

use crate::frame::VelocityCommand;

/// The largest |v| and |w| any phase of a run commands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandBounds {
    /// m/s: the larger of `limits.v_max_mps` (the law and the approach, which is tighter) and
    /// `initial_move.speed_mps` (the open-loop move, which the limits do not clamp).
    pub v_max_mps: f64,
    /// rad/s: `limits.w_max_dps` (the initial move does not turn).
    pub w_max_radps: f64,
}

/// Why a command may not reach the robot.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum CommandFault {
    #[error("non-finite command (v = {v} m/s, w = {w} rad/s)")]
    NonFinite { v: f64, w: f64 },
    #[error(
        "command beyond the limits (v = {v} m/s, w = {w} rad/s; |v| <= {v_max} m/s, \
         |w| <= {w_max} rad/s)"
    )]
    OutOfLimits {
        v: f64,
        w: f64,
        v_max: f64,
        w_max: f64,
    },
}

impl CommandFault {
    /// The failure that ends the run when `stage` stops this command of frame `frame_seq`.
    pub fn into_failure(self, stage: &str, frame_seq: u64) -> crate::runner::Failure {
        use crate::runner::Failure;
        let stage = stage.to_owned();
        match self {
            CommandFault::NonFinite { v, w } => Failure::NonFinite {
                stage,
                frame_seq,
                what: format!("command (v = {v} m/s, w = {w} rad/s)"),
            },
            CommandFault::OutOfLimits { v, w, v_max, w_max } => Failure::OutOfLimits {
                stage,
                frame_seq,
                what: format!(
                    "v = {v} m/s, w = {w} rad/s; |v| <= {v_max} m/s, |w| <= {w_max} rad/s"
                ),
            },
        }
    }
}

impl CommandBounds {
    /// The bounds of a run with these (radian) `limits` and initial move speed.
    pub fn new(limits: &Limits, move_speed_mps: f64) -> Self {
        Self {
            v_max_mps: limits.v_max.max(move_speed_mps),
            w_max_radps: limits.w_max,
        }
    }

    /// The bounds of a scenario's run.
    pub fn for_scenario(scenario: &crate::scenario::Scenario) -> Self {
        Self::new(
            &scenario.controller_config().limits,
            scenario.initial_move.speed_mps,
        )
    }

    /// `Ok` when `command` may drive the robot: finite, and within the bounds (exactly: the
    /// controller clamps to the same numbers).
    pub fn check(&self, command: &VelocityCommand) -> Result<(), CommandFault> {
        let (v, w) = (command.v, command.w);
        if !(v.is_finite() && w.is_finite()) {
            return Err(CommandFault::NonFinite { v, w });
        }
        if v.abs() > self.v_max_mps || w.abs() > self.w_max_radps {
            return Err(CommandFault::OutOfLimits {
                v,
                w,
                v_max: self.v_max_mps,
                w_max: self.w_max_radps,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(v: f64, w: f64) -> VelocityCommand {
        VelocityCommand { frame_seq: 7, v, w }
    }

    #[test]
    fn a_command_must_be_finite_and_within_the_larger_of_the_limits_and_the_move_speed() {
        let limits = Limits::default(); // 0.5 m/s, 30 deg/s
        let bounds = CommandBounds::new(&limits, 0.8);
        assert_eq!(bounds.v_max_mps, 0.8);
        assert!(bounds.check(&command(0.8, limits.w_max)).is_ok());
        assert!(bounds.check(&command(-0.8, -limits.w_max)).is_ok());
        assert!(bounds.check(&command(0.0, 0.0)).is_ok());
        for (v, w) in [
            (f64::NAN, 0.0),
            (0.0, f64::NAN),
            (f64::INFINITY, 0.0),
            (0.0, f64::NEG_INFINITY),
        ] {
            let e = bounds.check(&command(v, w)).unwrap_err();
            assert!(matches!(e, CommandFault::NonFinite { .. }), "{e}");
            assert!(e.to_string().starts_with("non-finite command"), "{e}");
        }
        for (v, w) in [(0.81, 0.0), (0.0, limits.w_max * 1.0001), (-1e300, 0.0)] {
            let e = bounds.check(&command(v, w)).unwrap_err();
            assert!(matches!(e, CommandFault::OutOfLimits { .. }), "{e}");
        }
        // A slow initial move: the limits are the bound.
        assert_eq!(CommandBounds::new(&limits, 0.1).v_max_mps, 0.5);
    }
}
