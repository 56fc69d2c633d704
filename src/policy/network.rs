//! The denoiser: a PointNet geometry encoder, a history MLP, a sinusoidal diffusion-step
//! embedding, and a 1-D temporal conditional U-Net (Diffusion Policy's ConditionalUnet1D) whose
//! every residual block is modulated by FiLM (per-channel scale and bias) from the condition.
//!
//! Shapes: points (B, N, 3); history (B, 28); noisy chunk (B, 28, H) with H tokens along time;
//! output (B, 28, H). Upsampling is nearest ×2 followed by a convolution (candle 0.11 has no
//! backward pass for ConvTranspose1d).

use candle_core::{D, DType, Device, Module, Result, Tensor, Var};
use candle_nn::{GroupNorm, Linear, VarBuilder, VarMap};

use super::config::PolicyConfig;
use super::tokens::TOKEN_DIM;
use super::weights_file::NamedTensors;

/// candle variables holding `tensors` (named as in the file), for a `VarBuilder` to build a
/// network on and for candle's autograd to differentiate.
pub fn var_map(tensors: &NamedTensors) -> Result<VarMap> {
    let varmap = VarMap::new();
    {
        let mut data = varmap.data().lock().expect("a new var map is not poisoned");
        for (name, t) in tensors {
            let tensor = Tensor::from_slice(&t.values, t.shape.as_slice(), &Device::Cpu)?;
            data.insert(name.clone(), Var::from_tensor(&tensor)?);
        }
    }
    Ok(varmap)
}

/// A 1-D convolution written as shifted slices and one matrix product ("im2col"), so that its
/// backward pass is built from primitive operations (candle's conv1d backward diverged on a
/// fixed-batch regression test).
pub struct Conv1d {
    weight: Tensor,
    bias: Tensor,
    kernel: usize,
    stride: usize,
}

impl Conv1d {
    fn new(input: usize, output: usize, kernel: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let bound = 1.0 / ((input * kernel) as f64).sqrt();
        Ok(Self {
            weight: vb.get_with_hints(
                (output, input, kernel),
                "weight",
                candle_nn::Init::Uniform { lo: -bound, up: bound },
            )?,
            bias: vb.get_with_hints(output, "bias", candle_nn::Init::Const(0.0))?,
            kernel,
            stride,
        })
    }

    /// (B, C_in, T) → (B, C_out, T / stride), zero padding of kernel / 2 on both sides.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, t) = x.dims3()?;
        let (out, _, _) = self.weight.dims3()?;
        // Time-major rows: (B·T, C) per shift, the shifts side by side → (B·T, C·k), one matmul.
        let rows = x.transpose(1, 2)?.contiguous()?;
        let pad = self.kernel / 2;
        let padded = if pad > 0 { rows.pad_with_zeros(1, pad, pad)? } else { rows };
        let keep: Vec<usize> = (0..t).step_by(self.stride).collect();
        let t_out = keep.len();
        let shifted: Vec<Tensor> = (0..self.kernel)
            .map(|j| {
                let window = padded.narrow(1, j, t)?;
                if self.stride == 1 {
                    Ok(window)
                } else {
                    let index: Vec<u32> = keep.iter().map(|&i| i as u32).collect();
                    window.contiguous()?.index_select(&Tensor::from_vec(index, t_out, x.device())?, 1)
                }
            })
            .collect::<Result<_>>()?;
        // (B, T_out, k, C) → (B·T_out, k·C); the weight (out, C, k) → (k·C, out).
        let unfolded = Tensor::stack(&shifted, 2)?.reshape((b * t_out, self.kernel * c))?;
        let w = self.weight.permute((2, 1, 0))?.reshape((self.kernel * c, out))?;
        let y = unfolded.matmul(&w)?.broadcast_add(&self.bias)?;
        y.reshape((b, t_out, out))?.transpose(1, 2)?.contiguous()
    }
}

/// LayerNorm over the last dimension from primitive operations (candle's fused layer_norm has
/// no backward pass, so the encoder before it would not train).
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
}

impl LayerNorm {
    fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints(dim, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(dim, "bias", candle_nn::Init::Const(0.0))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let centred = x.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        centred
            .broadcast_div(&(var + 1e-5)?.sqrt()?)?
            .broadcast_mul(&self.weight)?
            .broadcast_add(&self.bias)
    }
}

/// Mish: x · tanh(softplus(x)), softplus computed stably.
fn mish(x: &Tensor) -> Result<Tensor> {
    let softplus = (x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?)?;
    x * softplus.tanh()?
}

/// DP3-style PointNet: per-point Linear–LayerNorm–ReLU layers, max over points, a projection and
/// a LayerNorm.
pub struct PointNetEncoder {
    layers: Vec<(Linear, LayerNorm)>,
    projection: Linear,
    norm: LayerNorm,
}

