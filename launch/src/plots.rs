//! The plots of a run, each as PNG and SVG: the robot's path, its pose and the commanded
//! velocities against time, the controlled outputs with their desired trajectories, and the
//! image plane (initial, target, virtual target and final images), after the paper's Fig. 5.
//!
//! Text is set in the bundled DejaVu Sans (`launch/assets/fonts/`, license beside it), rendered
//! by plotters' pure-Rust `ab_glyph` backend: no fontconfig or freetype is needed at build or
//! run time. The SVG files name the family `sans-serif` and leave the glyphs to the viewer.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use trifocal_geometry::camera::Camera;
use trifocal_geometry::tensor::PlanarPose;
use trifocal_pipeline::runner::{RunRecord, StepRecord};

/// DejaVu Sans 2.37 (Bitstream Vera license with the Arev additions, see
/// `launch/assets/fonts/LICENSE-DejaVu.txt`).
const FONT_TTF: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
/// Size of every figure, px (the SVG's size in user units).
const SIZE: (u32, u32) = (1000, 700);
const FONT: &str = "sans-serif";
const TITLE_PX: u32 = 24;
const DESC_PX: u32 = 17;
const LABEL_PX: u32 = 14;
const LEGEND_PX: u32 = 15;

/// Colours (Tableau 10).
const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const RED: RGBColor = RGBColor(214, 39, 40);
const PURPLE: RGBColor = RGBColor(148, 103, 189);
const BROWN: RGBColor = RGBColor(140, 86, 75);
const CYAN: RGBColor = RGBColor(23, 190, 207);
const GREY: RGBColor = RGBColor(127, 127, 127);
const DARK: RGBColor = RGBColor(40, 40, 40);

/// Writes `path`, `pose`, `velocities`, `outputs` and `image`, each as `.png` and `.svg`, into
/// `dir` (created if missing), and returns the files written.
///
/// A figure without data is skipped rather than drawn empty: the four time figures need steps
/// (the outputs figure, at least one finite output), the image figure at least one image point.
/// NaN samples (the outputs before t = 0) are left out. It is an error when nothing at all can
/// be drawn, when the bundled font cannot be registered, or on any I/O or drawing failure.
pub fn write_plots(
    dir: &Path,
    run: &RunRecord,
    camera: &Camera,
    scenario_name: &str,
) -> Result<Vec<PathBuf>, String> {
    register_fonts()?;
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let data = Data::new(run, camera, scenario_name);
    let mut written = Vec::new();
    for fig in Figure::ALL {
        if data.has(fig) {
            write_both(dir, fig.stem(), &RunFigure(fig, &data), &mut written)?;
        }
    }
    if written.is_empty() {
        return Err(format!(
            "nothing to plot for {scenario_name}: the run has no steps and no image points"
        ));
    }
    Ok(written)
}

/// Registers the bundled font once per process, under the family names plotters asks for.
fn register_fonts() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            for family in ["sans-serif", "serif", "monospace"] {
                plotters::style::register_font(family, FontStyle::Normal, FONT_TTF)
                    .map_err(|_| "the bundled font DejaVuSans.ttf cannot be parsed".to_string())?;
            }
            Ok(())
        })
        .clone()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Figure {
    Path,
    Pose,
    Velocities,
    Outputs,
    Image,
}

impl Figure {
    const ALL: [Figure; 5] = [
        Figure::Path,
        Figure::Pose,
        Figure::Velocities,
        Figure::Outputs,
        Figure::Image,
    ];

    fn stem(self) -> &'static str {
        match self {
            Figure::Path => "path",
            Figure::Pose => "pose",
            Figure::Velocities => "velocities",
            Figure::Outputs => "outputs",
            Figure::Image => "image",
        }
    }
}

/// Something drawn on any plotters backend: the figure is written once as PNG, once as SVG.
trait Drawing {
    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>
    where
        DB::ErrorType: 'static;
}

/// One figure of a run.
struct RunFigure<'a>(Figure, &'a Data<'a>);

impl Drawing for RunFigure<'_> {
    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        self.1.draw(self.0, root)
    }
}

