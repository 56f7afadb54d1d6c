//! Control's per-frame record ([`Telemetry`], the source of `steps.csv`) and its phase codes.

use crate::Header;
use crate::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};

/// Values of [`Telemetry::phase`] (`steps.csv`'s `phase` column).
pub mod phase {
    pub const INITIAL_MOVE: u32 = 0;
    pub const VIRTUAL_TARGET: u32 = 1;
    pub const ROTATE: u32 = 2;
    pub const TRACK: u32 = 3;
    pub const HOLD: u32 = 4;
    /// The frame was invalid (NaN, empty): skipped, the previous command is held.
    pub const SKIPPED: u32 = 5;
    /// Approach for a start beside the target: driving to the waypoint.
    pub const APPROACH_GO: u32 = 6;
    /// Approach: turning in place to the law's heading.
    pub const APPROACH_TURN: u32 = 7;
    /// Standing still at C1 while the view at the placement is averaged.
    pub const STILL: u32 = 8;

    /// The `steps.csv` label of a phase code.
    pub const fn label(code: u32) -> Option<&'static str> {
        match code {
            INITIAL_MOVE => Some("initial-move"),
            VIRTUAL_TARGET => Some("virtual-target"),
            ROTATE => Some("rotate"),
            TRACK => Some("track"),
            HOLD => Some("hold"),
            SKIPPED => Some("skipped"),
            APPROACH_GO => Some("approach-go"),
            APPROACH_TURN => Some("approach-turn"),
            STILL => Some("still"),
            _ => None,
        }
    }
}

/// Control's per-frame record. Topic [`crate::topic::TELEMETRY`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/Telemetry/v2")]
pub struct Telemetry {
    /// `seq` and `capture_ns` = those of the frame.
    pub header: Header,
    /// Controller time since t = 0, s; NaN before (initial move).
    pub t_s: f64,
    /// Outputs xi1 = Tbar_332, xi2 = Tbar_132 / Tbar_131 (NaN before t = 0).
    pub xi1: f64,
    pub xi2: f64,
    /// Their desired values.
    pub xi1d: f64,
    pub xi2d: f64,
    /// Measured (unfiltered) psi, rad.
    pub psi_rad: f64,
    /// Triplets the tensor estimate used.
    pub features_used: u32,
    /// [`phase`].
    pub phase: u32,
}
