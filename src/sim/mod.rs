//! MuJoCo execution: the cell model and the servo loop that tracks a timed joint path.

mod cell;
mod execute;

use std::path::PathBuf;

pub use cell::{Cell, ServoOptions, build_cell};
pub use execute::{ExecutedStep, Execution, execute};

/// An error building or running the simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// MuJoCo could not build the model.
    #[error("{path}: MuJoCo: {message}", path = path.display())]
    Model {
        /// The robot file.
        path: PathBuf,
        /// MuJoCo's message.
        message: String,
    },
}
