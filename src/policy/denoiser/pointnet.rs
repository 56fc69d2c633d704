//! The DP3-style PointNet geometry encoder: per-point Linear–LayerNorm–ReLU layers on all the
//! batch's points at once ([parts·points, channels], one matrix product per layer), a max over
//! each part's points, a projection and a LayerNorm.
//!
//! The max-pool's backward is a gather: only the points that hold some channel's maximum
//! receive a gradient, and the per-point layers treat points independently. So the forward runs
//! part by part and keeps nothing but each channel's maximum and where it lies (a part's
//! activations stay in cache), and the backward recomputes the per-point layers on those
//! points alone (typically a few hundred of a part's 1024) and differentiates them there.

use super::layers::{LayerNorm, Linear, NormCache};
use super::params::Scope;

/// Parts encoded together at inference (bounds the activations' memory).
const INFERENCE_PARTS: usize = 32;

pub(crate) struct PointNet {
    layers: Vec<(Linear, LayerNorm)>,
    projection: Linear,
    norm: LayerNorm,
}

/// What the backward needs.
pub(crate) struct PointNetCache {
    /// The points [parts·points, 3].
    points: Vec<f32>,
    /// The point (within its part) holding each part's maximum of each channel, [parts, width].
    argmax: Vec<u32>,
    pooled: Vec<f32>,
    out_norm: NormCache,
    parts: usize,
    points_per_part: usize,
}

/// One per-point layer's values on some rows, for its backward.
struct PointLayerTape {
    input: Vec<f32>,
    norm: NormCache,
    output: Vec<f32>,
}

impl PointNet {
    pub(crate) fn new(scope: &mut Scope, widths: &[usize], out_dim: usize) -> Self {
        let mut layers = Vec::new();
        let mut width = 3;
        for (i, &w) in widths.iter().enumerate() {
            layers.push((
                Linear::new(&mut scope.pp(format!("layer{i}")), width, w),
                LayerNorm::new(&mut scope.pp(format!("norm{i}")), w),
            ));
            width = w;
        }
        Self {
            layers,
            projection: Linear::new(&mut scope.pp("projection"), width, out_dim),
            norm: LayerNorm::new(&mut scope.pp("out_norm"), out_dim),
        }
    }

    fn width(&self) -> usize {
        self.projection.input
    }

    /// The per-point layers on `rows` points [rows, 3], keeping each layer's values.
    fn point_layers_taped(&self, params: &[f32], points: Vec<f32>, rows: usize) -> Vec<PointLayerTape> {
        let mut tapes: Vec<PointLayerTape> = Vec::new();
        let mut input = points;
        for (linear, norm) in &self.layers {
            let z = linear.forward(params, &input, rows);
            let (mut output, cache) = norm.forward(params, &z);
            output.iter_mut().for_each(|v| *v = v.max(0.0));
            let next = output.clone();
            tapes.push(PointLayerTape { input, norm: cache, output });
            input = next;
        }
        tapes
    }

    /// points [parts, points, 3] → [parts, out_dim], with the backward's cache.
    pub(crate) fn forward(&self, params: &[f32], points: &[f32], parts: usize) -> (Vec<f32>, PointNetCache) {
        let n = points.len() / (3 * parts.max(1));
        let w = self.width();
        let mut pooled = vec![f32::NEG_INFINITY; parts * w];
        let mut argmax = vec![0u32; parts * w];
        for p in 0..parts {
            let mut x = points[p * n * 3..(p + 1) * n * 3].to_vec();
            for (linear, norm) in &self.layers {
                let mut z = linear.forward(params, &x, n);
                norm.forward_in_place(params, &mut z);
                z.iter_mut().for_each(|v| *v = v.max(0.0));
                x = z;
            }
            let (best, at) = (&mut pooled[p * w..(p + 1) * w], &mut argmax[p * w..(p + 1) * w]);
            for (i, row) in x.chunks(w).enumerate() {
                for ((b, a), &v) in best.iter_mut().zip(at.iter_mut()).zip(row) {
                    // The first maximum wins ties (ties need equal activations of two points).
                    if v > *b {
                        *b = v;
                        *a = i as u32;
                    }
                }
            }
        }
        let projected = self.projection.forward(params, &pooled, parts);
        let (out, out_norm) = self.norm.forward(params, &projected);
        let cache = PointNetCache {
            points: points.to_vec(),
            argmax,
            pooled,
            out_norm,
            parts,
            points_per_part: n,
        };
        (out, cache)
    }

    /// The embedding alone, a few parts at a time.
    pub(crate) fn encode(&self, params: &[f32], points: &[f32], parts: usize) -> Vec<f32> {
        let n = points.len() / (3 * parts.max(1));
        let mut out = Vec::with_capacity(parts * self.projection.output);
        for chunk in points.chunks(INFERENCE_PARTS * n * 3) {
            out.extend(self.forward(params, chunk, chunk.len() / (3 * n)).0);
        }
        out
    }

    /// Accumulates the parameter gradients for the output gradient `d_out` [parts, out_dim].
    pub(crate) fn backward(&self, params: &[f32], grad: &mut [f32], cache: &PointNetCache, d_out: &[f32]) {
        let (parts, n, w) = (cache.parts, cache.points_per_part, self.width());
        let d_projected = self.norm.backward(params, grad, &cache.out_norm.normalised, &cache.out_norm.rstd, d_out);
        let d_pooled = self
            .projection
            .backward(params, grad, &cache.pooled, &d_projected, parts, true)
            .expect("input gradient requested");
        // The rows holding a maximum, and the pooled gradient scattered onto them.
        let mut rows: Vec<usize> = Vec::new();
        let mut slot_of = vec![u32::MAX; n];
        let mut d_act: Vec<f32> = Vec::new();
        for p in 0..parts {
            slot_of.fill(u32::MAX);
            for c in 0..w {
                let i = cache.argmax[p * w + c] as usize;
                if slot_of[i] == u32::MAX {
                    slot_of[i] = rows.len() as u32;
                    rows.push(p * n + i);
                    d_act.resize(rows.len() * w, 0.0);
                }
                d_act[slot_of[i] as usize * w + c] += d_pooled[p * w + c];
            }
        }
        // Recompute the per-point layers on those rows, then differentiate them there.
        let points: Vec<f32> = rows.iter().flat_map(|&r| cache.points[r * 3..r * 3 + 3].iter().copied()).collect();
        let tapes = self.point_layers_taped(params, points, rows.len());
        for (l, ((linear, norm), tape)) in self.layers.iter().zip(&tapes).enumerate().rev() {
            // ReLU: the gradient passes where the output is positive.
            d_act.iter_mut().zip(&tape.output).for_each(|(d, &y)| {
                if y <= 0.0 {
                    *d = 0.0;
                }
            });
            let dz = norm.backward(params, grad, &tape.norm.normalised, &tape.norm.rstd, &d_act);
            match linear.backward(params, grad, &tape.input, &dz, rows.len(), l > 0) {
                Some(d) => d_act = d,
                None => break,
            }
        }
    }
}
