//! The trajectory: ordered spray poses, grouped in strokes.

use std::ops::Range;

use nalgebra::{Point3, Unit, Vector3};

/// What can be wrong with a trajectory's poses (the file is named by [`PathFileError`]).
///
/// [`PathFileError`]: crate::trajectory::PathFileError
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// No poses at all.
    #[error("the path has no poses")]
    Empty,
    /// A coordinate is NaN or infinite.
    #[error("pose {pose} has a non-finite coordinate")]
    NonFinitePoint {
        /// Zero-based pose index.
        pose: usize,
    },
    /// A spray direction is zero, NaN or infinite.
    #[error("pose {pose} has a zero or non-finite spray direction")]
    InvalidDirection {
        /// Zero-based pose index.
        pose: usize,
    },
    /// Per-pose arrays of different lengths.
    #[error("{what} has {got} entries for {poses} poses")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The number of points.
        poses: usize,
    },
    /// A speed scale is not a positive finite number.
    #[error("pose {pose} has speed scale {scale}, expected a positive finite share of the scene's stroke speed")]
    InvalidSpeedScale {
        /// Zero-based pose index.
        pose: usize,
        /// The value given.
        scale: f64,
    },
    /// A flow scale is not a positive finite number.
    #[error("pose {pose} has flow scale {scale}, expected a positive finite share of the gun's flow")]
    InvalidFlowScale {
        /// Zero-based pose index.
        pose: usize,
        /// The value given.
        scale: f64,
    },
    /// The flow scale changes within a stroke: a gun's flow is set while it is off, between
    /// strokes (a brush table per stroke).
    #[error("pose {pose} (counted from 0) has flow scale {scale}, but the first pose of its stroke, pose {stroke_start}, has flow scale {first}: a stroke is sprayed at one flow, set per stroke")]
    FlowChangesWithinStroke {
        /// Zero-based pose index.
        pose: usize,
        /// Its flow scale.
        scale: f64,
        /// The stroke's first pose.
        stroke_start: usize,
        /// The flow scale of the stroke's first pose.
        first: f64,
    },
    /// A metric needs more poses than the path has.
    #[error("{what} needs at least {needed} poses, the path has {got}")]
    TooFewPoses {
        /// The quantity asked for.
        what: &'static str,
        /// The minimum.
        needed: usize,
        /// What the path has.
        got: usize,
    },
}

/// Whether consecutive poses of different strokes are joined by a segment.
///
/// Within a stroke the gun sprays continuously; between strokes real programs switch it off. The
/// paper's coverage joins every pair of consecutive poses (its sequences carry no strokes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StrokeJoin {
    /// Segments only between consecutive poses of the same stroke.
    WithinStrokes,
    /// Segments between all consecutive poses, across stroke boundaries too.
    AcrossStrokes,
}

/// One pose of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// The paint deposit point.
    pub point: Point3<f64>,
    /// The unit spray direction, from the nozzle towards the deposit point, if known.
    pub direction: Option<Unit<Vector3<f64>>>,
    /// The stroke the pose belongs to.
    pub stroke: u32,
}

/// An ordered spray path: deposit points (metres, part frame unless a caller says otherwise),
/// optional unit spray directions, and a stroke id per pose.
///
/// Never empty; all coordinates finite. A stroke is a maximal run of consecutive poses with the
/// same id. A path may carry a speed scale per pose (a speed plan): the stroke segment that ends
/// at a pose runs at that share of the scene's stroke speed. It may carry a flow scale per pose,
/// the same for every pose of a stroke: the stroke is sprayed at that share of the gun's flow.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    points: Vec<Point3<f64>>,
    directions: Option<Vec<Unit<Vector3<f64>>>>,
    stroke_ids: Vec<u32>,
    speed_scales: Option<Vec<f64>>,
    flow_scales: Option<Vec<f64>>,
}