/// `dir/stem.png` and `dir/stem.svg`, appended to `written`.
fn write_both(
    dir: &Path,
    stem: &str,
    drawing: &impl Drawing,
    written: &mut Vec<PathBuf>,
) -> Result<(), String> {
    let png = dir.join(format!("{stem}.png"));
    {
        let root = BitMapBackend::new(&png, SIZE).into_drawing_area();
        drawing
            .draw_on(&root)
            .and_then(|()| root.present().map_err(err))
            .map_err(|e| format!("cannot draw {}: {e}", png.display()))?;
    }
    written.push(png);
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = SVGBackend::new(&svg, SIZE).into_drawing_area();
        drawing
            .draw_on(&root)
            .and_then(|()| root.present().map_err(err))
            .map_err(|e| format!("cannot draw {}: {e}", svg.display()))?;
    }
    written.push(svg);
    Ok(())
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// The time of every step, s from t = 0 (negative during the initial move).
struct TimeAxis {
    t: Vec<f64>,
    /// Loop period, s (1 when the axis counts frames).
    period: f64,
    desc: &'static str,
}

impl TimeAxis {
    /// Telemetry gives t_s from t = 0 on; the steps before (the initial move) have NaN and are
    /// placed at whole periods before the first timed step. The period is the median of
    /// `dt / dseq` over consecutive timed steps (robust to jitter in real-time runs). Without two
    /// timed steps the axis counts frames.
    fn new(steps: &[StepRecord]) -> Self {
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

fn frames_between(from: u64, to: u64) -> f64 {
    to as f64 - from as f64
}

/// A projected point of the image figure.
type Px = (f64, f64);

/// Everything the figures need, prepared once for both backends.
struct Data<'a> {
    run: &'a RunRecord,
    name: &'a str,
    time: TimeAxis,
    /// Time of the pose after the last command (one period after the last step).
    t_final: Option<f64>,
    /// The approach's stretches `(from, to, phase)`, shaded in the time figures.
    approach_spans: Vec<(f64, f64, &'static str)>,
    image_size: (f64, f64),
    initial: Vec<Px>,
    target: Vec<Px>,
    last: Vec<Px>,
    /// Virtual target points inside the image, and how many bearings there were.
    virtual_in_view: Vec<Px>,
    virtual_total: usize,
}

impl<'a> Data<'a> {
    fn new(run: &'a RunRecord, camera: &Camera, name: &'a str) -> Self {
        let time = TimeAxis::new(&run.steps);
        let t_final = time.t.last().map(|t| t + time.period);
        let mut approach_spans: Vec<(f64, f64, &'static str)> = Vec::new();
        for (s, &t) in run.steps.iter().zip(&time.t) {
            if !s.phase.is_approach() {
                continue;
            }
            let phase = s.phase.label();
            match approach_spans.last_mut() {
                Some(span) if span.2 == phase && (span.1 - t).abs() < 0.5 * time.period => {
                    span.1 = t + time.period;
                }
                _ => approach_spans.push((t, t + time.period, phase)),
            }
        }
        let pixels = |fs: &[trifocal_pipeline::frame::Feature]| {
            fs.iter()
                .filter(|f| f.pixel.is_finite())
                .map(|f| (f.pixel.x, f.pixel.y))
                .collect::<Vec<_>>()
        };
        let vt = &run.images.virtual_target;
        let virtual_in_view = vt
            .iter()
            .filter_map(|&(id, b)| {
                // Transferred bearings are defined up to sign. The virtual camera is the target
                // camera shifted vertically, so the right sign keeps the horizontal direction of
                // the real target bearing; without one, take whichever sign lands in the image.
                let real = run.images.target.iter().find(|f| f.track_id == id);
                let signs = match real {
                    Some(f) if b.x * f.bearing.x + b.y * f.bearing.y < 0.0 => [-b, b],
                    _ => [b, -b],
                };
                let candidates = if real.is_some() {
                    &signs[..1]
                } else {
                    &signs[..]
                };
                candidates
                    .iter()
                    .filter_map(|&c| camera.project_unbounded(c))
                    .find(|&px| camera.contains(px))
                    .map(|px| (px.x, px.y))
            })
            .collect();
        Self {
            run,
            name,
            time,
            t_final,
            approach_spans,
            image_size: (f64::from(camera.width()), f64::from(camera.height())),
            initial: pixels(&run.images.initial),
            target: pixels(&run.images.target),
            last: pixels(&run.images.last),
            virtual_in_view,
            virtual_total: vt.len(),
        }
    }

    fn has(&self, fig: Figure) -> bool {
        let steps = &self.run.steps;
        match fig {
            Figure::Path | Figure::Pose | Figure::Velocities => !steps.is_empty(),
            Figure::Outputs => steps.iter().any(|s| {
                let t = &s.telemetry;
                [t.xi1, t.xi2, t.xi1d, t.xi2d].iter().any(|v| v.is_finite())
            }),
            Figure::Image => {
                !(self.initial.is_empty()
                    && self.target.is_empty()
                    && self.last.is_empty()
                    && self.virtual_in_view.is_empty())
            }
        }
    }

    fn draw<DB: DrawingBackend>(
        &self,
        fig: Figure,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        match fig {
            Figure::Path => self.draw_path(root),
            Figure::Pose => self.draw_pose(root),
            Figure::Velocities => self.draw_velocities(root),
            Figure::Outputs => self.draw_outputs(root),
            Figure::Image => self.draw_image(root),
        }
    }

    fn titled<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        what: &str,
    ) -> Result<DrawingArea<DB, Shift>, String> {
        let mut title = format!("{}: {what}", self.name);
        if self.run.failure.is_some() {
            title.push_str(" (run failed)");
        }
        root.titled(&title, (FONT, TITLE_PX).into_font().color(&BLACK))
            .map_err(err)
    }

    /// Poses in order, with the pose after the last command, and the phase of the step that
    /// led to each.
    fn poses(&self) -> Vec<(PlanarPose, &'static str)> {
        let mut out: Vec<_> = self
            .run
            .steps
            .iter()
            .map(|s| (s.pose, s.phase.label()))
            .collect();
        if let Some(&(_, phase)) = out.last() {
            out.push((self.run.final_pose, phase));
        }
        out
    }

    // ---- path ----------------------------------------------------------------------------

    fn draw_path<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let area = self.titled(root, "robot path")?;
        let poses = self.poses();
        let Some(&(start, _)) = poses.first() else {
            return Err("no steps to draw a path from".into());
        };
        let c20 = self
            .run
            .steps
            .iter()
            .find(|s| s.telemetry.t_s == 0.0)
            .map(|s| s.pose);
        let finite = |p: &PlanarPose| p.x.is_finite() && p.y.is_finite();
        let xs = poses
            .iter()
            .map(|p| p.0)
            .filter(finite)
            .map(|p| p.x)
            .chain([0.0]);
        let ys = poses
            .iter()
            .map(|p| p.0)
            .filter(finite)
            .map(|p| p.y)
            .chain([0.0]);
        let (x0, x1) = bounds(xs).unwrap_or((-1.0, 1.0));
        let (y0, y1) = bounds(ys).unwrap_or((-1.0, 1.0));
        let span = (x1 - x0).max(y1 - y0).max(1.0);
        let marker = 0.06 * span;
        let pad = 0.06 * span + marker;
        let (xr, yr) = equal_scale(
            (x0 - pad, x1 + pad),
            (y0 - pad, y1 + pad),
            PATH_LAYOUT.plot_dims(&area)?,
        );

        let mut builder = PATH_LAYOUT.builder(&area);
        let mut chart = builder
            .build_cartesian_2d(xr.clone(), yr.clone())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("x (m), lateral")
            .y_desc("y (m), forward")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .axis_desc_style((FONT, DESC_PX))
            .label_style((FONT, LABEL_PX))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(err)?;

        // The path, one line per run of equal phase, each joined to the previous one.
        let mut labelled: Vec<&str> = Vec::new();
        for (phase, pts) in phase_runs(&poses) {
            let color = phase_color(phase);
            let anno = chart
                .draw_series(LineSeries::new(pts, color.stroke_width(3)))
                .map_err(err)?;
            if !labelled.contains(&phase) {
                labelled.push(phase);
                anno.label(phase).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(3))
                });
            }
        }

        let label = |p: PlanarPose, text: &str, dx: i32, dy: i32| {
            EmptyElement::at((p.x, p.y)) + Text::new(text.to_string(), (dx, dy), (FONT, LEGEND_PX))
        };
        // Markers: the target (origin, heading +y), the start C1, C2(0) and the final pose.
        let target = PlanarPose::default();
        chart
            .draw_series([Polygon::new(
                triangle(target, marker),
                GREEN.mix(0.6).filled(),
            )])
            .map_err(err)?
            .label("target (0, 0, 0 deg)")
            .legend(|(x, y)| Polygon::new(legend_triangle(x, y), GREEN.mix(0.6).filled()));
        chart
            .draw_series([PathElement::new(
                closed(triangle(target, marker)),
                DARK.stroke_width(1),
            )])
            .map_err(err)?;
        if finite(&start) {
            chart
                .draw_series([Polygon::new(triangle(start, marker), ORANGE.filled())])
                .map_err(err)?
                .label(format!(
                    "start C1 ({} m, {} m, {} deg)",
                    num(start.x, 2),
                    num(start.y, 2),
                    num(start.phi.to_degrees(), 1)
                ))
                .legend(|(x, y)| Polygon::new(legend_triangle(x, y), ORANGE.filled()));
            chart
                .draw_series([label(start, "C1", 10, 4)])
                .map_err(err)?;
        }
        if let Some(p) = c20.filter(finite) {
            chart
                .draw_series([Circle::new((p.x, p.y), 6, PURPLE.filled())])
                .map_err(err)?
                .label("C2(0), t = 0")
                .legend(|(x, y)| Circle::new((x, y), 5, PURPLE.filled()));
            chart.draw_series([label(p, "C2(0)", 10, 4)]).map_err(err)?;
        }
        let fin = self.run.final_pose;
        if finite(&fin) {
            chart
                .draw_series([PathElement::new(
                    closed(triangle(fin, marker)),
                    BLUE.stroke_width(2),
                )])
                .map_err(err)?
                .label(format!(
                    "final ({} m, {} m, {} deg)",
                    num(fin.x, 3),
                    num(fin.y, 3),
                    num(fin.phi.to_degrees(), 2)
                ))
                .legend(|(x, y)| {
                    PathElement::new(closed(legend_triangle(x, y)), BLUE.stroke_width(2))
                });
        }

        let pts: Vec<(f64, f64)> = poses.iter().map(|p| (p.0.x, p.0.y)).collect();
        chart
            .configure_series_labels()
            .position(emptiest_corner(&pts, &xr, &yr))
            .background_style(WHITE.mix(0.85))
            .border_style(GREY)
            .label_font((FONT, LEGEND_PX))
            .draw()
            .map_err(err)
    }

    // ---- time figures -----------------------------------------------------------------------

    fn draw_pose<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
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

    fn draw_velocities<DB: DrawingBackend>(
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

    fn draw_outputs<DB: DrawingBackend>(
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
    fn panel<DB: DrawingBackend>(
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

    fn draw_image<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let area = self.titled(root, "image plane")?;
        let (w, h) = self.image_size;
        let (_, area_h) = area.dim_in_pixel();
        let (plot, strip) = area.split_vertically(area_h.saturating_sub(44));
        // Image v points down: plot -v and label the axis with v.
        let pad = 0.02 * w.max(h);
        let (xr, yr) = equal_scale(
            (-pad, w + pad),
            (-h - pad, pad),
            IMAGE_LAYOUT.plot_dims(&plot)?,
        );
        let mut builder = IMAGE_LAYOUT.builder(&plot);
        let mut chart = builder.build_cartesian_2d(xr, yr).map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("u (px)")
            .y_desc("v (px)")
            .y_label_formatter(&|y| tick(&-y))
            .x_label_formatter(&tick)
            .axis_desc_style((FONT, DESC_PX))
            .label_style((FONT, LABEL_PX))
            .light_line_style(RGBColor(240, 240, 240))
            .draw()
            .map_err(err)?;
        chart
            .draw_series([Rectangle::new([(0.0, 0.0), (w, -h)], DARK.stroke_width(1))])
            .map_err(err)?;

        let flip = |p: &Px| (p.0, -p.1);
        chart
            .draw_series(
                self.target
                    .iter()
                    .map(|p| Circle::new(flip(p), 7, RED.stroke_width(2))),
            )
            .map_err(err)?;
        chart
            .draw_series(
                self.virtual_in_view
                    .iter()
                    .map(|p| EmptyElement::at(flip(p)) + hollow_triangle(GREEN.stroke_width(2))),
            )
            .map_err(err)?;
        chart
            .draw_series(
                self.initial
                    .iter()
                    .map(|p| Circle::new(flip(p), 3, BLUE.filled())),
            )
            .map_err(err)?;
        chart
            .draw_series(
                self.last
                    .iter()
                    .map(|p| Cross::new(flip(p), 5, DARK.stroke_width(2))),
            )
            .map_err(err)?;

        // The legend, in a strip under the chart (the points can fill any corner of an image).
        let items = [
            (
                format!("initial image ({})", self.initial.len()),
                Marker::Dot,
            ),
            (
                format!("target image ({})", self.target.len()),
                Marker::Circle,
            ),
            (
                format!(
                    "virtual target ({} of {} in view)",
                    self.virtual_in_view.len(),
                    self.virtual_total
                ),
                Marker::Triangle,
            ),
            (format!("final image ({})", self.last.len()), Marker::Cross),
        ];
        let (strip_w, strip_h) = strip.dim_in_pixel();
        let y = strip_h as i32 / 2;
        let text = (FONT, LEGEND_PX)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Left, VPos::Center));
        // Each item: marker (20 px), gap, label; items spread evenly across the strip.
        const MARKER_W: i32 = 24;
        let widths = items
            .iter()
            .map(|(label, _)| {
                let (w, _) = strip.estimate_text_size(label, &text).map_err(err)?;
                Ok(MARKER_W + w as i32)
            })
            .collect::<Result<Vec<i32>, String>>()?;
        let gap =
            ((strip_w as i32 - widths.iter().sum::<i32>()) / (items.len() as i32 + 1)).max(12);
        let mut x = gap;
        for ((label, marker), width) in items.iter().zip(widths) {
            let item_x = x;
            x += width + gap;
            let x = item_x + 8;
            match marker {
                Marker::Dot => strip.draw(&Circle::new((x, y), 3, BLUE.filled())),
                Marker::Circle => strip.draw(&Circle::new((x, y), 7, RED.stroke_width(2))),
                Marker::Triangle => {
                    strip.draw(&(EmptyElement::at((x, y)) + hollow_triangle(GREEN.stroke_width(2))))
                }
                Marker::Cross => strip.draw(&Cross::new((x, y), 5, DARK.stroke_width(2))),
            }
            .map_err(err)?;
            strip
                .draw_text(label, &text, (item_x + MARKER_W, y))
                .map_err(err)?;
        }
        Ok(())
    }
}

