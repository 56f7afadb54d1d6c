//! Control law of trifocal visual servoing, on plain numbers (no IPC, no geometry dependency).
//!
//! The tensor service hands this crate a handful of normalised tensor elements of the virtual
//! tensor `Tbar(t)` (see `docs/METHOD.md`, sections 3.7-3.11); everything here works on those
//! numbers so that the law can be tested against an analytic, noise-free measurement model.
//!
//! - [`unicycle`]: the robot's kinematics and their exact discretisation (the simulated plant).
//! - [`super_twisting`]: the auxiliary control of each output channel.
//! - [`trajectory`]: desired output trajectories, the initial-motion plan and the psi filter.
//! - [`law`]: the input-output linearising law with the sign fix, saturation, and the
//!   [`law::Controller`] that ties everything together.

pub mod law;
pub mod super_twisting;
pub mod trajectory;
pub mod unicycle;

pub use law::{Command, ControlError, Controller, ControllerConfig, Limits, Measurement, Phase};
pub use super_twisting::{SuperTwisting, SuperTwistingGains};
pub use trajectory::{Plan, PlanParams, PsiFilter};
pub use unicycle::{Pose, integrate};
