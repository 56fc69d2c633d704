//! The whole evaluation of the shipped scenes, phase by phase, against the painting program's
//! real duration; the deposition in sweeps against every sample on its own in the same run.
//!
//! Per scene: the wall time of every phase of `covsim eval` on the scene's expert path (IK,
//! motion planning, stepping, collision checks, deposition, metrics, the PNG, the rerun log, the
//! program CSV), the ratio of the program's duration to the whole; then the deposition again
//! with every spray sample painted on its own ([`SweepOptions::per_sample`], the deposition
//! covsim used before sweeps), on every sample and on the same threads, for the speed-up and
//! the films' agreement (per face, and the film coverage and in-spec shares); and on a sample of
//! spray samples, every face tested for every sample (the exact definition) for the agreement of
//! the cone view with it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::eval::{EvalTimings, eval_metrics, eval_quadrature, evaluate_path};
use crate::report::thickness_png::film_caption;
use crate::report::program_csv::write_program_csv;
use crate::report::{write_rrd, write_thickness_png};
use crate::scene::Scene;
use crate::sim::program::load_part;
use crate::metrics::execution::thickness_coverage;
use crate::spray::{ConeView, PaintSurface, SprayGun, SpraySample, SweepOptions, deposit, face_to_vertex};

/// One scene's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct SceneEvalBench {
    /// The scene file.
    pub scene: PathBuf,
    /// Faces of the refined part.
    pub faces: usize,
    /// Spray samples of the whole program.
    pub samples: usize,
    /// Simulation steps.
    pub sim_steps: usize,
    /// The painting program's duration, s.
    pub program_s: f64,
    /// Wall time of each phase of the evaluation, s.
    pub phases: EvalTimings,
    /// Computing the metrics, s.
    pub metrics_s: f64,
    /// Writing thickness.png, s.
    pub thickness_png_s: f64,
    /// Writing eval.rrd, s.
    pub rrd_s: f64,
    /// Writing program.csv, s.
    pub program_csv_s: f64,
    /// The whole evaluation, wall s.
    pub eval_wall_s: f64,
    /// program_s / eval_wall_s.
    pub real_time_factor: f64,
    /// The deposition of the same samples, each painted on its own, on the same threads, s.
    pub baseline_deposition_s: f64,
    /// baseline_deposition_s / the deposition phase's.
    pub deposition_speedup: f64,
    /// The largest difference of a face's film from the baseline's, as a share of the thickest
    /// face's film.
    pub baseline_max_difference: f64,
    /// The relative difference of the paint that missed the part (the quadrature) from the
    /// baseline's.
    pub baseline_missed_difference: f64,
    /// The share of the area at or above the film threshold, sweeps and baseline.
    pub thickness_coverage: [f64; 2],
    /// The share of the area in spec, sweeps and baseline.
    pub in_spec: [f64; 2],
    /// Samples of the agreement test against every face.
    pub brute_force_samples: usize,
    /// The largest difference of the cone query's film from testing every face on those
    /// samples, as a share of the thickest face's film.
    pub brute_force_max_difference: f64,
}

/// Errors of the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum EvalBenchError {
    /// Loading, executing or writing the scene's outputs failed.
    #[error("{scene}: {source}", scene = scene.display())]
    Scene {
        /// The scene.
        scene: PathBuf,
        /// Why.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The scene's part has no expert path.
    #[error("{scene}: the part has no expert path to benchmark", scene = scene.display())]
    NoExpert {
        /// The scene.
        scene: PathBuf,
    },
}

fn scene_error(scene: &Path, e: impl std::error::Error + Send + Sync + 'static) -> EvalBenchError {
    EvalBenchError::Scene {
        scene: scene.into(),
        source: Box::new(e),
    }
}

fn seconds_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64()
}

