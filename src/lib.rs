//! covsim: plans spray-painting coverage paths and checks them.
//!
//! The library is organised by stage of the data flow (see `docs/ARCHITECTURE.md`):
//! [`geometry`] (meshes, point clouds, normalisation), [`trajectory`] (paths and their file
//! formats), [`metrics`] (the paper's geometric metrics) and [`dataset`] (the benchmark's
//! categories). Every length is in metres unless a name says otherwise.

pub mod atomic_write;
pub mod baseline;
pub mod bench;
pub mod dataset;
pub mod eval;
pub mod geometry;
pub mod limits;
pub mod metrics;
pub mod policy;
pub mod report;
pub mod robot;
pub mod scene;
pub mod sim;
pub mod speed_plan;
pub mod spray;
pub mod suite;
pub mod trajectory;
pub mod units;
