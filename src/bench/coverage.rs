//! Coverage at the paper's scale (≈400k faces × 5k poses) on the point grid against brute force.

use std::time::{Duration, Instant};

use nalgebra::Point3;
use serde::Serialize;

use crate::geometry::TriMesh;
use crate::geometry::primitives::grid_plane;
use crate::metrics::geometric::{
    coverage_grid, covered_points, covered_points_brute_force, painting_segments,
};
use crate::trajectory::{StrokeJoin, Trajectory};

/// Size of the coverage benchmark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoverageBenchOptions {
    /// Faces of the test surface (rounded up to a full grid).
    pub faces: usize,
    /// Poses of the raster path.
    pub poses: usize,
    /// Spray radius, normalised.
    pub radius: f64,
    /// Timed repetitions of the fast implementation (the median is reported).
    pub repeats: usize,
    /// Also time brute force (slow at full size: about 2·10⁹ point–segment distances).
    pub brute_force: bool,
}

impl Default for CoverageBenchOptions {
    fn default() -> Self {
        Self {
            faces: 400_000,
            poses: 5_000,
            radius: 0.1,
            repeats: 5,
            brute_force: true,
        }
    }
}

/// Results of the coverage benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct CoverageBenchReport {
    /// Faces of the surface.
    pub faces: usize,
    /// Poses of the path.
    pub poses: usize,
    /// Segments tested (poses − 1, strokes joined).
    pub segments: usize,
    /// Median time to bucket the centroids, seconds.
    pub grid_build_s: f64,
    /// Median time of the segment queries, seconds.
    pub grid_query_s: f64,
    /// Their sum: covsim's coverage time.
    pub grid_total_s: f64,
    /// Brute-force time, seconds (if run).
    pub brute_force_s: Option<f64>,
    /// Brute force time ÷ grid time.
    pub speedup: Option<f64>,
    /// Whether both marked exactly the same faces.
    pub agree: Option<bool>,
    /// Share of faces covered (a sanity check that the workload is real).
    pub covered_share: f64,
}

/// A 2 × 2 normalised wavy sheet of about `faces` faces and a boustrophedon of `poses` poses over
/// it: 8 passes 0.25 apart, so that at r = 0.1 bands of faces stay uncovered and the comparison
/// with brute force checks both answers.
pub fn workload(faces: usize, poses: usize) -> (TriMesh, Trajectory) {
    let n = ((faces as f64 / 2.0).sqrt().ceil() as usize).max(1);
    let wave =
        |p: &Point3<f64>| Point3::new(p.x, p.y, 0.15 * (2.0 * p.x).sin() * (3.0 * p.y).cos());
    let mesh = grid_plane(2.0, 2.0, n, n).map_vertices(wave);
    let rows = 8;
    let per_row = (poses / rows).max(2);
    let mut pts = Vec::with_capacity(rows * per_row);
    let mut strokes = Vec::with_capacity(rows * per_row);
    for r in 0..rows {
        let y = -0.875 + 0.25 * r as f64;
        for i in 0..per_row {
            let s = -1.0 + 2.0 * i as f64 / (per_row - 1) as f64;
            let x = if r % 2 == 0 { s } else { -s };
            pts.push(wave(&Point3::new(x, y, 0.0)));
            strokes.push(r as u32);
        }
    }
    (
        mesh,
        Trajectory::new(pts, None, strokes).expect("finite raster"),
    )
}

fn median(mut v: Vec<Duration>) -> f64 {
    v.sort();
    v[v.len() / 2].as_secs_f64()
}

/// Runs the benchmark.
pub fn run(options: &CoverageBenchOptions) -> CoverageBenchReport {
    let (mesh, path) = workload(options.faces, options.poses);
    let centroids = mesh.face_centroids();
    let segments = painting_segments(&path, StrokeJoin::AcrossStrokes);
    let (mut builds, mut queries) = (Vec::new(), Vec::new());
    let mut flags = Vec::new();
    for _ in 0..options.repeats.max(1) {
        let t0 = Instant::now();
        let grid = coverage_grid(centroids.clone(), options.radius);
        let t1 = Instant::now();
        flags = covered_points(&grid, &segments, options.radius);
        builds.push(t1 - t0);
        queries.push(t1.elapsed());
    }
    let (grid_build_s, grid_query_s) = (median(builds), median(queries));
    let grid_total_s = grid_build_s + grid_query_s;
    let (brute_force_s, agree) = if options.brute_force {
        let t = Instant::now();
        let brute = covered_points_brute_force(&centroids, &segments, options.radius);
        (Some(t.elapsed().as_secs_f64()), Some(brute == flags))
    } else {
        (None, None)
    };
    CoverageBenchReport {
        faces: mesh.num_faces(),
        poses: path.len(),
        segments: segments.len(),
        grid_build_s,
        grid_query_s,
        grid_total_s,
        brute_force_s,
        speedup: brute_force_s.map(|b| b / grid_total_s),
        agree,
        covered_share: flags.iter().filter(|&&c| c).count() as f64 / flags.len() as f64,
    }
}
