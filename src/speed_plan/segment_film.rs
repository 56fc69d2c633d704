//! The film each stroke segment of a path lays at the scene's stroke speed: the columns of the
//! linear map from the segments' inverse speeds to the film.

use nalgebra::{Point3, Unit, Vector3};

use crate::spray::{ConeQuadrature, PaintSurface, SprayGun, SpraySample, deposit_each};
use crate::trajectory::Trajectory;

/// One stroke segment: the move from pose `pose − 1` to `pose` within a stroke.
#[derive(Debug, Clone, PartialEq)]
pub struct StrokeSegment {
    /// The pose the segment ends at (its speed scale is that pose's).
    pub pose: usize,
    /// The segment before it in the same stroke, if any.
    pub previous: Option<usize>,
    /// The time the segment takes at the scene's stroke speed, s.
    pub nominal_s: f64,
    /// The film it lays at that speed: (face, µm), sorted by face.
    pub film_um: Vec<(u32, f64)>,
}

/// The stroke segments of `path` and their film at `stroke_speed_m_s`, from spray samples at
/// most `spacing_m` apart along each segment (the nozzle `gun.standoff_m` back from the deposit
/// point along the spray axis, both interpolated linearly). `path` must have directions.
pub fn stroke_segments(
    path: &Trajectory,
    directions: &[Unit<Vector3<f64>>],
    surface: &PaintSurface,
    gun: &SprayGun,
    quadrature: &ConeQuadrature,
    stroke_speed_m_s: f64,
    spacing_m: f64,
) -> Vec<StrokeSegment> {
    let points = path.points();
    let nozzle = |i: usize| points[i] - directions[i].into_inner() * gun.standoff_m;
    let mut segments = Vec::new();
    let mut samples = Vec::new();
    // Which segment each sample belongs to.
    let mut owner = Vec::new();
    for stroke in path.strokes() {
        for pose in stroke.start + 1..stroke.end {
            let previous = (pose > stroke.start + 1).then(|| segments.len() - 1);
            let (a, b) = (nozzle(pose - 1), nozzle(pose));
            let length_m = (points[pose] - points[pose - 1]).norm();
            let nominal_s = length_m / stroke_speed_m_s;
            let pieces = (length_m / spacing_m).ceil() as usize;
            for piece in 0..pieces {
                let t = (piece as f64 + 0.5) / pieces as f64;
                let axis = directions[pose - 1].into_inner() * (1.0 - t) + directions[pose].into_inner() * t;
                samples.push(SpraySample {
                    time_s: 0.0,
                    nozzle: Point3::from(a.coords * (1.0 - t) + b.coords * t),
                    // Opposite axes (a reversal within one segment) have no mean: keep the first.
                    axis: Unit::try_new(axis, 1e-9).unwrap_or(directions[pose - 1]),
                    duration_s: nominal_s / pieces as f64,
                });
                owner.push(segments.len());
            }
            segments.push(StrokeSegment { pose, previous, nominal_s, film_um: Vec::new() });
        }
    }
    for (film, k) in deposit_each(surface, gun, &samples, quadrature).into_iter().zip(owner) {
        segments[k].film_um.extend(film.into_iter().map(|(f, m)| (f, m * 1e6)));
    }
    for segment in &mut segments {
        segment.film_um.sort_unstable_by_key(|e| e.0);
        segment.film_um.dedup_by(|next, kept| {
            let same = next.0 == kept.0;
            if same {
                kept.1 += next.1;
            }
            same
        });
    }
    segments
}

/// The film of `segments` run at inverse speed shares `inverse` (1: the scene's stroke speed),
/// µm per face of a surface with `faces` faces.
pub fn film_um(segments: &[StrokeSegment], inverse: &[f64], faces: usize) -> Vec<f64> {
    let mut film = vec![0.0; faces];
    for (segment, u) in segments.iter().zip(inverse) {
        for &(f, t) in &segment.film_um {
            film[f as usize] += u * t;
        }
    }
    film
}
