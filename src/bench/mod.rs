//! Benchmarks run by `covsim bench`: each times covsim's implementation against a baseline
//! measured in the same run and reports the ratio.

pub mod coverage;
pub mod eval;
pub mod execute;
pub mod policy;
mod policy_candle;
