//! The denoiser's layers with their hand-written backward passes, on row-major activations:
//! `[rows, channels]` for per-point and per-sample layers, `[batch, time, channels]`
//! (channels last) for the U-Net, so that every linear layer and convolution is one matrix
//! product. Each forward returns what its backward needs; each backward accumulates the
//! parameter gradients into the flat gradient buffer and returns the input's gradient.

//! Every function here runs on the calling thread: the network splits whole batches over
//! threads (`parallel.rs`), which keeps each thread's work in its own cache and needs no
//! synchronisation inside a layer.

use super::matmul::{Operand, matmul};
use super::forward_matmul::forward_matmul;
use super::params::{Scope, Slot};

/// Adds the column sums of `rows` (row-major, `sums.len()` columns) to `sums`.
fn add_column_sums(sums: &mut [f32], rows: &[f32]) {
    for row in rows.chunks(sums.len()) {
        sums.iter_mut().zip(row).for_each(|(s, v)| *s += v);
    }
}

/// A fully connected layer, weight (out, in) and bias (out) as in candle: y = x·Wᵀ + b.
pub(crate) struct Linear {
    weight: Slot,
    bias: Slot,
    pub(crate) input: usize,
    pub(crate) output: usize,
}

impl Linear {
    pub(crate) fn new(scope: &mut Scope, input: usize, output: usize) -> Self {
        Self {
            weight: scope.param("weight", &[output, input]),
            bias: scope.param("bias", &[output]),
            input,
            output,
        }
    }

    /// x [rows, in] → [rows, out].
    pub(crate) fn forward(&self, params: &[f32], x: &[f32], rows: usize) -> Vec<f32> {
        let mut y = vec![0.0; rows * self.output];
        let bias = self.bias.of(params);
        y.chunks_mut(self.output).for_each(|r| r.copy_from_slice(bias));
        let w = Operand::transposed(self.weight.of(params));
        forward_matmul(&mut y, rows, self.output, self.input, Operand::plain(x), w, true);
        y
    }

    /// Accumulates dW = dyᵀ·x and db = Σ dy; returns dx = dy·W when `want_input`.
    pub(crate) fn backward(
        &self,
        params: &[f32],
        grad: &mut [f32],
        x: &[f32],
        dy: &[f32],
        rows: usize,
        want_input: bool,
    ) -> Option<Vec<f32>> {
        let dw = self.weight.of_mut(grad);
        matmul(dw, self.output, self.input, rows, Operand::transposed(dy), Operand::plain(x), true);
        add_column_sums(self.bias.of_mut(grad), &dy[..rows * self.output]);
        want_input.then(|| {
            let mut dx = vec![0.0; rows * self.input];
            let w = Operand::plain(self.weight.of(params));
            matmul(&mut dx, rows, self.input, self.output, Operand::plain(dy), w, false);
            dx
        })
    }
}

/// What a normalisation's backward needs: the normalised input and the reciprocal standard
/// deviation of each normalised group.
pub(crate) struct NormCache {
    pub(crate) normalised: Vec<f32>,
    pub(crate) rstd: Vec<f32>,
}

/// The backward of one normalised row: with d = dy·γ, dx = rstd·(d − mean(d) − x̂·mean(d·x̂)).
fn normalise_backward(dx: &mut [f32], xhat: &[f32], dy: &[f32], gamma: &[f32], rstd: f32) {
    let n = xhat.len() as f32;
    let (mut sum_d, mut sum_dx) = (0.0f32, 0.0f32);
    for ((d, g), x) in dy.iter().zip(gamma).zip(xhat) {
        sum_d += d * g;
        sum_dx += d * g * x;
    }
    let (mean_d, mean_dx) = (sum_d / n, sum_dx / n);
    for (((o, d), g), x) in dx.iter_mut().zip(dy).zip(gamma).zip(xhat) {
        *o = rstd * (d * g - mean_d - x * mean_dx);
    }
}

/// Mean and reciprocal standard deviation (biased variance, ε = 1e-5) of `values`.
fn moments(values: impl Iterator<Item = f32> + Clone, n: usize) -> (f32, f32) {
    let mean = values.clone().sum::<f32>() / n as f32;
    let var = values.map(|v| (v - mean) * (v - mean)).sum::<f32>() / n as f32;
    (mean, 1.0 / (var + 1e-5).sqrt())
}

/// LayerNorm over the last dimension (ε = 1e-5), weight and bias per channel.
pub(crate) struct LayerNorm {
    weight: Slot,
    bias: Slot,
    dim: usize,
}

impl LayerNorm {
    pub(crate) fn new(scope: &mut Scope, dim: usize) -> Self {
        Self {
            weight: scope.param("weight", &[dim]),
            bias: scope.param("bias", &[dim]),
            dim,
        }
    }

