//! The planned poses as the gun will meet them, before anything is executed: the spray angle to
//! the surface normal (film goes on thin and uneven far from the normal) and the gun body's
//! clearance from the part (a gun that grazes the part collides once tracking error is added).

use rayon::prelude::*;
use serde::Serialize;

use super::quantile;
use crate::geometry::{MeshBvh, TriMesh};
use crate::spray::GunBody;
use crate::trajectory::Trajectory;

/// Share of poses counted as near the part: their gun body within this of it, m.
pub const NEAR_CLEARANCE_M: f64 = 0.010;

/// Spray angle and gun clearance of a path's poses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SprayPoseMetrics {
    /// Median angle of incidence: between the spray axis and the inward normal of the face it
    /// meets within twice the standoff (poses whose axis passes the part, such as turnarounds
    /// beyond an edge, are not counted), degrees.
    pub spray_angle_median_deg: f64,
    /// Its 95th percentile, degrees.
    pub spray_angle_p95_deg: f64,
    /// Smallest distance of the gun body (nozzle at the standoff behind each point) from the
    /// part over all poses, mm; 0 where it touches or enters the part.
    pub gun_clearance_min_mm: f64,
    /// Share of poses whose gun body is within [`NEAR_CLEARANCE_M`] of the part (touching
    /// included).
    pub gun_within_10mm_share: f64,
}

/// The spray-pose metrics of `path` (part frame, metres, with directions) on `mesh`, the nozzle
/// `standoff_m` behind each point along its direction; `None` for a path without directions
/// or without poses. The angles are NaN where no spray axis meets the part.
pub fn spray_pose_metrics(mesh: &TriMesh, path: &Trajectory, standoff_m: f64, body: &GunBody) -> Option<SprayPoseMetrics> {
    let dirs = path.directions()?;
    if path.is_empty() {
        return None;
    }
    let bvh = MeshBvh::new(mesh);
    let normals = mesh.face_normals();
    // Poses in parallel, collected in their order: the same numbers on any number of threads.
    let per_pose: Vec<(Option<f64>, f64)> = path
        .points()
        .par_iter()
        .zip(dirs.par_iter())
        .map(|(p, d)| {
            let nozzle = p - d.into_inner() * standoff_m;
            let angle = bvh.cast_ray(&nozzle, d, 2.0 * standoff_m).map(|hit| {
                let cos = (-d.dot(&normals[hit.face])).clamp(-1.0, 1.0);
                cos.acos().to_degrees()
            });
            (angle, body.clearance(&bvh, &nozzle, d))
        })
        .collect();
    let mut angles: Vec<f64> = per_pose.iter().filter_map(|(a, _)| *a).collect();
    let clearances: Vec<f64> = per_pose.iter().map(|(_, c)| *c).collect();
    angles.sort_by(f64::total_cmp);
    if angles.is_empty() {
        angles.push(f64::NAN);
    }
    let near = clearances.iter().filter(|&&c| c <= NEAR_CLEARANCE_M).count();
    Some(SprayPoseMetrics {
        spray_angle_median_deg: quantile(&angles, 0.5),
        spray_angle_p95_deg: quantile(&angles, 0.95),
        gun_clearance_min_mm: clearances.iter().copied().fold(f64::INFINITY, f64::min) * 1e3,
        gun_within_10mm_share: near as f64 / clearances.len() as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::CellGrid;
    use nalgebra::{Point3, Vector3};

    /// Two poses on a unit cube's top face: one spraying straight down (0°), one tilted 30°;
    /// with a 0.25 m standoff the straight gun's capsule is 200 mm clear, and the median
    /// and 95th percentile of two angles are the larger one (rounded index).
    #[test]
    fn angles_and_clearance_on_a_cube_top() {
        let cube = CellGrid::from_boxes(&[(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 1.0, 1.0))], &[]).to_mesh(1.0);
        let t = 30f64.to_radians();
        let dirs = vec![-Vector3::z(), Vector3::new(t.sin(), 0.0, -t.cos())];
        let path = Trajectory::new(vec![Point3::new(0.5, 0.5, 1.0), Point3::new(0.4, 0.5, 1.0)], Some(dirs), vec![0, 0]).unwrap();
        let m = spray_pose_metrics(&cube, &path, 0.25, &GunBody::default()).unwrap();
        assert!((m.spray_angle_p95_deg - 30.0).abs() < 1e-6, "{m:?}");
        assert!(m.spray_angle_median_deg <= 30.0 + 1e-6, "{m:?}");
        // The tilted gun's nozzle is 0.25 cos 30° = 216.5 mm up; its 50 mm capsule's lowest
        // point is nearer than the straight one's 200 mm only by the radius' tilt.
        assert!(m.gun_clearance_min_mm > 150.0 && m.gun_clearance_min_mm <= 200.0 + 1e-3, "{m:?}");
        assert_eq!(m.gun_within_10mm_share, 0.0);
    }
}
