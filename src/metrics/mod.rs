//! Metrics of a path: the paper's geometric ones, the planned poses as the gun meets them, and
//! the execution-aware ones.

pub mod execution;
pub mod geometric;
pub mod spray_pose;
