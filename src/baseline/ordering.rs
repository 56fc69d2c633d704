//! Heuristic ordering and stitching of unordered segments (PaintNet's post-processing, in its
//! simplest form): greedy nearest-neighbour chaining, a segment reversed when its far end is the
//! nearer one, a new stroke where the gap is long.

use nalgebra::{Point3, Vector3};

/// One pose: deposit point and spray direction.
pub type Pose = (Point3<f64>, Vector3<f64>);

/// Chains `segments` (each an ordered run of poses) into one sequence, starting from the segment
/// whose first pose is lowest in (x, y, z) order; returns the poses and their stroke ids, a new
/// stroke where consecutive poses are more than `break_distance` apart.
pub fn order_segments(segments: &[Vec<Pose>], break_distance: f64) -> (Vec<Pose>, Vec<u32>) {
    let live: Vec<usize> = (0..segments.len()).filter(|&i| !segments[i].is_empty()).collect();
    let mut visited = vec![false; segments.len()];
    let mut poses: Vec<Pose> = Vec::new();
    let mut strokes = Vec::new();
    let Some(&first) = live.iter().min_by(|&&a, &&b| {
        let (pa, pb) = (segments[a][0].0, segments[b][0].0);
        (pa.x, pa.y, pa.z).partial_cmp(&(pb.x, pb.y, pb.z)).unwrap_or(std::cmp::Ordering::Equal)
    }) else {
        return (poses, strokes);
    };
    let mut next = Some((first, false));
    let mut stroke = 0u32;
    while let Some((i, reversed)) = next {
        visited[i] = true;
        let mut run: Vec<Pose> = segments[i].clone();
        if reversed {
            run.reverse();
        }
        if let Some(last) = poses.last()
            && (run[0].0 - last.0).norm() > break_distance
        {
            stroke += 1;
        }
        for pose in run {
            poses.push(pose);
            strokes.push(stroke);
        }
        let end = poses.last().expect("a pose was just added").0;
        next = live
            .iter()
            .filter(|&&j| !visited[j])
            .flat_map(|&j| {
                let s = &segments[j];
                [
                    ((s[0].0 - end).norm_squared(), j, false),
                    ((s[s.len() - 1].0 - end).norm_squared(), j, true),
                ]
            })
            .min_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal))
            .map(|(_, j, r)| (j, r));
    }
    (poses, strokes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(points: &[[f64; 3]]) -> Vec<Pose> {
        points.iter().map(|p| (Point3::new(p[0], p[1], p[2]), Vector3::z())).collect()
    }

    #[test]
    fn shuffled_and_reversed_pieces_of_a_line_come_back_in_order_as_one_stroke() {
        // A line x = 0 … 0.7 cut in four pieces, shuffled, two reversed.
        let pieces = vec![
            seg(&[[0.5, 0.0, 0.0], [0.4, 0.0, 0.0]]),
            seg(&[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]),
            seg(&[[0.6, 0.0, 0.0], [0.7, 0.0, 0.0]]),
            seg(&[[0.3, 0.0, 0.0], [0.2, 0.0, 0.0]]),
        ];
        let (poses, strokes) = order_segments(&pieces, 0.15);
        let xs: Vec<f64> = poses.iter().map(|p| p.0.x).collect();
        assert_eq!(xs, vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]);
        assert!(strokes.iter().all(|&s| s == 0));
    }

    #[test]
    fn a_long_gap_starts_a_new_stroke_and_every_pose_is_used_once() {
        let pieces = vec![seg(&[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]), seg(&[[1.0, 0.0, 0.0], [1.1, 0.0, 0.0]]), vec![]];
        let (poses, strokes) = order_segments(&pieces, 0.15);
        assert_eq!(poses.len(), 4);
        assert_eq!(strokes, vec![0, 0, 1, 1]);
        assert!(order_segments(&[], 0.15).0.is_empty());
    }
}
