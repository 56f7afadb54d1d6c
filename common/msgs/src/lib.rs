//! The message contract of the multi-process pipeline: every sample exchanged between the
//! camera, tensor, control and plant processes, their iceoryx2 service names and settings, and
//! the contract version. `docs/CONTRACT.md` is the prose form of this file.
//!
//! Every message is a fixed-capacity `#[repr(C)]` struct of scalars and plain arrays with
//! explicit `_pad` fields: no implicit padding (checked at compile time by
//! [`PlainOldDataWithoutPadding`]), 8-byte alignment, and a size asserted below, so the same
//! layout can be declared in C or C++ and published by a process not written in Rust. All-zero
//! bytes are a valid value of every message ([`Zeroable`]), so a loaned sample can be zeroed in
//! place and then filled ([`Message::zero_in_place`]) without building 12-16 KiB on the stack.
//!
//! Dependencies: only iceoryx2's two small crates that define `ZeroCopySend` and its derive macro
//! (`iceoryx2-bb-elementary-traits`, `iceoryx2-bb-derive-macros`) and `libc` for the clock, so a
//! crate can use these types without linking iceoryx2. The traits are the very ones
//! `iceoryx2::prelude` re-exports (cargo unifies the 0.10.x versions), so these types are
//! accepted as iceoryx2 payloads as is.

use core::fmt::Debug;
use core::mem::{MaybeUninit, align_of, size_of};

pub use iceoryx2_bb_derive_macros::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};
pub use iceoryx2_bb_elementary_traits::plain_old_data_without_padding::PlainOldDataWithoutPadding;
pub use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
pub use iceoryx2_bb_elementary_traits::zeroable::Zeroable;

/// Version of this contract. Bumped (with every `type_name` suffix `/vN`) on any change of a
/// layout or of the meaning of a field.
pub const CONTRACT_VERSION: u32 = 1;

/// Most features a frame or a view carries.
pub const MAX_FEATURES: usize = 256;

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
    /// First value for other cameras (real or third-party): `CAMERA_BASE + n`.
    pub const CAMERA_BASE: u32 = 100;
}

/// The header every message starts with.
#[repr(C)]
#[derive(
    Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding,
)]
#[type_name("trifocal_servo/Header/v1")]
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

/// Values of [`Feature::flags`].
pub mod feature_flags {
    /// Bit 0: the feature is a valid measurement. Consumers skip features without it.
    pub const VALID: u32 = 1 << 0;
    /// Bits that have a meaning in this version; all others must be 0.
    pub const KNOWN: u32 = VALID;
}

/// One tracked image point.
#[repr(C)]
#[derive(
    Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding,
)]
#[type_name("trifocal_servo/Feature/v1")]
pub struct Feature {
    /// Identity of the physical point, stable across frames and equal to its id in the
    /// [`TargetView`].
    pub track_id: u32,
    /// [`feature_flags`].
    pub flags: u32,
    /// (u, v) in pixels, in the camera model's image coordinates (principal point (cx, cy);
    /// docs/METHOD.md "Camera models"). For information: consumers use `bearing`.
    pub pixel: [f64; 2],
    /// Unit bearing (x, y, z) in the robot frame (x lateral right, y forward, z up).
    pub bearing: [f64; 3],
}

impl Feature {
    pub const fn new(track_id: u32, pixel: [f64; 2], bearing: [f64; 3]) -> Self {
        Self {
            track_id,
            flags: feature_flags::VALID,
            pixel,
            bearing,
        }
    }

    pub const fn is_valid(&self) -> bool {
        self.flags & feature_flags::VALID != 0
    }

    /// Valid, finite pixel and bearing, and a bearing of non-zero length.
    pub fn is_usable(&self) -> bool {
        self.is_valid()
            && self.pixel.iter().all(|c| c.is_finite())
            && self.bearing.iter().all(|c| c.is_finite())
            && self.bearing.iter().any(|c| *c != 0.0)
    }
}

/// A bearing with its track id (reference views carry no pixels: virtual points may fall outside
/// any image).
#[repr(C)]
#[derive(
    Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding,
)]
#[type_name("trifocal_servo/IdBearing/v1")]
pub struct IdBearing {
    pub track_id: u32,
    /// Zero.
    pub _pad: u32,
    /// Unit bearing in the robot frame.
    pub bearing: [f64; 3],
}

