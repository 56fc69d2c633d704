//! Routing one move of the robot program (a transition between strokes, or a move from or to
//! home): candidate routes cheapest first (straight, backed out along the spray axis, by way of
//! home, then RRT-Connect), each searched with the planning margin, then a third of it, then
//! exactly (`search_move`); and the hop that joins two strokes close together instead
//! (`hop_move`).

use std::time::Instant;

use serde::Serialize;

use super::motion::{CollisionChecker, CommandedPoint, MotionOptions, NozzlePose, clearance_line, fk_nozzle, joint_line, turning_angles};
use super::rrt::{RrtOptions, rrt_connect};
use crate::robot::{Joint, JointKind, RobotModel};

/// How a transition (or a move from or to home) was routed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Route {
    /// The straight joint-space move.
    Direct,
    /// Back to home and from there (the turntable turns while the robot is home).
    ViaHome,
    /// Backing further out along the spray axis at one or both ends first.
    BackedOut,
    /// Found by RRT-Connect in joint space (from the retreat's end, or from home when the
    /// turning part would hit the robot there).
    Sampled,
    /// No collision-free route was found; the straight move is kept.
    Failed,
    /// A hop: the straight joint-space move from the previous stroke's last pose to this
    /// stroke's first, with the gun off and no retreat or approach.
    Hop,
}

/// One planned move between strokes (or from and to home).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionReport {
    /// The stroke it leaves (none: from home).
    pub from_stroke: Option<usize>,
    /// The stroke it goes to (none: to home).
    pub to_stroke: Option<usize>,
    /// The route taken.
    pub route: Route,
    /// Sampled configurations of the route that touch the part (0 unless it failed).
    pub colliding_samples: usize,
    /// Whether one of its ends (a stroke's clearance point, or home) touches the part itself, so
    /// that no route can be free: the path, not the move, is at fault.
    pub end_in_collision: bool,
    /// The margin the route keeps from the part, mm: the scene's `motion.planning_margin_mm`,
    /// or a third of it where an end of the move lies within that (or no route keeps it), or
    /// 0 where the route is only free of contact (the servo's tracking error can then carry
    /// the arm in) or none was found.
    pub margin_mm: f64,
    /// Planning time, s.
    pub planning_s: f64,
}

/// The largest change of a revolute joint on a hop, rad: where the two strokes' IK solutions
/// lie further apart, the arm changes its configuration between them (a wrist flip) and sweeps
/// the gun round, which is not a hop. Moves of 0.10–0.20 m on a guided window path whose spray
/// axis turned under 10° changed no joint by more than 18°.
const MAX_HOP_JOINT_RAD: f64 = std::f64::consts::PI / 6.0;

/// The margin a hop keeps from the part, by number among the checker's margins
/// ([`CollisionChecker::margins_m`]): the smallest (none: the exact shapes).
pub(super) fn hop_margin_index(checker: &CollisionChecker) -> Option<usize> {
    checker.margins_m().len().checked_sub(1)
}

/// The hop between two strokes: the straight joint-space move from `ends.0` (the one's last
/// pose's IK solution) to `ends.1` (the next one's first), when the two stand at the same
/// turntable angle (`angles`), their nozzles (by forward kinematics, so a pose IK did not reach
/// is measured where the arm is) lie within [`MotionOptions::max_hop_m`] of each other, no
/// revolute joint changes by more than 30°, and every sampled configuration keeps the smallest
/// planning margin from the part ([`hop_margin_index`]); that move, the start excluded, `ends.1`
/// last.
pub(super) fn hop_move(robot: &RobotModel, checker: &CollisionChecker, ends: (&[f64], &[f64]), angles: (f64, f64), options: &MotionOptions) -> Option<Vec<Vec<f64>>> {
    let (a, b) = ends;
    let near = || (fk_nozzle(robot, a).0 - fk_nozzle(robot, b).0).norm() <= options.max_hop_m;
    let small_turns = || {
        robot.joints.iter().zip(a.iter().zip(b)).all(|(j, (x, y))| j.kind != JointKind::Revolute || (y - x).abs() <= MAX_HOP_JOINT_RAD)
    };
    if options.max_hop_m <= 0.0 || (angles.0 - angles.1).abs() > 1e-12 || !near() || !small_turns() {
        return None;
    }
    let margin = hop_margin_index(checker);
    let line = joint_line(robot, a, b, options);
    line.iter().all(|q| !checker.collides(q, angles.1, margin)).then_some(line)
}

/// The margins a route search tries, m, largest first: the scene's planning margin, then a
/// third of it for a move one of whose ends lies within the full margin.
pub(super) fn route_margins_m(planning_margin_m: f64) -> [f64; 2] {
    [planning_margin_m, planning_margin_m / 3.0]
}

