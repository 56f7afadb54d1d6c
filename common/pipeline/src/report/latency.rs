//! The latency harness's figure: each configuration's latency by percentile.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::canvas::*;
// Ours, not plotters' colours of the same names.
use super::canvas::{BLUE, DARK, GREEN, GREY, ORANGE, PURPLE, RED};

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
pub(super) struct LatencyPlot<'a> {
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

pub(super) fn draw_latency<DB: DrawingBackend>(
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
