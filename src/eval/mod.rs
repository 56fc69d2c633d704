//! `covsim eval`: a path executed in a scene, the paint it deposits, and the geometric and
//! execution-aware metrics side by side.

mod metrics;

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Unit, Vector3};

pub use metrics::{EvalMetrics, ExecutionMetrics, PaintMetrics, eval_metrics};

use crate::geometry::{refine_to_max_edge, refined_faces_bound};
use crate::limits::{MAX_FILM_FACES, ResourceLimit};
use crate::metrics::spray_pose::{SprayPoseMetrics, spray_pose_metrics};
use crate::scene::Scene;
use crate::sim::SimError;
use crate::sim::program::{ProgramRun, ProgramTimings, ScenePart, run_program};
use crate::spray::{ConeQuadrature, Deposition, GunBody, PaintSurface, SprayGun, SpraySample, SweepOptions, deposit};
use crate::trajectory::Trajectory;

/// A path run through the whole harness.
pub struct PathEvaluation {
    /// The execution.
    pub run: ProgramRun,
    /// The part refined for deposition.
    pub surface: PaintSurface,
    /// The gun.
    pub gun: SprayGun,
    /// The film.
    pub deposition: Deposition,
    /// Of the film's volume, what was deposited while the robot was in collision (not to be
    /// trusted), m³.
    pub landed_in_collision_m3: f64,
    /// The spray samples the film came from (part frame).
    pub samples: Vec<SpraySample>,
    /// The executed path: the executed deposit point and spray axis at each pose's planned time
    /// (part frame), with the planned strokes.
    pub executed: Trajectory,
    /// The planned poses as the gun meets them (none for a path without directions): they do
    /// not depend on the run, so they are measured beside it.
    pub planned_spray_poses: Option<SprayPoseMetrics>,
    /// Wall time of each phase.
    pub timings: EvalTimings,
}

/// Wall time of each phase of [`evaluate_path`], s (`covsim bench eval` reports them).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct EvalTimings {
    /// The program: IK, motion planning, stepping, collision checks.
    pub program: ProgramTimings,
    /// Refining the part's mesh and indexing it for deposition, then the planned poses'
    /// spray-pose metrics (beside the program, on another thread: not part of the eval's wall
    /// time unless the program is shorter).
    pub surface_s: f64,
    /// Spray samples from the executed steps, and the executed path.
    pub samples_s: f64,
    /// Depositing the film (and the paint landed in collision).
    pub deposition_s: f64,
}

/// The part frame in the robot's root frame while stroke `k` is painted.
fn part_frame(run: &ProgramRun, stroke: usize) -> Isometry3<f64> {
    run.nozzle.part_in_root_at(run.nozzle.angles[stroke])
}

/// Spray samples from the executed steps: one per `scene.film.deposition_interval_s`, only while a
/// stroke is painted, nozzle pose in the part frame.
pub fn spray_samples(scene: &Scene, path: &Trajectory, run: &ProgramRun) -> Vec<SpraySample> {
    let strokes = path.strokes();
    let stride =
        ((scene.film.deposition_interval_s / scene.sim.timestep_s).round() as usize).max(1);
    let duration_s = stride as f64 * scene.sim.timestep_s;
    let frames: Vec<Isometry3<f64>> = (0..strokes.len())
        .map(|k| part_frame(run, k).inverse())
        .collect();
    run.execution
        .steps
        .iter()
        .step_by(stride)
        .filter_map(|step| {
            let k = run.painting_stroke(&strokes, step.time_s)?;
            let nozzle = frames[k] * step.nozzle;
            Some(SpraySample {
                time_s: step.time_s,
                nozzle: Point3::from(nozzle.translation.vector),
                axis: Unit::new_normalize(nozzle.rotation * Vector3::x()),
                duration_s,
                flow_scale: run.stroke_flow_scales[k],
            })
        })
        .collect()
}

