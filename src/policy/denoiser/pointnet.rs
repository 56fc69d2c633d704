//! The DP3-style PointNet geometry encoder: per-point Linear–LayerNorm–ReLU layers on all the
//! batch's points at once ([parts·points, channels], one matrix product per layer), a max over
//! each part's points, a projection and a LayerNorm.
//!
//! The max-pool's backward is a gather: only the points that hold some channel's maximum
//! receive a gradient, and the per-point layers treat points independently, so the whole
//! backward runs on those rows alone (typically a few hundred of a part's 1024 points).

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
    /// activations[0] = the points, activations[l + 1] = the output of layer l (after ReLU).
    activations: Vec<Vec<f32>>,
    norms: Vec<NormCache>,
    /// The point (within its part) holding each part's maximum of each channel, [parts, width].
    argmax: Vec<u32>,
    pooled: Vec<f32>,
    out_norm: NormCache,
    parts: usize,
    points: usize,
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

    /// points [parts, points, 3] → [parts, out_dim], with the backward's cache.
    pub(crate) fn forward(&self, params: &[f32], points: &[f32], parts: usize) -> (Vec<f32>, PointNetCache) {
        let n = points.len() / (3 * parts.max(1));
        let rows = parts * n;
        let mut activations = vec![points.to_vec()];
        let mut norms = Vec::new();
        for (linear, norm) in &self.layers {
            let z = linear.forward(params, activations.last().expect("the points"), rows);
            let (mut y, cache) = norm.forward(params, &z);
            super::layers::for_rows(&mut y, linear.output, |_, row| row.iter_mut().for_each(|v| *v = v.max(0.0)));
            activations.push(y);
            norms.push(cache);
        }
        let w = self.width();
        let last = activations.last().expect("the points");
        let mut pooled = vec![f32::NEG_INFINITY; parts * w];
        let mut argmax = vec![0u32; parts * w];
        for p in 0..parts {
            let (best, at) = (&mut pooled[p * w..(p + 1) * w], &mut argmax[p * w..(p + 1) * w]);
            for i in 0..n {
                let row = &last[(p * n + i) * w..(p * n + i + 1) * w];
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
            activations,
            norms,
            argmax,
            pooled,
            out_norm,
            parts,
            points: n,
        };
        (out, cache)
    }

    /// The embedding alone, a few parts at a time.
    pub(crate) fn encode(&self, params: &[f32], points: &[f32], parts: usize) -> Vec<f32> {
        let n = points.len() / (3 * parts.max(1));
        let mut out = Vec::with_capacity(parts * self.norm_dim());
        for chunk in points.chunks(INFERENCE_PARTS * n * 3) {
            out.extend(self.forward(params, chunk, chunk.len() / (3 * n)).0);
        }
        out
    }

    fn norm_dim(&self) -> usize {
        self.projection.output
    }

    /// Accumulates the parameter gradients for the output gradient `d_out` [parts, out_dim].
    pub(crate) fn backward(&self, params: &[f32], grad: &mut [f32], cache: &PointNetCache, d_out: &[f32]) {
        let (parts, n, w) = (cache.parts, cache.points, self.width());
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
        let gather = |values: &[f32], width: usize| -> Vec<f32> {
            rows.iter().flat_map(|&r| values[r * width..(r + 1) * width].iter().copied()).collect()
        };
        for (l, (linear, norm)) in self.layers.iter().enumerate().rev() {
            let width = linear.output;
            let out = gather(&cache.activations[l + 1], width);
            // ReLU: the gradient passes where the output is positive.
            d_act.iter_mut().zip(&out).for_each(|(d, &y)| {
                if y <= 0.0 {
                    *d = 0.0;
                }
            });
            let normalised = gather(&cache.norms[l].normalised, width);
            let rstd: Vec<f32> = rows.iter().map(|&r| cache.norms[l].rstd[r]).collect();
            let dz = norm.backward(params, grad, &normalised, &rstd, &d_act);
            let input = gather(&cache.activations[l], linear.input);
            match linear.backward(params, grad, &input, &dz, rows.len(), l > 0) {
                Some(d) => d_act = d,
                None => break,
            }
        }
    }
}