impl IdBearing {
    pub const fn new(track_id: u32, bearing: [f64; 3]) -> Self {
        Self {
            track_id,
            _pad: 0,
            bearing,
        }
    }
}

/// Why a frame or view cannot be used as it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameFault {
    /// `len` exceeds [`MAX_FEATURES`].
    LenTooLarge { len: u32 },
    /// No feature at all.
    Empty,
    /// Feature `index` has no VALID flag, a non-finite value or a zero bearing.
    Unusable { index: usize },
}

impl core::fmt::Display for FrameFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameFault::LenTooLarge { len } => {
                write!(f, "len {len} exceeds the capacity of {MAX_FEATURES}")
            }
            FrameFault::Empty => write!(f, "no features"),
            FrameFault::Unusable { index } => write!(
                f,
                "feature {index} is flagged invalid, not finite or has a zero bearing"
            ),
        }
    }
}

impl std::error::Error for FrameFault {}

fn features_of(len: u32, all: &[Feature; MAX_FEATURES]) -> &[Feature] {
    &all[..(len as usize).min(MAX_FEATURES)]
}

fn check_features(len: u32, all: &[Feature; MAX_FEATURES]) -> Result<(), FrameFault> {
    if len as usize > MAX_FEATURES {
        return Err(FrameFault::LenTooLarge { len });
    }
    if len == 0 {
        return Err(FrameFault::Empty);
    }
    match features_of(len, all).iter().position(|f| !f.is_usable()) {
        Some(index) => Err(FrameFault::Unusable { index }),
        None => Ok(()),
    }
}

fn push_feature(len: &mut u32, all: &mut [Feature; MAX_FEATURES], f: Feature) -> bool {
    let n = *len as usize;
    if n >= MAX_FEATURES {
        return false;
    }
    all[n] = f;
    *len += 1;
    true
}

/// What the camera saw at one tick. Topic [`topic::FEATURE_FRAME`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/FeatureFrame/v1")]
pub struct FeatureFrame {
    /// `seq` = frame number, from 0 (the initial image p), +1 per frame.
    pub header: Header,
    /// Capture time in seconds: simulated time in lockstep (seq * Ts), seconds since the run's
    /// first frame in realtime.
    pub time_s: f64,
    /// Number of entries of `features` in use (<= [`MAX_FEATURES`]).
    pub len: u32,
    /// Zero.
    pub _pad: u32,
    /// `features[..len]`; the rest is ignored (write zeros).
    pub features: [Feature; MAX_FEATURES],
}

impl FeatureFrame {
    pub fn features(&self) -> &[Feature] {
        features_of(self.len, &self.features)
    }

    /// Appends a feature; `false` (nothing stored) when full.
    pub fn push(&mut self, f: Feature) -> bool {
        push_feature(&mut self.len, &mut self.features, f)
    }

    /// `len` in range, not empty, every feature usable.
    pub fn check(&self) -> Result<(), FrameFault> {
        check_features(self.len, &self.features)
    }
}

/// The teach image p'' taken at the target pose C3. Topic [`topic::TARGET_VIEW`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/TargetView/v1")]
pub struct TargetView {
    /// `seq` = 0 (incremented only if a camera re-teaches), `capture_ns` = when it was rendered
    /// or loaded.
    pub header: Header,
    pub len: u32,
    /// Zero.
    pub _pad: u32,
    pub features: [Feature; MAX_FEATURES],
}

impl TargetView {
    pub fn features(&self) -> &[Feature] {
        features_of(self.len, &self.features)
    }

    pub fn push(&mut self, f: Feature) -> bool {
        push_feature(&mut self.len, &mut self.features, f)
    }

    pub fn check(&self) -> Result<(), FrameFault> {
        check_features(self.len, &self.features)
    }
}

/// Values of [`ReferenceViews::kind`] and [`TensorEstimate::kind`].
pub mod reference_kind {
    /// (real target p'', initial p): T(0), 12 planar unknowns, returned with unit norm.
    pub const REAL: u32 = 0;
    /// (virtual target pbar'', initial p): Tbar(t), 20 unknowns, normalised by the announced
    /// element.
    pub const VIRTUAL: u32 = 1;
}