enum Marker {
    Dot,
    Circle,
    Triangle,
    Cross,
}

struct Series {
    label: &'static str,
    color: RGBColor,
    points: Vec<(f64, f64)>,
    dashed: bool,
}

impl Series {
    fn solid(label: &'static str, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            label,
            color,
            points,
            dashed: false,
        }
    }

    fn dashed(label: &'static str, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            dashed: true,
            ..Self::solid(label, color, points)
        }
    }
}

fn phase_color(label: &str) -> RGBColor {
    match label {
        "initial-move" => GREY,
        "approach-go" => BROWN,
        "approach-turn" => CYAN,
        "virtual-target" => PURPLE,
        "rotate" => RED,
        "track" => BLUE,
        "hold" => GREEN,
        _ => DARK,
    }
}

/// Consecutive poses of equal phase, each run starting at the last point of the previous one so
/// the path stays connected; non-finite poses are dropped.
fn phase_runs(poses: &[(PlanarPose, &'static str)]) -> Vec<(&'static str, Vec<(f64, f64)>)> {
    let mut runs: Vec<(&'static str, Vec<(f64, f64)>)> = Vec::new();
    for &(p, phase) in poses {
        if !(p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        let pt = (p.x, p.y);
        match runs.last_mut() {
            Some((current, pts)) if *current == phase => pts.push(pt),
            Some((_, pts)) => {
                let joint = *pts.last().expect("runs are never empty");
                runs.push((phase, vec![joint, pt]));
            }
            None => runs.push((phase, vec![pt])),
        }
    }
    runs
}

/// The maximal runs of finite points (a NaN breaks the line).
fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut current = Vec::new();
    for &p in points {
        if p.0.is_finite() && p.1.is_finite() {
            current.push(p);
        } else if !current.is_empty() {
            runs.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        runs.push(current);
    }
    runs
}

/// A tick label: the shortest of up to 4 decimals, "-0" printed as "0".
fn tick(v: &f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// `v` with `decimals` decimals, without a minus sign on a value that rounds to zero.
fn num(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
        s[1..].to_string()
    } else {
        s
    }
}

/// Min and max of the finite values.
fn bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

fn time_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    match bounds(values) {
        Some((lo, hi)) if hi > lo => lo..hi,
        Some((lo, _)) => lo - 1.0..lo + 1.0,
        None => 0.0..1.0,
    }
}

/// The finite values' range with 6% margins (a constant gets a unit-scale one).
fn value_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    match bounds(values) {
        Some((lo, hi)) if hi - lo > 1e-12 * lo.abs().max(hi.abs()).max(1e-300) => {
            let pad = 0.06 * (hi - lo);
            lo - pad..hi + pad
        }
        Some((v, _)) => {
            let pad = (0.1 * v.abs()).max(1e-3);
            v - pad..v + pad
        }
        None => -1.0..1.0,
    }
}

/// Widens the ranges so that one unit has the same length in pixels on both axes.
fn equal_scale(x: (f64, f64), y: (f64, f64), px: (u32, u32)) -> (Range<f64>, Range<f64>) {
    let (pw, ph) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
    let scale = ((x.1 - x.0) / pw).max((y.1 - y.0) / ph);
    let widen = |(lo, hi): (f64, f64), n: f64| {
        let mid = 0.5 * (lo + hi);
        let half = 0.5 * scale * n;
        mid - half..mid + half
    };
    (widen(x, pw), widen(y, ph))
}

/// Margins and label areas of an equal-scale chart, px.
#[derive(Clone, Copy)]
struct Layout {
    margin: u32,
    margin_right: u32,
    x_labels: u32,
    y_labels: u32,
}

const PATH_LAYOUT: Layout = Layout {
    margin: 12,
    margin_right: 24,
    x_labels: 48,
    y_labels: 70,
};

const IMAGE_LAYOUT: Layout = Layout {
    margin: 8,
    margin_right: 24,
    x_labels: 44,
    y_labels: 62,
};

impl Layout {
    fn builder<'a, 'b, DB: DrawingBackend>(
        self,
        area: &'a DrawingArea<DB, Shift>,
    ) -> ChartBuilder<'a, 'b, DB> {
        let mut b = ChartBuilder::on(area);
        b.margin(self.margin)
            .margin_right(self.margin_right)
            .x_label_area_size(self.x_labels)
            .y_label_area_size(self.y_labels);
        b
    }

    /// Size in pixels of the plotting area this layout leaves on `area` (building a chart
    /// without a caption draws nothing).
    fn plot_dims<DB: DrawingBackend>(
        self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(u32, u32), String> {
        let mut b = self.builder(area);
        let chart = b.build_cartesian_2d(0.0..1.0, 0.0..1.0).map_err(err)?;
        Ok(chart.plotting_area().dim_in_pixel())
    }
}

/// A robot marker at `p`, pointing along its heading `(-sin phi, cos phi)`.
fn triangle(p: PlanarPose, size: f64) -> Vec<(f64, f64)> {
    let (s, c) = p.phi.sin_cos();
    let (hx, hy) = (-s, c);
    let (rx, ry) = (c, s);
    let at = |f: f64, r: f64| {
        (
            p.x + size * (f * hx + r * rx),
            p.y + size * (f * hy + r * ry),
        )
    };
    // A long, narrow triangle (length `size`, width 0.6 `size`) whose heading is unambiguous,
    // centred on the pose.
    vec![at(0.6, 0.0), at(-0.4, 0.3), at(-0.4, -0.3)]
}

fn closed<T: Copy>(mut pts: Vec<T>) -> Vec<T> {
    if let Some(&first) = pts.first() {
        pts.push(first);
    }
    pts
}

fn legend_triangle(x: i32, y: i32) -> Vec<(i32, i32)> {
    vec![(x + 10, y - 7), (x + 4, y + 5), (x + 16, y + 5)]
}

/// A hollow triangle, in pixels around the point it is composed with.
fn hollow_triangle(style: ShapeStyle) -> PathElement<(i32, i32)> {
    PathElement::new(vec![(0, -7), (-6, 4), (6, 4), (0, -7)], style)
}

/// Where the legend hides least of the data: the corner quadrant holding the fewest points.
fn emptiest_corner(pts: &[(f64, f64)], xr: &Range<f64>, yr: &Range<f64>) -> SeriesLabelPosition {
    let (xm, ym) = (0.5 * (xr.start + xr.end), 0.5 * (yr.start + yr.end));
    let count = |left: bool, upper: bool| {
        pts.iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .filter(|p| (p.0 < xm) == left && (p.1 >= ym) == upper)
            .count()
    };
    [
        (SeriesLabelPosition::UpperLeft, count(true, true)),
        (SeriesLabelPosition::UpperRight, count(false, true)),
        (SeriesLabelPosition::LowerLeft, count(true, false)),
        (SeriesLabelPosition::LowerRight, count(false, false)),
    ]
    .into_iter()
    .min_by_key(|c| c.1)
    .map_or(SeriesLabelPosition::UpperLeft, |c| c.0)
}

/// `latency.png` / `.svg`: each result's latency percentile distribution, HdrHistogram style
/// (x: 1 / (1 - percentile), log; y: latency in microseconds, log).
pub fn write_latency_plot(dir: &Path, curves: &[(String, Vec<(f64, f64)>)]) -> Result<(), String> {
    register_fonts()?;
    let points = || curves.iter().flat_map(|(_, c)| c.iter());
    let x_max = points().map(|p| p.0).fold(10.0f64, f64::max);
    let (y_min, y_max) = points().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| {
        (lo.min(p.1), hi.max(p.1))
    });
    if !y_min.is_finite() {
        return Err("no latency to plot".into());
    }
    let plot = LatencyPlot {
        curves,
        x_max,
        y: (y_min, y_max),
    };
    write_both(dir, "latency", &plot, &mut Vec::new())
}

/// The latency figure's data and ranges.
struct LatencyPlot<'a> {
    curves: &'a [(String, Vec<(f64, f64)>)],
    x_max: f64,
    y: (f64, f64),
}

impl Drawing for LatencyPlot<'_> {
    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        draw_latency(root, self.curves, self.x_max, self.y)
    }
}

