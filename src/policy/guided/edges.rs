//! Stroke ends past the part's edges.
//!
//! The robot slows wherever a stroke starts, ends or turns back (its joints' acceleration
//! limits), and the gun is on from a stroke's first pose to its last. The expert's strokes turn
//! beyond a region's edge (`ExpertOptions::overshoot_m`), so the slow paint there passes the
//! part. The network's turns and ends often lie on the part at the edge: on the shipped cuboid
//! scene its turns at the faces' edges laid spots of twice the target, and the film at the edge
//! where a stroke ended short of it stayed thin.
//!
//! After the smoothing, per stroke (part frame, metres):
//! - **Ends.** Where a stroke's first or last pose lies within the spray footprint's radius of
//!   an edge that its direction of travel runs into (to within a spacing), the stroke is carried
//!   on, a pose a spacing apart, over the face to the edge and past it by at least the expert's
//!   overshoot (by less than a spacing more), the spray axis as
//!   at the end. Every added pose on the face must meet it at the standoff (within the repair's
//!   bound), every one past the edge must spray past the part, and the gun must keep its margin
//!   at each; otherwise the end stays as it was.
//! - **Turns.** Where a stroke turns back by more than [`MIN_TURN_DEG`] over
//!   [`TURN_WINDOW_POSES`] poses either side, and both passes end past an edge already or could
//!   be carried past it so,
//!   the turn's poses are left out and the stroke split there: the two passes end past the edge,
//!   and the robot program joins them with the gun off (a hop, or a transition).
//!
//! The added poses are the planner's, not the network's, and are counted in the repair report
//! (`edge_lead_poses`, `turns_cut`, `turn_poses_cut`).

use nalgebra::{Point3, Unit, Vector3};
use serde::Serialize;

use super::GuidedOptions;
use crate::dataset::expert::ExpertOptions;
use crate::geometry::MeshBvh;
use crate::trajectory::Trajectory;

/// A stroke turns back where its direction of travel turns by more than this over the poses
/// either side, degrees.
pub const MIN_TURN_DEG: f64 = 90.0;

/// Poses either side of a pose over which its turn is measured.
pub const TURN_WINDOW_POSES: usize = 3;

/// The added poses' spacing never falls below this, m (a stroke of repeated poses).
const MIN_SPACING_M: f64 = 0.005;

/// What [`lead_past_edges`] did to a path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct EdgeLeadReport {
    /// Poses added to carry strokes' ends past the part's edges.
    pub edge_lead_poses: usize,
    /// Turns back at or past an edge left out, each splitting its stroke in two.
    pub turns_cut: usize,
    /// Poses of those turns left out.
    pub turn_poses_cut: usize,
}

/// One stroke being rebuilt: positions and spray axes.
type Stroke = Vec<(Point3<f64>, Unit<Vector3<f64>>)>;

/// A stroke after the cuts, with the spacing of the stroke it was cut from (the one its leads
/// are tested with) and, at a cut, the lead that accepted it.
struct Piece {
    poses: Stroke,
    spacing: f64,
    start_lead: Option<Vec<Point3<f64>>>,
    end_lead: Option<Vec<Point3<f64>>>,
}

/// The part and the settings the leads are tested with.
struct EdgeTest<'a> {
    part: &'a MeshBvh,
    guided: &'a GuidedOptions,
    /// The spray footprint's radius at the standoff, m.
    footprint_m: f64,
    overshoot_m: f64,
}

