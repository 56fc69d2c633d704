//! The FiLM-conditioned 1-D temporal U-Net (Diffusion Policy's ConditionalUnet1D) over
//! channels-last chunks [batch, time, channels], with its backward pass.

use super::layers::{Conv1d, ConvCache, GroupNorm, Linear, NormCache, mish_all, mish_backward};
use super::params::Scope;
use crate::policy::config::PolicyConfig;
use crate::policy::tokens::TOKEN_DIM;

/// Conv1d – GroupNorm – Mish.
struct ConvBlock {
    conv: Conv1d,
    norm: GroupNorm,
}

struct ConvBlockCache {
    conv: ConvCache,
    norm: NormCache,
    normed: Vec<f32>,
}

impl ConvBlock {
    fn new(scope: &mut Scope, input: usize, output: usize, kernel: usize, groups: usize) -> Self {
        Self {
            conv: Conv1d::new(&mut scope.pp("conv"), input, output, kernel, 1),
            norm: GroupNorm::new(&mut scope.pp("norm"), groups, output),
        }
    }

    fn forward(&self, params: &[f32], x: &[f32], time: usize) -> (Vec<f32>, ConvBlockCache) {
        let (z, conv) = self.conv.forward(params, x, time);
        let (normed, norm) = self.norm.forward(params, &z, time);
        (mish_all(&normed), ConvBlockCache { conv, norm, normed })
    }

    fn backward(&self, params: &[f32], grad: &mut [f32], cache: &ConvBlockCache, dy: &[f32], time: usize, want_input: bool) -> Option<Vec<f32>> {
        let d_normed = mish_backward(&cache.normed, dy);
        let dz = self.norm.backward(params, grad, &cache.norm, &d_normed, time);
        self.conv.backward(params, grad, &cache.conv, &dz, time, want_input)
    }
}

/// Two conv blocks with FiLM (per-sample, per-channel scale and bias from the condition)
/// between them, and a residual connection (a 1×1 convolution when the width changes).
struct ResidualBlock {
    first: ConvBlock,
    second: ConvBlock,
    film: Linear,
    residual: Option<Conv1d>,
    channels: usize,
}

struct ResidualCache {
    first: ConvBlockCache,
    /// The first block's output, before FiLM.
    h: Vec<f32>,
    /// FiLM's [batch, 2·channels]: scales, then biases.
    film: Vec<f32>,
    second: ConvBlockCache,
    residual: Option<ConvCache>,
}

impl ResidualBlock {
    fn new(scope: &mut Scope, input: usize, output: usize, cond_dim: usize, config: &PolicyConfig) -> Self {
        Self {
            first: ConvBlock::new(&mut scope.pp("first"), input, output, config.kernel, config.groups),
            second: ConvBlock::new(&mut scope.pp("second"), output, output, config.kernel, config.groups),
            film: Linear::new(&mut scope.pp("film"), cond_dim, 2 * output),
            residual: (input != output).then(|| Conv1d::new(&mut scope.pp("residual"), input, output, 1, 1)),
            channels: output,
        }
    }

    /// x [batch, time, in], mish(cond) [batch, cond_dim] → [batch, time, out].
    fn forward(&self, params: &[f32], x: &[f32], mish_cond: &[f32], batch: usize, time: usize) -> (Vec<f32>, ResidualCache) {
        let c = self.channels;
        let (h, first) = self.first.forward(params, x, time);
        let film = self.film.forward(params, mish_cond, batch);
        let mut modulated = h.clone();
        for (b, sample) in modulated.chunks_mut(time * c).enumerate() {
            let (scale, bias) = film[b * 2 * c..(b + 1) * 2 * c].split_at(c);
            for row in sample.chunks_mut(c) {
                for ((v, s), o) in row.iter_mut().zip(scale).zip(bias) {
                    *v = *v * s + o;
                }
            }
        }
        let (mut out, second) = self.second.forward(params, &modulated, time);
        let residual = match &self.residual {
            Some(conv) => {
                let (skip, cache) = conv.forward(params, x, time);
                out.iter_mut().zip(&skip).for_each(|(o, s)| *o += s);
                Some(cache)
            }
            None => {
                out.iter_mut().zip(x).for_each(|(o, s)| *o += s);
                None
            }
        };
        (out, ResidualCache { first, h, film, second, residual })
    }