/// Values of [`ReferenceViews::normaliser`]: the paper's 1-based digits of the element the
/// virtual tensor is normalised by.
pub mod normaliser {
    /// No normalisation (real reference views).
    pub const NONE: u32 = 0;
    /// T_313 = `tensor[20]`.
    pub const T313: u32 = 313;
    /// T_323 = `tensor[23]`.
    pub const T323: u32 = 323;

    /// The index into [`crate::TensorEstimate::tensor`] of a normaliser code, `None` for
    /// [`NONE`] or an unknown code.
    pub const fn index(code: u32) -> Option<usize> {
        match code {
            T313 => Some(crate::tensor_index(2, 0, 2)),
            T323 => Some(crate::tensor_index(2, 1, 2)),
            _ => None,
        }
    }
}

/// Index of `T[i][j][k]` (0-based) in a row-major `[f64; 27]`: 9 i + 3 j + k. The paper's
/// T_332 (1-based) is `tensor_index(2, 2, 1)`.
pub const fn tensor_index(i: usize, j: usize, k: usize) -> usize {
    9 * i + 3 * j + k
}

/// The views the tensor service pairs every frame with. Topic [`topic::REFERENCE_VIEWS`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/ReferenceViews/v1")]
pub struct ReferenceViews {
    /// `seq` = the frame whose processing produced this set; `capture_ns` = that frame's.
    pub header: Header,
    /// Number of this set: 1 for the first, +1 for each new one (0 never appears here; it means
    /// "none" in [`TensorEstimate::refs_seq`]).
    pub refs_seq: u64,
    /// [`reference_kind`].
    pub kind: u32,
    /// [`normaliser`] code: NONE for real views, T313 or T323 for virtual ones.
    pub normaliser: u32,
    /// Value of the tz-elements in the normalised virtual tensor (virtual only; 0 for real).
    pub tz_norm: f64,
    /// What the virtual target recovered from T(0) (virtual only; 0 for real): `1 / T_N`, 1/m
    /// (T_N the metric value of the normaliser element; the virtual camera's height is
    /// `tz_norm / alpha`).
    pub alpha: f64,
    /// Heading of the placement C1, rad (virtual only).
    pub phi1_rad: f64,
    /// Heading at the end of the initial move, C2(0), rad (virtual only).
    pub phi2_0_rad: f64,
    pub target_len: u32,
    pub initial_len: u32,
    /// p'' (real) or pbar'' (virtual), `[..target_len]`.
    pub target: [IdBearing; MAX_FEATURES],
    /// p, the image at the placement C1, `[..initial_len]`.
    pub initial: [IdBearing; MAX_FEATURES],
}

impl ReferenceViews {
    pub fn target(&self) -> &[IdBearing] {
        &self.target[..(self.target_len as usize).min(MAX_FEATURES)]
    }

    pub fn initial(&self) -> &[IdBearing] {
        &self.initial[..(self.initial_len as usize).min(MAX_FEATURES)]
    }

    pub fn push_target(&mut self, b: IdBearing) -> bool {
        let n = self.target_len as usize;
        if n >= MAX_FEATURES {
            return false;
        }
        self.target[n] = b;
        self.target_len += 1;
        true
    }

    pub fn push_initial(&mut self, b: IdBearing) -> bool {
        let n = self.initial_len as usize;
        if n >= MAX_FEATURES {
            return false;
        }
        self.initial[n] = b;
        self.initial_len += 1;
        true
    }
}

/// Values of [`TensorEstimate::status`].
pub mod tensor_status {
    /// `tensor` is valid.
    pub const OK: u32 = 0;
    /// No reference views received yet (the initial move). Not an error; `tensor` is zero.
    pub const NO_REFERENCES: u32 = 1;
    /// The frame was not usable (len > 256, empty, or a feature not finite / zero / invalid):
    /// skipped and counted, `tensor` is zero.
    pub const INVALID_FRAME: u32 = 2;
    /// Fewer matched triplets than the unknowns need (3 for 12, 5 for 20).
    pub const TOO_FEW_TRIPLETS: u32 = 3;
    /// More triplets than the estimator holds.
    pub const TOO_MANY_TRIPLETS: u32 = 4;
    /// A matched bearing is zero-length or not finite.
    pub const INVALID_BEARING: u32 = 5;
    /// The robust estimator found no consensus.
    pub const NO_CONSENSUS: u32 = 6;
    /// Degenerate configuration: the triplets do not determine the tensor.
    pub const DEGENERATE: u32 = 7;
    /// The estimate cannot be normalised by the announced element (it is ~0).
    pub const NORMALISATION: u32 = 8;
    /// Anything else.
    pub const INTERNAL: u32 = 255;