    /// x [rows, dim] → y [rows, dim].
    pub(crate) fn forward(&self, params: &[f32], x: &[f32]) -> (Vec<f32>, NormCache) {
        let rows = x.len() / self.dim;
        let (gamma, beta) = (self.weight.of(params), self.bias.of(params));
        let dim = self.dim;
        let mut normalised = x.to_vec();
        // Rows are independent: normalise in parallel, keep each row's rstd.
        let rstd: Vec<f32> = normalised.chunks_mut(dim).map(normalise_row).collect();
        debug_assert_eq!(rstd.len(), rows);
        let mut y = vec![0.0; x.len()];
        let xhat = &normalised;
        y.chunks_mut(dim).enumerate().for_each(|(r, out)| {
            let xr = &xhat[r * dim..(r + 1) * dim];
            for (((o, x), g), b) in out.iter_mut().zip(xr).zip(gamma).zip(beta) {
                *o = x * g + b;
            }
        });
        (y, NormCache { normalised, rstd })
    }

    /// x [rows, dim] → y in place, keeping nothing for a backward.
    pub(crate) fn forward_in_place(&self, params: &[f32], x: &mut [f32]) {
        let (gamma, beta) = (self.weight.of(params), self.bias.of(params));
        for row in x.chunks_mut(self.dim) {
            normalise_row(row);
            for ((v, g), b) in row.iter_mut().zip(gamma).zip(beta) {
                *v = *v * g + b;
            }
        }
    }

    /// The backward over the rows given by `normalised` and `rstd` (a cache, or a gather of
    /// some of its rows).
    pub(crate) fn backward(&self, params: &[f32], grad: &mut [f32], normalised: &[f32], rstd: &[f32], dy: &[f32]) -> Vec<f32> {
        let dim = self.dim;
        let gamma = self.weight.of(params);
        {
            let dgamma = self.weight.of_mut(grad);
            for (row_dy, row_x) in dy.chunks(dim).zip(normalised.chunks(dim)) {
                for ((g, d), x) in dgamma.iter_mut().zip(row_dy).zip(row_x) {
                    *g += d * x;
                }
            }
        }
        add_column_sums(self.bias.of_mut(grad), dy);
        let mut dx = vec![0.0; dy.len()];
        dx.chunks_mut(dim).enumerate().for_each(|(r, out)| {
            let range = r * dim..(r + 1) * dim;
            normalise_backward(out, &normalised[range.clone()], &dy[range], gamma, rstd[r]);
        });
        dx
    }
}

/// Normalises `row` in place; returns its reciprocal standard deviation.
fn normalise_row(row: &mut [f32]) -> f32 {
    let (mean, rstd) = moments(row.iter().copied(), row.len());
    row.iter_mut().for_each(|v| *v = (*v - mean) * rstd);
    rstd
}

/// GroupNorm over [batch, time, channels]: each group of `channels / groups` channels is
/// normalised over itself and all times of one sample (ε = 1e-5), as candle's GroupNorm on
/// (batch, channels, time).
pub(crate) struct GroupNorm {
    weight: Slot,
    bias: Slot,
    channels: usize,
    groups: usize,
}

impl GroupNorm {
    pub(crate) fn new(scope: &mut Scope, groups: usize, channels: usize) -> Self {
        Self {
            weight: scope.param("weight", &[channels]),
            bias: scope.param("bias", &[channels]),
            channels,
            groups,
        }
    }

