//! The topics of the contract: one table gives each message its topic name and the settings
//! every participant opens it with, and from it come the publish-subscribe service names
//! ([`topic`]), their event services ([`event`]: the topic's name + `/event`), the [`Message`]
//! impls and [`ALL_TOPICS`].

use core::fmt::Debug;
use core::mem::{MaybeUninit, align_of, size_of};

use crate::{
    ControlCheckpoint, FeatureFrame, GroundTruthPose, Header, Odometry, PlainOldDataWithoutPadding,
    ReferenceViews, RunControl, RunFailure, TargetView, Telemetry, TensorEstimate, VelocityCommand,
    ZeroCopySend, Zeroable,
};

/// An iceoryx2 service of the contract: its names and the settings every participant must use
/// (`open_or_create` with other values fails or creates a service others cannot open).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Topic {
    /// Short name, as a scenario's `publishes` / `subscribes` lists write it (`feature_frame`).
    pub name: &'static str,
    /// Publish-subscribe service name (`trifocal_servo/feature_frame`).
    pub service: &'static str,
    /// Event service name the publisher notifies after each send (the service name +
    /// `/event`).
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

impl Topic {
    /// The topic of a short name (`feature_frame`, `image`), if the contract has it.
    pub fn by_name(name: &str) -> Option<Topic> {
        every_topic().find(|t| t.name == name)
    }
}

/// Every topic of the contract: the messages' ([`ALL_TOPICS`]), then the images'
/// ([`crate::IMAGE_TOPICS`]).
pub fn every_topic() -> impl Iterator<Item = Topic> + Clone {
    ALL_TOPICS.into_iter().chain(crate::IMAGE_TOPICS)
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

    /// The message whose raw bytes these are (what [`Message::as_bytes`] gave, e.g. from a
    /// recording); `None` when the length is not the message's size.
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != size_of::<Self>() {
            return None;
        }
        let mut m = Self::zeroed();
        // SAFETY: the sizes are equal, the regions cannot overlap, and every bit pattern is a
        // valid value of a message: its fields are integers, floats and arrays of them (no
        // bool, enum, reference or padding: `PlainOldDataWithoutPadding`).
        unsafe {
            core::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                (&mut m as *mut Self).cast::<u8>(),
                size_of::<Self>(),
            );
        }
        Some(m)
    }

    /// The raw bytes of the message (no padding, so every byte is initialised).
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: `PlainOldDataWithoutPadding`: no padding bytes, so all bytes are initialised.
        unsafe {
            core::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>())
        }
    }
}

/// Largest buffer of the small per-frame topics (commands, poses, telemetry, estimates,
/// odometry): a recorder that is descheduled for a while loses nothing, however fast a lockstep
/// run goes. Consumers on the control path ask for a few samples only (`buffer_size`).
pub const RECORDER_BUFFER: usize = 1024;

/// The feature frames' buffer (12 KiB samples: the publisher's shared memory holds this many
/// per subscriber): 64 frames of slack for a recorder descheduled while a lockstep run goes on.
pub const FRAME_RECORDER_BUFFER: usize = 64;

/// The table: `Type: CONST = "name", settings, size in bytes`.
macro_rules! topics {
    ($($ty:ident: $konst:ident = $name:literal, history: $h:expr, buffer: $b:expr,
       publishers: $p:expr, subscribers: $s:expr, size: $size:expr;)*) => {
        /// Publish-subscribe service names, one per message: `trifocal_servo/<name>`.
        pub mod topic {
            $(pub const $konst: &str = concat!("trifocal_servo/", $name);)*
        }

        /// Event service names (wake-ups), one per topic: the topic's name + `/event`. The
        /// publisher notifies with [`event_id::SENT`](super::event_id::SENT) after each send;
        /// a subscriber that wants to be woken waits on a listener.
        pub mod event {
            $(pub const $konst: &str = concat!("trifocal_servo/", $name, "/event");)*
        }

        $(
            impl Message for $ty {
                const TYPE_NAME: &'static str = concat!("trifocal_servo/", stringify!($ty), "/v2");
                const TOPIC: Topic = Topic {
                    name: $name,
                    service: topic::$konst,
                    event: event::$konst,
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
        )*

        /// Every message topic of the contract (a fixed-size payload), in the order of the
        /// table (CONTRACT.md's order); the image topics are [`crate::IMAGE_TOPICS`].
        pub const ALL_TOPICS: [Topic; [$($name),*].len()] = [$(<$ty as Message>::TOPIC),*];
    };
}

// Max subscribers leave room for tools (a recorder, `iox2` probes, a second camera test).
topics! {
    FeatureFrame: FEATURE_FRAME = "feature_frame",
        history: 0, buffer: FRAME_RECORDER_BUFFER, publishers: 1, subscribers: 8, size: 12_336;
    TargetView: TARGET_VIEW = "target_view",
        history: 1, buffer: 1, publishers: 1, subscribers: 8, size: 12_328;
    // Two publishers: control, and the launcher handing the latest set to a restarted tensor
    // service.
    ReferenceViews: REFERENCE_VIEWS = "reference_views",
        history: 1, buffer: 4, publishers: 2, subscribers: 8, size: 16_472;
    TensorEstimate: TENSOR_ESTIMATE = "tensor_estimate",
        history: 0, buffer: RECORDER_BUFFER, publishers: 1, subscribers: 8, size: 296;
    VelocityCommand: VELOCITY_COMMAND = "velocity_command",
        history: 0, buffer: RECORDER_BUFFER, publishers: 1, subscribers: 8, size: 48;
    Odometry: ODOMETRY = "odometry",
        history: 0, buffer: RECORDER_BUFFER, publishers: 1, subscribers: 8, size: 64;
    GroundTruthPose: GROUND_TRUTH_POSE = "ground_truth_pose",
        history: 0, buffer: RECORDER_BUFFER, publishers: 1, subscribers: 8, size: 72;
    Telemetry: TELEMETRY = "telemetry",
        history: 0, buffer: RECORDER_BUFFER, publishers: 1, subscribers: 8, size: 88;
    RunControl: RUN_CONTROL = "run_control",
        history: 1, buffer: 1, publishers: 1, subscribers: 8, size: 40;
    RunFailure: RUN_FAILURE = "run_failure",
        history: 0, buffer: 8, publishers: 8, subscribers: 8, size: 312;
    // Two publishers: control, and the launcher handing the latest one to a restarted control.
    // No history: a publisher's history dies with its process, so the launcher keeps the copy.
    ControlCheckpoint: CONTROL_CHECKPOINT = "control_checkpoint",
        history: 0, buffer: FRAME_RECORDER_BUFFER, publishers: 2, subscribers: 8, size: 8_856;
}