/// Benchmarks `scene_file`'s expert path, testing `brute_force_samples` spray samples spread
/// over the program against every face, writing the outputs into `scratch`.
pub fn run_scene(
    scene_file: &Path,
    brute_force_samples: usize,
    scratch: &Path,
) -> Result<SceneEvalBench, EvalBenchError> {
    let scene = Scene::load(scene_file).map_err(|e| scene_error(scene_file, e))?;
    let part = load_part(&scene).map_err(|e| scene_error(scene_file, e))?;
    let path = part.expert.clone().ok_or_else(|| EvalBenchError::NoExpert {
        scene: scene_file.into(),
    })?;
    let started = Instant::now();
    let eval = evaluate_path(&scene, &part, &path).map_err(|e| scene_error(scene_file, e))?;
    let spec = scene.film.spec();
    let clock = Instant::now();
    let metrics = eval_metrics(&part, "expert", &path, &eval, None, &scene)
        .map_err(|e| scene_error(scene_file, e))?;
    let metrics_s = seconds_since(clock);
    std::fs::create_dir_all(scratch).map_err(|e| scene_error(scratch, e))?;
    let clock = Instant::now();
    let um: Vec<f64> = eval.deposition.thickness_m.iter().map(|t| t * 1e6).collect();
    let vertex = face_to_vertex(eval.surface.mesh(), eval.surface.areas(), &um);
    write_thickness_png(
        &scratch.join("thickness.png"),
        eval.surface.mesh(),
        &vertex,
        &spec,
        &film_caption(&metrics.paint, &spec),
    )
    .map_err(|e| scene_error(scratch, e))?;
    let thickness_png_s = seconds_since(clock);
    let clock = Instant::now();
    write_rrd(&scratch.join("eval.rrd"), &eval, &path, None, &spec).map_err(|e| scene_error(scratch, e))?;
    let rrd_s = seconds_since(clock);
    let clock = Instant::now();
    write_program_csv(&scratch.join("program.csv"), &eval.run).map_err(|e| scene_error(scratch, e))?;
    let program_csv_s = seconds_since(clock);
    let eval_wall_s = seconds_since(started);

    let gun = scene.gun.spray_gun();
    let surface = &eval.surface;
    let quadrature = eval_quadrature(&gun);
    let clock = Instant::now();
    let baseline = deposit(
        surface,
        &gun,
        &eval.samples,
        scene.film.snapshots,
        &quadrature,
        &SweepOptions::per_sample(),
    );
    let baseline_deposition_s = seconds_since(clock);
    let film = &eval.deposition.thickness_m;
    let baseline_max_difference = max_relative_difference(film, &baseline.thickness_m);
    let baseline_missed_difference =
        (eval.deposition.missed_m3 - baseline.missed_m3).abs() / baseline.missed_m3.max(1e-30);
    let coverage = |thickness_m: &[f64]| {
        let um: Vec<f64> = thickness_m.iter().map(|t| t * 1e6).collect();
        thickness_coverage(&um, surface.areas(), &spec, None)
    };
    let (swept, single) = (coverage(film), coverage(&baseline.thickness_m));

    let stride = (eval.samples.len() / brute_force_samples.max(1)).max(1);
    let sampled: Vec<SpraySample> = eval
        .samples
        .iter()
        .step_by(stride)
        .take(brute_force_samples)
        .copied()
        .collect();
    let mut cone_film = vec![0.0; film.len()];
    let mut view = ConeView::new(surface, &gun, &quadrature);
    for s in &sampled {
        view.spray(surface, &gun, &s.nozzle, &s.axis, |f, rate| {
            cone_film[f] += rate * s.dose_s();
        });
    }
    let brute_film = every_face_film(surface, &gun, &sampled);
    Ok(SceneEvalBench {
        scene: scene_file.into(),
        faces: film.len(),
        samples: eval.samples.len(),
        sim_steps: eval.run.report.sim_steps,
        program_s: eval.run.report.cycle_time_s,
        phases: eval.timings,
        metrics_s,
        thickness_png_s,
        rrd_s,
        program_csv_s,
        eval_wall_s,
        real_time_factor: eval.run.report.cycle_time_s / eval_wall_s,
        baseline_deposition_s,
        deposition_speedup: baseline_deposition_s / eval.timings.deposition_s.max(1e-12),
        baseline_max_difference,
        baseline_missed_difference,
        thickness_coverage: [swept.absolute, single.absolute],
        in_spec: [swept.in_spec, single.in_spec],
        brute_force_samples: sampled.len(),
        brute_force_max_difference: max_relative_difference(&cone_film, &brute_film),
    })
}

/// `max |a − b| / max |b|` (0 when both are zero).
fn max_relative_difference(a: &[f64], b: &[f64]) -> f64 {
    let largest = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    if largest > 0.0 { worst / largest } else { worst }
}

/// The film of `samples` by testing every face for every sample.
fn every_face_film(surface: &PaintSurface, gun: &SprayGun, samples: &[SpraySample]) -> Vec<f64> {
    let faces = surface.areas().len();
    let flux = gun.flux();
    (0..faces)
        .into_par_iter()
        .map(|f| {
            samples
                .iter()
                .filter_map(|s| surface.face_growth(&flux, &s.nozzle, &s.axis, f).map(|r| r * s.dose_s()))
                .sum()
        })
        .collect()
}

/// A Markdown table of the results: phases, their sum against the program, the deposition's
/// speed-up and agreement.
pub fn markdown(results: &[SceneEvalBench]) -> String {
    let mut s = String::from(
        "| scene | faces | samples | steps | program, s | IK | motion planning | timing | cell | stepping | collision checks | report | surface | samples | deposition | metrics | PNG | rrd | CSV | eval, s | × real time |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let p = &r.phases;
        let g = &p.program;
        s += &format!(
            "| {} | {} | {} | {} | {:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} |\n",
            r.scene.display(),
            r.faces,
            r.samples,
            r.sim_steps,
            r.program_s,
            g.ik_s,
            g.motion_planning_s,
            g.timing_s,
            g.cell_build_s,
            g.stepping_s,
            g.collision_checks_s,
            g.report_s,
            p.surface_s,
            p.samples_s,
            p.deposition_s,
            r.metrics_s,
            r.thickness_png_s,
            r.rrd_s,
            r.program_csv_s,
            r.eval_wall_s,
            r.real_time_factor,
        );
    }
    s += "\nPhases in wall seconds; the surface (the film's mesh, then the planned poses' spray-pose metrics) is computed beside the program (IK to report), so it adds to the eval only where it takes longer. Deposition in sweeps against every sample painted on its own, in the same run (same samples, same threads):\n\n\
          | scene | deposition, s | each sample on its own, s | speed-up | largest face difference (share of the thickest) | film ≥ threshold, sweeps / each | in spec, sweeps / each | missed paint, relative difference | against every face: samples, largest difference |\n\
          |---|---|---|---|---|---|---|---|---|\n";
    for r in results {
        s += &format!(
            "| {} | {:.2} | {:.2} | {:.1}× | {:.1e} | {:.3} / {:.3} % | {:.3} / {:.3} % | {:.1e} | {}, {:.1e} |\n",
            r.scene.display(),
            r.phases.deposition_s,
            r.baseline_deposition_s,
            r.deposition_speedup,
            r.baseline_max_difference,
            100.0 * r.thickness_coverage[0],
            100.0 * r.thickness_coverage[1],
            100.0 * r.in_spec[0],
            100.0 * r.in_spec[1],
            r.baseline_missed_difference,
            r.brute_force_samples,
            r.brute_force_max_difference,
        );
    }
    s
}
