//! `ReferenceViews` and `TensorEstimate`: the tensor service's input and output.

use glam::DVec3;
use trifocal_geometry::estimate::EstimationError;
use trifocal_geometry::tensor::{Element, TrifocalTensor};
use trifocal_msgs::{self as msgs, Header, normaliser, reference_kind, tensor_status};
use trifocal_pipeline::frame::{
    self as pipeline, Recovered, ReferenceKind, TensorOutput, TensorStageError, ViewSet,
};

use super::{ConvertError, MAX_FEATURES, check_len, count_u32, wire_codes};

/// A [`tensor_status`] code other than `OK` (and `NO_REFERENCES`, which is `Ok(None)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("tensor estimate status {0} ({name})", name = tensor_status::name(*.0))]
pub struct StatusCode(pub u32);

impl StatusCode {
    pub const fn name(self) -> &'static str {
        tensor_status::name(self.0)
    }
}

wire_codes!(
    /// The [`reference_kind`] code of a kind.
    kind_code,
    /// The kind of a [`reference_kind`] code.
    kind_from_code,
    ReferenceKind,
    ConvertError::UnknownKind,
    {
        ReferenceKind::Real = reference_kind::REAL,
        ReferenceKind::Virtual = reference_kind::VIRTUAL,
    }
);

/// The [`normaliser`] code of an optional normaliser element.
pub fn normaliser_code(element: Option<Element>) -> Result<u32, ConvertError> {
    match element {
        None => Ok(normaliser::NONE),
        Some(Element::T313) => Ok(normaliser::T313),
        Some(Element::T323) => Ok(normaliser::T323),
        Some(e) => Err(ConvertError::UnsupportedNormaliser(e)),
    }
}

/// The normaliser element of a [`normaliser`] code.
pub const fn normaliser_from_code(code: u32) -> Result<Option<Element>, ConvertError> {
    match code {
        normaliser::NONE => Ok(None),
        normaliser::T313 => Ok(Some(Element::T313)),
        normaliser::T323 => Ok(Some(Element::T323)),
        _ => Err(ConvertError::UnknownNormaliser(code)),
    }
}

pub(super) fn write_view(view: &ViewSet, out: &mut [msgs::IdBearing; MAX_FEATURES]) -> u32 {
    let mut n = 0;
    for (slot, (id, b)) in out.iter_mut().zip(view.iter()) {
        *slot = msgs::IdBearing::new(id, b.to_array());
        n += 1;
    }
    out[n..].fill(msgs::IdBearing::default());
    n as u32
}

/// Reference views into a `ReferenceViews` message (`refs_seq` = `refs.seq`, `tz_norm` copied
/// as it is). A normaliser other than T313 / T323 is an error and leaves `out` untouched.
pub fn references_to_msg(
    refs: &pipeline::ReferenceViews,
    header: Header,
    out: &mut msgs::ReferenceViews,
) -> Result<(), ConvertError> {
    let code = normaliser_code(refs.normaliser)?;
    out.header = header;
    out.refs_seq = refs.seq;
    out.kind = kind_code(refs.kind);
    out.normaliser = code;
    out.tz_norm = refs.tz_norm;
    let r = refs.recovered.unwrap_or(Recovered {
        alpha: 0.0,
        phi1: 0.0,
        phi2_0: 0.0,
    });
    out.alpha = r.alpha;
    out.phi1_rad = r.phi1;
    out.phi2_0_rad = r.phi2_0;
    out.target_len = write_view(&refs.target, &mut out.target);
    out.initial_len = write_view(&refs.initial, &mut out.initial);
    Ok(())
}

