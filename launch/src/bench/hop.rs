//! The raw hops of the bench: frame-sized samples from a sender thread pinned to CPU 0 to a
//! receiver process (`trifocal-servo bench-peer`) pinned to another or the same CPU, over
//! iceoryx2 and, for reference, over a Unix datagram socket.

use std::io::{Read, Write};
use std::os::unix::net::{UnixDatagram, UnixListener, UnixStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use clap::ValueEnum;
use trifocal_msgs::{self as msgs, Message, monotonic_ns};
use trifocal_pipeline::runner::latency_histogram;
use trifocal_runtime::domain::Domain;
use trifocal_runtime::ipc::{ImagePublisher, ImageSubscriber, Port, Publisher, Subscriber};
use trifocal_runtime::process;
use trifocal_runtime::service::{Wake, load_histogram, wait_on, write_histogram};

use super::BenchResult;

/// How the samples of a hop travel (the receiver's `--transport`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Transport {
    Iceoryx2,
    #[value(name = "uds")]
    UnixSocket,
}

impl Transport {
    pub(super) fn label(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::UnixSocket => "unix datagram socket",
        }
    }

    /// The command-line spelling.
    fn arg(self) -> String {
        self.to_possible_value()
            .map(|v| v.get_name().to_owned())
            .unwrap_or_default()
    }
}

/// What a hop carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Payload {
    /// A `FeatureFrame` of 60 features (12 KiB).
    Frame,
    /// A mono8 image of `width` x `height`: over iceoryx2 an image sample (a loaned slice,
    /// written in place, read in place), over the socket a stream of the same bytes.
    Image { width: u32, height: u32 },
}

impl Payload {
    pub fn bytes(self) -> usize {
        match self {
            Payload::Frame => size_of::<msgs::FeatureFrame>(),
            Payload::Image { width, height } => width as usize * height as usize,
        }
    }

    /// `WIDTHxHEIGHT` for an image (the peer's `--image`), `None` for a frame.
    fn arg(self) -> Option<String> {
        match self {
            Payload::Frame => None,
            Payload::Image { width, height } => Some(format!("{width}x{height}")),
        }
    }

    /// Parses `--image WIDTHxHEIGHT`.
    pub fn parse_image(text: &str) -> anyhow::Result<Payload> {
        let (w, h) = text
            .split_once('x')
            .ok_or_else(|| anyhow!("--image {text}: expected WIDTHxHEIGHT"))?;
        Ok(Payload::Image {
            width: w
                .parse()
                .with_context(|| format!("--image {text}: width"))?,
            height: h
                .parse()
                .with_context(|| format!("--image {text}: height"))?,
        })
    }
}

