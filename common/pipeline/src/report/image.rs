//! The image figure: the initial, target, virtual target and final images in the image plane,
//! as in the paper's Fig. 5.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::*;
use super::{Data, Px};
// Ours, not plotters' colours of the same names.
use super::canvas::{BLUE, DARK, GREEN, RED};

impl Data<'_> {
    pub(super) fn draw_image<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), String> {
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
