//! The run's outputs shared by the in-process and multi-process modes: `steps.csv` (one writer,
//! so the two modes can be compared byte for byte) and the summary (`summary.json`).

use std::io::{self, Write};

use hdrhistogram::Histogram;
use serde::Serialize;
use trifocal_geometry::camera::ModelKind;
use trifocal_geometry::tensor::PlanarPose;

use crate::runner::{RunRecord, StepRecord};
use crate::scenario::Scenario;

/// Header of `steps.csv`. Angles in degrees; empty cells where a value is undefined (the
/// outputs before t = 0).
pub const STEPS_HEADER: &str =
    "seq,t_s,x_m,y_m,phi_deg,v_mps,w_dps,xi1,xi2,xi1d,xi2d,psi_deg,features_used,phase";

/// Writes `steps.csv`.
pub fn write_steps_csv(mut out: impl Write, steps: &[StepRecord]) -> io::Result<()> {
    writeln!(out, "{STEPS_HEADER}")?;
    for s in steps {
        write_step_row(&mut out, s)?;
    }
    Ok(())
}

/// One row of `steps.csv` (what [`write_steps_csv`] writes for each step, and a
/// [`StepLog`](crate::steps::StepLog) as each step arrives).
pub fn write_step_row(mut out: impl Write, s: &StepRecord) -> io::Result<()> {
    let t = &s.telemetry;
    writeln!(
        out,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        s.seq,
        Cell(t.t_s),
        Cell(s.pose.x),
        Cell(s.pose.y),
        Cell(s.pose.phi.to_degrees()),
        Cell(s.command.v),
        Cell(s.command.w.to_degrees()),
        Cell(t.xi1),
        Cell(t.xi2),
        Cell(t.xi1d),
        Cell(t.xi2d),
        Cell(t.psi.to_degrees()),
        t.features_used,
        s.phase.label()
    )
}

/// Shortest representation that reads back to the same f64 (deterministic), empty for NaN;
/// written in place (no `String` per cell: a long run writes millions).
struct Cell(f64);

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_nan() {
            Ok(())
        } else {
            write!(f, "{}", self.0)
        }
    }
}

/// Writes a latency histogram (recorded in nanoseconds) as HdrHistogram's percentile
/// distribution text (`.hgrm`), values in microseconds, so HdrHistogram's plotter reads it.
pub fn write_hgrm(mut out: impl Write, h: &Histogram<u64>) -> io::Result<()> {
    const US: f64 = 1e3;
    writeln!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    )?;
    let mut total = 0u64;
    for v in h.iter_quantiles(5) {
        total += v.count_since_last_iteration();
        let q = v.quantile_iterated_to();
        let inverse = if q < 1.0 {
            format!("{:14.2}", 1.0 / (1.0 - q))
        } else {
            String::new()
        };
        writeln!(
            out,
            "{:12.3} {:2.12} {:10} {inverse}",
            v.value_iterated_to() as f64 / US,
            q,
            total
        )?;
    }
    writeln!(
        out,
        "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]",
        h.mean() / US,
        h.stdev() / US
    )?;
    writeln!(
        out,
        "#[Max     = {:12.3}, Total count    = {:12}]",
        h.max() as f64 / US,
        h.len()
    )?;
    // HdrHistogram's sub-bucket count: the power of two covering 2 * 10^significant digits.
    let sub_buckets = (2.0 * 10f64.powi(h.sigfig() as i32)).log2().ceil().exp2() as u64;
    writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        h.buckets(),
        sub_buckets
    )
}

/// Percentiles of one latency histogram, microseconds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Percentiles {
    pub fn of(h: &Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        Self {
            count: h.len(),
            p50: us(h.value_at_quantile(0.5)),
            p90: us(h.value_at_quantile(0.9)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            max: us(h.max()),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseOut {
    pub x_m: f64,
    pub y_m: f64,
    pub phi_deg: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorOut {
    pub position_m: f64,
    pub orientation_deg: f64,
}

/// End to end, then each stage (or process) by name, in pipeline order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LatencyOut {
    pub end_to_end: Percentiles,
    #[serde(flatten)]
    pub stages: InOrder<Percentiles>,
}

/// Named values that serialise as a map in their own order (a `BTreeMap` would sort them).
#[derive(Clone, Debug, PartialEq)]
pub struct InOrder<T>(pub Vec<(String, T)>);

impl<T: Serialize> Serialize for InOrder<T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(self.0.iter().map(|(k, v)| (k, v)))
    }
}

/// What the method recovered at t = 0.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VirtualTargetOut {
    pub normaliser: String,
    pub phi1_deg: f64,
    pub phi2_0_deg: f64,
    pub alpha: f64,
    pub virtual_height_m: f64,
    pub points: usize,
}

