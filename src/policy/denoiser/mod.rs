//! The denoiser of 3D-CovDiffusion, forward and backward written out by hand over one flat
//! parameter buffer: a PointNet geometry encoder, a history MLP, a sinusoidal diffusion-step
//! embedding, and a 1-D temporal U-Net whose every residual block is modulated by FiLM from
//! the condition [step, geometry, history, local geometry (when configured)].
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
//! (B, 28, H) with H tokens along time; surface features (B, 28, H) when the config has them
//! (`policy::surface_features`), joined to the chunk's channels at the U-Net's input; output
//! (B, 28, H).

mod condition;
mod layers;
mod matmul;
mod forward_matmul;
mod parallel;
mod params;
mod pointnet;
#[cfg(test)]
mod tests;
mod unet;

pub use forward_matmul::{KERNEL_ENV, KernelError, MatmulKernel};
pub use params::{ParamEntry, ParamError, ParamLayout};

use condition::{HistoryMlp, StepEmbedding};
use rayon::prelude::*;
use std::time::Instant;
pub(crate) use layers::Linear;
pub(crate) use params::Scope;
pub(crate) use pointnet::PointNet;
use unet::Unet;

use super::config::PolicyConfig;
use super::tokens::TOKEN_DIM;

/// The network's structure: layers and where their parameters lie in the flat buffer.
pub struct Network {
    geometry: PointNet,
    history: Option<HistoryMlp>,
    step: StepEmbedding,
    unet: Unet,
    /// The local PointNet and the points of its patches (`policy::local_geometry`).
    local: Option<(PointNet, usize)>,
    layout: ParamLayout,
    geometry_dim: usize,
    local_dim: usize,
    /// Surface feature channels per token at the U-Net's input (0: none).
    surface_dim: usize,
    /// Chunks must be a multiple of this many tokens (2^(levels − 1)).
    time_multiple: usize,
}

/// One training batch, in the shapes of the module documentation.
pub struct TrainingBatch<'a> {
    /// Point clouds [parts, points, 3].
    pub points: &'a [f32],
    /// Number of parts.
    pub parts: usize,
    /// The part of each chunk.
    pub part_of_chunk: &'a [u32],
    /// History tokens [chunks, 28].
    pub history: &'a [f32],
    /// Local patches [chunks, local points, 3]; empty without local geometry.
    pub local: &'a [f32],
    /// Surface features of the noised chunks (chunks, 28, H); empty without them.
    pub surface: &'a [f32],
    /// Noised chunks (chunks, 28, H).
    pub noisy: &'a [f32],
    /// Added to the network's output before the loss (chunks, 28, H): the surface anchor's skip
    /// term (`policy::anchor`), so that the loss and the penalty see the clean estimate; empty
    /// for none. The gradient with respect to the output is the estimate's.
    pub skip: &'a [f32],
    /// The diffusion step of each chunk.
    pub steps: &'a [f32],
    /// What the network should output (chunks, 28, H).
    pub target: &'a [f32],
    /// An extra term on the output, added to the loss (none: the plain DDPM objective).
    pub penalty: Option<&'a (dyn OutputPenalty + Sync)>,
}

/// A term on the network's output added to the DDPM loss, which only the caller can compute
/// (e.g. how far the predicted poses lie from the part's surface).
pub trait OutputPenalty {
    /// For chunk `chunk` of the batch, its output `y` and its target (both (H, 28), time-major):
    /// adds `scale` × the term's gradient with respect to `y` into `d_y` and returns the term
    /// (unscaled). The loss is (squared error + terms) / the batch's output count.
    fn add(&self, chunk: usize, y: &[f32], target: &[f32], d_y: &mut [f32], scale: f64) -> f64;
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
        let local = (config.local_points > 0).then(|| {
            let net = PointNet::new(&mut root.pp("local_geometry"), &config.local_widths, config.local_dim);
            (net, config.local_points)
        });
        let local_dim = if local.is_some() { config.local_dim } else { 0 };
        let cond_dim = config.step_embed_dim + config.geometry_dim + history.as_ref().map_or(0, HistoryMlp::dim) + local_dim;
        let surface_dim = config.surface_channels();
        let unet = Unet::new(&mut root.pp("unet"), config, TOKEN_DIM + surface_dim, cond_dim);
        Self {
            geometry,
            history,
            step,
            unet,
            local,
            layout,
            geometry_dim: config.geometry_dim,
            local_dim,
            surface_dim,
            time_multiple: config.time_multiple(),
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
        let per_part = points.len() / parts.max(1);
        parallel::map_ranges(&parallel::inference_shards(parts), |r| {
            self.geometry.encode(params, &points[r.start * per_part..r.end * per_part], r.len())
        })
        .concat()
    }

