//! Control's [`ControlCheckpoint`]: its whole state after a step, so that a control process
//! restarted during a run (`[services.control] restart = "on-failure"`) goes on with the
//! commands the dead one would have sent.

use crate::{Header, IdBearing, MAX_FEATURES};
use crate::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};

/// Values of [`ControlCheckpoint::stage`].
pub mod checkpoint_stage {
    /// The initial odometric move (no reference views yet).
    pub const INITIAL_MOVE: u32 = 0;
    /// The real reference views are out; T(0) is awaited.
    pub const AWAIT_T0: u32 = 1;
    /// The law runs (t >= 0).
    pub const TRACKING: u32 = 2;
}

/// Capacity of [`ControlCheckpoint::controller`], words.
pub const CONTROLLER_WORDS: usize = 64;

/// Control's state after the step of frame `header.seq`. Topic
/// [`crate::topic::CONTROL_CHECKPOINT`]. Published by control in each step after its reference
/// views and before its command and telemetry; read back only by a restarted control (the launcher keeps the latest and hands it
/// to the new process), recorded like every other topic.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/ControlCheckpoint/v2")]
pub struct ControlCheckpoint {
    /// `seq`, `capture_ns` = those of the frame of the last step taken.
    pub header: Header,
    /// Steps taken (commands sent) so far.
    pub steps: u64,
    /// `refs_seq` of the reference views the next step's estimate must come from (0 during
    /// the initial move).
    pub refs_seq: u64,
    /// `refs_seq` the next set of reference views will carry.
    pub next_refs_seq: u64,
    /// [`checkpoint_stage`].
    pub stage: u32,
    /// Words of `controller` in use: 0 before t = 0 (no controller yet).
    pub controller_len: u32,
    /// TRACKING: the frame time of t = 0, s.
    pub t0_s: f64,
    /// The command of this step (the last one sent, held over a skipped frame), m/s and
    /// rad/s.
    pub last_v_mps: f64,
    pub last_w_radps: f64,
    /// The telemetry of this step (`Telemetry`'s fields): a restarted control sends this
    /// step's command and telemetry again, in case the dead one could not.
    pub t_s: f64,
    pub xi1: f64,
    pub xi2: f64,
    pub xi1d: f64,
    pub xi2d: f64,
    pub psi_rad: f64,
    pub features_used: u32,
    pub phase: u32,
    /// The control law's state (`trifocal_control::Controller::save`: its integrators, psi
    /// filter, plan, approach, previous command...), `[..controller_len]`; opaque to other
    /// processes.
    pub controller: [f64; CONTROLLER_WORDS],
    /// Entries of `initial` in use: 0 before frame 0 and once the law runs (no longer needed).
    pub initial_len: u32,
    pub _pad: u32,
    /// p, the view at the placement (frame 0), `[..initial_len]`.
    pub initial: [IdBearing; MAX_FEATURES],
}

impl ControlCheckpoint {
    pub fn controller(&self) -> &[f64] {
        &self.controller[..(self.controller_len as usize).min(CONTROLLER_WORDS)]
    }

    pub fn initial(&self) -> &[IdBearing] {
        &self.initial[..(self.initial_len as usize).min(MAX_FEATURES)]
    }
}
