//! The servo loop: MuJoCo tracks a timed joint path at its timestep under a computed-torque
//! controller, τ = M(q)·(kp·(q_ref − q) + kv·(q̇_ref − q̇)) + bias(q, q̇), with kp = ω² and
//! kv = 2ζω from the servo bandwidth and damping ratio, so every joint's error obeys the same
//! critically damped second-order law whatever its inertia. Every step records the executed joints
//! and nozzle pose, the tracking error against the planned nozzle position, and joint-limit events.

use std::time::Instant;

use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::Cell;
use crate::robot::RobotModel;

/// One simulation step.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutedStep {
    /// Simulation time, s.
    pub time_s: f64,
    /// Executed joint positions.
    pub joints: Vec<f64>,
    /// Executed nozzle pose, robot root frame.
    pub nozzle: Isometry3<f64>,
    /// Distance of the executed nozzle from the planned one at this time, m.
    pub tracking_error_m: f64,
}

/// The result of executing a path.
#[derive(Debug, Clone, PartialEq)]
pub struct Execution {
    /// Every step.
    pub steps: Vec<ExecutedStep>,
    /// Largest tracking error, m.
    pub max_tracking_error_m: f64,
    /// Root-mean-square tracking error, m.
    pub rms_tracking_error_m: f64,
    /// (time, joint index) of every step where a joint was outside its range.
    pub limit_events: Vec<(f64, usize)>,
    /// Simulated duration, s.
    pub sim_duration_s: f64,
    /// Wall-clock time of the loop, s.
    pub wall_s: f64,
}

/// The planned joint positions and velocities at time `t` (piecewise linear; held at the ends).
fn reference(
    positions: &[Vec<f64>],
    times: &[f64],
    t: f64,
    cursor: &mut usize,
) -> (Vec<f64>, Vec<f64>) {
    let last = times.len() - 1;
    while *cursor + 1 < last && times[*cursor + 1] <= t {
        *cursor += 1;
    }
    let i = *cursor;
    if t <= times[0] || last == 0 {
        return (positions[0].clone(), vec![0.0; positions[0].len()]);
    }
    if t >= times[last] {
        return (positions[last].clone(), vec![0.0; positions[last].len()]);
    }
    let span = (times[i + 1] - times[i]).max(1e-12);
    let s = ((t - times[i]) / span).clamp(0.0, 1.0);
    let q = positions[i]
        .iter()
        .zip(&positions[i + 1])
        .map(|(a, b)| a + (b - a) * s)
        .collect();
    let v = positions[i]
        .iter()
        .zip(&positions[i + 1])
        .map(|(a, b)| (b - a) / span)
        .collect();
    (q, v)
}

/// Executes `positions` timed by `times` (same length, increasing), plus `settle_s` at the end.
pub fn execute(
    cell: &Cell,
    robot: &RobotModel,
    positions: &[Vec<f64>],
    times: &[f64],
    settle_s: f64,
) -> Execution {
    let start = Instant::now();
    let mut data = MjData::new(&cell.model);
    for (k, &adr) in cell.qpos_address.iter().enumerate() {
        data.qpos_mut()[adr] = positions[0][k];
    }
    data.forward();
    let dt = cell.model.opt().timestep;
    let end = times.last().copied().unwrap_or(0.0) + settle_s;
    let steps_total = (end / dt).ceil() as usize;
    let mut steps = Vec::with_capacity(steps_total);
    let mut limit_events = Vec::new();
    let mut cursor = 0;
    let (mut max_err, mut sum_sq) = (0.0f64, 0.0);
    let omega = std::f64::consts::TAU * cell.servo.bandwidth_hz;
    let (kp, kv) = (omega * omega, 2.0 * cell.servo.damping_ratio * omega);
    let nv = cell.model.ffi().nv as usize;
    let mut mass = vec![0.0; nv * nv];
    for _ in 0..steps_total {
        // step1 computes kinematics, M and the bias forces of the current state; the record and
        // the torques use them; step2 integrates.
        data.step1();
        let t = data.time();
        let (q_ref, v_ref) = reference(positions, times, t, &mut cursor);
        let joints: Vec<f64> = cell.qpos_address.iter().map(|&a| data.qpos()[a]).collect();
        for (k, (j, &q)) in robot.joints.iter().zip(&joints).enumerate() {
            if q < j.lower - 1e-6 || q > j.upper + 1e-6 {
                limit_events.push((t, k));
            }
        }
        let p = data.xpos()[cell.nozzle_body];
        let m = data.xmat()[cell.nozzle_body];
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::new(
            m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8],
        ));
        let nozzle = Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_rotation_matrix(&rotation),
        );
        let planned = Point3::from(robot.tool_pose(&q_ref).translation.vector);
        let err = (Point3::from(Vector3::from(p)) - planned).norm();
        max_err = max_err.max(err);
        sum_sq += err * err;
        steps.push(ExecutedStep {
            time_s: t,
            joints,
            nozzle,
            tracking_error_m: err,
        });

        data.full_m(&mut mass).expect("an nv × nv buffer");
        let mut wanted = vec![0.0; nv];
        for (k, (&a, &d)) in cell.qpos_address.iter().zip(&cell.dof_address).enumerate() {
            wanted[d] = kp * (q_ref[k] - data.qpos()[a]) + kv * (v_ref[k] - data.qvel()[d]);
        }
        for r in 0..nv {
            let torque: f64 = (0..nv).map(|c| mass[r * nv + c] * wanted[c]).sum();
            data.qfrc_applied_mut()[r] = torque + data.qfrc_bias()[r];
        }
        data.step2();
    }
    let n = steps.len().max(1) as f64;
    Execution {
        max_tracking_error_m: max_err,
        rms_tracking_error_m: (sum_sq / n).sqrt(),
        sim_duration_s: data.time(),
        steps,
        limit_events,
        wall_s: start.elapsed().as_secs_f64(),
    }
}
