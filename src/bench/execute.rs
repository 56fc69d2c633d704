//! Execution speed: a 60 s painting program through covsim's servo loop against bare MuJoCo
//! stepping of the same model along the same motion, and the same program through the loop in
//! the rapier cell, measured in the same run.

use std::path::Path;
use std::time::Instant;

use mujoco_rs::prelude::*;
use nalgebra::{Point3, Unit, Vector3};
use serde::Serialize;

use crate::robot::{IkOptions, RobotModel, RobotSource, TimingOptions, solve_path, time_parameterise};
use crate::sim::{MujocoEngine, RapierCell, ServoOptions, SimError, build_cell, execute};

/// Results of the execution benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct ExecuteBenchReport {
    /// Programmed duration, s.
    pub program_s: f64,
    /// Simulation steps.
    pub steps: usize,
    /// covsim's loop: wall time, s.
    pub covsim_wall_s: f64,
    /// covsim's loop: steps per second.
    pub covsim_steps_per_s: f64,
    /// Bare `mj_step` of the same model: steps per second.
    pub bare_steps_per_s: f64,
    /// covsim's loop time ÷ bare stepping time.
    pub overhead_ratio: f64,
    /// Simulated seconds per wall-clock second in covsim's loop.
    pub real_time_factor: f64,
    /// Largest tracking error, m (a check that the program ran).
    pub max_tracking_error_m: f64,
    /// The same loop in the rapier cell (no part): steps per second.
    pub rapier_steps_per_s: f64,
    /// rapier's steps per second ÷ MuJoCo's, both through covsim's loop.
    pub rapier_speed_ratio: f64,
    /// The rapier run's largest tracking error, m.
    pub rapier_max_tracking_error_m: f64,
}

/// Runs the benchmark on the arm in `urdf` (tool link `nozzle`) with a program of about
/// `program_s` seconds: 1 m passes back and forth at 0.4 m/s, 0.25 m above a table.
pub fn run(urdf: &Path, program_s: f64) -> Result<ExecuteBenchReport, SimError> {
    let robot = RobotModel::from_urdf(urdf, "nozzle")?;
    let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
    let passes = (program_s * 0.4).ceil().max(1.0) as usize;
    let mut targets = Vec::new();
    let mut transitions = Vec::new();
    for k in 0..passes {
        for i in 0..=100 {
            let s = if k % 2 == 0 { i } else { 100 - i };
            targets.push((
                Point3::new(1.9 - 0.02 * (k % 5) as f64, -0.5 + 0.01 * s as f64, 1.05),
                down,
            ));
            transitions.push(i == 0 && k > 0);
        }
    }
    transitions.remove(0);
    let joints = solve_path(
        &robot,
        &targets,
        &[0..targets.len()],
        &[0.0, 0.0, 0.0, 0.0, -0.5, 0.0],
        &IkOptions::default(),
    );
    let tcp: Vec<Point3<f64>> = targets.iter().map(|(p, _)| *p).collect();
    let timing = TimingOptions {
        tcp_speed_m_s: 0.4,
        transition_speed_m_s: 0.4,
        joint_speed_share: 0.8,
        joint_acceleration_rad_s2: 5.0,
        prismatic_acceleration_m_s2: 1.0,
    };
    let timed = time_parameterise(&robot, &joints.positions, &tcp, &transitions, &timing);
    let cell = build_cell(&RobotSource::urdf(urdf), &robot, &ServoOptions::default())?;
    let servo = ServoOptions::default();
    let run = execute(&mut MujocoEngine::new(&cell, &joints.positions[0]), &servo, &robot, &joints.positions, &timed.times_s, 0.0);
    let steps = run.steps.len();
    // Bare stepping along the same motion: each step starts from the state covsim's run recorded
    // at rest (so limits and dynamics are exercised alike), with no controller, records or FK.
    let mut data = MjData::new(&cell.model);
    let t = Instant::now();
    for s in &run.steps {
        for (&a, &q) in cell.qpos_address.iter().zip(&s.joints) {
            data.qpos_mut()[a] = q;
        }
        data.qvel_mut().fill(0.0);
        data.step();
    }
    let bare_s = t.elapsed().as_secs_f64();
    let mut rapier = RapierCell::new(&robot, &joints.positions[0], servo.timestep_s, None);
    let rapier_run = execute(&mut rapier, &servo, &robot, &joints.positions, &timed.times_s, 0.0);
    let rapier_steps_per_s = rapier_run.steps.len() as f64 / rapier_run.wall_s;
    Ok(ExecuteBenchReport {
        rapier_steps_per_s,
        rapier_speed_ratio: rapier_steps_per_s / (steps as f64 / run.wall_s),
        rapier_max_tracking_error_m: rapier_run.max_tracking_error_m,
        program_s: timed.cycle_time_s(),
        steps,
        covsim_wall_s: run.wall_s,
        covsim_steps_per_s: steps as f64 / run.wall_s,
        bare_steps_per_s: steps as f64 / bare_s,
        overhead_ratio: run.wall_s / bare_s,
        real_time_factor: run.sim_duration_s / run.wall_s,
        max_tracking_error_m: run.max_tracking_error_m,
    })
}