    /// A short name of a status code, for logs.
    pub const fn name(code: u32) -> &'static str {
        match code {
            OK => "ok",
            NO_REFERENCES => "no-references",
            INVALID_FRAME => "invalid-frame",
            TOO_FEW_TRIPLETS => "too-few-triplets",
            TOO_MANY_TRIPLETS => "too-many-triplets",
            INVALID_BEARING => "invalid-bearing",
            NO_CONSENSUS => "no-consensus",
            DEGENERATE => "degenerate",
            NORMALISATION => "normalisation",
            _ => "internal",
        }
    }
}

/// The tensor service's answer to one frame. Topic [`topic::TENSOR_ESTIMATE`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/TensorEstimate/v1")]
pub struct TensorEstimate {
    /// `seq` and `capture_ns` = those of the frame estimated from.
    pub header: Header,
    /// `refs_seq` of the reference views used; 0 when none.
    pub refs_seq: u64,
    /// [`reference_kind`] of the views used (REAL when none).
    pub kind: u32,
    /// [`tensor_status`].
    pub status: u32,
    /// `T[i][j][k]` row-major at `9 i + 3 j + k`, views (target, initial C1, current C2). Unit
    /// Frobenius norm for REAL, normalised by the announced element for VIRTUAL.
    pub tensor: [f64; 27],
    /// Triplets matched between the frame and both reference views (by track id).
    pub matched: u32,
    /// Triplets the estimate used (the inliers when robust).
    pub used: u32,
    /// Features of the frame skipped as invalid, non-finite or zero.
    pub rejected: u32,
    /// Zero.
    pub _pad: u32,
    /// Smallest over second-smallest singular value of the linear system (small = well
    /// determined).
    pub singular_ratio: f64,
    /// RMS algebraic residual of the used triplets.
    pub rms_residual: f64,
}

impl TensorEstimate {
    /// `T[i][j][k]`, 0-based.
    pub const fn t(&self, i: usize, j: usize, k: usize) -> f64 {
        self.tensor[tensor_index(i, j, k)]
    }

    pub const fn is_ok(&self) -> bool {
        self.status == tensor_status::OK
    }
}

/// A velocity command for the plant. Topic [`topic::VELOCITY_COMMAND`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/VelocityCommand/v1")]
pub struct VelocityCommand {
    /// `seq` and `capture_ns` = those of the frame the command was computed from.
    pub header: Header,
    /// Forward speed along the robot's +y, m/s.
    pub v_mps: f64,
    /// Turn rate about +z (counter-clockwise seen from above), rad/s.
    pub w_radps: f64,
}

/// Wheel odometry of the plant. Topic [`topic::ODOMETRY`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/Odometry/v1")]
pub struct Odometry {
    /// `seq` = the frame this reading is the state at (0 at the placement; after applying the
    /// command of frame n, n + 1); `capture_ns` = the command's (0 for seq 0).
    pub header: Header,
    /// Path length driven since the placement (signed: reversing decreases it), m.
    pub distance_m: f64,
    /// Forward speed applied over the last step, m/s.
    pub v_mps: f64,
    /// Turn rate applied over the last step, rad/s.
    pub w_radps: f64,
}

/// The robot's true pose, simulation only. Topic [`topic::GROUND_TRUTH_POSE`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/GroundTruthPose/v1")]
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
            _ => None,
        }
    }
}

/// Control's per-frame record. Topic [`topic::TELEMETRY`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/Telemetry/v1")]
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

/// Values of [`RunControl::command`].
pub mod run_command {
    /// Every participant is connected: the plant publishes the state of frame 0.
    pub const START: u32 = 1;
}

/// The launcher's orders to the plant. Topic [`topic::RUN_CONTROL`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/RunControl/v1")]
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
}

/// Capacity of [`RunFailure::text`], bytes of UTF-8.
pub const FAILURE_TEXT_CAPACITY: usize = 256;

/// A stage ends the run: why, at which frame. Topic [`topic::RUN_FAILURE`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/RunFailure/v1")]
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