    /// The values of group `g` of one sample `[time, channels]`, time-major.
    fn group<'a>(&self, sample: &'a [f32], g: usize) -> impl Iterator<Item = f32> + Clone + 'a {
        let per = self.channels / self.groups;
        sample.chunks(self.channels).flat_map(move |row| row[g * per..(g + 1) * per].iter().copied())
    }

    /// x [batch, time, channels] → y, same shape.
    pub(crate) fn forward(&self, params: &[f32], x: &[f32], time: usize) -> (Vec<f32>, NormCache) {
        let (c, groups, per) = (self.channels, self.groups, self.channels / self.groups);
        let sample_len = time * c;
        let batch = x.len() / sample_len;
        let (gamma, beta) = (self.weight.of(params), self.bias.of(params));
        let mut normalised = vec![0.0; x.len()];
        let mut y = vec![0.0; x.len()];
        let mut rstd = vec![0.0; batch * groups];
        let work = |(b, ((xhat, out), rs)): (usize, ((&mut [f32], &mut [f32]), &mut [f32]))| {
            let sample = &x[b * sample_len..(b + 1) * sample_len];
            for (g, r) in rs.iter_mut().enumerate() {
                let (mean, s) = moments(self.group(sample, g), time * per);
                *r = s;
                for t in 0..time {
                    for k in g * per..(g + 1) * per {
                        let i = t * c + k;
                        xhat[i] = (sample[i] - mean) * s;
                        out[i] = xhat[i] * gamma[k] + beta[k];
                    }
                }
            }
        };
        normalised
            .chunks_mut(sample_len)
            .zip(y.chunks_mut(sample_len))
            .zip(rstd.chunks_mut(groups))
            .enumerate()
            .for_each(work);
        (y, NormCache { normalised, rstd })
    }

    /// The backward of [`GroupNorm::forward`].
    pub(crate) fn backward(&self, params: &[f32], grad: &mut [f32], cache: &NormCache, dy: &[f32], time: usize) -> Vec<f32> {
        let (c, groups, per) = (self.channels, self.groups, self.channels / self.groups);
        let sample_len = time * c;
        let gamma = self.weight.of(params);
        {
            let dgamma = self.weight.of_mut(grad);
            for (row_dy, row_x) in dy.chunks(c).zip(cache.normalised.chunks(c)) {
                for ((g, d), x) in dgamma.iter_mut().zip(row_dy).zip(row_x) {
                    *g += d * x;
                }
            }
        }
        add_column_sums(self.bias.of_mut(grad), dy);
        let mut dx = vec![0.0; dy.len()];
        let work = |(b, out): (usize, &mut [f32])| {
            let range = b * sample_len..(b + 1) * sample_len;
            let (sample_dy, sample_x) = (&dy[range.clone()], &cache.normalised[range]);
            for g in 0..groups {
                let n = (time * per) as f32;
                let (mut sum_d, mut sum_dx) = (0.0f32, 0.0f32);
                for t in 0..time {
                    for k in g * per..(g + 1) * per {
                        let d = sample_dy[t * c + k] * gamma[k];
                        sum_d += d;
                        sum_dx += d * sample_x[t * c + k];
                    }
                }
                let (mean_d, mean_dx, rs) = (sum_d / n, sum_dx / n, cache.rstd[b * groups + g]);
                for t in 0..time {
                    for k in g * per..(g + 1) * per {
                        let i = t * c + k;
                        out[i] = rs * (sample_dy[i] * gamma[k] - mean_d - sample_x[i] * mean_dx);
                    }
                }
            }
        };
        dx.chunks_mut(sample_len).enumerate().for_each(work);
        dx
    }
}

/// Mish, x·tanh(softplus(x)), from one exponential: with e = eˣ and n = e(e + 2),
/// tanh(ln(1 + e)) = n / (n + 2).
/// Below −80 the value (|mish| < 10⁻³³) is returned as 0, so no subnormal number is formed.
/// The exponential is `libm`'s: the C library's differs between its releases and CPUs, and the
/// planned path must be the same bits on every machine.
#[inline]
pub(crate) fn mish(x: f32) -> f32 {
    if x > 20.0 {
        return x;
    }
    if x < -80.0 {
        return 0.0;
    }
    let e = libm::expf(x);
    let n = e * (e + 2.0);
    x * n / (n + 2.0)
}

/// d mish / dx = tanh(sp) + x·(1 − tanh²(sp))·σ(x) = n/(n + 2) + x·4e(1 + e)/(n + 2)².
#[inline]
pub(crate) fn mish_derivative(x: f32) -> f32 {
    if x > 20.0 {
        return 1.0;
    }
    if x < -80.0 {
        return 0.0;
    }
    let e = libm::expf(x);
    let n = e * (e + 2.0);
    let d = n + 2.0;
    n / d + x * 4.0 * e * (1.0 + e) / (d * d)
}

/// Mish of every element.
pub(crate) fn mish_all(x: &[f32]) -> Vec<f32> {
    x.iter().map(|&v| mish(v)).collect()
}

/// dy · mish'(x), elementwise.
pub(crate) fn mish_backward(x: &[f32], dy: &[f32]) -> Vec<f32> {
    dy.iter().zip(x).map(|(d, &v)| d * mish_derivative(v)).collect()
}

/// A 1-D convolution over [batch, time, channels] with zero padding of kernel / 2 on both
/// sides, written as an unfolding ("im2col") and one matrix product. Its weight keeps candle's
/// (out, in, kernel) layout, which is the row-major [out, in·kernel] matrix of an unfolding
/// whose columns run channel-major (c·kernel + j): no weight is ever permuted.
pub(crate) struct Conv1d {
    weight: Slot,
    bias: Slot,
    pub(crate) input: usize,
    pub(crate) output: usize,
    kernel: usize,
    stride: usize,
}

/// What a convolution's backward needs: the unfolded input.
pub(crate) struct ConvCache {
    columns: Vec<f32>,
}

