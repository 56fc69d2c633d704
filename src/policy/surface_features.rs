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

use super::anchor;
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
        self.features_and_anchor(p).0
    }

    /// The features of a pose at `p` and its surface anchor (`policy::anchor`): `p` moved
    /// towards its nearest surface point q by [`OFFSET_SCALE`] · tanh((p − q) / [`OFFSET_SCALE`])
    /// per axis.
    pub fn features_and_anchor(&self, p: &Point3<f64>) -> ([f32; CHANNELS_PER_POSE], SurfaceAnchor) {
        let near = self.bvh.closest_point(p);
        let d = p - near.point;
        let n = self.normals[near.face].into_inner();
        let squash = |v: f64| libm::tanh(v / OFFSET_SCALE);
        let s = d.map(squash);
        let features = [s.x as f32, s.y as f32, s.z as f32, n.x as f32, n.y as f32, n.z as f32, squash(d.dot(&n)) as f32];
        let d2 = d.norm_squared() / (OFFSET_SCALE * OFFSET_SCALE);
        (features, SurfaceAnchor { point: near.point, normal: n, weight: libm::exp(-d2) })
    }
}

/// A pose's surface anchor (`policy::anchor`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceAnchor {
    /// The pose's nearest surface point q.
    pub point: Point3<f64>,
    /// The outward normal of q's face (unit): the direction the anchor holds.
    pub normal: Vector3<f64>,
    /// How much the anchor holds: exp(−|p − q|² / [`OFFSET_SCALE`]²), 1 on the surface and
    /// vanishing for a pose far from it, whose nearest point says little about its clean pose.
    pub weight: f64,
}

/// The surface's inputs for a batch of chunks.
#[derive(Debug, Clone, PartialEq)]
pub struct ChunkSurface {
    /// The features (B, [`SURFACE_DIM`], H), channels first.
    pub features: Vec<f32>,
    /// With the surface anchor, the skip term c_skip · a(x̂) (B, 28, H) that the clean estimate
    /// adds to the network's output (`policy::anchor`); empty without it.
    pub skip: Vec<f32>,
}

