//! A trained policy on disk: `config.json`, `normalizer.json`, `meta.json` and the EMA weights
//! in `model.safetensors`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::config::PolicyConfig;
use super::denoiser::{Denoiser, Network};
use super::schedule::NoiseSchedule;
use super::tokens::{TOKEN_DIM, TokenNormalizer};
use super::weights_file::read_weights;

/// What training recorded about the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyMeta {
    /// Categories trained on.
    pub categories: Vec<String>,
    /// Training parts.
    pub parts: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Tokens of the longest training path (the rollout stops one chunk past it).
    pub max_tokens: usize,
}

/// Errors loading or saving a policy.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// A file could not be read or written.
    #[error("{path}: {message}", path = path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The model reads surface features (or a run trains with the surface term) and a part
    /// came without its mesh.
    #[error("{part}: {needs}, so it needs the part's mesh, not only its point cloud")]
    NeedsMesh {
        /// The part.
        part: String,
        /// What needs it.
        needs: &'static str,
    },
    /// Training settings that do not go together.
    #[error("training settings: {message}")]
    Settings {
        /// What is wrong.
        message: String,
    },
    /// candle failed (`covsim bench policy`'s candle column).
    #[cfg(feature = "candle-reference")]
    #[error("{context}: {source}")]
    Candle {
        /// What was being done.
        context: String,
        /// The error.
        source: candle_core::Error,
    },
}

impl PolicyError {
    /// [`PolicyError::NeedsMesh`] of a model with surface features.
    pub(crate) fn features_need_mesh(part: String) -> Self {
        Self::NeedsMesh {
            part,
            needs: "the model reads surface features (config.surface_features)",
        }
    }
}

#[cfg(feature = "candle-reference")]
impl PolicyError {
    pub(crate) fn candle(context: impl Into<String>) -> impl FnOnce(candle_core::Error) -> Self {
        let context = context.into();
        move |source| Self::Candle { context, source }
    }
}

pub(crate) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, PolicyError> {
    let err = |message: String| PolicyError::File {
        path: path.into(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| err(e.to_string()))
}

pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), PolicyError> {
    crate::atomic_write::write_json_atomically(path, value).map_err(|e| PolicyError::File {
        path: path.into(),
        message: e.to_string(),
    })
}

/// A loaded policy, ready to plan.
pub struct Policy {
    /// Its settings.
    pub config: PolicyConfig,
    /// Its token normaliser.
    pub normalizer: TokenNormalizer,
    /// What training recorded.
    pub meta: PolicyMeta,
    /// The network (EMA weights).
    pub denoiser: Denoiser,
    /// The noise schedule.
    pub schedule: NoiseSchedule,
}

impl Policy {
    /// Loads the policy in `dir`.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let config: PolicyConfig = read_json(&dir.join("config.json"))?;
        let normalizer: TokenNormalizer = read_json(&dir.join("normalizer.json"))?;
        let normalizer_path = dir.join("normalizer.json");
        let channels_ok = |v: &[f32]| v.len() == TOKEN_DIM && v.iter().all(|x| x.is_finite());
        if !(channels_ok(&normalizer.min) && channels_ok(&normalizer.max))
            || normalizer.min.iter().zip(&normalizer.max).any(|(a, b)| a > b)
        {
            return Err(PolicyError::File {
                path: normalizer_path,
                message: format!(
                    "min and max need {TOKEN_DIM} finite values each with min ≤ max (found {} and {})",
                    normalizer.min.len(),
                    normalizer.max.len()
                ),
            });
        }
        let meta: PolicyMeta = read_json(&dir.join("meta.json"))?;
        let weights = dir.join("model.safetensors");
        if !weights.is_file() {
            return Err(PolicyError::File {
                path: weights,
                message: "no weights (train a model with `covsim train`)".into(),
            });
        }
        let config_path = dir.join("config.json");
        let invalid = |message: String| PolicyError::File {
            path: config_path.clone(),
            message,
        };
        config.validate().map_err(invalid)?;
        let network = Network::new(&config);
        let tensors = read_weights(&weights)?;
        let params = network.layout().from_tensors(&tensors, "").map_err(|e| PolicyError::File {
            path: weights.clone(),
            message: format!("{e} (is config.json the one these weights were trained with?)"),
        })?;
        let denoiser = Denoiser::new(network, params);
        Ok(Self {
            schedule: NoiseSchedule::cosine(config.diffusion_steps),
            config,
            normalizer,
            meta,
            denoiser,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A copy of the shipped model folder with `file` replaced by `edit` of its text.
    fn broken(file: &str, edit: impl Fn(&str) -> String) -> (tempfile::TempDir, String) {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/covdiff");
        let dir = tempfile::tempdir().unwrap();
        for f in ["config.json", "normalizer.json", "meta.json", "model.safetensors"] {
            std::fs::copy(shipped.join(f), dir.path().join(f)).unwrap();
        }
        let text = std::fs::read_to_string(shipped.join(file)).unwrap();
        std::fs::write(dir.path().join(file), edit(&text)).unwrap();
        let message = match Policy::load(dir.path()) {
            Ok(_) => String::new(),
            Err(e) => e.to_string(),
        };
        (dir, message)
    }

    /// Settings a model cannot run with are errors naming the file (issue 15: these panicked or
    /// hung in planning).
    #[test]
    fn inconsistent_model_folders_are_named_errors() {
        let (_d, e) = broken("config.json", |t| t.replace("\"chunk_tokens\": 16", "\"chunk_tokens\": 0"));
        assert!(e.contains("config.json") && e.contains("chunk_tokens"), "{e}");
        let (_d, e) = broken("config.json", |t| t.replace("\"diffusion_steps\": 100", "\"diffusion_steps\": 0"));
        assert!(e.contains("config.json") && e.contains("diffusion_steps"), "{e}");
        let (_d, e) = broken("config.json", |t| t.replace("\"spacing\": 0.05", "\"spacing\": 0.0"));
        assert!(e.contains("config.json") && e.contains("spacing"), "{e}");
        let (_d, e) = broken("config.json", |t| t.replace("\"geometry_dim\": 64", "\"geometry_dim\": 32"));
        assert!(e.contains("model.safetensors") && e.contains("shape"), "{e}");
        let (_d, e) = broken("normalizer.json", |t| {
            let mut v: serde_json::Value = serde_json::from_str(t).unwrap();
            v["min"].as_array_mut().unwrap().pop();
            v.to_string()
        });
        assert!(e.contains("normalizer.json") && e.contains("28"), "{e}");
        let (_d, e) = broken("config.json", |t| t.to_string());
        assert!(e.is_empty(), "the unchanged copy loads: {e}");
    }
}
