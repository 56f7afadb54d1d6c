//! The header every message starts with, its clock and its `source` codes.

use crate::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};

/// Nanoseconds of `CLOCK_MONOTONIC` (the clock of every `*_ns` stamp). The same clock across all
/// processes of one machine; its epoch is unspecified (typically boot).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// Values of [`Header::source`]: which process published a sample.
pub mod source {
    pub const UNKNOWN: u32 = 0;
    /// The synthetic camera (simulated scene + tracking).
    pub const SYNTHETIC_CAMERA: u32 = 1;
    pub const TENSOR: u32 = 2;
    pub const CONTROL: u32 = 3;
    pub const PLANT: u32 = 4;
    pub const LAUNCHER: u32 = 5;
    /// The tracker (images in, features out).
    pub const TRACKER: u32 = 6;
    /// First value for other cameras (real or third-party): `CAMERA_BASE + n`.
    pub const CAMERA_BASE: u32 = 100;
}

/// The header every message starts with (32 bytes).
#[repr(C)]
#[derive(
    Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding,
)]
#[type_name("trifocal_servo/Header/v2")]
pub struct Header {
    /// The frame sequence number this sample belongs to (see each message for its exact rule).
    pub seq: u64,
    /// CLOCK_MONOTONIC ns at which the camera exposed the frame `seq`; carried unchanged through
    /// tensor and control to the plant.
    pub capture_ns: u64,
    /// CLOCK_MONOTONIC ns at which this sample was published (set just before `send`).
    pub publish_ns: u64,
    /// Publisher, a [`source`] value.
    pub source: u32,
    /// Zero.
    pub _pad: u32,
}

impl Header {
    pub const fn new(seq: u64, capture_ns: u64, source: u32) -> Self {
        Self {
            seq,
            capture_ns,
            publish_ns: 0,
            source,
            _pad: 0,
        }
    }

    /// Sets `publish_ns` to now.
    pub fn stamp_publish(&mut self) {
        self.publish_ns = monotonic_ns();
    }
}

const _: () = assert!(size_of::<Header>() == 32 && align_of::<Header>() == 8);
