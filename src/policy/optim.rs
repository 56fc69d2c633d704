//! AdamW over a flat parameter buffer, its moments kept as buffers of the same length so that
//! a checkpoint can hold them.

/// AdamW (decoupled weight decay), β = (0.9, 0.999), ε = 1e-8, bias-corrected.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamW {
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
    /// Steps taken.
    pub step: usize,
    lr: f64,
    weight_decay: f64,
    /// Learning rate and decay factor per parameter where some ranges learn faster (`None`:
    /// `lr` everywhere).
    per_param: Option<Vec<(f32, f32)>>,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl AdamW {
    /// Zero moments for `len` parameters.
    pub fn new(len: usize, lr: f64, weight_decay: f64) -> Self {
        Self {
            m: vec![0.0; len],
            v: vec![0.0; len],
            step: 0,
            lr,
            weight_decay,
            per_param: None,
        }
    }

    /// The parameters in each of `ranges` learn at `scale` × the learning rate (and decay by
    /// that much more): a path added to a trained network catches up with it.
    pub fn with_scaled_ranges(mut self, ranges: &[std::ops::Range<usize>], scale: f64) -> Self {
        if ranges.is_empty() || scale == 1.0 {
            return self;
        }
        let mut rates = vec![self.rate(self.lr); self.m.len()];
        for r in ranges {
            rates[r.clone()].fill(self.rate(self.lr * scale));
        }
        self.per_param = Some(rates);
        self
    }

    /// A learning rate and its decoupled decay factor, 1 − lr·λ, as the update uses them.
    fn rate(&self, lr: f64) -> (f32, f32) {
        (lr as f32, (1.0 - lr * self.weight_decay) as f32)
    }

    /// One update of `params` along `grad`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        assert!(params.len() == self.m.len() && grad.len() == self.m.len(), "one moment per parameter");
        self.step += 1;
        let c1 = (1.0 - BETA1.powi(self.step as i32)) as f32;
        let c2 = (1.0 - BETA2.powi(self.step as i32)) as f32;
        let uniform = self.rate(self.lr);
        let moments = (&mut self.m[..], &mut self.v[..], c1, c2);
        match &self.per_param {
            Some(rates) => adam_update(params, grad, moments, rates.iter().copied()),
            None => adam_update(params, grad, moments, std::iter::repeat(uniform)),
        }
    }
}

/// The AdamW update of every parameter with its (learning rate, decay factor), given the moments
/// and their bias corrections `(m, v, c1, c2)`.
fn adam_update(params: &mut [f32], grad: &[f32], (m, v, c1, c2): (&mut [f32], &mut [f32], f32, f32), rates: impl Iterator<Item = (f32, f32)>) {
    let (b1, b2, eps) = (BETA1 as f32, BETA2 as f32, EPS as f32);
    for ((((w, g), m), v), (lr, decay)) in params.iter_mut().zip(grad).zip(m).zip(v).zip(rates) {
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        let update = (*m / c1) / ((*v / c2).sqrt() + eps);
        *w = *w * decay - lr * update;
    }
}

/// ema ← decay·ema + (1 − decay)·params.
pub fn ema_update(ema: &mut [f32], params: &[f32], decay: f64) {
    let (d, r) = (decay as f32, (1.0 - decay) as f32);
    ema.iter_mut().zip(params).for_each(|(e, p)| *e = *e * d + p * r);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first step of Adam moves every parameter by lr against the sign of its gradient
    /// (m̂ = g, v̂ = g², so the update is g/|g|), after the decoupled decay.
    #[test]
    fn the_first_step_is_lr_times_the_sign() {
        let mut adam = AdamW::new(3, 0.1, 0.5);
        let mut w = vec![1.0, -2.0, 0.5];
        adam.step(&mut w, &[3.0, -0.01, 1e3]);
        let want = [1.0 * 0.95 - 0.1, -2.0 * 0.95 + 0.1, 0.5 * 0.95 - 0.1];
        for (a, b) in w.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    /// A scaled range takes steps `scale` times as long; the rest is untouched.
    #[test]
    fn a_scaled_range_learns_faster() {
        let mut adam = AdamW::new(3, 0.1, 0.0).with_scaled_ranges(&[1..2], 10.0);
        let mut w = vec![0.0f32; 3];
        adam.step(&mut w, &[1.0, 1.0, 1.0]);
        assert!((w[0] + 0.1).abs() < 1e-6 && (w[1] + 1.0).abs() < 1e-5 && (w[2] + 0.1).abs() < 1e-6, "{w:?}");
    }

    /// Minimising (w − 3)² drives w to 3.
    #[test]
    fn adamw_minimises_a_quadratic() {
        let mut adam = AdamW::new(1, 0.05, 0.0);
        let mut w = vec![-1.0f32];
        for _ in 0..500 {
            let g = 2.0 * (w[0] - 3.0);
            adam.step(&mut w, &[g]);
        }
        assert!((w[0] - 3.0).abs() < 1e-2, "{}", w[0]);
    }
}
