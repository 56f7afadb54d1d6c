//! The plain data the stages exchange: feature frames, reference views, tensor estimates and
//! commands. Fixed capacities, no heap: the services copy these into and out of their
//! zero-copy iceoryx2 messages (`common/msgs`), and the in-process runner passes them by
//! reference.

use glam::{DVec2, DVec3};
use trifocal_geometry::estimate::{EstimationError, UnknownSet};
use trifocal_geometry::tensor::{Element, TrifocalTensor};

/// Most features a frame carries.
pub const MAX_FEATURES: usize = 256;

/// One tracked image point: its track id (the same physical point keeps its id across frames),
/// the pixel, and the unit bearing in the robot frame the camera model lifts it to.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Feature {
    pub track_id: u32,
    pub pixel: DVec2,
    pub bearing: DVec3,
}

/// What the camera sees at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureFrame {
    /// Frame number, from 0 (the initial image p).
    pub seq: u64,
    /// Capture time, seconds of simulated (lockstep) or wall-clock (realtime) time.
    pub time_s: f64,
    len: usize,
    features: [Feature; MAX_FEATURES],
}

impl FeatureFrame {
    pub fn new(seq: u64, time_s: f64) -> Self {
        Self {
            seq,
            time_s,
            len: 0,
            features: [Feature::default(); MAX_FEATURES],
        }
    }

    /// Empties the frame for reuse under a new sequence number.
    pub fn reset(&mut self, seq: u64, time_s: f64) {
        self.seq = seq;
        self.time_s = time_s;
        self.len = 0;
    }

    /// Appends a feature; `false` (and nothing stored) when the frame is full.
    pub fn push(&mut self, f: Feature) -> bool {
        if self.len == MAX_FEATURES {
            return false;
        }
        self.features[self.len] = f;
        self.len += 1;
        true
    }

    pub fn features(&self) -> &[Feature] {
        &self.features[..self.len]
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Fault injection: every bearing becomes NaN (a tracker that broke for this frame).
    pub fn corrupt_bearings(&mut self) {
        for f in &mut self.features[..self.len] {
            f.bearing = DVec3::NAN;
        }
    }

    /// Why the frame must be skipped as a whole, if it must: no feature with a usable (finite,
    /// non-zero) bearing. Single unusable features are only skipped (and counted) by the
    /// tensor stage.
    pub fn fault(&self) -> Option<FrameFault> {
        let usable = |f: &Feature| f.bearing.is_finite() && f.bearing.length_squared() > 0.0;
        match self.features() {
            [] => Some(FrameFault::Empty),
            all if !all.iter().any(usable) => Some(FrameFault::NoUsableFeature { len: all.len() }),
            _ => None,
        }
    }
}

/// Why a frame is skipped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameFault {
    #[error("the frame has no features")]
    Empty,
    #[error("none of the frame's {len} features has a finite, non-zero bearing")]
    NoUsableFeature { len: usize },
}

/// Bearings of one view by track id (sorted, for lookup by binary search).
#[derive(Clone, Debug, PartialEq)]
pub struct ViewSet {
    len: usize,
    ids: [u32; MAX_FEATURES],
    bearings: [DVec3; MAX_FEATURES],
}

impl Default for ViewSet {
    fn default() -> Self {
        Self {
            len: 0,
            ids: [0; MAX_FEATURES],
            bearings: [DVec3::ZERO; MAX_FEATURES],
        }
    }
}

impl ViewSet {
    /// The finite, non-zero bearings of a frame (a later duplicate of a track id is dropped).
    pub fn from_frame(frame: &FeatureFrame) -> Self {
        Self::from_pairs(frame.features().iter().map(|f| (f.track_id, f.bearing)))
    }

    /// From (track id, bearing) pairs, normalised; non-finite or zero bearings and repeated ids
    /// are dropped, and at most [`MAX_FEATURES`] are kept.
    pub fn from_pairs(pairs: impl IntoIterator<Item = (u32, DVec3)>) -> Self {
        Self::collect(pairs, true)
    }

    /// As [`ViewSet::from_pairs`] for bearings that are unit already (read back from a
    /// message): stored bit for bit, since normalising again can change the last bit and the
    /// multi-process run must reproduce the in-process one exactly.
    pub fn from_unit_pairs(pairs: impl IntoIterator<Item = (u32, DVec3)>) -> Self {
        Self::collect(pairs, false)
    }

