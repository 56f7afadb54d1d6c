//! What a run leaves in its directory: `steps.csv`, `summary.json`, the latency histograms as
//! `.hgrm` text, and the figures, each as PNG and SVG: the robot's path (`path`), its pose,
//! the commanded velocities and the controlled outputs with their desired trajectories against
//! time (`time`), and the image plane (initial, target, virtual target and final images,
//! `image`), after the paper's Fig. 5; and the latency harness's figure (`latency`).
//! In-process and multi-process runs, and a replay of a recording, write it with the same code.
//!
//! Text is set in the bundled DejaVu Sans (`common/pipeline/assets/fonts/`, license beside
//! it), rendered by plotters' pure-Rust `ab_glyph` backend: no fontconfig or freetype is needed
//! at build or run time. The SVG files name the family `sans-serif` and leave the glyphs to the
//! viewer.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use trifocal_geometry::camera::Camera;
use trifocal_geometry::tensor::PlanarPose;

use crate::output::{Summary, write_hgrm, write_steps_csv};
use crate::runner::RunRecord;
use crate::scenario::Scenario;

mod canvas;
mod image;
mod latency;
mod path;
mod time;

use canvas::*;
pub use latency::write_latency_plot;
use time::TimeAxis;

/// Why a run directory could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot write {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Plot(String),
}

impl From<String> for ReportError {
    fn from(message: String) -> Self {
        ReportError::Plot(message)
    }
}

/// Writes the run directory `out` (created if missing): `steps.csv`, `summary.json`, one
/// `latency_<stage>.hgrm` per stage and end to end, and the figures of [`write_plots`].
pub fn write_run_dir(
    out: &Path,
    name: &str,
    scenario: &Scenario,
    summary: &Summary,
    record: &RunRecord,
) -> Result<(), ReportError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ReportError::Io { path, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let write = |file: &str, bytes: &[u8]| {
        let p = out.join(file);
        std::fs::write(&p, bytes).map_err(io(&p))
    };
    let csv_path = out.join("steps.csv");
    let steps = &record.steps;
    if let Some(e) = steps.error() {
        return Err(ReportError::Io {
            path: steps.file().unwrap_or(&csv_path).to_path_buf(),
            source: std::io::Error::other(e.to_owned()),
        });
    }
    match steps.file() {
        // Written as the steps came.
        Some(file) if same_file(file, &csv_path) => {}
        Some(file) => {
            std::fs::copy(file, &csv_path).map_err(io(&csv_path))?;
        }
        None => {
            let mut csv = Vec::new();
            write_steps_csv(&mut csv, steps).map_err(io(&csv_path))?;
            write("steps.csv", &csv)?;
        }
    }
    let json = serde_json::to_string_pretty(summary)
        .map_err(|e| ReportError::Plot(format!("cannot serialise the summary: {e}")))?;
    write("summary.json", json.as_bytes())?;
    let l = &record.latency;
    let stages = l.stages.iter().map(|(name, h)| (name.as_str(), h));
    for (stage, h) in stages.chain([("end_to_end", &l.end_to_end)]) {
        let file = format!("latency_{stage}.hgrm");
        let mut text = Vec::new();
        write_hgrm(&mut text, h).map_err(io(&out.join(&file)))?;
        write(&file, &text)?;
    }
    let camera = scenario
        .camera_model()
        .map_err(|e| ReportError::Plot(e.to_string()))?;
    // A run ended from outside before its first step has nothing to draw; its summary says why.
    if !record.steps.is_empty() || record.failure.is_none() {
        write_plots(out, record, &camera, name)?;
    }
    if let Some(images) = &record.rendered {
        images.write(out).map_err(ReportError::Plot)?;
    }
    Ok(())
}

/// Whether two paths name one file (both exist), so that a log written into the run
/// directory is not copied onto itself.
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Figure {
    Path,
    Pose,
    Velocities,
    Outputs,
    Image,
    Estimate,
}

impl Figure {
    const ALL: [Figure; 6] = [
        Figure::Path,
        Figure::Pose,
        Figure::Velocities,
        Figure::Outputs,
        Figure::Image,
        Figure::Estimate,
    ];

    fn stem(self) -> &'static str {
        match self {
            Figure::Path => "path",
            Figure::Pose => "pose",
            Figure::Velocities => "velocities",
            Figure::Outputs => "outputs",
            Figure::Image => "image",
            Figure::Estimate => "estimate",
        }
    }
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

/// A projected point of the image figure.
pub(super) type Px = (f64, f64);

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
        let pixels = |fs: &[crate::frame::Feature]| {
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
            Figure::Estimate => self
                .run
                .virtual_target
                .is_some_and(|vt| steps.iter().any(|s| s.estimated_pose(vt.alpha).is_some())),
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
            Figure::Estimate => self.draw_estimate(root),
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
}

#[cfg(test)]
mod tests;
