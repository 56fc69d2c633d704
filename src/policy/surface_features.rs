//! Surface features: for every pose of the chunk the network is denoising, where the part's
//! surface lies from it. They enter the U-Net beside the noisy tokens (`config.surface_features`).
//!
//! Why: the global geometry embedding is one 64-number vector per part, so the network knows
//! the surface only to the precision it can decode from it. Its last DDIM step then leaves the
//! poses 6–24 mm off the surface (docs/guided.md, "The limit"). With these features the network
//! sees, at every step, the offset from each of its current poses to the nearest surface point
//! and that point's normal, and can put the pose on the surface (or at the distance it means to
//! be from it) itself. The positions stay absolute and are the network's own: nothing here moves
//! a pose.
//!
//! Per pose, [`CHANNELS_PER_POSE`] numbers: the offset d = p − q from the closest surface point q
//! (3), the outward normal n of q's face (3), and the signed distance d·n (negative inside),
//! offsets squashed by tanh(· / [`OFFSET_SCALE`]) so that millimetres stay resolved and far
//! poses saturate. Laid out like the tokens: pose k's channels at k × 7 … k × 7 + 6.

use nalgebra::{Point3, Unit, Vector3};
use rayon::prelude::*;

use super::tokens::{POSE_DIM, POSES_PER_TOKEN, TOKEN_DIM, TokenNormalizer};
use crate::geometry::{MeshBvh, TriMesh};

/// Feature channels per pose.
pub const CHANNELS_PER_POSE: usize = 7;
/// Feature channels per token.
pub const SURFACE_DIM: usize = POSES_PER_TOKEN * CHANNELS_PER_POSE;
/// Normalised units at which tanh(offset / scale) is 0.76: 0.05 is 21–51 mm on the shipped
/// categories (scale 0.42–1.01 m), so 1 mm is still about 0.02–0.05 of the feature's range.
pub const OFFSET_SCALE: f64 = 0.05;

/// A part's surface in its normalised space, for the features.
pub struct PartSurface {
    pub(crate) bvh: MeshBvh,
    /// Outward normals per face.
    pub(crate) normals: Vec<Unit<Vector3<f64>>>,
}

impl PartSurface {
    /// The surface of `mesh`, already normalised (the space of the tokens).
    pub fn new(normalised_mesh: &TriMesh) -> Self {
        Self {
            bvh: MeshBvh::new(normalised_mesh),
            normals: normalised_mesh.face_normals(),
        }
    }

    /// The features of a pose at `p` (normalised space).
    pub fn pose_features(&self, p: &Point3<f64>) -> [f32; CHANNELS_PER_POSE] {
        let near = self.bvh.closest_point(p);
        let d = p - near.point;
        let n = self.normals[near.face].into_inner();
        let squash = |v: f64| libm::tanh(v / OFFSET_SCALE) as f32;
        [squash(d.x), squash(d.y), squash(d.z), n.x as f32, n.y as f32, n.z as f32, squash(d.dot(&n))]
    }
}

/// The features (B, [`SURFACE_DIM`], H), channels first, of chunks `x` (B, 28, H) in the
/// network's min-max mapped space, row b against `surfaces[b]`. Rows in parallel; every row's
/// numbers are computed alone, so the result does not depend on the thread count.
pub fn chunk_features(x: &[f32], h: usize, normalizer: &TokenNormalizer, surfaces: &[&PartSurface]) -> Vec<f32> {
    let per_row = TOKEN_DIM * h;
    assert_eq!(x.len(), surfaces.len() * per_row, "one surface per row");
    let value = |v: f32, c: usize| normalizer.channel_value(v, c);
    let mut out = vec![0.0f32; surfaces.len() * SURFACE_DIM * h];
    out.par_chunks_mut(SURFACE_DIM * h)
        .zip(x.par_chunks(per_row))
        .zip(surfaces.par_iter())
        .for_each(|((row_out, row_x), surface)| {
            for t in 0..h {
                for k in 0..POSES_PER_TOKEN {
                    let at = |c: usize| (k * POSE_DIM + c) * h + t;
                    let p = Point3::new(
                        value(row_x[at(0)], k * POSE_DIM),
                        value(row_x[at(1)], k * POSE_DIM + 1),
                        value(row_x[at(2)], k * POSE_DIM + 2),
                    );
                    for (c, f) in surface.pose_features(&p).into_iter().enumerate() {
                        row_out[(k * CHANNELS_PER_POSE + c) * h + t] = f;
                    }
                }
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;

    /// Above, on and below a plane z = 0 (normal +z): the offset is straight up or down, the
    /// normal +z, and the signed distance tanh(z / scale); a pose in the min-max space is mapped
    /// back through the normaliser first.
    #[test]
    fn features_of_poses_above_on_and_below_a_plane() {
        let plane = grid_plane(2.0, 2.0, 4, 4);
        let surface = PartSurface::new(&plane);
        let n = surface.normals[0].into_inner();
        assert!((n.z.abs() - 1.0).abs() < 1e-9, "a z-plane");
        for z in [0.02, 0.0, -0.01] {
            let f = surface.pose_features(&Point3::new(0.1, -0.2, z));
            let want = libm::tanh(z / OFFSET_SCALE) as f32;
            assert!(f[0].abs() < 1e-6 && f[1].abs() < 1e-6, "{f:?}");
            assert!((f[2] - want).abs() < 1e-6, "{f:?} at z = {z}");
            assert!((f[6] - want * n.z as f32).abs() < 1e-6, "{f:?}");
        }
        // One row, one token; every channel's range [−1, 1] so that mapped = raw value.
        let normalizer = TokenNormalizer { min: vec![-1.0; TOKEN_DIM], max: vec![1.0; TOKEN_DIM] };
        let h = 1;
        let mut x = vec![0.0f32; TOKEN_DIM];
        for k in 0..POSES_PER_TOKEN {
            x[k * POSE_DIM + 2] = 0.01 * k as f32;
        }
        let features = chunk_features(&x, h, &normalizer, &[&surface]);
        assert_eq!(features.len(), SURFACE_DIM);
        for k in 0..POSES_PER_TOKEN {
            let want = libm::tanh(0.01 * k as f64 / OFFSET_SCALE) as f32;
            assert!((features[k * CHANNELS_PER_POSE + 2] - want).abs() < 1e-5, "pose {k}");
        }
    }
}
