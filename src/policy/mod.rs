//! The 3D-CovDiffusion policy: tokens of ordered poses, a geometry- and history-conditioned
//! denoiser (differentiated by hand, `denoiser/`; its candle definition in `network.rs` is the
//! reference it is tested against, built for tests and with the `candle-reference` feature),
//! DDPM training with EMA, and chunked DDIM planning.

pub mod anchor;
pub mod config;
pub mod data;
pub mod denoiser;
pub mod guided;
pub mod local_geometry;
pub mod model;
#[cfg(any(test, feature = "candle-reference"))]
pub mod network;
pub mod optim;
pub mod planner;
pub mod run_comparison;
pub mod sample;
pub mod schedule;
pub mod surface_features;
pub mod tokens;
pub mod train;
pub mod validation;
pub mod weights_file;

pub use config::PolicyConfig;
pub use model::{Policy, PolicyError, PolicyMeta};
pub use guided::{GuidedOptions, InvalidGuidedOption, RepairReport};
pub use planner::{GuidedPath, normalised_cloud, plan_meshes, plan_meshes_guided, plan_parts};
pub use sample::{Oracle, PlanOptions, plan_tokens};
pub use schedule::{NoiseSchedule, Prediction};
pub use train::{TrainOptions, TrainReport, train, train_with_checkpoints};
