//! Grouped bar charts with error bars (a suite's summary.png, the paper tables' picture): a grid
//! of panels, one per category and metric, each bar a source coloured by a shared legend, its
//! value written above it.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::figure::{Figure, INK};

/// One bar: a source's mean and its spread (± `std`, 0 for none).
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    /// Index into the chart's legend (its colour).
    pub series: usize,
    /// Height.
    pub mean: f64,
    /// Half-height of the error bar.
    pub std: f64,
    /// A value to compare with, drawn as a black line across the bar (the paper's number).
    pub reference: Option<f64>,
}

/// One panel: a metric of one category.
#[derive(Debug, Clone, PartialEq)]
pub struct BarPanel {
    /// Above the panel ("shelves — overlap coverage").
    pub title: String,
    /// The value axis ("%", "mm", "jerk").
    pub axis: String,
    /// How values are written over the bars and on the axis.
    pub format: ValueFormat,
    /// The bars, left to right.
    pub bars: Vec<Bar>,
}

/// How a panel writes its values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueFormat {
    /// A share in [0, 1], written as a percentage with one decimal (two from 95 %).
    Percent,
    /// A plain number: no decimals from 100, one from 1, else two significant digits.
    Number,
}

impl ValueFormat {
    fn scale(self) -> f64 {
        match self {
            ValueFormat::Percent => 100.0,
            ValueFormat::Number => 1.0,
        }
    }

    /// `v` (unscaled) as written on a bar.
    pub fn write(self, v: f64) -> String {
        match self {
            // Near full coverage the second decimal is what differs.
            ValueFormat::Percent if v >= 0.95 => format!("{:.2}", v * 100.0),
            ValueFormat::Percent => format!("{:.1}", v * 100.0),
            ValueFormat::Number => {
                let a = v.abs();
                if a >= 100.0 || a == 0.0 {
                    format!("{v:.0}")
                } else if a >= 1.0 {
                    format!("{v:.1}")
                } else {
                    let digits = (-a.log10()).floor() as usize + 2;
                    format!("{v:.digits$}")
                }
            }
        }
    }
}

/// A grid of panels with a title and a legend.
#[derive(Debug, Clone, PartialEq)]
pub struct BarGrid {
    /// Across the top.
    pub title: String,
    /// Legend entries, indexed by [`Bar::series`].
    pub series: Vec<String>,
    /// The legend's name for [`Bar::reference`] lines, when there are any.
    pub reference_label: Option<String>,
    /// Panels per row.
    pub columns: usize,
    /// The panels, row by row.
    pub panels: Vec<BarPanel>,
}

/// Colour of legend entry `i` (Tableau's ten, then repeating).
pub fn series_colour(i: usize) -> RGBColor {
    const TABLEAU: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = TABLEAU[i % TABLEAU.len()];
    RGBColor(r, g, b)
}

/// Side of one panel, pixels.
const PANEL_PX: (u32, u32) = (300, 230);
const TITLE_PX: u32 = 34;
const LEGEND_ROW_PX: u32 = 22;

/// The value range a panel shows: from a little under its lowest error bar (0 where that is
/// near, so bars of similar values still differ visibly) to a little over its highest label.
fn value_range(panel: &BarPanel) -> (f64, f64) {
    let scale = panel.format.scale();
    let ends: Vec<(f64, f64)> = panel
        .bars
        .iter()
        .flat_map(|b| [(b.mean - b.std, b.mean + b.std)].into_iter().chain(b.reference.map(|r| (r, r))))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    if ends.is_empty() {
        return (0.0, 1.0);
    }
    let lo = ends.iter().map(|e| e.0 * scale).fold(f64::INFINITY, f64::min);
    let hi = ends.iter().map(|e| e.1 * scale).fold(f64::NEG_INFINITY, f64::max);
    // The smallest span shown: a percentage point of a share, 5 % of a number; so a difference
    // of a few hundredths of a percent does not fill the panel.
    let floor = match panel.format {
        ValueFormat::Percent => 1.0,
        ValueFormat::Number => (0.05 * hi.abs()).max(if hi == 0.0 && lo == 0.0 { 1.0 } else { 0.0 }),
    };
    let span = (hi - lo).max(floor).max(1e-12);
    let bottom = if lo >= 0.0 && lo < 2.0 * span { 0.0 } else { lo - 0.6 * span };
    (bottom, hi + 0.25 * (hi - bottom).max(span))
}

