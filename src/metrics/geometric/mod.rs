//! The paper's geometric metrics of a path on a part, in normalised space: point-wise Chamfer
//! distance to a reference, overlap and area coverage, jerk, plus path length and counts.

mod chamfer;
mod coverage;
mod jerk;
mod surface;

use serde::Serialize;

pub use chamfer::{ChamferDistance, chamfer_distance};
pub use coverage::{
    Coverage, coverage, coverage_from_flags, coverage_grid, covered_points,
    covered_points_brute_force, painting_segments,
};
pub use jerk::{jerk, jerk_within_strokes};
pub use surface::{SurfaceFidelity, surface_fidelity};

use crate::geometry::{Normalization, TriMesh};
use crate::trajectory::{StrokeJoin, Trajectory, TrajectoryError};

/// Options of [`geometric_metrics`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometricOptions {
    /// Spray radius for coverage, normalised units (the authors' 0.1).
    pub spray_radius: f64,
}

impl Default for GeometricOptions {
    fn default() -> Self {
        Self { spray_radius: 0.1 }
    }
}

/// Coverage with and without segments across strokes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CoverageBothWays {
    /// Segments only inside strokes (the gun off between strokes).
    pub within_strokes: Coverage,
    /// Segments between all consecutive poses (the paper's protocol: its sequences have no strokes).
    pub across_strokes: Coverage,
}

/// Path length in normalised units and in metres, within strokes and across them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PathLength {
    /// Sum of segments inside strokes, normalised.
    pub within_strokes: f64,
    /// Sum of all segments, normalised.
    pub across_strokes: f64,
    /// Sum of segments inside strokes, metres.
    pub within_strokes_m: f64,
    /// Sum of all segments, metres.
    pub across_strokes_m: f64,
}

/// The paper's jerk and the same mean inside strokes only.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Jerk {
    /// The paper's definition over the whole sequence, normalised units.
    pub paper: f64,
    /// Third differences inside strokes only; `None` when no stroke has 4 poses.
    pub within_strokes: Option<f64>,
}

/// Everything `covsim metrics` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GeometricMetrics {
    /// The normalisation applied to mesh, path and reference.
    pub normalization: Normalization,
    /// Spray radius, normalised.
    pub spray_radius: f64,
    /// Poses in the path.
    pub poses: usize,
    /// Strokes in the path.
    pub strokes: usize,
    /// Faces of the mesh.
    pub faces: usize,
    /// Path length.
    pub length: PathLength,
    /// Coverage.
    pub coverage: CoverageBothWays,
    /// Jerk.
    pub jerk: Jerk,
    /// PCD against the reference, when one was given.
    pub pcd: Option<ChamferDistance>,
    /// Distance of the path's points from the part's surface (mm) and the share inside it.
    pub surface: SurfaceFidelity,
}

/// The paper's metrics of `path` on `mesh` (both in the part frame, metres), normalised by
/// `normalization`, against an optional `reference` path.
pub fn geometric_metrics(
    mesh: &TriMesh,
    path: &Trajectory,
    reference: Option<&Trajectory>,
    normalization: &Normalization,
    options: &GeometricOptions,
) -> Result<GeometricMetrics, TrajectoryError> {
    let norm_mesh = normalization.normalize_mesh(mesh);
    let norm_path = path.map_points(|p| normalization.to_normalized(p));
    let grid = coverage_grid(norm_mesh.face_centroids(), options.spray_radius);
    let areas = norm_mesh.face_areas();
    let r = options.spray_radius;
    let cov = |join| coverage(&grid, &areas, &norm_path, r, join);
    let length = |t: &Trajectory, join| t.length(join);
    let pcd = reference.map(|reference| {
        let norm_ref: Vec<_> = reference
            .points()
            .iter()
            .map(|p| normalization.to_normalized(p))
            .collect();
        chamfer_distance(norm_path.points(), &norm_ref)
    });
    Ok(GeometricMetrics {
        normalization: *normalization,
        spray_radius: r,
        poses: path.len(),
        strokes: path.strokes().len(),
        faces: mesh.num_faces(),
        length: PathLength {
            within_strokes: length(&norm_path, StrokeJoin::WithinStrokes),
            across_strokes: length(&norm_path, StrokeJoin::AcrossStrokes),
            within_strokes_m: length(path, StrokeJoin::WithinStrokes),
            across_strokes_m: length(path, StrokeJoin::AcrossStrokes),
        },
        coverage: CoverageBothWays {
            within_strokes: cov(StrokeJoin::WithinStrokes),
            across_strokes: cov(StrokeJoin::AcrossStrokes),
        },
        jerk: Jerk {
            paper: jerk(norm_path.points())?,
            within_strokes: jerk_within_strokes(&norm_path),
        },
        pcd,
        surface: surface_fidelity(mesh, path),
    })
}
