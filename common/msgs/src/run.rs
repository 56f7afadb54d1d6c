//! The run itself: the launcher's [`RunControl`] orders and the [`RunFailure`] a stage ends the
//! run with.

use crate::Header;
use crate::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};

/// Values of [`RunControl::command`].
pub mod run_command {
    /// Every participant is connected: the plant publishes the state of frame 0.
    pub const START: u32 = 1;
    /// After a stage was restarted: the plant publishes its current state once more
    /// (`header.seq` = the number of this resume, from 1). Lockstep: the state of the frame
    /// whose command it awaits, so the frame that was in flight when the stage died is exposed
    /// again; realtime: a reading for a restarted control (odometry has no history).
    pub const RESUME: u32 = 2;
}

/// The launcher's orders to the plant. Topic [`crate::topic::RUN_CONTROL`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/RunControl/v2")]
pub struct RunControl {
    pub header: Header,
    /// [`run_command`].
    pub command: u32,
    pub _pad: u32,
}

/// Values of [`RunFailure::kind`].
pub mod failure_kind {
    /// The frame had fewer usable triplets than the estimate needs (`got`, `need`).
    pub const FEATURES_LOST: u32 = 1;
    /// |phi| reached 90 deg, the singularity of the outputs (`value` = phi, deg).
    pub const HEADING_LIMIT: u32 = 2;
    /// Another estimation failure (`text`).
    pub const ESTIMATION: u32 = 3;
    /// A control failure (`text`).
    pub const CONTROL: u32 = 4;
    /// Too few scene points seen both in the target view and from the start (`got`, `need`):
    /// the scenario is impossible.
    pub const TOO_FEW_VISIBLE: u32 = 5;
    /// No command reached the plant in time (lockstep watchdog, `value` = the timeout, s).
    pub const STALLED: u32 = 6;
    /// The camera could not render or track a frame (`text`).
    pub const CAMERA: u32 = 7;
    /// The tracker cannot start (`text`): the teach image is too poor, or frame 0 shares too
    /// few features with it. The run cannot start.
    pub const CAMERA_START: u32 = 8;
    /// A value that must not go on was not finite (`text` names it with its values, e.g.
    /// `command (v = NaN m/s, w = NaN rad/s)`; `header.source` is the stage that stopped it:
    /// control before sending a command, the plant before applying one).
    pub const NON_FINITE: u32 = 9;
    /// A command beyond the run's limits (`text`: its values and the bounds), stopped by the
    /// stage in `header.source`.
    pub const OUT_OF_LIMITS: u32 = 10;
}

/// Capacity of [`RunFailure::text`], bytes of UTF-8.
pub const FAILURE_TEXT_CAPACITY: usize = 256;

/// A stage ends the run: why, at which frame. Topic [`crate::topic::RUN_FAILURE`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/RunFailure/v2")]
pub struct RunFailure {
    /// `seq` = the frame at which the run ended; `source` = the stage that ended it.
    pub header: Header,
    /// [`failure_kind`].
    pub kind: u32,
    pub got: u32,
    pub need: u32,
    /// Bytes of `text` in use.
    pub text_len: u32,
    pub value: f64,
    /// The failure as a sentence (UTF-8, `[..text_len]`).
    pub text: [u8; FAILURE_TEXT_CAPACITY],
}

impl RunFailure {
    /// `text`, cut at a character boundary to the capacity.
    pub fn set_text(&mut self, text: &str) {
        let mut n = text.len().min(FAILURE_TEXT_CAPACITY);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        self.text = [0; FAILURE_TEXT_CAPACITY];
        self.text[..n].copy_from_slice(&text.as_bytes()[..n]);
        self.text_len = n as u32;
    }

    /// The text (invalid UTF-8 from a foreign publisher is replaced, not trusted).
    pub fn text(&self) -> String {
        let n = (self.text_len as usize).min(FAILURE_TEXT_CAPACITY);
        String::from_utf8_lossy(&self.text[..n]).into_owned()
    }
}
