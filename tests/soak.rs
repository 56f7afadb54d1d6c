//! The soak test: the multi-process pipeline in realtime at 100 Hz for 10 minutes, recorded
//! (`--record`), and what must hold over that long: no sequence gap on any per-frame topic,
//! every frame in steps.csv and every message sent in run.mcap (summary.json's `recording`
//! check), each process's memory flat (VmRSS of every service, first minute against the last)
//! and the end-to-end latency per minute (from the recording's stamps: exposure to command
//! sent, as `replay` rebuilds it).
//!
//! Ignored (10 minutes of wall clock, and figures worth having only on a quiet machine):
//!
//! ```sh
//! cargo test --release --test soak -- --ignored --nocapture              # 10 minutes
//! TRIFOCAL_SOAK_S=60 cargo test --release --test soak -- --ignored --nocapture   # a check
//! ```
//!
//! It prints the per-minute latency and the memory table the README's "Soak" paragraph
//! quotes.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use trifocal_msgs::{self as msgs, Message};

mod support;
use support::{Sandbox, finish, read, summary};

/// The run's length in seconds of law (`TRIFOCAL_SOAK_S`, default 600).
fn duration_s() -> f64 {
    std::env::var("TRIFOCAL_SOAK_S")
        .map(|v| v.parse().expect("TRIFOCAL_SOAK_S: seconds"))
        .unwrap_or(600.0)
}

/// VmRSS of a process, KiB.
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn comm(pid: u32) -> Option<String> {
    Some(
        std::fs::read_to_string(format!("/proc/{pid}/comm"))
            .ok()?
            .trim()
            .to_owned(),
    )
}

/// Per topic (channel name), the frame numbers recorded, in file order; and per minute of the
/// run (from the first exposure), the end-to-end spans (exposure to command sent), us.
struct Recording {
    seqs: BTreeMap<String, Vec<u64>>,
    end_to_end_per_minute: BTreeMap<u64, Vec<u64>>,
}

/// Reads run.mcap one message at a time (a whole 10-minute file decoded at once would not fit
/// comfortably in memory).
fn scan(path: &std::path::Path) -> Recording {
    let bytes = std::fs::read(path).unwrap();
    let mut seqs: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut commands = Vec::new();
    let command_channel = trifocal_record::schema::channel_topic(msgs::VelocityCommand::TOPIC);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        // Every contract message starts with its header, after CDR's 4-byte encapsulation.
        let header_bytes = size_of::<msgs::Header>();
        if m.data.len() < 4 + header_bytes || topic.ends_with("image") {
            continue;
        }
        let h: msgs::Header = {
            let mut h = msgs::Header::new(0, 0, 0);
            // SAFETY: the sizes are equal; a Header is plain integers.
            unsafe {
                std::ptr::copy_nonoverlapping(
                    m.data[4..4 + header_bytes].as_ptr(),
                    (&mut h as *mut msgs::Header).cast::<u8>(),
                    header_bytes,
                );
            }
            h
        };
        seqs.entry(topic.clone()).or_default().push(h.seq);
        if topic == command_channel {
            let c: msgs::VelocityCommand = trifocal_record::schema::decode(&m.data).unwrap();
            commands.push(c.header);
        }
    }
    let first = commands
        .iter()
        .map(|h| h.capture_ns)
        .filter(|&c| c > 0)
        .min()
        .unwrap_or(0);
    let mut end_to_end_per_minute: BTreeMap<u64, Vec<u64>> = BTreeMap::new();
    for h in commands {
        // Frame 0 is the start, not a loop frame (as the live figure leaves it out).
        if h.seq == 0 || h.capture_ns == 0 || h.publish_ns < h.capture_ns {
            continue;
        }
        let minute = (h.capture_ns - first) / 60_000_000_000;
        end_to_end_per_minute
            .entry(minute)
            .or_default()
            .push((h.publish_ns - h.capture_ns) / 1_000);
    }
    Recording {
        seqs,
        end_to_end_per_minute,
    }
}

fn percentile(sorted: &[u64], q: f64) -> u64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

#[test]
#[ignore = "10 minutes of realtime at 100 Hz: cargo test --release --test soak -- --ignored \
            --nocapture (TRIFOCAL_SOAK_S=60 for a shorter check); tests/README.md"]
