//! The paper's surface coverage: a face is covered when its centroid lies within the spray radius
//! of a segment between consecutive poses. Overlap coverage counts faces; area coverage weights
//! them by area.

use nalgebra::Point3;
use serde::Serialize;

use crate::geometry::PointGrid;
use crate::geometry::point_grid::distance_to_segment;
use crate::trajectory::{StrokeJoin, Trajectory};

/// Coverage of one path on one mesh.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Coverage {
    /// Share of faces covered, in [0, 1].
    pub overlap: f64,
    /// Share of the surface area covered, in [0, 1].
    pub area: f64,
    /// Faces covered.
    pub covered_faces: usize,
}

/// The segments that paint under `join`. A stroke of a single pose (no segment) paints as a point,
/// which is what a gun held still would do.
pub fn painting_segments(path: &Trajectory, join: StrokeJoin) -> Vec<(Point3<f64>, Point3<f64>)> {
    let p = path.points();
    let mut segments: Vec<_> = path.segments(join).map(|(a, b)| (p[a], p[b])).collect();
    let lone = |r: &std::ops::Range<usize>| {
        r.len() == 1 && (join == StrokeJoin::WithinStrokes || path.len() == 1)
    };
    segments.extend(
        path.strokes()
            .iter()
            .filter(|r| lone(r))
            .map(|r| (p[r.start], p[r.start])),
    );
    segments
}

/// Grid cell edge per spray radius: small enough that many cells fall wholly inside a capsule,
/// large enough that the cells stay few (measured with `covsim bench coverage`).
const CELL_PER_RADIUS: f64 = 1.0 / 3.0;

/// A grid over face centroids sized for coverage queries at `radius`.
pub fn coverage_grid(centroids: Vec<Point3<f64>>, radius: f64) -> PointGrid {
    PointGrid::new(centroids, CELL_PER_RADIUS * radius)
}

/// Which points of `grid` lie within `radius` of any segment.
///
/// Consecutive segments overlap heavily, so each cell keeps a count of its points not yet
/// covered: a cell once covered is skipped, and a cell wholly inside the capsule is covered
/// without testing its points.
pub fn covered_points(
    grid: &PointGrid,
    segments: &[(Point3<f64>, Point3<f64>)],
    radius: f64,
) -> Vec<bool> {
    let points = grid.points();
    let mut covered = vec![false; points.len()];
    let mut uncovered: Vec<u32> = (0..grid.num_cells())
        .map(|c| grid.points_in_cell(c).len() as u32)
        .collect();
    for (a, b) in segments {
        grid.for_each_cell_near_segment(a, b, radius, |cell, inside| {
            if uncovered[cell] == 0 {
                return;
            }
            for &i in grid.points_in_cell(cell) {
                let i = i as usize;
                if !covered[i] && (inside || distance_to_segment(&points[i], a, b) <= radius) {
                    covered[i] = true;
                    uncovered[cell] -= 1;
                }
            }
        });
    }
    covered
}

/// The same by comparing every point with every segment: the reference for tests and benchmarks.
pub fn covered_points_brute_force(
    points: &[Point3<f64>],
    segments: &[(Point3<f64>, Point3<f64>)],
    radius: f64,
) -> Vec<bool> {
    points
        .iter()
        .map(|c| {
            segments
                .iter()
                .any(|(a, b)| distance_to_segment(c, a, b) <= radius)
        })
        .collect()
}

/// Overlap and area coverage from per-face flags and areas.
pub fn coverage_from_flags(covered: &[bool], areas: &[f64]) -> Coverage {
    let covered_faces = covered.iter().filter(|&&c| c).count();
    let total_area: f64 = areas.iter().sum();
    let covered_area: f64 = covered
        .iter()
        .zip(areas)
        .filter(|(c, _)| **c)
        .map(|(_, a)| a)
        .sum();
    Coverage {
        overlap: covered_faces as f64 / covered.len() as f64,
        area: covered_area / total_area,
        covered_faces,
    }
}

