//! `trifocal-servo bench`: the latency harness. In one invocation, on the same machine state,
//! with the same `FeatureFrame` payload and scene, it measures
//! 1. the in-process chain of the four stages (the compute floor),
//! 2. the multi-process pipeline in realtime at a fast period under each CPU placement,
//! 3. one raw iceoryx2 hop (publisher -> subscriber woken by its event), same core and cross
//!    core,
//! 4. the same hop over a Unix domain socket, for reference,
//!
//! and derives the IPC overhead (pipeline minus in-process at each percentile), the number of
//! hops it amounts to, and the margin to the 0.3 s loop budget. Output: a table on stdout, and
//! in the output directory `latency.json`, one `.hgrm` per result and `latency.png` / `.svg`.

use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use serde::Serialize;
use trifocal_msgs::{self as msgs, Message, monotonic_ns};
use trifocal_pipeline::output::write_hgrm;
use trifocal_pipeline::runner::{latency_histogram, run_in_process};
use trifocal_pipeline::scenario::{Scenario, TimingMode};
use trifocal_runtime::domain::Domain;
use trifocal_runtime::ipc::{Port, Publisher, Subscriber};
use trifocal_runtime::process;
use trifocal_runtime::service::{Wake, load_histogram, wait_on, write_histogram};

use crate::multi;

/// The loop budget the margins are measured against, s.
const BUDGET_S: f64 = 0.3;
/// Period of the pipeline runs, s.
const PIPELINE_PERIOD_S: f64 = 0.01;
/// Default period of the raw hops (shorter than the pipeline's: the hop is the thing measured).
pub const HOP_PERIOD_US: u64 = 1000;

/// What `bench` measures.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub scenario: PathBuf,
    pub out: PathBuf,
    pub frames: u64,
    pub hop_period: Duration,
    /// Only one part: `in-process`, `pipeline` or `hops` (all by default).
    pub only: Option<String>,
}

