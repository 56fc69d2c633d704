//! A planned path checked on the scene's robot: the expert planner and the guided policy keep
//! the gun, flange and wrist out of the part along the spray axis, but deep in a cavity the
//! forearm follows them in. With a scene the whole arm is known, so every pose is solved by the
//! program's IK and the poses where any of the robot's shapes comes within a margin of the part
//! are left out (their stroke split there), as the planners leave out the poses their own
//! checks block. Poses are left out, never moved.

use super::SimError;
use super::collision_checker::CollisionChecker;
use super::home::home_configuration;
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
        format!(
            "{what}: {} poses left out where the arm would come within {:.0} mm of the part or the turntable ({:.2} m of strokes), {} kept",
            self.poses_left_out,
            MARGIN_M * 1e3,
            self.stroke_length_left_out_m,
            self.poses_kept
        )
    }
}

/// Loads the scene's part; its expert path is checked on the scene's robot
/// ([`check_path_on_robot`]).
pub fn load_part(scene: &Scene) -> Result<ScenePart, SimError> {
    let mut part = read_part(scene)?;
    if let Some(expert) = part.expert.take() {
        let (kept, check) = check_path_on_robot(scene, &part, &expert)?;
        part.expert = Some(kept);
        part.expert_robot_check = Some(check);
    }
    Ok(part)
}

/// Checks rounds: leaving poses out splits strokes, which restarts their IK elsewhere, so the
/// check runs again on what is kept until nothing more is left out.
const ROUNDS: usize = 3;

/// `path` without the poses whose IK solution in `scene` puts any robot shape in the part.
pub fn check_path_on_robot(
    scene: &Scene,
    part: &ScenePart,
    path: &Trajectory,
) -> Result<(Trajectory, RobotCheck), SimError> {
    let robot = scene.robot.load_model()?;
    let home = home_configuration(scene, &robot)?;
    let mut kept = path.clone();
    for _ in 0..ROUNDS {
        let nozzle = NozzleTargets::new(scene, part, &kept)?;
        let checker = CollisionChecker::new(&robot, &nozzle, &part.mesh, MARGIN_M);
        let strokes = kept.strokes();
        let joints = solve_path(
            &robot,
            &nozzle.targets,
            &strokes,
            &home,
            &IkOptions::default(),
        );
        let unsolved: Vec<usize> = joints.failures.iter().map(|(i, _)| *i).collect();
        let mut blocked = vec![false; kept.len()];
        for (range, &angle) in strokes.iter().zip(&nozzle.angles) {
            for i in range.clone() {
                // An unreachable pose is the execution's to report, not the expert's to hide.
                blocked[i] =
                    !unsolved.contains(&i) && checker.within_margin(&joints.positions[i], angle);
            }
        }
        if !blocked.contains(&true) {
            break;
        }
        match kept.keeping(|i| !blocked[i]) {
            Some(next) => kept = next,
            None => break,
        }
    }
    let check = RobotCheck {
        poses_left_out: path.len() - kept.len(),
        poses_kept: kept.len(),
        stroke_length_left_out_m: (path.length(StrokeJoin::WithinStrokes)
            - kept.length(StrokeJoin::WithinStrokes))
        .max(0.0),
    };
    Ok((kept, check))
}
