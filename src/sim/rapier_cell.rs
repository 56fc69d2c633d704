//! The robot cell in rapier3d: the arm as a reduced-coordinate multibody built from covsim's
//! reading of the URDF (its joints, limits and inertias, [`RobotModel`]), stepped at the same
//! timestep as the MuJoCo cell; the part (turned by the turntable) and the turntable's plate as
//! rapier colliders; the robot's link shapes as sensors, so rapier's narrow phase reports where
//! they touch the part without pushing the arm (the MuJoCo cell has contacts disabled too).
//!
//! The arm is driven like the MuJoCo cell, by the computed-torque law of [`super::execute`];
//! the torques are M(q)·q̈ + bias from covsim's Newton–Euler dynamics of the same inertias and
//! are applied as equal and opposite torques (forces, for prismatic joints) on each joint's two
//! links, which is a pure joint torque. rapier's own joint motors were not used: they are
//! velocity constraints with a stiffness and damping, not the servo law, and would not give an
//! error dynamics to compare with MuJoCo's. The multibody is built from `RobotModel` rather than
//! by rapier3d-urdf, which depends on urdf-rs 0.9 (covsim reads 0.10), so both engines see the
//! kinematics covsim's FK and IK use.
//!
//! rapier works in f32; at 2 ms steps over a few minutes of program that costs micrometres.

use ::nalgebra::{Isometry3, Point3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use super::engine::JointEngine;
use crate::geometry::{TriMesh, to_parry_pose};
use crate::robot::{JointKind, RobotModel, ShapeKind};

/// Gravity in the robot's root frame (z up), as in the MuJoCo cell, m/s².
pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Smallest mass given a link, kg, and smallest principal inertia, kg·m²: rapier's multibody
/// inverts every link's mass and inertia. (The shipped arms' links are all far heavier.)
const MIN_LINK_MASS_KG: f64 = 1e-3;
const MIN_LINK_INERTIA_KG_M2: f64 = 1e-6;

/// What the robot must not touch, in its root frame.
pub struct RapierObstacles {
    /// The part's mesh in its own frame.
    pub part: TriMesh,
    /// The part frame in the robot's root frame at simulated time t (the turntable turns it).
    pub part_pose_at: Box<dyn Fn(f64) -> Isometry3<f64>>,
    /// The turntable's plate (root frame), when modelled.
    pub table: Option<TriMesh>,
}

/// The running rapier cell.
pub struct RapierCell {
    world: PhysicsWorld,
    robot: RobotModel,
    /// The link bodies: the root, then the body each joint moves.
    links: Vec<RigidBodyHandle>,
    multibody: MultibodyJointHandle,
    obstacles: Option<(RapierObstacles, RigidBodyHandle)>,
    robot_colliders: Vec<ColliderHandle>,
    /// Whether the part has a collider (a mesh rapier cannot take has none, and then no contacts
    /// are reported rather than none found).
    part_collider: bool,
    time_s: f64,
}

fn f32x3(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

fn mesh_collider(mesh: &TriMesh) -> Option<ColliderBuilder> {
    let vertices = mesh.vertices().iter().map(|p| Vector::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    ColliderBuilder::trimesh(vertices, mesh.faces().to_vec()).ok()
}

/// The rotation taking x onto `axis` (rapier's joint axis is its frames' x).
fn x_onto(axis: &Unit<Vector3<f64>>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), axis)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI))
}

const ROBOT_GROUP: Group = Group::GROUP_1;
const PART_GROUP: Group = Group::GROUP_2;

