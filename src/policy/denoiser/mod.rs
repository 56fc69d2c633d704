//! The denoiser of 3D-CovDiffusion, forward and backward written out by hand over one flat
//! parameter buffer: a PointNet geometry encoder, a history MLP, a sinusoidal diffusion-step
//! embedding, and a 1-D temporal U-Net whose every residual block is modulated by FiLM from
//! the condition [step, geometry, history].
//!
//! Why not candle's autograd: at the shipped batch a candle training step spent most of its
//! time outside matrix products (per-element broadcast sums, zero-filled gradient
//! accumulation, freed buffers faulted back in, conv weights permuted on every call) and ran
//! 8× slower than PyTorch on the same CPU. Here every linear layer and convolution is one
//! `gemm` call on channels-last activations, weights stay in candle's layout (read transposed
//! through strides), and the max-pool's backward touches only the points that hold a maximum.
//! The candle definition in `policy::network` is kept as the reference these gradients are
//! tested against (`tests.rs`), and its tensor names are the ones the files use.
//!
//! Shapes at the boundary follow candle's: points (B, N, 3); history (B, 28); noisy chunk
//! (B, 28, H) with H tokens along time; output (B, 28, H).

mod condition;
mod layers;
mod matmul;
mod params;
mod pointnet;
#[cfg(test)]
mod tests;
mod unet;

pub use params::{ParamEntry, ParamError, ParamLayout};

use condition::{HistoryMlp, StepEmbedding};
use params::Scope;
use pointnet::PointNet;
use unet::Unet;

use super::config::PolicyConfig;
use super::tokens::TOKEN_DIM;

/// The network's structure: layers and where their parameters lie in the flat buffer.
pub struct Network {
    geometry: PointNet,
    history: Option<HistoryMlp>,
    step: StepEmbedding,
    unet: Unet,
    layout: ParamLayout,
    geometry_dim: usize,
    /// Chunks must be a multiple of this many tokens (2^(levels − 1)).
    time_multiple: usize,
}

/// One training batch, in candle's shapes (see the module documentation).
pub struct TrainingBatch<'a> {
    /// Point clouds [parts, points, 3].
    pub points: &'a [f32],
    /// Number of parts.
    pub parts: usize,
    /// The part of each chunk.
    pub part_of_chunk: &'a [u32],
    /// History tokens [chunks, 28].
    pub history: &'a [f32],
    /// Noised chunks (chunks, 28, H).
    pub noisy: &'a [f32],
    /// The diffusion step of each chunk.
    pub steps: &'a [f32],
    /// What the network should output (chunks, 28, H).
    pub target: &'a [f32],
}

/// (B, a, b) → (B, b, a).
fn transpose_last(x: &[f32], a: usize, b: usize) -> Vec<f32> {
    let mut out = vec![0.0; x.len()];
    for (src, dst) in x.chunks(a * b).zip(out.chunks_mut(a * b)) {
        for i in 0..a {
            for j in 0..b {
                dst[j * a + i] = src[i * b + j];
            }
        }
    }
    out
}

impl Network {
    /// The network of `config`. Its parameters' names and shapes are those of the candle
    /// definition (`policy::network::Denoiser`).
    pub fn new(config: &PolicyConfig) -> Self {
        let mut layout = ParamLayout::default();
        let mut root = Scope::root(&mut layout);
        let geometry = PointNet::new(&mut root.pp("geometry"), &config.pointnet_widths, config.geometry_dim);
        let history = config
            .use_history
            .then(|| HistoryMlp::new(&mut root.pp("history"), config.history_hidden, config.history_dim));
        let step = StepEmbedding::new(&mut root.pp("step"), config.step_embed_dim);
        let cond_dim = config.step_embed_dim + config.geometry_dim + history.as_ref().map_or(0, HistoryMlp::dim);
        let unet = Unet::new(&mut root.pp("unet"), config, cond_dim);
        Self {
            geometry,
            history,
            step,
            unet,
            layout,
            geometry_dim: config.geometry_dim,
            time_multiple: 1 << config.unet_widths.len().saturating_sub(1),
        }
    }

    /// Where every parameter lies.
    pub fn layout(&self) -> &ParamLayout {
        &self.layout
    }

    /// Chunks must hold a multiple of this many tokens.
    pub fn time_multiple(&self) -> usize {
        self.time_multiple
    }

    /// The geometry embeddings [parts, geometry_dim] of clouds [parts, points, 3].
    pub fn encode_geometry(&self, params: &[f32], points: &[f32], parts: usize) -> Vec<f32> {
        self.geometry.encode(params, points, parts)
    }

