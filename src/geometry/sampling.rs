//! Point clouds on a mesh surface: area-weighted uniform samples, thinned to an even spread by
//! farthest-point sampling. Seeded, so the same mesh and seed give the same cloud.

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::TriMesh;

/// Options of [`sample_point_cloud`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointCloudOptions {
    /// Points in the cloud (the paper's 5120).
    pub num_points: usize,
    /// Uniform candidates drawn per output point before farthest-point thinning; higher spreads
    /// the points more evenly at a cost linear in it.
    pub oversampling: usize,
    /// Seed of every random choice.
    pub seed: u64,
}

impl Default for PointCloudOptions {
    fn default() -> Self {
        Self {
            num_points: 5120,
            oversampling: 4,
            seed: 0,
        }
    }
}

/// `n` points uniformly distributed over the surface by area, with the face each lies on.
pub fn sample_uniform(mesh: &TriMesh, n: usize, rng: &mut impl Rng) -> Vec<(Point3<f64>, usize)> {
    let mut cumulative = Vec::with_capacity(mesh.num_faces());
    let mut total = 0.0;
    for a in mesh.face_areas() {
        total += a;
        cumulative.push(total);
    }
    (0..n)
        .map(|_| {
            let target = rng.random::<f64>() * total;
            let face = cumulative
                .partition_point(|&c| c <= target)
                .min(mesh.num_faces() - 1);
            let [a, b, c] = mesh.triangle(face);
            // Uniform on the triangle: fold the unit square onto it.
            let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            (a + (b - a) * u + (c - a) * v, face)
        })
        .collect()
}

/// Greedy farthest-point subset of `k` of `points`, starting from index `start`: each new point
/// is the one farthest from those already chosen. Returns indices into `points`.
pub fn farthest_point_indices(points: &[Point3<f64>], k: usize, start: usize) -> Vec<usize> {
    let k = k.min(points.len());
    if k == 0 {
        return Vec::new();
    }
    let mut chosen = Vec::with_capacity(k);
    let mut nearest = vec![f64::INFINITY; points.len()];
    let mut next = start;
    for _ in 0..k {
        chosen.push(next);
        let p = points[next];
        let mut best = (0.0, next);
        for (i, q) in points.iter().enumerate() {
            let d = (q - p).norm_squared();
            if d < nearest[i] {
                nearest[i] = d;
            }
            if nearest[i] > best.0 {
                best = (nearest[i], i);
            }
        }
        next = best.1;
    }
    chosen
}

/// A point cloud of `options.num_points` on the surface of `mesh`, evenly spread.
pub fn sample_point_cloud(mesh: &TriMesh, options: &PointCloudOptions) -> Vec<Point3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let candidates: Vec<Point3<f64>> = sample_uniform(
        mesh,
        options.num_points * options.oversampling.max(1),
        &mut rng,
    )
    .into_iter()
    .map(|(p, _)| p)
    .collect();
    let start = rng.random_range(0..candidates.len().max(1));
    farthest_point_indices(&candidates, options.num_points, start)
        .into_iter()
        .map(|i| candidates[i])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;

    #[test]
    fn cloud_lies_on_the_surface_and_is_seeded() {
        let plane = grid_plane(2.0, 1.0, 4, 2);
        let opts = PointCloudOptions {
            num_points: 200,
            ..Default::default()
        };
        let a = sample_point_cloud(&plane, &opts);
        assert_eq!(a.len(), 200);
        assert!(
            a.iter()
                .all(|p| p.z == 0.0 && p.x.abs() <= 1.0 && p.y.abs() <= 0.5)
        );
        assert_eq!(a, sample_point_cloud(&plane, &opts));
        assert_ne!(
            a,
            sample_point_cloud(&plane, &PointCloudOptions { seed: 1, ..opts })
        );
    }

    #[test]
    fn uniform_sampling_follows_area() {
        // Two triangles of areas 1 and 3: about a quarter of the samples land on the first.
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(10.0, 0.0, 0.0),
            Point3::new(16.0, 0.0, 0.0),
            Point3::new(10.0, 1.0, 0.0),
        ];
        let mesh = TriMesh::new(v, vec![[0, 1, 2], [3, 4, 5]]).unwrap();
        let n = 40_000;
        let s = sample_uniform(&mesh, n, &mut ChaCha8Rng::seed_from_u64(3));
        let share = s.iter().filter(|(_, f)| *f == 0).count() as f64 / n as f64;
        // Binomial standard deviation sqrt(0.25·0.75/n) ≈ 0.0022; allow 4σ.
        assert!(
            (share - 0.25).abs() < 0.009,
            "share on the small triangle {share}"
        );
    }

    #[test]
    fn farthest_points_spread_evenly() {
        // On a line of 101 points, three farthest points from one end are both ends and the middle.
        let line: Vec<_> = (0..=100).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        let mut idx = farthest_point_indices(&line, 3, 0);
        idx.sort();
        assert_eq!(idx, vec![0, 50, 100]);
    }
}
