//! The robot program around a painting path, as a controller would run it: from home, for each
//! stroke an approach along the spray axis from a clearance point, the stroke, a retreat along
//! the spray axis, a wait at a safe pose while the turntable turns, a collision-checked
//! joint-space transition to the next approach, and back home.
//!
//! Transitions are planned: the straight joint-space move is checked against the part (at the
//! angle it stands at then) at every sampled configuration; where it collides, the move backs
//! further out along the spray axis, goes by way of home (the turntable turns while the robot
//! waits there), or, failing those, follows a path RRT-Connect found in joint space. A
//! transition with no collision-free route is kept as the straight move and reported (the search
//! is `route.rs`).
//!
//! Two strokes at the same turntable angle whose ends lie close together (a stroke cut where
//! the path leaves a few poses out) are joined by a hop instead: the gun off, the straight
//! joint-space move from the one's last pose to the other's first, checked against the part
//! with the smallest planning margin at every sampled configuration. It saves the retreat,
//! transition and approach (2–3 s on a guided window path's short gaps).

use nalgebra::{Point3, Unit, Vector3};
use rayon::prelude::*;
use serde::Serialize;

pub use super::collision_checker::CollisionChecker;
use super::route::{Checks, RouteEnds, RouteSearch, hop_margin_index, hop_move, search_move};
pub use super::route::{Route, TransitionReport};
use crate::robot::{IkOptions, JointKind, RobotModel, solve_pose};

/// A nozzle position and spray axis (robot root frame).
pub type NozzlePose = (Point3<f64>, Unit<Vector3<f64>>);

/// What the stretch of program ending at a point does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentKind {
    /// Leaving home, or going back to it (the program's first point is home).
    Home,
    /// From a stroke's clearance point to its first pose, along the spray axis.
    Approach,
    /// Painting.
    Stroke,
    /// From a stroke's last pose back to its clearance point.
    Retreat,
    /// Standing still while the turntable turns.
    TurntableWait,
    /// A joint-space move between two strokes' clearance points.
    Transition,
    /// The gun-off move from a stroke's last pose straight to the next stroke's first (see
    /// [`MotionOptions::max_hop_m`]).
    Hop,
}

impl SegmentKind {
    /// Its name in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Home => "home",
            Self::Approach => "approach",
            Self::Stroke => "stroke",
            Self::Retreat => "retreat",
            Self::TurntableWait => "turntable_wait",
            Self::Transition => "transition",
            Self::Hop => "hop",
        }
    }
}

/// One commanded point of the program.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandedPoint {
    /// Joint positions (rad, m for prismatic joints).
    pub joints: Vec<f64>,
    /// The segment that ends here.
    pub kind: SegmentKind,
    /// The stroke this point belongs to or leads to (the last stroke for the way home).
    pub stroke: usize,
    /// The path pose, for the poses of strokes.
    pub pose: Option<usize>,
    /// Nozzle position and spray axis (robot root frame): the target for path poses and
    /// approach/retreat points, the forward kinematics elsewhere.
    pub nozzle: NozzlePose,
    /// Turntable angle when the robot reaches this point, rad.
    pub turntable_rad: f64,
}

/// Settings of the moves the program inserts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionOptions {
    /// Distance of the clearance point behind a stroke's first and last nozzle pose, m.
    pub clearance_m: f64,
    /// Cartesian spacing of approach and retreat points, m.
    pub cartesian_step_m: f64,
    /// Largest revolute joint change between sampled configurations of a joint move, rad.
    pub joint_step_rad: f64,
    /// Largest prismatic joint change between sampled configurations, m.
    pub prismatic_step_m: f64,
    /// Turntable angle between the part placements checked while it turns, rad.
    pub turntable_step_rad: f64,
    /// Largest distance between a stroke's last nozzle pose and the next stroke's first for the
    /// two to be joined by a hop (when it is free of the part) instead of a retreat, transition
    /// and approach, m; 0: never.
    pub max_hop_m: f64,
}

