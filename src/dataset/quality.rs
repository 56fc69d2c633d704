//! The quality of a dataset's demonstrations: the paper's metrics of every sample's trajectory on
//! its own mesh, and whether any deposit point lies inside the part.

use serde::Serialize;

use super::Category;
use super::layout::{CategoryDir, DatasetError};
use crate::geometry::{MeshBvh, Normalization, ScaleSource};
use crate::metrics::geometric::{GeometricOptions, geometric_metrics};

/// Distance towards the nozzle at which a deposit point is tested for being inside the part, m:
/// deposit points lie on the surface, where the inside test is ambiguous.
const INSIDE_PROBE_M: f64 = 1e-3;

/// One sample's figures.
#[derive(Debug, Clone, Serialize)]
pub struct SampleQuality {
    /// The id.
    pub id: String,
    /// Faces.
    pub faces: usize,
    /// Poses.
    pub poses: usize,
    /// Strokes.
    pub strokes: usize,
    /// Overlap coverage, segments across strokes (the paper's protocol).
    pub overlap_coverage: f64,
    /// Area coverage, across strokes.
    pub area_coverage: f64,
    /// Overlap coverage, segments within strokes only.
    pub overlap_coverage_within_strokes: f64,
    /// Area coverage, within strokes only.
    pub area_coverage_within_strokes: f64,
    /// The paper's jerk.
    pub jerk: f64,
    /// Jerk within strokes.
    pub jerk_within_strokes: Option<f64>,
    /// Path length within strokes, m.
    pub length_m: f64,
    /// Deposit points inside the part (tested 1 mm towards the nozzle).
    pub deposit_points_inside: usize,
}

/// Measures sample `id` of `category_dir`, normalised by the category's scale when the folder is
/// named after a category, else by the part's own radius.
pub fn sample_quality(
    category_dir: &CategoryDir,
    id: &str,
    spray_radius: f64,
) -> Result<SampleQuality, DatasetError> {
    let sample = category_dir.load(id)?;
    let source = Category::from_name(&category_dir.name)
        .map_or(ScaleSource::PartRadius, ScaleSource::Category);
    let norm = Normalization::of_mesh(&sample.mesh, source);
    let m = geometric_metrics(
        &sample.mesh,
        &sample.trajectory,
        None,
        &norm,
        &GeometricOptions { spray_radius },
    )
    .map_err(|source| crate::trajectory::PathFileError::Invalid {
        path: category_dir.trajectory_path(id),
        source,
    })?;
    let bvh = MeshBvh::new(&sample.mesh);
    let t = &sample.trajectory;
    let deposit_points_inside = (0..t.len())
        .filter(|&i| {
            let pose = t.pose(i);
            let probe = match pose.direction {
                Some(d) => pose.point - d.into_inner() * INSIDE_PROBE_M,
                None => pose.point,
            };
            bvh.contains(&probe)
        })
        .count();
    Ok(SampleQuality {
        id: id.to_string(),
        faces: m.faces,
        poses: m.poses,
        strokes: m.strokes,
        overlap_coverage: m.coverage.across_strokes.overlap,
        area_coverage: m.coverage.across_strokes.area,
        overlap_coverage_within_strokes: m.coverage.within_strokes.overlap,
        area_coverage_within_strokes: m.coverage.within_strokes.area,
        jerk: m.jerk.paper,
        jerk_within_strokes: m.jerk.within_strokes,
        length_m: m.length.within_strokes_m,
        deposit_points_inside,
    })
}

/// Per-category aggregate of [`SampleQuality`].
#[derive(Debug, Clone, Serialize)]
pub struct CategoryQuality {
    /// Folder name.
    pub category: String,
    /// Samples measured.
    pub parts: usize,
    /// Mean and minimum overlap coverage (across strokes).
    pub overlap_mean: f64,
    /// Minimum overlap coverage.
    pub overlap_min: f64,
    /// Mean area coverage (across strokes).
    pub area_mean: f64,
    /// Minimum area coverage.
    pub area_min: f64,
    /// Mean overlap coverage within strokes.
    pub overlap_within_mean: f64,
    /// Mean of the paper's jerk.
    pub jerk_mean: f64,
    /// Mean jerk within strokes.
    pub jerk_within_mean: f64,
    /// Mean poses.
    pub poses_mean: f64,
    /// Most poses.
    pub poses_max: usize,
    /// Mean strokes.
    pub strokes_mean: f64,
    /// Most strokes.
    pub strokes_max: usize,
    /// Samples with a deposit point inside the part.
    pub parts_with_inside_points: usize,
}

/// Aggregates samples of one category.
pub fn aggregate(category: &str, samples: &[SampleQuality]) -> CategoryQuality {
    let n = samples.len().max(1) as f64;
    let mean = |f: &dyn Fn(&SampleQuality) -> f64| samples.iter().map(f).sum::<f64>() / n;
    let min =
        |f: &dyn Fn(&SampleQuality) -> f64| samples.iter().map(f).fold(f64::INFINITY, f64::min);
    CategoryQuality {
        category: category.to_string(),
        parts: samples.len(),
        overlap_mean: mean(&|s| s.overlap_coverage),
        overlap_min: min(&|s| s.overlap_coverage),
        area_mean: mean(&|s| s.area_coverage),
        area_min: min(&|s| s.area_coverage),
        overlap_within_mean: mean(&|s| s.overlap_coverage_within_strokes),
        jerk_mean: mean(&|s| s.jerk),
        jerk_within_mean: mean(&|s| s.jerk_within_strokes.unwrap_or(0.0)),
        poses_mean: mean(&|s| s.poses as f64),
        poses_max: samples.iter().map(|s| s.poses).max().unwrap_or(0),
        strokes_mean: mean(&|s| s.strokes as f64),
        strokes_max: samples.iter().map(|s| s.strokes).max().unwrap_or(0),
        parts_with_inside_points: samples
            .iter()
            .filter(|s| s.deposit_points_inside > 0)
            .count(),
    }
}
