//! The benchmark: part categories, procedural parts, the expert planner, datasets on disk and
//! their splits.

mod category;
pub mod cell_grid;
pub mod expert;
pub mod generate;
pub mod layout;
pub mod parts;
pub mod quality;
pub mod splits;

pub use category::Category;
pub use cell_grid::{CellGrid, PlanarRegion};
