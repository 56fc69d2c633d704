//! The benchmark: part categories (and, later, procedural parts, the expert planner and splits).

mod category;

pub use category::Category;
