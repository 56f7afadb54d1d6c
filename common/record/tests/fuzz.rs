//! Fuzz tests of the recording reader: a real recording with bytes changed, ranges zeroed,
//! cut short or extended with garbage, and files of arbitrary bytes behind the MCAP magic;
//! and arbitrary CDR bodies through `schema::decode`. Reading never panics: a file is read (up
//! to any damage, which is reported) or refused with an error naming it.
//!
//! In CI at a small case count; longer: `PROPTEST_CASES=10000 cargo test --release -p
//! trifocal-record --test fuzz` (tests/README.md).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use proptest::prelude::*;
use trifocal_msgs::{self as msgs, FeatureFrame, Message, Telemetry, VelocityCommand};
use trifocal_record::{McapWriter, ReadError, RunLog, schema};

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(96);
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// A scratch folder of this test process.
fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trifocal-record-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small but real recording (frames, images, commands, telemetry), its bytes.
fn recording() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let path = scratch().join("seed.mcap");
        let topics = [
            FeatureFrame::TOPIC,
            VelocityCommand::TOPIC,
            Telemetry::TOPIC,
            msgs::image::IMAGE,
        ];
        let run = BTreeMap::from([("scenario".to_string(), "seed = 3".to_string())]);
        let mut w = McapWriter::create(&path, &topics, &run).unwrap();
        for seq in 0..40u64 {
            let mut f = FeatureFrame::zeroed();
            f.header = msgs::Header::new(seq, 1_000 + seq, msgs::source::SYNTHETIC_CAMERA);
            f.time_s = seq as f64 * 0.1;
            f.len = 3;
            f.features[0].bearing = [0.6, f64::NAN, -0.0];
            w.write(&f).unwrap();
            let header = msgs::ImageHeader::mono8(f.header, f.time_s, 8, 2);
            w.write_image(msgs::image::IMAGE, &header, &[seq as u8; 16])
                .unwrap();
            let mut c = VelocityCommand::zeroed();
            c.header = msgs::Header::new(seq, 1_000 + seq, msgs::source::CONTROL);
            c.v_mps = f64::MAX;
            w.write(&c).unwrap();
            let mut t = Telemetry::zeroed();
            t.header = c.header;
            t.t_s = f64::NAN;
            w.write(&t).unwrap();
        }
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        bytes
    })
}

