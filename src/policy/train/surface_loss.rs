//! The surface term of the training loss (`TrainOptions::surface_loss`).
//!
//! Why: the DDPM loss weighs a pose's error along the surface, where the demonstrations are
//! ambiguous (a stroke may lie a little to either side), the same as its error across it, where
//! they are not (an expert deposit point is on the part or past its edge). The network learns the mean of the
//! ambiguity well and the surface poorly: its last DDIM step leaves poses 6–24 mm off the part
//! (docs/guided.md, "The limit"). This term adds, for every predicted pose x̂₀, its squared
//! distance to the nearest surface point q (held fixed, so the gradient is 2 (x̂₀ − q), the
//! exact gradient of the squared distance to the surface almost everywhere), in the same min-max
//! mapped units as the DDPM loss. It is weighted by the chunk's ᾱ: a noisy step's x̂₀ is a mean
//! over many paths and need not lie on the part; a nearly clean one's must.
//!
//! Only where the demonstration's own pose is on the surface (within [`ON_SURFACE`]; 71 % of
//! the gun-aware expert's poses, 70 % within a quarter of that): the expert's strokes run past
//! the part's edges on purpose (an even film up to the edge), and those poses are off the part
//! by design. A first run that pulled every pose (weight 10)
//! halved the surface median but doubled the Chamfer distance to the expert on windows and
//! containers (18 → 36 and 28 → 73 mm): it folded the overshoots onto the edges.

use nalgebra::Point3;

use super::super::denoiser::OutputPenalty;
use super::super::surface_features::PartSurface;
use super::super::tokens::{POSE_DIM, POSES_PER_TOKEN, TOKEN_DIM, TokenNormalizer};

/// A demonstration pose this near the surface (normalised units, 2–4 mm on the shipped
/// categories) is on it; one farther is an overshoot past an edge, which the term leaves alone.
pub const ON_SURFACE: f64 = 0.004;

/// The surface term over one batch: a surface and a weight per chunk.
pub(crate) struct SurfacePenalty<'a> {
    /// The surface of each chunk's part.
    pub rows: Vec<&'a PartSurface>,
    /// Each chunk's weight (the option's weight × ᾱ of its step).
    pub weights: Vec<f64>,
    /// The token space of the network's output.
    pub normalizer: &'a TokenNormalizer,
}

