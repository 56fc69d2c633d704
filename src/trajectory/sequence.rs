//! The order in which a path's strokes are painted: the film does not depend on it, the cycle
//! time does (each move between strokes is a retreat, a transition and an approach, or a hop).

use nalgebra::Point3;

use super::Trajectory;

/// The nozzle's travel between strokes: from each stroke's last nozzle position to the next
/// stroke's first, summed, in the path's unit.
pub fn travel_between_strokes(path: &Trajectory, standoff: f64) -> f64 {
    let strokes = path.strokes();
    let ends = nozzle_ends(path, standoff, &strokes);
    (1..strokes.len()).map(|k| (ends[k].0 - ends[k - 1].1).norm()).sum()
}

/// The path with its strokes reordered by cheapest insertion on the nozzle's travel between
/// them (nozzle = deposit point − `standoff` · spray direction, in the path's unit; the deposit
/// points alone would put the two faces of a thin part next to each other): the first stroke
/// stays first, each later one is placed, in path order, where it adds the least travel. Each
/// stroke keeps its poses and direction; strokes are renumbered from 0. The path is returned as
/// it is unless the new order travels less ([`travel_between_strokes`]).
pub fn sequence_strokes(path: &Trajectory, standoff: f64) -> Trajectory {
    let strokes = path.strokes();
    if strokes.len() < 3 {
        return path.clone();
    }
    let ends = nozzle_ends(path, standoff, &strokes);
    let travel = |a: usize, b: usize| (ends[b].0 - ends[a].1).norm();
    let mut order = vec![0];
    for s in 1..strokes.len() {
        let added = |at: usize| {
            let before = order[at - 1];
            match order.get(at) {
                Some(&after) => travel(before, s) + travel(s, after) - travel(before, after),
                None => travel(before, s),
            }
        };
        let at = (1..=order.len())
            .min_by(|&a, &b| added(a).total_cmp(&added(b)))
            .expect("the first stroke is placed");
        order.insert(at, s);
    }
    let total = |order: &[usize]| order.windows(2).map(|w| travel(w[0], w[1])).sum::<f64>();
    let identity: Vec<usize> = (0..strokes.len()).collect();
    if total(&order) >= total(&identity) {
        return path.clone();
    }
    let poses: Vec<usize> = order.iter().flat_map(|&k| strokes[k].clone()).collect();
    let ids: Vec<u32> = order
        .iter()
        .enumerate()
        .flat_map(|(n, &k)| std::iter::repeat_n(n as u32, strokes[k].len()))
        .collect();
    let points = poses.iter().map(|&i| path.points()[i]).collect();
    let directions = path
        .directions()
        .map(|d| poses.iter().map(|&i| d[i].into_inner()).collect());
    Trajectory::new(points, directions, ids).expect("the same poses, reordered")
}

/// Each stroke's first and last nozzle positions.
fn nozzle_ends(path: &Trajectory, standoff: f64, strokes: &[std::ops::Range<usize>]) -> Vec<(Point3<f64>, Point3<f64>)> {
    let nozzle = |i: usize| match path.directions() {
        Some(d) => path.points()[i] - d[i].into_inner() * standoff,
        None => path.points()[i],
    };
    strokes.iter().map(|r| (nozzle(r.start), nozzle(r.end - 1))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// Two-pose strokes along x at the given starts, sprayed along −z, in this order.
    fn strokes_at(starts: &[f64]) -> Trajectory {
        let points: Vec<Point3<f64>> = starts.iter().flat_map(|&x| [Point3::new(x, 0.0, 0.0), Point3::new(x + 0.5, 0.0, 0.0)]).collect();
        let n = points.len();
        let ids = (0..n as u32).map(|i| i / 2).collect();
        Trajectory::new(points, Some(vec![-Vector3::z(); n]), ids).unwrap()
    }

    #[test]
    fn strokes_painted_out_of_order_are_put_back_in_order_along_the_line() {
        let path = strokes_at(&[0.0, 3.0, 1.0, 2.0]);
        let sequenced = sequence_strokes(&path, 0.2);
        let xs: Vec<f64> = sequenced.strokes().iter().map(|r| sequenced.points()[r.start].x).collect();
        assert_eq!(xs, vec![0.0, 1.0, 2.0, 3.0]);
        // 0.5 between each stroke's end and the next's start, three times; before, 2.5 + 2.5 + 0.5.
        assert!((travel_between_strokes(&sequenced, 0.2) - 1.5).abs() < 1e-12);
        assert!((travel_between_strokes(&path, 0.2) - 5.5).abs() < 1e-12);
        assert_eq!(sequenced.len(), path.len());
        assert_eq!(sequenced.stroke_ids(), &[0, 0, 1, 1, 2, 2, 3, 3]);
    }

    #[test]
    fn a_path_in_its_shortest_order_is_returned_unchanged() {
        let path = strokes_at(&[0.0, 1.0, 2.0, 3.0]);
        assert_eq!(sequence_strokes(&path, 0.2), path);
    }

    /// The two faces of a thin plate (0.02 thick), painted from either side at a standoff of 1:
    /// a stroke on the far face starts next to the end of one on the near face by its deposit
    /// points, but its nozzle is 2.02 away, on the other side, so the two near-face strokes stay
    /// together; by the deposit points alone (standoff 0) the far one would go between them.
    #[test]
    fn strokes_are_ordered_by_where_the_nozzle_is_not_by_where_the_paint_lands() {
        let point = |x: f64, z: f64| Point3::new(x, 0.0, z);
        // Near face (sprayed along −z from above), near again, far face (along +z from below).
        let points = vec![point(0.0, 0.01), point(0.5, 0.01), point(1.0, 0.01), point(1.5, 0.01), point(0.5, -0.01), point(0.0, -0.01)];
        let dirs = vec![-Vector3::z(), -Vector3::z(), -Vector3::z(), -Vector3::z(), Vector3::z(), Vector3::z()];
        let path = Trajectory::new(points, Some(dirs), vec![0, 0, 1, 1, 2, 2]).unwrap();
        assert_eq!(sequence_strokes(&path, 1.0), path);
        let by_deposit = sequence_strokes(&path, 0.0);
        let faces: Vec<f64> = by_deposit.strokes().iter().map(|r| by_deposit.points()[r.start].z).collect();
        assert_eq!(faces, vec![0.01, -0.01, 0.01]);
    }
}