/// The route search of one move: with room for the servo's tracking error first (the executed
/// motion cuts the planned corners), then with a third of that room where an end lies within
/// it or no route leaves it (a validation shelf's move from a clearance point within the
/// planning margin, routed exactly, grazed the part with the gun), exactly where no route
/// leaves even that; and its wall time, s.
pub(super) fn search_move(robot: &RobotModel, checker: &CollisionChecker, ends: &RouteEnds, options: &MotionOptions) -> (RouteSearch, f64) {
    let started = Instant::now();
    let mut search = RouteSearch::default();
    let margins = checker.margins_m();
    for margin in (0..margins.len()).map(Some).chain([None]) {
        let checks = Checks { checker, margin };
        if margin.is_some() && (checks.collides(&ends.from.joints, ends.from.turntable_rad) || checks.collides(ends.entry, ends.angle)) {
            continue;
        }
        search = search_routes(robot, &checks, ends, options);
        search.margin_m = margin.map_or(0.0, |i| margins[i]);
        if search.chosen.is_some() || search.sampled.is_some() {
            break;
        }
    }
    (search, started.elapsed().as_secs_f64())
}

/// The collision checks of one route search: with one of the checker's margins
/// ([`CollisionChecker::margins_m`], by number) or without.
pub(super) struct Checks<'c, 'a> {
    pub(super) checker: &'c CollisionChecker<'a>,
    pub(super) margin: Option<usize>,
}

impl Checks<'_, '_> {
    pub(super) fn collides(&self, q: &[f64], angle: f64) -> bool {
        self.checker.collides(q, angle, self.margin)
    }
}

/// The two ends of a move to a stroke's clearance point.
pub(super) struct RouteEnds<'p> {
    /// Where the robot is: home, or the previous stroke's retreat end.
    pub(super) from: &'p CommandedPoint,
    /// The stroke's clearance point (joints and nozzle pose).
    pub(super) entry: &'p [f64],
    pub(super) entry_pose: NozzlePose,
    /// The part's angle for the stroke.
    pub(super) angle: f64,
    pub(super) home: &'p [f64],
    /// Whether `from` is a stroke's end (which may back further out), not home.
    pub(super) from_stroke: bool,
}

/// A backed-out waypoint: joints and nozzle pose.
pub(super) type Waypoint = Option<(Vec<f64>, NozzlePose)>;

/// What [`search_routes`] found.
#[derive(Default)]
pub(super) struct RouteSearch {
    /// The free waypoint route: backed-out exit, via home, backed-out entry.
    pub(super) chosen: Option<(Waypoint, bool, Waypoint)>,
    /// Failing those, a sampled route: (waypoints before the turn, waypoints after it), the
    /// start excluded.
    pub(super) sampled: Option<(Vec<Vec<f64>>, Vec<Vec<f64>>)>,
    /// Colliding samples of the straight move.
    pub(super) direct_collisions: usize,
    /// The margin it was searched with, m.
    pub(super) margin_m: f64,
}

/// Candidate routes, cheapest first: straight; by way of home; backing further out along the
/// spray axis at either end (2× and 4× the clearance) first; then RRT-Connect.
fn search_routes(
    robot: &RobotModel,
    checker: &Checks,
    ends: &RouteEnds,
    options: &MotionOptions,
) -> RouteSearch {
    let RouteEnds {
        from,
        entry,
        entry_pose,
        angle,
        home,
        from_stroke,
    } = *ends;
    let backed_out = |q: &[f64], pose: &NozzlePose, factor: f64| -> Waypoint {
        let far = MotionOptions { clearance_m: options.clearance_m * (factor - 1.0), ..*options };
        let (line, reached) = clearance_line(robot, pose, q, &far);
        (reached + 1e-9 >= far.clearance_m).then(|| line.last().cloned()).flatten()
    };
    let mut exits = vec![None];
    let mut entries = vec![None];
    for factor in [2.0, 4.0] {
        if from_stroke {
            exits.push(backed_out(&from.joints, &from.nozzle, factor));
        }
        entries.push(backed_out(entry, &entry_pose, factor));
    }
    let mut search = RouteSearch::default();
    'search: for exit in &exits {
        for enter in &entries {
            for via_home in [false, true] {
                let mut waypoints: Vec<&[f64]> = vec![&from.joints];
                if let Some((q, _)) = exit {
                    waypoints.push(q);
                }
                if via_home {
                    waypoints.push(home);
                }
                if let Some((q, _)) = enter {
                    waypoints.push(q);
                }
                waypoints.push(entry);
                // The turn happens at the last waypoint but one (a backed-out entry counts as
                // the approach side).
                let turn_at = waypoints.len() - 2 - usize::from(enter.is_some());
                let hits = route_collisions(robot, checker, &waypoints, turn_at, from.turntable_rad, angle, options);
                if exit.is_none() && enter.is_none() && !via_home {
                    search.direct_collisions = hits;
                }
                if hits == 0 {
                    search.chosen = Some((exit.clone(), via_home, enter.clone()));
                    break 'search;
                }
            }
        }
    }
    if search.chosen.is_some() {
        return search;
    }
    // None of the waypoint routes is free: RRT-Connect from where the robot waits for the turn
    // (the retreat's end, or home if the turning part hits it there) to the entry.
    let bounds: Vec<(f64, f64)> = robot.joints.iter().map(Joint::sampling_range).collect();
    let plan = |a: &[f64], b: &[f64], at: f64| {
        let edge_free = |x: &[f64], y: &[f64]| joint_line(robot, x, y, options).iter().all(|q| !checker.collides(q, at));
        let path = rrt_connect(a, b, &bounds, edge_free, &RrtOptions::default())?;
        Some(smoothed(robot, checker, &path, at, options)[1..].to_vec())
    };
    let turning_free = |q: &[f64]| {
        turning_angles(from.turntable_rad, angle, options).into_iter().all(|a| !checker.collides(q, a))
    };
    if turning_free(&from.joints) {
        search.sampled = plan(&from.joints, entry, angle).map(|after| (Vec::new(), after));
    } else if turning_free(home) {
        // Home first, with the part still at its old angle; it turns while the robot is home.
        if let Some(before) = plan(&from.joints, home, from.turntable_rad) {
            search.sampled = plan(home, entry, angle).map(|after| (before, after));
        }
    }
    search
}

