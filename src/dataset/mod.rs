//! The benchmark: part categories, procedural parts, the expert planner, datasets on disk and
//! their splits.

mod category;
pub mod cell_grid;
pub mod expert;
pub mod parts;

pub use category::Category;
pub use cell_grid::{CellGrid, PlanarRegion};
