//! Metrics of a path: the paper's geometric ones and the execution-aware ones.

pub mod execution;
pub mod geometric;