/// One raw hop: this process (a thread pinned to CPU 0) sends `count` samples of `payload` at a
/// fixed period to a receiver process pinned to `receiver_cpu`, which records receive time
/// minus the send stamp.
#[allow(clippy::too_many_arguments)]
pub(super) fn hop(
    transport: Transport,
    payload: Payload,
    placement: &'static str,
    receiver_cpu: usize,
    count: u64,
    period: Duration,
    out: &Path,
) -> anyhow::Result<BenchResult> {
    let tag = match payload {
        Payload::Frame => format!("hop-{}-{placement}", transport.arg()),
        Payload::Image { .. } => format!(
            "hop-image-{}KiB-{}-{placement}-{}ms",
            payload.bytes() / 1024,
            transport.arg(),
            period.as_millis()
        ),
    };
    let file = out.join(format!("{tag}.hdr"));
    let domain = format!("benchhop{}", std::process::id());
    // Registered like a run's domain, so that a crash here is cleaned by the next launcher.
    let hop_domain = Domain::new(&domain)?;
    let lock = trifocal_runtime::domain::DomainLock::acquire(&hop_domain)?;
    let socket = std::env::temp_dir().join(format!("trifocal-bench-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&socket);
    let exe = std::env::current_exe().context("cannot find the launcher itself")?;
    let mut child = Command::new(exe)
        .args([
            "bench-peer",
            "--transport",
            &transport.arg(),
            "--domain",
            &domain,
        ])
        .arg("--socket")
        .arg(&socket)
        .args([
            "--count",
            &count.to_string(),
            "--cpu",
            &receiver_cpu.to_string(),
            "--period-us",
            &period.as_micros().to_string(),
        ])
        .arg("--out")
        .arg(&file)
        .args(
            payload
                .arg()
                .map(|a| ["--image".to_string(), a])
                .into_iter()
                .flatten(),
        )
        .stdout(Stdio::null())
        .spawn()
        .context("cannot start the hop receiver")?;
    let sender = std::thread::spawn({
        let domain = domain.clone();
        let socket = socket.clone();
        move || -> anyhow::Result<f64> {
            process::pin_to_cpu(0).context("cannot pin the hop sender to CPU 0")?;
            let started = process::thread_cpu_s();
            match (transport, payload) {
                (Transport::Iceoryx2, Payload::Frame) => send_iceoryx2(&domain, count, period)?,
                (Transport::UnixSocket, Payload::Frame) => send_uds(&socket, count, period)?,
                (Transport::Iceoryx2, Payload::Image { width, height }) => {
                    send_image_iceoryx2(&domain, width, height, count, period)?
                }
                (Transport::UnixSocket, Payload::Image { .. }) => {
                    send_image_stream(&socket, payload.bytes(), count, period)?
                }
            }
            Ok(process::thread_cpu_s() - started)
        }
    });
    let sent = sender
        .join()
        .map_err(|_| anyhow!("the hop sender panicked"))?;
    let sender_cpu_s = match sent {
        Ok(cpu) => cpu,
        Err(e) => {
            let _ = child.kill();
            let _ = process::reap(child.id(), true);
            return Err(e);
        }
    };
    let (status, receiver_cpu_s) =
        process::reap(child.id(), true).context("the hop receiver vanished")?;
    if !status.success() {
        bail!("the hop receiver failed: {status}");
    }
    let histogram = load_histogram(&file).map_err(|e| anyhow!(e))?;
    let _ = std::fs::remove_file(&file);
    let _ = std::fs::remove_file(&socket);
    let _ = hop_domain.remove_dead_nodes();
    if hop_domain.release_if_unused() {
        lock.forget();
    }
    let label = match (transport, payload) {
        (Transport::UnixSocket, Payload::Image { .. }) => "unix stream socket",
        _ => transport.label(),
    };
    let mut result = BenchResult::new(
        tag,
        "hop",
        label,
        placement,
        histogram,
        sender_cpu_s + receiver_cpu_s,
    );
    result.payload_bytes = payload.bytes() as u64;
    result.period_us = period.as_micros() as u64;
    Ok(result)
}

fn send_iceoryx2(domain: &str, count: u64, period: Duration) -> anyhow::Result<()> {
    let domain = Domain::new(domain)?;
    let node = domain.node("hop-sender")?;
    let publisher = Publisher::<msgs::FeatureFrame>::new(&node)?;
    wait_until(
        || publisher.connections().1 >= 1,
        "the iceoryx2 hop receiver",
    )?;
    let payload = sample_frame();
    paced(count, period, |seq| {
        let stamp = monotonic_ns();
        Ok(publisher.send(|m| {
            *m = payload;
            m.header.seq = seq;
            m.header.capture_ns = stamp;
        })?)
    })
}

fn send_uds(path: &Path, count: u64, period: Duration) -> anyhow::Result<()> {
    let socket = UnixDatagram::unbound()?;
    wait_until(|| socket.connect(path).is_ok(), "the socket hop receiver")?;
    let payload = sample_frame();
    let mut bytes = payload.as_bytes().to_vec();
    paced(count, period, |seq| {
        let stamp = monotonic_ns();
        bytes[0..8].copy_from_slice(&seq.to_le_bytes());
        bytes[8..16].copy_from_slice(&stamp.to_le_bytes());
        socket.send(&bytes)?;
        Ok(())
    })
}

/// Images over iceoryx2: each sample a loaned slice the sender writes in place (one row per
/// frame changes, as a real camera writes the whole image before it is stamped: the writing is
/// the camera's work, the hop starts at the stamp).
fn send_image_iceoryx2(
    domain: &str,
    width: u32,
    height: u32,
    count: u64,
    period: Duration,
) -> anyhow::Result<()> {
    let domain = Domain::new(domain)?;
    let node = domain.node("hop-sender")?;
    let publisher = ImagePublisher::new(&node, msgs::image::IMAGE, width, height)?;
    wait_until(
        || publisher.connections().1 >= 1,
        "the iceoryx2 hop receiver",
    )?;
    paced(count, period, |seq| {
        publisher
            .send(|header, pixels| {
                let row = (seq as usize % height as usize) * width as usize;
                pixels[row..row + width as usize].fill(seq as u8);
                header.header.seq = seq;
                header.header.capture_ns = monotonic_ns();
                Ok::<_, std::convert::Infallible>(())
            })?
            .unwrap_or_else(|never| match never {});
        Ok(())
    })
}

/// The same bytes over a Unix stream socket (a datagram cannot hold megabytes): 16 bytes of
/// (seq, stamp), then the image.
fn send_image_stream(
    path: &Path,
    bytes: usize,
    count: u64,
    period: Duration,
) -> anyhow::Result<()> {
    let mut stream = None;
    wait_until(
        || {
            stream = UnixStream::connect(path).ok();
            stream.is_some()
        },
        "the socket hop receiver",
    )?;
    let mut stream = stream.expect("connected just above");
    let mut buf = vec![0u8; 16 + bytes];
    paced(count, period, |seq| {
        // One KiB changes per frame, as one row does over iceoryx2.
        let len = buf.len();
        let row = 16 + (seq as usize * 1024) % bytes.saturating_sub(1024).max(1);
        buf[row..(row + 1024).min(len)].fill(seq as u8);
        buf[0..8].copy_from_slice(&seq.to_le_bytes());
        buf[8..16].copy_from_slice(&monotonic_ns().to_le_bytes());
        stream.write_all(&buf)?;
        Ok(())
    })
}

/// Calls `send(seq)` for seq in 0..count on a fixed grid of `period`, sleeping in
/// between: no drift, and grid points a late wake-up has passed are skipped rather than sent in
/// a burst (which would overflow the receiver's queue). The last sample always goes out: it
/// tells the receiver to stop.
fn paced(
    count: u64,
    period: Duration,
    mut send: impl FnMut(u64) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let start = Instant::now() + period;
    let mut seq = 0;
    while seq < count {
        let at = start + period * seq as u32;
        let now = Instant::now();
        if at > now {
            std::thread::sleep(at - now);
        } else if now - at > period && seq + 1 < count {
            seq += 1; // late by more than a period: skip this point
            continue;
        }
        send(seq)?;
        seq += 1;
    }
    Ok(())
}

fn wait_until(mut ready: impl FnMut() -> bool, what: &str) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !ready() {
        if Instant::now() > deadline {
            bail!("{what} did not come up within 20 s");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}

/// A frame of the default scene's size (60 features), the payload of every hop.
fn sample_frame() -> msgs::FeatureFrame {
    let mut frame = msgs::FeatureFrame::zeroed();
    for id in 0..60u32 {
        let a = id as f64 * 0.1;
        frame.push(msgs::Feature::new(
            id,
            [400.0 + a, 300.0 - a],
            [a.cos() * 0.6, a.sin() * 0.6, 0.8],
        ));
    }
    frame
}

/// Waits on `listener` and calls `drain` at every wake-up until it has seen the last sample;
/// 5 s without one is an error.
fn receive_until_last(
    listener: &iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service>,
    mut drain: impl FnMut() -> anyhow::Result<bool>,
) -> anyhow::Result<()> {
    loop {
        let idle = Some(Instant::now() + Duration::from_secs(5));
        match wait_on(listener, idle).map_err(|e| anyhow!(e))? {
            Wake::Stop => bail!("interrupted"),
            Wake::Deadline => bail!("no sample for 5 s"),
            Wake::Events => {
                if drain()? {
                    return Ok(());
                }
            }
        }
    }
}

/// The (seq, send stamp) words a socket sample starts with.
fn seq_and_stamp(buf: &[u8]) -> (u64, u64) {
    let word = |i: usize| {
        let mut w = [0u8; 8];
        w.copy_from_slice(&buf[i..i + 8]);
        u64::from_le_bytes(w)
    };
    (word(0), word(8))
}

/// `trifocal-servo bench-peer`: the receiving end of one hop (a separate process).
#[allow(clippy::too_many_arguments)]
pub fn peer(
    transport: Transport,
    payload: Payload,
    domain: &str,
    socket: &Path,
    count: u64,
    cpu: usize,
    period: Duration,
    out: &Path,
) -> anyhow::Result<()> {
    trifocal_runtime::domain::quiet_iceoryx2_logs();
    process::pin_to_cpu(cpu).with_context(|| format!("cannot pin to CPU {cpu}"))?;
    let period_ns = period.as_nanos() as u64;
    let mut h = latency_histogram();
    let mut record = |stamp: u64| {
        let age = monotonic_ns().saturating_sub(stamp).max(1);
        // Fixed send period: correct for coordinated omission.
        let _ = h.record_correct(age.min(h.high()), period_ns);
    };
    let mut received = 0u64;
    match (transport, payload) {
        (Transport::Iceoryx2, Payload::Image { .. }) => {
            let domain = Domain::new(domain)?;
            let node = domain.node("hop-receiver")?;
            let sub = ImageSubscriber::new(&node, msgs::image::IMAGE)?;
            receive_until_last(sub.listener(), || {
                let mut last = false;
                sub.drain(|header, pixels| {
                    // Read in place: the image is there, no copy made.
                    std::hint::black_box(pixels.last());
                    record(header.header.capture_ns);
                    received += 1;
                    last |= header.header.seq + 1 >= count;
                })?;
                Ok(last)
            })?;
        }
        (Transport::UnixSocket, Payload::Image { .. }) => {
            let _ = std::fs::remove_file(socket);
            let listener = UnixListener::bind(socket)
                .with_context(|| format!("cannot bind {}", socket.display()))?;
            let (mut stream, _) = listener.accept().context("no sender connected")?;
            stream.set_read_timeout(Some(Duration::from_secs(5)))?;
            let mut buf = vec![0u8; 16 + payload.bytes()];
            let mut last = false;
            while !last {
                stream
                    .read_exact(&mut buf)
                    .context("no sample for 5 s, or a socket error")?;
                let (seq, stamp) = seq_and_stamp(&buf);
                record(stamp);
                received += 1;
                last = seq + 1 >= count;
            }
            let _ = std::fs::remove_file(socket);
        }
        (Transport::Iceoryx2, Payload::Frame) => {
            let domain = Domain::new(domain)?;
            let node = domain.node("hop-receiver")?;
            let sub = Subscriber::<msgs::FeatureFrame>::new(&node, 2)?;
            receive_until_last(sub.listener(), || {
                let mut last = false;
                sub.drain(|m| {
                    record(m.header.capture_ns);
                    received += 1;
                    last |= m.header.seq + 1 >= count;
                })?;
                Ok(last)
            })?;
        }
        (Transport::UnixSocket, Payload::Frame) => {
            let _ = std::fs::remove_file(socket);
            let sock = UnixDatagram::bind(socket)
                .with_context(|| format!("cannot bind {}", socket.display()))?;
            sock.set_read_timeout(Some(Duration::from_secs(5)))?;
            let mut buf = vec![0u8; size_of::<msgs::FeatureFrame>()];
            let mut last = false;
            while !last {
                let n = sock
                    .recv(&mut buf)
                    .context("no sample for 5 s, or a socket error")?;
                if n >= 16 {
                    let (seq, stamp) = seq_and_stamp(&buf);
                    record(stamp);
                    received += 1;
                    last = seq + 1 >= count;
                }
            }
            let _ = std::fs::remove_file(socket);
        }
    }
    if received < count {
        eprintln!(
            "hop receiver: {received} of {count} samples (the rest was skipped by a late sender or overwritten in a full queue)"
        );
    }
    write_histogram(out, &h).map_err(|e| anyhow!(e))
}
