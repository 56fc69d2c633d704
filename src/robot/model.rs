//! The kinematic chain of an arm: the movable joints from the root link to the tool frame with
//! their limits, the links' collision shapes and where they ride, and the chain's forward
//! kinematics and Jacobian. Read from URDF by `urdf_reader.rs`.

use std::path::PathBuf;

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::BodyInertia;

/// An error loading a robot.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The URDF could not be read or parsed.
    #[error("{path}: {message}", path = path.display())]
    Urdf {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The tool link is not in the URDF.
    #[error("{path}: no link named '{link}'", path = path.display())]
    MissingLink {
        /// The file.
        path: PathBuf,
        /// The link asked for.
        link: String,
    },
    /// A joint type the chain cannot hold.
    #[error("{path}: joint '{joint}' is of type {kind}; only revolute, continuous, prismatic and fixed are supported",
            path = path.display())]
    UnsupportedJoint {
        /// The file.
        path: PathBuf,
        /// The joint.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// A collision shape with a non-finite origin or a size that is not positive and finite.
    #[error("{path}: link '{link}': collision shape {problem}", path = path.display())]
    BadShape {
        /// The file.
        path: PathBuf,
        /// The link.
        link: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A joint whose limits, axis or origin cannot move a robot.
    #[error("{path}: joint '{joint}': {problem}", path = path.display())]
    BadJoint {
        /// The file.
        path: PathBuf,
        /// The joint.
        joint: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The scene's `robot.tool` cannot be mounted.
    #[error("{path}: {problem}", path = path.display())]
    BadTool {
        /// The URDF.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A link's collision mesh cannot be found or read.
    #[error("{path}: link '{link}': collision mesh {problem}", path = path.display())]
    CollisionMesh {
        /// The file.
        path: PathBuf,
        /// The link.
        link: String,
        /// What is wrong: the URI and where it was looked for, or the mesh file's error.
        problem: String,
    },
    /// The joints from the tool link up to the root come back to a link already passed.
    #[error("{path}: the joints form a cycle through link '{link}'", path = path.display())]
    Cycle {
        /// The file.
        path: PathBuf,
        /// A link on the cycle.
        link: String,
    },
}


/// How a joint moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, radians.
    Revolute,
    /// Translation along the axis, metres.
    Prismatic,
}

/// One movable joint of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Pose of the joint frame in the previous joint's (moved) frame, including any fixed joints
    /// in between.
    pub origin: Isometry3<f64>,
    /// Unit axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Lower position limit (rad or m).
    pub lower: f64,
    /// Upper position limit (rad or m).
    pub upper: f64,
    /// Speed limit (rad/s or m/s).
    pub max_velocity: f64,
}

impl Joint {
    /// The range random configurations are drawn from: its limits, a continuous or wider
    /// revolute joint cut to one turn (−π, π].
    pub fn sampling_range(&self) -> (f64, f64) {
        (self.lower.max(-std::f64::consts::PI), self.upper.min(std::f64::consts::PI))
    }
}

/// A collision shape of a link (URDF `<collision>`).
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeKind {
    /// A box with these half-extents, m.
    Box {
        /// Half-extents along the shape's x, y, z.
        half_extents: [f64; 3],
    },
    /// A cylinder along the shape's z axis.
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Half of the length, m.
        half_length: f64,
    },
    /// A capsule along the shape's z axis.
    Capsule {
        /// Radius, m.
        radius: f64,
        /// Half of the cylinder part's length, m.
        half_length: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius, m.
        radius: f64,
    },
    /// The convex hull of a collision mesh (URDF `<mesh>`, scaled): its vertices in the shape's
    /// frame, m (see `link_mesh` for why a hull).
    ConvexHull {
        /// The hull's vertices.
        vertices: Arc<[Point3<f64>]>,
        /// The mesh file it was made from.
        file: PathBuf,
    },
}

/// A link that moves with the arm but is not checked for collisions, and why.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct UncheckedLink {
    /// The link.
    pub link: String,
    /// Why it is not checked.
    pub reason: String,
}

/// A collision shape and where it rides.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkShape {
    /// The link it belongs to.
    pub link: String,
    /// The movable joint whose frame carries it (`None`: the root link).
    pub joint: Option<usize>,
    /// Pose of the shape in that frame.
    pub offset: Isometry3<f64>,
    /// The shape.
    pub kind: ShapeKind,
}

/// Where a modelled link rides: on the frame of a movable joint (none: the root), at a fixed
/// offset from it.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkFrame {
    /// The link.
    pub link: String,
    /// The movable joint whose frame carries it (none: the root frame).
    pub joint: Option<usize>,
    /// The link's origin in that frame.
    pub offset: Isometry3<f64>,
}