/// The surface inputs of chunks `x` (B, 28, H) in the network's min-max mapped space, row b
/// against `surfaces[b]`. Without an anchor (`anchor_alpha_bars` None) the poses are read as
/// they are; with one, each row's poses are read at x̂ = x / √ᾱ (its step's ᾱ) and the skip term
/// is computed too. Rows in parallel; every row's numbers are computed alone, so the result
/// does not depend on the thread count.
pub fn chunk_surface(x: &[f32], h: usize, normalizer: &TokenNormalizer, surfaces: &[&PartSurface], anchor_alpha_bars: Option<&[f64]>) -> ChunkSurface {
    let per_row = TOKEN_DIM * h;
    assert_eq!(x.len(), surfaces.len() * per_row, "one surface per row");
    if let Some(alpha_bars) = anchor_alpha_bars {
        assert_eq!(alpha_bars.len(), surfaces.len(), "one ᾱ per row");
    }
    let value = |v: f64, c: usize| normalizer.channel_value(v as f32, c);
    let mut features = vec![0.0f32; surfaces.len() * SURFACE_DIM * h];
    let mut skip = vec![0.0f32; if anchor_alpha_bars.is_some() { x.len() } else { 0 }];
    let skip_rows: Vec<&mut [f32]> = if skip.is_empty() { (0..surfaces.len()).map(|_| &mut [][..]).collect() } else { skip.chunks_mut(per_row).collect() };
    features
        .par_chunks_mut(SURFACE_DIM * h)
        .zip(skip_rows)
        .zip(x.par_chunks(per_row))
        .zip(surfaces.par_iter())
        .enumerate()
        .for_each(|(row, (((row_out, row_skip), row_x), surface))| {
            let (unscale, c_skip) = anchor_alpha_bars.map_or((1.0, 0.0), |ab| (anchor::unscale(ab[row]), anchor::skip_weight(ab[row])));
            for t in 0..h {
                for k in 0..POSES_PER_TOKEN {
                    let at = |c: usize| (k * POSE_DIM + c) * h + t;
                    let read = |c: usize| f64::from(row_x[at(c)]) * unscale;
                    let p = Point3::new(value(read(0), k * POSE_DIM), value(read(1), k * POSE_DIM + 1), value(read(2), k * POSE_DIM + 2));
                    let (f, anchor) = surface.features_and_anchor(&p);
                    for (c, f) in f.into_iter().enumerate() {
                        row_out[(k * CHANNELS_PER_POSE + c) * h + t] = f;
                    }
                    if !row_skip.is_empty() {
                        // The clean tokens lie in [−1, 1], and so does the estimate after DDIM's clamp.
                        let mapped = Vector3::from_fn(|c, _| normalizer.channel_mapped(anchor.point[c], k * POSE_DIM + c).clamp(-1.0, 1.0));
                        // The normal in the mapped space (axis c scaled by 2 / span: a normal by
                        // span / 2); the skip is the anchor's component along it.
                        let normal = Vector3::from_fn(|c, _| anchor.normal[c] * f64::from(normalizer.span(k * POSE_DIM + c)));
                        let normal = normal.try_normalize(1e-12).unwrap_or_else(Vector3::zeros);
                        let held = normal * (c_skip * anchor.weight * mapped.dot(&normal));
                        for c in 0..3 {
                            row_skip[at(c)] = held[c] as f32;
                        }
                    }
                }
            }
        });
    ChunkSurface { features, skip }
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
        let ChunkSurface { features, skip } = chunk_surface(&x, h, &normalizer, &[&surface], None);
        assert_eq!(features.len(), SURFACE_DIM);
        assert!(skip.is_empty());
        for k in 0..POSES_PER_TOKEN {
            let want = libm::tanh(0.01 * k as f64 / OFFSET_SCALE) as f32;
            assert!((features[k * CHANNELS_PER_POSE + 2] - want).abs() < 1e-5, "pose {k}");
        }
    }

    /// The anchor over the plane z = 0.2 (normal ±z, mapped = value): a pose's skip term holds
    /// the plane's height, weighted by exp(−(height above it / OFFSET_SCALE)²), along z only;
    /// the axes along the plane, the direction and the progress have none. At ᾱ = 1 the pose is
    /// read as it is; at ᾱ = ¼ at twice its value, and weighted by c_skip(¼). The features are
    /// those of the pose read.
    #[test]
    fn the_anchor_holds_the_surface_across_it_near_it() {
        let plane = grid_plane(2.0, 2.0, 4, 4).map_vertices(|v| Point3::new(v.x, v.y, 0.2));
        let surface = PartSurface::new(&plane);
        let normalizer = TokenNormalizer { min: vec![-1.0; TOKEN_DIM], max: vec![1.0; TOKEN_DIM] };
        let heights = [0.202f32, 0.199, 0.5, 0.2];
        let mut x = vec![0.0f32; TOKEN_DIM];
        for (k, z) in heights.iter().enumerate() {
            x[k * POSE_DIM] = 0.1 * k as f32;
            x[k * POSE_DIM + 2] = *z;
            x[k * POSE_DIM + 5] = -1.0;
            x[k * POSE_DIM + 6] = 0.2 * k as f32;
        }
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(a, b)| (a - b).abs() < 1e-5);
        for (alpha_bar, read) in [(1.0, 1.0f32), (0.25, 2.0)] {
            let c_skip = anchor::skip_weight(alpha_bar);
            let got = chunk_surface(&x, 1, &normalizer, &[&surface], Some(&[alpha_bar]));
            for k in 0..POSES_PER_TOKEN {
                let p = Point3::new(f64::from(read * x[k * POSE_DIM]), 0.0, f64::from(read * heights[k]));
                let above = (p.z - 0.2) / OFFSET_SCALE;
                let want = c_skip * libm::exp(-above * above) * 0.2;
                let pose = &got.skip[k * POSE_DIM..(k + 1) * POSE_DIM];
                assert!((f64::from(pose[2]) - want).abs() < 1e-6, "ᾱ {alpha_bar}, pose {k}: {pose:?}, want {want}");
                assert!(pose[0] == 0.0 && pose[1] == 0.0 && pose[3..].iter().all(|&v| v == 0.0), "pose {k}: {pose:?}");
                assert!(close(&got.features[k * CHANNELS_PER_POSE..(k + 1) * CHANNELS_PER_POSE], &surface.pose_features(&p)));
            }
            if alpha_bar == 1.0 {
                assert!((got.skip[2] - 0.2).abs() < 1e-3, "a pose 2 mm-scale above the plane holds nearly all of it");
                assert!(got.skip[2 * POSE_DIM + 2] < 1e-6, "a far pose holds nothing");
            }
        }
    }
}
