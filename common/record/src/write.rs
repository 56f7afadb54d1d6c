//! The writer the recorder uses: one channel per topic, each message as it came (log time =
//! its publish stamp on the wall clock), zstd chunks, and what was written per topic.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::Metadata;
use mcap::{Compression, WriteOptions, Writer};
use trifocal_msgs::{Header, ImageHeader, Message, Topic};

use crate::schema::{self, MESSAGE_ENCODING, SCHEMA_ENCODING};
use crate::{RUN_METADATA, TopicCount, WRITTEN_METADATA};

/// Why a recording cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("cannot create {}: {source}", path.display())]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("writing {}: {source}", path.display())]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{0} is not a topic of this recording")]
    UnknownTopic(&'static str),
}

/// Chunks of 4 MiB: a chunk is compressed in one go, and the recorder must drain its queues
/// between chunks; big enough that zstd finds the zeros of the fixed-capacity arrays.
const CHUNK_BYTES: u64 = 4 << 20;

/// An MCAP file being written.
pub struct McapWriter {
    path: PathBuf,
    writer: Writer<BufWriter<File>>,
    /// Per topic (by short name): its channel and what was written on it.
    channels: BTreeMap<&'static str, (u16, TopicCount)>,
    /// Wall clock minus CLOCK_MONOTONIC, ns: the stamps are monotonic, viewers show dates.
    wall_offset_ns: i128,
    scratch: Vec<u8>,
}

impl McapWriter {
    /// Creates `path` with a channel for each of `topics` and the run's metadata (e.g. the
    /// scenario), written first so that a truncated file still has it.
    pub fn create(
        path: &Path,
        topics: &[Topic],
        run: &BTreeMap<String, String>,
    ) -> Result<Self, WriteError> {
        let file = File::create(path).map_err(|source| WriteError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let mcap_err = |source| WriteError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        let options = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .profile("ros2")
            .library(concat!("trifocal-record ", env!("CARGO_PKG_VERSION")))
            // Compress in the recorder's own thread: worker threads would compete with the
            // pipeline for the machine's cores.
            .compression_threads(0)
            // zstd level 1: a third of the default's time per chunk for a few per cent more
            // bytes (the fixed-capacity arrays' zeros compress at any level).
            .compression_level(1);
        let mut writer = options.create(BufWriter::new(file)).map_err(mcap_err)?;
        let mut channels = BTreeMap::new();
        for &topic in topics {
            let s = schema::schema(topic);
            let schema_id = writer
                .add_schema(s.name, SCHEMA_ENCODING, s.text.as_bytes())
                .map_err(mcap_err)?;
            let metadata = BTreeMap::from([
                ("iceoryx2_service".to_string(), topic.service.to_string()),
                (
                    "layout".to_string(),
                    "the contract's #[repr(C)] message (docs/CONTRACT.md) after the CDR header"
                        .to_string(),
                ),
            ]);
            let id = writer
                .add_channel(
                    schema_id,
                    &schema::channel_topic(topic),
                    MESSAGE_ENCODING,
                    &metadata,
                )
                .map_err(mcap_err)?;
            channels.insert(topic.name, (id, TopicCount::default()));
        }
        writer
            .write_metadata(&Metadata {
                name: RUN_METADATA.to_string(),
                metadata: run.clone(),
            })
            .map_err(mcap_err)?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            channels,
            wall_offset_ns: wall_offset_ns(),
            scratch: Vec::with_capacity(1 << 16),
        })
    }

    fn mcap_err(&self) -> impl FnOnce(mcap::McapError) -> WriteError + '_ {
        |source| WriteError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Monotonic ns as wall-clock ns since the Unix epoch.
    fn wall_ns(&self, monotonic_ns: u64) -> u64 {
        (monotonic_ns as i128 + self.wall_offset_ns).clamp(0, u64::MAX as i128) as u64
    }

    /// Writes `data` (CDR) on `topic`'s channel, stamped with the header's publish time (its
    /// capture time when a foreign publisher left `publish_ns` at 0).
    fn put(&mut self, topic: Topic, header: &Header, data: &[u8]) -> Result<(), WriteError> {
        let (id, count) = self
            .channels
            .get_mut(topic.name)
            .ok_or(WriteError::UnknownTopic(topic.name))?;
        let id = *id;
        count.add(header.seq, data.len() as u64);
        let stamp = if header.publish_ns != 0 {
            header.publish_ns
        } else {
            header.capture_ns
        };
        let time = self.wall_ns(stamp);
        let record = mcap::records::MessageHeader {
            channel_id: id,
            // MCAP's sequence is 32 bits: the frame number, wrapped (the header has it whole).
            sequence: header.seq as u32,
            log_time: time,
            publish_time: time,
        };
        let written = self.writer.write_to_known_channel(&record, data);
        written.map_err(self.mcap_err())
    }

    /// Writes the scratch buffer (what the caller just encoded into it) on `topic`.
    fn put_scratch(&mut self, topic: Topic, header: &Header) -> Result<(), WriteError> {
        let scratch = std::mem::take(&mut self.scratch);
        let written = self.put(topic, header, &scratch);
        self.scratch = scratch;
        written
    }

    /// One message.
    pub fn write<M: Message>(&mut self, m: &M) -> Result<(), WriteError> {
        schema::encode(m, &mut self.scratch);
        self.put_scratch(M::TOPIC, m.header())
    }

    /// One message of `topic` already encoded ([`schema::encode`], e.g. by the thread that
    /// copied it out of shared memory), with its header.
    pub fn write_encoded(
        &mut self,
        topic: Topic,
        header: &Header,
        cdr: &[u8],
    ) -> Result<(), WriteError> {
        self.put(topic, header, cdr)
    }

    /// One image of an image topic, as `sensor_msgs/msg/Image` stamped with its capture.
    pub fn write_image(
        &mut self,
        topic: Topic,
        header: &ImageHeader,
        pixels: &[u8],
    ) -> Result<(), WriteError> {
        let stamp = self.wall_ns(header.header.capture_ns);
        schema::encode_image(
            stamp,
            header.width,
            header.height,
            header.stride,
            pixels,
            &mut self.scratch,
        );
        self.put_scratch(topic, &header.header)
    }

    /// What was written so far, per topic.
    pub fn counts(&self) -> BTreeMap<&'static str, TopicCount> {
        self.channels.iter().map(|(k, (_, c))| (*k, *c)).collect()
    }

    /// Writes the counts as metadata, the summary and the footer.
    pub fn finish(mut self) -> Result<BTreeMap<&'static str, TopicCount>, WriteError> {
        let counts = self.counts();
        let metadata = counts
            .iter()
            .map(|(k, c)| (k.to_string(), c.messages.to_string()))
            .collect();
        self.writer
            .write_metadata(&Metadata {
                name: WRITTEN_METADATA.to_string(),
                metadata,
            })
            .map_err(|source| WriteError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        self.writer.finish().map_err(|source| WriteError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        Ok(counts)
    }
}

/// CLOCK_REALTIME - CLOCK_MONOTONIC now, ns.
fn wall_offset_ns() -> i128 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    wall - trifocal_msgs::monotonic_ns() as i128
}