/// Opens `bytes` as a file; every outcome but a panic is allowed, and says what it is.
fn read(bytes: &[u8]) -> Result<(), TestCaseError> {
    static N: AtomicU64 = AtomicU64::new(0);
    let path = scratch().join(format!("case-{}.mcap", N.fetch_add(1, Ordering::Relaxed)));
    std::fs::write(&path, bytes).unwrap();
    let result = RunLog::open(&path);
    let _ = std::fs::remove_file(&path);
    match result {
        Ok(log) => {
            if let Some(damage) = &log.damage {
                prop_assert!(damage.trim().len() >= 8, "unclear damage: {damage:?}");
            }
            let _ = log.span_ns();
            for m in &log.messages {
                let _ = m.payload.topic();
                let _ = m.payload.header();
            }
        }
        Err(e) => {
            let text = e.to_string();
            prop_assert!(
                text.contains(&path.display().to_string()),
                "the file is not named: {text}"
            );
            prop_assert!(!matches!(e, ReadError::Io { .. }), "{text}");
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn damaged_recordings_are_read_up_to_the_damage(
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..6),
        zeroed in proptest::option::of((any::<usize>(), 1usize..512)),
        cut in proptest::option::of(any::<usize>()),
        tail in proptest::collection::vec(any::<u8>(), 0..64),
    ) {
        let mut bytes = recording().to_vec();
        let n = bytes.len();
        for (at, with) in flips {
            bytes[at % n] ^= with;
        }
        if let Some((at, len)) = zeroed {
            let a = at % n;
            let b = (a + len).min(n);
            bytes[a..b].fill(0);
        }
        if let Some(at) = cut {
            bytes.truncate(at % n);
        }
        bytes.extend(tail);
        read(&bytes)?;
    }

    #[test]
    fn arbitrary_bytes_behind_the_magic(body in proptest::collection::vec(any::<u8>(), 0..4096), end_magic in any::<bool>()) {
        let mut bytes = mcap::MAGIC.to_vec();
        bytes.extend(body);
        if end_magic {
            bytes.extend(mcap::MAGIC);
        }
        read(&bytes)?;
    }

    #[test]
    fn arbitrary_cdr_bodies_decode_or_are_refused(bytes in proptest::collection::vec(any::<u8>(), 0..20_000), cdr_header in any::<bool>()) {
        let mut data = if cdr_header { vec![0, 1, 0, 0] } else { Vec::new() };
        data.extend(bytes);
        fn one<M: Message>(data: &[u8]) -> Result<(), TestCaseError> {
            if let Err(e) = schema::decode::<M>(data) {
                prop_assert!(e.to_string().trim().len() >= 8, "{e}");
            }
            Ok(())
        }
        one::<FeatureFrame>(&data)?;
        one::<VelocityCommand>(&data)?;
        one::<Telemetry>(&data)?;
        one::<msgs::TensorEstimate>(&data)?;
        one::<msgs::RunFailure>(&data)?;
        // Exactly a message's size with the CDR header (random lengths rarely hit it).
        let exact: Vec<u8> = [0, 1, 0, 0].into_iter()
            .chain(data.iter().copied().cycle().take(size_of::<VelocityCommand>()))
            .collect();
        if exact.len() == 4 + size_of::<VelocityCommand>() {
            prop_assert!(schema::decode::<VelocityCommand>(&exact).is_ok());
        }
    }
}

/// The seed recording reads whole (so the damage above starts from a good file).
#[test]
fn the_seed_recording_reads_whole() {
    let path = scratch().join("whole.mcap");
    std::fs::write(&path, recording()).unwrap();
    let log = RunLog::open(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(log.damage, None);
    assert_eq!(log.messages.len(), 40 * 3);
}

/// Regression (found by `damaged_recordings_are_read_up_to_the_damage`): a message record whose
/// length field is damaged inside a chunk made mcap allocate that length (exabytes: the process
/// aborted). Now the file reads up to it and says it is damaged.
#[test]
fn a_record_claiming_an_absurd_length_is_damage_not_an_abort() {
    let mut file = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(&mut file)
            .unwrap();
        let schema = w.add_schema("s", "ros2msg", b"").unwrap();
        let channel = w
            .add_channel(schema, "/x", "cdr", &BTreeMap::new())
            .unwrap();
        for sequence in 0..3 {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence,
                log_time: u64::from(sequence),
                publish_time: u64::from(sequence),
            };
            w.write_to_known_channel(&header, b"PAYLOAD!").unwrap();
        }
        w.finish().unwrap();
    }
    let mut bytes = file.into_inner();
    // The third message record: opcode, u64 length, then channel id 1 and sequence 2.
    let message = [mcap::records::op::MESSAGE];
    let at = (0..bytes.len() - 15)
        .filter(|&i| bytes[i..i + 1] == message && bytes[i + 9..i + 11] == 1u16.to_le_bytes())
        .nth(2)
        .expect("the third message record");
    bytes[at + 1..at + 9].copy_from_slice(&(1u64 << 62).to_le_bytes());
    let path = scratch().join("absurd-length.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let log = RunLog::open(&path);
    let _ = std::fs::remove_file(&path);
    let log = log.unwrap();
    let damage = log.damage.expect("reported as damage");
    assert!(
        damage.contains("damaged") || damage.contains("cut short"),
        "{damage}"
    );
    assert!(damage.contains("length exceeds limit"), "{damage}");
}