/// One measured configuration, as `latency.json` lists it.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    pub name: String,
    /// `in-process`, `pipeline` or `hop`.
    pub kind: &'static str,
    /// `function calls`, `iceoryx2` or `unix datagram socket`.
    pub transport: &'static str,
    /// `none`, `one-core`, `spread`, `same-core`, `cross-core`.
    pub placement: &'static str,
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// CPU time of every process (thread for an in-bench sender) of the configuration, s.
    pub cpu_s: f64,
    /// Pipelines: per-stage p50 / p99, us.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub stages: Vec<StageOut>,
    #[serde(skip)]
    histogram: Histogram<u64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct StageOut {
    pub stage: String,
    pub p50_us: f64,
    pub p99_us: f64,
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

impl BenchResult {
    fn new(
        name: impl Into<String>,
        kind: &'static str,
        transport: &'static str,
        placement: &'static str,
        histogram: Histogram<u64>,
        cpu_s: f64,
    ) -> Self {
        let q = |q: f64| us(histogram.value_at_quantile(q));
        Self {
            name: name.into(),
            kind,
            transport,
            placement,
            count: histogram.len(),
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: us(histogram.max()),
            cpu_s,
            stages: Vec::new(),
            histogram,
        }
    }

    fn percentiles(&self) -> [f64; 5] {
        [
            self.p50_us,
            self.p90_us,
            self.p99_us,
            self.p999_us,
            self.max_us,
        ]
    }
}

/// The figures derived from the results.
#[derive(Clone, Debug, Serialize)]
pub struct Derived {
    /// The pipeline placement with the lowest p50.
    pub best_placement: String,
    /// Pipeline (best placement) minus in-process, at p50, p90, p99, p99.9, max, us.
    pub ipc_overhead_us: [f64; 5],
    /// The p50 overhead in units of one raw iceoryx2 hop's p50 of the same placement kind.
    pub hops_implied: f64,
    /// Budget / pipeline p99.9 (how many times the loop fits in its 0.3 s budget).
    pub budget_margin_at_p999: f64,
}

#[derive(Clone, Debug, Serialize)]
struct Report {
    date: String,
    machine: String,
    frames: u64,
    pipeline_period_s: f64,
    hop_period_s: f64,
    budget_s: f64,
    results: Vec<BenchResult>,
    derived: Option<Derived>,
}

/// `trifocal-servo bench`.
pub fn run(opts: &BenchOptions) -> Result<(), String> {
    let (out, frames) = (opts.out.as_path(), opts.frames);
    if frames < 100 {
        return Err(format!("--frames {frames}: at least 100 frames are needed"));
    }
    if let Some(only) = &opts.only
        && !["in-process", "pipeline", "hops"].contains(&only.as_str())
    {
        return Err(format!("--only {only}: one of in-process, pipeline, hops"));
    }
    if opts.hop_period.is_zero() {
        return Err("--hop-period-us must be positive".into());
    }
    let part = |name: &str| opts.only.as_deref().is_none_or(|o| o == name);
    let scenario_path = opts.scenario.as_path();
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let base = bench_scenario(scenario_path, frames)?;
    let cpus = trifocal_runtime::process::available_cpus();
    let mut results = Vec::new();

    if part("in-process") {
        eprintln!("[1/4] in-process chain, {frames} frames ...");
        results.push(in_process(&base)?);
    }

    // CPU of (camera, tensor, control, plant).
    let placements: Vec<(&'static str, Option<[usize; 4]>)> = {
        let mut v = vec![("none", None), ("one-core", Some([0, 0, 0, 0]))];
        if cpus > 1 {
            v.push(("spread", Some([0, 1, 0, 1])));
        }
        v
    };
    let placements = if part("pipeline") {
        placements
    } else {
        Vec::new()
    };
    for (i, (placement, affinity)) in placements.into_iter().enumerate() {
        eprintln!(
            "[2/4] pipeline, realtime at {} ms, placement {placement}: {:.0} s ...",
            PIPELINE_PERIOD_S * 1e3,
            base.t_end_s + base.initial_move.d0_m / base.initial_move.speed_mps
        );
        let mut scenario = base.clone();
        scenario.timing.mode = TimingMode::Realtime;
        if let Some(cpus) = affinity {
            for (service, cpu) in ["camera", "tensor", "control", "plant"]
                .into_iter()
                .zip(cpus)
            {
                scenario.services.spec_mut(service).cpu = Some(cpu);
            }
        }
        let dir = out.join(format!("pipeline-{placement}"));
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
        let domain = format!("bench{}_{i}", std::process::id());
        results.push(pipeline(&scenario, &domain, &dir, placement)?);
    }

    let hop_placements: &[(&'static str, usize)] = match (part("hops"), cpus > 1) {
        (false, _) => &[],
        (true, true) => &[("same-core", 0), ("cross-core", 1)],
        (true, false) => &[("same-core", 0)],
    };
    for (step, transport) in [(3, Transport::Iceoryx2), (4, Transport::UnixSocket)] {
        for &(placement, receiver_cpu) in hop_placements {
            let what = transport.label();
            eprintln!("[{step}/4] {what} hop, {placement}, {frames} samples ...");
            let period = opts.hop_period;
            results.push(hop(
                transport,
                placement,
                receiver_cpu,
                frames,
                period,
                out,
            )?);
        }
    }

    let derived = derive(&results);
    for r in &results {
        let mut text = Vec::new();
        write_hgrm(&mut text, &r.histogram).map_err(|e| e.to_string())?;
        let path = out.join(format!("{}.hgrm", r.name));
        std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    let report = Report {
        date: date(),
        machine: machine(),
        frames,
        pipeline_period_s: PIPELINE_PERIOD_S,
        hop_period_s: opts.hop_period.as_secs_f64(),
        budget_s: BUDGET_S,
        results,
        derived,
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    std::fs::write(out.join("latency.json"), json).map_err(|e| e.to_string())?;
    let curves: Vec<(String, Vec<(f64, f64)>)> = report
        .results
        .iter()
        .map(|r| (r.name.clone(), percentile_curve(&r.histogram)))
        .collect();
    trifocal_pipeline::report::write_latency_plot(out, &curves)?;
    print_table(&report);
    println!("  results: {}", out.display());
    Ok(())
}

/// The scenario of every configuration: the given one at a 10 ms period, a quicker initial
/// move, and `frames` law steps.
fn bench_scenario(path: &Path, frames: u64) -> Result<Scenario, String> {
    let overrides = [
        format!("timing.period_s={PIPELINE_PERIOD_S}"),
        "initial_move.speed_mps=0.5".to_string(),
        format!("t_end_s={}", frames as f64 * PIPELINE_PERIOD_S),
    ];
    Scenario::load_with_overrides(path, &overrides).map_err(|e| e.to_string())
}

fn in_process(scenario: &Scenario) -> Result<BenchResult, String> {
    let before = process::own_cpu_s();
    let record = run_in_process(scenario).map_err(|e| e.to_string())?;
    let cpu = process::own_cpu_s() - before;
    let mut r = BenchResult::new(
        "in-process",
        "in-process",
        "function calls",
        "none",
        record.latency.end_to_end.clone(),
        cpu,
    );
    r.stages = stages(&record.latency);
    Ok(r)
}

fn stages(l: &trifocal_pipeline::runner::Latency) -> Vec<StageOut> {
    l.stages
        .iter()
        .map(|(stage, h)| StageOut {
            stage: stage.to_string(),
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
        })
        .collect()
}

fn pipeline(
    scenario: &Scenario,
    domain: &str,
    dir: &Path,
    placement: &'static str,
) -> Result<BenchResult, String> {
    let record = multi::run_multi_process(scenario, domain, dir).map_err(|e| e.to_string())?;
    let summary = trifocal_pipeline::output::Summary::new(
        &format!("bench-pipeline-{placement}"),
        scenario,
        "multi-process",
        &record,
    );
    trifocal_pipeline::report::write_run_dir(dir, &summary.scenario, scenario, &summary, &record)
        .map_err(|e| e.to_string())?;
    let cpu = record.processes.as_ref().map_or(0.0, |p| {
        p.per_process
            .iter()
            .filter(|(name, _)| name != "launcher")
            .map(|(_, s)| s)
            .sum()
    });
    let mut r = BenchResult::new(
        format!("pipeline-{placement}"),
        "pipeline",
        "iceoryx2",
        placement,
        record.latency.end_to_end.clone(),
        cpu,
    );
    r.stages = stages(&record.latency);
    Ok(r)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transport {
    Iceoryx2,
    UnixSocket,
}

impl Transport {
    fn label(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::UnixSocket => "unix datagram socket",
        }
    }

    fn arg(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::UnixSocket => "uds",
        }
    }

    pub fn from_arg(s: &str) -> Result<Self, String> {
        match s {
            "iceoryx2" => Ok(Transport::Iceoryx2),
            "uds" => Ok(Transport::UnixSocket),
            other => Err(format!("unknown transport `{other}` (iceoryx2 | uds)")),
        }
    }
}

/// One raw hop: this process (a thread pinned to CPU 0) sends `count` frame-sized samples at a
/// fixed period to a receiver process pinned to `receiver_cpu`, which records receive time
/// minus the send stamp.
fn hop(
    transport: Transport,
    placement: &'static str,
    receiver_cpu: usize,
    count: u64,
    period: Duration,
    out: &Path,
) -> Result<BenchResult, String> {
    let tag = format!("hop-{}-{placement}", transport.arg());
    let file = out.join(format!("{tag}.hdr"));
    let domain = format!("benchhop{}", std::process::id());
    // Registered like a run's domain, so that a crash here is cleaned by the next launcher.
    let hop_domain = Domain::new(&domain).map_err(|e| e.to_string())?;
    let lock =
        trifocal_runtime::domain::DomainLock::acquire(&hop_domain).map_err(|e| e.to_string())?;
    let socket = std::env::temp_dir().join(format!("trifocal-bench-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&socket);
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut child = Command::new(exe)
        .args([
            "bench-peer",
            "--transport",
            transport.arg(),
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
        .stdout(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start the hop receiver: {e}"))?;
    let sender = std::thread::spawn({
        let domain = domain.clone();
        let socket = socket.clone();
        move || -> Result<f64, String> {
            trifocal_runtime::process::pin_to_cpu(0).map_err(|e| e.to_string())?;
            let started = process::thread_cpu_s();
            match transport {
                Transport::Iceoryx2 => send_iceoryx2(&domain, count, period)?,
                Transport::UnixSocket => send_uds(&socket, count, period)?,
            }
            Ok(process::thread_cpu_s() - started)
        }
    });
    let sent = sender
        .join()
        .map_err(|_| "the hop sender panicked".to_string())?;
    let (status, receiver_cpu_s) = match sent {
        Ok(_) => process::reap(child.id(), true).ok_or("the hop receiver vanished")?,
        Err(e) => {
            let _ = child.kill();
            let _ = process::reap(child.id(), true);
            return Err(e);
        }
    };
    if !status.success() {
        return Err(format!("the hop receiver failed: {status}"));
    }
    let histogram = load_histogram(&file).map_err(|e| e.to_string())?;
    let _ = std::fs::remove_file(&file);
    let _ = std::fs::remove_file(&socket);
    let _ = hop_domain.remove_dead_nodes();
    if hop_domain.release_if_unused() {
        lock.forget();
    }
    Ok(BenchResult::new(
        tag,
        "hop",
        transport.label(),
        placement,
        histogram,
        sent.unwrap_or(0.0) + receiver_cpu_s,
    ))
}

fn send_iceoryx2(domain: &str, count: u64, period: Duration) -> Result<(), String> {
    let domain = Domain::new(domain).map_err(|e| e.to_string())?;
    let node = domain.node("hop-sender").map_err(|e| e.to_string())?;
    let publisher = Publisher::<msgs::FeatureFrame>::new(&node).map_err(|e| e.to_string())?;
    wait_until(
        || publisher.connections().1 >= 1,
        "the iceoryx2 hop receiver",
    )?;
    let payload = sample_frame();
    paced(count, period, |seq| {
        let stamp = monotonic_ns();
        publisher
            .send(|m| {
                *m = payload;
                m.header.seq = seq;
                m.header.capture_ns = stamp;
            })
            .map_err(|e| e.to_string())
    })
}

fn send_uds(path: &Path, count: u64, period: Duration) -> Result<(), String> {
    let socket = UnixDatagram::unbound().map_err(|e| e.to_string())?;
    wait_until(|| socket.connect(path).is_ok(), "the socket hop receiver")?;
    let payload = sample_frame();
    let mut bytes = payload.as_bytes().to_vec();
    paced(count, period, |seq| {
        let stamp = monotonic_ns();
        bytes[0..8].copy_from_slice(&seq.to_le_bytes());
        bytes[8..16].copy_from_slice(&stamp.to_le_bytes());
        socket.send(&bytes).map(|_| ()).map_err(|e| e.to_string())
    })
}

/// Calls `send(seq)` for seq in 0..count on a fixed grid of `period`, sleeping in
/// between: no drift, and grid points a late wake-up has passed are skipped rather than sent in
/// a burst (which would overflow the receiver's queue). The last sample always goes out: it
/// tells the receiver to stop.
fn paced(
    count: u64,
    period: Duration,
    mut send: impl FnMut(u64) -> Result<(), String>,
) -> Result<(), String> {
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

fn wait_until(mut ready: impl FnMut() -> bool, what: &str) -> Result<(), String> {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !ready() {
        if Instant::now() > deadline {
            return Err(format!("{what} did not come up within 20 s"));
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

/// `trifocal-servo bench-peer`: the receiving end of one hop (a separate process).
pub fn peer(
    transport: Transport,
    domain: &str,
    socket: &Path,
    count: u64,
    cpu: usize,
    period: Duration,
    out: &Path,
) -> Result<(), String> {
    trifocal_runtime::domain::quiet_iceoryx2_logs();
    trifocal_runtime::process::pin_to_cpu(cpu)
        .map_err(|e| format!("cannot pin to CPU {cpu}: {e}"))?;
    let period_ns = period.as_nanos() as u64;
    let mut h = latency_histogram();
    let mut record = |stamp: u64| {
        let age = monotonic_ns().saturating_sub(stamp).max(1);
        // Fixed send period: correct for coordinated omission.
        let _ = h.record_correct(age.min(h.high()), period_ns);
    };
    let mut received = 0u64;
    match transport {
        Transport::Iceoryx2 => {
            let domain = Domain::new(domain).map_err(|e| e.to_string())?;
            let node = domain.node("hop-receiver").map_err(|e| e.to_string())?;
            let sub = Subscriber::<msgs::FeatureFrame>::new(&node, 2).map_err(|e| e.to_string())?;
            let mut last = false;
            while !last {
                let idle = Some(Instant::now() + Duration::from_secs(5));
                match wait_on(sub.listener(), idle).map_err(|e| e.to_string())? {
                    Wake::Stop => return Err("interrupted".into()),
                    Wake::Deadline => return Err("no sample for 5 s".into()),
                    Wake::Events => {
                        sub.drain(|m| {
                            record(m.header.capture_ns);
                            received += 1;
                            last |= m.header.seq + 1 >= count;
                        })
                        .map_err(|e| e.to_string())?;
                    }
                }
            }
        }
        Transport::UnixSocket => {
            let _ = std::fs::remove_file(socket);
            let sock = UnixDatagram::bind(socket).map_err(|e| e.to_string())?;
            sock.set_read_timeout(Some(Duration::from_secs(5)))
                .map_err(|e| e.to_string())?;
            let mut buf = vec![0u8; size_of::<msgs::FeatureFrame>()];
            let mut last = false;
            while !last {
                let n = sock
                    .recv(&mut buf)
                    .map_err(|e| format!("no sample for 5 s, or a socket error: {e}"))?;
                if n >= 16 {
                    let word = |i: usize| {
                        let mut w = [0u8; 8];
                        w.copy_from_slice(&buf[i..i + 8]);
                        u64::from_le_bytes(w)
                    };
                    record(word(8));
                    received += 1;
                    last = word(0) + 1 >= count;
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
    write_histogram(out, &h).map_err(|e| e.to_string())
}

fn derive(results: &[BenchResult]) -> Option<Derived> {
    let floor = results.iter().find(|r| r.kind == "in-process")?;
    let best = results
        .iter()
        .filter(|r| r.kind == "pipeline")
        .min_by(|a, b| a.p50_us.total_cmp(&b.p50_us))?;
    let hop_placement = if best.placement == "one-core" {
        "same-core"
    } else {
        "cross-core"
    };
    let hop = results
        .iter()
        .filter(|r| r.kind == "hop" && r.transport == "iceoryx2")
        .find(|r| r.placement == hop_placement)
        .or_else(|| results.iter().find(|r| r.kind == "hop"))?;
    let (b, f) = (best.percentiles(), floor.percentiles());
    Some(Derived {
        best_placement: best.placement.to_string(),
        ipc_overhead_us: [0, 1, 2, 3, 4].map(|i| b[i] - f[i]),
        hops_implied: (b[0] - f[0]) / hop.p50_us,
        budget_margin_at_p999: BUDGET_S * 1e6 / best.p999_us,
    })
}

fn print_table(report: &Report) {
    println!(
        "latency, {} ({}), {} frames; pipeline at {} ms, hops at {} ms",
        report.date,
        report.machine,
        report.frames,
        report.pipeline_period_s * 1e3,
        report.hop_period_s * 1e3
    );
    println!(
        "| configuration | transport | placement | count | p50 | p90 | p99 | p99.9 | max | CPU |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for r in &report.results {
        println!(
            "| {} | {} | {} | {} | {:.1} us | {:.1} us | {:.1} us | {:.1} us | {:.1} us | {:.2} s |",
            r.name,
            r.transport,
            r.placement,
            r.count,
            r.p50_us,
            r.p90_us,
            r.p99_us,
            r.p999_us,
            r.max_us,
            r.cpu_s
        );
    }
    if let Some(d) = &report.derived {
        let o = d.ipc_overhead_us;
        println!(
            "IPC overhead (pipeline-{} minus in-process): p50 {:.1} us, p90 {:.1}, p99 {:.1}, p99.9 {:.1}, max {:.1}; = {:.1} raw hops at p50; budget margin at p99.9: {:.0}x",
            d.best_placement, o[0], o[1], o[2], o[3], o[4], d.hops_implied, d.budget_margin_at_p999
        );
    }
}

/// (1 / (1 - quantile), latency in us) along the histogram, as HdrHistogram's plots draw it.
fn percentile_curve(h: &Histogram<u64>) -> Vec<(f64, f64)> {
    h.iter_quantiles(5)
        .filter(|v| v.quantile_iterated_to() < 1.0)
        .map(|v| {
            (
                1.0 / (1.0 - v.quantile_iterated_to()),
                us(v.value_iterated_to()).max(0.001),
            )
        })
        .collect()
}

fn date() -> String {
    Command::new("date")
        .args(["-u", "+%Y-%m-%d %H:%M UTC"])
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map_or_else(|| "unknown date".into(), |s| s.trim().to_string())
}

/// CPU model, core count and kernel, from /proc.
fn machine() -> String {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name")?.split(':').nth(1))
        .map_or("unknown CPU", str::trim)
        .to_string();
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    format!(
        "{} x {model}, Linux {}",
        trifocal_runtime::process::available_cpus(),
        kernel.trim()
    )
}

/// Where a bench writes by default.
pub fn default_out() -> PathBuf {
    PathBuf::from("runs").join("bench")
}
