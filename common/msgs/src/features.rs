//! Tracked image points: [`Feature`] and [`IdBearing`], and the two messages that carry lists of
//! them from the camera, [`FeatureFrame`] (every tick) and [`TargetView`] (once).

use crate::{Header, MAX_FEATURES};
use crate::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};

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
#[type_name("trifocal_servo/Feature/v2")]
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
#[type_name("trifocal_servo/IdBearing/v2")]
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

/// What the camera saw at one tick. Topic [`crate::topic::FEATURE_FRAME`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/FeatureFrame/v2")]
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

/// The teach image p'' taken at the target pose C3. Topic [`crate::topic::TARGET_VIEW`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/TargetView/v2")]
pub struct TargetView {
    /// `seq` = 0 (incremented only if a camera re-teaches), `capture_ns` = when it was rendered
    /// or loaded.
    pub header: Header,
    pub len: u32,
    /// Zero.
    pub _pad: u32,
    pub features: [Feature; MAX_FEATURES],
}

/// The accessors of a message that carries `features[..len]`.
macro_rules! feature_list {
    ($($ty:ident),*) => {$(
        impl $ty {
            /// `features[..len]`, `len` clamped to the capacity.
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
    )*};
}

feature_list!(FeatureFrame, TargetView);

const _: () = assert!(size_of::<Feature>() == 48 && align_of::<Feature>() == 8);
const _: () = assert!(size_of::<IdBearing>() == 32 && align_of::<IdBearing>() == 8);
