//! The robot: its kinematic model from URDF, forward kinematics and inverse kinematics.

mod ik;
mod model;

pub use ik::{IkError, IkOptions, JointPath, solve_path, solve_pose};
pub use model::{Joint, JointKind, RobotError, RobotModel};
