//! `FeatureFrame` and `TargetView`: the camera's features.

use glam::{DVec2, DVec3};
use trifocal_msgs::{self as msgs, Header, feature_flags};
use trifocal_pipeline::frame::{self as pipeline, Feature, ViewSet};

use super::{ConvertError, MAX_FEATURES, check_len};

/// What [`frame_from_msg`] / [`target_view_from_msg`] kept and skipped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameCounts {
    /// Features converted.
    pub kept: usize,
    /// Features skipped for their flags: no `VALID` bit, or a bit unknown to this version.
    pub invalid_flags: usize,
    /// Features skipped for a non-finite or zero-length bearing.
    pub bad_bearing: usize,
}

impl FrameCounts {
    /// All skipped features (what a `TensorEstimate::rejected` adds).
    pub const fn skipped(&self) -> usize {
        self.invalid_flags + self.bad_bearing
    }
}

fn feature_to_msg(f: &Feature) -> msgs::Feature {
    msgs::Feature::new(f.track_id, f.pixel.to_array(), f.bearing.to_array())
}

/// Writes `features` into `out[..]`, zeroes the tail, returns the length.
fn write_features(features: &[Feature], out: &mut [msgs::Feature; MAX_FEATURES]) -> u32 {
    let n = features.len().min(MAX_FEATURES);
    for (slot, f) in out.iter_mut().zip(features) {
        *slot = feature_to_msg(f);
    }
    out[n..].fill(msgs::Feature::default());
    n as u32
}

/// The plain feature of a usable message feature, or why it is skipped.
fn feature_from_msg(f: &msgs::Feature, counts: &mut FrameCounts) -> Option<Feature> {
    if f.flags & feature_flags::VALID == 0 || f.flags & !feature_flags::KNOWN != 0 {
        counts.invalid_flags += 1;
        return None;
    }
    let bearing = DVec3::from_array(f.bearing);
    if !(bearing.is_finite() && bearing.length_squared() > 0.0) {
        counts.bad_bearing += 1;
        return None;
    }
    counts.kept += 1;
    Some(Feature {
        track_id: f.track_id,
        pixel: DVec2::from_array(f.pixel),
        bearing,
    })
}

/// A frame into a `FeatureFrame` message: `header` (its `seq` replaced by `frame.seq`),
/// `time_s`, every feature with `flags = VALID`.
pub fn frame_to_msg(frame: &pipeline::FeatureFrame, header: Header, out: &mut msgs::FeatureFrame) {
    out.header = Header {
        seq: frame.seq,
        ..header
    };
    out.time_s = frame.time_s;
    out.len = write_features(frame.features(), &mut out.features);
    out._pad = 0;
}

/// A `FeatureFrame` message into `out` (reset to `header.seq`, `time_s`). Unusable features
/// (no `VALID` flag or an unknown flag bit, a non-finite or zero bearing) are skipped and
/// counted, never propagated; pixels are informative and copied as they are. `len` above the
/// capacity (a broken publisher) is an error and leaves `out` empty: an invalid frame, which
/// every stage answers as such.
pub fn frame_from_msg(
    msg: &msgs::FeatureFrame,
    out: &mut pipeline::FeatureFrame,
) -> Result<FrameCounts, ConvertError> {
    out.reset(msg.header.seq, msg.time_s);
    let len = check_len("len", msg.len)?;
    let mut counts = FrameCounts::default();
    for f in &msg.features[..len] {
        if let Some(f) = feature_from_msg(f, &mut counts) {
            // Cannot fail: len <= MAX_FEATURES, the capacity of `out`.
            out.push(f);
        }
    }
    Ok(counts)
}

// ---------------------------------------------------------------------------------------------
// TargetView

/// The target image p'' (the features of the camera's target frame) into a `TargetView`.
pub fn target_view_to_msg(
    features: &[Feature],
    header: Header,
    out: &mut msgs::TargetView,
) -> Result<(), ConvertError> {
    if features.len() > MAX_FEATURES {
        return Err(ConvertError::TooMany {
            len: features.len(),
        });
    }
    out.header = header;
    out.len = write_features(features, &mut out.features);
    out._pad = 0;
    Ok(())
}

/// A `TargetView` into the [`ViewSet`] control is built with (as `ViewSet::from_frame` of the
/// same features in process: bearings normalised, later duplicates dropped). Unusable
/// features are skipped and counted as in [`frame_from_msg`].
pub fn target_view_from_msg(
    msg: &msgs::TargetView,
    out: &mut ViewSet,
) -> Result<FrameCounts, ConvertError> {
    let len = check_len("len", msg.len)?;
    let mut counts = FrameCounts::default();
    *out = ViewSet::from_pairs(
        msg.features[..len]
            .iter()
            .filter_map(|f| feature_from_msg(f, &mut counts))
            .map(|f| (f.track_id, f.bearing)),
    );
    Ok(counts)
}