fn draw_latency<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    curves: &[(String, Vec<(f64, f64)>)],
    x_max: f64,
    (y_min, y_max): (f64, f64),
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let colors = [
        BLUE,
        ORANGE,
        GREEN,
        RED,
        PURPLE,
        GREY,
        DARK,
        RGBColor(23, 190, 207),
    ];

    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(root)
        .caption("Latency by percentile", (FONT, TITLE_PX))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (1.0..x_max * 1.5).log_scale(),
            (y_min * 0.8..y_max * 1.5).log_scale(),
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("percentile: 1 / (1 - p)   (10 = p90, 100 = p99, 1000 = p99.9)")
        .y_desc("latency (us)")
        .label_style((FONT, LABEL_PX))
        .axis_desc_style((FONT, DESC_PX))
        .draw()
        .map_err(err)?;
    for (i, (name, curve)) in curves.iter().enumerate() {
        let color = colors[i % colors.len()];
        chart
            .draw_series(LineSeries::new(
                curve.iter().copied(),
                color.stroke_width(2),
            ))
            .map_err(err)?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font((FONT, LEGEND_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(GREY)
        .draw()
        .map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use trifocal_pipeline::runner::run_in_process;
    use trifocal_pipeline::scenario::Scenario;

    /// A directory under the system's temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos());
            let dir = std::env::temp_dir().join(format!(
                "trifocal-servo-plots-{tag}-{}-{nanos}",
                std::process::id()
            ));
            std::fs::create_dir_all(&dir).expect("temp dir");
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn scenario() -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("launch/scenarios/l2-hypercatadioptric.toml");
        if path.exists() {
            Scenario::load_with_overrides(&path, &[]).expect("scenario")
        } else {
            Scenario::from_toml_str(
                "start = [4, -9, 40]\n[camera]\nmodel = \"unified\"\nzeta = 0.9\n\
                 f_px = 178.13692828863557\ncx = 400\ncy = 300\nwidth = 800\nheight = 600\n",
                "l2 (inline)",
            )
            .expect("scenario")
        }
    }

    #[test]
    fn writes_all_ten_files_for_l2() {
        let scenario = scenario();
        let run = run_in_process(&scenario).expect("run");
        let camera = scenario.camera_model().expect("camera");
        let dir = TempDir::new("l2");
        let files = write_plots(&dir.0, &run, &camera, "l2-hypercatadioptric").expect("plots");
        assert_eq!(files.len(), 10, "{files:?}");
        for stem in ["path", "pose", "velocities", "outputs", "image"] {
            for ext in ["png", "svg"] {
                let f = dir.0.join(format!("{stem}.{ext}"));
                let len = std::fs::metadata(&f).map(|m| m.len()).unwrap_or(0);
                assert!(
                    len > 1000,
                    "{} missing or too small ({len} bytes)",
                    f.display()
                );
                assert!(files.contains(&f));
            }
        }
        if let Ok(keep) = std::env::var("TRIFOCAL_PLOTS_KEEP") {
            // For looking at the figures: copy them somewhere that outlives the test.
            let keep = PathBuf::from(keep);
            std::fs::create_dir_all(&keep).expect("keep dir");
            for f in &files {
                std::fs::copy(f, keep.join(f.file_name().expect("name"))).expect("copy");
            }
        }
    }

    #[test]
    fn an_empty_run_is_an_error_not_a_panic() {
        let scenario = scenario();
        let mut run = run_in_process(&scenario).expect("run");
        let camera = scenario.camera_model().expect("camera");
        run.steps.clear();
        run.images = Default::default();
        let dir = TempDir::new("empty");
        assert!(write_plots(&dir.0, &run, &camera, "empty").is_err());

        // Steps before t = 0 only: outputs are all NaN, that figure is skipped.
        let mut run = run_in_process(&scenario).expect("run");
        run.steps.retain(|s| !s.telemetry.t_s.is_finite());
        let files = write_plots(&dir.0, &run, &camera, "initial move only").expect("plots");
        assert_eq!(files.len(), 8, "{files:?}");
        assert!(!files.iter().any(|f| f.ends_with("outputs.png")));
    }

    #[test]
    fn time_axis_extrapolates_before_t0() {
        let scenario = scenario();
        let run = run_in_process(&scenario).expect("run");
        let axis = TimeAxis::new(&run.steps);
        let ts = scenario.timing.period_s;
        assert!((axis.period - ts).abs() < 1e-12);
        let i0 = run
            .steps
            .iter()
            .position(|s| s.telemetry.t_s == 0.0)
            .expect("t = 0 reached");
        assert_eq!(axis.t[i0], 0.0);
        assert!((axis.t[0] + i0 as f64 * ts).abs() < 1e-9);
        assert!(axis.t.windows(2).all(|w| w[1] > w[0]));
    }
}
