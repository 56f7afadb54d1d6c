//! Control law of trifocal visual servoing (no IPC).
//!
//! The law reads a handful of normalised elements of the virtual tensor `Tbar(t)` (see
//! `docs/METHOD.md`, sections 3.7-3.12), gathered in a [`Measurement`] (built from the geometry
//! crate's tensor by [`Measurement::from_tensor`]); it works on those numbers alone, so it can be
//! tested against an analytic, noise-free measurement model.
//!
//! The modules form a chain, each using only those above it:
//! - [`unicycle`]: the robot's kinematics and their exact discretisation (the simulated plant);
//! - [`measurement`]: what one tensor estimate gives the control, and the pose it implies;
//! - [`estimator`]: the pose filter that fuses the frames' poses with odometry;
//! - [`limits`]: the magnitude and rate bounds of every command;
//! - [`super_twisting`]: the auxiliary control of each output channel;
//! - [`trajectory`]: desired output trajectories, the initial-motion plan and the psi filter;
//! - [`law`]: the input-output linearising law with the sign fix, and the rates it feeds forward;
//! - [`approach`]: the approach phase that brings starts beside the target into the law's
//!   domain;
//! - [`controller`]: the [`Controller`] that runs a whole regulation with all of the above.

pub mod approach;
pub mod controller;
pub mod estimator;
pub mod law;
pub mod limits;
pub mod measurement;
pub mod super_twisting;
pub mod trajectory;
pub mod unicycle;

pub use approach::{Approach, ApproachMode, ApproachParams};
pub use controller::{Command, ControlError, Controller, ControllerConfig, Phase};
pub use estimator::{Correction, FilterParams, PoseFilter};
pub use limits::Limits;
pub use measurement::{Measurement, PoseEstimate};
pub use super_twisting::{SuperTwisting, SuperTwistingGains};
pub use trajectory::{Plan, PlanParams, PsiFilter};
pub use unicycle::{Pose, integrate, wrap};
