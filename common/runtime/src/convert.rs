//! Conversions between the pipeline's plain stage types (`trifocal_pipeline`) and the messages
//! of the contract (`trifocal_msgs`, docs/CONTRACT.md).
//!
//! The services call these every frame, so:
//! - `*_to_msg` writes **into** an existing message (a loaned sample, zeroed or not) by `&mut`;
//! - `*_from_msg` reads **from** a message into an existing plain value (or returns a small
//!   `Copy` value);
//! - nothing allocates on the heap, and every `f64` is copied bit for bit (NaN payloads
//!   included), so a multi-process run reproduces the in-process one exactly.
//!
//! Headers: `*_to_msg` writes the given [`Header`] as is, except that `seq` is taken from the
//! plain value when it carries one (`FeatureFrame::seq`, `VelocityCommand::frame_seq`,
//! `TensorOutput::frame_seq`). `publish_ns` is left to `Header::stamp_publish` just before send.
//!
//! Unused tails of the fixed arrays (`[len..]`) are zeroed, as the contract asks, and so are
//! `_pad` fields.

use glam::{DVec2, DVec3};
use trifocal_geometry::estimate::EstimationError;
use trifocal_geometry::tensor::{Element, PlanarPose, TrifocalTensor};
use trifocal_msgs as msgs;
use trifocal_msgs::failure_kind;
use trifocal_msgs::{Header, feature_flags, normaliser, phase, reference_kind, tensor_status};
use trifocal_pipeline::control_stage::{StepPhase, Telemetry};
use trifocal_pipeline::frame::{
    self as pipeline, Feature, Recovered, ReferenceKind, TensorOutput, TensorStageError,
    VelocityCommand, ViewSet,
};
use trifocal_pipeline::runner::{Failure, RunError};

/// Capacity of every list, in the messages and in the pipeline's types (they agree).
pub const MAX_FEATURES: usize = msgs::MAX_FEATURES;
const _: () = assert!(msgs::MAX_FEATURES == pipeline::MAX_FEATURES);

/// Why a value cannot be converted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ConvertError {
    /// A message's length field exceeds the capacity of [`MAX_FEATURES`].
    #[error("{field} = {len} exceeds the capacity of {MAX_FEATURES}")]
    LenTooLarge { field: &'static str, len: u32 },
    /// More entries than a message holds.
    #[error("{len} entries exceed the capacity of {MAX_FEATURES}")]
    TooMany { len: usize },
    /// A [`reference_kind`] code this version does not know.
    #[error("unknown reference kind code {0}")]
    UnknownKind(u32),
    /// A [`normaliser`] code this version does not know.
    #[error("unknown normaliser code {0}")]
    UnknownNormaliser(u32),
    /// A normaliser element the contract has no code for (only T313 and T323 have one).
    #[error("the normaliser {0} has no code in the contract (only T313 and T323)")]
    UnsupportedNormaliser(Element),
    /// A [`phase`] code this version does not know.
    #[error("unknown phase code {0}")]
    UnknownPhase(u32),
}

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

/// A [`tensor_status`] code other than `OK` (and `NO_REFERENCES`, which is `Ok(None)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("tensor estimate status {0} ({name})", name = tensor_status::name(*.0))]
pub struct StatusCode(pub u32);

impl StatusCode {
    pub const fn name(self) -> &'static str {
        tensor_status::name(self.0)
    }
}

/// The plant's wheel odometry as the services handle it (no pipeline type holds it: the plant
/// stage exposes `odometry_m()` and applies a `VelocityCommand`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OdometryReading {
    /// Signed path length since the placement, m.
    pub distance_m: f64,
    /// Forward speed applied over the last step, m/s.
    pub v_mps: f64,
    /// Turn rate applied over the last step, rad/s.
    pub w_radps: f64,
}

fn count_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

