//! The path figure: the robot's path in the target frame, coloured by phase, with the start,
//! the waypoint of an approach and the target.

use plotters::coord::Shift;
use plotters::prelude::*;

use trifocal_geometry::tensor::PlanarPose;

use super::Data;
use super::canvas::*;
// Ours, not plotters' colours of the same names.
use super::canvas::{BLUE, DARK, GREEN, GREY, ORANGE, PURPLE};

impl Data<'_> {
    pub(super) fn draw_path<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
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
}
