//! The robot: its kinematic model from URDF, forward and inverse kinematics, the
//! time-parameterisation of joint paths, and its visual meshes for the log.

mod collision;
mod dynamics;
mod inertia;
mod ik;
mod link_mesh;
mod model;
mod source;
mod timing;
mod urdf_reader;
mod visual;

pub use collision::RobotCollider;
pub use inertia::BodyInertia;
pub use ik::{IkError, IkOptions, JointPath, solve_path, solve_pose};
pub use link_mesh::{PackagePaths, URDF_MESH_OPTIONS, resolve_mesh_uri};
pub use model::{Joint, JointKind, LinkFrame, LinkShape, RobotError, RobotModel, ShapeKind, UncheckedLink};
pub use source::{RobotSource, ToolMount};
pub use timing::{TimedPath, TimingOptions, time_parameterise, time_parameterise_at_speeds};
pub use visual::{DEFAULT_LINK_COLOR, LinkVisual, RobotVisuals, robot_visuals};