impl RapierCell {
    /// The arm of `robot` at rest at joint positions `q0`, stepped every `timestep_s`, with the
    /// part and plate of `obstacles` when given.
    pub fn new(robot: &RobotModel, q0: &[f64], timestep_s: f64, obstacles: Option<RapierObstacles>) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = f32x3(&GRAVITY);
        world.integration_parameters.dt = timestep_s as f32;
        let zero = vec![0.0; robot.dof()];
        let frames = robot.joint_frames(&zero);
        let root = world.bodies.insert(RigidBodyBuilder::fixed().build());
        let mut links = vec![root];
        for (i, frame) in frames.iter().enumerate() {
            let body = &robot.inertias[i];
            let inertia = body.inertia_com + ::nalgebra::Matrix3::identity() * MIN_LINK_INERTIA_KG_M2;
            let matrix = Matrix::from_cols_array(&[
                inertia[(0, 0)] as f32,
                inertia[(1, 0)] as f32,
                inertia[(2, 0)] as f32,
                inertia[(0, 1)] as f32,
                inertia[(1, 1)] as f32,
                inertia[(2, 1)] as f32,
                inertia[(0, 2)] as f32,
                inertia[(1, 2)] as f32,
                inertia[(2, 2)] as f32,
            ]);
            let mprops = MassProperties::with_inertia_matrix(
                f32x3(&body.com.coords),
                body.mass_kg.max(MIN_LINK_MASS_KG) as f32,
                matrix,
            );
            let rb = RigidBodyBuilder::dynamic()
                .pose(to_parry_pose(frame))
                .additional_mass_properties(mprops)
                .can_sleep(false)
                .build();
            links.push(world.bodies.insert(rb));
        }
        let mut multibody = None;
        for (i, joint) in robot.joints.iter().enumerate() {
            let align = Isometry3::from_parts(Translation3::identity(), x_onto(&joint.axis));
            let locked = match joint.kind {
                JointKind::Revolute => JointAxesMask::LOCKED_REVOLUTE_AXES,
                JointKind::Prismatic => JointAxesMask::LOCKED_PRISMATIC_AXES,
            };
            let mut builder = GenericJointBuilder::new(locked)
                .local_frame1(to_parry_pose(&(joint.origin * align)))
                .local_frame2(to_parry_pose(&align));
            if joint.lower.is_finite() && joint.upper.is_finite() {
                let axis = match joint.kind {
                    JointKind::Revolute => JointAxis::AngX,
                    JointKind::Prismatic => JointAxis::LinX,
                };
                builder = builder.limits(axis, [joint.lower as f32, joint.upper as f32]);
            }
            let handle = world
                .multibody_joints
                .insert(links[i], links[i + 1], builder.build(), true)
                .expect("a serial chain is a valid multibody");
            multibody.get_or_insert(handle);
        }
        let multibody = multibody.expect("an arm has a joint");
        // The robot's shapes: sensors on their links, meeting only the part's colliders.
        let robot_groups = InteractionGroups::new(ROBOT_GROUP, PART_GROUP, InteractionTestMode::And);
        let quarter = Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2));
        let mut robot_colliders = Vec::new();
        for shape in &robot.shapes {
            let builder = match shape.kind {
                ShapeKind::Box { half_extents: [x, y, z] } => ColliderBuilder::cuboid(x as f32, y as f32, z as f32).position(to_parry_pose(&shape.offset)),
                ShapeKind::Cylinder { radius, half_length } => {
                    ColliderBuilder::cylinder(half_length as f32, radius as f32).position(to_parry_pose(&(shape.offset * quarter)))
                }
                ShapeKind::Capsule { radius, half_length } => ColliderBuilder::capsule_z(half_length as f32, radius as f32).position(to_parry_pose(&shape.offset)),
                ShapeKind::Sphere { radius } => ColliderBuilder::ball(radius as f32).position(to_parry_pose(&shape.offset)),
                ShapeKind::ConvexHull { ref vertices, .. } => {
                    let points: Vec<Vector> = vertices.iter().map(|p| Vector::new(p.x as f32, p.y as f32, p.z as f32)).collect();
                    ColliderBuilder::convex_hull(&points).expect("the loader's hull has volume").position(to_parry_pose(&shape.offset))
                }
            };
            let collider = builder.sensor(true).density(0.0).collision_groups(robot_groups).active_collision_types(ActiveCollisionTypes::all()).build();
            let parent = links[shape.joint.map_or(0, |j| j + 1)];
            robot_colliders.push(world.colliders.insert_with_parent(collider, parent, &mut world.bodies));
        }
        let part_groups = InteractionGroups::new(PART_GROUP, ROBOT_GROUP, InteractionTestMode::And);
        let mut part_collider = false;
        let obstacles = obstacles.map(|o| {
            let body = world
                .bodies
                .insert(RigidBodyBuilder::kinematic_position_based().pose(to_parry_pose(&(o.part_pose_at)(0.0))).build());
            if let Some(c) = mesh_collider(&o.part) {
                world.colliders.insert_with_parent(c.collision_groups(part_groups).build(), body, &mut world.bodies);
                part_collider = true;
            }
            if let Some(c) = o.table.as_ref().and_then(mesh_collider) {
                world.colliders.insert(c.collision_groups(part_groups).build());
            }
            (o, body)
        });
        let mut cell = Self {
            world,
            robot: robot.clone(),
            links,
            multibody,
            obstacles,
            robot_colliders,
            part_collider,
            time_s: 0.0,
        };
        cell.set_configuration(q0);
        cell
    }

    /// Puts the arm at rest at `q` (from its zero configuration).
    fn set_configuration(&mut self, q: &[f64]) {
        let (mb, _) = self.world.multibody_joints.get_mut(self.multibody).expect("the arm's multibody");
        // The root's joint turns fixed (its body is) on the first forward kinematics.
        mb.forward_kinematics(&self.world.bodies, true);
        let current = joint_coordinates(mb, &self.robot);
        let displacement: Vec<f32> = q.iter().zip(&current).map(|(a, b)| (a - b) as f32).collect();
        mb.apply_displacements(&displacement);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, false);
    }
}

