//! `RunFailure`: why a stage ended the run.

use trifocal_msgs::{self as msgs, Header, failure_kind, source};
use trifocal_pipeline::runner::{Failure, RunError};

use super::count_u32;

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
        Failure::Camera(_) => out.kind = failure_kind::CAMERA,
        // The launcher's own verdict, never a stage's: sent at all, it reads back as a control
        // failure with the same sentence.
        Failure::Aborted(_) => out.kind = failure_kind::CONTROL,
        // The stage in the header's source, the frame in its seq, the value in the text: the
        // sentence is rebuilt from the three.
        Failure::NonFinite {
            ref stage,
            frame_seq,
            ref what,
        }
        | Failure::OutOfLimits {
            ref stage,
            frame_seq,
            ref what,
        } => {
            out.header.seq = frame_seq;
            out.header.source = stage_source(stage);
            out.kind = match failure {
                Failure::NonFinite { .. } => failure_kind::NON_FINITE,
                _ => failure_kind::OUT_OF_LIMITS,
            };
            out.set_text(what);
            return;
        }
    }
    out.set_text(&failure.to_string());
}

/// The stage names of `runner::STAGES` (and the tracker) as header sources, and back.
const STAGE_SOURCES: [(&str, u32); 5] = [
    ("camera", source::SYNTHETIC_CAMERA),
    ("tensor", source::TENSOR),
    ("control", source::CONTROL),
    ("plant", source::PLANT),
    ("tracker", source::TRACKER),
];

fn stage_source(stage: &str) -> u32 {
    STAGE_SOURCES
        .iter()
        .find(|(name, _)| *name == stage)
        .map_or(source::UNKNOWN, |(_, s)| *s)
}

fn source_stage(code: u32) -> String {
    STAGE_SOURCES
        .iter()
        .find(|(_, s)| *s == code)
        .map_or_else(|| format!("source {code}"), |(name, _)| (*name).to_owned())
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

/// "The camera cannot start" (the tracker's teach or frame 0) into a `RunFailure` (kind
/// `CAMERA_START`).
pub fn camera_start_to_msg(reason: &str, header: Header, out: &mut msgs::RunFailure) {
    out.header = header;
    out.kind = failure_kind::CAMERA_START;
    out.got = 0;
    out.need = 0;
    out.value = 0.0;
    out.set_text(&RunError::CameraStart(reason.to_owned()).to_string());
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
        failure_kind::CAMERA => {
            ReportedEnd::Failed(Failure::Camera(strip(msg.text(), "camera failed: ")))
        }
        failure_kind::CAMERA_START => ReportedEnd::CannotStart(RunError::CameraStart(strip(
            msg.text(),
            "the camera cannot start: ",
        ))),
        failure_kind::TOO_FEW_VISIBLE => ReportedEnd::CannotStart(RunError::TooFewVisible {
            got: msg.got as usize,
            need: msg.need as usize,
        }),
        failure_kind::NON_FINITE => ReportedEnd::Failed(Failure::NonFinite {
            stage: source_stage(msg.header.source),
            frame_seq,
            what: msg.text(),
        }),
        failure_kind::OUT_OF_LIMITS => ReportedEnd::Failed(Failure::OutOfLimits {
            stage: source_stage(msg.header.source),
            frame_seq,
            what: msg.text(),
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

/// The inner sentence of `Failure::Estimation` / `Control` / `Camera`, whose `Display` adds a
/// prefix.
fn strip(text: String, prefix: &str) -> String {
    match text.strip_prefix(prefix) {
        Some(rest) => rest.to_string(),
        None => text,
    }
}
