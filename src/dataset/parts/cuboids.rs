//! Cuboids: closed boxes of varied proportions.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{centred_box, uniform_mm};
use crate::dataset::CellGrid;

/// A box. Ranges: width (x) 0.8–1.8 m, height (y) 0.5–1.3 m, depth (z) 0.3–1.0 m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CuboidParams {
    /// Size along x, m.
    pub width_m: f64,
    /// Size along y, m.
    pub height_m: f64,
    /// Size along z, m.
    pub depth_m: f64,
}

impl CuboidParams {
    pub(super) fn sample(rng: &mut impl Rng) -> Self {
        Self {
            width_m: uniform_mm(rng, 0.8, 1.8),
            height_m: uniform_mm(rng, 0.5, 1.3),
            depth_m: uniform_mm(rng, 0.3, 1.0),
        }
    }

    pub(super) fn build(&self) -> CellGrid {
        CellGrid::from_boxes(
            &[centred_box(
                [0.0; 3],
                [self.width_m, self.height_m, self.depth_m],
            )],
            &[],
        )
    }
}