    /// The condition [batch, step ‖ geometry ‖ history] and the caches of its encoders.
    fn condition(
        &self,
        params: &[f32],
        steps: &[f32],
        geometry: &[f32],
        history: &[f32],
    ) -> (Vec<f32>, condition::StepCache, Option<condition::HistoryCache>) {
        let (step, step_cache) = self.step.forward(params, steps);
        let hist = self.history.as_ref().map(|h| h.forward(params, history));
        let batch = steps.len();
        let mut cond = Vec::new();
        for b in 0..batch {
            cond.extend_from_slice(&step[b * self.step.dim()..(b + 1) * self.step.dim()]);
            cond.extend_from_slice(&geometry[b * self.geometry_dim..(b + 1) * self.geometry_dim]);
            if let (Some(h), Some((out, _))) = (&self.history, &hist) {
                cond.extend_from_slice(&out[b * h.dim()..(b + 1) * h.dim()]);
            }
        }
        (cond, step_cache, hist.map(|(_, c)| c))
    }

    /// The network output (B, 28, H) for noisy chunks `x` (B, 28, H) at diffusion steps
    /// `steps` (B), with geometry embeddings (B, geometry_dim) and history tokens (B, 28).
    pub fn forward(&self, params: &[f32], x: &[f32], steps: &[f32], geometry: &[f32], history: &[f32]) -> Vec<f32> {
        let batch = steps.len();
        let time = x.len() / (batch * TOKEN_DIM);
        assert!(time % self.time_multiple == 0, "chunks of {time} tokens: need a multiple of {}", self.time_multiple);
        let (cond, _, _) = self.condition(params, steps, geometry, history);
        let rows = transpose_last(x, TOKEN_DIM, time);
        let (y, _) = self.unet.forward(params, &rows, &cond, batch, time);
        transpose_last(&y, time, TOKEN_DIM)
    }

    /// The batch's loss, mean((output − target)²), with its gradient written into `grad`
    /// (overwritten; the layout's length).
    pub fn loss_and_gradient(&self, params: &[f32], batch: &TrainingBatch, grad: &mut [f32]) -> f32 {
        grad.fill(0.0);
        let chunks = batch.steps.len();
        let time = batch.noisy.len() / (chunks * TOKEN_DIM);
        assert!(time % self.time_multiple == 0, "chunks of {time} tokens: need a multiple of {}", self.time_multiple);
        let (part_geometry, geometry_cache) = self.geometry.forward(params, batch.points, batch.parts);
        let gd = self.geometry_dim;
        let geometry: Vec<f32> = batch
            .part_of_chunk
            .iter()
            .flat_map(|&p| part_geometry[p as usize * gd..(p as usize + 1) * gd].iter().copied())
            .collect();
        let (cond, step_cache, history_cache) = self.condition(params, batch.steps, &geometry, batch.history);
        let rows = transpose_last(batch.noisy, TOKEN_DIM, time);
        let (y, unet_cache) = self.unet.forward(params, &rows, &cond, chunks, time);
        let target = transpose_last(batch.target, TOKEN_DIM, time);
        let n = y.len() as f64;
        let mut loss = 0.0f64;
        let d_y: Vec<f32> = y
            .iter()
            .zip(&target)
            .map(|(o, t)| {
                let d = o - t;
                loss += f64::from(d) * f64::from(d);
                (2.0 * f64::from(d) / n) as f32
            })
            .collect();
        let d_cond = self.unet.backward(params, grad, &unet_cache, &d_y);
        let cond_dim = d_cond.len() / chunks;
        let sd = self.step.dim();
        let d_step: Vec<f32> = d_cond.chunks(cond_dim).flat_map(|c| c[..sd].iter().copied()).collect();
        self.step.backward(params, grad, &step_cache, &d_step);
        if let (Some(h), Some(cache)) = (&self.history, &history_cache) {
            let d_hist: Vec<f32> = d_cond.chunks(cond_dim).flat_map(|c| c[sd + gd..].iter().copied()).collect();
            h.backward(params, grad, cache, &d_hist);
        }
        let mut d_part = vec![0.0; batch.parts * gd];
        for (c, &p) in d_cond.chunks(cond_dim).zip(batch.part_of_chunk) {
            let dst = &mut d_part[p as usize * gd..(p as usize + 1) * gd];
            dst.iter_mut().zip(&c[sd..sd + gd]).for_each(|(a, d)| *a += d);
        }
        self.geometry.backward(params, grad, &geometry_cache, &d_part);
        (loss / n) as f32
    }
}

/// A network with fixed weights, for planning.
pub struct Denoiser {
    network: Network,
    params: Vec<f32>,
}

impl Denoiser {
    /// The network of `config` with `params` (the layout's length).
    pub fn new(network: Network, params: Vec<f32>) -> Self {
        assert_eq!(params.len(), network.layout().len(), "one value per parameter");
        Self { network, params }
    }

    /// The structure.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// The weights.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// See [`Network::encode_geometry`].
    pub fn encode_geometry(&self, points: &[f32], parts: usize) -> Vec<f32> {
        self.network.encode_geometry(&self.params, points, parts)
    }

    /// See [`Network::forward`].
    pub fn forward(&self, x: &[f32], steps: &[f32], geometry: &[f32], history: &[f32]) -> Vec<f32> {
        self.network.forward(&self.params, x, steps, geometry, history)
    }
}
