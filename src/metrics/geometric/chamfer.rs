//! Point-wise Chamfer distance (PCD) between a path and a reference, on their positions.

use nalgebra::Point3;
use serde::Serialize;

use crate::geometry::{PointGrid, point_bounds};

/// Both forms of the PCD, plus the two directed means they are built from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ChamferDistance {
    /// The paper's equation: Σ_p min_g ‖p−g‖² + Σ_g min_p ‖p−g‖².
    pub paper_sum: f64,
    /// The authors' release: 10⁴ × (mean_p min_g ‖p−g‖² + mean_g min_p ‖p−g‖²). The paper's
    /// tables report this one.
    pub release_1e4_mean: f64,
    /// mean_p min_g ‖p−g‖², path towards reference.
    pub mean_path_to_reference: f64,
    /// mean_g min_p ‖p−g‖², reference towards path.
    pub mean_reference_to_path: f64,
}

/// Sum of squared nearest distances from each of `from` to the set `to` (non-empty).
fn directed_sum(from: &[Point3<f64>], to: &PointGrid) -> f64 {
    from.iter()
        .map(|p| to.nearest(p).expect("non-empty target").1)
        .sum()
}

/// Grid cell for nearest-neighbour search: about one point per cell on a surface-like set.
fn nearest_cell(points: &[Point3<f64>]) -> f64 {
    let (lo, hi) = point_bounds(points);
    let diag = (hi - lo).norm();
    (diag / (points.len() as f64).sqrt()).max(1e-9)
}

/// The Chamfer distance between two non-empty point sets (in whatever space they share).
pub fn chamfer_distance(path: &[Point3<f64>], reference: &[Point3<f64>]) -> ChamferDistance {
    assert!(
        !path.is_empty() && !reference.is_empty(),
        "Chamfer distance of an empty set"
    );
    let ref_grid = PointGrid::new(reference.to_vec(), nearest_cell(reference));
    let path_grid = PointGrid::new(path.to_vec(), nearest_cell(path));
    let to_ref = directed_sum(path, &ref_grid);
    let to_path = directed_sum(reference, &path_grid);
    let mean_path_to_reference = to_ref / path.len() as f64;
    let mean_reference_to_path = to_path / reference.len() as f64;
    ChamferDistance {
        paper_sum: to_ref + to_path,
        release_1e4_mean: 1e4 * (mean_path_to_reference + mean_reference_to_path),
        mean_path_to_reference,
        mean_reference_to_path,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[[f64; 3]]) -> Vec<Point3<f64>> {
        v.iter().map(|&[x, y, z]| Point3::new(x, y, z)).collect()
    }

    #[test]
    fn zero_on_identical_and_symmetric() {
        let a = pts(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.5]]);
        assert_eq!(chamfer_distance(&a, &a).paper_sum, 0.0);
        let b = pts(&[[0.0, 0.1, 0.0], [2.0, 0.0, 0.0]]);
        let (ab, ba) = (chamfer_distance(&a, &b), chamfer_distance(&b, &a));
        assert!((ab.paper_sum - ba.paper_sum).abs() < 1e-15);
        assert!((ab.release_1e4_mean - ba.release_1e4_mean).abs() < 1e-12);
    }

    #[test]
    fn hand_computed_value() {
        // a = {0, 1} on x, b = {0, 3}: a→b nearest squared 0 and 1; b→a 0 and 4.
        let a = pts(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]);
        let b = pts(&[[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]);
        let d = chamfer_distance(&a, &b);
        assert_eq!(d.paper_sum, 5.0);
        assert_eq!(d.mean_path_to_reference, 0.5);
        assert_eq!(d.mean_reference_to_path, 2.0);
        assert_eq!(d.release_1e4_mean, 25_000.0);
    }
}
