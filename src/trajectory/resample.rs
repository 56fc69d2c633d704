//! Equal arc-length resampling within strokes.

use nalgebra::{Point3, Unit, Vector3};

use super::Trajectory;
use crate::limits::{MAX_PATH_POSES, ResourceLimit};

/// Resamples every stroke to equally spaced points along its polyline, as close to `spacing` as
/// an integer number of intervals allows (so both ends are kept). Directions are interpolated
/// linearly and renormalised. A stroke shorter than half the spacing keeps only its first pose.
///
/// `spacing` is in the trajectory's unit and must be positive.
pub fn resample_equal_arc_length(path: &Trajectory, spacing: f64) -> Trajectory {
    try_resample_equal_arc_length(path, spacing, "spacing")
        .expect("a spacing the caller chose for paths of its own scale")
}

/// The number of poses resampling `path` at `spacing` gives, computed without resampling.
pub fn resampled_poses(path: &Trajectory, spacing: f64) -> f64 {
    let pts = path.points();
    path.strokes()
        .iter()
        .map(|r| {
            let total: f64 = (r.start + 1..r.end).map(|i| (pts[i] - pts[i - 1]).norm()).sum();
            (total / spacing).round() + 1.0
        })
        .sum()
}

/// [`resample_equal_arc_length`] of user input: a spacing that is not positive, or one that
/// would give more than [`MAX_PATH_POSES`] poses, is an error naming `setting`.
pub fn try_resample_equal_arc_length(path: &Trajectory, spacing: f64, setting: &str) -> Result<Trajectory, ResourceLimit> {
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(ResourceLimit {
            setting: setting.to_string(),
            what: "poses",
            needed: f64::INFINITY,
            limit: MAX_PATH_POSES,
            hint: format!(" (the spacing must be positive and finite, got {spacing})"),
        });
    }
    ResourceLimit::check(
        setting,
        "poses",
        resampled_poses(path, spacing),
        MAX_PATH_POSES,
        "a spacing far below the path's scale, or poses far apart",
    )?;
    Ok(resample_unchecked(path, spacing))
}

fn resample_unchecked(path: &Trajectory, spacing: f64) -> Trajectory {
    let pts = path.points();
    let dirs = path.directions();
    let mut points = Vec::new();
    let mut directions = dirs.map(|_| Vec::new());
    let mut strokes = Vec::new();
    for range in path.strokes() {
        let stroke = path.stroke_ids()[range.start];
        let mut arc = vec![0.0];
        for i in range.start + 1..range.end {
            arc.push(arc.last().unwrap() + (pts[i] - pts[i - 1]).norm());
        }
        let total = *arc.last().unwrap();
        let intervals = (total / spacing).round() as usize;
        let mut k = 0; // segment index within the stroke
        for j in 0..=intervals {
            let s = if intervals == 0 {
                0.0
            } else {
                total * j as f64 / intervals as f64
            };
            while k + 2 < arc.len() && arc[k + 1] < s {
                k += 1;
            }
            let (i0, i1) = (range.start + k, (range.start + k + 1).min(range.end - 1));
            let len = arc.get(k + 1).map_or(0.0, |a1| a1 - arc[k]);
            let t = if len > 0.0 {
                ((s - arc[k]) / len).clamp(0.0, 1.0)
            } else {
                0.0
            };
            points.push(Point3::from(pts[i0].coords.lerp(&pts[i1].coords, t)));
            if let (Some(out), Some(d)) = (directions.as_mut(), dirs) {
                out.push(interpolate_direction(&d[i0], &d[i1], t));
            }
            strokes.push(stroke);
        }
    }
    Trajectory::new(points, directions, strokes)
        .expect("interpolating a valid trajectory yields a valid trajectory")
}

/// Normalised linear interpolation; for (nearly) opposite directions, the nearer end.
fn interpolate_direction(a: &Unit<Vector3<f64>>, b: &Unit<Vector3<f64>>, t: f64) -> Vector3<f64> {
    let v = a.into_inner().lerp(&b.into_inner(), t);
    if v.norm() > 1e-9 {
        v
    } else if t < 0.5 {
        a.into_inner()
    } else {
        b.into_inner()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::StrokeJoin;

    #[test]
    fn resampled_points_are_equally_spaced_on_the_polyline() {
        // An L-shaped stroke of length 3 (2 along x, then 1 along y), sampled unevenly, and a
        // second stroke of length 1.
        let pts = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.3, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
            Point3::new(2.0, 1.0, 0.0),
            Point3::new(5.0, 0.0, 0.0),
            Point3::new(6.0, 0.0, 0.0),
        ];
        let dirs = vec![-Vector3::z(); 6];
        let t = Trajectory::new(pts, Some(dirs), vec![0, 0, 0, 0, 1, 1]).unwrap();
        let r = resample_equal_arc_length(&t, 0.25);
        assert_eq!(r.strokes().len(), 2);
        assert_eq!(r.strokes()[0].len(), 13, "3 / 0.25 = 12 intervals");
        assert_eq!(r.strokes()[1].len(), 5);
        for (a, b) in r.segments(StrokeJoin::WithinStrokes) {
            let d = (r.points()[b] - r.points()[a]).norm();
            // The corner falls on a sample (s = 2), so every chord equals the arc step.
            assert!((d - 0.25).abs() < 1e-12, "segment {a}: {d}");
        }
        assert!((r.points()[8] - Point3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(r.points()[12], Point3::new(2.0, 1.0, 0.0), "end kept");
        assert!((r.length(StrokeJoin::WithinStrokes) - 4.0).abs() < 1e-12);
        assert!(
            r.directions()
                .unwrap()
                .iter()
                .all(|d| (d.z + 1.0).abs() < 1e-12)
        );
    }
}