/// Coverage of `path` on the faces whose centroids `grid` holds (with `areas`), at `radius`.
pub fn coverage(
    grid: &PointGrid,
    areas: &[f64],
    path: &Trajectory,
    radius: f64,
    join: StrokeJoin,
) -> Coverage {
    let covered = covered_points(grid, &painting_segments(path, join), radius);
    coverage_from_flags(&covered, areas)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;

    /// A boustrophedon over the plane z = 0: `rows` passes along x at spacing `spacing`, poses
    /// every 0.01, one stroke per pass.
    fn raster(rows: usize, spacing: f64, x_half: f64) -> Trajectory {
        let mut pts = Vec::new();
        let mut strokes = Vec::new();
        let n = (2.0 * x_half / 0.01).round() as usize;
        for r in 0..rows {
            let y = (r as f64 - (rows - 1) as f64 / 2.0) * spacing;
            for i in 0..=n {
                let x = -x_half + 0.01 * i as f64;
                pts.push(Point3::new(if r % 2 == 0 { x } else { -x }, y, 0.0));
                strokes.push(r as u32);
            }
        }
        Trajectory::new(pts, None, strokes).unwrap()
    }

    #[test]
    fn raster_covers_the_plane_exactly_when_the_radius_exceeds_half_the_spacing() {
        // A 1 × 1 plane of 200 × 200 cells; 5 passes at 0.2 spacing reach y = ±0.4, and the
        // plane's edge is at ±0.5, so the outer passes also need r ≥ 0.1 to reach the edge.
        let plane = grid_plane(1.0, 1.0, 200, 200);
        let grid = PointGrid::new(plane.face_centroids(), 0.05);
        let areas = plane.face_areas();
        let path = raster(5, 0.2, 0.5);
        let full = coverage(&grid, &areas, &path, 0.101, StrokeJoin::WithinStrokes);
        assert_eq!(full.overlap, 1.0);
        assert!((full.area - 1.0).abs() < 1e-12);
        // Below half the spacing, bands of width 2r around 5 lines remain: covered share of y
        // is 5 · 2r = 0.8 for r = 0.08 (the bands do not overlap and stay inside the plane).
        let partial = coverage(&grid, &areas, &path, 0.08, StrokeJoin::WithinStrokes);
        assert!(
            (partial.area - 0.8).abs() < 0.01,
            "area coverage {}",
            partial.area
        );
        assert!(partial.overlap < 1.0);
    }

    #[test]
    fn joining_strokes_adds_the_turn_segments() {
        // Two passes at y = ±0.3 with r = 0.1 leave y ∈ (−0.2, 0.2) bare, except where the
        // joining segment at the pass ends (x = ±0.5) sweeps across it.
        let plane = grid_plane(1.0, 1.0, 100, 100);
        let grid = PointGrid::new(plane.face_centroids(), 0.05);
        let areas = plane.face_areas();
        let path = raster(2, 0.6, 0.5);
        let within = coverage(&grid, &areas, &path, 0.1, StrokeJoin::WithinStrokes);
        let across = coverage(&grid, &areas, &path, 0.1, StrokeJoin::AcrossStrokes);
        assert!(across.covered_faces > within.covered_faces);
    }

    #[test]
    fn grid_agrees_with_brute_force() {
        let plane = grid_plane(2.0, 1.0, 60, 30)
            .map_vertices(|p| Point3::new(p.x, p.y, 0.3 * (3.0 * p.x).sin()));
        let centroids = plane.face_centroids();
        let path = raster(4, 0.27, 1.1).map_points(|p| Point3::new(p.x, p.y, 0.2 * p.x));
        for join in [StrokeJoin::WithinStrokes, StrokeJoin::AcrossStrokes] {
            let segs = painting_segments(&path, join);
            let fast = covered_points(&PointGrid::new(centroids.clone(), 0.1), &segs, 0.1);
            assert_eq!(fast, covered_points_brute_force(&centroids, &segs, 0.1));
        }
    }
}
