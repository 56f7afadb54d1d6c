//! What every figure shares: the bundled font, the sizes and colours, a drawing written once as
//! PNG and once as SVG, the series and markers, and the axis helpers.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use trifocal_geometry::tensor::PlanarPose;

/// DejaVu Sans 2.37 (Bitstream Vera license with the Arev additions, see
/// `common/pipeline/assets/fonts/LICENSE-DejaVu.txt`).
pub(super) const FONT_TTF: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
/// Size of every figure, px (the SVG's size in user units).
pub(super) const SIZE: (u32, u32) = (1000, 700);
pub(super) const FONT: &str = "sans-serif";
pub(super) const TITLE_PX: u32 = 24;
pub(super) const DESC_PX: u32 = 17;
pub(super) const LABEL_PX: u32 = 14;
pub(super) const LEGEND_PX: u32 = 15;

/// Colours (Tableau 10).
pub(super) const BLUE: RGBColor = RGBColor(31, 119, 180);
pub(super) const ORANGE: RGBColor = RGBColor(255, 127, 14);
pub(super) const GREEN: RGBColor = RGBColor(44, 160, 44);
pub(super) const RED: RGBColor = RGBColor(214, 39, 40);
pub(super) const PURPLE: RGBColor = RGBColor(148, 103, 189);
pub(super) const BROWN: RGBColor = RGBColor(140, 86, 75);
pub(super) const CYAN: RGBColor = RGBColor(23, 190, 207);
pub(super) const GREY: RGBColor = RGBColor(127, 127, 127);
pub(super) const DARK: RGBColor = RGBColor(40, 40, 40);

/// Registers the bundled font once per process, under the family names plotters asks for.
pub(super) fn register_fonts() -> Result<(), String> {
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

/// Something drawn on any plotters backend: the figure is written once as PNG, once as SVG.
pub(super) trait Drawing {
    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>
    where
        DB::ErrorType: 'static;
}

/// `dir/stem.png` and `dir/stem.svg`, appended to `written`.
pub(super) fn write_both(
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

pub(super) fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

pub(super) enum Marker {
    Dot,
    Circle,
    Triangle,
    Cross,
}

pub(super) struct Series {
    pub(super) label: &'static str,
    pub(super) color: RGBColor,
    pub(super) points: Vec<(f64, f64)>,
    pub(super) dashed: bool,
}

impl Series {
    pub(super) fn solid(label: &'static str, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            label,
            color,
            points,
            dashed: false,
        }
    }

    pub(super) fn dashed(label: &'static str, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            dashed: true,
            ..Self::solid(label, color, points)
        }
    }
}

pub(super) fn phase_color(label: &str) -> RGBColor {
    match label {
        "still" | "initial-move" => GREY,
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
pub(super) fn phase_runs(
    poses: &[(PlanarPose, &'static str)],
) -> Vec<(&'static str, Vec<(f64, f64)>)> {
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
pub(super) fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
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
pub(super) fn tick(v: &f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// `v` with `decimals` decimals, without a minus sign on a value that rounds to zero.
pub(super) fn num(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
        s[1..].to_string()
    } else {
        s
    }
}

/// Min and max of the finite values.
pub(super) fn bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

pub(super) fn time_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    match bounds(values) {
        Some((lo, hi)) if hi > lo => lo..hi,
        Some((lo, _)) => lo - 1.0..lo + 1.0,
        None => 0.0..1.0,
    }
}

/// The finite values' range with 6% margins (a constant gets a unit-scale one).
pub(super) fn value_range(values: impl Iterator<Item = f64>) -> Range<f64> {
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
pub(super) fn equal_scale(
    x: (f64, f64),
    y: (f64, f64),
    px: (u32, u32),
) -> (Range<f64>, Range<f64>) {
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
pub(super) struct Layout {
    pub(super) margin: u32,
    pub(super) margin_right: u32,
    pub(super) x_labels: u32,
    pub(super) y_labels: u32,
}

pub(super) const PATH_LAYOUT: Layout = Layout {
    margin: 12,
    margin_right: 24,
    x_labels: 48,
    y_labels: 70,
};

pub(super) const IMAGE_LAYOUT: Layout = Layout {
    margin: 8,
    margin_right: 24,
    x_labels: 44,
    y_labels: 62,
};

impl Layout {
    pub(super) fn builder<'a, 'b, DB: DrawingBackend>(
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
    pub(super) fn plot_dims<DB: DrawingBackend>(
        self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(u32, u32), String> {
        let mut b = self.builder(area);
        let chart = b.build_cartesian_2d(0.0..1.0, 0.0..1.0).map_err(err)?;
        Ok(chart.plotting_area().dim_in_pixel())
    }
}

/// A robot marker at `p`, pointing along its heading `(-sin phi, cos phi)`.
pub(super) fn triangle(p: PlanarPose, size: f64) -> Vec<(f64, f64)> {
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

pub(super) fn closed<T: Copy>(mut pts: Vec<T>) -> Vec<T> {
    if let Some(&first) = pts.first() {
        pts.push(first);
    }
    pts
}

pub(super) fn legend_triangle(x: i32, y: i32) -> Vec<(i32, i32)> {
    vec![(x + 10, y - 7), (x + 4, y + 5), (x + 16, y + 5)]
}

/// A hollow triangle, in pixels around the point it is composed with.
pub(super) fn hollow_triangle(style: ShapeStyle) -> PathElement<(i32, i32)> {
    PathElement::new(vec![(0, -7), (-6, 4), (6, 4), (0, -7)], style)
}

/// Where the legend hides least of the data: the corner quadrant holding the fewest points.
pub(super) fn emptiest_corner(
    pts: &[(f64, f64)],
    xr: &Range<f64>,
    yr: &Range<f64>,
) -> SeriesLabelPosition {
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
