//! Shelves: open-front cabinets with a back panel, internal boards and vertical dividers.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{centred_box, largest_fitting, openings, uniform_mm};
use crate::dataset::CellGrid;

/// An open-front cabinet, front at +z. Ranges: width 0.35–0.8 m, height 0.3–0.9 m, depth 0.2–0.4 m,
/// panels 12–25 mm, 0–3 boards and 0–2 dividers (fewer when a compartment would be smaller than
/// 0.15 m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShelfParams {
    /// Outer width (x), m.
    pub width_m: f64,
    /// Outer height (y), m.
    pub height_m: f64,
    /// Outer depth (z), m.
    pub depth_m: f64,
    /// Panel thickness, m.
    pub panel_m: f64,
    /// Horizontal internal boards.
    pub boards: usize,
    /// Vertical internal dividers.
    pub dividers: usize,
}

/// Compartments smaller than this are not generated.
const MIN_COMPARTMENT_M: f64 = 0.15;

impl ShelfParams {
    pub(super) fn sample(rng: &mut impl Rng) -> Self {
        let width_m = uniform_mm(rng, 0.35, 0.8);
        let height_m = uniform_mm(rng, 0.3, 0.9);
        let panel_m = uniform_mm(rng, 0.012, 0.025);
        let fits = |span: f64, n: usize| {
            (span - (n + 2) as f64 * panel_m) / (n + 1) as f64 >= MIN_COMPARTMENT_M
        };
        let boards = largest_fitting(rng.random_range(0..=3), |n| fits(height_m, n));
        let dividers = largest_fitting(rng.random_range(0..=2), |n| fits(width_m, n));
        Self {
            width_m,
            height_m,
            depth_m: uniform_mm(rng, 0.2, 0.4),
            panel_m,
            boards,
            dividers,
        }
    }

    pub(super) fn build(&self) -> CellGrid {
        let p = self.panel_m;
        let solid = centred_box([0.0; 3], [self.width_m, self.height_m, self.depth_m]);
        let (xs, w) = openings(self.width_m - 2.0 * p, self.dividers + 1, p);
        let (ys, h) = openings(self.height_m - 2.0 * p, self.boards + 1, p);
        // Compartments run from the back panel's inner face out through the open front.
        let back_inner = -self.depth_m / 2.0 + p;
        let front_out = self.depth_m;
        let (zc, zd) = ((back_inner + front_out) / 2.0, front_out - back_inner);
        let cavities: Vec<_> = ys
            .iter()
            .flat_map(|&y| xs.iter().map(move |&x| centred_box([x, y, zc], [w, h, zd])))
            .collect();
        CellGrid::from_boxes(&[solid], &cavities)
    }
}