impl PointNetEncoder {
    /// Per-point layers of `widths`, then a projection to `out_dim`.
    pub fn new(widths: &[usize], out_dim: usize, vb: VarBuilder) -> Result<Self> {
        let mut layers = Vec::new();
        let mut width = 3;
        for (i, &w) in widths.iter().enumerate() {
            layers.push((
                candle_nn::linear(width, w, vb.pp(format!("layer{i}")))?,
                LayerNorm::new(w, vb.pp(format!("norm{i}")))?,
            ));
            width = w;
        }
        Ok(Self {
            layers,
            projection: candle_nn::linear(width, out_dim, vb.pp("projection"))?,
            norm: LayerNorm::new(out_dim, vb.pp("out_norm"))?,
        })
    }

    /// (B, N, 3) → (B, geometry_dim).
    pub fn forward(&self, points: &Tensor) -> Result<Tensor> {
        let mut x = points.clone();
        for (linear, norm) in &self.layers {
            x = norm.forward(&linear.forward(&x)?)?.relu()?;
        }
        let pooled = x.max(D::Minus2)?;
        self.norm.forward(&self.projection.forward(&pooled)?)
    }
}

/// Two-layer MLP on the last generated token.
pub struct HistoryEncoder {
    hidden: Linear,
    out: Linear,
}

impl HistoryEncoder {
    fn new(config: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            hidden: candle_nn::linear(TOKEN_DIM, config.history_hidden, vb.pp("hidden"))?,
            out: candle_nn::linear(config.history_hidden, config.history_dim, vb.pp("out"))?,
        })
    }

    /// (B, 28) → (B, history_dim).
    pub fn forward(&self, history: &Tensor) -> Result<Tensor> {
        self.out.forward(&self.hidden.forward(history)?.relu()?)
    }
}

/// Sinusoidal embedding of the diffusion step followed by Linear–Mish–Linear.
struct StepEmbedding {
    dim: usize,
    first: Linear,
    second: Linear,
}

impl StepEmbedding {
    fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            dim,
            first: candle_nn::linear(dim, 4 * dim, vb.pp("first"))?,
            second: candle_nn::linear(4 * dim, dim, vb.pp("second"))?,
        })
    }

    /// (B,) float steps → (B, dim).
    fn forward(&self, steps: &Tensor) -> Result<Tensor> {
        let half = self.dim / 2;
        let scale = (10000f64).ln() / (half as f64 - 1.0).max(1.0);
        let freqs: Vec<f32> = (0..half).map(|i| (-(i as f64) * scale).exp() as f32).collect();
        let freqs = Tensor::from_vec(freqs, (1, half), steps.device())?;
        let args = steps.unsqueeze(1)?.broadcast_mul(&freqs)?;
        let embedding = Tensor::cat(&[args.sin()?, args.cos()?], 1)?;
        self.second.forward(&mish(&self.first.forward(&embedding)?)?)
    }
}

/// Conv1d – GroupNorm – Mish.
struct ConvBlock {
    conv: Conv1d,
    norm: GroupNorm,
}

impl ConvBlock {
    fn new(input: usize, output: usize, kernel: usize, groups: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv: Conv1d::new(input, output, kernel, 1, vb.pp("conv"))?,
            norm: candle_nn::group_norm(groups, output, 1e-5, vb.pp("norm"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        mish(&self.norm.forward(&self.conv.forward(x)?)?)
    }
}

/// Two conv blocks with FiLM between them and a residual connection.
struct ResidualBlock {
    first: ConvBlock,
    second: ConvBlock,
    film: Linear,
    residual: Option<Conv1d>,
    channels: usize,
}

impl ResidualBlock {
    fn new(input: usize, output: usize, cond_dim: usize, config: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            first: ConvBlock::new(input, output, config.kernel, config.groups, vb.pp("first"))?,
            second: ConvBlock::new(output, output, config.kernel, config.groups, vb.pp("second"))?,
            film: candle_nn::linear(cond_dim, 2 * output, vb.pp("film"))?,
            residual: if input == output {
                None
            } else {
                Some(Conv1d::new(input, output, 1, 1, vb.pp("residual"))?)
            },
            channels: output,
        })
    }

    /// x (B, C_in, T), cond (B, cond_dim) → (B, C_out, T).
    fn forward(&self, x: &Tensor, cond: &Tensor) -> Result<Tensor> {
        let h = self.first.forward(x)?;
        let film = self.film.forward(&mish(cond)?)?.unsqueeze(2)?;
        let scale = film.narrow(1, 0, self.channels)?;
        let bias = film.narrow(1, self.channels, self.channels)?;
        let h = self.second.forward(&h.broadcast_mul(&scale)?.broadcast_add(&bias)?)?;
        let skip = match &self.residual {
            Some(conv) => conv.forward(x)?,
            None => x.clone(),
        };
        h + skip
    }
}