/// A `ReferenceViews` message into `out`. Unknown kind or normaliser codes and lengths above
/// the capacity are errors and leave `out` untouched. Entries with a non-finite or zero bearing
/// or a repeated id are dropped (as `ViewSet::from_pairs` does).
///
/// Bearings are kept bit for bit (`ViewSet::from_unit_pairs`): they were unit when sent, and
/// normalising them again could change the last bit of a third of them.
pub fn references_from_msg(
    msg: &msgs::ReferenceViews,
    out: &mut pipeline::ReferenceViews,
) -> Result<(), ConvertError> {
    let kind = kind_from_code(msg.kind)?;
    let element = normaliser_from_code(msg.normaliser)?;
    let target_len = check_len("target_len", msg.target_len)?;
    let initial_len = check_len("initial_len", msg.initial_len)?;
    let pairs = |list: &[msgs::IdBearing]| {
        ViewSet::from_unit_pairs(
            list.iter()
                .map(|b| (b.track_id, DVec3::from_array(b.bearing))),
        )
    };
    out.seq = msg.refs_seq;
    out.kind = kind;
    out.normaliser = element;
    out.tz_norm = msg.tz_norm;
    // alpha = 1 / T_N is never 0: 0 marks "nothing recovered" (real views).
    out.recovered = (kind == ReferenceKind::Virtual && msg.alpha != 0.0).then_some(Recovered {
        alpha: msg.alpha,
        phi1: msg.phi1_rad,
        phi2_0: msg.phi2_0_rad,
    });
    out.target = pairs(&msg.target[..target_len]);
    out.initial = pairs(&msg.initial[..initial_len]);
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// TensorEstimate

/// The [`tensor_status`] code of an estimation error (codes 3-7, as CONTRACT.md lists them).
pub const fn estimation_status(e: &EstimationError) -> u32 {
    match e {
        EstimationError::TooFewTriplets { .. } => tensor_status::TOO_FEW_TRIPLETS,
        EstimationError::TooManyTriplets { .. } => tensor_status::TOO_MANY_TRIPLETS,
        EstimationError::InvalidBearing { .. } => tensor_status::INVALID_BEARING,
        EstimationError::NoConsensus { .. } => tensor_status::NO_CONSENSUS,
        EstimationError::Degenerate { .. } => tensor_status::DEGENERATE,
    }
}

/// The [`tensor_status`] code of a tensor stage error.
pub const fn stage_error_status(e: &TensorStageError) -> u32 {
    match e {
        TensorStageError::Estimation { source, .. } => estimation_status(source),
        TensorStageError::Normalisation { .. } => tensor_status::NORMALISATION,
        TensorStageError::InvalidFrame { .. } => tensor_status::INVALID_FRAME,
    }
}

/// The tensor stage's answer to one frame into a `TensorEstimate`:
/// - `Ok(Some(output))`: status `OK`, everything from `output` (`header.seq` =
///   `output.frame_seq`);
/// - `Ok(None)`: status `NO_REFERENCES`, `refs_seq` 0, kind `REAL`;
/// - `Err(e)`: the status of `e` ([`stage_error_status`]); `refs` names the reference views
///   the stage held (`TensorStage::references()`: seq and kind), `None` writes 0 / `REAL`.
///
/// Whatever is not meaningful for the status is written as zero.
pub fn estimate_to_msg(
    result: &Result<Option<TensorOutput>, TensorStageError>,
    refs: Option<(u64, ReferenceKind)>,
    header: Header,
    out: &mut msgs::TensorEstimate,
) {
    match result {
        Ok(Some(o)) => {
            out.header = Header {
                seq: o.frame_seq,
                ..header
            };
            out.refs_seq = o.refs_seq;
            out.kind = kind_code(o.kind);
            out.status = tensor_status::OK;
            out.tensor = o.tensor.to_flat();
            out.matched = count_u32(o.matched);
            out.used = count_u32(o.used);
            out.rejected = count_u32(o.rejected);
            out._pad = 0;
            out.singular_ratio = o.singular_ratio;
            out.rms_residual = o.rms_residual;
        }
        Ok(None) => estimate_status_to_msg(tensor_status::NO_REFERENCES, None, 0, header, out),
        Err(e) => estimate_status_to_msg(stage_error_status(e), refs, 0, header, out),
    }
}

/// A `TensorEstimate` without a tensor: `status` (e.g. `INVALID_FRAME` for a frame that failed
/// `check()`), the reference views held, the features rejected; all else zero.
pub fn estimate_status_to_msg(
    status: u32,
    refs: Option<(u64, ReferenceKind)>,
    rejected: usize,
    header: Header,
    out: &mut msgs::TensorEstimate,
) {
    let (refs_seq, kind) = refs.unwrap_or((0, ReferenceKind::Real));
    out.header = header;
    out.refs_seq = refs_seq;
    out.kind = kind_code(kind);
    out.status = status;
    out.tensor = [0.0; 27];
    out.matched = 0;
    out.used = 0;
    out.rejected = count_u32(rejected);
    out._pad = 0;
    out.singular_ratio = 0.0;
    out.rms_residual = 0.0;
}

/// A `TensorEstimate` back into the tensor stage's answer: `Ok(Some(output))` for `OK`,
/// `Ok(None)` for `NO_REFERENCES`, `Err(status)` otherwise. The message carries no frame time:
/// `frame_time_s` is the one of the frame `header.seq` (which the caller holds). An `OK`
/// message with an unknown kind code is `Err(StatusCode(INTERNAL))`.
pub fn estimate_from_msg(
    msg: &msgs::TensorEstimate,
    frame_time_s: f64,
) -> Result<Option<TensorOutput>, StatusCode> {
    match msg.status {
        tensor_status::OK => {}
        tensor_status::NO_REFERENCES => return Ok(None),
        code => return Err(StatusCode(code)),
    }
    let kind = kind_from_code(msg.kind).map_err(|_| StatusCode(tensor_status::INTERNAL))?;
    Ok(Some(TensorOutput {
        frame_seq: msg.header.seq,
        frame_time_s,
        refs_seq: msg.refs_seq,
        kind,
        tensor: TrifocalTensor::from_flat(&msg.tensor),
        matched: msg.matched as usize,
        used: msg.used as usize,
        rejected: msg.rejected as usize,
        singular_ratio: msg.singular_ratio,
        rms_residual: msg.rms_residual,
    }))
}
