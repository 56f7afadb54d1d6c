//! The figures against time: the pose, the velocities and the outputs with their desired
//! trajectories, on one time axis (t = 0 at C2(0), the initial move before it).

use std::ops::Range;

use plotters::coord::Shift;
use plotters::prelude::*;

use trifocal_geometry::tensor::PlanarPose;

use super::Data;
use super::canvas::*;
// Ours, not plotters' colours of the same names.
use super::canvas::{BLUE, GREY, RED};
use crate::runner::StepRecord;

/// The time of every step, s from t = 0 (negative during the initial move).
pub(super) struct TimeAxis {
    pub(super) t: Vec<f64>,
    /// Loop period, s (1 when the axis counts frames).
    pub(super) period: f64,
    pub(super) desc: &'static str,
}

impl TimeAxis {
    /// Telemetry gives t_s from t = 0 on; the steps before (the initial move) have NaN and are
    /// placed at whole periods before the first timed step. The period is the median of
    /// `dt / dseq` over consecutive timed steps (robust to jitter in real-time runs). Without two
    /// timed steps the axis counts frames.
    pub(super) fn new(steps: &[StepRecord]) -> Self {
        let timed: Vec<&StepRecord> = steps
            .iter()
            .filter(|s| s.telemetry.t_s.is_finite())
            .collect();
        let mut rates: Vec<f64> = timed
            .windows(2)
            .filter(|w| w[1].seq > w[0].seq)
            .map(|w| (w[1].telemetry.t_s - w[0].telemetry.t_s) / (w[1].seq - w[0].seq) as f64)
            .filter(|r| r.is_finite() && *r > 0.0)
            .collect();
        rates.sort_by(f64::total_cmp);
        let period = rates.get(rates.len() / 2).copied();
        let Some(anchor) = timed.first() else {
            let seq0 = steps.first().map_or(0, |s| s.seq);
            return Self {
                t: steps.iter().map(|s| frames_between(seq0, s.seq)).collect(),
                period: 1.0,
                desc: "frame (t = 0 was not reached)",
            };
        };
        let (seq0, t0) = (anchor.seq, anchor.telemetry.t_s);
        match period {
            Some(ts) => Self {
                t: steps
                    .iter()
                    .map(|s| {
                        if s.telemetry.t_s.is_finite() {
                            s.telemetry.t_s
                        } else {
                            t0 + frames_between(seq0, s.seq) * ts
                        }
                    })
                    .collect(),
                period: ts,
                desc: "t (s), t = 0 at C2(0)",
            },
            None => Self {
                t: steps.iter().map(|s| frames_between(seq0, s.seq)).collect(),
                period: 1.0,
                desc: "frames since t = 0",
            },
        }
    }
}

pub(super) fn frames_between(from: u64, to: u64) -> f64 {
    to as f64 - from as f64
}