/// One U-Net level: two residual blocks and the resampling after them (if any).
struct Level {
    blocks: [ResidualBlock; 2],
    resample: Option<Conv1d>,
}

/// The conditional U-Net over the token axis.
pub struct ConditionalUnet1d {
    down: Vec<Level>,
    mid: [ResidualBlock; 2],
    up: Vec<Level>,
    head: ConvBlock,
    out: Conv1d,
    direct: Option<Conv1d>,
}

impl ConditionalUnet1d {
    fn new(config: &PolicyConfig, cond_dim: usize, vb: VarBuilder) -> Result<Self> {
        let widths = &config.unet_widths;
        let levels = widths.len();
        let mut down = Vec::new();
        let in_channels = TOKEN_DIM + config.surface_channels();
        let mut input = in_channels;
        for (i, &w) in widths.iter().enumerate() {
            let vb = vb.pp(format!("down{i}"));
            down.push(Level {
                blocks: [
                    ResidualBlock::new(input, w, cond_dim, config, vb.pp("block0"))?,
                    ResidualBlock::new(w, w, cond_dim, config, vb.pp("block1"))?,
                ],
                resample: if i + 1 < levels {
                    Some(Conv1d::new(w, w, 3, 2, vb.pp("downsample"))?)
                } else {
                    None
                },
            });
            input = w;
        }
        let top = *widths.last().expect("at least one level");
        let mid = [
            ResidualBlock::new(top, top, cond_dim, config, vb.pp("mid0"))?,
            ResidualBlock::new(top, top, cond_dim, config, vb.pp("mid1"))?,
        ];
        let mut up = Vec::new();
        for i in (0..levels - 1).rev() {
            let (w, above) = (widths[i], widths[i + 1]);
            let vb = vb.pp(format!("up{i}"));
            up.push(Level {
                blocks: [
                    ResidualBlock::new(2 * above, w, cond_dim, config, vb.pp("block0"))?,
                    ResidualBlock::new(w, w, cond_dim, config, vb.pp("block1"))?,
                ],
                resample: Some(Conv1d::new(w, w, 3, 1, vb.pp("upsample"))?),
            });
        }
        let first = widths[0];
        Ok(Self {
            down,
            mid,
            up,
            head: ConvBlock::new(first, first, config.kernel, config.groups, vb.pp("head"))?,
            out: Conv1d::new(first, TOKEN_DIM, 1, 1, vb.pp("out"))?,
            direct: if config.direct_path {
                Some(Conv1d::new(in_channels, TOKEN_DIM, 1, 1, vb.pp("direct"))?)
            } else {
                None
            },
        })
    }

    /// x (B, 28, H), cond (B, cond_dim) → (B, 28, H). H must be divisible by 2^(levels − 1).
    fn forward(&self, x: &Tensor, cond: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let mut skips = Vec::new();
        for level in &self.down {
            h = level.blocks[0].forward(&h, cond)?;
            h = level.blocks[1].forward(&h, cond)?;
            skips.push(h.clone());
            if let Some(down) = &level.resample {
                h = down.forward(&h)?;
            }
        }
        for block in &self.mid {
            h = block.forward(&h, cond)?;
        }
        // As in Diffusion Policy, each up level joins the skip of the level it mirrors, from the
        // deepest up; the shallowest skip is not used.
        for level in &self.up {
            let skip = skips.pop().expect("one skip per up level");
            h = Tensor::cat(&[&h, &skip], 1)?;
            h = level.blocks[0].forward(&h, cond)?;
            h = level.blocks[1].forward(&h, cond)?;
            if let Some(conv) = &level.resample {
                let (_, _, t) = h.dims3()?;
                h = conv.forward(&h.upsample_nearest1d(2 * t)?)?;
            }
        }
        let y = self.out.forward(&self.head.forward(&h)?)?;
        match &self.direct {
            Some(direct) => y + direct.forward(x)?,
            None => Ok(y),
        }
    }
}

/// The whole denoiser.
pub struct Denoiser {
    geometry: PointNetEncoder,
    history: Option<HistoryEncoder>,
    local: Option<PointNetEncoder>,
    step: StepEmbedding,
    unet: ConditionalUnet1d,
}

