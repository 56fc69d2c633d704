//! The servo loop: an engine ([`JointEngine`]) tracks a timed joint path at its timestep under a computed-torque
//! controller, τ = M(q)·(q̈_ref + kp·(q_ref − q) + kv·(q̇_ref − q̇)) + bias(q, q̇), with kp = ω² and
//! kv = 2ζω from the servo bandwidth and damping ratio, so every joint's error obeys the same
//! critically damped second-order law whatever its inertia. The reference is the timed polyline
//! with parabolic blends at its points ([`JointReference`]), its acceleration fed forward. Every step records the executed joints
//! and nozzle pose, the tracking error against the planned nozzle position, and joint-limit events.

use std::time::Instant;

use nalgebra::{Isometry3, Point3};

use super::ServoOptions;
use super::engine::JointEngine;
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
    /// Distance of the executed nozzle from the reference's at this time (the blended reference,
    /// which leaves the planned polyline by at most a quarter of a velocity change times the
    /// blend's half-width), m.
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
    /// Times of the steps where the engine's own collision detection saw the robot touch the
    /// part, s; `None` where the engine does not model the part.
    pub engine_contact_times_s: Option<Vec<f64>>,
    /// Simulated duration, s.
    pub sim_duration_s: f64,
    /// Wall-clock time of the loop, s.
    pub wall_s: f64,
}

impl Execution {
    /// The largest acceleration of the executed revolute joints, rad/s²: velocities over
    /// windows of `window_steps` steps, and their change between neighbouring windows.
    pub fn max_revolute_acceleration(&self, robot: &RobotModel, window_steps: usize) -> f64 {
        let (steps, k) = (&self.steps, window_steps.max(1));
        if steps.len() < 2 * k + 1 {
            return 0.0;
        }
        let velocity = |i: usize, j: usize| (steps[i + k].joints[j] - steps[i].joints[j]) / (steps[i + k].time_s - steps[i].time_s);
        let mut worst = 0.0f64;
        for (j, joint) in robot.joints.iter().enumerate() {
            if joint.kind != crate::robot::JointKind::Revolute {
                continue;
            }
            for i in 0..steps.len() - 2 * k {
                let change = velocity(i + k, j) - velocity(i, j);
                worst = worst.max(change.abs() / (steps[i + k].time_s - steps[i].time_s));
            }
        }
        worst
    }
}

/// The reference the servo tracks: straight segments between the timed joint positions, joined
/// at every interior point by a parabolic blend of half-width half the shorter neighbouring
/// segment, over which the velocity changes linearly from one segment's to the next. So the
/// velocity is continuous and never exceeds the larger of the two segments', the acceleration
/// is the velocity change over the shorter segment (the timing bounds it over that segment too),
/// and the reference leaves the polyline only within a blend, by at most a quarter of the
/// velocity change times the half-width. A piecewise-linear reference's velocity steps made the
/// servo accelerate joints 3–15× past the limits the timing respects (measured on the shipped
/// scenes). The last point is blended into rest (the settling time after the path covers the
/// blend's second half); the start is not, the first segment's velocity being small (the timing
/// bounds it from rest over half that segment).
struct JointReference<'a> {
    positions: &'a [Vec<f64>],
    times: &'a [f64],
    /// Velocity of every segment.
    slopes: Vec<Vec<f64>>,
    /// Blend half-width at every point (0 at the ends), s.
    blends: Vec<f64>,
    cursor: usize,
}

impl<'a> JointReference<'a> {
    fn new(positions: &'a [Vec<f64>], times: &'a [f64]) -> Self {
        let n = positions.len();
        let slopes: Vec<Vec<f64>> = (0..n.saturating_sub(1))
            .map(|i| {
                let h = times[i + 1] - times[i];
                positions[i]
                    .iter()
                    .zip(&positions[i + 1])
                    .map(|(a, b)| if h > 0.0 { (b - a) / h } else { 0.0 })
                    .collect()
            })
            .collect();
        let blends = (0..n)
            .map(|k| {
                if k == 0 || n < 2 {
                    0.0
                } else if k + 1 == n {
                    // Coming to rest: over half the last segment before the end and as long after.
                    0.5 * (times[k] - times[k - 1]).max(0.0)
                } else {
                    0.5 * (times[k] - times[k - 1]).min(times[k + 1] - times[k]).max(0.0)
                }
            })
            .collect();
        Self {
            positions,
            times,
            slopes,
            blends,
            cursor: 0,
        }
    }

