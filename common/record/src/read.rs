//! Reading a recording back: every message of the contract decoded, in file order, with what
//! the file says about itself (channels, counts, time span, the run's metadata) and, for a file
//! cut short or damaged, where and why reading stopped (the messages before are kept).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::read::{LinearReader, MessageStream, Options};
use mcap::records::Record;
use trifocal_msgs::{
    self as msgs, ControlCheckpoint, FeatureFrame, GroundTruthPose, Message, Odometry,
    ReferenceViews, RunControl, RunFailure, TargetView, Telemetry, TensorEstimate, Topic,
    VelocityCommand,
};

use crate::schema::{self, DecodeError, MESSAGE_ENCODING};

/// Why a file cannot be read as a recording at all.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{} is not an MCAP file (it does not start with the MCAP magic bytes)", path.display())]
    NotMcap { path: PathBuf },
    /// Another contract's messages (their layouts differ): the build that recorded it reads it.
    #[error(
        "{} was recorded with message contract version {recorded}; this build reads version \
         {reads} (docs/CONTRACT.md): read it with the build that recorded it",
        path.display()
    )]
    ContractVersion {
        path: PathBuf,
        recorded: String,
        reads: u32,
    },
    #[error("{}: the message {sequence} on {topic} is not a {name}: {source}", path.display())]
    Malformed {
        path: PathBuf,
        topic: String,
        sequence: u32,
        name: &'static str,
        source: DecodeError,
    },
}

/// A message of the contract as recorded.
#[derive(Clone, Debug, PartialEq)]
pub enum Payload {
    FeatureFrame(Box<FeatureFrame>),
    TargetView(Box<TargetView>),
    ReferenceViews(Box<ReferenceViews>),
    TensorEstimate(Box<TensorEstimate>),
    VelocityCommand(VelocityCommand),
    Odometry(Odometry),
    GroundTruthPose(GroundTruthPose),
    Telemetry(Telemetry),
    RunControl(RunControl),
    RunFailure(Box<RunFailure>),
    ControlCheckpoint(Box<ControlCheckpoint>),
}

impl Payload {
    /// Its topic.
    pub fn topic(&self) -> Topic {
        match self {
            Payload::FeatureFrame(_) => FeatureFrame::TOPIC,
            Payload::TargetView(_) => TargetView::TOPIC,
            Payload::ReferenceViews(_) => ReferenceViews::TOPIC,
            Payload::TensorEstimate(_) => TensorEstimate::TOPIC,
            Payload::VelocityCommand(_) => VelocityCommand::TOPIC,
            Payload::Odometry(_) => Odometry::TOPIC,
            Payload::GroundTruthPose(_) => GroundTruthPose::TOPIC,
            Payload::Telemetry(_) => Telemetry::TOPIC,
            Payload::RunControl(_) => RunControl::TOPIC,
            Payload::RunFailure(_) => RunFailure::TOPIC,
            Payload::ControlCheckpoint(_) => ControlCheckpoint::TOPIC,
        }
    }

    /// Its header.
    pub fn header(&self) -> &msgs::Header {
        match self {
            Payload::FeatureFrame(m) => m.header(),
            Payload::TargetView(m) => m.header(),
            Payload::ReferenceViews(m) => m.header(),
            Payload::TensorEstimate(m) => m.header(),
            Payload::VelocityCommand(m) => m.header(),
            Payload::Odometry(m) => m.header(),
            Payload::GroundTruthPose(m) => m.header(),
            Payload::Telemetry(m) => m.header(),
            Payload::RunControl(m) => m.header(),
            Payload::RunFailure(m) => m.header(),
            Payload::ControlCheckpoint(m) => m.header(),
        }
    }

    /// Its bytes (the shared-memory sample).
    pub fn as_bytes(&self) -> &[u8] {
        match self {
            Payload::FeatureFrame(m) => m.as_bytes(),
            Payload::TargetView(m) => m.as_bytes(),
            Payload::ReferenceViews(m) => m.as_bytes(),
            Payload::TensorEstimate(m) => m.as_bytes(),
            Payload::VelocityCommand(m) => m.as_bytes(),
            Payload::Odometry(m) => m.as_bytes(),
            Payload::GroundTruthPose(m) => m.as_bytes(),
            Payload::Telemetry(m) => m.as_bytes(),
            Payload::RunControl(m) => m.as_bytes(),
            Payload::RunFailure(m) => m.as_bytes(),
            Payload::ControlCheckpoint(m) => m.as_bytes(),
        }
    }