impl Denoiser {
    /// Builds the network from `config`, its variables under `vb`.
    pub fn new(config: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        let history_dim = if config.use_history { config.history_dim } else { 0 };
        let local_dim = if config.local_points > 0 { config.local_dim } else { 0 };
        let cond_dim = config.geometry_dim + history_dim + config.step_embed_dim + local_dim;
        Ok(Self {
            geometry: PointNetEncoder::new(&config.pointnet_widths, config.geometry_dim, vb.pp("geometry"))?,
            history: if config.use_history {
                Some(HistoryEncoder::new(config, vb.pp("history"))?)
            } else {
                None
            },
            local: if config.local_points > 0 {
                Some(PointNetEncoder::new(&config.local_widths, config.local_dim, vb.pp("local_geometry"))?)
            } else {
                None
            },
            step: StepEmbedding::new(config.step_embed_dim, vb.pp("step"))?,
            unet: ConditionalUnet1d::new(config, cond_dim, vb.pp("unet"))?,
        })
    }

    /// The geometry embedding of a batch of point clouds (B, N, 3) → (B, geometry_dim); computed
    /// once per part and reused for every chunk and every denoising step.
    pub fn encode_geometry(&self, points: &Tensor) -> Result<Tensor> {
        self.geometry.forward(points)
    }

    /// The network output for noisy chunks `x` (B, 28, H; with surface features, the chunk and
    /// its features joined along the channels, (B, 56, H)) at diffusion steps `steps` (B,), with
    /// geometry embeddings (B, geometry_dim), history tokens (B, 28) and, for a network with local
    /// geometry, local patches (B, local points, 3).
    pub fn forward(&self, x: &Tensor, steps: &Tensor, geometry: &Tensor, history: &Tensor, local: Option<&Tensor>) -> Result<Tensor> {
        let mut parts = vec![self.step.forward(&steps.to_dtype(DType::F32)?)?, geometry.clone()];
        if let Some(h) = &self.history {
            parts.push(h.forward(history)?);
        }
        if let Some(encoder) = &self.local {
            let patches = local.ok_or_else(|| candle_core::Error::Msg("this network needs local patches".into()))?;
            parts.push(encoder.forward(patches)?);
        }
        let cond = Tensor::cat(&parts, 1)?;
        self.unet.forward(x, &cond)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// The im2col convolution against candle's forward conv1d (whose forward is right; its
    /// backward is what we avoid), stride 1 and 2.
    #[test]
    fn im2col_convolution_matches_candle_forward() {
        let device = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (2, 3, 8), &device).unwrap();
        let w = Tensor::randn(0f32, 1.0, (4, 3, 5), &device).unwrap();
        let bias = Tensor::randn(0f32, 1.0, 4, &device).unwrap();
        for stride in [1, 2] {
            let ours = Conv1d {
                weight: w.clone(),
                bias: bias.clone(),
                kernel: 5,
                stride,
            }
            .forward(&x)
            .unwrap();
            let theirs = x
                .conv1d(&w, 2, stride, 1, 1)
                .unwrap()
                .broadcast_add(&bias.reshape((1, 4, 1)).unwrap())
                .unwrap();
            assert_eq!(ours.dims(), theirs.dims());
            let diff = (ours - theirs).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(diff < 1e-5, "stride {stride}: {diff}");
        }
    }

    /// Gradients of the im2col convolution against finite differences.
    #[test]
    fn im2col_convolution_gradient_matches_finite_differences() {
        let device = Device::Cpu;
        let x = Tensor::randn(0f64, 1.0, (1, 2, 6), &device).unwrap();
        let w = Var::from_tensor(&Tensor::randn(0f64, 1.0, (3, 2, 3), &device).unwrap()).unwrap();
        let bias = Tensor::zeros(3, candle_core::DType::F64, &device).unwrap();
        let loss = |w: &Tensor| {
            Conv1d {
                weight: w.clone(),
                bias: bias.clone(),
                kernel: 3,
                stride: 2,
            }
            .forward(&x)
            .unwrap()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap()
        };
        let grads = loss(w.as_tensor()).backward().unwrap();
        let g: Vec<f64> = grads.get(&w).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let base: Vec<f64> = w.flatten_all().unwrap().to_vec1().unwrap();
        for i in 0..base.len() {
            let mut p = base.clone();
            p[i] += 1e-6;
            let plus = loss(&Tensor::from_vec(p, (3, 2, 3), &device).unwrap()).to_scalar::<f64>().unwrap();
            let mut m = base.clone();
            m[i] -= 1e-6;
            let minus = loss(&Tensor::from_vec(m, (3, 2, 3), &device).unwrap()).to_scalar::<f64>().unwrap();
            let fd = (plus - minus) / 2e-6;
            assert!((fd - g[i]).abs() < 1e-5 * (1.0 + fd.abs()), "weight {i}: {} vs {fd}", g[i]);
        }
    }
}