impl Data<'_> {
    pub(super) fn draw_pose<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
        let area = self.titled(root, "pose")?;
        let poses = self.poses();
        let t: Vec<f64> = self.time.t.iter().copied().chain(self.t_final).collect();
        let series = |f: fn(&PlanarPose) -> f64| -> Vec<(f64, f64)> {
            t.iter().zip(&poses).map(|(&t, p)| (t, f(&p.0))).collect()
        };
        let panels = [
            ("x (m)", series(|p| p.x)),
            ("y (m)", series(|p| p.y)),
            ("φ (deg)", series(|p| p.phi.to_degrees())),
        ];
        let x_range = time_range(t.iter().copied());
        let parts = area.split_evenly((panels.len(), 1));
        for (i, ((desc, pts), part)) in panels.into_iter().zip(&parts).enumerate() {
            let last = i + 1 == parts.len();
            let series = [Series::solid("", BLUE, pts)];
            self.panel(part, x_range.clone(), desc, last, &series, Some(0.0))?;
        }
        Ok(())
    }

    /// The pose the tensor measured (with the recovered scale) against the ground truth: what
    /// the law saw. In a replay of a recording, the vision half's error.
    pub(super) fn draw_estimate<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
        let area = self.titled(root, "pose from the tensor against the ground truth")?;
        let alpha = self.run.virtual_target.map_or(f64::NAN, |vt| vt.alpha);
        let t = &self.time.t;
        let steps = &self.run.steps;
        type Curve = Vec<(f64, f64)>;
        let panel = |f: fn(&PlanarPose) -> f64| -> (Curve, Curve) {
            let truth = t.iter().zip(steps).map(|(&t, s)| (t, f(&s.pose))).collect();
            let measured = t
                .iter()
                .zip(steps)
                .filter_map(|(&t, s)| Some((t, f(&s.estimated_pose(alpha)?))))
                .collect();
            (truth, measured)
        };
        let panels = [
            ("x (m)", panel(|p| p.x)),
            ("y (m)", panel(|p| p.y)),
            ("φ (deg)", panel(|p| p.phi.to_degrees())),
        ];
        let x_range = time_range(t.iter().copied());
        let parts = area.split_evenly((panels.len(), 1));
        for (i, ((desc, (truth, measured)), part)) in panels.into_iter().zip(&parts).enumerate() {
            let last = i + 1 == parts.len();
            let series = [
                Series::solid("ground truth", BLUE, truth),
                Series::dashed("from the tensor", RED, measured),
            ];
            self.panel(part, x_range.clone(), desc, last, &series, Some(0.0))?;
        }
        Ok(())
    }

    pub(super) fn draw_velocities<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
        let area = self.titled(root, "velocities")?;
        let steps = &self.run.steps;
        let t = &self.time.t;
        let v: Vec<_> = t
            .iter()
            .zip(steps)
            .map(|(&t, s)| (t, s.command.v))
            .collect();
        let w: Vec<_> = t
            .iter()
            .zip(steps)
            .map(|(&t, s)| (t, s.command.w.to_degrees()))
            .collect();
        let x_range = time_range(t.iter().copied());
        let parts = area.split_evenly((2, 1));
        self.panel(
            &parts[0],
            x_range.clone(),
            "v (m/s)",
            false,
            &[Series::solid("", BLUE, v)],
            Some(0.0),
        )?;
        self.panel(
            &parts[1],
            x_range,
            "ω (deg/s)",
            true,
            &[Series::solid("", BLUE, w)],
            Some(0.0),
        )
    }

    pub(super) fn draw_outputs<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
        let area = self.titled(root, "outputs and desired trajectories")?;
        let steps = &self.run.steps;
        let t = &self.time.t;
        let get = |f: fn(&StepRecord) -> f64| -> Vec<(f64, f64)> {
            t.iter().zip(steps).map(|(&t, s)| (t, f(s))).collect()
        };
        let xi1 = get(|s| s.telemetry.xi1);
        let xi1d = get(|s| s.telemetry.xi1d);
        let xi2 = get(|s| s.telemetry.xi2);
        let xi2d = get(|s| s.telemetry.xi2d);
        // Only where some output is defined (t >= 0).
        let x_range = time_range(
            [&xi1, &xi1d, &xi2, &xi2d]
                .into_iter()
                .flatten()
                .filter(|p| p.1.is_finite())
                .map(|p| p.0),
        );
        let parts = area.split_evenly((2, 1));
        self.panel(
            &parts[0],
            x_range.clone(),
            "ξ1",
            false,
            &[
                Series::solid("ξ1", BLUE, xi1),
                Series::dashed("ξ1d", RED, xi1d),
            ],
            None,
        )?;
        self.panel(
            &parts[1],
            x_range,
            "ξ2",
            true,
            &[
                Series::solid("ξ2", BLUE, xi2),
                Series::dashed("ξ2d", RED, xi2d),
            ],
            None,
        )
    }

    /// One panel of a time figure; `zero_line`: a dashed vertical line at that t when it is
    /// inside the range (t = 0, the end of the initial move).
    pub(super) fn panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        x_range: Range<f64>,
        y_desc: &str,
        x_desc: bool,
        series: &[Series],
        zero_line: Option<f64>,
    ) -> Result<(), String> {
        let y_range = value_range(
            series
                .iter()
                .flat_map(|s| &s.points)
                .filter(|p| x_range.contains(&p.0) || p.0 == x_range.end)
                .map(|p| p.1),
        );
        let mut chart = ChartBuilder::on(area)
            .margin_top(6)
            .margin_bottom(4)
            .margin_left(10)
            .margin_right(24)
            .x_label_area_size(if x_desc { 48 } else { 26 })
            .y_label_area_size(78)
            .build_cartesian_2d(x_range.clone(), y_range.clone())
            .map_err(err)?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(y_desc)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .axis_desc_style((FONT, DESC_PX))
            .label_style((FONT, LABEL_PX))
            .light_line_style(RGBColor(235, 235, 235))
            .x_labels(12)
            .y_labels(6);
        if x_desc {
            mesh.x_desc(self.time.desc);
        }
        mesh.draw().map_err(err)?;

        if let Some(t0) = zero_line.filter(|t| x_range.start < *t && *t < x_range.end) {
            chart
                .draw_series(DashedLineSeries::new(
                    [(t0, y_range.start), (t0, y_range.end)],
                    6,
                    4,
                    GREY.stroke_width(1),
                ))
                .map_err(err)?;
        }
        // The approach's stretches, shaded behind the curves, each phase labelled once.
        let mut any_label = false;
        let mut labelled: Vec<&str> = Vec::new();
        for &(from, to, phase) in &self.approach_spans {
            let (from, to) = (from.max(x_range.start), to.min(x_range.end));
            if from >= to {
                continue;
            }
            let fill = phase_color(phase).mix(0.15).filled();
            let anno = chart
                .draw_series([Rectangle::new(
                    [(from, y_range.start), (to, y_range.end)],
                    fill,
                )])
                .map_err(err)?;
            if !labelled.contains(&phase) {
                labelled.push(phase);
                any_label = true;
                anno.label(phase)
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 21, y + 5)], fill));
            }
        }
        for s in series {
            let style = s.color.stroke_width(2);
            for (k, run) in finite_runs(&s.points).into_iter().enumerate() {
                let anno = if s.dashed {
                    chart
                        .draw_series(DashedLineSeries::new(run, 8, 5, style))
                        .map_err(err)?
                } else {
                    chart
                        .draw_series(LineSeries::new(run, style))
                        .map_err(err)?
                };
                if k == 0 && !s.label.is_empty() {
                    any_label = true;
                    let dashed = s.dashed;
                    anno.label(s.label).legend(move |(x, y)| {
                        let (a, b) = if dashed { (8, 13) } else { (21, 0) };
                        EmptyElement::at((x, y))
                            + PathElement::new([(0, 0), (a, 0)], style)
                            + PathElement::new([(b, 0), (21, 0)], style)
                    });
                }
            }
        }
        if any_label {
            let pts: Vec<(f64, f64)> = series
                .iter()
                .flat_map(|s| s.points.iter().copied())
                .collect();
            chart
                .configure_series_labels()
                .position(emptiest_corner(&pts, &x_range, &y_range))
                .background_style(WHITE.mix(0.85))
                .border_style(GREY)
                .label_font((FONT, LEGEND_PX))
                .draw()
                .map_err(err)?;
        }
        Ok(())
    }

    // ---- image plane ------------------------------------------------------------------------
}