impl Conv1d {
    pub(crate) fn new(scope: &mut Scope, input: usize, output: usize, kernel: usize, stride: usize) -> Self {
        Self {
            weight: scope.param("weight", &[output, input, kernel]),
            bias: scope.param("bias", &[output]),
            input,
            output,
            kernel,
            stride,
        }
    }

    /// Output length for input length `time`: positions 0, stride, 2·stride, … < time.
    pub(crate) fn output_len(&self, time: usize) -> usize {
        time.div_ceil(self.stride)
    }

    /// [batch, time, in] → [batch·t_out, in·kernel].
    fn unfold(&self, x: &[f32], time: usize) -> Vec<f32> {
        let (c, k, pad) = (self.input, self.kernel, self.kernel / 2);
        if k == 1 && self.stride == 1 {
            return x.to_vec();
        }
        let t_out = self.output_len(time);
        let batch = x.len() / (time * c);
        let width = c * k;
        let mut columns = vec![0.0; batch * t_out * width];
        columns.chunks_mut(width).enumerate().for_each(|(row, out)| {
            let (b, i) = (row / t_out, row % t_out);
            for j in 0..k {
                let Some(t) = (i * self.stride + j).checked_sub(pad).filter(|&t| t < time) else {
                    continue;
                };
                let src = &x[(b * time + t) * c..(b * time + t + 1) * c];
                for (ch, &v) in src.iter().enumerate() {
                    out[ch * k + j] = v;
                }
            }
        });
        columns
    }

    /// x [batch, time, in] → [batch, t_out, out].
    pub(crate) fn forward(&self, params: &[f32], x: &[f32], time: usize) -> (Vec<f32>, ConvCache) {
        let columns = self.unfold(x, time);
        let rows = columns.len() / (self.input * self.kernel);
        let mut y = vec![0.0; rows * self.output];
        let bias = self.bias.of(params);
        y.chunks_mut(self.output).for_each(|r| r.copy_from_slice(bias));
        let w = Operand::transposed(self.weight.of(params));
        forward_matmul(&mut y, rows, self.output, self.input * self.kernel, Operand::plain(&columns), w, true);
        (y, ConvCache { columns })
    }

    /// Accumulates dW and db; returns dx [batch, time, in] when `want_input`.
    pub(crate) fn backward(
        &self,
        params: &[f32],
        grad: &mut [f32],
        cache: &ConvCache,
        dy: &[f32],
        time: usize,
        want_input: bool,
    ) -> Option<Vec<f32>> {
        let width = self.input * self.kernel;
        let rows = cache.columns.len() / width;
        let dw = self.weight.of_mut(grad);
        matmul(dw, self.output, width, rows, Operand::transposed(dy), Operand::plain(&cache.columns), true);
        add_column_sums(self.bias.of_mut(grad), dy);
        if !want_input {
            return None;
        }
        let mut dcolumns = vec![0.0; rows * width];
        let w = Operand::plain(self.weight.of(params));
        matmul(&mut dcolumns, rows, width, self.output, Operand::plain(dy), w, false);
        if self.kernel == 1 && self.stride == 1 {
            return Some(dcolumns);
        }
        // Fold back: every input position gathers the columns that read it.
        let (c, k, pad, t_out) = (self.input, self.kernel, self.kernel / 2, self.output_len(time));
        let mut dx = vec![0.0; rows / t_out * time * c];
        dx.chunks_mut(c).enumerate().for_each(|(row, out)| {
            let (b, t) = (row / time, row % time);
            for j in 0..k {
                // Output position i reads t = i·stride + j − pad.
                let Some(shifted) = (t + pad).checked_sub(j) else { continue };
                if shifted % self.stride != 0 || shifted / self.stride >= t_out {
                    continue;
                }
                let src = &dcolumns[(b * t_out + shifted / self.stride) * width..][..width];
                for (ch, o) in out.iter_mut().enumerate() {
                    *o += src[ch * k + j];
                }
            }
        });
        Some(dx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The one-exponential Mish and its derivative against the textbook formulas.
    #[test]
    fn mish_matches_its_definition() {
        for i in -400..=400 {
            let x = i as f32 * 0.06;
            let sp = (1.0 + f64::from(x).exp()).ln();
            let want = f64::from(x) * sp.tanh();
            assert!((f64::from(mish(x)) - want).abs() < 1e-5 * (1.0 + want.abs()), "mish({x})");
            let sigmoid = 1.0 / (1.0 + (-f64::from(x)).exp());
            let d = sp.tanh() + f64::from(x) * (1.0 - sp.tanh().powi(2)) * sigmoid;
            assert!((f64::from(mish_derivative(x)) - d).abs() < 1e-5, "mish'({x})");
        }
    }
}