/// An iceoryx2 service of the contract: its names and the settings every participant must use
/// (`open_or_create` with other values fails or creates a service others cannot open).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Topic {
    /// Publish-subscribe service name.
    pub service: &'static str,
    /// Event service name the publisher notifies after each send (wake-up for WaitSets).
    pub event: &'static str,
    /// `history_size`: samples kept for late subscribers.
    pub history: usize,
    /// `subscriber_max_buffer_size` and each subscriber's `buffer_size`.
    pub buffer: usize,
    /// `max_publishers`.
    pub max_publishers: usize,
    /// `max_subscribers`.
    pub max_subscribers: usize,
}

/// Publish-subscribe service names, one per message.
pub mod topic {
    pub const FEATURE_FRAME: &str = "trifocal_servo/feature_frame";
    pub const TARGET_VIEW: &str = "trifocal_servo/target_view";
    pub const REFERENCE_VIEWS: &str = "trifocal_servo/reference_views";
    pub const TENSOR_ESTIMATE: &str = "trifocal_servo/tensor_estimate";
    pub const VELOCITY_COMMAND: &str = "trifocal_servo/velocity_command";
    pub const ODOMETRY: &str = "trifocal_servo/odometry";
    pub const GROUND_TRUTH_POSE: &str = "trifocal_servo/ground_truth_pose";
    pub const TELEMETRY: &str = "trifocal_servo/telemetry";
    pub const RUN_CONTROL: &str = "trifocal_servo/run_control";
    pub const RUN_FAILURE: &str = "trifocal_servo/run_failure";
}

/// Event service names (wake-ups), one per topic: the publisher notifies with
/// [`event_id::SENT`] after each send; a subscriber attaches a listener to its WaitSet.
pub mod event {
    pub const FEATURE_FRAME: &str = "trifocal_servo/feature_frame/event";
    pub const TARGET_VIEW: &str = "trifocal_servo/target_view/event";
    pub const REFERENCE_VIEWS: &str = "trifocal_servo/reference_views/event";
    pub const TENSOR_ESTIMATE: &str = "trifocal_servo/tensor_estimate/event";
    pub const VELOCITY_COMMAND: &str = "trifocal_servo/velocity_command/event";
    pub const ODOMETRY: &str = "trifocal_servo/odometry/event";
    pub const GROUND_TRUTH_POSE: &str = "trifocal_servo/ground_truth_pose/event";
    pub const TELEMETRY: &str = "trifocal_servo/telemetry/event";
    pub const RUN_CONTROL: &str = "trifocal_servo/run_control/event";
    pub const RUN_FAILURE: &str = "trifocal_servo/run_failure/event";
}

/// Event ids (`EventId::new(..)`) on the [`event`] services.
pub mod event_id {
    /// A sample was sent on the paired topic.
    pub const SENT: usize = 1;
    /// Suggested `notifier_dead_event`: the notifying process died.
    pub const NOTIFIER_DEAD: usize = 2;
    /// Largest id used (`event_id_max_value`).
    pub const MAX: usize = 2;
}

/// A message of the contract: its topic and header.
pub trait Message:
    PlainOldDataWithoutPadding + ZeroCopySend + Zeroable + Copy + Debug + Send + Sync + 'static
{
    /// `#[type_name]`, as iceoryx2 compares it.
    const TYPE_NAME: &'static str;
    const TOPIC: Topic;

    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;

    /// The all-zero value (valid for every message).
    fn zeroed() -> Self {
        Self::new_zeroed()
    }

    /// Zeroes a loaned, uninitialised slot in place and returns it initialised (no large stack
    /// copy): `let m = T::zero_in_place(sample.payload_mut()); ...; unsafe { sample.assume_init() }`.
    fn zero_in_place(slot: &mut MaybeUninit<Self>) -> &mut Self {
        // SAFETY: all-zero bytes are a valid value of `Self` (`Zeroable`, plain scalars).
        unsafe {
            core::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
            slot.assume_init_mut()
        }
    }

    /// The raw bytes of the message (no padding, so every byte is initialised).
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: `PlainOldDataWithoutPadding`: no padding bytes, so all bytes are initialised.
        unsafe {
            core::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>())
        }
    }
}

