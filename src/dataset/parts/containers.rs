//! Containers: open-top tubs (the opening faces the gun, +z), painted inside and on the rim.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{centred_box, uniform_mm};
use crate::dataset::CellGrid;

/// An open box. Ranges: width (x) 0.9–1.7 m, length (y) 0.6–1.3 m, depth (z) 0.3–0.8 m, walls and
/// bottom 10–40 mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContainerParams {
    /// Outer width (x), m.
    pub width_m: f64,
    /// Outer length (y), m.
    pub length_m: f64,
    /// Outer depth (z), m.
    pub depth_m: f64,
    /// Wall thickness, m.
    pub wall_m: f64,
    /// Bottom thickness, m.
    pub bottom_m: f64,
}

impl ContainerParams {
    pub(super) fn sample(rng: &mut impl Rng) -> Self {
        Self {
            width_m: uniform_mm(rng, 0.9, 1.7),
            length_m: uniform_mm(rng, 0.6, 1.3),
            depth_m: uniform_mm(rng, 0.3, 0.8),
            wall_m: uniform_mm(rng, 0.01, 0.04),
            bottom_m: uniform_mm(rng, 0.01, 0.04),
        }
    }

    pub(super) fn build(&self) -> CellGrid {
        let solid = centred_box([0.0; 3], [self.width_m, self.length_m, self.depth_m]);
        let (w, l) = (
            self.width_m - 2.0 * self.wall_m,
            self.length_m - 2.0 * self.wall_m,
        );
        let bottom_inner = -self.depth_m / 2.0 + self.bottom_m;
        let top_out = self.depth_m;
        let inside = centred_box(
            [0.0, 0.0, (bottom_inner + top_out) / 2.0],
            [w, l, top_out - bottom_inner],
        );
        CellGrid::from_boxes(&[solid], &[inside])
    }
}