impl EdgeTest<'_> {
    /// Where the spray axis from the nozzle behind `point` meets the part within twice the
    /// standoff: `Some(true)` at the standoff (within the repair's bound), `Some(false)` past
    /// the part, none elsewhere (a step, a wall in front); and whether the gun keeps its margin.
    fn pose_fits(&self, point: &Point3<f64>, axis: &Unit<Vector3<f64>>) -> Option<bool> {
        let standoff = self.guided.standoff_m;
        let nozzle = point - axis.into_inner() * standoff;
        let on_face = match self.part.cast_ray(&nozzle, axis, 2.0 * standoff) {
            None => false,
            Some(hit) if (hit.distance - standoff).abs() <= self.guided.max_repair_m => true,
            Some(_) => return None,
        };
        let gun_clear = self.guided.gun_body.is_none_or(|b| b.keeps_margin(self.part, &nozzle, axis, 1.0, self.guided.gun_margin_m));
        (gun_clear && !self.part.contains(point)).then_some(on_face)
    }

    /// The poses that carry a stroke ending at `end` (spraying along `axis`, travelling along
    /// `travel`, `spacing` apart) over the face and past its edge (module docs), nearest
    /// first: none to add where the end sprays past the part already; none at all where no
    /// edge lies within the footprint's radius, or a pose does not fit.
    fn lead(&self, end: &Point3<f64>, axis: &Unit<Vector3<f64>>, travel: &Vector3<f64>, spacing: f64) -> Option<Vec<Point3<f64>>> {
        match self.pose_fits(end, axis) {
            Some(true) => {}
            Some(false) => return Some(Vec::new()),
            None => return None,
        }
        // Along the face: the travel without its part along the spray axis.
        let along = travel - axis.into_inner() * travel.dot(axis);
        let along = along.try_normalize(1e-9)?;
        // At most half the footprint apart, so that a step cannot jump a gap in the part.
        let spacing = spacing.clamp(MIN_SPACING_M, 0.5 * self.footprint_m);
        // The first pose past the edge lies within a spacing of it, so an edge within the
        // footprint is met by the `to_edge`-th pose at the latest.
        let to_edge = (self.footprint_m / spacing).ceil() as usize;
        let past = (self.overshoot_m / spacing).ceil() as usize;
        let mut poses = Vec::new();
        let mut edge = None;
        for j in 1..=to_edge + past {
            let point = end + along * (spacing * j as f64);
            match (self.pose_fits(&point, axis), edge) {
                (Some(true), None) => {}
                (Some(false), _) => {
                    edge.get_or_insert(j);
                }
                // Back on the part past the edge, or a pose that does not fit.
                _ => return None,
            }
            if edge.is_none() && j >= to_edge {
                return None;
            }
            poses.push(point);
            // The edge lies within a spacing before the first pose past it: `past` more put
            // the last at least the overshoot beyond it.
            if edge.is_some_and(|e| j >= e + past) {
                return Some(poses);
            }
        }
        None
    }
}

/// The median step between consecutive poses of `stroke`, m.
fn median_step(stroke: &[(Point3<f64>, Unit<Vector3<f64>>)]) -> f64 {
    let mut steps: Vec<f64> = stroke.windows(2).map(|w| (w[1].0 - w[0].0).norm()).collect();
    if steps.is_empty() {
        return 0.0;
    }
    steps.sort_by(f64::total_cmp);
    steps[steps.len() / 2]
}

/// The direction of travel at the end of `stroke` (over its last few poses).
fn travel_at_end(stroke: &[(Point3<f64>, Unit<Vector3<f64>>)]) -> Vector3<f64> {
    let n = stroke.len();
    stroke[n - 1].0 - stroke[n.saturating_sub(3)].0
}

/// The direction of travel backwards out of the start of `stroke` (over its first few poses),
/// the way a lead before its first pose runs.
fn travel_at_start(stroke: &[(Point3<f64>, Unit<Vector3<f64>>)]) -> Vector3<f64> {
    stroke[0].0 - stroke[2.min(stroke.len() - 1)].0
}

