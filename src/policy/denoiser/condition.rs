//! The condition of every FiLM layer besides the geometry: the diffusion step's sinusoidal
//! embedding through Linear–Mish–Linear, and the history MLP on the last generated token.

use super::layers::{Linear, mish_all, mish_backward};
use super::params::Scope;
use crate::policy::tokens::TOKEN_DIM;

/// Sinusoidal embedding of the diffusion step followed by Linear–Mish–Linear.
pub(crate) struct StepEmbedding {
    dim: usize,
    first: Linear,
    second: Linear,
}

/// What the step embedding's backward needs.
pub(crate) struct StepCache {
    sinusoid: Vec<f32>,
    hidden: Vec<f32>,
    activated: Vec<f32>,
}

impl StepEmbedding {
    pub(crate) fn new(scope: &mut Scope, dim: usize) -> Self {
        Self {
            dim,
            first: Linear::new(&mut scope.pp("first"), dim, 4 * dim),
            second: Linear::new(&mut scope.pp("second"), 4 * dim, dim),
        }
    }

    pub(crate) fn dim(&self) -> usize {
        self.dim
    }

    /// [sin(t·f_i) …, cos(t·f_i) …] with f_i = exp(−i·ln(10⁴)/(half − 1)), through `libm`
    /// so that the embedding is the same bits on every machine.
    fn sinusoid(&self, steps: &[f32]) -> Vec<f32> {
        let half = self.dim / 2;
        let scale = libm::log(10000.0) / (half as f64 - 1.0).max(1.0);
        let freqs: Vec<f32> = (0..half).map(|i| libm::exp(-(i as f64) * scale) as f32).collect();
        let mut out = Vec::with_capacity(steps.len() * self.dim);
        for &t in steps {
            out.extend(freqs.iter().map(|&f| libm::sinf(t * f)));
            out.extend(freqs.iter().map(|&f| libm::cosf(t * f)));
        }
        out
    }

    /// steps [batch] → [batch, dim].
    pub(crate) fn forward(&self, params: &[f32], steps: &[f32]) -> (Vec<f32>, StepCache) {
        let batch = steps.len();
        let sinusoid = self.sinusoid(steps);
        let hidden = self.first.forward(params, &sinusoid, batch);
        let activated = mish_all(&hidden);
        let out = self.second.forward(params, &activated, batch);
        (out, StepCache { sinusoid, hidden, activated })
    }

    pub(crate) fn backward(&self, params: &[f32], grad: &mut [f32], cache: &StepCache, d_out: &[f32]) {
        let batch = d_out.len() / self.dim;
        let d_act = self.second.backward(params, grad, &cache.activated, d_out, batch, true).expect("input gradient requested");
        let d_hidden = mish_backward(&cache.hidden, &d_act);
        self.first.backward(params, grad, &cache.sinusoid, &d_hidden, batch, false);
    }
}

/// Two-layer MLP (ReLU) on the last generated token.
pub(crate) struct HistoryMlp {
    hidden: Linear,
    out: Linear,
}

/// What the history MLP's backward needs.
pub(crate) struct HistoryCache {
    input: Vec<f32>,
    activated: Vec<f32>,
}

impl HistoryMlp {
    pub(crate) fn new(scope: &mut Scope, hidden: usize, out: usize) -> Self {
        Self {
            hidden: Linear::new(&mut scope.pp("hidden"), TOKEN_DIM, hidden),
            out: Linear::new(&mut scope.pp("out"), hidden, out),
        }
    }

    pub(crate) fn dim(&self) -> usize {
        self.out.output
    }

    /// history [batch, 28] → [batch, dim].
    pub(crate) fn forward(&self, params: &[f32], history: &[f32]) -> (Vec<f32>, HistoryCache) {
        let batch = history.len() / TOKEN_DIM;
        let mut activated = self.hidden.forward(params, history, batch);
        activated.iter_mut().for_each(|v| *v = v.max(0.0));
        let out = self.out.forward(params, &activated, batch);
        (out, HistoryCache { input: history.to_vec(), activated })
    }

    pub(crate) fn backward(&self, params: &[f32], grad: &mut [f32], cache: &HistoryCache, d_out: &[f32]) {
        let batch = cache.input.len() / TOKEN_DIM;
        let mut d_act = self.out.backward(params, grad, &cache.activated, d_out, batch, true).expect("input gradient requested");
        d_act.iter_mut().zip(&cache.activated).for_each(|(d, &a)| {
            if a <= 0.0 {
                *d = 0.0;
            }
        });
        self.hidden.backward(params, grad, &cache.input, &d_act, batch, false);
    }
}
