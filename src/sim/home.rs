//! The scene's home pose as a joint configuration of its robot.

use super::SimError;
use crate::robot::{JointKind, RobotModel};
use crate::scene::Scene;

/// The scene's home configuration in the robot's joint order and units (rad, m): revolute joints
/// from `robot.home_deg`, prismatic ones from `robot.home_mm`.
pub fn home_configuration(scene: &Scene, robot: &RobotModel) -> Result<Vec<f64>, SimError> {
    let revolute = robot
        .joints
        .iter()
        .filter(|j| j.kind == JointKind::Revolute)
        .count();
    let prismatic = robot.dof() - revolute;
    let (deg, mm) = (&scene.robot.home_deg, &scene.robot.home_mm);
    if deg.len() != revolute || mm.len() != prismatic {
        return Err(SimError::HomeLength {
            got_deg: deg.len(),
            revolute,
            got_mm: mm.len(),
            prismatic,
        });
    }
    let (mut deg, mut mm) = (deg.iter(), mm.iter());
    Ok(robot
        .joints
        .iter()
        .map(|j| match j.kind {
            JointKind::Revolute => deg.next().expect("counted").to_radians(),
            JointKind::Prismatic => mm.next().expect("counted") * 1e-3,
        })
        .collect())
}
