//! Metrics of a path: the paper's geometric ones (and, later, the execution-aware ones).

pub mod geometric;
