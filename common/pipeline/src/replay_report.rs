//! What a replay of a recording measured, frame by frame (`replay.csv`) and in sum
//! (`replay.json`): the features tracked and those the tensor used, the pose recovered from the tensor (with the
//! scale the virtual target recovered), the command control would send, and, when the
//! recording has ground truth, the pose's error against it. The run is open loop: the robot
//! drove as recorded, whatever control commanded.

use std::io::{self, Write};
use std::path::Path;

use serde::Serialize;
use trifocal_geometry::tensor::PlanarPose;

use crate::runner::RunRecord;

/// Below this distance to the goal the recovered position is left out of the statistics: the
/// lateral angle psi = atan(x / y) is 0/0 at the goal (docs/METHOD.md 3.7).
pub const NEAR_GOAL_M: f64 = 0.5;

/// One frame of a replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplayRow {
    pub seq: u64,
    /// Controller time, s (NaN before t = 0).
    pub t_s: f64,
    pub phase: &'static str,
    /// Features of the frame (tracked) and those the tensor's robust estimate kept.
    pub features_tracked: usize,
    pub features_used: usize,
    /// The tensor's estimate of the frame: how well it was determined.
    pub tensor: Option<crate::runner::TensorQuality>,
    /// From the tensor, from t = 0 on.
    pub estimate: Option<PlanarPose>,
    /// The recording's pose of the frame played.
    pub truth: Option<PlanarPose>,
    pub v_mps: f64,
    pub w_radps: f64,
}

impl ReplayRow {
    /// Position (m) and heading (rad) error of the estimate against the truth.
    pub fn error(&self) -> Option<(f64, f64)> {
        let (e, t) = (self.estimate?, self.truth?);
        let heading = trifocal_control::wrap(e.phi - t.phi);
        Some(((e.x - t.x).hypot(e.y - t.y), heading))
    }
}

/// Statistics of one error over the frames that have it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ErrorStats {
    pub frames: usize,
    pub median: f64,
    pub p95: f64,
    pub max: f64,
}

impl ErrorStats {
    fn of(mut values: Vec<f64>) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
        Some(Self {
            frames: values.len(),
            median: at(0.5),
            p95: at(0.95),
            max: values[values.len() - 1],
        })
    }
}

/// `replay.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplaySummary {
    pub frames: usize,
    /// Why the run ended early (features lost, estimation failed ...), if it did.
    pub failure: Option<String>,
    /// Frames with a pose from the tensor (from t = 0 on).
    pub estimated: usize,
    pub ground_truth: bool,
    /// Position error of the estimate, m, farther than [`NEAR_GOAL_M`] from the goal.
    pub position_error_m: Option<ErrorStats>,
    /// Position error relative to the distance to the goal, same frames.
    pub relative_position_error: Option<ErrorStats>,
    /// Heading error of the estimate, deg, every estimated frame.
    pub heading_error_deg: Option<ErrorStats>,
    /// The last estimated frame's errors, m and deg.
    pub last_position_error_m: Option<f64>,
    pub last_heading_error_deg: Option<f64>,
}

/// A replay's frames and their errors.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayReport {
    pub rows: Vec<ReplayRow>,
    pub summary: ReplaySummary,
}

impl ReplayReport {
    /// The report of a run that replayed a recording; `truth`: the recording's poses, frame
    /// by frame, when it has them (frame `seq` is the image the step was computed from).
    pub fn new(run: &RunRecord, truth: Option<&[PlanarPose]>) -> Self {
        let ground_truth = truth.is_some();
        let alpha = run.virtual_target.map(|vt| vt.alpha);
        let rows: Vec<ReplayRow> = run
            .steps
            .iter()
            .map(|s| ReplayRow {
                seq: s.seq,
                t_s: s.telemetry.t_s,
                phase: s.phase.label(),
                features_tracked: s.features_tracked,
                features_used: s.telemetry.features_used,
                tensor: s.tensor,
                estimate: alpha.and_then(|a| s.estimated_pose(a)),
                truth: truth.and_then(|t| t.get(s.seq as usize).copied()),
                v_mps: s.command.v,
                w_radps: s.command.w,
            })
            .collect();
        let far = |r: &&ReplayRow| r.truth.is_some_and(|t| t.x.hypot(t.y) > NEAR_GOAL_M);
        let position = rows
            .iter()
            .filter(far)
            .filter_map(|r| r.error().map(|e| e.0))
            .collect();
        let relative = rows
            .iter()
            .filter(far)
            .filter_map(|r| {
                let t = r.truth?;
                Some(r.error()?.0 / t.x.hypot(t.y))
            })
            .collect();
        let heading = rows
            .iter()
            .filter_map(|r| r.error().map(|e| e.1.to_degrees().abs()))
            .collect();
        let last = rows.iter().rev().find_map(ReplayRow::error);
        let summary = ReplaySummary {
            frames: rows.len(),
            failure: run.failure.as_ref().map(ToString::to_string),
            estimated: rows.iter().filter(|r| r.estimate.is_some()).count(),
            ground_truth,
            position_error_m: ErrorStats::of(position),
            relative_position_error: ErrorStats::of(relative),
            heading_error_deg: ErrorStats::of(heading),
            last_position_error_m: last.map(|e| e.0),
            last_heading_error_deg: last.map(|e| e.1.to_degrees().abs()),
        };
        Self { rows, summary }
    }

    /// `replay.csv` and `replay.json` into `dir`.
    pub fn write(&self, dir: &Path) -> io::Result<()> {
        let mut csv = io::BufWriter::new(std::fs::File::create(dir.join("replay.csv"))?);
        self.write_csv(&mut csv)?;
        csv.flush()?;
        let json = serde_json::to_string_pretty(&self.summary).map_err(io::Error::other)?;
        std::fs::write(dir.join("replay.json"), json)
    }

    /// One row per frame; empty cells where a value is not defined.
    pub fn write_csv(&self, mut out: impl Write) -> io::Result<()> {
        writeln!(
            out,
            "seq,t_s,phase,features_tracked,features_used,tensor_rms_residual,\
             tensor_singular_ratio,est_x_m,est_y_m,est_phi_deg,true_x_m,true_y_m,\
             true_phi_deg,position_error_m,heading_error_deg,v_mps,w_dps"
        )?;
        let cell = |v: Option<f64>| {
            v.filter(|v| !v.is_nan())
                .map_or(String::new(), |v| format!("{v}"))
        };
        for r in &self.rows {
            let pose = |p: Option<PlanarPose>| {
                [
                    cell(p.map(|p| p.x)),
                    cell(p.map(|p| p.y)),
                    cell(p.map(|p| p.phi.to_degrees())),
                ]
                .join(",")
            };
            let e = r.error();
            writeln!(
                out,
                "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                r.seq,
                cell(Some(r.t_s)),
                r.phase,
                r.features_tracked,
                r.features_used,
                cell(r.tensor.map(|t| t.rms_residual)),
                cell(r.tensor.map(|t| t.singular_ratio)),
                pose(r.estimate),
                pose(r.truth),
                cell(e.map(|e| e.0)),
                cell(e.map(|e| e.1.to_degrees())),
                cell(Some(r.v_mps)),
                cell(Some(r.w_radps.to_degrees())),
            )?;
        }
        Ok(())
    }
}