fn check_len(field: &'static str, len: u32) -> Result<usize, ConvertError> {
    if len as usize > MAX_FEATURES {
        Err(ConvertError::LenTooLarge { field, len })
    } else {
        Ok(len as usize)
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

// ---------------------------------------------------------------------------------------------
// FeatureFrame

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

// ---------------------------------------------------------------------------------------------
// ReferenceViews

/// The [`reference_kind`] code of a kind.
pub const fn kind_code(kind: ReferenceKind) -> u32 {
    match kind {
        ReferenceKind::Real => reference_kind::REAL,
        ReferenceKind::Virtual => reference_kind::VIRTUAL,
    }
}

/// The kind of a [`reference_kind`] code.
pub const fn kind_from_code(code: u32) -> Result<ReferenceKind, ConvertError> {
    match code {
        reference_kind::REAL => Ok(ReferenceKind::Real),
        reference_kind::VIRTUAL => Ok(ReferenceKind::Virtual),
        _ => Err(ConvertError::UnknownKind(code)),
    }
}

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

fn write_view(view: &ViewSet, out: &mut [msgs::IdBearing; MAX_FEATURES]) -> u32 {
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

// ---------------------------------------------------------------------------------------------
// VelocityCommand, Odometry, GroundTruthPose

/// A command into a `VelocityCommand` (`header.seq` = `command.frame_seq`).
pub fn command_to_msg(command: &VelocityCommand, header: Header, out: &mut msgs::VelocityCommand) {
    out.header = Header {
        seq: command.frame_seq,
        ..header
    };
    out.v_mps = command.v;
    out.w_radps = command.w;
}

/// A `VelocityCommand` back into the plant's input (`frame_seq` = `header.seq`).
pub fn command_from_msg(msg: &msgs::VelocityCommand) -> VelocityCommand {
    VelocityCommand {
        frame_seq: msg.header.seq,
        v: msg.v_mps,
        w: msg.w_radps,
    }
}

/// An odometry reading into an `Odometry` message.
pub fn odometry_to_msg(reading: &OdometryReading, header: Header, out: &mut msgs::Odometry) {
    out.header = header;
    out.distance_m = reading.distance_m;
    out.v_mps = reading.v_mps;
    out.w_radps = reading.w_radps;
}

/// An `Odometry` message back into a reading.
pub fn odometry_from_msg(msg: &msgs::Odometry) -> OdometryReading {
    OdometryReading {
        distance_m: msg.distance_m,
        v_mps: msg.v_mps,
        w_radps: msg.w_radps,
    }
}

/// The plant's true pose, and the command it applies from then on, into a `GroundTruthPose`.
pub fn pose_to_msg(
    pose: &PlanarPose,
    applied: &VelocityCommand,
    header: Header,
    out: &mut msgs::GroundTruthPose,
) {
    out.header = header;
    out.x_m = pose.x;
    out.y_m = pose.y;
    out.phi_rad = pose.phi;
    out.v_mps = applied.v;
    out.w_radps = applied.w;
}

/// A `GroundTruthPose` back into a pose.
pub fn pose_from_msg(msg: &msgs::GroundTruthPose) -> PlanarPose {
    PlanarPose::new(msg.x_m, msg.y_m, msg.phi_rad)
}

// ---------------------------------------------------------------------------------------------
// Telemetry

/// The [`phase`] code of a step phase.
pub const fn phase_code(p: StepPhase) -> u32 {
    match p {
        StepPhase::InitialMove => phase::INITIAL_MOVE,
        StepPhase::VirtualTarget => phase::VIRTUAL_TARGET,
        StepPhase::Rotate => phase::ROTATE,
        StepPhase::Track => phase::TRACK,
        StepPhase::Hold => phase::HOLD,
        StepPhase::Skipped => phase::SKIPPED,
        StepPhase::ApproachGo => phase::APPROACH_GO,
        StepPhase::ApproachTurn => phase::APPROACH_TURN,
    }
}

/// The step phase of a [`phase`] code.
pub const fn phase_from_code(code: u32) -> Result<StepPhase, ConvertError> {
    match code {
        phase::INITIAL_MOVE => Ok(StepPhase::InitialMove),
        phase::VIRTUAL_TARGET => Ok(StepPhase::VirtualTarget),
        phase::ROTATE => Ok(StepPhase::Rotate),
        phase::TRACK => Ok(StepPhase::Track),
        phase::HOLD => Ok(StepPhase::Hold),
        phase::SKIPPED => Ok(StepPhase::Skipped),
        phase::APPROACH_GO => Ok(StepPhase::ApproachGo),
        phase::APPROACH_TURN => Ok(StepPhase::ApproachTurn),
        _ => Err(ConvertError::UnknownPhase(code)),
    }
}

/// Control's telemetry and phase of one step into a `Telemetry` message.
pub fn telemetry_to_msg(
    telemetry: &Telemetry,
    step_phase: StepPhase,
    header: Header,
    out: &mut msgs::Telemetry,
) {
    out.header = header;
    out.t_s = telemetry.t_s;
    out.xi1 = telemetry.xi1;
    out.xi2 = telemetry.xi2;
    out.xi1d = telemetry.xi1d;
    out.xi2d = telemetry.xi2d;
    out.psi_rad = telemetry.psi;
    out.features_used = count_u32(telemetry.features_used);
    out.phase = phase_code(step_phase);
}

/// A `Telemetry` message back into control's telemetry and phase; an unknown phase code is an
/// error.
pub fn telemetry_from_msg(msg: &msgs::Telemetry) -> Result<(Telemetry, StepPhase), ConvertError> {
    let step_phase = phase_from_code(msg.phase)?;
    Ok((
        Telemetry {
            t_s: msg.t_s,
            xi1: msg.xi1,
            xi2: msg.xi2,
            xi1d: msg.xi1d,
            xi2d: msg.xi2d,
            psi: msg.psi_rad,
            features_used: msg.features_used as usize,
        },
        step_phase,
    ))
}

// ---------------------------------------------------------------------------------------------
// RunFailure

/// Why a stage ended a multi-process run, as the launcher reads it back from a `RunFailure`.
#[derive(Clone, Debug, PartialEq)]
pub enum ReportedEnd {
    /// The run ended early (not converged; in process the same [`Failure`]).
    Failed(Failure),
    /// The run could not start (in process the same [`RunError`]).
    CannotStart(RunError),
    /// The plant's lockstep watchdog: no command for frame `frame_seq` within `timeout_s`.
    Stalled { frame_seq: u64, timeout_s: f64 },
    /// A kind code this version does not know, with the publisher's text.
    Unknown { kind: u32, text: String },
}

/// A run failure into a `RunFailure` message (`header.seq` = the failure's frame when it names
/// one). The text is the failure's sentence (cut to the capacity).
pub fn failure_to_msg(failure: &Failure, header: Header, out: &mut msgs::RunFailure) {
    out.header = header;
    out.got = 0;
    out.need = 0;
    out.value = 0.0;
    match *failure {
        Failure::FeaturesLost {
            frame_seq,
            got,
            need,
        } => {
            out.header.seq = frame_seq;
            out.kind = failure_kind::FEATURES_LOST;
            out.got = count_u32(got);
            out.need = count_u32(need);
        }
        Failure::HeadingLimit { frame_seq, phi_deg } => {
            out.header.seq = frame_seq;
            out.kind = failure_kind::HEADING_LIMIT;
            out.value = phi_deg;
        }
        Failure::Estimation(_) => out.kind = failure_kind::ESTIMATION,
        Failure::Control(_) => out.kind = failure_kind::CONTROL,
    }
    out.set_text(&failure.to_string());
}

/// "The scenario is impossible" into a `RunFailure` (kind `TOO_FEW_VISIBLE`).
pub fn too_few_visible_to_msg(got: usize, need: usize, header: Header, out: &mut msgs::RunFailure) {
    out.header = header;
    out.kind = failure_kind::TOO_FEW_VISIBLE;
    out.got = count_u32(got);
    out.need = count_u32(need);
    out.value = 0.0;
    out.set_text(&RunError::TooFewVisible { got, need }.to_string());
}

/// The plant's lockstep watchdog into a `RunFailure` (kind `STALLED`).
pub fn stalled_to_msg(frame_seq: u64, timeout_s: f64, header: Header, out: &mut msgs::RunFailure) {
    out.header = Header {
        seq: frame_seq,
        ..header
    };
    out.kind = failure_kind::STALLED;
    out.got = 0;
    out.need = 0;
    out.value = timeout_s;
    out.set_text(&format!(
        "no command for frame {frame_seq} reached the plant within {timeout_s} s"
    ));
}

/// A `RunFailure` back into what ended the run. Estimation and control failures keep the
/// publisher's sentence.
pub fn failure_from_msg(msg: &msgs::RunFailure) -> ReportedEnd {
    let frame_seq = msg.header.seq;
    match msg.kind {
        failure_kind::FEATURES_LOST => ReportedEnd::Failed(Failure::FeaturesLost {
            frame_seq,
            got: msg.got as usize,
            need: msg.need as usize,
        }),
        failure_kind::HEADING_LIMIT => ReportedEnd::Failed(Failure::HeadingLimit {
            frame_seq,
            phi_deg: msg.value,
        }),
        failure_kind::ESTIMATION => ReportedEnd::Failed(Failure::Estimation(strip(
            msg.text(),
            "estimation failed: ",
        ))),
        failure_kind::CONTROL => {
            ReportedEnd::Failed(Failure::Control(strip(msg.text(), "control failed: ")))
        }
        failure_kind::TOO_FEW_VISIBLE => ReportedEnd::CannotStart(RunError::TooFewVisible {
            got: msg.got as usize,
            need: msg.need as usize,
        }),
        failure_kind::STALLED => ReportedEnd::Stalled {
            frame_seq,
            timeout_s: msg.value,
        },
        kind => ReportedEnd::Unknown {
            kind,
            text: msg.text(),
        },
    }
}

/// The inner sentence of `Failure::Estimation` / `Failure::Control`, whose `Display` adds a
/// prefix.
fn strip(text: String, prefix: &str) -> String {
    match text.strip_prefix(prefix) {
        Some(rest) => rest.to_string(),
        None => text,
    }
}

/// Where a `GroundTruthPose` puts the robot at `at_ns` (CLOCK_MONOTONIC): its pose at
/// `header.capture_ns` moved on with the command it carries (exact for a unicycle whose
/// command stays constant in between). Earlier instants return the pose itself.
pub fn pose_at(msg: &msgs::GroundTruthPose, at_ns: u64) -> PlanarPose {
    let dt = at_ns.saturating_sub(msg.header.capture_ns) as f64 * 1e-9;
    trifocal_pipeline::plant::integrate(pose_from_msg(msg), msg.v_mps, msg.w_radps, dt)
}