    /// Positions, velocities and accelerations at time `t` (held at rest outside the path);
    /// calls must come in increasing `t`.
    fn at(&mut self, t: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (positions, times) = (self.positions, self.times);
        let last = times.len() - 1;
        let dof = positions[0].len();
        if t <= times[0] || last == 0 {
            return (positions[0].clone(), vec![0.0; dof], vec![0.0; dof]);
        }
        let stop = self.blends[last];
        if t >= times[last] + stop {
            return (positions[last].clone(), vec![0.0; dof], vec![0.0; dof]);
        }
        while self.cursor + 1 < last && times[self.cursor + 1] <= t {
            self.cursor += 1;
        }
        let i = self.cursor;
        let (mut q, mut v, mut a) = (vec![0.0; dof], vec![0.0; dof], vec![0.0; dof]);
        let rest = vec![0.0; dof];
        let d = &self.slopes[i];
        let (start, end) = (self.blends[i], self.blends[i + 1]);
        // Within the blend around point k, u = t − t_k: from slope `before` to slope `after`.
        let blend = |k: usize, u: f64, tau: f64, before: &[f64], after: &[f64], q: &mut [f64], v: &mut [f64], a: &mut [f64]| {
            for j in 0..dof {
                let change = after[j] - before[j];
                let mean = 0.5 * (before[j] + after[j]);
                q[j] = positions[k][j] + tau * change / 4.0 + mean * u + change / (4.0 * tau) * u * u;
                v[j] = mean + change / (2.0 * tau) * u;
                a[j] = change / (2.0 * tau);
            }
        };
        let next = self.slopes.get(i + 1).unwrap_or(&rest);
        if start > 0.0 && t < times[i] + start {
            blend(i, t - times[i], start, &self.slopes[i - 1], d, &mut q, &mut v, &mut a);
        } else if end > 0.0 && t > times[i + 1] - end {
            blend(i + 1, t - times[i + 1], end, d, next, &mut q, &mut v, &mut a);
        } else {
            for j in 0..dof {
                q[j] = positions[i][j] + d[j] * (t - times[i]);
                v[j] = d[j];
            }
        }
        (q, v, a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One joint: 1 rad/s for 1 s, then 3 rad/s for 1 s, then rest. Continuous, exact on the
    /// straight parts, acceleration = change / shorter segment, and at rest on the last point
    /// half a segment after the end.
    #[test]
    fn blended_reference_is_continuous_bounded_and_on_the_polyline_outside_blends() {
        let positions = vec![vec![0.0], vec![1.0], vec![2.5], vec![4.0]];
        let times = vec![0.0, 1.0, 1.5, 2.0];
        let mut r = JointReference::new(&positions, &times);
        let (mut last_q, mut last_v) = (0.0, 0.0);
        for step in 1..2400 {
            let t = step as f64 * 1e-3;
            let (q, v, a) = r.at(t);
            if step > 1 {
                assert!((q[0] - last_q - 0.5 * (v[0] + last_v) * 1e-3).abs() < 1e-6, "q' = v at {t}");
            }
            assert!(v[0] <= 3.0 + 1e-12 && v[0] >= 0.0, "speed bounded at {t}: {}", v[0]);
            if [0.75, 1.25, 1.75, 2.25].iter().any(|b| (t - b).abs() < 1e-6) {
                // On a blend's edge either formula holds.
            } else if t < 0.75 {
                assert!((q[0] - t).abs() < 1e-12 && a[0] == 0.0, "on the line at {t}");
            } else if t < 1.25 {
                assert!((a[0] - 2.0 / 0.5).abs() < 1e-12, "2 rad/s over the 0.5 s segment");
            } else if t < 1.75 {
                assert!((q[0] - (1.0 + 3.0 * (t - 1.0))).abs() < 1e-12, "back on the line at {t}");
            } else if t < 2.25 {
                assert!((a[0] + 3.0 / 0.5).abs() < 1e-12, "to rest over the blend at {t}");
            } else {
                assert!(q[0] == 4.0 && v[0] == 0.0, "at rest on the last point at {t}");
            }
            last_q = q[0];
            last_v = v[0];
        }
        let at_knot = JointReference::new(&positions, &times).at(1.0).0[0];
        assert!((at_knot - (1.0 + 0.25 * 2.0 / 4.0)).abs() < 1e-12, "a quarter of the change × half-width off the knot");
    }
}

/// Executes `positions` timed by `times` (same length, increasing), plus `settle_s` at the end,
/// in `engine` (started at rest at `positions[0]`) under `servo`'s computed-torque law.
pub fn execute(
    engine: &mut dyn JointEngine,
    servo: &ServoOptions,
    robot: &RobotModel,
    positions: &[Vec<f64>],
    times: &[f64],
    settle_s: f64,
) -> Execution {
    let start = Instant::now();
    let dt = servo.timestep_s;
    let end = times.last().copied().unwrap_or(0.0) + settle_s;
    let steps_total = (end / dt).ceil() as usize;
    let mut steps = Vec::with_capacity(steps_total);
    let mut limit_events = Vec::new();
    let mut contact_times_s = Vec::new();
    let mut reference = JointReference::new(positions, times);
    let (mut max_err, mut sum_sq) = (0.0f64, 0.0);
    let omega = std::f64::consts::TAU * servo.bandwidth_hz;
    let (kp, kv) = (omega * omega, 2.0 * servo.damping_ratio * omega);
    for _ in 0..steps_total {
        let t = engine.time_s();
        let (q_ref, v_ref, a_ref) = reference.at(t);
        let (joints, velocities) = engine.state();
        for (k, (j, &q)) in robot.joints.iter().zip(&joints).enumerate() {
            if q < j.lower - 1e-6 || q > j.upper + 1e-6 {
                limit_events.push((t, k));
            }
        }
        let nozzle = engine.nozzle();
        let planned = Point3::from(robot.tool_pose(&q_ref).translation.vector);
        let err = (Point3::from(nozzle.translation.vector) - planned).norm();
        max_err = max_err.max(err);
        sum_sq += err * err;
        if engine.part_contact() == Some(true) {
            contact_times_s.push(t);
        }
        let wanted: Vec<f64> = (0..joints.len())
            .map(|k| a_ref[k] + kp * (q_ref[k] - joints[k]) + kv * (v_ref[k] - velocities[k]))
            .collect();
        let torques = engine.computed_torques(&wanted);
        steps.push(ExecutedStep {
            time_s: t,
            joints,
            nozzle,
            tracking_error_m: err,
        });
        engine.step(&torques);
    }
    let n = steps.len().max(1) as f64;
    Execution {
        max_tracking_error_m: max_err,
        rms_tracking_error_m: (sum_sq / n).sqrt(),
        sim_duration_s: engine.time_s(),
        steps,
        limit_events,
        engine_contact_times_s: engine.part_contact().map(|_| contact_times_s),
        wall_s: start.elapsed().as_secs_f64(),
    }
}
