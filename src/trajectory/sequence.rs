//! The order in which a path's strokes are painted: the film does not depend on it, the cycle
//! time does (each move between strokes is a retreat, a transition and an approach, or a hop).

use nalgebra::{Point3, Unit, Vector3};

use super::Trajectory;

/// What a turn of the spray axis between strokes costs against the nozzle's travel, m per
/// radian. A move that turns the axis swings the wrist, and the move takes far longer than its
/// nozzle distance says: on a guided window path (the shipped scene, 24 restarts), moves of
/// 0.10–0.20 m took 2.2–3.6 s with the axis turned under 10°, 8–18 s turned near 90°. Ordered
/// by distance alone (0 per radian), that path's cycle time rose from 945 to 1001 s; at 1 m per
/// radian it fell to 642 s (3 m: 715 s), and a cuboid path's from 415 to 327 s (378 s at 0).
pub const TURN_M_PER_RAD: f64 = 1.0;

/// A stroke end for the order: nozzle position and spray axis.
type NozzleEnd = (Point3<f64>, Option<Unit<Vector3<f64>>>);

/// The cost of the move between strokes from `a` to `b`, m: the nozzle's distance, plus
/// `turn_m_per_rad` times the angle the spray axis turns.
fn move_cost(a: &NozzleEnd, b: &NozzleEnd, turn_m_per_rad: f64) -> f64 {
    let turn = match (a.1, b.1) {
        (Some(x), Some(y)) => x.angle(&y),
        _ => 0.0,
    };
    (b.0 - a.0).norm() + turn_m_per_rad * turn
}

/// The cost of the moves between strokes in path order ([`sequence_strokes`]'s measure), summed, m.
pub fn move_cost_between_strokes(path: &Trajectory, standoff_m: f64, turn_m_per_rad: f64) -> f64 {
    let strokes = path.strokes();
    let ends = nozzle_ends(path, standoff_m, &strokes);
    (1..strokes.len()).map(|k| move_cost(&ends[k - 1].1, &ends[k].0, turn_m_per_rad)).sum()
}

/// The path (part frame, metres) with its strokes reordered by cheapest insertion on the moves
/// between them: the cost of a move is the nozzle's distance (nozzle = deposit point −
/// `standoff_m` · spray direction; the deposit points alone would put the two faces of a thin
/// part next to each other) plus `turn_m_per_rad` ([`TURN_M_PER_RAD`]) times the angle the
/// spray axis turns. The turntable is not modelled: strokes on faces the part turns between lie
/// apart in the part frame, or turned from each other, and the cost keeps them apart. The first stroke stays first, each later one is placed, in path order,
/// where it adds the least cost. Each stroke keeps its poses and direction; strokes are
/// renumbered from 0. The path is returned as it is unless the new order costs less
/// ([`move_cost_between_strokes`]).
pub fn sequence_strokes(path: &Trajectory, standoff_m: f64, turn_m_per_rad: f64) -> Trajectory {
    let strokes = path.strokes();
    if strokes.len() < 3 {
        return path.clone();
    }
    let ends = nozzle_ends(path, standoff_m, &strokes);
    let travel = |a: usize, b: usize| move_cost(&ends[a].1, &ends[b].0, turn_m_per_rad);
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

/// Each stroke's first and last nozzle positions and spray axes.
fn nozzle_ends(path: &Trajectory, standoff_m: f64, strokes: &[std::ops::Range<usize>]) -> Vec<(NozzleEnd, NozzleEnd)> {
    let nozzle = |i: usize| match path.directions() {
        Some(d) => (path.points()[i] - d[i].into_inner() * standoff_m, Some(d[i])),
        None => (path.points()[i], None),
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
        let sequenced = sequence_strokes(&path, 0.2, 0.0);
        let xs: Vec<f64> = sequenced.strokes().iter().map(|r| sequenced.points()[r.start].x).collect();
        assert_eq!(xs, vec![0.0, 1.0, 2.0, 3.0]);
        // 0.5 between each stroke's end and the next's start, three times; before, 2.5 + 2.5 + 0.5.
        assert!((move_cost_between_strokes(&sequenced, 0.2, 0.0) - 1.5).abs() < 1e-12);
        assert!((move_cost_between_strokes(&path, 0.2, 0.0) - 5.5).abs() < 1e-12);
        assert_eq!(sequenced.len(), path.len());
        assert_eq!(sequenced.stroke_ids(), &[0, 0, 1, 1, 2, 2, 3, 3]);
    }

    #[test]
    fn a_path_in_its_shortest_order_is_returned_unchanged() {
        let path = strokes_at(&[0.0, 1.0, 2.0, 3.0]);
        assert_eq!(sequence_strokes(&path, 0.2, 0.0), path);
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
        assert_eq!(sequence_strokes(&path, 1.0, 0.0), path);
        let by_deposit = sequence_strokes(&path, 0.0, 0.0);
        let faces: Vec<f64> = by_deposit.strokes().iter().map(|r| by_deposit.points()[r.start].z).collect();
        assert_eq!(faces, vec![0.01, -0.01, 0.01]);
    }

    /// Three strokes along x sprayed down, the middle one sprayed sideways: by distance the
    /// sideways one stays between the others; with its turn of 90° costing as much as 1 m of
    /// travel per radian, it goes last.
    #[test]
    fn a_turn_of_the_spray_axis_counts_as_travel() {
        let down = -Vector3::z();
        let side = Vector3::x();
        let points = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.5, 0.0, 0.0), Point3::new(0.6, 0.0, 0.0), Point3::new(0.7, 0.0, 0.0), Point3::new(0.8, 0.0, 0.0), Point3::new(1.3, 0.0, 0.0)];
        let dirs = vec![down, down, side, side, down, down];
        let path = Trajectory::new(points, Some(dirs), vec![0, 0, 1, 1, 2, 2]).unwrap();
        assert_eq!(sequence_strokes(&path, 0.0, 0.0), path);
        let turned = sequence_strokes(&path, 0.0, 1.0);
        let axes: Vec<f64> = turned.strokes().iter().map(|r| turned.directions().unwrap()[r.start].x).collect();
        assert_eq!(axes, vec![0.0, 0.0, 1.0]);
        let half_pi = std::f64::consts::FRAC_PI_2;
        assert!((move_cost_between_strokes(&path, 0.0, 1.0) - (0.2 + 2.0 * half_pi)).abs() < 1e-12);
    }
}