/// The poses of `stroke` where it turns back (module docs), as runs of consecutive indices.
fn turns(stroke: &[(Point3<f64>, Unit<Vector3<f64>>)]) -> Vec<std::ops::Range<usize>> {
    let n = stroke.len();
    let cos_bound = MIN_TURN_DEG.to_radians().cos();
    let mut runs: Vec<std::ops::Range<usize>> = Vec::new();
    for i in 1..n.saturating_sub(1) {
        let before = stroke[i].0 - stroke[i.saturating_sub(TURN_WINDOW_POSES)].0;
        let after = stroke[(i + TURN_WINDOW_POSES).min(n - 1)].0 - stroke[i].0;
        let (b, a) = (before.norm(), after.norm());
        if b > 0.0 && a > 0.0 && before.dot(&after) / (b * a) < cos_bound {
            match runs.last_mut() {
                Some(r) if r.end == i => r.end = i + 1,
                _ => runs.push(i..i + 1),
            }
        }
    }
    runs
}

/// `path` (part frame, metres) with its strokes carried past the edges of the part whose BVH
/// is `part` and its turns back on the part cut (module docs), with what was done.
pub fn lead_past_edges(path: &Trajectory, part: &MeshBvh, guided: &GuidedOptions) -> (Trajectory, EdgeLeadReport) {
    let Some(directions) = path.directions() else {
        return (path.clone(), EdgeLeadReport::default());
    };
    let test = EdgeTest {
        part,
        guided,
        footprint_m: guided.standoff_m * guided.cone_half_angle_deg.to_radians().tan(),
        overshoot_m: ExpertOptions::default().overshoot_m,
    };
    let mut report = EdgeLeadReport::default();
    let mut pieces: Vec<Piece> = Vec::new();
    for range in path.strokes() {
        let stroke: Stroke = range.map(|i| (path.points()[i], directions[i])).collect();
        let spacing = median_step(&stroke);
        // Split at the turns whose two passes both reach past an edge; the leads that accepted
        // a cut are the ones its passes get.
        let (mut start, mut start_lead) = (0, None);
        for run in turns(&stroke) {
            let (before, after) = (&stroke[start..run.start], &stroke[run.end..]);
            if before.len() < 2 || after.len() < 2 {
                continue;
            }
            let (end, axis) = before[before.len() - 1];
            let (first, first_axis) = after[0];
            // The start's direction is read over the rest of the stroke (a piece cut again
            // later may be shorter), and that lead is the one the piece gets.
            let leads = test
                .lead(&end, &axis, &travel_at_end(before), spacing)
                .and_then(|e| test.lead(&first, &first_axis, &travel_at_start(after), spacing).map(|a| (e, a)));
            if let Some((end_lead, after_lead)) = leads {
                pieces.push(Piece { poses: before.to_vec(), spacing, start_lead: start_lead.take(), end_lead: Some(end_lead) });
                start_lead = Some(after_lead);
                report.turns_cut += 1;
                report.turn_poses_cut += run.len();
                start = run.end;
            }
        }
        pieces.push(Piece { poses: stroke[start..].to_vec(), spacing, start_lead, end_lead: None });
    }
    let mut points = Vec::with_capacity(path.len());
    let mut axes = Vec::with_capacity(path.len());
    let mut ids = Vec::with_capacity(path.len());
    for (k, piece) in pieces.into_iter().enumerate() {
        let Piece { mut poses, spacing, start_lead, end_lead } = piece;
        if poses.len() >= 2 {
            let ((first, first_axis), (end, axis)) = (poses[0], poses[poses.len() - 1]);
            let start_lead = start_lead.or_else(|| test.lead(&first, &first_axis, &travel_at_start(&poses), spacing));
            let end_lead = end_lead.or_else(|| test.lead(&end, &axis, &travel_at_end(&poses), spacing));
            if let Some(lead) = start_lead {
                report.edge_lead_poses += lead.len();
                poses.splice(0..0, lead.into_iter().rev().map(|p| (p, first_axis)));
            }
            if let Some(lead) = end_lead {
                report.edge_lead_poses += lead.len();
                poses.extend(lead.into_iter().map(|p| (p, axis)));
            }
        }
        for (p, a) in poses {
            points.push(p);
            axes.push(a.into_inner());
            ids.push(k as u32);
        }
    }
    let led = Trajectory::new(points, Some(axes), ids).expect("the path's own poses and finite leads");
    (led, report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;

    /// A plane z = 0 of 1 m × 1 m (|x|, |y| ≤ 0.5), sprayed straight down from 0.25 m.
    fn plane() -> MeshBvh {
        MeshBvh::new(&grid_plane(1.0, 1.0, 10, 10))
    }

    fn stroke(points: &[[f64; 2]]) -> Trajectory {
        let p: Vec<Point3<f64>> = points.iter().map(|q| Point3::new(q[0], q[1], 0.0)).collect();
        let n = p.len();
        Trajectory::new(p, Some(vec![-Vector3::z(); n]), vec![0; n]).unwrap()
    }

    /// A pass along x ending 30 mm short of the plane's edge (x = 0.5), 20 mm apart: carried on
    /// to the edge and past it by at least the expert's 50 mm (poses at 0.49, on the plane, then
    /// 0.51 to 0.57 past it: 0.51 is the first past the edge, 3 more spacings reach beyond the
    /// overshoot from anywhere between 0.49 and 0.51); its start, 0.23 m from the nearest edge,
    /// farther than the footprint's 67 mm, stays.
    #[test]
    fn an_end_near_an_edge_is_carried_past_it_and_one_inside_the_face_is_not() {
        let path = stroke(&(0..=10).map(|i| [0.27 + 0.02 * i as f64, 0.0]).collect::<Vec<_>>());
        let guided = GuidedOptions { gun_body: None, ..Default::default() };
        let (led, report) = lead_past_edges(&path, &plane(), &guided);
        assert_eq!(report.turns_cut, 0);
        assert_eq!(led.points()[0], path.points()[0]);
        let last = led.points()[led.len() - 1];
        assert!((last.x - 0.57).abs() < 1e-9 && last.x >= 0.5 + ExpertOptions::default().overshoot_m, "{last}");
        assert_eq!((report.edge_lead_poses, led.len()), (5, path.len() + 5));
        assert!(led.points()[path.len()..].iter().all(|p| p.y == 0.0 && p.z == 0.0));
    }

    /// A raster of two passes along x joined by a turn at the plane's edge (x = 0.5): the turn
    /// is cut and both passes end past the edge, as two strokes; the same turn in the middle of
    /// the plane (its passes' ends 0.3 m from any edge) stays.
    #[test]
    fn a_turn_at_an_edge_is_cut_and_one_inside_the_face_stays() {
        let raster = |x_end: f64| {
            let mut p: Vec<[f64; 2]> = (0..=10).map(|i| [x_end - 0.2 + 0.02 * i as f64, 0.0]).collect();
            for k in 1..=4 {
                let a = std::f64::consts::PI * k as f64 / 5.0;
                p.push([x_end + 0.045 * a.sin(), 0.045 - 0.045 * a.cos()]);
            }
            p.extend((0..=10).map(|i| [x_end - 0.02 * i as f64, 0.09]));
            stroke(&p)
        };
        let guided = GuidedOptions { gun_body: None, ..Default::default() };
        let (led, report) = lead_past_edges(&raster(0.47), &plane(), &guided);
        assert_eq!(report.turns_cut, 1, "{report:?}");
        assert_eq!(led.strokes().len(), 2);
        for r in led.strokes() {
            let beyond = led.points()[r.clone()].iter().filter(|p| p.x > 0.5).count();
            assert!(beyond >= 2, "each pass reaches past the edge: {beyond}");
        }
        let (inside, report) = lead_past_edges(&raster(0.0), &plane(), &guided);
        assert_eq!((report.turns_cut, report.edge_lead_poses), (0, 0), "{report:?}");
        assert_eq!(inside, raster(0.0));
    }
}
