//! `trifocal-servo bench`: the latency harness. In one invocation, on the same machine state,
//! with the same `FeatureFrame` payload and scene, it measures
//! 1. the in-process chain of the four stages (the compute floor), back to back and paced at
//!    the pipeline's period (the floor with the same idle time between frames: cold caches, a
//!    vCPU woken from sleep),
//! 2. the multi-process pipeline in realtime at a fast period under each CPU placement, and
//!    with the recorder (`run --record`) right after the same run without it,
//! 3. one raw iceoryx2 hop (publisher -> subscriber woken by its event), same core and cross
//!    core,
//! 4. the same hop over a Unix domain socket, for reference,
//!
//! and derives the IPC overhead (pipeline minus the paced in-process floor at each percentile),
//! the number of hops it amounts to, and the margin to the 0.3 s loop budget. Output: a table on stdout, and
//! in the output directory `latency.json`, one `.hgrm` per result and `latency.png` / `.svg`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{Context, bail};

use hdrhistogram::Histogram;
use serde::Serialize;
use trifocal_pipeline::output::write_hgrm;
use trifocal_pipeline::runner::{run_in_process, run_in_process_paced};
use trifocal_pipeline::scenario::{Scenario, TimingMode};
use trifocal_runtime::process;

use crate::multi;

mod hop;
pub use hop::{Payload, Transport, peer};

/// The pipeline configuration with the recorder (`pipeline-recorded`).
const RECORDED: &str = "recorded";

/// The loop budget the margins are measured against, s.
const BUDGET_S: f64 = 0.3;
/// Period of the pipeline runs, s.
const PIPELINE_PERIOD_S: f64 = 0.01;
/// Default period of the raw hops (shorter than the pipeline's: the hop is the thing measured).
pub const HOP_PERIOD_US: u64 = 1000;
/// Period of the image hops (a camera at ~30 frames a second), ms.
const IMAGE_HOP_PERIOD_MS: u64 = 30;
/// The image hops' sizes (mono8): 0.5, 2 and 8 MiB.
const IMAGE_SIZES: [(u32, u32); 3] = [(1024, 512), (2048, 1024), (4096, 2048)];

/// What `bench` measures.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub scenario: PathBuf,
    pub out: PathBuf,
    pub frames: u64,
    pub hop_period: Duration,
    /// Only one part (all by default).
    pub only: Option<Part>,
}

/// A part of the bench (`--only`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// The in-process chain of the four stages.
    InProcess,
    /// The multi-process pipeline under each CPU placement.
    Pipeline,
    /// The raw iceoryx2 and Unix-socket hops.
    Hops,
}

/// One measured configuration, as `latency.json` lists it.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    pub name: String,
    /// `in-process`, `pipeline` or `hop`.
    pub kind: &'static str,
    /// `function calls`, `iceoryx2` or `unix datagram socket`.
    pub transport: &'static str,
    /// `none`, `paced` (in-process at the pipeline's period), `one-core`, `spread`,
    /// `same-core`, `cross-core`.
    pub placement: &'static str,
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Bytes of one sample (hops).
    #[serde(skip_serializing_if = "is_zero")]
    pub payload_bytes: u64,
    /// Period of the samples, us (hops).
    #[serde(skip_serializing_if = "is_zero")]
    pub period_us: u64,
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

fn is_zero(v: &u64) -> bool {
    *v == 0
}

pub(crate) fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