    /// Points of each local patch (0: no local geometry).
    pub fn local_points(&self) -> usize {
        self.local.as_ref().map_or(0, |(_, k)| *k)
    }

    /// The condition [batch, step ‖ geometry ‖ history ‖ local] and the caches of its encoders.
    fn condition(&self, params: &[f32], rows: &ShardRows) -> (Vec<f32>, ConditionCache) {
        let (step, step_cache) = self.step.forward(params, rows.steps);
        let hist = self.history.as_ref().map(|h| h.forward(params, rows.history));
        let batch = rows.steps.len();
        let local = self.local.as_ref().map(|(net, _)| net.forward(params, rows.local, batch));
        let mut cond = Vec::new();
        for b in 0..batch {
            cond.extend_from_slice(&step[b * self.step.dim()..(b + 1) * self.step.dim()]);
            cond.extend_from_slice(&rows.geometry[b * self.geometry_dim..(b + 1) * self.geometry_dim]);
            if let (Some(h), Some((out, _))) = (&self.history, &hist) {
                cond.extend_from_slice(&out[b * h.dim()..(b + 1) * h.dim()]);
            }
            if let Some((out, _)) = &local {
                cond.extend_from_slice(&out[b * self.local_dim..(b + 1) * self.local_dim]);
            }
        }
        let cache = ConditionCache {
            step: step_cache,
            history: hist.map(|(_, c)| c),
            local: local.map(|(_, c)| c),
        };
        (cond, cache)
    }

    /// The output of one shard, channels last [batch, H, 28], and what its backward needs.
    fn forward_shard(&self, params: &[f32], rows: &ShardRows) -> (Vec<f32>, ShardCache) {
        let batch = rows.steps.len();
        let time = rows.x.len() / (batch * TOKEN_DIM);
        let (cond, condition) = self.condition(params, rows);
        let mut tokens = transpose_last(rows.x, TOKEN_DIM, time);
        if self.surface_dim > 0 {
            tokens = unet::concat_channels(&tokens, &transpose_last(rows.surface, self.surface_dim, time), TOKEN_DIM, self.surface_dim);
        }
        let (y, unet) = self.unet.forward(params, &tokens, &cond, batch, time);
        (y, ShardCache { condition, unet })
    }

    /// Surface feature channels per token the network reads (0: none).
    pub fn surface_dim(&self) -> usize {
        self.surface_dim
    }