/// The joint coordinates of the arm's multibody, in the robot's order (link k + 1 is joint k).
fn joint_coordinates(mb: &Multibody, robot: &RobotModel) -> Vec<f64> {
    robot
        .joints
        .iter()
        .enumerate()
        .map(|(k, j)| {
            let coords = mb.link(k + 1).expect("a link per joint").joint().coords();
            f64::from(match j.kind {
                JointKind::Revolute => coords[3],
                JointKind::Prismatic => coords[0],
            })
        })
        .collect()
}

impl JointEngine for RapierCell {
    fn time_s(&self) -> f64 {
        self.time_s
    }

    fn state(&self) -> (Vec<f64>, Vec<f64>) {
        let (mb, _) = self.world.multibody_joints.get(self.multibody).expect("the arm's multibody");
        let q = joint_coordinates(mb, &self.robot);
        let v = (0..self.robot.dof())
            .map(|k| f64::from(mb.joint_velocity(mb.link(k + 1).expect("a link per joint"))[0]))
            .collect();
        (q, v)
    }

    fn nozzle(&self) -> Isometry3<f64> {
        let body = &self.world.bodies[*self.links.last().expect("an arm has links")];
        let pose = body.position();
        let (t, r) = (pose.translation, pose.rotation);
        let frame = Isometry3::from_parts(
            Translation3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
            UnitQuaternion::new_normalize(Quaternion::new(f64::from(r.w), f64::from(r.x), f64::from(r.y), f64::from(r.z))),
        );
        frame * self.robot.tool_offset
    }

    fn computed_torques(&mut self, accelerations: &[f64]) -> Vec<f64> {
        let (q, v) = self.state();
        self.robot.inverse_dynamics(&q, &v, accelerations, &GRAVITY)
    }

    fn step(&mut self, torques: &[f64]) {
        let (q, _) = self.state();
        let frames = self.robot.joint_frames(&q);
        for h in &self.links {
            // rapier keeps user forces and torques until reset, each by its own call.
            let body = &mut self.world.bodies[*h];
            body.reset_forces(false);
            body.reset_torques(false);
        }
        for (k, joint) in self.robot.joints.iter().enumerate() {
            let axis = frames[k].rotation * joint.axis.into_inner() * torques[k];
            let (parent, child) = (self.links[k], self.links[k + 1]);
            match joint.kind {
                JointKind::Revolute => {
                    self.world.bodies[child].add_torque(f32x3(&axis), true);
                    self.world.bodies[parent].add_torque(f32x3(&-axis), true);
                }
                JointKind::Prismatic => {
                    // Both forces at one point: no couple on the joints above.
                    let at = f32x3(&Point3::from(frames[k].translation.vector).coords);
                    self.world.bodies[child].add_force_at_point(f32x3(&axis), at, true);
                    self.world.bodies[parent].add_force_at_point(f32x3(&-axis), at, true);
                }
            }
        }
        self.time_s += f64::from(self.world.integration_parameters.dt);
        if let Some((o, body)) = &self.obstacles {
            let pose = (o.part_pose_at)(self.time_s);
            self.world.bodies[*body].set_next_kinematic_position(to_parry_pose(&pose));
        }
        self.world.step();
    }