macro_rules! message {
    ($ty:ident, $name:literal, $service:expr, $event:expr, history: $h:expr, buffer: $b:expr,
     publishers: $p:expr, subscribers: $s:expr, size: $size:expr) => {
        impl Message for $ty {
            const TYPE_NAME: &'static str = $name;
            const TOPIC: Topic = Topic {
                service: $service,
                event: $event,
                history: $h,
                buffer: $b,
                max_publishers: $p,
                max_subscribers: $s,
            };
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
        impl Default for $ty {
            fn default() -> Self {
                Self::new_zeroed()
            }
        }
        const _: () = assert!(size_of::<$ty>() == $size);
        const _: () = assert!(align_of::<$ty>() == 8);
        const _: () = assert!(($h as i64) <= ($b as i64));
    };
}

/// Largest buffer of the topics the launcher records (commands, poses, telemetry: small
/// messages): a recorder that is descheduled for a while loses nothing, however fast a lockstep
/// run goes. Consumers on the control path ask for a few samples only (`buffer_size`).
pub const RECORDER_BUFFER: usize = 1024;

// Max subscribers leave room for tools (a recorder, `iox2` probes, a second camera test).
message!(FeatureFrame, "trifocal_servo/FeatureFrame/v1", topic::FEATURE_FRAME, event::FEATURE_FRAME,
    history: 0, buffer: 2, publishers: 1, subscribers: 8, size: 12_336);
message!(TargetView, "trifocal_servo/TargetView/v1", topic::TARGET_VIEW, event::TARGET_VIEW,
    history: 1, buffer: 1, publishers: 1, subscribers: 8, size: 12_328);
message!(ReferenceViews, "trifocal_servo/ReferenceViews/v1", topic::REFERENCE_VIEWS,
    event::REFERENCE_VIEWS, history: 1, buffer: 4, publishers: 1, subscribers: 8, size: 16_472);
message!(TensorEstimate, "trifocal_servo/TensorEstimate/v1", topic::TENSOR_ESTIMATE,
    event::TENSOR_ESTIMATE, history: 0, buffer: 4, publishers: 1, subscribers: 8, size: 296);
message!(VelocityCommand, "trifocal_servo/VelocityCommand/v1", topic::VELOCITY_COMMAND,
    event::VELOCITY_COMMAND, history: 0, buffer: RECORDER_BUFFER, publishers: 1, subscribers: 8,
    size: 48);
message!(Odometry, "trifocal_servo/Odometry/v1", topic::ODOMETRY, event::ODOMETRY,
    history: 0, buffer: 4, publishers: 1, subscribers: 8, size: 56);
message!(GroundTruthPose, "trifocal_servo/GroundTruthPose/v1", topic::GROUND_TRUTH_POSE,
    event::GROUND_TRUTH_POSE, history: 0, buffer: RECORDER_BUFFER, publishers: 1, subscribers: 8,
    size: 72);
message!(Telemetry, "trifocal_servo/Telemetry/v1", topic::TELEMETRY, event::TELEMETRY,
    history: 0, buffer: RECORDER_BUFFER, publishers: 1, subscribers: 8, size: 88);
message!(RunControl, "trifocal_servo/RunControl/v1", topic::RUN_CONTROL, event::RUN_CONTROL,
    history: 1, buffer: 1, publishers: 1, subscribers: 8, size: 40);
message!(RunFailure, "trifocal_servo/RunFailure/v1", topic::RUN_FAILURE, event::RUN_FAILURE,
    history: 0, buffer: 8, publishers: 8, subscribers: 8, size: 312);

const _: () = assert!(size_of::<Header>() == 32 && align_of::<Header>() == 8);
const _: () = assert!(size_of::<Feature>() == 48 && align_of::<Feature>() == 8);
const _: () = assert!(size_of::<IdBearing>() == 32 && align_of::<IdBearing>() == 8);

/// Every topic of the contract, for tools (cleanup, listing, waiting for connections).
pub const ALL_TOPICS: [Topic; 10] = [
    FeatureFrame::TOPIC,
    TargetView::TOPIC,
    ReferenceViews::TOPIC,
    TensorEstimate::TOPIC,
    VelocityCommand::TOPIC,
    Odometry::TOPIC,
    GroundTruthPose::TOPIC,
    Telemetry::TOPIC,
    RunControl::TOPIC,
    RunFailure::TOPIC,
];

#[cfg(test)]
mod tests;