impl Trajectory {
    /// Builds a trajectory, normalising the directions and validating everything.
    pub fn new(
        points: Vec<Point3<f64>>,
        directions: Option<Vec<Vector3<f64>>>,
        stroke_ids: Vec<u32>,
    ) -> Result<Self, TrajectoryError> {
        if points.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        if let Some(pose) = points
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(TrajectoryError::NonFinitePoint { pose });
        }
        if stroke_ids.len() != points.len() {
            return Err(TrajectoryError::LengthMismatch {
                what: "stroke ids",
                got: stroke_ids.len(),
                poses: points.len(),
            });
        }
        let directions = match directions {
            None => None,
            Some(d) if d.len() != points.len() => {
                return Err(TrajectoryError::LengthMismatch {
                    what: "directions",
                    got: d.len(),
                    poses: points.len(),
                });
            }
            Some(d) => Some(
                d.into_iter()
                    .enumerate()
                    .map(|(pose, v)| {
                        let n = v.norm();
                        if n.is_finite() && n > 1e-12 {
                            Ok(Unit::new_unchecked(v / n))
                        } else {
                            Err(TrajectoryError::InvalidDirection { pose })
                        }
                    })
                    .collect::<Result<Vec<_>, _>>()?,
            ),
        };
        Ok(Self {
            points,
            directions,
            stroke_ids,
            speed_scales: None,
            flow_scales: None,
        })
    }

    /// Checks that `scales` has one entry per pose (`what` names them); the first pose whose
    /// scale is not a positive finite number, if any.
    fn first_invalid_scale(&self, scales: &[f64], what: &'static str) -> Result<Option<usize>, TrajectoryError> {
        if scales.len() != self.len() {
            return Err(TrajectoryError::LengthMismatch { what, got: scales.len(), poses: self.len() });
        }
        Ok(scales.iter().position(|v| !(v.is_finite() && *v > 0.0)))
    }

    /// The same path with a speed scale per pose (see the type's docs); `None` removes them.
    pub fn with_speed_scales(mut self, scales: Option<Vec<f64>>) -> Result<Self, TrajectoryError> {
        if let Some(s) = &scales
            && let Some(pose) = self.first_invalid_scale(s, "speed scales")?
        {
            return Err(TrajectoryError::InvalidSpeedScale { pose, scale: s[pose] });
        }
        self.speed_scales = scales;
        Ok(self)
    }

    /// The speed scale of every pose, if the path carries a speed plan.
    pub fn speed_scales(&self) -> Option<&[f64]> {
        self.speed_scales.as_deref()
    }

    /// The share of the scene's stroke speed of the segment that ends at pose `i` (1 without a
    /// speed plan).
    pub fn speed_scale(&self, i: usize) -> f64 {
        self.speed_scales.as_ref().map_or(1.0, |s| s[i])
    }

    /// The same path with a flow scale per pose, one value per stroke (see the type's docs);
    /// `None` removes them.
    pub fn with_flow_scales(mut self, scales: Option<Vec<f64>>) -> Result<Self, TrajectoryError> {
        if let Some(s) = &scales {
            if let Some(pose) = self.first_invalid_scale(s, "flow scales")? {
                return Err(TrajectoryError::InvalidFlowScale { pose, scale: s[pose] });
            }
            for stroke in self.strokes() {
                let first = s[stroke.start];
                if let Some(pose) = stroke.clone().find(|&i| s[i] != first) {
                    return Err(TrajectoryError::FlowChangesWithinStroke { pose, scale: s[pose], stroke_start: stroke.start, first });
                }
            }
        }
        self.flow_scales = scales;
        Ok(self)
    }

    /// The flow scale of every pose, if the path carries one.
    pub fn flow_scales(&self) -> Option<&[f64]> {
        self.flow_scales.as_deref()
    }

    /// The share of the gun's flow that pose `i`'s stroke is sprayed at (1 without flow scales).
    pub fn flow_scale(&self, i: usize) -> f64 {
        self.flow_scales.as_ref().map_or(1.0, |s| s[i])
    }

    /// Number of poses (at least one).
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Always false: a trajectory has at least one pose.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The deposit points.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// The unit spray directions, if the source had them.
    pub fn directions(&self) -> Option<&[Unit<Vector3<f64>>]> {
        self.directions.as_deref()
    }

    /// The stroke id of every pose.
    pub fn stroke_ids(&self) -> &[u32] {
        &self.stroke_ids
    }

    /// Pose `i`.
    pub fn pose(&self, i: usize) -> Pose {
        Pose {
            point: self.points[i],
            direction: self.directions.as_ref().map(|d| d[i]),
            stroke: self.stroke_ids[i],
        }
    }

    /// The index ranges of the strokes, in order.
    pub fn strokes(&self) -> Vec<Range<usize>> {
        let mut out = Vec::new();
        let mut start = 0;
        for i in 1..=self.len() {
            if i == self.len() || self.stroke_ids[i] != self.stroke_ids[start] {
                out.push(start..i);
                start = i;
            }
        }
        out
    }

    /// Index pairs `(i, i + 1)` of the segments between consecutive poses under `join`.
    pub fn segments(&self, join: StrokeJoin) -> impl Iterator<Item = (usize, usize)> + '_ {
        (1..self.len())
            .filter(move |&i| {
                join == StrokeJoin::AcrossStrokes || self.stroke_ids[i] == self.stroke_ids[i - 1]
            })
            .map(|i| (i - 1, i))
    }

    /// Length of the polyline through the points, under `join`, in the points' unit.
    pub fn length(&self, join: StrokeJoin) -> f64 {
        self.segments(join)
            .map(|(a, b)| (self.points[b] - self.points[a]).norm())
            .sum()
    }

    /// The poses where `keep` is true, a new stroke starting wherever poses were left out
    /// within one (strokes renumbered from 0); `None` when none is kept.
    pub fn keeping(&self, keep: impl Fn(usize) -> bool) -> Option<Self> {
        let (mut points, mut directions, mut stroke_ids, mut scales, mut flows) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut stroke, mut previous): (u32, Option<(u32, usize)>) = (0, None);
        for i in (0..self.len()).filter(|&i| keep(i)) {
            let id = self.stroke_ids[i];
            match previous {
                Some((last_id, last_i)) if last_id == id && last_i + 1 == i => {}
                Some(_) => stroke += 1,
                None => {}
            }
            previous = Some((id, i));
            points.push(self.points[i]);
            if let Some(d) = &self.directions {
                directions.push(d[i]);
            }
            if let Some(s) = &self.speed_scales {
                scales.push(s[i]);
            }
            if let Some(f) = &self.flow_scales {
                flows.push(f[i]);
            }
            stroke_ids.push(stroke);
        }
        (!points.is_empty()).then(|| Self {
            points,
            directions: self.directions.as_ref().map(|_| directions),
            stroke_ids,
            speed_scales: self.speed_scales.as_ref().map(|_| scales),
            flow_scales: self.flow_scales.as_ref().map(|_| flows),
        })
    }

    /// The same trajectory with every point mapped by `f`; directions are unchanged, which is
    /// right for translations and uniform scalings (normalisation).
    pub fn map_points(&self, f: impl Fn(&Point3<f64>) -> Point3<f64>) -> Self {
        Self {
            points: self.points.iter().map(f).collect(),
            directions: self.directions.clone(),
            stroke_ids: self.stroke_ids.clone(),
            speed_scales: self.speed_scales.clone(),
            flow_scales: self.flow_scales.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, strokes: &[u32]) -> Trajectory {
        let pts = (0..n).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        Trajectory::new(pts, None, strokes.to_vec()).unwrap()
    }

    #[test]
    fn keeping_splits_strokes_where_poses_are_left_out() {
        let t = line(7, &[4, 4, 4, 4, 9, 9, 9]);
        let kept = t.keeping(|i| i != 1 && i != 5).unwrap();
        assert_eq!(kept.points().iter().map(|p| p.x).collect::<Vec<_>>(), vec![0.0, 2.0, 3.0, 4.0, 6.0]);
        assert_eq!(kept.stroke_ids(), &[0, 1, 1, 2, 3]);
        assert!(t.keeping(|_| false).is_none());
        assert_eq!(t.keeping(|_| true).unwrap().strokes(), t.strokes());
    }

    #[test]
    fn strokes_segments_and_length() {
        let t = line(5, &[0, 0, 1, 1, 0]);
        assert_eq!(t.strokes(), vec![0..2, 2..4, 4..5]);
        assert_eq!(
            t.segments(StrokeJoin::WithinStrokes).collect::<Vec<_>>(),
            vec![(0, 1), (2, 3)]
        );
        assert_eq!(t.length(StrokeJoin::WithinStrokes), 2.0);
        assert_eq!(t.length(StrokeJoin::AcrossStrokes), 4.0);
    }

    #[test]
    fn validation() {
        assert_eq!(
            Trajectory::new(vec![], None, vec![]),
            Err(TrajectoryError::Empty)
        );
        let p = vec![Point3::origin(), Point3::new(f64::INFINITY, 0.0, 0.0)];
        assert_eq!(
            Trajectory::new(p, None, vec![0, 0]),
            Err(TrajectoryError::NonFinitePoint { pose: 1 })
        );
        let p = vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0)];
        let d = vec![Vector3::new(0.0, 0.0, 2.0), Vector3::zeros()];
        assert_eq!(
            Trajectory::new(p.clone(), Some(d), vec![0, 0]),
            Err(TrajectoryError::InvalidDirection { pose: 1 })
        );
        let t = Trajectory::new(p, Some(vec![Vector3::new(0.0, 0.0, 2.0); 2]), vec![0, 0]).unwrap();
        assert_eq!(
            t.directions().unwrap()[0].z,
            1.0,
            "directions are normalised"
        );
        assert_eq!(
            t.clone().with_speed_scales(Some(vec![1.0, 0.0])),
            Err(TrajectoryError::InvalidSpeedScale { pose: 1, scale: 0.0 })
        );
        assert!(matches!(t.clone().with_speed_scales(Some(vec![1.0])), Err(TrajectoryError::LengthMismatch { .. })));
        let planned = t.with_speed_scales(Some(vec![1.0, 1.5])).unwrap();
        assert_eq!(planned.speed_scale(1), 1.5);
        assert_eq!(planned.keeping(|i| i == 1).unwrap().speed_scales(), Some(&[1.5][..]));
    }

    #[test]
    fn flow_scales_are_positive_and_one_per_stroke() {
        let t = line(4, &[0, 0, 1, 1]);
        assert_eq!(t.flow_scale(2), 1.0, "no flow scales: the gun's flow");
        assert!(matches!(
            t.clone().with_flow_scales(Some(vec![0.5, 0.5, f64::NAN, 0.7])),
            Err(TrajectoryError::InvalidFlowScale { pose: 2, .. })
        ));
        assert_eq!(
            t.clone().with_flow_scales(Some(vec![0.5, 0.6, 0.7, 0.7])),
            Err(TrajectoryError::FlowChangesWithinStroke { pose: 1, scale: 0.6, stroke_start: 0, first: 0.5 })
        );
        let set = t.with_flow_scales(Some(vec![0.5, 0.5, 0.8, 0.8])).unwrap();
        assert_eq!(set.flow_scale(3), 0.8);
        let kept = set.keeping(|i| i != 1).unwrap();
        assert_eq!(kept.flow_scales(), Some(&[0.5, 0.8, 0.8][..]), "a split stroke keeps its flow");
    }
}