/// A sampled route densified to the joint step and its corners rounded: passes of
/// q ← (q₋ + 2q + q₊)/4 over the inner samples, each kept only while every sample stays free. The
/// servo follows a rounded path more closely (the executed motion cuts sharp corners) and
/// without the nozzle overshooting its programmed speed there.
fn smoothed(robot: &RobotModel, checker: &Checks, path: &[Vec<f64>], angle: f64, options: &MotionOptions) -> Vec<Vec<f64>> {
    let mut dense = vec![path[0].clone()];
    for pair in path.windows(2) {
        dense.extend(joint_line(robot, &pair[0], &pair[1], options));
    }
    for _ in 0..30 {
        let mut next = dense.clone();
        for i in 1..dense.len() - 1 {
            for (j, v) in next[i].iter_mut().enumerate() {
                *v = 0.25 * (dense[i - 1][j] + 2.0 * dense[i][j] + dense[i + 1][j]);
            }
        }
        if next.iter().any(|q| checker.collides(q, angle)) {
            break;
        }
        dense = next;
    }
    dense
}

/// Colliding samples of a route through `waypoints`: the part stands at `from_angle` until the
/// robot reaches waypoint `turn_at`, where it waits while the part turns to `to_angle`.
fn route_collisions(
    robot: &RobotModel,
    checker: &Checks,
    waypoints: &[&[f64]],
    turn_at: usize,
    from_angle: f64,
    to_angle: f64,
    options: &MotionOptions,
) -> usize {
    let mut colliding = turning_angles(from_angle, to_angle, options)
        .into_iter()
        .filter(|&a| checker.collides(waypoints[turn_at], a))
        .count();
    for (leg, pair) in waypoints.windows(2).enumerate() {
        let angle = if leg < turn_at { from_angle } else { to_angle };
        colliding += joint_line(robot, pair[0], pair[1], options)
            .iter()
            .filter(|q| checker.collides(q, angle))
            .count();
    }
    colliding
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{IkOptions, solve_pose};
    use crate::sim::motion::{CuboidExpert, SegmentKind, fk_nozzle, point};

    /// On the shipped cuboid scene, a move from the expert's first pose to home keeps the whole
    /// planning margin (30 mm), and one from that pose pushed along its spray axis until the
    /// arm is within the margin of the part, but not within a third of it, keeps a third.
    #[test]
    fn a_move_from_within_the_planning_margin_keeps_a_third_of_it() {
        let CuboidExpert { part, expert, robot, home, nozzle } = CuboidExpert::load();
        let joints = crate::robot::solve_path(&robot, &nozzle.targets, &expert.strokes(), &home, &IkOptions::default());
        let checker = CollisionChecker::new(&robot, &nozzle, &part.mesh, &route_margins_m(0.03));
        assert_eq!(checker.margins_m(), vec![0.03, 0.01]);
        let (target, angle, q0) = (nozzle.targets[0], nozzle.angles[0], joints.positions[0].clone());
        let options = MotionOptions::default();
        let margin_of_move_from = |q: &[f64]| {
            let from = point(q, SegmentKind::Stroke, 0, Some(0), fk_nozzle(&robot, q), angle);
            let ends = RouteEnds { from: &from, entry: &home, entry_pose: fk_nozzle(&robot, &home), angle, home: &home, from_stroke: true };
            let (search, _) = search_move(&robot, &checker, &ends, &options);
            assert!(search.chosen.is_some() || search.sampled.is_some(), "a route is found");
            search.margin_m
        };
        assert!(!checker.within_margin(&q0, angle));
        assert_eq!(margin_of_move_from(&q0), 0.03);
        let near = (0..60)
            .filter_map(|k| {
                let pushed = (target.0 + target.1.into_inner() * (0.005 * f64::from(k)), target.1);
                solve_pose(&robot, &pushed.0, &pushed.1, &q0, &IkOptions::default()).ok()
            })
            .find(|q| checker.collides(q, angle, Some(0)) && !checker.collides(q, angle, Some(1)))
            .expect("pushed towards the part, the arm comes within 30 mm of it before 10 mm");
        assert_eq!(margin_of_move_from(&near), 0.01);
    }
}
