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
    /// Cloud points nearest the last generated pose that a second, local PointNet encodes for
    /// every chunk (0: no local geometry, the paper's design). See `policy::local_geometry`.
    #[serde(default)]
    pub local_points: usize,
    /// Widths of the local PointNet's layers.
    #[serde(default = "default_local_widths")]
    pub local_widths: Vec<usize>,
    /// Local geometry embedding.
    #[serde(default = "default_local_dim")]
    pub local_dim: usize,
    /// Chunk positions relative to the last pose of the history instead of absolute
    /// (`tokens::relative_to_history`); the history itself stays absolute.
    #[serde(default)]
    pub relative_tokens: bool,
    /// The U-Net also reads, for every pose of the chunk it denoises, the offset to the part's
    /// nearest surface point and that point's normal (`policy::surface_features`); planning then
    /// needs the part's mesh, not only its cloud.
    #[serde(default)]
    pub surface_features: bool,
    /// A 1×1 convolution from the U-Net's input (the noisy chunk, and its surface features)
    /// straight to its output, added to the U-Net's: per-pose corrections at the chunk's full
    /// resolution, which the U-Net passes only through its downsampled levels (its shallowest
    /// skip is not used, as in Diffusion Policy).
    #[serde(default)]
    pub direct_path: bool,
    /// Across the surface, the network's output is a correction to the surface's own position
    /// (`policy::anchor`): the clean estimate's position adds a noise-dependent share of the
    /// nearest surface point's height along its normal, held where the noisy pose is near the
    /// surface; the surface features are read at the noisy pose x_t / √ᾱ. Needs the surface
    /// features and sample prediction.
    #[serde(default)]
    pub surface_anchor: bool,
}

fn default_local_widths() -> Vec<usize> {
    vec![32, 64]
}

fn default_local_dim() -> usize {
    32
}

/// Largest layer width a config may ask for: the shipped one uses 256, and a width of this size
/// already makes a 1e8-parameter layer.
const MAX_WIDTH: usize = 8192;

impl PolicyConfig {
    /// Surface feature channels per token at the U-Net's input (0 without surface features).
    pub fn surface_channels(&self) -> usize {
        if self.surface_features { super::surface_features::SURFACE_DIM } else { 0 }
    }

    /// Chunks must hold a multiple of this many tokens: 2 to the number of U-Net levels minus one.
    pub fn time_multiple(&self) -> usize {
        1 << self.unet_widths.len().saturating_sub(1)
    }

