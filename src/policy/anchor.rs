//! The surface anchor (`config.surface_anchor`): the network corrects each pose's anchor on the
//! part's surface instead of writing the clean pose out itself.
//!
//! Why: with sample prediction the network must reproduce a pose's position from its noisy input
//! through the U-Net's normalised, downsampled layers, and its last DDIM step leaves the poses
//! 4–21 mm off the surface at the median (the shipped model's validation, models/README.md)
//! although its input is within millimetres of it there. Here the clean estimate's position is
//!
//!   x̂₀ = c_skip(ᾱ) · w · (q·ñ) ñ + F(x_t),   x̂ = x_t / √ᾱ,
//!
//! in the network's min-max mapped space, where F is the network's output, q (mapped, clamped to
//! [−1, 1]) is the surface point nearest the noisy pose x̂, ñ the normal of q's face carried
//! into the mapped space (unit), and w = exp(−|x̂ − q|² / OFFSET_SCALE²) (normalised units) holds
//! the anchor only where the noisy pose is near the surface. So across the surface the network
//! outputs a correction to the surface's own position; along it, and for directions and
//! progress, it predicts the pose outright as before. The model also reads its surface features
//! at x̂ rather than x_t, the pose the anchor is taken from.
//!
//! The skip weight is EDM's (Karras et al. 2022), c_skip = σ_d² / (σ² + σ_d²) with
//! σ² = (1 − ᾱ) / ᾱ: near 1 at the last steps, where the input is nearly clean, and near 0 at
//! the noisiest, where the network predicts the pose outright.
//!
//! Two versions were dropped on one demonstration over a plane or a sheet (`train::tests`):
//! anchoring all three axes (EDM's skip on the positions) left the loss at 60 times the plain
//! model's and the path 0.67 off, and an ungated anchor (x̂ moved a bounded step towards q)
//! 14 times and 0.12 off. The gated one, on a curved sheet where it carries signal, learns worse
//! than the plain model too (0.49 off against 0.015): one demonstration is what sample prediction
//! learns best, its clean pose hardly depending on the noisy one.
//! Whether the anchor helps on the real data is measured in models/README.md.
//!
//! The network's output is added to the anchor, never replaced by it: the poses stay the
//! network's, and its surface distance before any repair still measures the model.

/// σ_d, the spread of the clean tokens in their min-max mapped space ([−1, 1]).
pub const DATA_STD: f64 = 0.5;

/// Smallest ᾱ the anchor divides by (the cosine schedule's last, with β clipped at 0.999, is ~2e-7).
const MIN_ALPHA_BAR: f64 = 1e-12;

/// c_skip at a step whose cumulative ᾱ is `alpha_bar`.
pub fn skip_weight(alpha_bar: f64) -> f64 {
    let ab = alpha_bar.max(MIN_ALPHA_BAR);
    let sd2 = DATA_STD * DATA_STD;
    ab * sd2 / (1.0 - ab + ab * sd2)
}

/// 1 / √ᾱ: the factor from the noisy chunk x_t to the noisy pose x̂ that the anchor reads.
pub fn unscale(alpha_bar: f64) -> f64 {
    1.0 / alpha_bar.max(MIN_ALPHA_BAR).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// c_skip is 1 on a clean input, σ_d²/(1 + σ_d²) at ᾱ = ½ (σ² = 1), tends to 0 as the noise
    /// grows, and falls monotonically between.
    #[test]
    fn the_skip_weight_goes_from_one_clean_to_zero_noisy() {
        assert!((skip_weight(1.0) - 1.0).abs() < 1e-12);
        let sd2 = DATA_STD * DATA_STD;
        assert!((skip_weight(0.5) - sd2 / (1.0 + sd2)).abs() < 1e-12);
        assert!(skip_weight(1e-6) < 1e-5);
        assert!(skip_weight(0.0).is_finite());
        let weights: Vec<f64> = (0..=100).map(|i| skip_weight(i as f64 / 100.0)).collect();
        assert!(weights.windows(2).all(|w| w[0] <= w[1]), "{weights:?}");
        assert!((unscale(0.25) - 2.0).abs() < 1e-12);
    }
}