/// An axis tick at `v` with ticks about `step` apart: as many decimals as the step needs.
fn tick_label(v: f64, step: f64) -> String {
    let decimals = ((-step.abs().max(1e-12).log10()).ceil().max(0.0) as usize).min(6);
    format!("{v:.decimals$}")
}

/// Draws `grid`.
pub fn draw_bar_grid(grid: &BarGrid) -> Result<Figure, String> {
    let columns = grid.columns.max(1);
    let rows = grid.panels.len().div_ceil(columns).max(1);
    let entries = grid.series.len() + usize::from(grid.reference_label.is_some());
    let legend_rows = entries.div_ceil(4).max(1) as u32;
    let width = PANEL_PX.0 * columns as u32;
    let height = TITLE_PX + legend_rows * LEGEND_ROW_PX + 6 + PANEL_PX.1 * rows as u32;
    let mut figure = Figure::new(width, height);
    figure.text((i64::from(width) / 2, 8), &grid.title, 20.0, (HPos::Center, VPos::Top), INK);
    // The legend: four entries a row, each a swatch (a colour, or the reference's black line)
    // and its name.
    let entry_px = i64::from(width) / 4;
    let swatches = grid.series.iter().enumerate().map(|(i, name)| {
        let c = series_colour(i);
        (name, [c.0, c.1, c.2], (3, 17))
    });
    let reference = grid.reference_label.iter().map(|label| (label, INK, (8, 11)));
    for (i, (name, colour, (top, bottom))) in swatches.chain(reference).enumerate() {
        let x = 12 + (i % 4) as i64 * entry_px;
        let y = i64::from(TITLE_PX) + (i / 4) as i64 * i64::from(LEGEND_ROW_PX);
        figure.fill_rect((x, y + top), (x + 14, y + bottom), colour);
        figure.text((x + 20, y + 10), name, 14.0, (HPos::Left, VPos::Center), INK);
    }
    let top = TITLE_PX + legend_rows * LEGEND_ROW_PX + 6;
    {
        let root = figure.backend().into_drawing_area();
        let (_, body) = root.split_vertically(top);
        let cells = body.split_evenly((rows, columns));
        for (panel, area) in grid.panels.iter().zip(cells.iter()) {
            draw_panel(panel, area).map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(figure)
}

fn draw_panel<DB: DrawingBackend>(panel: &BarPanel, area: &DrawingArea<DB, plotters::coord::Shift>) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let scale = panel.format.scale();
    let (lo, hi) = value_range(panel);
    let n = panel.bars.len().max(1) as f64;
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 15))
        .margin(6)
        .x_label_area_size(4)
        .y_label_area_size(52)
        .build_cartesian_2d(0.0..n, lo..hi)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .y_desc(panel.axis.as_str())
        .y_labels(5)
        .y_label_formatter(&|v| tick_label(*v, (hi - lo) / 5.0))
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for (i, bar) in panel.bars.iter().enumerate() {
        let x = i as f64;
        let colour = series_colour(bar.series);
        if let Some(r) = bar.reference.filter(|r| r.is_finite()) {
            let r = r * scale;
            let thick = 0.006 * (hi - lo);
            chart.draw_series(std::iter::once(Rectangle::new([(x + 0.05, r - thick), (x + 0.95, r + thick)], BLACK.filled())))?;
        }
        if !bar.mean.is_finite() {
            chart.draw_series(std::iter::once(Text::new(
                "n/a",
                (x + 0.5, lo + 0.05 * (hi - lo)),
                ("sans-serif", 12).into_font().color(&RGBColor(INK[0], INK[1], INK[2])).pos(Pos::new(HPos::Center, VPos::Bottom)),
            )))?;
            continue;
        }
        let (mean, std) = (bar.mean * scale, bar.std * scale);
        chart.draw_series(std::iter::once(Rectangle::new([(x + 0.15, lo), (x + 0.85, mean.max(lo))], colour.filled())))?;
        if std > 0.0 {
            // The error bar: a vertical line with caps (plotters' ErrorBar adds a marker at the mean).
            let lines = [
                vec![(x + 0.5, mean - std), (x + 0.5, mean + std)],
                vec![(x + 0.4, mean - std), (x + 0.6, mean - std)],
                vec![(x + 0.4, mean + std), (x + 0.6, mean + std)],
            ];
            chart.draw_series(lines.into_iter().map(|l| PathElement::new(l, BLACK.stroke_width(1))))?;
        }
        // Smaller labels where many bars share a panel, so neighbours do not run together.
        let label_px = if panel.bars.len() > 6 { 10 } else { 12 };
        chart.draw_series(std::iter::once(Text::new(
            panel.format.write(bar.mean),
            (x + 0.5, mean + std + 0.02 * (hi - lo)),
            ("sans-serif", label_px).into_font().color(&RGBColor(INK[0], INK[1], INK[2])).pos(Pos::new(HPos::Center, VPos::Bottom)),
        )))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel(values: &[f64]) -> BarPanel {
        BarPanel {
            title: "t".into(),
            axis: "%".into(),
            format: ValueFormat::Percent,
            bars: values.iter().enumerate().map(|(i, v)| Bar { series: i, mean: *v, std: 0.002, reference: None }).collect(),
        }
    }

    #[test]
    fn close_shares_get_a_range_that_tells_them_apart_and_room_for_labels() {
        let (lo, hi) = value_range(&panel(&[0.97, 0.99, 1.0]));
        assert!(lo > 90.0 && lo < 96.8, "bottom {lo}");
        assert!(hi > 100.2, "top {hi}");
        // Shares a few hundredths of a percent apart span at least a percentage point.
        let (lo, hi) = value_range(&panel(&[0.9997, 1.0]));
        assert!(hi - lo >= 1.0, "{lo}..{hi}");
        // Values far from zero compared with their spread start at zero.
        let (lo, _) = value_range(&panel(&[0.2, 0.5]));
        assert_eq!(lo, 0.0);
    }

    #[test]
    fn values_are_written_as_the_tables_write_them() {
        assert_eq!(ValueFormat::Percent.write(0.98765), "98.77");
        assert_eq!(ValueFormat::Percent.write(0.91234), "91.2");
        assert_eq!(ValueFormat::Percent.write(0.99971), "99.97");
        assert_eq!(tick_label(99.95, 0.02), "99.95");
        assert_eq!(tick_label(20.0, 5.0), "20");
        assert_eq!(ValueFormat::Number.write(123.4), "123");
        assert_eq!(ValueFormat::Number.write(4.25), "4.2");
        assert_eq!(ValueFormat::Number.write(0.0056), "0.0056");
    }

    #[test]
    fn a_grid_is_drawn_with_every_legend_colour() {
        let grid = BarGrid {
            title: "suite".into(),
            series: vec!["expert".into(), "covdiff".into(), "covdiff-guided".into()],
            reference_label: None,
            columns: 2,
            panels: vec![panel(&[0.97, 0.99, 1.0]), panel(&[0.5, f64::NAN, 0.7]), panel(&[0.1, 0.2, 0.3])],
        };
        let figure = draw_bar_grid(&grid).unwrap();
        assert_eq!(figure.size(), (2 * PANEL_PX.0, TITLE_PX + LEGEND_ROW_PX + 6 + 2 * PANEL_PX.1));
        let rgb = figure.rgb();
        for i in 0..3 {
            let c = series_colour(i);
            let n = rgb.chunks_exact(3).filter(|p| p == &[c.0, c.1, c.2]).count();
            // The legend swatch alone is 14 × 14; the bars add many more.
            assert!(n > 14 * 14 * 2, "series {i}: {n} pixels");
        }
    }
}
