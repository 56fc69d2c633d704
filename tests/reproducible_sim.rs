//! The simulation side gives the same bits on every CPU and at every thread count (issue 23):
//! a straight stroke over a plate (IK, timing, the computed-torque loop) executed in MuJoCo and
//! in rapier, and the film its executed nozzle sprays on the plate, against golden hashes in
//! `tests/fixtures/reproducible_sim.json`.
//!
//! What makes them reproducible, stated in docs/suites.md: covsim's own code is compiled for the
//! x86-64 baseline with no run-time dispatch and no parallel sum whose order depends on the
//! thread count (the film is summed over fixed time chunks); MuJoCo is the pinned wheel's
//! library, single-threaded here, with no run-time CPU dispatch either. Both call the C
//! library's `sin`/`cos`/`exp`, which glibc picks by CPU (its FMA versions on every CPU with AVX2),
//! so the bits hold per MuJoCo build and C library. After an intended change, rewrite the fixture
//! with `COVSIM_BLESS=1 cargo test --test reproducible_sim` and say why in the commit.

use std::path::{Path, PathBuf};

mod common;

use covsim::geometry::primitives::grid_plane;
use covsim::robot::RobotSource;
use covsim::sim::{Execution, MujocoEngine, RapierCell, ServoOptions, build_cell, execute};
use covsim::spray::{ConeQuadrature, PaintSurface, SprayGun, SpraySample, SweepOptions, deposit};
use nalgebra::{Point3, Unit, Vector3};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

const FIXTURE: &str = "tests/fixtures/reproducible_sim.json";

fn repo(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(file)
}

/// What the fixture holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Golden {
    /// Steps of each execution.
    steps: usize,
    /// sha256 of MuJoCo's executed joints and nozzle poses (f64, little-endian, step by step).
    mujoco_sha256: String,
    /// The same of rapier's.
    rapier_sha256: String,
    /// sha256 of the film (f64 per face) that MuJoCo's executed nozzle sprays on the plate.
    film_sha256: String,
    /// Its largest thickness, µm (a readable check of what the hash is of).
    film_max_um: f64,
}

fn sha256_f64(values: impl Iterator<Item = f64>) -> String {
    let bytes: Vec<u8> = values.flat_map(|v| v.to_le_bytes()).collect();
    Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn execution_hash(run: &Execution) -> String {
    sha256_f64(run.steps.iter().flat_map(|s| {
        let (t, r) = (s.nozzle.translation.vector, s.nozzle.rotation.coords);
        s.joints.iter().copied().chain(t.iter().copied()).chain(r.iter().copied()).collect::<Vec<_>>()
    }))
}

/// The plate stroke of tests/execute.rs, executed in MuJoCo and in rapier.
fn stroke_in_both_engines() -> (Execution, Execution) {
    let common::PlateStroke { urdf, robot, joints, times_s, .. } = common::plate_stroke();
    let servo = ServoOptions::default();
    let cell = build_cell(&RobotSource::urdf(&urdf), &robot, &servo).unwrap();
    let q0 = &joints[0];
    let mujoco = execute(&mut MujocoEngine::new(&cell, q0), &servo, &robot, &joints, &times_s, 0.5);
    let mut rapier = RapierCell::new(&robot, q0, servo.timestep_s, None);
    let rapier = execute(&mut rapier, &servo, &robot, &joints, &times_s, 0.5);
    (mujoco, rapier)
}

/// The film that `run`'s nozzle sprays on a 1.4 × 0.6 m plate at z = 0.8 m (a sample every
/// tenth step), at `threads` threads.
fn film(run: &Execution, threads: usize) -> Vec<f64> {
    let plate = grid_plane(0.6, 1.4, 30, 70).map_vertices(|v| v + Vector3::new(1.9, 0.0, 0.8));
    let surface = PaintSurface::new(plate);
    let gun = SprayGun::default();
    let samples: Vec<SpraySample> = run
        .steps
        .windows(10)
        .step_by(10)
        .map(|w| SpraySample {
            time_s: w[0].time_s,
            nozzle: Point3::from(w[0].nozzle.translation.vector),
            axis: Unit::new_normalize(w[0].nozzle.rotation * Vector3::x()),
            duration_s: w[9].time_s - w[0].time_s,
            flow_scale: 1.0,
        })
        .collect();
    let quadrature = ConeQuadrature::new(&gun, 4, 12);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| deposit(&surface, &gun, &samples, 8, &quadrature, &SweepOptions::default())).thickness_m
}

#[test]
fn an_executed_stroke_and_its_film_give_the_golden_bits() {
    let (mujoco, rapier) = stroke_in_both_engines();
    let thickness = film(&mujoco, 1);
    let now = Golden {
        steps: mujoco.steps.len(),
        mujoco_sha256: execution_hash(&mujoco),
        rapier_sha256: execution_hash(&rapier),
        film_sha256: sha256_f64(thickness.iter().copied()),
        film_max_um: thickness.iter().fold(0.0f64, |m, t| m.max(*t)) * 1e6,
    };
    assert!(now.film_max_um > 1.0, "the stroke paints the plate: {} µm at most", now.film_max_um);
    for threads in [2, 3] {
        assert!(film(&mujoco, threads) == thickness, "the film at {threads} threads differs from one thread's");
    }
    if std::env::var_os("COVSIM_BLESS").is_some_and(|v| v == "1") {
        std::fs::write(repo(FIXTURE), serde_json::to_string_pretty(&now).unwrap() + "\n").unwrap();
        eprintln!("wrote {FIXTURE}");
    }
    let text = std::fs::read_to_string(repo(FIXTURE)).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"));
    let golden: Golden = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"));
    assert_eq!(now, golden, "the simulation's bits differ from {FIXTURE}'s");
}