    /// The network output (B, 28, H) for noisy chunks `x` (B, 28, H) at diffusion steps
    /// `steps` (B), with geometry embeddings (B, geometry_dim), history tokens (B, 28), local
    /// patches (B, local points, 3; empty without local geometry) and the surface features of
    /// `x` (B, 28, H; empty without them).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(&self, params: &[f32], x: &[f32], steps: &[f32], geometry: &[f32], history: &[f32], local: &[f32], surface: &[f32]) -> Vec<f32> {
        let batch = steps.len();
        let time = x.len() / (batch.max(1) * TOKEN_DIM);
        assert!(time.is_multiple_of(self.time_multiple), "chunks of {time} tokens: need a multiple of {}", self.time_multiple);
        let per_local = 3 * self.local_points();
        assert_eq!(local.len(), batch * per_local, "one local patch per row");
        let per_surface = self.surface_dim * time;
        assert_eq!(surface.len(), batch * per_surface, "surface features for every row, or none without them");
        let (per_x, gd) = (TOKEN_DIM * time, self.geometry_dim);
        parallel::map_ranges(&parallel::inference_shards(batch), |r| {
            let (y, _) = self.forward_shard(
                params,
                &ShardRows {
                    x: &x[r.start * per_x..r.end * per_x],
                    steps: &steps[r.clone()],
                    geometry: &geometry[r.start * gd..r.end * gd],
                    history: &history[r.start * TOKEN_DIM..r.end * TOKEN_DIM],
                    local: &local[r.start * per_local..r.end * per_local],
                    surface: &surface[r.start * per_surface..r.end * per_surface],
                },
            );
            transpose_last(&y, time, TOKEN_DIM)
        })
        .concat()
    }

    /// The batch's loss, mean((output − target)²), with its gradient in `grads.sum()`.
    pub fn loss_and_gradient(&self, params: &[f32], batch: &TrainingBatch, grads: &mut Gradients) -> f32 {
        self.loss_and_gradient_timed(params, batch, grads, &mut PhaseTimes::default())
    }

    /// [`Network::loss_and_gradient`], adding each phase's wall time to `times`.
    ///
    /// In three parallel phases over fixed shards ([`parallel::TRAINING_SHARDS`]): the
    /// PointNet forward over shards of parts; everything per chunk (condition, U-Net, loss and
    /// their backward) over shards of chunks; the PointNet backward over the part shards. Shard
    /// i of either kind accumulates into gradient buffer i; the buffers are summed in order.
    pub fn loss_and_gradient_timed(&self, params: &[f32], batch: &TrainingBatch, grads: &mut Gradients, times: &mut PhaseTimes) -> f32 {
        let started = Instant::now();
        let chunks = batch.steps.len();
        let time = batch.noisy.len() / (chunks * TOKEN_DIM);
        assert!(time.is_multiple_of(self.time_multiple), "chunks of {time} tokens: need a multiple of {}", self.time_multiple);
        assert_eq!(grads.sum.len(), self.layout.len(), "gradient buffers of this network");
        let (gd, per_x) = (self.geometry_dim, TOKEN_DIM * time);
        let per_local = 3 * self.local_points();
        assert_eq!(batch.local.len(), chunks * per_local, "one local patch per chunk");
        let per_surface = self.surface_dim * time;
        assert_eq!(batch.surface.len(), chunks * per_surface, "surface features for every chunk, or none without them");
        assert!(batch.skip.is_empty() || batch.skip.len() == batch.noisy.len(), "a skip term for every chunk, or none");
        let per_part = batch.points.len() / batch.parts.max(1);
        let part_shards = parallel::ranges(batch.parts, parallel::TRAINING_SHARDS);
        let encoded = parallel::map_ranges(&part_shards, |r| {
            self.geometry.forward(params, &batch.points[r.start * per_part..r.end * per_part], r.len())
        });
        let part_geometry: Vec<f32> = encoded.iter().flat_map(|(g, _)| g.iter().copied()).collect();
        times.pointnet_forward_s += started.elapsed().as_secs_f64();
        let started = Instant::now();
        let n = (chunks * per_x) as f64;
        let chunk_shards = parallel::ranges(chunks, parallel::TRAINING_SHARDS);
        let per_chunk: Vec<(f64, Vec<f32>)> = chunk_shards
            .par_iter()
            .zip(grads.shards.par_iter_mut())
            .map(|(r, shard_grad)| {
                shard_grad.fill(0.0);
                let geometry: Vec<f32> = batch.part_of_chunk[r.clone()]
                    .iter()
                    .flat_map(|&p| part_geometry[p as usize * gd..(p as usize + 1) * gd].iter().copied())
                    .collect();
                let (y, cache) = self.forward_shard(
                    params,
                    &ShardRows {
                        x: &batch.noisy[r.start * per_x..r.end * per_x],
                        steps: &batch.steps[r.clone()],
                        geometry: &geometry,
                        history: &batch.history[r.start * TOKEN_DIM..r.end * TOKEN_DIM],
                        local: &batch.local[r.start * per_local..r.end * per_local],
                        surface: &batch.surface[r.start * per_surface..r.end * per_surface],
                    },
                );
                let target = transpose_last(&batch.target[r.start * per_x..r.end * per_x], TOKEN_DIM, time);
                let y = if batch.skip.is_empty() {
                    y
                } else {
                    let skip = transpose_last(&batch.skip[r.start * per_x..r.end * per_x], TOKEN_DIM, time);
                    y.iter().zip(&skip).map(|(o, s)| o + s).collect()
                };
                let mut loss = 0.0f64;
                let mut d_y: Vec<f32> = y
                    .iter()
                    .zip(&target)
                    .map(|(o, t)| {
                        let d = f64::from(o - t);
                        loss += d * d;
                        (2.0 * d / n) as f32
                    })
                    .collect();
                if let Some(penalty) = batch.penalty {
                    for (i, c) in r.clone().enumerate() {
                        let at = i * per_x..(i + 1) * per_x;
                        loss += penalty.add(c, &y[at.clone()], &target[at.clone()], &mut d_y[at], 1.0 / n);
                    }
                }
                let d_geometry = self.backward_shard(params, shard_grad, &cache, &d_y);
                (loss, d_geometry)
            })
            .collect();
        let mut d_part = vec![0.0; batch.parts * gd];
        let mut loss = 0.0;
        for (r, (shard_loss, d_geometry)) in chunk_shards.iter().zip(per_chunk) {
            loss += shard_loss;
            for (d, &p) in d_geometry.chunks(gd).zip(&batch.part_of_chunk[r.clone()]) {
                let dst = &mut d_part[p as usize * gd..(p as usize + 1) * gd];
                dst.iter_mut().zip(d).for_each(|(a, b)| *a += b);
            }
        }
        times.chunks_s += started.elapsed().as_secs_f64();
        let started = Instant::now();
        // Buffers past the chunk shards' (fewer chunks than parts: never in training) start
        // from zero here.
        let used = chunk_shards.len();
        part_shards
            .par_iter()
            .zip(&encoded)
            .zip(grads.shards.par_iter_mut().enumerate())
            .for_each(|((r, (_, cache)), (i, shard_grad))| {
                if i >= used {
                    shard_grad.fill(0.0);
                }
                self.geometry.backward(params, shard_grad, cache, &d_part[r.start * gd..r.end * gd]);
            });
        times.pointnet_backward_s += started.elapsed().as_secs_f64();
        let started = Instant::now();
        let shards = used.max(part_shards.len());
        let (first, rest) = grads.shards[..shards].split_first().expect("at least one shard");
        grads.sum.copy_from_slice(first);
        for g in rest {
            grads.sum.iter_mut().zip(g).for_each(|(a, b)| *a += b);
        }
        times.gradient_sum_s += started.elapsed().as_secs_f64();
        (loss / n) as f32
    }

    /// The backward of one chunk shard; returns the gradient of its geometry rows.
    fn backward_shard(&self, params: &[f32], grad: &mut [f32], cache: &ShardCache, d_y: &[f32]) -> Vec<f32> {
        let d_cond = self.unet.backward(params, grad, &cache.unet, d_y);
        let batch = cache.unet.batch();
        let cond_dim = d_cond.len() / batch.max(1);
        let (sd, gd) = (self.step.dim(), self.geometry_dim);
        let hd = self.history.as_ref().map_or(0, HistoryMlp::dim);
        let condition = &cache.condition;
        let d_step: Vec<f32> = d_cond.chunks(cond_dim).flat_map(|c| c[..sd].iter().copied()).collect();
        self.step.backward(params, grad, &condition.step, &d_step);
        if let (Some(h), Some(hc)) = (&self.history, &condition.history) {
            let d_hist: Vec<f32> = d_cond.chunks(cond_dim).flat_map(|c| c[sd + gd..sd + gd + hd].iter().copied()).collect();
            h.backward(params, grad, hc, &d_hist);
        }
        if let (Some((net, _)), Some(lc)) = (&self.local, &condition.local) {
            let d_local: Vec<f32> = d_cond.chunks(cond_dim).flat_map(|c| c[sd + gd + hd..].iter().copied()).collect();
            net.backward(params, grad, lc, &d_local);
        }
        d_cond.chunks(cond_dim).flat_map(|c| c[sd..sd + gd].iter().copied()).collect()
    }
}

