//! The message contract of the multi-process pipeline: every sample exchanged between the
//! camera, tensor, control and plant processes, their iceoryx2 service names and settings, which
//! built-in process uses which topic, and the contract version. `docs/CONTRACT.md` is the prose
//! form of this crate.
//!
//! One module per message group: [`header`](mod@header) (the header and its clock),
//! [`features`] (frames and the target view), [`tensor`] (reference views and estimates),
//! [`motion`] (commands, odometry, ground truth), [`telemetry`], [`run`] (start order and
//! failures), [`checkpoint`] (control's state, for a restart), [`image`](mod@image) (pixels: a byte slice with an [`ImageHeader`]); [`topics`] holds the table of topics and their settings, [`ports`] the table of
//! who publishes and subscribes what. Everything is re-exported at the crate root.
//!
//! Every message is a fixed-capacity `#[repr(C)]` struct of scalars and plain arrays with
//! explicit `_pad` fields: no implicit padding (checked at compile time by
//! [`PlainOldDataWithoutPadding`]), 8-byte alignment, and a size asserted at compile time (in
//! the table of [`topics`]), so the same layout can be declared in C or C++ and published by a
//! process not written in Rust. All-zero
//! bytes are a valid value of every message ([`Zeroable`]), so a loaned sample can be zeroed in
//! place and then filled ([`Message::zero_in_place`]) without building 12-16 KiB on the stack.
//!
//! Dependencies: only iceoryx2's two small crates that define `ZeroCopySend` and its derive macro
//! (`iceoryx2-bb-elementary-traits`, `iceoryx2-bb-derive-macros`) and `libc` for the clock, so a
//! crate can use these types without linking iceoryx2. The traits are the very ones
//! `iceoryx2::prelude` re-exports (cargo unifies the 0.10.x versions), so these types are
//! accepted as iceoryx2 payloads as is.

pub use iceoryx2_bb_derive_macros::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};
pub use iceoryx2_bb_elementary_traits::plain_old_data_without_padding::PlainOldDataWithoutPadding;
pub use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
pub use iceoryx2_bb_elementary_traits::zeroable::Zeroable;

/// Version of this contract. Bumped (with every `type_name` suffix `/vN`) on any change of a
/// layout or of the meaning of a field.
pub const CONTRACT_VERSION: u32 = 2;

/// Most features a frame or a view carries.
pub const MAX_FEATURES: usize = 256;

pub mod checkpoint;
pub mod features;
pub mod header;
pub mod image;
pub mod motion;
pub mod ports;
pub mod run;
pub mod telemetry;
pub mod tensor;
pub mod topics;

pub use checkpoint::*;
pub use features::*;
pub use header::*;
pub use image::{IMAGE_TOPICS, ImageHeader, ImageHeaderError};
pub use motion::*;
pub use run::*;
pub use telemetry::*;
pub use tensor::*;
pub use topics::*;

#[cfg(test)]
mod tests;
