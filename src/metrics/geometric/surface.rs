//! Surface fidelity: how far a path's deposit points lie from the part's surface, and how many
//! lie inside the part. A painting path's points are where paint should land, so they belong on
//! the surface; a model that has not learnt the geometry puts them in the air or in the solid.

use serde::Serialize;

use crate::geometry::{MeshBvh, TriMesh};
use crate::trajectory::Trajectory;

/// Distances of a path's points from the part's surface (part frame, metres in, mm out).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SurfaceFidelity {
    /// Median distance of the points from the surface, mm.
    pub median_mm: f64,
    /// 95th percentile, mm.
    pub p95_mm: f64,
    /// Share of the points inside the part (by ray parity: the mesh must be closed).
    pub inside_share: f64,
}

/// The surface fidelity of `path` on `mesh` (both in the part frame, metres).
pub fn surface_fidelity(mesh: &TriMesh, path: &Trajectory) -> SurfaceFidelity {
    let bvh = MeshBvh::new(mesh);
    let mut distances: Vec<f64> = path.points().iter().map(|p| bvh.closest_point(p).distance).collect();
    let inside = path.points().iter().filter(|p| bvh.contains(p)).count();
    distances.sort_by(f64::total_cmp);
    let quantile = |q: f64| distances[((distances.len() - 1) as f64 * q).round() as usize] * 1e3;
    SurfaceFidelity {
        median_mm: quantile(0.5),
        p95_mm: quantile(0.95),
        inside_share: inside as f64 / path.len() as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::CellGrid;
    use nalgebra::Point3;

    #[test]
    fn distances_and_inside_share_of_points_around_a_cube() {
        let cube = CellGrid::from_boxes(&[(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 1.0, 1.0))], &[]).to_mesh(1.0);
        // Two points 10 mm in front of the face z = 1, one 30 mm out, one 50 mm inside.
        let points = vec![
            Point3::new(0.5, 0.5, 1.01),
            Point3::new(0.4, 0.5, 1.01),
            Point3::new(0.5, 0.4, 1.03),
            Point3::new(0.5, 0.5, 0.95),
        ];
        let path = Trajectory::new(points, None, vec![0; 4]).unwrap();
        let f = surface_fidelity(&cube, &path);
        assert!((f.median_mm - 10.0).abs() < 1e-6 || (f.median_mm - 30.0).abs() < 1e-6, "{f:?}");
        assert!((f.p95_mm - 50.0).abs() < 1e-6, "{f:?}");
        assert_eq!(f.inside_share, 0.25);
    }
}
