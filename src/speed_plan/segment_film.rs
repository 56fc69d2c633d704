//! The film each stroke segment of a path lays at the scene's stroke speed and the gun's flow:
//! the columns of the linear map from the segments' doses (inverse speed × flow) to the film,
//! predicted from the planned poses or measured from an executed program.

use std::ops::Range;

use nalgebra::{Point3, Unit, Vector3};

use crate::spray::{ConeQuadrature, PaintSurface, SprayGun, SpraySample, deposit_groups};
use crate::trajectory::Trajectory;

/// One stroke segment: the move from pose `pose − 1` to `pose` within a stroke.
#[derive(Debug, Clone, PartialEq)]
pub struct StrokeSegment {
    /// The pose the segment ends at (its speed scale is that pose's).
    pub pose: usize,
    /// The segment before it in the same stroke, if any.
    pub previous: Option<usize>,
    /// Its stroke's index among the strokes that have segments (the flow is set per stroke).
    pub stroke: usize,
    /// The time the segment takes at the scene's stroke speed, s.
    pub nominal_s: f64,
    /// The film it lays at that speed: (face, µm), sorted by face.
    pub film_um: Vec<(u32, f64)>,
}

/// The stroke segments of `path` in path order, their time at `stroke_speed_m_s`, no film yet;
/// and the pose ranges of the strokes they belong to (strokes of one pose have none).
pub fn stroke_segments(path: &Trajectory, stroke_speed_m_s: f64) -> (Vec<StrokeSegment>, Vec<Range<usize>>) {
    let points = path.points();
    let mut segments: Vec<StrokeSegment> = Vec::new();
    let mut strokes = Vec::new();
    for stroke in path.strokes().into_iter().filter(|s| s.len() > 1) {
        for pose in stroke.start + 1..stroke.end {
            segments.push(StrokeSegment {
                pose,
                previous: (pose > stroke.start + 1).then(|| segments.len() - 1),
                stroke: strokes.len(),
                nominal_s: (points[pose] - points[pose - 1]).norm() / stroke_speed_m_s,
                film_um: Vec::new(),
            });
        }
        strokes.push(stroke);
    }
    (segments, strokes)
}

/// What a speed plan sets: every segment's inverse speed share (1: the scene's stroke speed)
/// and every stroke's flow share (1: the gun's flow). A segment's film is its film at 1 and 1
/// times both: its dose.
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// Inverse speed share of each segment.
    pub inverse: Vec<f64>,
    /// Flow share of each stroke.
    pub flow: Vec<f64>,
}

impl Timing {
    /// The scene's speed and the gun's flow everywhere.
    pub fn nominal(segments: usize, strokes: usize) -> Self {
        Self { inverse: vec![1.0; segments], flow: vec![1.0; strokes] }
    }

    /// Segment `k`'s dose: its inverse speed × its stroke's flow.
    pub fn dose(&self, segments: &[StrokeSegment], k: usize) -> f64 {
        self.inverse[k] * self.flow[segments[k].stroke]
    }
}

/// Spray samples along every segment as planned, at most `spacing_m` apart (the nozzle
/// `gun.standoff_m` back from the deposit point along the spray axis, both interpolated
/// linearly), at the segment's nominal time, and each segment's range of them.
pub fn planned_samples(
    path: &Trajectory,
    directions: &[Unit<Vector3<f64>>],
    segments: &[StrokeSegment],
    gun: &SprayGun,
    spacing_m: f64,
) -> (Vec<SpraySample>, Vec<Range<usize>>) {
    let points = path.points();
    let nozzle = |i: usize| points[i] - directions[i].into_inner() * gun.standoff_m;
    let mut samples = Vec::new();
    let mut groups = Vec::with_capacity(segments.len());
    for segment in segments {
        let (from, to) = (segment.pose - 1, segment.pose);
        let (a, b) = (nozzle(from), nozzle(to));
        let pieces = ((points[to] - points[from]).norm() / spacing_m).ceil() as usize;
        let start = samples.len();
        for piece in 0..pieces {
            let t = (piece as f64 + 0.5) / pieces as f64;
            let axis = directions[from].into_inner() * (1.0 - t) + directions[to].into_inner() * t;
            samples.push(SpraySample {
                time_s: 0.0,
                nozzle: Point3::from(a.coords * (1.0 - t) + b.coords * t),
                // Opposite axes (a reversal within one segment) have no mean: keep the first.
                axis: Unit::try_new(axis, 1e-9).unwrap_or(directions[from]),
                duration_s: segment.nominal_s / pieces as f64,
                flow_scale: 1.0,
            });
        }
        groups.push(start..samples.len());
    }
    (samples, groups)
}

/// Each segment's range of `samples` (in time order) given the time the program reached every
/// pose: those after the segment's first pose up to its last (a stroke's first sample goes to
/// its first segment).
pub fn executed_groups(segments: &[StrokeSegment], pose_times_s: &[f64], samples: &[SpraySample]) -> Vec<Range<usize>> {
    segments
        .iter()
        .map(|s| {
            let (from, to) = (pose_times_s[s.pose - 1], pose_times_s[s.pose]);
            let start = if s.previous.is_none() {
                samples.partition_point(|x| x.time_s < from)
            } else {
                samples.partition_point(|x| x.time_s <= from)
            };
            start..samples.partition_point(|x| x.time_s <= to).max(start)
        })
        .collect()
}

/// Sets every segment's film at the scene's speed and the gun's flow from the film its
/// `groups` of `samples` lay when it runs at `timing` (film is proportional to its dose).
pub fn set_films(
    segments: &mut [StrokeSegment],
    samples: &[SpraySample],
    groups: &[Range<usize>],
    timing: &Timing,
    process: (&PaintSurface, &SprayGun, &ConeQuadrature),
) {
    let (surface, gun, quadrature) = process;
    let films = deposit_groups(surface, gun, samples, groups, quadrature);
    let doses: Vec<f64> = (0..segments.len()).map(|k| timing.dose(segments, k)).collect();
    for ((segment, film), dose) in segments.iter_mut().zip(films).zip(doses) {
        segment.film_um = film.into_iter().map(|(f, m)| (f, m * 1e6 / dose)).collect();
        segment.film_um.sort_unstable_by_key(|e| e.0);
    }
}

/// The film of `segments` run at `timing`, µm per face of a surface with `faces` faces.
pub fn film_um(segments: &[StrokeSegment], timing: &Timing, faces: usize) -> Vec<f64> {
    let mut film = vec![0.0; faces];
    for (k, segment) in segments.iter().enumerate() {
        let dose = timing.dose(segments, k);
        for &(f, t) in &segment.film_um {
            film[f as usize] += dose * t;
        }
    }
    film
}