    /// Returns dx; adds the condition's gradient (through mish) to `d_mish_cond`.
    #[allow(clippy::too_many_arguments)]
    fn backward(
        &self,
        params: &[f32],
        grad: &mut [f32],
        cache: &ResidualCache,
        d_out: &[f32],
        mish_cond: &[f32],
        d_mish_cond: &mut [f32],
        batch: usize,
        time: usize,
    ) -> Vec<f32> {
        let c = self.channels;
        let d_mod = self
            .second
            .backward(params, grad, &cache.second, d_out, time, true)
            .expect("input gradient requested");
        let mut d_film = vec![0.0; batch * 2 * c];
        let mut dh = d_mod.clone();
        for b in 0..batch {
            let (d_scale, d_bias) = d_film[b * 2 * c..(b + 1) * 2 * c].split_at_mut(c);
            let scale = &cache.film[b * 2 * c..b * 2 * c + c];
            for t in 0..time {
                let i = (b * time + t) * c;
                for k in 0..c {
                    d_scale[k] += d_mod[i + k] * cache.h[i + k];
                    d_bias[k] += d_mod[i + k];
                    dh[i + k] *= scale[k];
                }
            }
        }
        let d_cond = self.film.backward(params, grad, mish_cond, &d_film, batch, true).expect("input gradient requested");
        d_mish_cond.iter_mut().zip(&d_cond).for_each(|(a, d)| *a += d);
        let mut dx = self
            .first
            .backward(params, grad, &cache.first, &dh, time, true)
            .expect("input gradient requested");
        match (&self.residual, &cache.residual) {
            (Some(conv), Some(rc)) => {
                let d_skip = conv.backward(params, grad, rc, d_out, time, true).expect("input gradient requested");
                dx.iter_mut().zip(&d_skip).for_each(|(a, d)| *a += d);
            }
            _ => dx.iter_mut().zip(d_out).for_each(|(a, d)| *a += d),
        }
        dx
    }
}

/// One U-Net level: two residual blocks and the resampling after them (if any).
struct Level {
    blocks: [ResidualBlock; 2],
    resample: Option<Conv1d>,
}

struct LevelCache {
    blocks: Vec<ResidualCache>,
    resample: Option<ConvCache>,
    /// The length the blocks run at.
    time: usize,
}

/// The conditional U-Net over the token axis.
pub(crate) struct Unet {
    down: Vec<Level>,
    mid: [ResidualBlock; 2],
    up: Vec<Level>,
    head: ConvBlock,
    out: Conv1d,
    /// The direct path from the input to the output (`config.direct_path`).
    direct: Option<Conv1d>,
}

/// What the U-Net's backward needs.
pub(crate) struct UnetCache {
    down: Vec<LevelCache>,
    mid: Vec<ResidualCache>,
    up: Vec<LevelCache>,
    head: ConvBlockCache,
    out: ConvCache,
    direct: Option<ConvCache>,
    cond: Vec<f32>,
    mish_cond: Vec<f32>,
    batch: usize,
    time: usize,
}

impl UnetCache {
    /// The batch it was computed for.
    pub(crate) fn batch(&self) -> usize {
        self.batch
    }
}

