//! The diffusion noise schedule and the DDIM update.
//!
//! Cosine schedule ("squaredcos_cap_v2", Nichol & Dhariwal): ᾱ(t) = cos²((t/T + s)/(1 + s)·π/2)
//! with s = 0.008, β_t = min(1 − ᾱ(t+1)/ᾱ(t), 0.999). Written here because candle's own divides
//! integers (see DESIGN.md). Also the standard normal draws that noise the training batches, the
//! histories and the planner's initial chunks.

use rand::Rng;

/// A standard normal draw (Box–Muller). `libm`'s logarithm and cosine, not the C library's,
/// so that the planner's initial noise is the same bits on every machine (the C library's
/// versions differ between its releases and pick code by CPU).
pub(crate) fn normal(rng: &mut impl Rng) -> f32 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    ((-2.0 * libm::log(u1)).sqrt() * libm::cos(std::f64::consts::TAU * u2)) as f32
}

/// The noise schedule of `steps` training steps.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSchedule {
    /// β_t, t = 0 … steps − 1.
    pub betas: Vec<f64>,
    /// ᾱ_t = Π_{s ≤ t} (1 − β_s).
    pub alphas_cumprod: Vec<f64>,
}

impl NoiseSchedule {
    /// The cosine schedule over `steps` steps.
    pub fn cosine(steps: usize) -> Self {
        let alpha_bar = |t: f64| {
            let s = 0.008;
            libm::cos((t / steps as f64 + s) / (1.0 + s) * std::f64::consts::FRAC_PI_2).powi(2)
        };
        let betas: Vec<f64> = (0..steps)
            .map(|i| (1.0 - alpha_bar(i as f64 + 1.0) / alpha_bar(i as f64)).min(0.999))
            .collect();
        let mut product = 1.0;
        let alphas_cumprod = betas
            .iter()
            .map(|b| {
                product *= 1.0 - b;
                product
            })
            .collect();
        Self {
            betas,
            alphas_cumprod,
        }
    }

    /// Training steps.
    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// The `k` DDIM timesteps, descending, evenly spaced over the training steps (the
    /// "leading" spacing of diffusers: t = i · (T / k), i = k − 1 … 0).
    pub fn ddim_timesteps(&self, k: usize) -> Vec<usize> {
        let k = k.clamp(1, self.steps());
        let ratio = self.steps() / k;
        (0..k).rev().map(|i| i * ratio).collect()
    }

    /// ᾱ at `t`, with ᾱ = 1 before the first step (t < 0).
    pub fn alpha_bar(&self, t: isize) -> f64 {
        if t < 0 {
            1.0
        } else {
            self.alphas_cumprod[t as usize]
        }
    }
}

/// What the network predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// The noise ε (the paper).
    Epsilon,
    /// The clean sample x₀ (the authors' release).
    Sample,
}

/// One deterministic DDIM step (η = 0): from `x_t` at ᾱ_t to the sample at ᾱ_prev, given the
/// network `output`. The clean estimate x̂₀ is clipped to [−1, 1] (the data's normalised range)
/// and ε re-derived from it, so the step stays on the DDIM trajectory.
pub fn ddim_update(prediction: Prediction, x_t: &mut [f32], output: &[f32], alpha_bar: f64, alpha_bar_prev: f64) {
    ddim_update_guided(prediction, x_t, output, alpha_bar, alpha_bar_prev, |_| {});
}

/// [`ddim_update`] with `guide` applied to the clean estimate x̂₀ (clipped to [−1, 1]) before
/// the step is taken: x_{t−1} = √ᾱ_{t−1}·guided x̂₀ + √(1 − ᾱ_{t−1})·ε̂, with ε̂ the noise the
/// network's own estimate implies. Taking ε̂ from the guided estimate instead would re-inject
/// the guidance's correction, amplified by √ᾱ_t / √(1 − ᾱ_t), as noise. With a `guide` that
/// changes nothing, the step is [`ddim_update`]'s to the bit.
pub fn ddim_update_guided(prediction: Prediction, x_t: &mut [f32], output: &[f32], alpha_bar: f64, alpha_bar_prev: f64, guide: impl FnOnce(&mut [f32])) {
    let (a, b) = (alpha_bar.sqrt() as f32, (1.0 - alpha_bar).sqrt() as f32);
    let (a_prev, b_prev) = (alpha_bar_prev.sqrt() as f32, (1.0 - alpha_bar_prev).sqrt() as f32);
    let mut x0: Vec<f32> = x_t
        .iter()
        .zip(output)
        .map(|(x, &o)| {
            match prediction {
                Prediction::Epsilon => (*x - o * b) / a,
                Prediction::Sample => o,
            }
            .clamp(-1.0, 1.0)
        })
        .collect();
    let eps: Vec<f32> = x_t.iter().zip(&x0).map(|(x, x0)| (*x - x0 * a) / b).collect();
    guide(&mut x0);
    for ((x, x0), eps) in x_t.iter_mut().zip(&x0).zip(&eps) {
        *x = x0 * a_prev + eps * b_prev;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_betas_match_the_reference_values() {
        // DESIGN.md: β0 = 6.31e-4, β1 = 1.117e-3, β2 = 1.603e-3, β98 = 0.7499, β99 = 0.999.
        let s = NoiseSchedule::cosine(100);
        let close = |got: f64, want: f64, tol: f64| {
            assert!((got - want).abs() <= tol, "got {got}, want {want}");
        };
        close(s.betas[0], 6.31e-4, 1e-6);
        close(s.betas[1], 1.117e-3, 1e-6);
        close(s.betas[2], 1.603e-3, 1e-6);
        close(s.betas[98], 0.7499, 1e-4);
        close(s.betas[99], 0.999, 1e-12);
        assert!(s.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
    }

    #[test]
    fn ddim_timesteps_descend_to_zero() {
        let s = NoiseSchedule::cosine(100);
        assert_eq!(s.ddim_timesteps(10), vec![90, 80, 70, 60, 50, 40, 30, 20, 10, 0]);
        assert_eq!(s.ddim_timesteps(100).len(), 100);
    }

    #[test]
    fn one_ddim_step_by_hand() {
        let step = |p, out: f32, prev: f64| {
            let mut x = [0.5f32];
            ddim_update(p, &mut x, &[out], 0.64, prev);
            x[0]
        };
        // x_t = 0.5, ε̂ = 0.2, ᾱ_t = 0.64, ᾱ_prev = 0.81:
        // x̂0 = (0.5 − 0.6·0.2)/0.8 = 0.475; x_prev = 0.9·0.475 + √0.19·0.2 = 0.51468.
        let want = (0.9 * 0.475 + 0.19f64.sqrt() * 0.2) as f32;
        assert!((step(Prediction::Epsilon, 0.2, 0.81) - want).abs() < 1e-6);
        // Sample prediction x̂0 = 0.475 gives the same step.
        assert!((step(Prediction::Sample, 0.475, 0.81) - want).abs() < 1e-6);
        // The last step (ᾱ_prev = 1) lands on x̂0.
        assert!((step(Prediction::Epsilon, 0.2, 1.0) - 0.475).abs() < 1e-6);
        // x̂0 is clipped: ε̂ = −2 would give x̂0 = 2.125.
        assert!((step(Prediction::Epsilon, -2.0, 1.0) - 1.0).abs() < 1e-6);
    }
}