impl Default for MotionOptions {
    /// 150 mm clearance, approach and retreat points every 20 mm, joint moves sampled every
    /// 1° (10 mm on a rail), the turning part checked every 10°, hops up to 100 mm.
    fn default() -> Self {
        Self {
            clearance_m: 0.15,
            cartesian_step_m: 0.02,
            joint_step_rad: 1f64.to_radians(),
            prismatic_step_m: 0.01,
            turntable_step_rad: 10f64.to_radians(),
            max_hop_m: 0.1,
        }
    }
}

impl MotionOptions {
    /// The defaults with a scene's clearance and hop length (`[motion] clearance_mm`,
    /// `max_hop_mm`).
    pub fn for_scene(motion: &crate::scene::MotionConfig) -> Self {
        Self {
            clearance_m: motion.clearance_mm * 1e-3,
            max_hop_m: motion.max_hop_mm * 1e-3,
            ..Default::default()
        }
    }
}

/// The whole program.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotProgram {
    /// Every commanded point, from home to home.
    pub points: Vec<CommandedPoint>,
    /// The planned moves: home → first stroke, between strokes, last stroke → home.
    pub transitions: Vec<TransitionReport>,
    /// Approaches and retreats that stopped short of the clearance (IK failed further out).
    pub short_clearances: Vec<ShortClearance>,
}

/// An approach or retreat shorter than the clearance asked for.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShortClearance {
    /// The stroke.
    pub stroke: usize,
    /// Which end: the approach (`true`) or the retreat.
    pub approach: bool,
    /// The clearance reached, m.
    pub reached_m: f64,
}

/// Configurations strictly after `a` up to and including `b` on the straight joint-space line,
/// no joint moving more than its step between neighbours.
pub(super) fn joint_line(robot: &RobotModel, a: &[f64], b: &[f64], options: &MotionOptions) -> Vec<Vec<f64>> {
    let steps = robot
        .joints
        .iter()
        .zip(a.iter().zip(b))
        .map(|(j, (x, y))| {
            let step = match j.kind {
                JointKind::Revolute => options.joint_step_rad,
                JointKind::Prismatic => options.prismatic_step_m,
            };
            ((y - x).abs() / step).ceil() as usize
        })
        .max()
        .unwrap_or(0)
        .max(1);
    (1..=steps)
        .map(|k| {
            let s = k as f64 / steps as f64;
            a.iter().zip(b).map(|(x, y)| x + (y - x) * s).collect()
        })
        .collect()
}

/// The turntable angles checked while it turns from `from` to `to` (both ends included).
pub(super) fn turning_angles(from: f64, to: f64, options: &MotionOptions) -> Vec<f64> {
    let steps = ((to - from).abs() / options.turntable_step_rad).ceil().max(1.0) as usize;
    (0..=steps).map(|k| from + (to - from) * k as f64 / steps as f64).collect()
}

/// The nozzle poses behind `target` along its spray axis, every `step` up to the clearance,
/// solved by IK outward from `q` (each seeded by the previous). Stops where IK fails; returns
/// the solved points nearest first and the clearance reached.
pub(super) fn clearance_line(
    robot: &RobotModel,
    target: &NozzlePose,
    q: &[f64],
    options: &MotionOptions,
) -> (Vec<(Vec<f64>, NozzlePose)>, f64) {
    let n = (options.clearance_m / options.cartesian_step_m).ceil().max(1.0) as usize;
    let mut out = Vec::new();
    let mut seed = q.to_vec();
    let mut reached = 0.0;
    for k in 1..=n {
        let back = options.clearance_m * k as f64 / n as f64;
        let pose = (target.0 - target.1.into_inner() * back, target.1);
        match solve_pose(robot, &pose.0, &pose.1, &seed, &IkOptions::default()) {
            Ok(sol) => {
                seed = sol.clone();
                out.push((sol, pose));
                reached = back;
            }
            Err(_) => break,
        }
    }
    (out, reached)
}

pub(super) fn fk_nozzle(robot: &RobotModel, q: &[f64]) -> NozzlePose {
    let pose = robot.tool_pose(q);
    (
        Point3::from(pose.translation.vector),
        Unit::new_normalize(pose.rotation * Vector3::x()),
    )
}

