//! The scene's part: its mesh, its category and, where the source has one, the expert path,
//! checked on the scene's robot.

use super::SimError;
use super::robot_check::{RobotCheck, check_path_on_robot};
use crate::dataset::Category;
use crate::dataset::generate::{GenerateOptions, generate_part};
use crate::dataset::layout::open_dataset;
use crate::geometry::{MeshReadOptions, TriMesh, read_mesh};
use crate::scene::{PartSource, Scene};
use crate::trajectory::Trajectory;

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

/// Loads the scene's part; its expert path is checked on the scene's robot
/// ([`check_path_on_robot`]).
pub fn load_part(scene: &Scene) -> Result<ScenePart, SimError> {
    let mut part = load_unchecked_part(scene)?;
    if let Some(expert) = part.expert.take() {
        let (kept, check) = check_path_on_robot(scene, &part, &expert)?;
        part.expert = Some(kept);
        part.expert_robot_check = Some(check);
    }
    Ok(part)
}

fn load_unchecked_part(scene: &Scene) -> Result<ScenePart, SimError> {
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

