//! Windows: a frame with mullions (vertical bars) and transoms (horizontal bars) around open panes.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{centred_box, largest_fitting, openings, uniform_mm};
use crate::dataset::CellGrid;

/// A window frame in the x–y plane. Ranges: width 0.9–2.0 m, height 0.8–1.8 m, depth 0.05–0.12 m,
/// outer bar 0.04–0.10 m, inner bars 60–100 % of the outer, 0–3 mullions, 0–2 transoms (fewer when
/// the panes would be narrower than 0.15 m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowParams {
    /// Outer width (x), m.
    pub width_m: f64,
    /// Outer height (y), m.
    pub height_m: f64,
    /// Frame depth (z), m.
    pub depth_m: f64,
    /// Width of the outer frame bars, m.
    pub frame_bar_m: f64,
    /// Width of the mullions and transoms, m.
    pub inner_bar_m: f64,
    /// Vertical inner bars.
    pub mullions: usize,
    /// Horizontal inner bars.
    pub transoms: usize,
}

/// Panes narrower than this are not generated.
const MIN_PANE_M: f64 = 0.15;

impl WindowParams {
    pub(super) fn sample(rng: &mut impl Rng) -> Self {
        let width_m = uniform_mm(rng, 0.9, 2.0);
        let height_m = uniform_mm(rng, 0.8, 1.8);
        let frame_bar_m = uniform_mm(rng, 0.04, 0.10);
        let inner_bar_m = (frame_bar_m * rng.random_range(0.6..=1.0) * 1000.0).round() / 1000.0;
        let fits = |span: f64, bars: usize| {
            (span - 2.0 * frame_bar_m - bars as f64 * inner_bar_m) / (bars + 1) as f64 >= MIN_PANE_M
        };
        let mullions = largest_fitting(rng.random_range(0..=3), |n| fits(width_m, n));
        let transoms = largest_fitting(rng.random_range(0..=2), |n| fits(height_m, n));
        Self {
            width_m,
            height_m,
            depth_m: uniform_mm(rng, 0.05, 0.12),
            frame_bar_m,
            inner_bar_m,
            mullions,
            transoms,
        }
    }

    pub(super) fn build(&self) -> CellGrid {
        let solid = centred_box([0.0; 3], [self.width_m, self.height_m, self.depth_m]);
        let (xs, pane_w) = openings(
            self.width_m - 2.0 * self.frame_bar_m,
            self.mullions + 1,
            self.inner_bar_m,
        );
        let (ys, pane_h) = openings(
            self.height_m - 2.0 * self.frame_bar_m,
            self.transoms + 1,
            self.inner_bar_m,
        );
        let through = 2.0 * self.depth_m;
        let panes: Vec<_> = ys
            .iter()
            .flat_map(|&y| {
                xs.iter()
                    .map(move |&x| centred_box([x, y, 0.0], [pane_w, pane_h, through]))
            })
            .collect();
        CellGrid::from_boxes(&[solid], &panes)
    }
}
