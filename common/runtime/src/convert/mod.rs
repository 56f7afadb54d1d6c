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
//! Headers: `*_to_msg` writes the given [`Header`](trifocal_msgs::Header) as is, except that `seq` is taken from the
//! plain value when it carries one (`FeatureFrame::seq`, `VelocityCommand::frame_seq`,
//! `TensorOutput::frame_seq`). `publish_ns` is left to `Header::stamp_publish` just before send.
//!
//! Unused tails of the fixed arrays (`[len..]`) are zeroed, as the contract asks, and so are
//! `_pad` fields.
//!
//! One module per message group, as in `trifocal_msgs`; everything is re-exported here. The
//! enum <-> code tables are written once each (`wire_codes!`), both directions from one list.

use trifocal_geometry::tensor::Element;
use trifocal_msgs as msgs;
use trifocal_pipeline::frame as pipeline;

mod checkpoint;
mod features;
mod image;
mod motion;
mod run;
mod telemetry;
mod tensor;

pub use checkpoint::*;
pub use features::*;
pub use image::*;
pub use motion::*;
pub use run::*;
pub use telemetry::*;
pub use tensor::*;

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
    /// A [`msgs::reference_kind`] code this version does not know.
    #[error("unknown reference kind code {0}")]
    UnknownKind(u32),
    /// A [`msgs::normaliser`] code this version does not know.
    #[error("unknown normaliser code {0}")]
    UnknownNormaliser(u32),
    /// A normaliser element the contract has no code for (only T313 and T323 have one).
    #[error("the normaliser {0} has no code in the contract (only T313 and T323)")]
    UnsupportedNormaliser(Element),
    /// A [`msgs::phase`] code this version does not know.
    #[error("unknown phase code {0}")]
    UnknownPhase(u32),
    /// A [`msgs::checkpoint_stage`] code this version does not know.
    #[error("unknown checkpoint stage code {0}")]
    UnknownCheckpointStage(u32),
    /// A controller state of another length than this version's.
    #[error("a controller state of {len} words, {expected} expected (another version?)")]
    ControllerState { len: usize, expected: usize },
}

/// Both directions of the table between a plain enum of unit variants and its wire codes:
/// `to(variant) -> code` and `from(code) -> Result<variant, unknown(code)>`.
macro_rules! wire_codes {
    ($(#[$to_doc:meta])* $to:ident, $(#[$from_doc:meta])* $from:ident, $ty:ty, $unknown:expr,
     { $($variant:path = $code:path),* $(,)? }) => {
        $(#[$to_doc])*
        pub const fn $to(value: $ty) -> u32 {
            match value {
                $($variant => $code,)*
            }
        }

        $(#[$from_doc])*
        pub const fn $from(code: u32) -> Result<$ty, $crate::convert::ConvertError> {
            match code {
                $($code => Ok($variant),)*
                _ => Err($unknown(code)),
            }
        }
    };
}
use wire_codes;

pub(crate) fn count_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

pub(crate) fn check_len(field: &'static str, len: u32) -> Result<usize, ConvertError> {
    if len as usize > MAX_FEATURES {
        Err(ConvertError::LenTooLarge { field, len })
    } else {
        Ok(len as usize)
    }
}