/// Builds the program.
///
/// `targets` and `joints` are the nozzle targets and IK solutions of every path pose,
/// `strokes` their ranges, `angles` the turntable angle of every stroke, `home` the home
/// configuration.
///
/// The move to stroke k starts where stroke k − 1's retreat ends (or at home), whichever route
/// any move takes, so the strokes' clearance lines and then their routes are searched in
/// parallel; the program is the same as a search one stroke after another.
#[allow(clippy::too_many_arguments)]
pub fn build_program(
    robot: &RobotModel,
    checker: &CollisionChecker,
    home: &[f64],
    targets: &[NozzlePose],
    joints: &[Vec<f64>],
    strokes: &[std::ops::Range<usize>],
    angles: &[f64],
    options: &MotionOptions,
) -> RobotProgram {
    let start_angle = angles.first().copied().unwrap_or(0.0);
    let home_point = point(home, SegmentKind::Home, 0, None, fk_nozzle(robot, home), start_angle);
    // The hop into each stroke from the one before, where there is one, and the time its test took.
    let (hops, hop_tests_s): (Vec<Option<Vec<Vec<f64>>>>, Vec<f64>) = (0..strokes.len())
        .into_par_iter()
        .map(|k| {
            let started = std::time::Instant::now();
            let line = k.checked_sub(1).and_then(|j| hop_move(robot, checker, (&joints[strokes[j].end - 1], &joints[strokes[k].start]), (angles[j], angles[k]), options));
            (line, started.elapsed().as_secs_f64())
        })
        .unzip();
    let hopped_from = |j: usize| hops.get(j + 1).is_some_and(Option::is_some);
    let lines: Vec<StrokeLines> = strokes
        .par_iter()
        .enumerate()
        .map(|(k, range)| {
            let (first, last) = (range.start, range.end - 1);
            let none = (Vec::new(), options.clearance_m);
            let (approach, reach_in) = if hops[k].is_some() { none.clone() } else { clearance_line(robot, &targets[first], &joints[first], options) };
            let (retreat, reach_out) = if hopped_from(k) { none } else { clearance_line(robot, &targets[last], &joints[last], options) };
            StrokeLines {
                entry: approach.last().map_or(joints[first].clone(), |(q, _)| q.clone()),
                entry_pose: approach.last().map_or(targets[first], |(_, p)| *p),
                approach,
                reach_in,
                retreat,
                reach_out,
            }
        })
        .collect();
    // Where each stroke's move starts: the last point the program has then.
    let starts: Vec<CommandedPoint> = (0..strokes.len())
        .map(|k| match k.checked_sub(1) {
            None => home_point.clone(),
            Some(j) => {
                let last = strokes[j].end - 1;
                match lines[j].retreat.last() {
                    Some((q, pose)) => point(q, SegmentKind::Retreat, j, None, *pose, angles[j]),
                    None => point(&joints[last], SegmentKind::Stroke, j, Some(last), targets[last], angles[j]),
                }
            }
        })
        .collect();
    let searches: Vec<Option<(RouteSearch, f64)>> = (0..strokes.len())
        .into_par_iter()
        .map(|k| {
            if hops[k].is_some() {
                return None;
            }
            let line = &lines[k];
            let ends = RouteEnds {
                from: &starts[k],
                entry: &line.entry,
                entry_pose: line.entry_pose,
                angle: angles[k],
                home,
                from_stroke: k > 0,
            };
            Some(search_move(robot, checker, &ends, options))
        })
        .collect();
    let exact = Checks { checker, margin: None };
    let mut points = vec![home_point];
    let mut transitions = Vec::new();
    let mut short_clearances = Vec::new();
    for (k, ((range, line), search)) in strokes.iter().zip(&lines).zip(searches).enumerate() {
        let angle = angles[k];
        let first = range.start;
        for (reached_m, approach) in [(line.reach_in, true), (line.reach_out, false)] {
            if reached_m + 1e-9 < options.clearance_m {
                short_clearances.push(ShortClearance {
                    stroke: k,
                    approach,
                    reached_m,
                });
            }
        }
        debug_assert_eq!(points.last().map(|p| &p.joints), Some(&starts[k].joints), "stroke {k}'s move starts where it was searched from");
        let report = match (search, &hops[k]) {
            (Some((search, planning_s)), _) => {
                let kind = if k == 0 { SegmentKind::Home } else { SegmentKind::Transition };
                let report = push_move(robot, &exact, &mut points, search, &line.entry, angle, home, kind, k, options);
                TransitionReport { planning_s: planning_s + hop_tests_s[k], ..report }
            }
            (None, Some(hop_line)) => {
                // The line ends on the stroke's first pose, which the stroke pushes.
                for q in &hop_line[..hop_line.len() - 1] {
                    points.push(point(q, SegmentKind::Hop, k, None, fk_nozzle(robot, q), angle));
                }
                TransitionReport {
                    from_stroke: None,
                    to_stroke: None,
                    route: Route::Hop,
                    colliding_samples: 0,
                    end_in_collision: false,
                    margin_mm: hop_margin_index(checker).map_or(0.0, |i| checker.margins_m()[i] * 1e3),
                    planning_s: hop_tests_s[k],
                }
            }
            (None, None) => unreachable!("a stroke without a hop has its move searched"),
        };
        transitions.push(TransitionReport {
            from_stroke: k.checked_sub(1),
            to_stroke: Some(k),
            ..report
        });
        // Approach (farthest first), the stroke, the retreat.
        for (q, pose) in line.approach.iter().rev().skip(1) {
            points.push(point(q, SegmentKind::Approach, k, None, *pose, angle));
        }
        for i in range.clone() {
            let kind = match i == first {
                true if hops[k].is_some() => SegmentKind::Hop,
                true => SegmentKind::Approach,
                false => SegmentKind::Stroke,
            };
            points.push(point(&joints[i], kind, k, Some(i), targets[i], angle));
        }
        for (q, pose) in &line.retreat {
            points.push(point(q, SegmentKind::Retreat, k, None, *pose, angle));
        }
    }
    // Home again, routed as a transition is (the part stays at its last angle).
    let last_stroke = strokes.len().saturating_sub(1);
    let from = points.last().expect("home").clone();
    let angle = from.turntable_rad;
    let ends = RouteEnds {
        from: &from,
        entry: home,
        entry_pose: fk_nozzle(robot, home),
        angle,
        home,
        from_stroke: !strokes.is_empty(),
    };
    let (search, planning_s) = search_move(robot, checker, &ends, options);
    let report = push_move(robot, &exact, &mut points, search, home, angle, home, SegmentKind::Home, last_stroke, options);
    transitions.push(TransitionReport {
        from_stroke: strokes.len().checked_sub(1),
        to_stroke: None,
        planning_s,
        ..report
    });
    RobotProgram {
        points,
        transitions,
        short_clearances,
    }
}

