//! Deposition speed and whole-evaluation wall time on the shipped scenes.
//!
//! Throughput is faces × spray samples per second, single thread: covsim's cone query on the
//! face-centroid grid against testing every face for every sample (same per-face formula, same
//! occlusion rays), measured in the same run on the same samples; the films must agree. The whole
//! evaluation (execution, deposition on all threads, metrics, PNG and rerun log) is timed against
//! the real duration of the painting program.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::eval::{eval_metrics, evaluate_path};
use crate::report::thickness_png::film_caption;
use crate::report::{write_rrd, write_thickness_png};
use crate::scene::Scene;
use crate::sim::program::load_part;
use crate::spray::{Visited, face_to_vertex};

/// One scene's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct SceneDepositionBench {
    /// The scene file.
    pub scene: PathBuf,
    /// Faces of the refined part.
    pub faces: usize,
    /// Spray samples of the whole program.
    pub samples: usize,
    /// Samples timed for throughput.
    pub timed_samples: usize,
    /// covsim's cone query: faces × samples per second.
    pub grid_face_samples_per_s: f64,
    /// Every face for every sample: faces × samples per second.
    pub brute_force_face_samples_per_s: f64,
    /// Ratio of the two.
    pub speedup: f64,
    /// Whether both gave the same film (relative difference below 1e-9).
    pub agree: bool,
    /// Whole evaluation, wall s.
    pub eval_wall_s: f64,
    /// The painting program's duration, s.
    pub program_s: f64,
    /// program_s / eval_wall_s.
    pub faster_than_real_time: f64,
}

/// Errors of the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum DepositionBenchError {
    /// Loading or executing the scene failed.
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

fn scene_error(scene: &Path, e: impl std::error::Error + Send + Sync + 'static) -> DepositionBenchError {
    DepositionBenchError::Scene {
        scene: scene.into(),
        source: Box::new(e),
    }
}

/// Benchmarks `scene_file`'s expert path, timing throughput on `timed_samples` samples spread
/// over the program, writing the outputs into `scratch`.
pub fn run_scene(
    scene_file: &Path,
    timed_samples: usize,
    scratch: &Path,
) -> Result<SceneDepositionBench, DepositionBenchError> {
    let scene = Scene::load(scene_file).map_err(|e| scene_error(scene_file, e))?;
    let part = load_part(&scene).map_err(|e| scene_error(scene_file, e))?;
    let path = part.expert.clone().ok_or_else(|| DepositionBenchError::NoExpert {
        scene: scene_file.into(),
    })?;
    let started = Instant::now();
    let eval = evaluate_path(&scene, &part, &path).map_err(|e| scene_error(scene_file, e))?;
    let spec = scene.film.spec();
    let metrics = eval_metrics(&part, "expert", &path, &eval, None, &scene)
        .map_err(|e| scene_error(scene_file, e))?;
    let um: Vec<f64> = eval.deposition.thickness_m.iter().map(|t| t * 1e6).collect();
    let vertex = face_to_vertex(eval.surface.mesh(), eval.surface.areas(), &um);
    std::fs::create_dir_all(scratch).map_err(|e| scene_error(scratch, e))?;
    write_thickness_png(&scratch.join("thickness.png"), eval.surface.mesh(), &vertex, &spec, &film_caption(&metrics.paint, &spec))
        .map_err(|e| scene_error(scratch, e))?;
    write_rrd(&scratch.join("eval.rrd"), &eval, &path, None, &spec)
        .map_err(|e| scene_error(scratch, e))?;
    let eval_wall_s = started.elapsed().as_secs_f64();

    let gun = scene.gun.spray_gun();
    let surface = &eval.surface;
    let faces = surface.areas().len();
    let stride = (eval.samples.len() / timed_samples.max(1)).max(1);
    let timed: Vec<_> = eval.samples.iter().step_by(stride).take(timed_samples).collect();
    let mut grid_film = vec![0.0; faces];
    let mut visited = Visited::default();
    let t = Instant::now();
    for s in &timed {
        surface.for_each_deposit(&gun, &s.nozzle, &s.axis, &mut visited, |f, rate| {
            grid_film[f] += rate * s.duration_s;
        });
    }
    let grid_s = t.elapsed().as_secs_f64();
    let mut brute_film = vec![0.0; faces];
    let t = Instant::now();
    for s in &timed {
        for (f, film) in brute_film.iter_mut().enumerate() {
            if let Some(rate) = surface.face_growth(&gun, &s.nozzle, &s.axis, f) {
                *film += rate * s.duration_s;
            }
        }
    }
    let brute_s = t.elapsed().as_secs_f64();
    let largest = brute_film.iter().copied().fold(0.0, f64::max).max(1e-300);
    let agree = grid_film
        .iter()
        .zip(&brute_film)
        .all(|(a, b)| (a - b).abs() <= 1e-9 * largest);
    let work = (faces * timed.len()) as f64;
    let program_s = eval.run.report.cycle_time_s;
    Ok(SceneDepositionBench {
        scene: scene_file.into(),
        faces,
        samples: eval.samples.len(),
        timed_samples: timed.len(),
        grid_face_samples_per_s: work / grid_s,
        brute_force_face_samples_per_s: work / brute_s,
        speedup: brute_s / grid_s,
        agree,
        eval_wall_s,
        program_s,
        faster_than_real_time: program_s / eval_wall_s,
    })
}