/// The gradient buffers of training steps, kept from step to step (a fresh 5.6 MB buffer per
/// shard and step cost the kernel's page zeroing every time): one per shard and their sum.
pub struct Gradients {
    shards: Vec<Vec<f32>>,
    sum: Vec<f32>,
}

impl Gradients {
    /// Buffers for `network`.
    pub fn new(network: &Network) -> Self {
        let len = network.layout().len();
        Self {
            shards: vec![vec![0.0; len]; parallel::TRAINING_SHARDS],
            sum: vec![0.0; len],
        }
    }

    /// The last step's gradient.
    pub fn sum(&self) -> &[f32] {
        &self.sum
    }
}

/// Wall time of the phases of [`Network::loss_and_gradient`], summed over calls.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PhaseTimes {
    /// The PointNet forward over the part shards.
    pub pointnet_forward_s: f64,
    /// Condition encoders, U-Net, loss and their backward over the chunk shards.
    pub chunks_s: f64,
    /// The PointNet backward (rows holding a maximum) over the part shards.
    pub pointnet_backward_s: f64,
    /// Summing the shards' gradient buffers.
    pub gradient_sum_s: f64,
}

impl PhaseTimes {
    /// Every phase multiplied by `factor` (summed times → means per step).
    pub fn scaled(self, factor: f64) -> Self {
        Self {
            pointnet_forward_s: self.pointnet_forward_s * factor,
            chunks_s: self.chunks_s * factor,
            pointnet_backward_s: self.pointnet_backward_s * factor,
            gradient_sum_s: self.gradient_sum_s * factor,
        }
    }
}

/// One shard's rows of the network's inputs (see [`Network::forward`]).
struct ShardRows<'a> {
    x: &'a [f32],
    steps: &'a [f32],
    geometry: &'a [f32],
    history: &'a [f32],
    local: &'a [f32],
    surface: &'a [f32],
}

/// What the backward of the condition encoders needs.
struct ConditionCache {
    step: condition::StepCache,
    history: Option<condition::HistoryCache>,
    local: Option<pointnet::PointNetCache>,
}

/// What the backward of one chunk shard needs.
struct ShardCache {
    condition: ConditionCache,
    unet: unet::UnetCache,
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
    pub fn forward(&self, x: &[f32], steps: &[f32], geometry: &[f32], history: &[f32], local: &[f32], surface: &[f32]) -> Vec<f32> {
        self.network.forward(&self.params, x, steps, geometry, history, local, surface)
    }
}