/// Appends the move `search` found from the program's last point to `entry` (the part turning
/// to `angle` where the route says; the straight move when none was found) as points of
/// `kind`, and reports it (its strokes and planning time left for the caller).
#[allow(clippy::too_many_arguments)]
fn push_move(
    robot: &RobotModel,
    exact: &Checks,
    points: &mut Vec<CommandedPoint>,
    search: RouteSearch,
    entry: &[f64],
    angle: f64,
    home: &[f64],
    kind: SegmentKind,
    stroke: usize,
    options: &MotionOptions,
) -> TransitionReport {
    let from = points.last().expect("the program starts at home").clone();
    let RouteSearch {
        chosen,
        sampled,
        direct_collisions,
        margin_m,
    } = search;
    let route = match &chosen {
        None if sampled.is_some() => Route::Sampled,
        None => Route::Failed,
        Some((None, false, None)) => Route::Direct,
        Some((_, true, _)) => Route::ViaHome,
        Some(_) => Route::BackedOut,
    };
    let (exit, via_home, enter) = chosen.unwrap_or((None, false, None));
    let from_angle = from.turntable_rad;
    let mut legs: Vec<Vec<f64>> = Vec::new();
    let turn_leg;
    if let Some((before, after)) = &sampled {
        legs.extend(before.iter().cloned());
        turn_leg = legs.len();
        legs.extend(after.iter().cloned());
    } else {
        if let Some((q, _)) = &exit {
            legs.push(q.clone());
        }
        if via_home {
            legs.push(home.to_vec());
        }
        turn_leg = legs.len();
        if let Some((q, _)) = &enter {
            legs.push(q.clone());
        }
        legs.push(entry.to_vec());
    }
    for (i, q) in legs.iter().enumerate() {
        if i == turn_leg {
            push_wait(points, stroke, angle);
        }
        let a = if i < turn_leg { from_angle } else { angle };
        let start = points.last().expect("the program starts at home").joints.clone();
        for q in joint_line(robot, &start, q, options) {
            points.push(point(&q, kind, stroke, None, fk_nozzle(robot, &q), a));
        }
    }
    TransitionReport {
        from_stroke: None,
        to_stroke: None,
        route,
        colliding_samples: if route == Route::Failed { direct_collisions } else { 0 },
        end_in_collision: route == Route::Failed && (exact.collides(&from.joints, from_angle) || exact.collides(entry, angle)),
        margin_mm: if route == Route::Failed { 0.0 } else { margin_m * 1e3 },
        planning_s: 0.0,
    }
}

