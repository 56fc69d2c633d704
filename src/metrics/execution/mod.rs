//! Execution-aware metrics: what the film on the part and the executed motion say about a path,
//! beside the paper's geometric metrics of the same path.

mod flow_fit;
mod thickness;

pub use flow_fit::{FLOW_SCALE_RANGE, FlowFit, fit_flow};
pub use thickness::{
    FilmSpec, ThicknessCoverage, ThicknessStats, thickness_coverage, thickness_stats,
    weighted_quantile,
};