    fn decode(topic: Topic, data: &[u8]) -> Option<Result<Payload, (&'static str, DecodeError)>> {
        fn d<M: Message>(data: &[u8]) -> Result<M, (&'static str, DecodeError)> {
            schema::decode::<M>(data).map_err(|e| (M::TOPIC.name, e))
        }
        fn is<M: Message>(topic: Topic) -> bool {
            topic == M::TOPIC
        }
        Some(match topic {
            t if is::<FeatureFrame>(t) => d(data).map(|m| Payload::FeatureFrame(Box::new(m))),
            t if is::<TargetView>(t) => d(data).map(|m| Payload::TargetView(Box::new(m))),
            t if is::<ReferenceViews>(t) => d(data).map(|m| Payload::ReferenceViews(Box::new(m))),
            t if is::<TensorEstimate>(t) => d(data).map(|m| Payload::TensorEstimate(Box::new(m))),
            t if is::<VelocityCommand>(t) => d(data).map(Payload::VelocityCommand),
            t if is::<Odometry>(t) => d(data).map(Payload::Odometry),
            t if is::<GroundTruthPose>(t) => d(data).map(Payload::GroundTruthPose),
            t if is::<Telemetry>(t) => d(data).map(Payload::Telemetry),
            t if is::<RunControl>(t) => d(data).map(Payload::RunControl),
            t if is::<RunFailure>(t) => d(data).map(|m| Payload::RunFailure(Box::new(m))),
            t if is::<ControlCheckpoint>(t) => {
                d(data).map(|m| Payload::ControlCheckpoint(Box::new(m)))
            }
            _ => return None,
        })
    }
}

/// One recorded message.
#[derive(Clone, Debug, PartialEq)]
pub struct Recorded {
    /// MCAP log time: the publish stamp on the wall clock, ns since the Unix epoch.
    pub log_time_ns: u64,
    pub payload: Payload,
}

/// What the file holds on one channel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ChannelSummary {
    pub topic: String,
    pub schema: String,
    pub messages: u64,
    /// Message bytes (uncompressed).
    pub bytes: u64,
    /// Log times of its first and last message, ns.
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    /// A channel of the contract (decoded into [`RunLog::messages`]; images are counted only).
    pub contract: bool,
}

/// A recording, read.
#[derive(Debug)]
pub struct RunLog {
    pub path: PathBuf,
    /// File size, bytes.
    pub file_bytes: u64,
    /// Per channel, by topic.
    pub channels: BTreeMap<String, ChannelSummary>,
    /// The contract's messages (not images), in file order.
    pub messages: Vec<Recorded>,
    /// The file's metadata records, by name (e.g. [`crate::RUN_METADATA`]).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Why reading stopped before the end of a whole file: it was cut off (a recorder that
    /// was killed, a copy that did not finish) or damaged. Everything before is in `messages`.
    pub damage: Option<String>,
}