impl Unet {
    /// The U-Net of `config` reading `input` channels per token (the 28 of a token, and the
    /// surface features when the config has them) and writing 28.
    pub(crate) fn new(scope: &mut Scope, config: &PolicyConfig, input: usize, cond_dim: usize) -> Self {
        let widths = &config.unet_widths;
        let levels = widths.len();
        let mut down = Vec::new();
        let in_channels = input;
        let mut input = input;
        for (i, &w) in widths.iter().enumerate() {
            let mut s = scope.pp(format!("down{i}"));
            down.push(Level {
                blocks: [
                    ResidualBlock::new(&mut s.pp("block0"), input, w, cond_dim, config),
                    ResidualBlock::new(&mut s.pp("block1"), w, w, cond_dim, config),
                ],
                resample: (i + 1 < levels).then(|| Conv1d::new(&mut s.pp("downsample"), w, w, 3, 2)),
            });
            input = w;
        }
        let top = *widths.last().expect("at least one level");
        let mid = [
            ResidualBlock::new(&mut scope.pp("mid0"), top, top, cond_dim, config),
            ResidualBlock::new(&mut scope.pp("mid1"), top, top, cond_dim, config),
        ];
        let mut up = Vec::new();
        for i in (0..levels - 1).rev() {
            let (w, above) = (widths[i], widths[i + 1]);
            let mut s = scope.pp(format!("up{i}"));
            up.push(Level {
                blocks: [
                    ResidualBlock::new(&mut s.pp("block0"), 2 * above, w, cond_dim, config),
                    ResidualBlock::new(&mut s.pp("block1"), w, w, cond_dim, config),
                ],
                resample: Some(Conv1d::new(&mut s.pp("upsample"), w, w, 3, 1)),
            });
        }
        let first = widths[0];
        Self {
            down,
            mid,
            up,
            head: ConvBlock::new(&mut scope.pp("head"), first, first, config.kernel, config.groups),
            out: Conv1d::new(&mut scope.pp("out"), first, TOKEN_DIM, 1, 1),
            direct: config.direct_path.then(|| Conv1d::new(&mut scope.pp("direct"), in_channels, TOKEN_DIM, 1, 1)),
        }
    }

    /// x [batch, time, input channels], cond [batch, cond_dim] → [batch, time, 28]. The time must be
    /// divisible by 2^(levels − 1).
    pub(crate) fn forward(&self, params: &[f32], x: &[f32], cond: &[f32], batch: usize, time: usize) -> (Vec<f32>, UnetCache) {
        let mish_cond = mish_all(cond);
        let mut h = x.to_vec();
        let mut t = time;
        let mut skips = Vec::new();
        let mut down = Vec::new();
        for level in &self.down {
            let mut blocks = Vec::new();
            for block in &level.blocks {
                let (next, cache) = block.forward(params, &h, &mish_cond, batch, t);
                h = next;
                blocks.push(cache);
            }
            skips.push((h.clone(), level.blocks[1].channels));
            let resample = level.resample.as_ref().map(|conv| {
                let (next, cache) = conv.forward(params, &h, t);
                h = next;
                cache
            });
            down.push(LevelCache { blocks, resample, time: t });
            if let Some(conv) = &level.resample {
                t = conv.output_len(t);
            }
        }
        let mut mid = Vec::new();
        for block in &self.mid {
            let (next, cache) = block.forward(params, &h, &mish_cond, batch, t);
            h = next;
            mid.push(cache);
        }
        // As in Diffusion Policy, each up level joins the skip of the level it mirrors, from
        // the deepest up; the shallowest skip is not used.
        let mut up = Vec::new();
        for level in &self.up {
            let (skip, skip_channels) = skips.pop().expect("one skip per up level");
            h = concat_channels(&h, &skip, h.len() / (batch * t), skip_channels);
            let mut blocks = Vec::new();
            for block in &level.blocks {
                let (next, cache) = block.forward(params, &h, &mish_cond, batch, t);
                h = next;
                blocks.push(cache);
            }
            let level_time = t;
            let resample = level.resample.as_ref().map(|conv| {
                let upsampled = upsample_nearest(&h, conv.input, t);
                t *= 2;
                let (next, cache) = conv.forward(params, &upsampled, t);
                h = next;
                cache
            });
            up.push(LevelCache { blocks, resample, time: level_time });
        }
        let (h, head) = self.head.forward(params, &h, t);
        let (mut y, out) = self.out.forward(params, &h, t);
        let direct = self.direct.as_ref().map(|conv| {
            let (d, cache) = conv.forward(params, x, time);
            y.iter_mut().zip(&d).for_each(|(a, b)| *a += b);
            cache
        });
        let cache = UnetCache { down, mid, up, head, out, direct, cond: cond.to_vec(), mish_cond, batch, time };
        (y, cache)
    }

