//! runs.png of `covsim compare-runs`: the validation curves of several training runs against
//! training CPU-hours, a panel per category and one for the mean over each run's training
//! categories, a line per run, and the equal budget the table reads them at as a vertical line.

use std::path::Path;

use plotters::prelude::*;

use super::bar_chart::series_colour;
use super::curve_png::{cpu_hours_chart, draw_curve};
use super::figure::{Figure, HPos, INK, PngError, VPos, draw_error};
use crate::policy::run_comparison::{TrainingRun, mean_over};
use crate::policy::validation::CurvePoint;

/// Size of one panel, pixels.
const PANEL_PX: (u32, u32) = (400, 300);
const HEADER_PX: u32 = 40;
const LEGEND_ROW_PX: u32 = 22;

/// Overlap coverage in % of `category` at `point`, or for `None` the mean over the categories
/// the run was `trained` on (as the table of `covsim compare-runs` gives it).
fn coverage(point: &CurvePoint, category: Option<&str>, trained: &[String]) -> Option<f64> {
    let values = point.categories.iter().map(|c| (c.category.as_str(), 100.0 * c.overlap_coverage));
    match category {
        Some(name) => mean_over(values, &[name.to_string()]),
        None => mean_over(values, trained),
    }
}

/// Draws the runs' curves (each run labelled by `labels`) up to `x_max_cpu_s`, the budget
/// marked at `budget_cpu_s`.
pub fn draw_runs(runs: &[TrainingRun], labels: &[String], budget_cpu_s: f64, x_max_cpu_s: f64, title: &str) -> Result<Figure, String> {
    let mut categories: Vec<String> = Vec::new();
    for run in runs {
        for c in run.curve.iter().flat_map(|p| &p.categories) {
            if !categories.contains(&c.category) {
                categories.push(c.category.clone());
            }
        }
    }
    let panels: Vec<Option<&str>> = std::iter::once(None).chain(categories.iter().map(|c| Some(c.as_str()))).collect();
    let columns = panels.len().min(3) as u32;
    let rows = (panels.len() as u32).div_ceil(columns);
    let legend_px = LEGEND_ROW_PX * (runs.len() as u32).div_ceil(2) + 8;
    let width = PANEL_PX.0 * columns;
    let mut figure = Figure::new(width, HEADER_PX + legend_px + PANEL_PX.1 * rows);
    figure.text((i64::from(width) / 2, 8), title, 18.0, (HPos::Center, VPos::Top), INK);
    for (i, label) in labels.iter().enumerate() {
        let x = 20 + (i as i64 % 2) * i64::from(width / 2);
        let y = i64::from(HEADER_PX + LEGEND_ROW_PX * (i as u32 / 2)) + 10;
        let c = series_colour(i);
        figure.fill_rect((x, y - 2), (x + 18, y + 1), [c.0, c.1, c.2]);
        figure.text((x + 24, y), label, 13.0, (HPos::Left, VPos::Center), INK);
    }
    let x_max = (x_max_cpu_s / 3600.0).max(1e-3);
    let shown = |p: &&CurvePoint| p.cpu_s / 3600.0 <= x_max;
    {
        let root = figure.backend().into_drawing_area();
        let (_, body) = root.split_vertically(HEADER_PX + legend_px);
        let areas = body.split_evenly((rows as usize, columns as usize));
        for (category, area) in panels.iter().zip(areas.iter()) {
            let values: Vec<f64> =
                runs.iter().flat_map(|r| r.curve.iter().filter(shown).filter_map(|p| coverage(p, *category, &r.categories))).collect();
            let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let (lo, hi) = if lo.is_finite() { (lo, hi.max(lo + 1.0)) } else { (0.0, 100.0) };
            let pad = 0.06 * (hi - lo);
            let caption = match category {
                Some(c) => format!("{c}: overlap coverage, %"),
                None => "mean over the training categories: overlap coverage, %".to_string(),
            };
            let mut chart = cpu_hours_chart(area, &caption, x_max, (lo - pad)..(hi + pad))?;
            let x = budget_cpu_s / 3600.0;
            chart
                .draw_series(std::iter::once(PathElement::new(vec![(x, lo - pad), (x, hi + pad)], BLACK.stroke_width(1))))
                .map_err(|e| e.to_string())?;
            for (k, run) in runs.iter().enumerate() {
                let points: Vec<(f64, f64)> = run
                    .curve
                    .iter()
                    .filter(shown)
                    .filter_map(|p| coverage(p, *category, &run.categories).map(|v| (p.cpu_s / 3600.0, v)))
                    .collect();
                draw_curve(&mut chart, &points, series_colour(k))?;
            }
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(figure)
}

/// Writes [`draw_runs`] to `path`.
pub fn write_runs_png(path: &Path, runs: &[TrainingRun], labels: &[String], budget_cpu_s: f64, x_max_cpu_s: f64, title: &str) -> Result<(), PngError> {
    draw_runs(runs, labels, budget_cpu_s, x_max_cpu_s, title).map_err(|e| draw_error(path, e))?.write_png(path)
}