impl RunLog {
    /// Reads `path` whole.
    pub fn open(path: &Path) -> Result<RunLog, ReadError> {
        let buf = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        if !buf.starts_with(mcap::MAGIC) {
            return Err(ReadError::NotMcap {
                path: path.to_path_buf(),
            });
        }
        let mut log = RunLog {
            path: path.to_path_buf(),
            file_bytes: buf.len() as u64,
            channels: BTreeMap::new(),
            messages: Vec::new(),
            metadata: BTreeMap::new(),
            damage: None,
        };
        // Metadata records sit between chunks: a linear pass over the top-level records.
        if let Ok(reader) = LinearReader::new_with_options(&buf, Options::IgnoreEndMagic.into()) {
            for record in reader {
                match record {
                    Ok(Record::Metadata(m)) => {
                        log.metadata.insert(m.name, m.metadata);
                    }
                    Ok(_) => {}
                    Err(_) => break, // said below, with the messages
                }
            }
        }
        // Another contract's layouts would fail as malformed at their first message: say why.
        if let Some(recorded) = log
            .metadata
            .get(crate::RUN_METADATA)
            .and_then(|m| m.get("contract_version"))
            && *recorded != msgs::CONTRACT_VERSION.to_string()
        {
            return Err(ReadError::ContractVersion {
                path: path.to_path_buf(),
                recorded: recorded.clone(),
                reads: msgs::CONTRACT_VERSION,
            });
        }
        // A whole file ends with the magic; without it, read to where the data stops.
        let options = Options::IgnoreEndMagic | Options::ValidateChunkCrcs;
        let whole = buf.ends_with(mcap::MAGIC) && buf.len() > 2 * mcap::MAGIC.len();
        let by_topic: BTreeMap<String, Topic> = msgs::every_topic()
            .map(|t| (schema::channel_topic(t), t))
            .collect();
        // mcap's MessageStream allocates whatever length a record inside a chunk claims: a
        // damaged length would abort the process. A first pass with the length bounded finds
        // how far the file is readable; the stream stops there.
        let (readable_messages, bounded_damage) = bounded_scan(&buf);
        let stream = MessageStream::new_with_options(&buf, options).map_err(|e| {
            // The magic was there: anything else is damage right after it.
            log.damage = Some(format!("unreadable from the start: {e}"));
        });
        if let Ok(stream) = stream {
            for item in stream.take(readable_messages) {
                let message = match item {
                    Ok(m) => m,
                    Err(e) => {
                        log.damage = Some(damage(&e, log.messages.len(), whole));
                        break;
                    }
                };
                let channel = &message.channel;
                let topic = channel.topic.clone();
                let schema_name = channel.schema.as_ref().map(|s| s.name.clone());
                let known = by_topic.get(&topic).copied().filter(|t| {
                    schema_name.as_deref() == Some(schema::schema(*t).name)
                        && channel.message_encoding == MESSAGE_ENCODING
                });
                let entry = log
                    .channels
                    .entry(topic.clone())
                    .or_insert_with(|| ChannelSummary {
                        topic: topic.clone(),
                        schema: schema_name.clone().unwrap_or_default(),
                        contract: known.is_some(),
                        ..Default::default()
                    });
                entry.messages += 1;
                entry.bytes += message.data.len() as u64;
                entry.first_ns = Some(
                    entry
                        .first_ns
                        .map_or(message.log_time, |t| t.min(message.log_time)),
                );
                entry.last_ns = Some(
                    entry
                        .last_ns
                        .map_or(message.log_time, |t| t.max(message.log_time)),
                );
                let Some(t) = known else { continue };
                match Payload::decode(t, &message.data) {
                    None => {} // an image: counted above
                    Some(Ok(payload)) => log.messages.push(Recorded {
                        log_time_ns: message.log_time,
                        payload,
                    }),
                    Some(Err((name, source))) => {
                        return Err(ReadError::Malformed {
                            path: path.to_path_buf(),
                            topic,
                            sequence: message.sequence,
                            name,
                            source,
                        });
                    }
                }
            }
        }
        if let (None, Some(e)) = (&log.damage, &bounded_damage) {
            log.damage = Some(damage(e, log.messages.len(), whole));
        }
        if !whole && log.damage.is_none() {
            log.damage = Some(format!(
                "the file is cut short (no MCAP footer: a recorder that was killed, or a copy \
                 that did not finish): {} messages of the contract before the end",
                log.messages.len()
            ));
        }
        // Channels with no message (only in a whole file's summary).
        if whole
            && log.damage.is_none()
            && let Ok(Some(summary)) = mcap::Summary::read(&buf)
        {
            for channel in summary.channels.values() {
                log.channels
                    .entry(channel.topic.clone())
                    .or_insert_with(|| ChannelSummary {
                        topic: channel.topic.clone(),
                        schema: channel
                            .schema
                            .as_ref()
                            .map(|s| s.name.clone())
                            .unwrap_or_default(),
                        contract: by_topic.contains_key(&channel.topic),
                        ..Default::default()
                    });
            }
        }
        Ok(log)
    }

