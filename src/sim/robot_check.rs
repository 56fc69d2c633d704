//! A planned path checked on the scene's robot: the expert planner and the guided policy keep
//! the gun, flange and wrist out of the part along the spray axis, but deep in a cavity the
//! forearm follows them in. With a scene the whole arm is known, so every pose is solved by the
//! program's IK and the poses where any of the robot's shapes comes within a margin of the part
//! are left out (their stroke split there), as the planners leave out the poses their own
//! checks block. Poses are left out, never moved.

use super::SimError;
use super::collision_checker::CollisionChecker;
use super::home::home_configuration;
use super::motion::{MotionOptions, clearance_line};
use super::nozzle_targets::NozzleTargets;
pub use super::scene_part::RobotCheck;
use super::scene_part::{ScenePart, read_part};
use crate::robot::{IkOptions, solve_path};
use crate::scene::Scene;
use crate::trajectory::{StrokeJoin, Trajectory};

/// How close to the part the arm may come at a pose: the servo's tracking error (up to 9 mm at
/// turnarounds on the shipped scenes) and the joint-space interpolation between poses carry the
/// executed arm past the solved configuration by about that much.
const MARGIN_M: f64 = 0.01;

impl RobotCheck {
    /// One line for the terminal about the path of `what` ("expert", "guided").
    pub fn summary(&self, what: &str) -> String {
        let unreachable = if self.unreachable_left_out > 0 {
            format!(" or out of its reach ({} of them)", self.unreachable_left_out)
        } else {
            String::new()
        };
        format!(
            "{what}: {} poses left out where the arm would come within {:.0} mm of the part or the turntable{unreachable} ({:.2} m of strokes), {} kept",
            self.poses_left_out,
            MARGIN_M * 1e3,
            self.stroke_length_left_out_m,
            self.poses_kept
        )
    }
}

/// What the robot check does with a pose for which IK finds no solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnreachablePoses {
    /// Keep it, for the execution to report: a demonstration is checked, not replanned.
    Keep,
    /// Leave it out, as a pose that brings the arm into the part is: a planner that sees the
    /// robot does not plan where the arm cannot go. The check counts them.
    LeaveOut,
}

/// Loads the scene's part; its expert path is checked on the scene's robot
/// ([`check_path_on_robot`], unreachable poses kept).
pub fn load_part(scene: &Scene) -> Result<ScenePart, SimError> {
    let mut part = read_part(scene)?;
    if let Some(expert) = part.expert.take() {
        let (kept, check) = check_path_on_robot(scene, &part, &expert, UnreachablePoses::Keep)?;
        part.expert = Some(kept);
        part.expert_robot_check = Some(check);
    }
    Ok(part)
}

/// Configurations tested between two consecutive poses of a stroke, evenly spaced in joint
/// space: the servo follows the straight joint-space line between the solved poses, and where
/// the spray axis turns fast the gun sweeps past the part between two poses that are clear.
const BETWEEN_POSES: usize = 3;

/// Whether the joint-space line from `a` to `b` (its ends excluded) brings a robot shape within
/// the checker's margin of the part.
fn blocked_between(checker: &CollisionChecker, a: &[f64], b: &[f64], angle: f64) -> bool {
    (1..=BETWEEN_POSES).any(|k| {
        let t = k as f64 / (BETWEEN_POSES + 1) as f64;
        let q: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + (y - x) * t).collect();
        checker.within_margin(&q, angle)
    })
}

/// Checks rounds: leaving poses out splits strokes, which restarts their IK elsewhere, so the
/// check runs again on what is kept, until nothing more is left out or for this many rounds
/// (what the last round's splits change is left for the execution to report). Three rounds
/// left a validation cuboid's guided path with the forearm in the part on a new stroke's
/// approach (docs/guided.md); eight check it out.
const ROUNDS: usize = 8;