/// The executed deposit point and spray axis at every pose's planned time, part frame.
fn executed_path(scene: &Scene, path: &Trajectory, run: &ProgramRun) -> Trajectory {
    let steps = &run.execution.steps;
    let stroke_of_pose = path.stroke_ids();
    let mut stroke_index = Vec::with_capacity(path.len());
    for (k, r) in path.strokes().iter().enumerate() {
        stroke_index.extend(std::iter::repeat_n(k, r.len()));
    }
    let mut points = Vec::with_capacity(path.len());
    let mut dirs = Vec::with_capacity(path.len());
    for (i, &t) in run.pose_times_s.iter().enumerate() {
        let s = steps.partition_point(|s| s.time_s < t).min(steps.len() - 1);
        let nozzle = part_frame(run, stroke_index[i]).inverse() * steps[s].nozzle;
        let axis = nozzle.rotation * Vector3::x();
        points.push(Point3::from(nozzle.translation.vector) + axis * scene.gun.standoff_m);
        dirs.push(axis);
    }
    Trajectory::new(points, Some(dirs), stroke_of_pose.to_vec())
        .expect("executed poses are finite and match the planned strokes")
}

/// The quadrature of the spray cone that the eval measures missed paint with (16 rings × 32
/// sectors); `covsim bench eval` paints its references with the same.
pub fn eval_quadrature(gun: &SprayGun) -> ConeQuadrature {
    ConeQuadrature::new(gun, 16, 32)
}

/// Refuses a film surface finer than [`MAX_FILM_FACES`] before it is built: the part refined to
/// the scene's `film.max_edge_mm`.
pub fn check_film_faces(scene: &Scene, part: &ScenePart) -> Result<(), SimError> {
    ResourceLimit::check(
        &format!("film.max_edge_mm = {}", scene.film.max_edge_mm),
        "faces",
        refined_faces_bound(&part.mesh, scene.film.max_edge_mm * 1e-3),
        MAX_FILM_FACES,
        "the part refined to that edge length for the film",
    )?;
    Ok(())
}

/// Executes `path` on `part` in `scene` and deposits its paint.
pub fn evaluate_path(
    scene: &Scene,
    part: &ScenePart,
    path: &Trajectory,
) -> Result<PathEvaluation, SimError> {
    check_film_faces(scene, part)?;
    let max_edge_m = scene.film.max_edge_mm * 1e-3;
    // The film's surface and the planned poses' metrics do not depend on the run: they are
    // computed beside the program's mostly serial stepping, on the other core.
    let (run, (surface, planned_spray_poses, surface_s)) = rayon::join(
        || run_program(scene, part, path),
        || {
            let clock = Instant::now();
            let surface = PaintSurface::new(refine_to_max_edge(&part.mesh, max_edge_m));
            let poses = spray_pose_metrics(&part.mesh, path, scene.gun.standoff_m, &GunBody::default());
            (surface, poses, clock.elapsed().as_secs_f64())
        },
    );
    let run = run?;
    let mut timings = EvalTimings {
        program: run.timings,
        surface_s,
        ..Default::default()
    };
    let clock = Instant::now();
    let gun = scene.gun.spray_gun();
    let samples = spray_samples(scene, path, &run);
    let executed = executed_path(scene, path, &run);
    timings.samples_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let sweep = SweepOptions {
        max_samples: scene.film.sweep_samples,
        ..Default::default()
    };
    let quadrature = eval_quadrature(&gun);
    let deposition = deposit(
        &surface,
        &gun,
        &samples,
        scene.film.snapshots,
        &quadrature,
        &sweep,
    );
    // The paint of the steps in collision, deposited on its own (few samples, when any).
    let colliding: Vec<SpraySample> = samples
        .iter()
        .filter(|s| run.in_collision_at(s.time_s))
        .cloned()
        .collect();
    let landed_in_collision_m3 = if colliding.is_empty() {
        0.0
    } else {
        deposit(
            &surface,
            &gun,
            &colliding,
            1,
            &quadrature,
            &sweep,
        )
        .landed_m3
    };
    timings.deposition_s = clock.elapsed().as_secs_f64();
    Ok(PathEvaluation {
        run,
        surface,
        gun,
        deposition,
        landed_in_collision_m3,
        samples,
        executed,
        planned_spray_poses,
        timings,
    })
}