    fn collect(pairs: impl IntoIterator<Item = (u32, DVec3)>, normalise: bool) -> Self {
        let mut v = Self::default();
        for (id, b) in pairs {
            if v.len == MAX_FEATURES {
                break;
            }
            if !(b.is_finite() && b.length_squared() > 0.0) || v.get(id).is_some() {
                continue;
            }
            // Insertion keeps ids sorted; sets are built once per run, never per frame.
            let at = v.ids[..v.len].partition_point(|&x| x < id);
            v.ids.copy_within(at..v.len, at + 1);
            v.bearings.copy_within(at..v.len, at + 1);
            v.ids[at] = id;
            v.bearings[at] = if normalise { b.normalize() } else { b };
            v.len += 1;
        }
        v
    }

    pub fn get(&self, id: u32) -> Option<DVec3> {
        self.ids[..self.len]
            .binary_search(&id)
            .ok()
            .map(|i| self.bearings[i])
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn iter(&self) -> impl Iterator<Item = (u32, DVec3)> + '_ {
        self.ids[..self.len]
            .iter()
            .copied()
            .zip(self.bearings[..self.len].iter().copied())
    }
}

/// Which reference views the tensor stage estimates against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceKind {
    /// (real target p'', initial p): T(0), 12 unknowns, returned unnormalised.
    Real,
    /// (virtual target pbar'', initial p): Tbar(t), 20 unknowns, normalised by the run's element.
    Virtual,
}

/// The views the tensor stage pairs every frame with.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceViews {
    /// Increases with every new set, so estimates can name the one they used.
    pub seq: u64,
    pub kind: ReferenceKind,
    pub target: ViewSet,
    pub initial: ViewSet,
    /// The element Tbar(t) is normalised by (virtual views only).
    pub normaliser: Option<Element>,
    /// Value of the tz-elements of the normalised virtual tensor.
    pub tz_norm: f64,
    /// What the virtual target recovered from T(0) (virtual views only).
    pub recovered: Option<Recovered>,
}

/// The quantities the virtual target recovered from T(0), published with the virtual views so
/// that a recorder can report them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Recovered {
    /// `1 / T_N`, 1/m (signed).
    pub alpha: f64,
    /// Heading of C1, rad.
    pub phi1: f64,
    /// Heading of C2(0), rad.
    pub phi2_0: f64,
}

impl ReferenceViews {
    /// No views yet (a buffer to convert received sets into).
    pub fn empty() -> Self {
        Self {
            seq: 0,
            kind: ReferenceKind::Real,
            target: ViewSet::default(),
            initial: ViewSet::default(),
            normaliser: None,
            tz_norm: 0.0,
            recovered: None,
        }
    }
}

impl ReferenceKind {
    pub fn unknowns(self) -> UnknownSet {
        match self {
            ReferenceKind::Real => UnknownSet::Planar12,
            ReferenceKind::Virtual => UnknownSet::Virtual20,
        }
    }
}

/// One tensor estimate, naming the frame and the reference views it came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TensorOutput {
    pub frame_seq: u64,
    pub frame_time_s: f64,
    pub refs_seq: u64,
    pub kind: ReferenceKind,
    /// T(0) as estimated (unit norm), or Tbar(t) normalised by the announced element.
    pub tensor: TrifocalTensor,
    /// Triplets matched between the frame and both reference views.
    pub matched: usize,
    /// Triplets the estimate used (the inliers when robust).
    pub used: usize,
    /// Features of the frame skipped as non-finite or zero.
    pub rejected: usize,
    pub singular_ratio: f64,
    pub rms_residual: f64,
}

/// Why the tensor stage produced no estimate for a frame.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TensorStageError {
    #[error("frame {frame_seq}: {source}")]
    Estimation {
        frame_seq: u64,
        #[source]
        source: EstimationError,
    },
    #[error("frame {frame_seq}: the estimate cannot be normalised by {element}")]
    Normalisation { frame_seq: u64, element: Element },
    #[error("frame {frame_seq} skipped: {fault}")]
    InvalidFrame { frame_seq: u64, fault: FrameFault },
}

/// A velocity command for the plant.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct VelocityCommand {
    /// The frame whose measurement produced it.
    pub frame_seq: u64,
    /// Forward speed, m/s.
    pub v: f64,
    /// Turn rate, rad/s.
    pub w: f64,
}

/// What the plant's wheel odometry reads (the `Odometry` message's fields): control measures
/// the initial move with it and its estimator predicts with it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OdometryReading {
    /// Signed path length since the placement, m.
    pub distance_m: f64,
    /// Forward speed over the last step, m/s.
    pub v_mps: f64,
    /// Turn rate over the last step, rad/s.
    pub w_radps: f64,
    /// Turn since the placement, rad (not wrapped).
    pub heading_rad: f64,
}

impl OdometryReading {
    /// A reading of `distance_m` with no motion in the last step.
    pub fn at(distance_m: f64) -> Self {
        Self {
            distance_m,
            ..Self::default()
        }
    }
}
