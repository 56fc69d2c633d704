//! validation.png of a model folder: the validation curve against training CPU-hours, a panel
//! per metric (overlap coverage, surface median, share inside), a line per category, and a
//! marker on the best checkpoint (the one `best/` keeps).

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::bar_chart::series_colour;
use super::figure::{Figure, FigureBackend, HPos, INK, PngError, VPos, draw_error};
use crate::policy::validation::CurvePoint;

/// Size of one panel, pixels.
const PANEL_PX: (u32, u32) = (420, 320);
const HEADER_PX: u32 = 60;

/// The metrics drawn: label, value of a category's point (in the axis unit).
type Metric = (&'static str, fn(&crate::policy::validation::CategoryValidation) -> f64);

const METRICS: [Metric; 3] = [
    ("overlap coverage, %", |c| 100.0 * c.overlap_coverage),
    ("surface median, mm", |c| c.surface_median_mm),
    ("points inside the part, %", |c| 100.0 * c.inside_share),
];

/// Draws the curve; `best_step` is marked when given.
pub fn draw_validation_curve(curve: &[CurvePoint], best_step: Option<usize>, title: &str) -> Result<Figure, String> {
    let width = PANEL_PX.0 * METRICS.len() as u32;
    let mut figure = Figure::new(width, HEADER_PX + PANEL_PX.1);
    figure.text((i64::from(width) / 2, 6), title, 18.0, (HPos::Center, VPos::Top), INK);
    let categories: Vec<String> = curve
        .first()
        .map(|p| p.categories.iter().map(|c| c.category.clone()).collect())
        .unwrap_or_default();
    for (i, name) in categories.iter().enumerate() {
        let x = 20 + i as i64 * 140;
        let c = series_colour(i);
        figure.fill_rect((x, 40), (x + 18, 43), [c.0, c.1, c.2]);
        figure.text((x + 24, 42), name, 14.0, (HPos::Left, VPos::Center), INK);
    }
    let x_max = curve.iter().map(|p| p.cpu_s / 3600.0).fold(0.0f64, f64::max).max(1e-3) * 1.03;
    {
        let root = figure.backend().into_drawing_area();
        let (_, body) = root.split_vertically(HEADER_PX);
        let panels = body.split_evenly((1, METRICS.len()));
        for ((label, value), area) in METRICS.iter().zip(panels.iter()) {
            let values: Vec<f64> = curve.iter().flat_map(|p| p.categories.iter().map(value)).filter(|v| v.is_finite()).collect();
            let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
            let pad = 0.08 * (hi - lo).max(1e-6);
            let mut chart = cpu_hours_chart(area, label, x_max, (lo - pad)..(hi + pad))?;
            for (k, _) in categories.iter().enumerate() {
                let points: Vec<(f64, f64)> = curve
                    .iter()
                    .filter_map(|p| p.categories.get(k).map(|c| (p.cpu_s / 3600.0, value(c))))
                    .filter(|(_, v)| v.is_finite())
                    .collect();
                draw_curve(&mut chart, &points, series_colour(k))?;
            }
            if let Some(best) = best_step.and_then(|s| curve.iter().find(|p| p.step == s)) {
                let x = best.cpu_s / 3600.0;
                chart
                    .draw_series(std::iter::once(PathElement::new(vec![(x, lo - pad), (x, hi + pad)], BLACK.stroke_width(1))))
                    .map_err(|e| e.to_string())?;
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("best: step {}", best.step),
                        (x, hi + pad),
                        ("sans-serif", 12).into_font().color(&BLACK).pos(plotters::style::text_anchor::Pos::new(
                            HPos::Right,
                            VPos::Top,
                        )),
                    )))
                    .map_err(|e| e.to_string())?;
            }
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(figure)
}

/// A chart with training CPU-hours (0 … `x_max_h`) on the x axis and `y` on the y axis, with its
/// mesh drawn: the axes of every validation curve (validation.png, runs.png).
pub(crate) fn cpu_hours_chart<'a, 'b>(
    area: &'a DrawingArea<FigureBackend<'b>, Shift>,
    caption: &str,
    x_max_h: f64,
    y: std::ops::Range<f64>,
) -> Result<ChartContext<'a, FigureBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>, String> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 15))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(52)
        .build_cartesian_2d(0.0..x_max_h, y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("training CPU-hours")
        .x_labels(6)
        .y_labels(6)
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// One curve on `chart`: a line through `points` with a marker on each.
pub(crate) fn draw_curve(
    chart: &mut ChartContext<'_, FigureBackend<'_>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    points: &[(f64, f64)],
    colour: RGBColor,
) -> Result<(), String> {
    chart
        .draw_series(LineSeries::new(points.to_vec(), colour.stroke_width(2)))
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(points.iter().map(|&p| Circle::new(p, 2, colour.filled())))
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Writes [`draw_validation_curve`] to `path`.
pub fn write_validation_png(path: &Path, curve: &[CurvePoint], best_step: Option<usize>, title: &str) -> Result<(), PngError> {
    draw_validation_curve(curve, best_step, title).map_err(|e| draw_error(path, e))?.write_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::validation::CategoryValidation;

    fn point(step: usize, coverage: f64) -> CurvePoint {
        CurvePoint {
            step,
            cpu_s: step as f64 * 2.0,
            wall_s: step as f64,
            loss: 0.1,
            categories: ["windows", "shelves"]
                .iter()
                .enumerate()
                .map(|(k, c)| CategoryValidation {
                    category: c.to_string(),
                    parts: 8,
                    failed: 0,
                    // Apart, so neither line hides the other.
                    overlap_coverage: coverage - 0.1 * k as f64,
                    pcd: 10.0,
                    jerk: 0.01,
                    surface_median_mm: 20.0 * (1.0 - coverage) + 5.0 * k as f64,
                    inside_share: 0.2 + 0.1 * k as f64,
                })
                .collect(),
        }
    }

    #[test]
    fn the_curve_is_drawn_with_a_line_per_category() {
        let curve = vec![point(1000, 0.8), point(2000, 0.9), point(3000, 0.95)];
        let figure = draw_validation_curve(&curve, Some(3000), "test").unwrap();
        assert_eq!(figure.size(), (3 * PANEL_PX.0, HEADER_PX + PANEL_PX.1));
        for k in 0..2 {
            let c = series_colour(k);
            let n = figure.rgb().chunks_exact(3).filter(|p| p == &[c.0, c.1, c.2]).count();
            assert!(n > 200, "category {k}: {n} pixels of its colour");
        }
        // An empty curve still draws (axes only), without panicking.
        draw_validation_curve(&[], None, "empty").unwrap();
    }
}
