//! The scene's part: its mesh, its category and, where the source has one, the expert path
//! (checked on the scene's robot by `robot_check::load_part`).

use serde::Serialize;

use super::SimError;
use crate::dataset::Category;
use crate::dataset::generate::{GenerateOptions, generate_part};
use crate::dataset::layout::open_dataset;
use crate::geometry::{MeshReadOptions, TriMesh, read_mesh};
use crate::scene::{PartSource, Scene};
use crate::trajectory::Trajectory;

/// What the robot check left out of a path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RobotCheck {
    /// Poses left out: the arm in their IK solution, or on the move from the pose before, comes
    /// within the margin of the part, or (with
    /// [`UnreachablePoses::LeaveOut`](super::robot_check::UnreachablePoses)) IK finds no solution
    /// for them, or they end a stroke whose approach or retreat IK cannot solve out to the
    /// clearance.
    pub poses_left_out: usize,
    /// Of those, the poses left out because IK found no solution for them or for their approach
    /// or retreat (0 with `UnreachablePoses::Keep`).
    pub unreachable_left_out: usize,
    /// Poses kept.
    pub poses_kept: usize,
    /// Stroke length those poses spanned (to their neighbours within a stroke), m: times the
    /// raster's pass spacing, about the area they would have painted.
    pub stroke_length_left_out_m: f64,
}

/// The scene's part: its mesh (part frame, metres), its category and, where the source has one,
/// the expert path.
pub struct ScenePart {
    /// The mesh.
    pub mesh: TriMesh,
    /// The category.
    pub category: Category,
    /// The expert (or dataset) demonstration, checked on the scene's robot.
    pub expert: Option<Trajectory>,
    /// What that check left out of it.
    pub expert_robot_check: Option<RobotCheck>,
}

/// Reads the scene's part: its mesh, category and expert path as the source has them, not yet
/// checked on the robot (`robot_check::load_part` does that).
pub(super) fn read_part(scene: &Scene) -> Result<ScenePart, SimError> {
    Ok(match &scene.part.source {
        PartSource::Procedural {
            category,
            seed,
            index,
        } => {
            let options = GenerateOptions {
                seed: *seed,
                ..Default::default()
            };
            let part = generate_part(*category, *index, &options);
            ScenePart {
                mesh: part.mesh,
                category: *category,
                expert: Some(part.trajectory),
                expert_robot_check: None,
            }
        }
        PartSource::Dataset { root, category, id } => {
            let dirs = open_dataset(root)?;
            let dir = dirs
                .iter()
                .find(|d| d.name == category.name())
                .ok_or_else(|| SimError::MissingSample {
                    root: root.clone(),
                    what: category.name().to_string(),
                })?;
            let sample = dir.load(id)?;
            ScenePart {
                mesh: sample.mesh,
                category: *category,
                expert: Some(sample.trajectory),
                expert_robot_check: None,
            }
        }
        PartSource::Mesh {
            file,
            unit,
            category,
        } => {
            let mesh = read_mesh(
                file,
                &MeshReadOptions {
                    unit: *unit,
                    ..Default::default()
                },
            )?;
            ScenePart {
                mesh,
                category: *category,
                expert: None,
                expert_robot_check: None,
            }
        }
    })
}