    /// Log times of the first and last message, ns.
    pub fn span_ns(&self) -> Option<(u64, u64)> {
        let first = self.channels.values().filter_map(|c| c.first_ns).min()?;
        let last = self.channels.values().filter_map(|c| c.last_ns).max()?;
        Some((first, last))
    }
}

/// Why the stream stopped, in words.
/// Longest record a recording may hold, uncompressed: the largest message of the contract is a
/// few KiB and an image a few MiB (this project's recorder writes 4 MiB chunks).
const MAX_RECORD_BYTES: usize = 256 << 20;

/// How many messages the file yields before its first damage, and that damage (`None`: none
/// before the end), read as [`RunLog::open`] reads it but with every record's length bounded
/// by [`MAX_RECORD_BYTES`] (mcap then refuses a longer one instead of allocating it).
fn bounded_scan(buf: &[u8]) -> (usize, Option<mcap::McapError>) {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    let (mut fed, mut messages) = (0, 0);
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(want)) => {
                let n = want.min(buf.len() - fed);
                reader.insert(n).copy_from_slice(&buf[fed..fed + n]);
                reader.notify_read(n);
                fed += n;
            }
            Ok(LinearReadEvent::Record { opcode, .. }) => {
                messages += usize::from(opcode == mcap::records::op::MESSAGE);
            }
            Err(e) => return (messages, Some(e)),
        }
    }
    (messages, None)
}