    /// Every setting within its bounds, before anything is sized from it: widths and dims in
    /// 1..=8192, at most 8 U-Net and 16 PointNet levels, U-Net widths divisible by the groups, an
    /// odd kernel up to 63, an even step embedding, chunk tokens a positive multiple of
    /// [`Self::time_multiple`] up to 4096, 1–1e6 points, 1–1e5 diffusion steps, a positive
    /// spacing. The error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let width = |key: &str, v: usize| {
            if (1..=MAX_WIDTH).contains(&v) {
                Ok(())
            } else {
                Err(format!("{key} {v} must be in 1..={MAX_WIDTH}"))
            }
        };
        if self.pointnet_widths.is_empty() || self.pointnet_widths.len() > 16 {
            return Err(format!("pointnet_widths must have 1 to 16 entries, has {}", self.pointnet_widths.len()));
        }
        if self.unet_widths.is_empty() || self.unet_widths.len() > 8 {
            return Err(format!("unet_widths must have 1 to 8 entries, has {}", self.unet_widths.len()));
        }
        for &w in &self.pointnet_widths {
            width("pointnet_widths entry", w)?;
        }
        if self.relative_tokens && !self.use_history {
            return Err("relative_tokens needs the history (use_history): chunks are generated relative to the last pose".into());
        }
        if self.surface_features && self.relative_tokens {
            return Err("surface_features needs absolute positions: it cannot be combined with relative_tokens".into());
        }
        if self.surface_anchor && !(self.surface_features && self.prediction == Prediction::Sample) {
            return Err("surface_anchor needs surface_features and sample prediction: the anchor is the clean pose's estimate".into());
        }
        if self.local_points > 0 {
            if self.local_points > self.points {
                return Err(format!("local_points {} must be at most points {}", self.local_points, self.points));
            }
            if self.local_widths.is_empty() || self.local_widths.len() > 16 {
                return Err(format!("local_widths must have 1 to 16 entries, has {}", self.local_widths.len()));
            }
            for &w in &self.local_widths {
                width("local_widths entry", w)?;
            }
            width("local_dim", self.local_dim)?;
        }
        for (key, v) in [
            ("geometry_dim", self.geometry_dim),
            ("history_hidden", self.history_hidden),
            ("history_dim", self.history_dim),
            ("step_embed_dim", self.step_embed_dim),
            ("groups", self.groups),
        ] {
            width(key, v)?;
        }
        for &w in &self.unet_widths {
            width("unet_widths entry", w)?;
            if !w.is_multiple_of(self.groups) {
                return Err(format!("unet_widths entry {w} must be divisible by groups {}", self.groups));
            }
        }
        if !self.step_embed_dim.is_multiple_of(2) {
            return Err(format!("step_embed_dim {} must be even (sines and cosines)", self.step_embed_dim));
        }
        if !(1..=63).contains(&self.kernel) || self.kernel.is_multiple_of(2) {
            return Err(format!("kernel {} must be odd, 1 to 63", self.kernel));
        }
        let multiple = self.time_multiple();
        if self.chunk_tokens == 0 || self.chunk_tokens > 4096 || !self.chunk_tokens.is_multiple_of(multiple) {
            return Err(format!(
                "chunk_tokens {} must be a positive multiple of {multiple} (2 to the number of U-Net levels minus one), at most 4096",
                self.chunk_tokens
            ));
        }
        if !(1..=1_000_000).contains(&self.points) {
            return Err(format!("points {} must be in 1..=1000000", self.points));
        }
        if !(1..=100_000).contains(&self.diffusion_steps) {
            return Err(format!("diffusion_steps {} must be in 1..=100000", self.diffusion_steps));
        }
        if !(self.spacing.is_finite() && self.spacing > 0.0) {
            return Err(format!("spacing {} must be a positive length", self.spacing));
        }
        Ok(())
    }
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
            local_points: 0,
            local_widths: default_local_widths(),
            local_dim: default_local_dim(),
            relative_tokens: false,
            surface_features: false,
            direct_path: false,
            surface_anchor: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_valid_and_each_bad_setting_is_named() {
        assert_eq!(PolicyConfig::default().validate(), Ok(()));
        let bad: [(&str, fn(&mut PolicyConfig)); 15] = [
            ("pointnet_widths", |c| c.pointnet_widths = vec![64, 1 << 40]),
            ("unet_widths", |c| c.unet_widths.clear()),
            ("divisible by groups", |c| c.unet_widths = vec![30, 64]),
            ("kernel", |c| c.kernel = 4),
            ("step_embed_dim", |c| c.step_embed_dim = 63),
            ("chunk_tokens", |c| c.chunk_tokens = 6),
            ("points", |c| c.points = 0),
            ("diffusion_steps", |c| c.diffusion_steps = 0),
            ("spacing", |c| c.spacing = f64::NAN),
            ("local_points", |c| c.local_points = 5000),
            ("relative_tokens needs the history", |c| {
                c.relative_tokens = true;
                c.use_history = false
            }),
            ("local_dim", |c| {
                c.local_points = 64;
                c.local_dim = 0
            }),
            ("surface_features needs absolute positions", |c| {
                c.surface_features = true;
                c.relative_tokens = true
            }),
            ("surface_anchor needs surface_features", |c| {
                c.surface_anchor = true;
                c.prediction = Prediction::Sample
            }),
            ("and sample prediction", |c| {
                c.surface_anchor = true;
                c.surface_features = true
            }),
        ];
        for (key, spoil) in bad {
            let mut c = PolicyConfig::default();
            spoil(&mut c);
            let e = c.validate().unwrap_err();
            assert!(e.contains(key), "{key}: {e}");
        }
    }

    /// A config.json written before local geometry existed reads as the paper's design.
    #[test]
    fn an_older_config_has_no_local_geometry() {
        let mut json = serde_json::to_value(PolicyConfig::default()).unwrap();
        for key in ["local_points", "local_widths", "local_dim", "relative_tokens", "surface_features", "direct_path", "surface_anchor"] {
            json.as_object_mut().unwrap().remove(key);
        }
        let config: PolicyConfig = serde_json::from_value(json).unwrap();
        assert_eq!(config, PolicyConfig::default());
        assert_eq!(config.local_points, 0);
    }
}