impl BenchResult {
    pub(crate) fn new(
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
            payload_bytes: 0,
            period_us: 0,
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
    /// The in-process result the overhead is measured from (the paced one when measured).
    pub floor: String,
    /// Pipeline (best placement) minus the floor, at p50, p90, p99, p99.9, max, us.
    pub ipc_overhead_us: [f64; 5],
    /// The p50 overhead in units of one raw iceoryx2 hop's p50 of the same placement kind.
    pub hops_implied: f64,
    /// Budget / pipeline p99.9 (how many times the loop fits in its 0.3 s budget).
    pub budget_margin_at_p999: f64,
    /// The 8 MiB image hop's p50 over the 12 KiB frame hop's, both over iceoryx2 at the image
    /// period, same core (the target: at most 2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image_8mib_over_frame_p50: Option<f64>,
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
    /// What the recorder adds to the end-to-end latency and to the CPU time: `pipeline-recorded`
    /// minus `pipeline-none` (the same bench, back to back).
    #[serde(skip_serializing_if = "Option::is_none")]
    recorder_cost: Option<RecorderCost>,
}

#[derive(Clone, Debug, Serialize)]
struct RecorderCost {
    p50_us: f64,
    p999_us: f64,
    cpu_s: f64,
}

fn recorder_cost(results: &[BenchResult]) -> Option<RecorderCost> {
    let find = |p: &str| {
        results
            .iter()
            .find(|r| r.kind == "pipeline" && r.placement == p)
    };
    let (with, without) = find(RECORDED).zip(find("none"))?;
    Some(RecorderCost {
        p50_us: with.p50_us - without.p50_us,
        p999_us: with.p999_us - without.p999_us,
        cpu_s: with.cpu_s - without.cpu_s,
    })
}

/// `trifocal-servo bench`.
pub fn run(opts: &BenchOptions) -> anyhow::Result<()> {
    let (out, frames) = (opts.out.as_path(), opts.frames);
    if frames < 100 {
        bail!("--frames {frames}: at least 100 frames are needed");
    }
    if opts.hop_period.is_zero() {
        bail!("--hop-period-us must be positive");
    }
    let part = |p: Part| opts.only.is_none_or(|o| o == p);
    let scenario_path = opts.scenario.as_path();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let base = bench_scenario(scenario_path, frames)?;
    let cpus = trifocal_runtime::process::available_cpus();
    let mut results = Vec::new();

    if part(Part::InProcess) {
        eprintln!("[1/4] in-process chain, {frames} frames, back to back ...");
        results.push(in_process(&base, None)?);
        let period = Duration::from_secs_f64(PIPELINE_PERIOD_S);
        eprintln!(
            "[1/4] in-process chain, {frames} frames, paced at {} ms ...",
            PIPELINE_PERIOD_S * 1e3
        );
        results.push(in_process(&base, Some(period))?);
    }

    // CPU of (camera, tensor, control, plant); "recorded": no placement, with the recorder
    // (run --record), right after the same run without it.
    let placements: Vec<(&'static str, Option<[usize; 4]>)> = {
        let mut v = vec![
            ("none", None),
            (RECORDED, None),
            ("one-core", Some([0, 0, 0, 0])),
        ];
        if cpus > 1 {
            v.push(("spread", Some([0, 1, 0, 1])));
        }
        v
    };
    let placements = if part(Part::Pipeline) {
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
        if placement == RECORDED {
            scenario
                .services
                .spec_mut(trifocal_runtime::graph::RECORDER);
        }
        if let Some(cpus) = affinity {
            for (service, cpu) in ["camera", "tensor", "control", "plant"]
                .into_iter()
                .zip(cpus)
            {
                scenario.services.spec_mut(service).cpu = Some(cpu);
            }
        }
        let dir = out.join(format!("pipeline-{placement}"));
        let _claim = crate::rundir::claim(&dir)?;
        let domain = format!("bench{}_{i}", std::process::id());
        results.push(pipeline(&scenario, &domain, &dir, placement)?);
    }

    let hop_placements: &[(&'static str, usize)] = match (part(Part::Hops), cpus > 1) {
        (false, _) => &[],
        (true, true) => &[("same-core", 0), ("cross-core", 1)],
        (true, false) => &[("same-core", 0)],
    };
    for (step, transport) in [(3, Transport::Iceoryx2), (4, Transport::UnixSocket)] {
        for &(placement, receiver_cpu) in hop_placements {
            let what = transport.label();
            eprintln!("[{step}/4] {what} hop, {placement}, {frames} samples ...");
            let period = opts.hop_period;
            results.push(hop::hop(
                transport,
                Payload::Frame,
                placement,
                receiver_cpu,
                frames,
                period,
                out,
            )?);
        }
    }
    // Images, at a camera's pace: 0.5, 2 and 8 MiB each way, and the 12 KiB frame at the same
    // period for the comparison (the wake-up cost depends on the period).
    // Fewer samples than the frame hops': each costs 30 ms of wall time (300 at most, ~2 min
    // for the 14 configurations).
    let image_count = (frames / 20).clamp(20, 300);
    let image_period = Duration::from_millis(IMAGE_HOP_PERIOD_MS);
    for &(placement, receiver_cpu) in hop_placements {
        let mut payloads = vec![(Transport::Iceoryx2, Payload::Frame)];
        for (width, height) in IMAGE_SIZES {
            for transport in [Transport::Iceoryx2, Transport::UnixSocket] {
                payloads.push((transport, Payload::Image { width, height }));
            }
        }
        for (transport, payload) in payloads {
            eprintln!(
                "[5/5] {} hop of {} KiB at {IMAGE_HOP_PERIOD_MS} ms, {placement}, {image_count} samples ...",
                transport.label(),
                payload.bytes() / 1024
            );
            let mut r = hop::hop(
                transport,
                payload,
                placement,
                receiver_cpu,
                image_count,
                image_period,
                out,
            )?;
            if payload == Payload::Frame {
                r.name = format!("hop-frame-iceoryx2-{placement}-{IMAGE_HOP_PERIOD_MS}ms");
            }
            results.push(r);
        }
    }

    let derived = derive(&results);
    for r in &results {
        let mut text = Vec::new();
        write_hgrm(&mut text, &r.histogram)?;
        let path = out.join(format!("{}.hgrm", r.name));
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let report = Report {
        date: date(),
        machine: machine(),
        frames,
        pipeline_period_s: PIPELINE_PERIOD_S,
        hop_period_s: opts.hop_period.as_secs_f64(),
        budget_s: BUDGET_S,
        recorder_cost: recorder_cost(&results),
        results,
        derived,
    };
    let json = serde_json::to_string_pretty(&report)?;
    let path = out.join("latency.json");
    std::fs::write(&path, json).with_context(|| format!("cannot write {}", path.display()))?;
    let curves: Vec<(String, Vec<(f64, f64)>)> = report
        .results
        .iter()
        .map(|r| (r.name.clone(), percentile_curve(&r.histogram)))
        .collect();
    trifocal_pipeline::report::write_latency_plot(out, &curves).map_err(anyhow::Error::msg)?;
    print_table(&report);
    println!("  results: {}", out.display());
    Ok(())
}

/// The scenario of every configuration: the given one at a 10 ms period, a quicker initial
/// move, and `frames` law steps.
fn bench_scenario(path: &Path, frames: u64) -> anyhow::Result<Scenario> {
    let overrides = [
        format!("timing.period_s={PIPELINE_PERIOD_S}"),
        "initial_move.speed_mps=0.5".to_string(),
        format!("t_end_s={}", frames as f64 * PIPELINE_PERIOD_S),
    ];
    crate::run::load_scenario(path, &overrides)
}

/// The in-process chain, back to back (`pace` = None) or one frame per `pace`.
fn in_process(scenario: &Scenario, pace: Option<Duration>) -> anyhow::Result<BenchResult> {
    let before = process::own_cpu_s();
    let record = match pace {
        None => run_in_process(scenario)?,
        Some(period) => run_in_process_paced(scenario, period)?,
    };
    let cpu = process::own_cpu_s() - before;
    let name = if pace.is_some() {
        "in-process-paced"
    } else {
        "in-process"
    };
    let mut r = BenchResult::new(
        name,
        "in-process",
        "function calls",
        if pace.is_some() { "paced" } else { "none" },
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
) -> anyhow::Result<BenchResult> {
    let run = multi::run_multi_process(scenario, domain, dir)?;
    if let Some(e) = run.aborted {
        return Err(e.into());
    }
    let record = run.record;
    let summary = trifocal_pipeline::output::Summary::new(
        &format!("bench-pipeline-{placement}"),
        scenario,
        "multi-process",
        &record,
    );
    trifocal_pipeline::report::write_run_dir(dir, &summary.scenario, scenario, &summary, &record)?;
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

fn derive(results: &[BenchResult]) -> Option<Derived> {
    // The floor paced as the pipeline (same idle time between frames), else the back-to-back
    // one.
    let floor = results
        .iter()
        .find(|r| r.name == "in-process-paced")
        .or_else(|| results.iter().find(|r| r.kind == "in-process"))?;
    let best = results
        .iter()
        .filter(|r| r.kind == "pipeline" && r.placement != RECORDED)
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
        floor: floor.name.clone(),
        ipc_overhead_us: [0, 1, 2, 3, 4].map(|i| b[i] - f[i]),
        hops_implied: (b[0] - f[0]) / hop.p50_us,
        budget_margin_at_p999: BUDGET_S * 1e6 / best.p999_us,
        image_8mib_over_frame_p50: {
            let same_core = |r: &&BenchResult| {
                r.kind == "hop" && r.transport == "iceoryx2" && r.placement == "same-core"
            };
            let eight = results
                .iter()
                .filter(same_core)
                .find(|r| r.payload_bytes == 8 << 20);
            let frame = results
                .iter()
                .filter(same_core)
                .find(|r| r.name.starts_with("hop-frame-"));
            eight.zip(frame).map(|(e, f)| e.p50_us / f.p50_us)
        },
    })
}

fn print_table(report: &Report) {
    print_results(report);
    if let Some(c) = &report.recorder_cost {
        println!(
            "recorder cost (pipeline-{RECORDED} minus pipeline-none): p50 {:+.1} us, p99.9 {:+.1} us, CPU {:+.2} s",
            c.p50_us, c.p999_us, c.cpu_s
        );
    }
}

fn print_results(report: &Report) {
    println!(
        "latency, {} ({}), {} frames; pipeline at {} ms, hops at {} ms",
        report.date,
        report.machine,
        report.frames,
        report.pipeline_period_s * 1e3,
        report.hop_period_s * 1e3
    );
    println!(
        "| configuration | transport | placement | payload | count | p50 | p90 | p99 | p99.9 | max | CPU |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for r in &report.results {
        let payload = match r.payload_bytes {
            0 => "-".to_string(),
            b if b >= 1 << 20 => format!("{:.1} MiB", b as f64 / (1 << 20) as f64),
            b => format!("{:.0} KiB", b as f64 / 1024.0),
        };
        println!(
            "| {} | {} | {} | {} | {} | {:.1} us | {:.1} us | {:.1} us | {:.1} us | {:.1} us | {:.2} s |",
            r.name,
            r.transport,
            r.placement,
            payload,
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
            "IPC overhead (pipeline-{} minus {}): p50 {:.1} us, p90 {:.1}, p99 {:.1}, p99.9 {:.1}, max {:.1}; = {:.1} raw hops at p50; budget margin at p99.9: {:.0}x",
            d.best_placement,
            d.floor,
            o[0],
            o[1],
            o[2],
            o[3],
            o[4],
            d.hops_implied,
            d.budget_margin_at_p999
        );
        if let Some(ratio) = d.image_8mib_over_frame_p50 {
            println!(
                "image hop: 8 MiB over iceoryx2 at {ratio:.2}x the 12 KiB frame hop's p50 (same core, {IMAGE_HOP_PERIOD_MS} ms)"
            );
        }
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