/// A serial arm: the movable joints from the root to the tool frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// The robot's name.
    pub name: String,
    /// The root link.
    pub root_link: String,
    /// The tool link (the nozzle TCP).
    pub tool_link: String,
    /// The movable joints, root first.
    pub joints: Vec<Joint>,
    /// Pose of the tool frame in the last joint's frame (the fixed joints after it).
    pub tool_offset: Isometry3<f64>,
    /// The collision shapes of the chain's links.
    pub shapes: Vec<LinkShape>,
    /// The mass each movable joint moves (its child link and the links fixed to it), in the
    /// joint's frame; one per joint.
    pub inertias: Vec<BodyInertia>,
    /// Links with geometry that the collision check cannot see: on the chain with a visual
    /// but no collision geometry, or off the root → tool chain (not modelled). A verdict
    /// names them; it never passes over them.
    pub unchecked_links: Vec<UncheckedLink>,
    /// Movable joints off the root → tool chain (grippers, fingers, a second arm), held at
    /// their zero: the links behind them ride, checked, with the chain link they hang from.
    pub held_joints: Vec<String>,
    /// Every modelled link (the chain's and those riding on it) and where it rides, root first.
    pub link_frames: Vec<LinkFrame>,
}

impl RobotModel {
    /// The links whose collision shapes the check uses, each once, root first.
    pub fn checked_links(&self) -> Vec<String> {
        let mut links: Vec<String> = Vec::new();
        for s in &self.shapes {
            if !links.contains(&s.link) {
                links.push(s.link.clone());
            }
        }
        links
    }

    /// Number of movable joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Whether `q` respects every position limit.
    pub fn within_limits(&self, q: &[f64]) -> bool {
        self.joints
            .iter()
            .zip(q)
            .all(|(j, &v)| j.lower <= v && v <= j.upper)
    }

    /// The tool pose (root frame) at joint positions `q`.
    pub fn tool_pose(&self, q: &[f64]) -> Isometry3<f64> {
        self.joint_frames(q)
            .last()
            .copied()
            .unwrap_or_else(Isometry3::identity)
            * self.tool_offset
    }

    /// The frame of every joint after it has moved by `q` (root frame): `frames[i]` is the pose
    /// of joint `i`'s child link origin.
    pub fn joint_frames(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        assert_eq!(
            q.len(),
            self.dof(),
            "{} joint positions for {} joints",
            q.len(),
            self.dof()
        );
        let mut t = Isometry3::identity();
        self.joints
            .iter()
            .zip(q)
            .map(|(j, &v)| {
                let motion = match j.kind {
                    JointKind::Revolute => Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_axis_angle(&j.axis, v),
                    ),
                    JointKind::Prismatic => Isometry3::from_parts(
                        Translation3::from(j.axis.into_inner() * v),
                        UnitQuaternion::identity(),
                    ),
                };
                t = t * j.origin * motion;
                t
            })
            .collect()
    }

    /// The pose (root frame) of a frame riding on `joint` (none: the root) at `offset`, given
    /// the joint frames of [`Self::joint_frames`].
    pub fn riding_pose(frames: &[Isometry3<f64>], joint: Option<usize>, offset: &Isometry3<f64>) -> Isometry3<f64> {
        joint.map_or(Isometry3::identity(), |j| frames[j]) * offset
    }

    /// The pose of every collision shape (root frame) at joint positions `q`.
    pub fn shape_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let frames = self.joint_frames(q);
        self.shapes
            .iter()
            .map(|s| Self::riding_pose(&frames, s.joint, &s.offset))
            .collect()
    }

    /// The geometric Jacobian of the tool frame origin (root frame), 6 × dof: rows 0–2 linear,
    /// rows 3–5 angular velocity.
    pub fn jacobian(&self, q: &[f64]) -> nalgebra::Matrix6xX<f64> {
        let frames = self.joint_frames(q);
        let tool = frames.last().copied().unwrap_or_else(Isometry3::identity) * self.tool_offset;
        let p = tool.translation.vector;
        let mut jac = nalgebra::Matrix6xX::zeros(self.dof());
        for (i, (j, f)) in self.joints.iter().zip(&frames).enumerate() {
            let axis = f.rotation * j.axis.into_inner();
            let (lin, ang) = match j.kind {
                JointKind::Revolute => (axis.cross(&(p - f.translation.vector)), axis),
                JointKind::Prismatic => (axis, Vector3::zeros()),
            };
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
        }
        jac
    }
}