    /// Accumulates the parameter gradients; returns the condition's gradient [batch, cond_dim].
    pub(crate) fn backward(&self, params: &[f32], grad: &mut [f32], cache: &UnetCache, d_y: &[f32]) -> Vec<f32> {
        let batch = cache.batch;
        let mc = &cache.mish_cond;
        let mut d_mc = vec![0.0; mc.len()];
        let t_top = cache.up.last().map_or(cache.time, |l| l.time * 2);
        if let (Some(conv), Some(dc)) = (&self.direct, &cache.direct) {
            conv.backward(params, grad, dc, d_y, cache.time, false);
        }
        let dh = self.out.backward(params, grad, &cache.out, d_y, t_top, true).expect("input gradient requested");
        let mut dh = self.head.backward(params, grad, &cache.head, &dh, t_top, true).expect("input gradient requested");
        let mut d_skips: Vec<Option<Vec<f32>>> = vec![None; self.down.len()];
        for (u, (level, lc)) in self.up.iter().zip(&cache.up).enumerate().rev() {
            let t = lc.time;
            if let (Some(conv), Some(rc)) = (&level.resample, &lc.resample) {
                let d_up = conv.backward(params, grad, rc, &dh, 2 * t, true).expect("input gradient requested");
                dh = downsample_sum(&d_up, conv.input, t);
            }
            for (block, bc) in level.blocks.iter().zip(&lc.blocks).rev() {
                dh = block.backward(params, grad, bc, &dh, mc, &mut d_mc, batch, t);
            }
            // Up level u joined the skip of down level (levels − 1 − u).
            let skip_level = self.down.len() - 1 - u;
            let skip_channels = self.down[skip_level].blocks[1].channels;
            let total = dh.len() / (batch * t);
            let (d_h, d_skip) = split_channels(&dh, total - skip_channels, skip_channels);
            d_skips[skip_level] = Some(d_skip);
            dh = d_h;
        }
        let t_mid = cache.down.last().map_or(cache.time, |l| l.time);
        for (block, bc) in self.mid.iter().zip(&cache.mid).rev() {
            dh = block.backward(params, grad, bc, &dh, mc, &mut d_mc, batch, t_mid);
        }
        for (l, (level, lc)) in self.down.iter().zip(&cache.down).enumerate().rev() {
            let t = lc.time;
            if let (Some(conv), Some(rc)) = (&level.resample, &lc.resample) {
                dh = conv.backward(params, grad, rc, &dh, t, true).expect("input gradient requested");
            }
            if let Some(d_skip) = &d_skips[l] {
                dh.iter_mut().zip(d_skip).for_each(|(a, d)| *a += d);
            }
            for (block, bc) in level.blocks.iter().zip(&lc.blocks).rev() {
                dh = block.backward(params, grad, bc, &dh, mc, &mut d_mc, batch, t);
            }
        }
        mish_backward(&cache.cond, &d_mc)
    }
}

/// [rows, a] and [rows, b] → [rows, a + b].
pub(super) fn concat_channels(x: &[f32], y: &[f32], a: usize, b: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len() + y.len());
    for (rx, ry) in x.chunks(a).zip(y.chunks(b)) {
        out.extend_from_slice(rx);
        out.extend_from_slice(ry);
    }
    out
}

/// The inverse of [`concat_channels`] for gradients.
fn split_channels(d: &[f32], a: usize, b: usize) -> (Vec<f32>, Vec<f32>) {
    let rows = d.len() / (a + b);
    let (mut da, mut db) = (Vec::with_capacity(rows * a), Vec::with_capacity(rows * b));
    for row in d.chunks(a + b) {
        da.extend_from_slice(&row[..a]);
        db.extend_from_slice(&row[a..]);
    }
    (da, db)
}

/// Nearest ×2 along time: [batch, t, c] → [batch, 2t, c].
fn upsample_nearest(x: &[f32], c: usize, t: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(2 * x.len());
    for row in x.chunks(c) {
        out.extend_from_slice(row);
        out.extend_from_slice(row);
    }
    debug_assert_eq!(out.len(), 2 * t * (x.len() / (t * c)) * c);
    out
}

/// The backward of [`upsample_nearest`]: each position sums the two it was copied to.
fn downsample_sum(d: &[f32], c: usize, t: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(d.len() / 2);
    for pair in d.chunks(2 * c) {
        out.extend(pair[..c].iter().zip(&pair[c..]).map(|(a, b)| a + b));
    }
    debug_assert_eq!(out.len() % (t * c), 0);
    out
}
