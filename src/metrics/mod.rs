//! Metrics of a path: the paper's geometric ones, the planned poses as the gun meets them, and
//! the execution-aware ones.

pub mod execution;
pub mod geometric;
pub mod spray_pose;

/// The `q`-quantile of sorted, non-empty `values` (the nearest rank).
pub(crate) fn quantile(values: &[f64], q: f64) -> f64 {
    values[((values.len() - 1) as f64 * q).round() as usize]
}