    /// rapier finds contacts at the start of its step, so this is the contact of the poses one
    /// step (2 ms) before the current state.
    fn part_contact(&self) -> Option<bool> {
        if !self.part_collider {
            return None;
        }
        Some(self.robot_colliders.iter().any(|&c| self.world.narrow_phase.intersection_pairs_with(c).any(|(_, _, hit)| hit)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{BodyInertia, Joint};
    use ::nalgebra::Matrix3;

    fn shipped() -> RobotModel {
        let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280_rail.urdf");
        RobotModel::from_urdf(&urdf, "nozzle").unwrap()
    }

    /// A point mass `mass_kg` on a massless arm of `length_m` about y.
    pub(super) fn pendulum(length_m: f64, mass_kg: f64) -> RobotModel {
        RobotModel {
            name: "pendulum".into(),
            root_link: "base".into(),
            tool_link: "tip".into(),
            joints: vec![Joint {
                name: "j".into(),
                kind: JointKind::Revolute,
                origin: Isometry3::identity(),
                axis: Unit::new_normalize(Vector3::y()),
                lower: -f64::INFINITY,
                upper: f64::INFINITY,
                max_velocity: 10.0,
            }],
            tool_offset: Isometry3::translation(length_m, 0.0, 0.0),
            shapes: Vec::new(),
            link_frames: Vec::new(),
            inertias: vec![BodyInertia {
                mass_kg,
                com: Point3::new(length_m, 0.0, 0.0),
                inertia_com: Matrix3::identity() * 1e-6,
            }],
            unchecked_links: Vec::new(),
            held_joints: Vec::new(),
        }
    }

    /// At rest, the multibody's nozzle is where covsim's forward kinematics puts it.
    #[test]
    fn the_static_arm_has_covsims_forward_kinematics() {
        let robot = shipped();
        let q = [0.4, 0.3, -0.2, 0.5, 0.7, -0.6, 1.1];
        let cell = RapierCell::new(&robot, &q, 0.002, None);
        let (ours, theirs) = (robot.tool_pose(&q), cell.nozzle());
        let d = (ours.translation.vector - theirs.translation.vector).norm();
        assert!(d < 2e-6, "{d} m apart");
        assert!(ours.rotation.angle_to(&theirs.rotation) < 2e-6);
        let (back, _) = cell.state();
        assert!(back.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-6), "{back:?}");
    }

    /// Unactuated, a point pendulum released 0.1 rad from hanging swings with the small-angle
    /// period 2π√(l/g) (to 0.2 %: the amplitude adds 0.06 %).
    #[test]
    fn a_free_pendulum_swings_with_its_textbook_period() {
        let (l, dt) = (0.5, 0.001);
        let robot = pendulum(l, 2.0);
        // q = π/2 hangs the arm straight down (+x turned to −z).
        let mut cell = RapierCell::new(&robot, &[std::f64::consts::FRAC_PI_2 + 0.1], dt, None);
        let mut crossings = Vec::new();
        let mut last = 0.1;
        for _ in 0..6000 {
            cell.step(&[0.0]);
            let offset = cell.state().0[0] - std::f64::consts::FRAC_PI_2;
            if last < 0.0 && offset >= 0.0 {
                crossings.push(cell.time_s());
            }
            last = offset;
        }
        let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
        let expected = std::f64::consts::TAU * (l / 9.81).sqrt();
        assert!((period / expected - 1.0).abs() < 2e-3, "period {period} s, expected {expected} s");
    }

    /// A step of 0.1 rad on the pendulum under the computed-torque servo: the error follows the
    /// critically damped law e(t) = e₀ (1 + ωt) e^(−ωt) (the model is exact, so the law is).
    #[test]
    fn a_servoed_joint_steps_as_the_critically_damped_law_says() {
        let (dt, omega) = (0.001, std::f64::consts::TAU * 5.0);
        let robot = pendulum(0.5, 2.0);
        let mut cell = RapierCell::new(&robot, &[0.0], dt, None);
        let target = 0.1;
        let mut worst = 0.0f64;
        for _ in 0..400 {
            let (q, v) = cell.state();
            let t = cell.time_s();
            let law = target * (1.0 + omega * t) * (-omega * t).exp();
            worst = worst.max(((target - q[0]) - law).abs());
            let wanted = omega * omega * (target - q[0]) - 2.0 * omega * v[0];
            let torques = cell.computed_torques(&[wanted]);
            cell.step(&torques);
        }
        // The step response's largest deviation from the law: a few % of the step from the
        // integrator (semi-implicit Euler at ωΔt = 0.03).
        assert!(worst < 0.03 * target, "deviation {worst} rad");
        assert!((cell.state().0[0] - target).abs() < 1e-3 * target);
    }

    /// Holding the shipped arm still takes exactly the gravity torques: at rest it stays put.
    #[test]
    fn the_shipped_arm_held_by_computed_torque_stays_put() {
        let robot = shipped();
        let q = [0.4, 0.3, -0.2, 0.5, 0.7, -0.6, 1.1];
        let mut cell = RapierCell::new(&robot, &q, 0.002, None);
        for _ in 0..500 {
            let torques = cell.computed_torques(&vec![0.0; robot.dof()]);
            cell.step(&torques);
        }
        let (now, _) = cell.state();
        let drift = now.iter().zip(&q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(drift < 1e-3, "drifted {drift} in 1 s: {now:?}");
    }
}
