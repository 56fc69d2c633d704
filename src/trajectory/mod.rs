//! Spray trajectories: ordered poses in strokes, PaintNet's orientation convention, resampling,
//! the strokes' order and file formats.

pub mod euler;
pub mod formats;
mod path;
mod resample;
mod sequence;

pub use formats::{
    PaintNetVariant, PathFileError, PathFormat, PathWriteOptions, read_path, write_path,
};
pub use path::{Pose, StrokeJoin, Trajectory, TrajectoryError};
pub use resample::{resample_equal_arc_length, resampled_poses, try_resample_equal_arc_length};
pub use sequence::{TURN_M_PER_RAD, sequence_strokes, move_cost_between_strokes};
