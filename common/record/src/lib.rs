//! A run's messages as one MCAP file (`run.mcap`), the log format of ROS 2's rosbag2 and of
//! Foxglove: [`schema`] says how each message of the contract is written so that generic tools
//! decode it (ROS 2 definitions, CDR: the shared-memory bytes unchanged), [`write`] is what
//! the recorder service writes with ([`background`]: on a thread of its own), [`read`] what
//! `replay` and `info` read with. No IPC here:
//! the recorder binary wires this to the topics.

pub mod background;
pub mod read;
pub mod schema;
pub mod write;

pub use background::{BackgroundWriter, WriterStopped};
pub use read::{ChannelSummary, Payload, ReadError, Recorded, RunLog};
pub use write::{McapWriter, WriteError};

/// The metadata record written first: what run this is (the scenario, the mode, versions).
pub const RUN_METADATA: &str = "trifocal_servo.run";
/// The metadata record written last: messages written per topic.
pub const WRITTEN_METADATA: &str = "trifocal_servo.written";

/// What was written on one topic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TopicCount {
    pub messages: u64,
    /// Message bytes (uncompressed).
    pub bytes: u64,
    pub first_seq: Option<u64>,
    pub last_seq: Option<u64>,
}

impl TopicCount {
    fn add(&mut self, seq: u64, bytes: u64) {
        self.messages += 1;
        self.bytes += bytes;
        self.first_seq.get_or_insert(seq);
        self.last_seq = Some(seq);
    }
}