/// A stroke's clearance lines (nearest point first) and the clearance each reached.
struct StrokeLines {
    approach: Vec<(Vec<f64>, NozzlePose)>,
    reach_in: f64,
    retreat: Vec<(Vec<f64>, NozzlePose)>,
    reach_out: f64,
    /// The approach's far end (the stroke's first pose if it has none): where the move ends.
    entry: Vec<f64>,
    entry_pose: NozzlePose,
}

pub(super) fn point(
    q: &[f64],
    kind: SegmentKind,
    stroke: usize,
    pose: Option<usize>,
    nozzle: NozzlePose,
    angle: f64,
) -> CommandedPoint {
    CommandedPoint {
        joints: q.to_vec(),
        kind,
        stroke,
        pose,
        nozzle,
        turntable_rad: angle,
    }
}

/// A wait at the last point while the turntable turns to `angle` (nothing when it is there).
fn push_wait(points: &mut Vec<CommandedPoint>, stroke: usize, angle: f64) {
    let last = points.last().expect("the program starts at home").clone();
    if (last.turntable_rad - angle).abs() > 1e-12 {
        points.push(CommandedPoint {
            kind: SegmentKind::TurntableWait,
            stroke,
            pose: None,
            turntable_rad: angle,
            ..last
        });
    }
}

/// The shipped cuboid scene's part with its expert path, the robot, its home configuration and
/// the expert's nozzle targets: the fixture of the program's and the routes' tests.
#[cfg(test)]
pub(super) struct CuboidExpert {
    pub(super) part: super::scene_part::ScenePart,
    pub(super) expert: crate::trajectory::Trajectory,
    pub(super) robot: RobotModel,
    pub(super) home: Vec<f64>,
    pub(super) nozzle: super::nozzle_targets::NozzleTargets,
}

