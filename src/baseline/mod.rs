//! The paper's baselines beside the diffusion policy, trained on the same data: set regressors
//! of poses (Point-Wise) and of segments (PaintNet-style, λ = 4) with heuristic ordering and
//! stitching. The Multi-Path variant samples the policy several times and is a suite source
//! (`crate::suite`), not a model of its own.

pub mod chamfer;
pub mod ordering;
pub mod regressor;

pub use ordering::{Pose, order_segments};
pub use regressor::{Regressor, RegressorConfig, RegressorMeta, RegressorTrainOptions, train_regressor};