fn damage(e: &mcap::McapError, read: usize, whole: bool) -> String {
    let what = if whole {
        "the file is damaged"
    } else {
        "the file is cut short (no MCAP footer: a recorder that was killed, or a copy that did \
         not finish)"
    };
    format!("{what}: reading stopped after {read} messages of the contract: {e}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::McapWriter;
    use trifocal_msgs::image::IMAGE;

    /// A file of its own under the system's temp directory, removed when dropped.
    struct TempFile(PathBuf);
    impl TempFile {
        fn new(name: &str) -> Self {
            let dir =
                std::env::temp_dir().join(format!("trifocal-record-{}-{name}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            TempFile(dir.join("run.mcap"))
        }
    }
    impl Drop for TempFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(self.0.parent().unwrap());
        }
    }

    /// `frames` commands and feature frames (and an image every frame), as a recorder writes.
    fn record(path: &Path, frames: u64) -> Vec<Payload> {
        let topics = [FeatureFrame::TOPIC, VelocityCommand::TOPIC, IMAGE];
        let run = BTreeMap::from([("scenario".to_string(), "seed = 3".to_string())]);
        let mut w = McapWriter::create(path, &topics, &run).unwrap();
        let mut sent = Vec::new();
        for seq in 0..frames {
            let mut f = FeatureFrame::zeroed();
            f.header = msgs::Header::new(seq, 1_000 + seq, msgs::source::SYNTHETIC_CAMERA);
            f.header.publish_ns = 2_000 + seq;
            f.time_s = seq as f64 * 0.1;
            f.len = 1;
            f.features[0].bearing = [0.6, f64::NAN, -0.0];
            w.write(&f).unwrap();
            let header = msgs::ImageHeader::mono8(f.header, f.time_s, 8, 2);
            w.write_image(IMAGE, &header, &[seq as u8; 16]).unwrap();
            let mut c = VelocityCommand::zeroed();
            c.header = msgs::Header::new(seq, 1_000 + seq, msgs::source::CONTROL);
            c.header.publish_ns = 3_000 + seq;
            c.v_mps = 0.1 * seq as f64;
            w.write(&c).unwrap();
            sent.push(Payload::FeatureFrame(Box::new(f)));
            sent.push(Payload::VelocityCommand(c));
        }
        let counts = w.finish().unwrap();
        assert_eq!(counts["feature_frame"].messages, frames);
        assert_eq!(counts["image"].messages, frames);
        sent
    }

    /// A recording of another contract version is refused, saying which (its layouts differ:
    /// read as this version's they would be malformed or, worse, misread).
    #[test]
    fn a_recording_of_another_contract_version_is_refused_by_name() {
        let file = TempFile::new("old-contract");
        let run = BTreeMap::from([("contract_version".to_string(), "1".to_string())]);
        let mut w = McapWriter::create(&file.0, &[VelocityCommand::TOPIC], &run).unwrap();
        w.write(&VelocityCommand::zeroed()).unwrap();
        w.finish().unwrap();
        let e = RunLog::open(&file.0).unwrap_err();
        assert!(matches!(e, ReadError::ContractVersion { .. }), "{e}");
        let text = e.to_string();
        assert!(text.contains("contract version 1"), "{text}");
        assert!(
            text.contains(&format!("reads version {}", msgs::CONTRACT_VERSION)),
            "{text}"
        );
        // This version's files read.
        let run = BTreeMap::from([(
            "contract_version".to_string(),
            msgs::CONTRACT_VERSION.to_string(),
        )]);
        let mut w = McapWriter::create(&file.0, &[VelocityCommand::TOPIC], &run).unwrap();
        w.write(&VelocityCommand::zeroed()).unwrap();
        w.finish().unwrap();
        assert_eq!(RunLog::open(&file.0).unwrap().messages.len(), 1);
    }

    #[test]
    fn what_was_written_is_read_back_bit_for_bit() {
        let file = TempFile::new("whole");
        let sent = record(&file.0, 50);
        let log = RunLog::open(&file.0).unwrap();
        assert_eq!(log.damage, None);
        let read: Vec<Payload> = log.messages.iter().map(|r| r.payload.clone()).collect();
        assert_eq!(read.len(), sent.len());
        for (a, b) in read.iter().zip(&sent) {
            assert_eq!(a.as_bytes(), b.as_bytes()); // NaN and -0.0 included
        }
        assert_eq!(log.channels["/image"].messages, 50);
        assert!(
            !log.channels["/image"].contract
                || log.channels["/image"].schema == "sensor_msgs/msg/Image"
        );
        assert_eq!(log.metadata[crate::RUN_METADATA]["scenario"], "seed = 3");
        assert_eq!(
            log.metadata[crate::WRITTEN_METADATA]["velocity_command"],
            "50"
        );
        // Log time = publish stamp + one wall-clock offset: the order of the stamps is kept.
        let times: Vec<u64> = log.messages.iter().map(|r| r.log_time_ns).collect();
        assert_eq!(times[1] - times[0], 1_000);
    }

    #[test]
    fn a_cut_file_is_read_up_to_the_cut_and_says_so() {
        let file = TempFile::new("cut");
        let sent = record(&file.0, 3000);
        let bytes = std::fs::read(&file.0).unwrap();
        let whole = RunLog::open(&file.0).unwrap().messages.len();
        assert_eq!(whole, sent.len());
        std::fs::write(&file.0, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let log = RunLog::open(&file.0).unwrap();
        let damage = log.damage.as_deref().expect("a cut file is reported");
        assert!(damage.contains("cut short"), "{damage}");
        assert!(
            !log.messages.is_empty() && log.messages.len() < whole,
            "{}",
            log.messages.len()
        );
        for (a, b) in log.messages.iter().zip(&sent) {
            assert_eq!(a.payload.as_bytes(), b.as_bytes());
        }
        assert_eq!(log.metadata[crate::RUN_METADATA]["scenario"], "seed = 3");
    }

    #[test]
    fn a_damaged_or_foreign_file_is_a_clear_error_or_report() {
        let file = TempFile::new("bad");
        record(&file.0, 3000);
        let mut bytes = std::fs::read(&file.0).unwrap();
        // A byte flipped inside the first chunk: its CRC fails.
        let at = bytes.len() / 4;
        bytes[at] ^= 0xff;
        std::fs::write(&file.0, &bytes).unwrap();
        let log = RunLog::open(&file.0).unwrap();
        let damage = log.damage.as_deref().expect("damage is reported");
        assert!(damage.contains("damaged"), "{damage}");
        std::fs::write(&file.0, b"steps.csv is not a recording").unwrap();
        let e = RunLog::open(&file.0).unwrap_err();
        assert!(e.to_string().contains("not an MCAP file"), "{e}");
        std::fs::write(&file.0, mcap::MAGIC).unwrap();
        let log = RunLog::open(&file.0).unwrap();
        assert!(log.damage.is_some() && log.messages.is_empty());
        let e = RunLog::open(&file.0.with_extension("missing")).unwrap_err();
        assert!(e.to_string().contains("cannot read"), "{e}");
    }
}