impl OutputPenalty for SurfacePenalty<'_> {
    fn add(&self, chunk: usize, y: &[f32], target: &[f32], d_y: &mut [f32], scale: f64) -> f64 {
        let (w, surface) = (self.weights[chunk], self.rows[chunk]);
        if w == 0.0 {
            return 0.0;
        }
        let position = |token: &[f32], c: usize| {
            Point3::new(
                self.normalizer.channel_value(token[c], c),
                self.normalizer.channel_value(token[c + 1], c + 1),
                self.normalizer.channel_value(token[c + 2], c + 2),
            )
        };
        let mut sum = 0.0;
        let tokens = y.chunks_exact(TOKEN_DIM).zip(target.chunks_exact(TOKEN_DIM)).zip(d_y.chunks_exact_mut(TOKEN_DIM));
        for ((token, wanted), d_token) in tokens {
            for k in 0..POSES_PER_TOKEN {
                let c = k * POSE_DIM;
                if surface.bvh.closest_point(&position(wanted, c)).distance > ON_SURFACE {
                    continue;
                }
                let q = surface.bvh.closest_point(&position(token, c)).point;
                for j in 0..3 {
                    let d = f64::from(token[c + j]) - self.normalizer.channel_mapped(q[j], c + j);
                    sum += w * d * d;
                    d_token[c + j] += (2.0 * w * d * scale) as f32;
                }
            }
        }
        sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;

    /// On the plane z = 0 with every channel's range [−1, 1] (mapped = value), demonstration
    /// poses on the plane: a pose at height z costs w z² and its gradient is 2 w z × scale along
    /// z only; a pose on the plane costs nothing. The term's gradient agrees with its finite
    /// difference.
    #[test]
    fn the_term_is_the_squared_height_above_a_plane() {
        let plane = grid_plane(2.0, 2.0, 4, 4);
        let surface = PartSurface::new(&plane);
        let normalizer = TokenNormalizer { min: vec![-1.0; TOKEN_DIM], max: vec![1.0; TOKEN_DIM] };
        let penalty = SurfacePenalty { rows: vec![&surface], weights: vec![3.0], normalizer: &normalizer };
        let mut y = vec![0.0f32; 2 * TOKEN_DIM];
        let heights = [0.02f32, 0.0, -0.05, 0.1, 0.03, -0.01, 0.0, 0.2];
        for (i, z) in heights.iter().enumerate() {
            let (t, k) = (i / POSES_PER_TOKEN, i % POSES_PER_TOKEN);
            y[t * TOKEN_DIM + k * POSE_DIM] = 0.1 * k as f32 - 0.2;
            y[t * TOKEN_DIM + k * POSE_DIM + 2] = *z;
        }
        let on_plane: Vec<f32> = y.iter().enumerate().map(|(i, &v)| if i % POSE_DIM == 2 { 0.0 } else { v }).collect();
        let mut d_y = vec![0.0f32; y.len()];
        let value = penalty.add(0, &y, &on_plane, &mut d_y, 0.5);
        let want: f64 = heights.iter().map(|&z| 3.0 * f64::from(z) * f64::from(z)).sum();
        assert!((value - want).abs() < 1e-6, "{value} vs {want}");
        for (i, z) in heights.iter().enumerate() {
            let at = (i / POSES_PER_TOKEN) * TOKEN_DIM + (i % POSES_PER_TOKEN) * POSE_DIM;
            assert!(d_y[at].abs() < 1e-6 && d_y[at + 1].abs() < 1e-6, "no tangential gradient");
            assert!((f64::from(d_y[at + 2]) - 2.0 * 3.0 * f64::from(*z) * 0.5).abs() < 1e-6);
        }
        let e = 1e-3f32;
        let at = TOKEN_DIM + 2;
        let mut up = y.clone();
        up[at] += e;
        let mut down = y.clone();
        down[at] -= e;
        let mut scratch = vec![0.0; y.len()];
        let numeric = (penalty.add(0, &up, &on_plane, &mut scratch, 0.0) - penalty.add(0, &down, &on_plane, &mut scratch, 0.0)) / (2.0 * f64::from(e));
        assert!((numeric * 0.5 - f64::from(d_y[at])).abs() < 1e-4, "{numeric} vs {}", d_y[at]);
        // The same output against a demonstration off the plane (an overshoot): nothing.
        let lifted: Vec<f32> = on_plane.iter().enumerate().map(|(i, &v)| if i % POSE_DIM == 2 { 2.0 * ON_SURFACE as f32 } else { v }).collect();
        let mut d_lifted = vec![0.0f32; y.len()];
        assert_eq!(penalty.add(0, &y, &lifted, &mut d_lifted, 0.5), 0.0);
        assert!(d_lifted.iter().all(|&d| d == 0.0));
    }

    /// A zero weight (a fully noised chunk) adds nothing.
    #[test]
    fn a_zero_weight_adds_nothing() {
        let plane = grid_plane(2.0, 2.0, 4, 4);
        let surface = PartSurface::new(&plane);
        let normalizer = TokenNormalizer { min: vec![-1.0; TOKEN_DIM], max: vec![1.0; TOKEN_DIM] };
        let penalty = SurfacePenalty { rows: vec![&surface], weights: vec![0.0], normalizer: &normalizer };
        let y = vec![0.3f32; TOKEN_DIM];
        let mut d_y = vec![0.0f32; TOKEN_DIM];
        assert_eq!(penalty.add(0, &y, &y, &mut d_y, 1.0), 0.0);
        assert!(d_y.iter().all(|&d| d == 0.0));
    }
}