/// The approach of a start beside the target, read from the steps (so in-process and
/// multi-process runs report it alike).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ApproachOut {
    /// Time spent driving to the waypoint, s.
    pub go_s: f64,
    /// Time spent turning in place to the law's heading, s.
    pub turn_s: f64,
    /// Path length driven during the approach, m.
    pub path_m: f64,
    /// When the law took over (s after t = 0); `None` when the run ended during the approach.
    pub handover_s: Option<f64>,
}

impl ApproachOut {
    /// `None` when no step was an approach step. Times count every step from the first go step
    /// to the first turn step, and from there to the hand-over (skipped frames included).
    pub fn of(steps: &[StepRecord], ts: f64) -> Option<Self> {
        Self::of_log(
            &crate::steps::StepLog::from_steps(steps.iter().copied()),
            ts,
        )
    }

    /// The same from a log's running aggregates (every step, also those it did not keep).
    pub fn of_log(log: &crate::steps::StepLog, ts: f64) -> Option<Self> {
        let a = log.approach();
        let first = a.first?;
        let end = a.end.map_or(log.count(), |(i, _)| i);
        let turn = a.turn.unwrap_or(end);
        Some(Self {
            go_s: (turn - first) as f64 * ts,
            turn_s: (end - turn) as f64 * ts,
            path_m: a.sum_abs_v * ts,
            handover_s: a.end.map(|(_, t)| t),
        })
    }
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub description: String,
    /// `in-process` or `multi-process`.
    pub mode: String,
    pub camera: String,
    pub seed: u64,
    pub noise_px: f64,
    pub steps: usize,
    pub final_pose: PoseOut,
    pub final_error: ErrorOut,
    pub converged: bool,
    pub failure: Option<String>,
    pub warning: Option<String>,
    pub max_abs_v_mps: f64,
    pub max_abs_w_dps: f64,
    pub virtual_target: Option<VirtualTargetOut>,
    /// The approach, when the run had one.
    pub approach: Option<ApproachOut>,
    pub latency_us: LatencyOut,
    pub budget_s: f64,
    pub within_budget: bool,
    pub simulation_wall_s: f64,
    /// Multi-process runs: CPU time per process, and of the services together.
    pub cpu: Option<CpuOut>,
    /// Multi-process runs: heap allocations of each service over the second half of the run
    /// (the steady state; 0 expected).
    pub steady_state: Option<std::collections::BTreeMap<String, SteadyOut>>,
    /// Multi-process runs with a recorder: `run.mcap` against what was sent.
    pub recording: Option<RecordingOut>,
    /// Multi-process runs: the services restarted during the run and the frames lost.
    pub restarts: Option<RestartsOut>,
}

/// Restarts in the summary (`[services.<name>] restart = "on-failure"`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RestartsOut {
    /// Per service that may restart: how many times it was started again.
    pub per_service: std::collections::BTreeMap<String, u32>,
    /// Every restart together.
    pub total: u32,
    /// Frames whose step was lost with a dead process: lockstep, the frame in flight (exposed
    /// again once the stage was back); realtime, the frames exposed until the restarted
    /// stage's first step.
    pub frames_lost: u64,
}

/// A run's recording in the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RecordingOut {
    pub file: String,
    pub bytes: u64,
    /// Messages written, every topic together.
    pub messages: u64,
    /// Messages sent that the file lacks (0 expected in lockstep).
    pub lost: u64,
    /// Every message sent is in the file.
    pub complete: bool,
    /// Per topic: written and sent (`null`: a process of the user's own keeps no count).
    pub topics: std::collections::BTreeMap<String, TopicRecordingOut>,
    pub problem: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopicRecordingOut {
    pub written: u64,
    pub sent: Option<u64>,
}

/// A service's steady state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SteadyOut {
    pub frames: u64,
    pub heap_allocations: u64,
    /// Samples it sent meanwhile: iceoryx2 0.10 allocates one block per loan, so
    /// `heap_allocations == samples_sent` means none of our own.
    pub samples_sent: u64,
}

/// CPU use of a multi-process run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CpuOut {
    /// CPU time (user + system) per process, s.
    pub per_process_s: std::collections::BTreeMap<String, f64>,
    /// The services together (every process but the launcher), s.
    pub services_s: f64,
    /// Wall time the services lived (first spawn to the last one reaped), s.
    pub wall_s: f64,
    /// `services_s / wall_s` in percent of one core.
    pub services_percent_of_one_core: f64,
}

/// Heading wrapped to [-180, 180) degrees.
fn wrap_deg(phi: f64) -> f64 {
    trifocal_control::wrap(phi).to_degrees()
}

