//! Collision checks of the robot's joint configurations against the part as it stands at each
//! turntable angle: the program's transition planner, the robot checks of planned paths and
//! the placement search share them.

use crate::geometry::MeshBvh;
use crate::robot::{RobotCollider, RobotModel};

/// Collision checks of joint configurations against the part at a turntable angle, with the
/// meshes built once per angle.
pub struct CollisionChecker<'a> {
    robot: &'a RobotModel,
    collider: RobotCollider,
    /// The shapes grown by the planning margin.
    inflated: RobotCollider,
    /// Whether the planner's checks use the grown shapes.
    pub(super) use_margin: bool,
    placements: Vec<(f64, MeshBvh)>,
    place: &'a dyn Fn(f64) -> MeshBvh,
}

impl<'a> CollisionChecker<'a> {
    /// A checker of `robot` against the part placed by `place(angle)`; the planner keeps
    /// `margin_m` from the part where it can.
    pub fn new(robot: &'a RobotModel, place: &'a dyn Fn(f64) -> MeshBvh, margin_m: f64) -> Self {
        Self {
            robot,
            collider: RobotCollider::new(robot),
            inflated: RobotCollider::inflated(robot, margin_m),
            use_margin: false,
            placements: Vec::new(),
            place,
        }
    }

    /// Indices of the robot's shapes touching the part at `angle` in configuration `q`.
    pub fn colliding_shapes(&mut self, q: &[f64], angle: f64) -> Vec<usize> {
        let i = self.placement(angle);
        self.collider.colliding_shapes(self.robot, q, &self.placements[i].1)
    }

    /// The part's placement at `angle`, built on first use.
    fn placement(&mut self, angle: f64) -> usize {
        // Angles are compared to a microradian so that repeated angles share their mesh.
        let key = (angle * 1e6).round() / 1e6;
        match self.placements.iter().position(|(a, _)| *a == key) {
            Some(i) => i,
            None => {
                self.placements.push((key, (self.place)(key)));
                self.placements.len() - 1
            }
        }
    }

    /// Whether `q` comes within the margin of the part at `angle`.
    pub fn within_margin(&mut self, q: &[f64], angle: f64) -> bool {
        let i = self.placement(angle);
        !self.inflated.colliding_shapes(self.robot, q, &self.placements[i].1).is_empty()
    }

    /// Whether `q` touches the part at `angle` (with the margin while the planner uses it).
    pub(super) fn collides(&mut self, q: &[f64], angle: f64) -> bool {
        let i = self.placement(angle);
        let collider = if self.use_margin { &self.inflated } else { &self.collider };
        !collider.colliding_shapes(self.robot, q, &self.placements[i].1).is_empty()
    }
}