fn realtime_at_100_hz_for_10_minutes_loses_nothing_and_stays_flat() {
    let duration = duration_s();
    let sandbox = Sandbox::new("soak");
    let t_end = format!("t_end_s={duration}");
    let args = [
        "--record",
        "--set",
        "timing.mode=\"realtime\"",
        "--set",
        "timing.period_s=0.01",
        "--set",
        "initial_move.speed_mps=0.5",
        "--set",
        &t_end,
    ];
    let child = sandbox.launch("l2-hypercatadioptric", "soak", &args);
    let launcher = child.id();
    // VmRSS of every service, sampled every 2 s: (seconds since the start, service, KiB).
    let begun = Instant::now();
    let mut samples: Vec<(f64, String, u64)> = Vec::new();
    let limit = Duration::from_secs_f64(duration * 1.5 + 120.0);
    while support::alive(launcher) {
        assert!(
            begun.elapsed() < limit,
            "the soak run did not end within {limit:?}"
        );
        for pid in support::children(launcher) {
            if let (Some(name), Some(kib)) = (comm(pid), rss_kib(pid)) {
                samples.push((begun.elapsed().as_secs_f64(), name, kib));
            }
        }
        std::thread::sleep(Duration::from_secs(2));
    }
    // `finish` has a watchdog shorter than the run: the launcher has already ended here.
    let (status, text) = finish(child);
    assert!(matches!(status.code(), Some(0) | Some(3)), "{text}");
    let out = sandbox.out("soak");
    let s = summary(&out);
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    // Every figure is printed before anything is asserted: what broke, and what held.
    let mut problems: Vec<String> = Vec::new();

    // Every frame in steps.csv, none missing.
    let csv = read(&out.join("steps.csv"));
    let seqs: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(seqs.len() as u64, s["steps"].as_u64().unwrap());
    let missing: u64 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
    println!(
        "\nsteps.csv: {} frames, {missing} missing (the launcher: {} dropped)",
        seqs.len(),
        support::dropped_frames(&text)
    );
    if missing > 0 {
        problems.push(format!("steps.csv: {missing} frames missing"));
    }
    let law_s: f64 = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        law_s >= duration - 0.02,
        "the law stopped at t = {law_s} s of {duration} s"
    );

    // Every message sent is in the recording, and no per-frame topic has a gap.
    let recording = &s["recording"];
    println!(
        "recording: {} messages, {} lost, complete: {}",
        recording["messages"], recording["lost"], recording["complete"]
    );
    if recording["complete"] != true || recording["lost"] != 0 {
        problems.push(format!("recording: {recording}"));
    }
    let scanned = scan(&out.join("run.mcap"));
    for topic in [
        msgs::FeatureFrame::TOPIC,
        msgs::TensorEstimate::TOPIC,
        msgs::VelocityCommand::TOPIC,
        msgs::Telemetry::TOPIC,
    ] {
        let channel = trifocal_record::schema::channel_topic(topic);
        let recorded = scanned
            .seqs
            .get(&channel)
            .unwrap_or_else(|| panic!("no {channel}"));
        let mut sorted = recorded.clone();
        sorted.sort_unstable();
        sorted.dedup();
        let gaps = sorted.windows(2).filter(|w| w[1] != w[0] + 1).count();
        println!("{channel}: {} frames, {gaps} gaps", sorted.len());
        if gaps > 0 {
            problems.push(format!("{channel}: {gaps} gaps in {} frames", sorted.len()));
        }
        assert_eq!(
            sorted.len(),
            recorded.len(),
            "{channel}: frames recorded twice"
        );
    }

    // Memory: each service's largest VmRSS over the last window against the first (after the
    // start-up: the first 10 % of the run, when shared-memory pages are first touched).
    let window = (duration / 4.0).min(60.0);
    let span = samples.iter().map(|(t, _, _)| *t).fold(0.0, f64::max);
    let first = (0.1 * span, 0.1 * span + window);
    let last = (span - window, span);
    println!("\nmemory (VmRSS, KiB): service | first window max | last window max");
    let mut names: Vec<&str> = samples.iter().map(|(_, n, _)| n.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    for name in names {
        let max_in = |(a, b): (f64, f64)| {
            samples
                .iter()
                .filter(|(t, n, _)| n == name && (a..=b).contains(t))
                .map(|(_, _, k)| *k)
                .max()
        };
        let (Some(a), Some(b)) = (max_in(first), max_in(last)) else {
            panic!("{name}: no VmRSS sample in one of the windows");
        };
        println!("| {name} | {a} | {b} |");
        // Flat: within 1 MiB or 2 %, whichever is larger (a leak of 100 bytes a frame is 6 MB
        // over 10 minutes at 100 Hz).
        let allowed = (a / 50).max(1024);
        if b > a + allowed {
            problems.push(format!("{name}: VmRSS grew from {a} KiB to {b} KiB"));
        }
    }

    // Latency per minute, from the recording's stamps.
    println!(
        "\nend to end (exposure to command sent), per minute: minute | frames | p50 | p99 | p99.9 | max (us)"
    );
    for (minute, spans) in &scanned.end_to_end_per_minute {
        let mut sorted = spans.clone();
        sorted.sort_unstable();
        println!(
            "| {} | {} | {} | {} | {} | {} |",
            minute + 1,
            sorted.len(),
            percentile(&sorted, 0.5),
            percentile(&sorted, 0.99),
            percentile(&sorted, 0.999),
            sorted.last().unwrap()
        );
        assert!(!sorted.is_empty());
    }
    println!("\nsummary latency_us: {}", s["latency_us"]["end_to_end"]);
    assert_eq!(problems, Vec::<String>::new());
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}
