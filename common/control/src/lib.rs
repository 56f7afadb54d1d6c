//! Control law of trifocal visual servoing (no IPC).
//!
//! The law reads a handful of normalised elements of the virtual tensor `Tbar(t)` (see
//! `docs/METHOD.md`, sections 3.7-3.11), gathered in a [`Measurement`] (built from the geometry
//! crate's tensor by [`Measurement::from_tensor`]); it works on those numbers alone, so it can be
//! tested against an analytic, noise-free measurement model.
//!
//! - [`unicycle`]: the robot's kinematics and their exact discretisation (the simulated plant).
//! - [`super_twisting`]: the auxiliary control of each output channel.
//! - [`trajectory`]: desired output trajectories, the initial-motion plan and the psi filter.
//! - [`approach`]: the approach phase that brings starts beside the target into the law's
//!   domain.
//! - [`law`]: the input-output linearising law with the sign fix, saturation, and the
//!   [`law::Controller`] that ties everything together.

pub mod approach;
pub mod law;
pub mod super_twisting;
pub mod trajectory;
pub mod unicycle;

pub use approach::{Approach, ApproachMode, ApproachParams, PoseEstimate};
pub use law::{Command, ControlError, Controller, ControllerConfig, Limits, Measurement, Phase};
pub use super_twisting::{SuperTwisting, SuperTwistingGains};
pub use trajectory::{Plan, PlanParams, PsiFilter};
pub use unicycle::{Pose, integrate};
