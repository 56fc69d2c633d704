//! Whole paths from meshes or dataset parts: point clouds, batched rollouts, tokens back to
//! part-frame trajectories.

use super::guided::{GuideSurface, GuidedOptions, RepairReport, lead_past_edges, plan_tokens_guided};
use super::data::PolicyPart;
use super::model::{Policy, PolicyError};
use super::sample::{Oracle, PlanOptions, plan_tokens};
use super::surface_features::PartSurface;
use super::tokens::{tokens_to_path, tokens_to_path_kept};
use crate::dataset::Category;
use crate::geometry::{MeshBvh, Normalization, PointCloudOptions, ScaleSource, TriMesh, sample_point_cloud};
use crate::trajectory::{TURN_M_PER_RAD, Trajectory, sequence_strokes};

/// The input cloud of a learned planner: `points` farthest points of the mesh (part frame) in
/// its normalised space, seeded.
pub fn normalised_cloud(mesh: &TriMesh, normalization: &Normalization, points: usize, seed: u64) -> Vec<[f32; 3]> {
    sample_point_cloud(
        &normalization.normalize_mesh(mesh),
        &PointCloudOptions {
            num_points: points,
            seed,
            ..Default::default()
        },
    )
    .iter()
    .map(|p| [p.x as f32, p.y as f32, p.z as f32])
    .collect()
}

/// Each mesh's normalisation (vertex mean, category scale) and its normalised farthest-point
/// cloud of the policy's size, seeded by `seed`.
fn normalised_inputs(policy: &Policy, meshes: &[(&TriMesh, Category)], seed: u64) -> (Vec<Normalization>, Vec<Vec<[f32; 3]>>) {
    let normalizations: Vec<Normalization> = meshes
        .iter()
        .map(|(m, c)| Normalization::of_mesh(m, ScaleSource::Category(*c)))
        .collect();
    let clouds = meshes
        .iter()
        .zip(&normalizations)
        .map(|((m, _), n)| normalised_cloud(m, n, policy.config.points, seed))
        .collect();
    (normalizations, clouds)
}

/// Plans a path for each mesh (part frame, metres) of its category. The point cloud is the
/// farthest-point cloud of the normalised mesh, seeded by `options.seed`. `None` where the policy
/// produced nothing usable.
pub fn plan_meshes(
    policy: &Policy,
    meshes: &[(&TriMesh, Category)],
    options: &PlanOptions,
) -> Result<Vec<Option<Trajectory>>, PolicyError> {
    let (normalizations, clouds) = normalised_inputs(policy, meshes, options.seed);
    let surfaces = part_surfaces(policy, meshes.iter().zip(&normalizations).map(|((m, _), n)| Some(PartSurface::new(&n.normalize_mesh(m)))), "mesh")?;
    let tokens = plan_tokens(policy, &clouds, &surfaces, None, options)?;
    Ok(tokens
        .iter()
        .zip(&normalizations)
        .map(|(t, n)| tokens_to_path(t, n, policy.config.spacing, true))
        .collect())
}

/// The parts' surfaces (`None` where a part has no mesh) for a model that reads surface
/// features, built only then (none for one that does not); a part without its mesh is an error.
fn part_surfaces(policy: &Policy, surfaces: impl Iterator<Item = Option<PartSurface>>, what: &str) -> Result<Vec<PartSurface>, PolicyError> {
    if !policy.config.surface_features {
        return Ok(Vec::new());
    }
    surfaces
        .enumerate()
        .map(|(i, s)| s.ok_or_else(|| PolicyError::features_need_mesh(format!("{what} {i}"))))
        .collect()
}

/// A path of the guided planner with what its bounded repair did.
#[derive(Debug, Clone, PartialEq)]
pub struct GuidedPath {
    /// The path (part frame), rejected poses left out, its strokes in the order painted
    /// ([`GuidedOptions::sequence_strokes`]).
    pub path: Trajectory,
    /// How far the network's poses were moved, and how many were rejected.
    pub repair: RepairReport,
}

/// [`plan_meshes`] with surface guidance, the bounded repair and the execution-aware choice
/// among candidates at every chunk ([`super::guided`]), the strokes then reordered to shorten
/// the moves between them unless `guided.sequence_strokes` is off.
pub fn plan_meshes_guided(
    policy: &Policy,
    meshes: &[(&TriMesh, Category)],
    options: &PlanOptions,
    guided: &GuidedOptions,
) -> Result<Vec<Option<GuidedPath>>, PolicyError> {
    let (normalizations, clouds) = normalised_inputs(policy, meshes, options.seed);
    let surfaces: Vec<GuideSurface> = meshes
        .iter()
        .zip(&normalizations)
        .map(|((m, _), n)| GuideSurface::new(&n.normalize_mesh(m), n.scale_m, guided.spray_radius))
        .collect();
    let plans = plan_tokens_guided(policy, &clouds, &surfaces, options, guided)?;
    Ok(plans
        .iter()
        .zip(&normalizations)
        .zip(meshes)
        .map(|((plan, n), (mesh, _))| {
            let path = tokens_to_path_kept(&plan.tokens, Some(&plan.fates), n, policy.config.spacing, true)?;
            let mut repair = plan.report(n.scale_m, guided);
            let path = if guided.edge_leads {
                let (led, report) = lead_past_edges(&path, &MeshBvh::new(mesh), guided);
                repair.edge_leads = report;
                led
            } else {
                path
            };
            Some(GuidedPath {
                path: if guided.sequence_strokes { sequence_strokes(&path, guided.standoff_m, TURN_M_PER_RAD) } else { path },
                repair,
            })
        })
        .collect())
}

/// Plans dataset parts from their cached clouds; with `oracle`, the authors' evaluation
/// shortcuts (first token and length from the ground truth).
pub fn plan_parts(
    policy: &Policy,
    parts: &[PolicyPart],
    options: &PlanOptions,
    oracle: bool,
) -> Result<Vec<Option<Trajectory>>, PolicyError> {
    let clouds: Vec<Vec<[f32; 3]>> = parts
        .iter()
        .map(|p| p.points[..policy.config.points.min(p.points.len())].to_vec())
        .collect();
    let oracles: Option<Vec<Oracle>> = oracle.then(|| {
        parts
            .iter()
            .map(|p| Oracle {
                first_token: p.tokens[0],
                tokens: p.tokens.len(),
            })
            .collect()
    });
    let surfaces = part_surfaces(policy, parts.iter().map(|p| p.mesh.as_ref().map(PartSurface::new)), "dataset part")?;
    let tokens = plan_tokens(policy, &clouds, &surfaces, oracles.as_deref(), options)?;
    Ok(tokens
        .iter()
        .zip(parts)
        .map(|(t, p)| tokens_to_path(t, &p.normalization, policy.config.spacing, !oracle))
        .collect())
}
