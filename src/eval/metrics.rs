//! The numbers of one evaluation: the paper's geometric metrics of the planned and of the
//! executed path, the film's, and the execution's.

use serde::Serialize;

use super::PathEvaluation;
use crate::geometry::{Normalization, ScaleSource};
use crate::metrics::execution::{
    FLOW_SCALE_RANGE, FilmSpec, FlowFit, ThicknessCoverage, ThicknessStats, fit_flow, thickness_coverage, thickness_stats,
};
use crate::metrics::geometric::{GeometricMetrics, GeometricOptions, geometric_metrics};
use crate::metrics::spray_pose::SprayPoseMetrics;
use crate::policy::RepairReport;
use crate::scene::Scene;
use crate::sim::robot_check::RobotCheck;
use crate::speed_plan::SpeedPlanReport;
use crate::sim::program::{ExecutionReport, ScenePart};
use crate::trajectory::{Trajectory, TrajectoryError};

/// What the film says.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PaintMetrics {
    /// Faces of the refined part.
    pub faces: usize,
    /// Refinement edge limit, mm.
    pub max_edge_mm: f64,
    /// Spraying instants deposited.
    pub samples: usize,
    /// Area-weighted film statistics over the whole part.
    pub thickness: ThicknessStats,
    /// Thickness-based coverage.
    pub coverage: ThicknessCoverage,
    /// The gun flow that would put the most area in spec on this execution (a what-if, exact
    /// since deposition is linear in the flow; `metrics::execution::fit_flow`).
    pub flow_fit: FlowFit,
    /// Dry-film volume sprayed, cm³.
    pub sprayed_cc: f64,
    /// Landed on the part, cm³.
    pub landed_cc: f64,
    /// Missed the part, cm³.
    pub missed_cc: f64,
    /// Lost to the air (the gun's transfer efficiency), cm³.
    pub lost_cc: f64,
    /// Landed / sprayed.
    pub transfer_efficiency: f64,
    /// Missed / sprayed.
    pub overspray_share: f64,
    /// (landed + missed + lost − sprayed) / sprayed (discretisation check).
    pub balance_error: f64,
    /// Share of the landed film deposited while the robot was in collision: paint that a
    /// real cell would not have put there.
    pub landed_in_collision_share: f64,
}

/// What the execution says.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExecutionMetrics {
    /// The execution report (IK, timing, tracking, collisions, limits).
    pub report: ExecutionReport,
}

/// Everything `covsim eval` writes to metrics.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalMetrics {
    /// Schema version of this file.
    pub schema: u32,
    /// The part's category.
    pub category: String,
    /// Where the path came from.
    pub path_source: String,
    /// Geometric metrics of the planned path (PCD against the reference when given).
    pub planned: GeometricMetrics,
    /// The same metrics of the executed path (executed deposit points at the planned times).
    pub executed: GeometricMetrics,
    /// The film.
    pub paint: PaintMetrics,
    /// The execution.
    pub execution: ExecutionMetrics,
    /// The reference's film metrics, when a reference was given.
    pub reference_paint: Option<PaintMetrics>,
    /// What the check of the part's expert path on the scene's robot left out (none for a mesh
    /// part, which has no expert).
    pub expert_robot_check: Option<RobotCheck>,
    /// The planned poses as the gun meets them: spray angle to the surface normal and the gun
    /// body's clearance (none for a path without directions).
    pub planned_spray_poses: Option<SprayPoseMetrics>,
    /// What the guided planner's bounded repair did to the network's poses (guided paths only).
    pub repair: Option<RepairReport>,
    /// What the check of the guided path on the scene's robot left out (guided paths only).
    pub planned_robot_check: Option<RobotCheck>,
    /// The speed plan that re-timed the path's strokes (`--speed-plan`, and `--planner guided`
    /// by default), with its film model's figures: set them beside the executed film.
    pub speed_plan: Option<SpeedPlanReport>,
}

/// Film metrics of `eval` (sprayed at `flow_cc_min`) against `spec`, with the reference's film
/// for MaskPlanner's rule.
pub fn paint_metrics(
    eval: &PathEvaluation,
    spec: &FilmSpec,
    flow_cc_min: f64,
    max_edge_mm: f64,
    reference_um: Option<&[f64]>,
) -> PaintMetrics {
    let d = &eval.deposition;
    let um: Vec<f64> = d.thickness_m.iter().map(|t| t * 1e6).collect();
    let areas = eval.surface.areas();
    let sprayed = d.sprayed_m3.max(1e-30);
    PaintMetrics {
        faces: areas.len(),
        max_edge_mm,
        samples: eval.samples.len(),
        thickness: thickness_stats(&um, areas),
        coverage: thickness_coverage(&um, areas, spec, reference_um),
        flow_fit: fit_flow(&um, areas, spec, flow_cc_min, FLOW_SCALE_RANGE),
        sprayed_cc: d.sprayed_m3 * 1e6,
        landed_cc: d.landed_m3 * 1e6,
        missed_cc: d.missed_m3 * 1e6,
        lost_cc: d.lost_m3 * 1e6,
        transfer_efficiency: d.landed_m3 / sprayed,
        overspray_share: d.missed_m3 / sprayed,
        balance_error: d.balance_error(),
        landed_in_collision_share: eval.landed_in_collision_m3 / d.landed_m3.max(1e-30),
    }
}

/// All metrics of `eval` on `scene` (and of the reference path's evaluation, when given); the
/// execution's verdict with the scene's film requirements added. `path` is the path `eval`
/// evaluated (its spray-pose metrics were measured with it).
pub fn eval_metrics(
    part: &ScenePart,
    path_source: &str,
    path: &Trajectory,
    eval: &PathEvaluation,
    reference: Option<(&Trajectory, &PathEvaluation)>,
    scene: &Scene,
) -> Result<EvalMetrics, TrajectoryError> {
    debug_assert_eq!(path.len(), eval.executed.len(), "eval_metrics: `path` is not the evaluated path");
    let (spec, max_edge_mm) = (scene.film.spec(), scene.film.max_edge_mm);
    let normalization = Normalization::of_mesh(&part.mesh, ScaleSource::Category(part.category));
    let options = GeometricOptions::default();
    let ref_path = reference.map(|(p, _)| p);
    // Two independent passes, run side by side (each one's numbers do not depend on it).
    let (planned, executed) = rayon::join(
        || geometric_metrics(&part.mesh, path, ref_path, &normalization, &options),
        || geometric_metrics(&part.mesh, &eval.executed, ref_path, &normalization, &options),
    );
    let (planned, executed) = (planned?, executed?);
    let reference_um: Option<Vec<f64>> =
        reference.map(|(_, r)| r.deposition.thickness_m.iter().map(|t| t * 1e6).collect());
    let paint = paint_metrics(eval, &spec, scene.gun.flow_cc_min, max_edge_mm, reference_um.as_deref());
    let mut report = eval.run.report.clone();
    report.verdict = report.verdict.with_film(
        paint.coverage.absolute,
        paint.coverage.in_spec,
        scene.film.min_coverage,
        scene.film.min_in_spec,
    );
    Ok(EvalMetrics {
        schema: 1,
        category: part.category.name().to_string(),
        path_source: path_source.to_string(),
        planned,
        executed,
        paint,
        execution: ExecutionMetrics { report },
        reference_paint: reference.map(|(_, r)| paint_metrics(r, &spec, scene.gun.flow_cc_min, max_edge_mm, None)),
        expert_robot_check: part.expert_robot_check,
        planned_spray_poses: eval.planned_spray_poses,
        repair: None,
        planned_robot_check: None,
        speed_plan: None,
    })
}