#[cfg(test)]
impl CuboidExpert {
    pub(super) fn load() -> Self {
        let scene = crate::scene::Scene::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cuboids.toml")).unwrap();
        let part = crate::sim::program::load_part(&scene).unwrap();
        let expert = part.expert.clone().unwrap();
        let robot = scene.robot.load_model().unwrap();
        let home = crate::sim::program::home_configuration(&scene, &robot).unwrap();
        let nozzle = crate::sim::program::NozzleTargets::new(&scene, &part, &expert).unwrap();
        Self { part, expert, robot, home, nozzle }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_lines_respect_the_step_and_end_on_the_target() {
        let robot = RobotModel::from_urdf(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf"),
            "nozzle",
        )
        .unwrap();
        let options = MotionOptions::default();
        let a = vec![0.0; 6];
        let b = vec![0.5, -0.2, 0.1, 0.0, 0.3, 0.05];
        let line = joint_line(&robot, &a, &b, &options);
        assert_eq!(line.last().unwrap(), &b);
        // 0.5 rad in 1° steps: 29 samples.
        assert_eq!(line.len(), (0.5f64 / options.joint_step_rad).ceil() as usize);
        let mut previous = a.clone();
        for q in &line {
            let step = q.iter().zip(&previous).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            assert!(step <= options.joint_step_rad + 1e-12);
            previous = q.clone();
        }
        assert_eq!(turning_angles(0.0, std::f64::consts::FRAC_PI_2, &options).len(), 10);
    }

    /// The shipped cuboid scene's expert path with its first stroke cut in two after its middle
    /// pose: the two pieces, one pose spacing apart, are joined by a hop (no retreat or
    /// approach between them, every configuration of the move clear of the part by the
    /// smallest planning margin); with hops off they get a retreat, a transition and an
    /// approach, and so they do where the part turns between them. No hop joins poses farther
    /// apart than the bound.
    #[test]
    fn a_stroke_cut_in_two_is_joined_by_a_hop_unless_hops_are_off_or_the_part_turns() {
        let CuboidExpert { part, expert, robot, home, nozzle } = CuboidExpert::load();
        let mut strokes = expert.strokes();
        let whole = strokes[0].clone();
        let cut = whole.start + whole.len() / 2;
        strokes.splice(0..1, [whole.start..cut, cut..whole.end]);
        let joints = crate::robot::solve_path(&robot, &nozzle.targets, &strokes, &home, &IkOptions::default());
        let checker = CollisionChecker::new(&robot, &nozzle, &part.mesh, &super::super::route::route_margins_m(0.03));
        // The turntable angle of every stroke: the cut stroke's for both pieces.
        let mut angles = nozzle.angles.clone();
        angles.insert(0, angles[0]);
        let build = |options: &MotionOptions| build_program(&robot, &checker, &home, &nozzle.targets, &joints.positions, &strokes, &angles, options);
        let kinds_between = |program: &RobotProgram| -> Vec<SegmentKind> {
            let (last, first) = (cut - 1, cut);
            let from = program.points.iter().position(|p| p.pose == Some(last)).unwrap();
            let to = program.points.iter().position(|p| p.pose == Some(first)).unwrap();
            program.points[from + 1..=to].iter().map(|p| p.kind).collect()
        };
        let options = MotionOptions::default();
        let hopped = build(&options);
        assert_eq!(hopped.transitions[1].route, Route::Hop);
        assert_eq!((hopped.transitions[1].from_stroke, hopped.transitions[1].to_stroke), (Some(0), Some(1)));
        let between = kinds_between(&hopped);
        assert!(between.iter().all(|&k| k == SegmentKind::Hop), "{between:?}");
        for p in hopped.points.iter().filter(|p| p.kind == SegmentKind::Hop) {
            assert!(!checker.collides(&p.joints, p.turntable_rad, hop_margin_index(&checker)));
        }
        for (k, t) in hopped.transitions.iter().enumerate().filter(|(_, t)| t.route == Route::Hop) {
            let (a, b) = (strokes[k - 1].end - 1, strokes[k].start);
            let nozzle_at = |i: usize| fk_nozzle(&robot, &joints.positions[i]).0;
            assert!((nozzle_at(a) - nozzle_at(b)).norm() <= options.max_hop_m, "{t:?}");
        }
        // The part turned between the two pieces: no hop.
        let mut turned = angles.clone();
        turned[1] += 0.5;
        let turned = build_program(&robot, &checker, &home, &nozzle.targets, &joints.positions, &strokes, &turned, &options);
        assert_ne!(turned.transitions[1].route, Route::Hop);
        let off = build(&MotionOptions { max_hop_m: 0.0, ..options });
        assert!(off.transitions.iter().all(|t| t.route != Route::Hop));
        let between = kinds_between(&off);
        for kind in [SegmentKind::Retreat, SegmentKind::Transition, SegmentKind::Approach] {
            assert!(between.contains(&kind), "{kind:?} in {between:?}");
        }
        assert!(hopped.points.len() < off.points.len());
    }
}