impl Summary {
    pub fn new(scenario_name: &str, scenario: &Scenario, mode: &str, run: &RunRecord) -> Self {
        let p: PlanarPose = run.final_pose;
        let position_m = p.x.hypot(p.y);
        let orientation_deg = wrap_deg(p.phi).abs();
        let converged = run.failure.is_none()
            && position_m <= scenario.tolerance.position_m
            && orientation_deg <= scenario.tolerance.orientation_deg;
        let budget_s = scenario.timing.period_s;
        let within_budget = run.latency.end_to_end.is_empty()
            || (run.latency.end_to_end.max() as f64) < budget_s * 1e9;
        let camera = match (scenario.camera.model, scenario.camera.zeta) {
            (ModelKind::Perspective, _) => "perspective".to_string(),
            (ModelKind::Unified, Some(1.0)) => "paracatadioptric (unified, zeta = 1)".into(),
            (ModelKind::Unified, Some(z)) => format!("unified, zeta = {z}"),
            (ModelKind::Unified, None) => "unified".into(),
        };
        Self {
            scenario: scenario_name.to_string(),
            description: scenario.description.clone(),
            mode: mode.to_string(),
            camera,
            seed: scenario.seed,
            noise_px: scenario.noise_px,
            steps: run.steps.count() as usize,
            final_pose: PoseOut {
                x_m: p.x,
                y_m: p.y,
                phi_deg: wrap_deg(p.phi),
            },
            final_error: ErrorOut {
                position_m,
                orientation_deg,
            },
            converged,
            failure: run.failure.as_ref().map(|f| f.to_string()),
            warning: scenario.domain_warning(),
            max_abs_v_mps: run.steps.max_abs_v(),
            max_abs_w_dps: run.steps.max_abs_w().to_degrees(),
            virtual_target: run.virtual_target.as_ref().map(|vt| VirtualTargetOut {
                normaliser: vt.normaliser.to_string(),
                phi1_deg: vt.phi1.to_degrees(),
                phi2_0_deg: vt.phi2_0.to_degrees(),
                alpha: vt.alpha,
                virtual_height_m: vt.virtual_height_m,
                points: vt.points,
            }),
            approach: ApproachOut::of_log(&run.steps, scenario.timing.period_s),
            latency_us: LatencyOut {
                end_to_end: Percentiles::of(&run.latency.end_to_end),
                stages: InOrder(
                    run.latency
                        .stages
                        .iter()
                        .map(|(name, h)| (name.clone(), Percentiles::of(h)))
                        .collect(),
                ),
            },
            budget_s,
            within_budget,
            simulation_wall_s: run.wall_s,
            steady_state: run.processes.as_ref().map(|p| {
                p.steady_state
                    .iter()
                    .map(|(name, frames, allocations, sent)| {
                        let out = SteadyOut {
                            frames: *frames,
                            heap_allocations: *allocations,
                            samples_sent: *sent,
                        };
                        (name.clone(), out)
                    })
                    .collect()
            }),
            cpu: run.processes.as_ref().map(|c| {
                let services_s = c
                    .per_process
                    .iter()
                    .filter(|(name, _)| name != "launcher")
                    .map(|(_, s)| s)
                    .sum::<f64>();
                CpuOut {
                    per_process_s: c.per_process.iter().cloned().collect(),
                    services_s,
                    wall_s: c.wall_s,
                    services_percent_of_one_core: 100.0 * services_s / c.wall_s.max(1e-9),
                }
            }),
            recording: run
                .processes
                .as_ref()
                .and_then(|p| p.recording.as_ref())
                .map(|r| RecordingOut {
                    file: r.file.clone(),
                    bytes: r.bytes,
                    messages: r.topics.iter().map(|(_, w, _)| w).sum(),
                    lost: r.lost(),
                    complete: r.complete(),
                    topics: r
                        .topics
                        .iter()
                        .map(|(t, written, sent)| {
                            let out = TopicRecordingOut {
                                written: *written,
                                sent: *sent,
                            };
                            (t.clone(), out)
                        })
                        .collect(),
                    problem: r.problem.clone(),
                }),
            restarts: run.processes.as_ref().map(|p| RestartsOut {
                per_service: p.restarts.iter().cloned().collect(),
                total: p.restarts.iter().map(|(_, n)| n).sum(),
                frames_lost: p.frames_lost,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hgrm_lists_rising_percentiles_up_to_the_total() {
        let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).unwrap();
        for ns in 1..=1000u64 {
            h.record(ns * 1000).unwrap(); // 1 us .. 1 ms
        }
        let mut text = Vec::new();
        write_hgrm(&mut text, &h).unwrap();
        let text = String::from_utf8(text).unwrap();
        let rows: Vec<(f64, f64, u64)> = text
            .lines()
            .skip(2)
            .take_while(|l| !l.starts_with('#'))
            .map(|l| {
                let c: Vec<&str> = l.split_whitespace().collect();
                (
                    c[0].parse().unwrap(),
                    c[1].parse().unwrap(),
                    c[2].parse().unwrap(),
                )
            })
            .collect();
        assert!(rows.len() > 20);
        assert!(
            rows.windows(2)
                .all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1 && w[0].2 <= w[1].2)
        );
        let last = rows.last().unwrap();
        assert_eq!((last.1, last.2), (1.0, 1000));
        assert!((last.0 - 1000.0).abs() < 1.0, "max {} us", last.0);
        assert!(text.contains("Total count    =         1000"));
        assert!(text.contains("SubBuckets     =         2048"));
    }
}
