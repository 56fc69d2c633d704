//! The policy's settings, saved beside its weights as `config.json`.

use serde::{Deserialize, Serialize};

use super::schedule::Prediction;

/// Network widths and the diffusion settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Tokens per generated chunk.
    pub chunk_tokens: usize,
    /// Points of the input cloud (farthest-point subsets of the cached 5120).
    pub points: usize,
    /// Widths of the PointNet layers (3 → …).
    pub pointnet_widths: Vec<usize>,
    /// Geometry embedding.
    pub geometry_dim: usize,
    /// Hidden width of the history MLP.
    pub history_hidden: usize,
    /// History embedding.
    pub history_dim: usize,
    /// Diffusion-step embedding.
    pub step_embed_dim: usize,
    /// Channel widths of the U-Net levels.
    pub unet_widths: Vec<usize>,
    /// Convolution kernel of the U-Net.
    pub kernel: usize,
    /// GroupNorm groups.
    pub groups: usize,
    /// Whether the history conditions the network (the Table IV ablation: off = "no traj").
    pub use_history: bool,
    /// Diffusion training steps.
    pub diffusion_steps: usize,
    /// What the network predicts.
    pub prediction: Prediction,
    /// Resampling spacing of paths, normalised units.
    pub spacing: f64,
}

impl Default for PolicyConfig {
    /// The shipped defaults, sized for training on 2 CPU cores: the paper's encoders
    /// (PointNet 64/128/256 → 64, history 128 → 64) and a three-level U-Net of 32/64/128
    /// channels. The U-Net dominates a step's cost: at batch 128 on 2 cores, 64/128/256 channels
    /// ran 0.62 steps/s and 32/64/128 ran 1.77, and in an hour of training three times the steps
    /// help more than the width. 1024 input points instead of 5120: the first 1024 of the
    /// farthest-point cloud still resolve the parts' bars and openings at the 0.05 spacing, and
    /// 256 points would save only a fifth of a step.
    fn default() -> Self {
        Self {
            chunk_tokens: 16,
            points: 1024,
            pointnet_widths: vec![64, 128, 256],
            geometry_dim: 64,
            history_hidden: 128,
            history_dim: 64,
            step_embed_dim: 64,
            unet_widths: vec![32, 64, 128],
            kernel: 5,
            groups: 8,
            use_history: true,
            diffusion_steps: 100,
            prediction: Prediction::Epsilon,
            spacing: 0.05,
        }
    }
}
