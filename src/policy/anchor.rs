//! The surface anchor (`config.surface_anchor`): the network corrects each pose's anchor on the
//! part's surface instead of writing the clean pose out itself.
//!
//! Why: with sample prediction the network must reproduce a pose's position from its noisy input
//! through the U-Net's normalised, downsampled layers, and its last DDIM step leaves the poses
//! 4–21 mm off the surface (models/README.md) although its input is within millimetres there.
//! Here each position axis c of the clean estimate is
//!
//!   x̂₀_c = c_skip(ᾱ) · n_c² · a_c(x̂) + F_c(x_t),   x̂ = x_t / √ᾱ,
//!
//! where F is the network's output, a(x̂) is the noisy pose x̂ moved towards its nearest surface
//! point q by OFFSET_SCALE · tanh((x̂ − q) / OFFSET_SCALE) per axis (onto q when it is within a
//! few millimetres; a bounded step when it is far, so that a noisy pose does not drag its
//! estimate across the part), and n is q's face normal. The weights n_c² (which sum to 1) anchor
//! the axis across the surface and leave the axes along it, where the network chooses the
//! stroke, to the network outright; directions and progress are not anchored. That split was
//! measured on one demonstration over a plane (`train::tests`, 3000 steps): anchoring all three
//! axes (EDM's skip on the positions) left the loss at 60 times the plain model's and planned
//! the path 0.67 off (every channel: 160 times, 0.71), because the network then has to
//! reproduce the noisy input along the surface too; the normal's axis alone learns it as the
//! plain model does (0.06 off).
//!
//! The skip weight is EDM's (Karras et al. 2022), c_skip = σ_d² / (σ² + σ_d²) with
//! σ² = (1 − ᾱ) / ᾱ: near 1 at the last steps, where the input is nearly clean and the network's
//! output across the surface is the small correction (a stroke's overshoot past an edge is such
//! a correction, read from the features), and near 0 at the noisiest, where the network
//! predicts the pose outright as before.
//!
//! The network's output is added to the anchor, never replaced by it: the poses stay the
//! network's, and its surface distance before any repair still measures the model.

/// σ_d, the spread of the clean tokens in their min-max mapped space ([−1, 1]).
pub const DATA_STD: f64 = 0.5;

/// Smallest ᾱ the anchor divides by (the cosine schedule's last step is ~1e-5).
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