/// `path` without the poses whose IK solution in `scene` brings any robot shape within the
/// margin of the part, or whose joint-space move from the pose before in its stroke does
/// ([`BETWEEN_POSES`] configurations on the way, the pose before being kept; the later pose is
/// left out, which splits the stroke there), over up to [`ROUNDS`] rounds, and with
/// [`UnreachablePoses::LeaveOut`] without those IK finds no solution for, nor the poses at
/// either end of a stroke whose approach or retreat along the spray axis IK cannot solve out to
/// the scene's clearance (up to the first from that end that can).
pub fn check_path_on_robot(
    scene: &Scene,
    part: &ScenePart,
    path: &Trajectory,
    unreachable: UnreachablePoses,
) -> Result<(Trajectory, RobotCheck), SimError> {
    let robot = scene.robot.load_model()?;
    let home = home_configuration(scene, &robot)?;
    let motion = MotionOptions::for_scene(&scene.motion);
    let mut kept = path.clone();
    let mut unreachable_left_out = 0;
    for _ in 0..ROUNDS {
        let nozzle = NozzleTargets::new(scene, part, &kept)?;
        let checker = CollisionChecker::new(&robot, &nozzle, &part.mesh, &[MARGIN_M]);
        let strokes = kept.strokes();
        let joints = solve_path(
            &robot,
            &nozzle.targets,
            &strokes,
            &home,
            &IkOptions::default(),
        );
        let mut unsolved = vec![false; kept.len()];
        for (i, _) in &joints.failures {
            unsolved[*i] = true;
        }
        let leave_out_unsolved = unreachable == UnreachablePoses::LeaveOut;
        let mut blocked = vec![false; kept.len()];
        let mut unreachable_now = 0;
        for (range, &angle) in strokes.iter().zip(&nozzle.angles) {
            for i in range.clone() {
                blocked[i] = if unsolved[i] {
                    unreachable_now += usize::from(leave_out_unsolved);
                    leave_out_unsolved
                } else {
                    checker.within_margin(&joints.positions[i], angle)
                        || (i > range.start
                            && !unsolved[i - 1]
                            && !blocked[i - 1]
                            && blocked_between(&checker, &joints.positions[i - 1], &joints.positions[i], angle))
                };
            }
        }
        // A stroke end that the arm cannot back away from along the spray axis to the
        // program's clearance leaves its approach or retreat short, and the move to or from the
        // next stroke then starts at the painting pose, within the margin: on a validation
        // shelf such a move grazed the part with the gun (docs/guided.md). Each end walks
        // inwards, past the poses left out, to the first pose that can back away.
        if leave_out_unsolved {
            let backs_away = |i: usize| clearance_line(&robot, &nozzle.targets[i], &joints.positions[i], &motion).1 + 1e-9 >= motion.clearance_m;
            // Leaves out the poses in `order` up to the first kept one that can back away.
            let mut walk_in = |order: &mut dyn Iterator<Item = usize>| {
                for i in order {
                    if blocked[i] {
                        continue;
                    }
                    if backs_away(i) {
                        return Some(i);
                    }
                    blocked[i] = true;
                    unreachable_now += 1;
                }
                None
            };
            for range in &strokes {
                if let Some(first_kept) = walk_in(&mut range.clone()) {
                    walk_in(&mut (first_kept + 1..range.end).rev());
                }
            }
        }
        if !blocked.contains(&true) {
            break;
        }
        match kept.keeping(|i| !blocked[i]) {
            Some(next) => {
                kept = next;
                unreachable_left_out += unreachable_now;
            }
            None => break,
        }
    }
    let check = RobotCheck {
        poses_left_out: path.len() - kept.len(),
        unreachable_left_out,
        poses_kept: kept.len(),
        stroke_length_left_out_m: (path.length(StrokeJoin::WithinStrokes)
            - kept.length(StrokeJoin::WithinStrokes))
        .max(0.0),
    };
    Ok((kept, check))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    /// The shipped cuboid scene's arm with its nozzle 5 cm inside the part, and swung to either
    /// side of that by its base until clear: the move between the two clear configurations is
    /// blocked, and a short move near the expert's first pose is not.
    #[test]
    fn a_move_that_sweeps_through_the_part_is_blocked_between_clear_poses() {
        let scene = Scene::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cuboids.toml")).unwrap();
        let part = read_part(&scene).unwrap();
        let expert = part.expert.clone().unwrap();
        let robot = scene.robot.load_model().unwrap();
        let home = home_configuration(&scene, &robot).unwrap();
        let solve = |path: &Trajectory| {
            let nozzle = NozzleTargets::new(&scene, &part, path).unwrap();
            let joints = solve_path(&robot, &nozzle.targets, &path.strokes(), &home, &IkOptions::default());
            assert!(joints.failures.is_empty(), "reachable");
            (joints.positions[0].clone(), nozzle.angles[0])
        };
        // The expert's first pose, and its deposit point pushed along the spray axis until the
        // nozzle (the standoff behind it) is 5 cm past the surface.
        let (point, axis) = (expert.points()[0], expert.directions().unwrap()[0]);
        let deep = Trajectory::new(vec![point + axis.into_inner() * (scene.gun.standoff_m + 0.05)], Some(vec![axis.into_inner()]), vec![0]).unwrap();
        let first = Trajectory::new(vec![point], Some(vec![axis.into_inner()]), vec![0]).unwrap();
        let ((q0, angle), (inside, _)) = (solve(&first), solve(&deep));
        let nozzle = NozzleTargets::new(&scene, &part, &first).unwrap();
        let checker = CollisionChecker::new(&robot, &nozzle, &part.mesh, &[MARGIN_M]);
        assert!(!checker.within_margin(&q0, angle), "the expert's first pose is clear");
        assert!(checker.collides(&inside, angle, None), "the nozzle is in the part");
        let swung = |by: f64| {
            let mut q = inside.clone();
            q[1] += by;
            q
        };
        let swing = (1..=30)
            .map(|k| 0.05 * f64::from(k))
            .find(|&by| !checker.within_margin(&swung(by), angle) && !checker.within_margin(&swung(-by), angle))
            .expect("the base swings the arm clear to either side");
        assert!(blocked_between(&checker, &swung(-swing), &swung(swing), angle));
        let mut near = q0.clone();
        near[6] += 0.01;
        assert!(!blocked_between(&checker, &q0, &near, angle));
    }

    /// A stroke over the shipped cuboid scene's part with one pose 8 m above it: kept (for the
    /// execution to report) with `Keep`, left out and counted with `LeaveOut`, the stroke's other
    /// poses kept either way.
    #[test]
    fn an_unreachable_pose_is_left_out_only_when_asked() {
        let scene = Scene::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cuboids.toml")).unwrap();
        let part = read_part(&scene).unwrap();
        let mut points: Vec<Point3<f64>> = (0..=40).map(|i| Point3::new(-0.4 + 0.02 * f64::from(i), 0.0, 0.30)).collect();
        points.push(Point3::new(0.0, 0.0, 8.0));
        let n = points.len();
        let path = Trajectory::new(points, Some(vec![-Vector3::z(); n]), vec![0; n]).unwrap();
        let (kept, check) = check_path_on_robot(&scene, &part, &path, UnreachablePoses::Keep).unwrap();
        assert_eq!((kept.len(), check.poses_left_out, check.unreachable_left_out), (n, 0, 0));
        let (kept, check) = check_path_on_robot(&scene, &part, &path, UnreachablePoses::LeaveOut).unwrap();
        assert_eq!((kept.len(), check.poses_left_out, check.unreachable_left_out, check.poses_kept), (n - 1, 1, 1, n - 1));
        assert!(kept.points().iter().all(|p| p.z < 1.0));
        assert!(check.summary("guided").contains("out of its reach (1 of them)"), "{}", check.summary("guided"));
    }

    /// A one-pose stroke spraying straight down at the highest point above the shipped cuboid
    /// scene's part that the arm reaches (found by bisection, to 2 mm): the pose is reachable,
    /// but the retreat up its spray axis is not, so `LeaveOut` leaves it out and counts it, and
    /// `Keep` keeps it; the stroke below it keeps every pose either way. The same pose as the
    /// last of a stroke whose other poses lie below, and as the first of another, is left out
    /// of each, and only it.
    #[test]
    fn a_stroke_end_the_arm_cannot_retreat_from_is_left_out() {
        let scene = Scene::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cuboids.toml")).unwrap();
        let part = read_part(&scene).unwrap();
        let robot = scene.robot.load_model().unwrap();
        let home = home_configuration(&scene, &robot).unwrap();
        let points: Vec<Point3<f64>> = (0..=40).map(|i| Point3::new(-0.4 + 0.02 * f64::from(i), 0.0, 0.30)).collect();
        let below = points.len();
        let path_with = |z: f64| {
            let mut p = points.clone();
            p.push(Point3::new(0.0, 0.0, z));
            let mut strokes = vec![0; below];
            strokes.push(1);
            Trajectory::new(p, Some(vec![-Vector3::z(); below + 1]), strokes).unwrap()
        };
        let reaches = |z: f64| {
            let path = path_with(z);
            let nozzle = NozzleTargets::new(&scene, &part, &path).unwrap();
            solve_path(&robot, &nozzle.targets, &path.strokes(), &home, &IkOptions::default()).failures.is_empty()
        };
        let (mut low, mut high) = (0.3, 8.0);
        assert!(reaches(low) && !reaches(high));
        while high - low > 0.002 {
            let mid = 0.5 * (low + high);
            if reaches(mid) { low = mid } else { high = mid }
        }
        let path = path_with(low);
        let (kept, check) = check_path_on_robot(&scene, &part, &path, UnreachablePoses::LeaveOut).unwrap();
        assert_eq!((kept.len(), check.unreachable_left_out), (below, 1), "the top pose at z = {low:.3} m is left out");
        let (kept, check) = check_path_on_robot(&scene, &part, &path, UnreachablePoses::Keep).unwrap();
        assert_eq!((kept.len(), check.poses_left_out), (below + 1, 0));

        // Strokes 1 and 2: five poses on the line below, and the top pose after them (stroke 1)
        // or before them (stroke 2).
        let top = Point3::new(0.0, 0.0, low);
        let line: Vec<Point3<f64>> = (0..5).map(|i| Point3::new(-0.1 + 0.02 * f64::from(i), 0.0, 0.30)).collect();
        let mut p = points.clone();
        let mut strokes = vec![0; below];
        p.extend(line.iter().copied().chain([top]));
        strokes.extend([1; 6]);
        p.extend([top].into_iter().chain(line.iter().copied()));
        strokes.extend([2; 6]);
        let n = p.len();
        let path = Trajectory::new(p, Some(vec![-Vector3::z(); n]), strokes).unwrap();
        let (kept, check) = check_path_on_robot(&scene, &part, &path, UnreachablePoses::LeaveOut).unwrap();
        assert_eq!((kept.len(), check.unreachable_left_out), (n - 2, 2), "the top pose is left out of both strokes");
        assert!(kept.points().iter().all(|q| q.z < 0.31), "only the top pose");
    }
}
