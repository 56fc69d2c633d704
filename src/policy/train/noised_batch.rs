//! One training batch: the drawn chunks, their diffusion steps and noise, and the noisy chunks
//! (with their surface features) in the denoiser's shapes.

use rand::Rng;

use super::TrainOptions;
use crate::policy::config::PolicyConfig;
use crate::policy::data::{BatchShape, PartWeights, PolicyPart, draw_batch};
use crate::policy::denoiser::TrainingBatch;
use crate::policy::schedule::{NoiseSchedule, Prediction, normal};
use crate::policy::surface_features::{ChunkSurface, PartSurface, chunk_surface};
use crate::policy::tokens::{TOKEN_DIM, TokenNormalizer};

/// One drawn batch with its diffusion steps and noise, in the denoiser's shapes.
#[derive(Debug, Clone, PartialEq)]
pub struct NoisedBatch {
    /// Point clouds (parts, points, 3).
    pub points: Vec<f32>,
    /// Number of parts.
    pub parts: usize,
    /// The part of each chunk.
    pub part_of_chunk: Vec<u32>,
    /// History tokens (chunks, 28).
    pub history: Vec<f32>,
    /// Local patches (chunks, local points, 3); empty without local geometry.
    pub local: Vec<f32>,
    /// Surface features of the noisy chunks (chunks, 28, H; read at x_t / √ᾱ with the surface
    /// anchor); empty without them.
    pub surface: Vec<f32>,
    /// With the surface anchor, the skip term added to the network's output (chunks, 28, H;
    /// `policy::anchor`); empty without it.
    pub skip: Vec<f32>,
    /// Clean chunks x₀ (chunks, 28, H).
    pub clean: Vec<f32>,
    /// The noise ε, same shape.
    pub noise: Vec<f32>,
    /// The diffusion step of each chunk.
    pub steps: Vec<f32>,
    /// √ᾱ·x₀ + √(1 − ᾱ)·ε, same shape.
    pub noisy: Vec<f32>,
    /// The index in the training parts of each chunk's part.
    pub part_index: Vec<usize>,
}

impl NoisedBatch {
    /// Draws a batch of `parts` (by `weights`) and its noise from `rng`; with the parts' `surfaces` (one per
    /// part, or none without surface features), the features of the noisy chunks.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn draw(
        parts: &[PolicyPart],
        weights: &PartWeights,
        surfaces: &[PartSurface],
        normalizer: &TokenNormalizer,
        config: &PolicyConfig,
        options: &TrainOptions,
        schedule: &NoiseSchedule,
        rng: &mut impl Rng,
    ) -> Self {
        let h = config.chunk_tokens;
        let shape = BatchShape {
            parts_per_batch: options.parts_per_batch,
            chunks_per_part: options.chunks_per_part,
            chunk_tokens: h,
            history_noise: options.history_noise,
            local_points: config.local_points,
            relative_tokens: config.relative_tokens,
        };
        let batch = draw_batch(parts, weights, normalizer, &shape, rng);
        let chunks = batch.part_of_chunk.len();
        let low = options.low_steps.clamp(1, schedule.steps());
        let steps: Vec<usize> = (0..chunks)
            .map(|_| {
                // No extra random number without the option: a uniform run draws what it drew.
                if options.low_step_share > 0.0 && rng.random_bool(options.low_step_share.min(1.0)) {
                    rng.random_range(0..low)
                } else {
                    rng.random_range(0..schedule.steps())
                }
            })
            .collect();
        let noise: Vec<f32> = (0..chunks * TOKEN_DIM * h).map(|_| normal(rng)).collect();
        let per_chunk = TOKEN_DIM * h;
        let noisy: Vec<f32> = (0..chunks * per_chunk)
            .map(|i| {
                let ab = schedule.alphas_cumprod[steps[i / per_chunk]];
                batch.target[i] * ab.sqrt() as f32 + noise[i] * (1.0 - ab).sqrt() as f32
            })
            .collect();
        let part_index: Vec<usize> = batch.part_of_chunk.iter().map(|&p| batch.drawn[p as usize]).collect();
        let surface = if config.surface_features {
            let rows: Vec<&PartSurface> = part_index.iter().map(|&i| &surfaces[i]).collect();
            let alpha_bars: Vec<f64> = steps.iter().map(|&t| schedule.alphas_cumprod[t]).collect();
            chunk_surface(&noisy, h, normalizer, &rows, config.surface_anchor.then_some(&alpha_bars[..]))
        } else {
            ChunkSurface { features: Vec::new(), skip: Vec::new() }
        };
        Self {
            surface: surface.features,
            skip: surface.skip,
            points: batch.points,
            parts: batch.parts,
            part_of_chunk: batch.part_of_chunk,
            history: batch.history,
            local: batch.local,
            clean: batch.target,
            noise,
            steps: steps.iter().map(|&s| s as f32).collect(),
            noisy,
            part_index,
        }
    }

    /// The network's inputs and the target of `prediction`.
    pub fn as_training(&self, prediction: Prediction) -> TrainingBatch<'_> {
        TrainingBatch {
            points: &self.points,
            parts: self.parts,
            part_of_chunk: &self.part_of_chunk,
            history: &self.history,
            local: &self.local,
            surface: &self.surface,
            noisy: &self.noisy,
            skip: &self.skip,
            steps: &self.steps,
            target: match prediction {
                Prediction::Epsilon => &self.noise,
                Prediction::Sample => &self.clean,
            },
            penalty: None,
        }
    }
}
