//! MuJoCo execution: the cell model, the servo loop that tracks a timed joint path, and the
//! whole painting program in a scene.

mod cell;
mod collision_checker;
pub mod engine;
pub mod engine_comparison;
mod execute;
mod execution_report;
mod fk_agreement;
mod home;
pub mod robot_check;
pub mod motion;
mod nozzle_targets;
pub mod placement;
pub mod program;
pub mod rapier_cell;
pub mod rrt;
mod route;
mod scene_part;
pub mod turntable;
mod verdict;

use std::path::PathBuf;

pub use cell::{Cell, MujocoEngine, ServoOptions, build_cell, mujoco_urdf};
pub use engine::{EngineKind, JointEngine};
pub use rapier_cell::{RapierCell, RapierObstacles};
pub use execute::{ExecutedStep, Execution, execute};
pub use fk_agreement::{FkAgreement, fk_agreement};
pub use verdict::{TRANSITION_SPEED_MARGIN, Verdict};

/// An error building or running the simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The robot could not be loaded.
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotError),
    /// The part could not be loaded from its dataset.
    #[error(transparent)]
    Dataset(#[from] crate::dataset::layout::DatasetError),
    /// The part's mesh could not be read.
    #[error(transparent)]
    Mesh(#[from] crate::geometry::MeshFileError),
    /// The dataset has no such category or sample.
    #[error("{root}: no {what}", root = root.display())]
    MissingSample {
        /// The dataset root.
        root: PathBuf,
        /// What is missing.
        what: String,
    },
    /// A setting or the path would need more than a resource bound allows.
    #[error(transparent)]
    Limit(#[from] crate::limits::ResourceLimit),
    /// The path has no spray directions, which execution needs.
    #[error("the path has no spray directions (give dx,dy,dz columns)")]
    NoDirections,
    /// The scene's home pose has the wrong length.
    #[error(
        "robot.home_deg has {got_deg} values for {revolute} revolute joints and robot.home_mm {got_mm} for {prismatic} prismatic joints"
    )]
    HomeLength {
        /// Values in `home_deg`.
        got_deg: usize,
        /// Revolute joints of the robot.
        revolute: usize,
        /// Values in `home_mm`.
        got_mm: usize,
        /// Prismatic joints of the robot.
        prismatic: usize,
    },
    /// MuJoCo could not build the model.
    #[error("{path}: MuJoCo: {message}", path = path.display())]
    Model {
        /// The robot file.
        path: PathBuf,
        /// MuJoCo's message.
        message: String,
    },
}
