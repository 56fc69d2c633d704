//! Collision checks of the robot's joint configurations against the part as it stands at each
//! turntable angle: the program's transition planner, the robot checks of planned paths and
//! the placement search share them.

use nalgebra::Isometry3;

use super::nozzle_targets::NozzleTargets;
use crate::geometry::{MeshBvh, TriMesh};
use crate::robot::{RobotCollider, RobotModel};

/// Collision checks of joint configurations against the part at a turntable angle: the part's
/// hierarchy is built once in the part's frame and the robot's shapes are moved into it, so a
/// part turning through any number of angles costs no rebuild.
pub struct CollisionChecker<'a> {
    robot: &'a RobotModel,
    collider: RobotCollider,
    /// The shapes grown by each margin asked for, largest first (m each).
    inflated: Vec<(f64, RobotCollider)>,
    /// The part, in its own frame.
    part: MeshBvh,
    /// The turntable's plate, in the robot's root frame (it turns about its own axis).
    table: Option<MeshBvh>,
    placement: &'a NozzleTargets,
}

impl<'a> CollisionChecker<'a> {
    /// A checker of `robot` against `part_mesh` (part frame) placed as `placement` places it,
    /// with the scene's turntable plate, and the robot's shapes grown by each of `margins_m`
    /// (m, largest first; those ≤ 0 are left out) for [`Self::within_margin`] and the routes.
    pub fn new(robot: &'a RobotModel, placement: &'a NozzleTargets, part_mesh: &TriMesh, margins_m: &[f64]) -> Self {
        Self {
            robot,
            collider: RobotCollider::new(robot),
            inflated: margins_m
                .iter()
                .copied()
                .filter(|&m| m > 0.0)
                .map(|m| (m, RobotCollider::inflated(robot, m)))
                .collect(),
            part: MeshBvh::new(part_mesh),
            table: placement.table().map(MeshBvh::new),
            placement,
        }
    }

    fn shapes_touching(&self, collider: &RobotCollider, q: &[f64], angle: f64) -> Vec<usize> {
        let part = (&self.part, self.placement.part_in_root_at(angle).inverse());
        // No allocation: the planner checks thousands of configurations.
        match &self.table {
            Some(table) => collider.colliding_shapes_among(self.robot, q, &[part, (table, Isometry3::identity())]),
            None => collider.colliding_shapes_among(self.robot, q, &[part]),
        }
    }

    /// Indices of the robot's shapes touching the part at `angle` in configuration `q`.
    pub fn colliding_shapes(&self, q: &[f64], angle: f64) -> Vec<usize> {
        self.shapes_touching(&self.collider, q, angle)
    }

    /// Whether `q` comes within the largest margin of the part at `angle`.
    pub fn within_margin(&self, q: &[f64], angle: f64) -> bool {
        // Without a margin there are no inflated shapes: the exact ones.
        self.collides(q, angle, (!self.inflated.is_empty()).then_some(0))
    }

    /// The margins the shapes can be grown by, m, largest first (none for a zero margin).
    pub(super) fn margins_m(&self) -> Vec<f64> {
        self.inflated.iter().map(|(m, _)| *m).collect()
    }

    /// Whether `q` touches the part at `angle`, with the shapes grown by margin number `margin`
    /// of [`Self::margins_m`] (none: the exact shapes). Shared across threads: the program's
    /// routes are searched in parallel.
    pub(super) fn collides(&self, q: &[f64], angle: f64, margin: Option<usize>) -> bool {
        let collider = match margin {
            Some(i) => &self.inflated[i].1,
            None => &self.collider,
        };
        !self.shapes_touching(collider, q, angle).is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::solve_path;
    use crate::scene::Scene;
    use crate::sim::program::load_part;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Moving the robot into the part's frame finds the shapes that moving the part to the
    /// robot (the part's mesh turned and rebuilt at every angle, as before) finds, at turntable
    /// angles on and off the 90° steps, for configurations around the expert's path.
    #[test]
    fn the_part_frame_checks_agree_with_moving_the_part() {
        let scene = Scene::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/shelves.toml")).unwrap();
        let part = load_part(&scene).unwrap();
        let path = part.expert.clone().unwrap();
        let robot = scene.robot.load_model().unwrap();
        let nozzle = NozzleTargets::new(&scene, &part, &path).unwrap();
        let home = crate::sim::program::home_configuration(&scene, &robot).unwrap();
        let joints = solve_path(&robot, &nozzle.targets, &path.strokes(), &home, &Default::default());
        let checker = CollisionChecker::new(&robot, &nozzle, &part.mesh, &[]);
        let collider = RobotCollider::new(&robot);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (mut compared, mut colliding) = (0, 0);
        for angle in [0.0, 0.3, std::f64::consts::FRAC_PI_2, 2.0] {
            let frame = nozzle.part_in_root_at(angle);
            let moved = part.mesh.map_vertices(|p| frame * p);
            let moved = MeshBvh::new(&match nozzle.table() {
                Some(table) => moved.merged(table),
                None => moved,
            });
            for q in joints.positions.iter().step_by(20) {
                let q: Vec<f64> = q.iter().map(|v| v + rng.random_range(-0.6..0.6)).collect();
                let now = checker.colliding_shapes(&q, angle);
                assert_eq!(now, collider.colliding_shapes(&robot, &q, &moved), "at {angle} rad, q = {q:?}");
                compared += 1;
                colliding += usize::from(!now.is_empty());
            }
        }
        assert!(compared > 50 && colliding > 5 && colliding < compared, "{colliding} of {compared} configurations collide");
    }
}
