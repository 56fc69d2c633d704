//! Time-parameterisation of a joint path: the nozzle moves at the programmed speed (along
//! strokes, or the faster transition speed between them), slowed wherever a joint would exceed
//! its speed or acceleration limit, never the other way round. The robot starts and ends at rest.

use nalgebra::Point3;

use super::RobotModel;

/// Speeds and limits for [`time_parameterise`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingOptions {
    /// Nozzle speed along strokes, m/s.
    pub tcp_speed_m_s: f64,
    /// Nozzle speed between strokes, m/s.
    pub transition_speed_m_s: f64,
    /// Share of each joint's speed limit that may be used.
    pub joint_speed_share: f64,
    /// Acceleration limit of every revolute joint, rad/s².
    pub joint_acceleration_rad_s2: f64,
    /// Acceleration limit of every prismatic joint (a rail), m/s².
    pub prismatic_acceleration_m_s2: f64,
}

/// A timed joint path.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedPath {
    /// Time of every pose, from 0.
    pub times_s: Vec<f64>,
    /// Segments (pose i → i + 1) that run slower than programmed, with their speed as a share of
    /// the programmed one.
    pub slowed: Vec<(usize, f64)>,
}

impl TimedPath {
    /// Total duration, s.
    pub fn cycle_time_s(&self) -> f64 {
        self.times_s.last().copied().unwrap_or(0.0)
    }
}

/// Shortest segment duration, s: keeps velocities finite for repeated poses.
const MIN_SEGMENT_S: f64 = 1e-4;
/// Acceleration passes before giving up on the last percent (never below the velocity limits).
const MAX_PASSES: usize = 500;

/// Per-joint velocities of every segment for durations `dt`.
fn velocities(q: &[Vec<f64>], dt: &[f64]) -> Vec<Vec<f64>> {
    q.windows(2)
        .zip(dt)
        .map(|(w, &t)| w[1].iter().zip(&w[0]).map(|(b, a)| (b - a) / t).collect())
        .collect()
}

/// Times `positions` (joint configurations) whose nozzle points are `tcp` (same length);
/// `transition[i]` marks segment i → i + 1 as a move between strokes.
pub fn time_parameterise(
    model: &RobotModel,
    positions: &[Vec<f64>],
    tcp: &[Point3<f64>],
    transition: &[bool],
    options: &TimingOptions,
) -> TimedPath {
    let speeds: Vec<f64> = transition
        .iter()
        .map(|&t| if t { options.transition_speed_m_s } else { options.tcp_speed_m_s })
        .collect();
    time_parameterise_at_speeds(model, positions, tcp, &speeds, options)
}

/// [`time_parameterise`] with the programmed nozzle speed of every segment given (m/s; the
/// options' TCP and transition speeds are not used).
pub fn time_parameterise_at_speeds(
    model: &RobotModel,
    positions: &[Vec<f64>],
    tcp: &[Point3<f64>],
    speeds_m_s: &[f64],
    options: &TimingOptions,
) -> TimedPath {
    let n = positions.len();
    if n < 2 {
        return TimedPath {
            times_s: vec![0.0; n],
            slowed: Vec::new(),
        };
    }
    let vmax: Vec<f64> = model
        .joints
        .iter()
        .map(|j| j.max_velocity * options.joint_speed_share)
        .collect();
    let nominal: Vec<f64> = (0..n - 1)
        .map(|i| ((tcp[i + 1] - tcp[i]).norm() / speeds_m_s[i]).max(MIN_SEGMENT_S))
        .collect();
    // Velocity limits: stretch each segment until every joint is within its limit.
    let mut dt: Vec<f64> = (0..n - 1)
        .map(|i| {
            let joint_bound = positions[i + 1]
                .iter()
                .zip(&positions[i])
                .zip(&vmax)
                .map(|((b, a), v)| (b - a).abs() / v)
                .fold(0.0, f64::max);
            nominal[i].max(joint_bound)
        })
        .collect();
    // Acceleration limits: where the velocity change between neighbouring segments (or from and to
    // rest at the ends) is too fast, stretch both segments; stretching only slows joints down, so
    // the velocity limits stay satisfied.
    let amax: Vec<f64> = model
        .joints
        .iter()
        .map(|j| match j.kind {
            super::JointKind::Revolute => options.joint_acceleration_rad_s2,
            super::JointKind::Prismatic => options.prismatic_acceleration_m_s2,
        })
        .collect();
    for _ in 0..MAX_PASSES {
        let v = velocities(positions, &dt);
        let mut changed = false;
        for k in 0..=n - 1 {
            // Point k sits between segment k − 1 and segment k (either may be rest).
            let (before, after) = (k.checked_sub(1), (k < n - 1).then_some(k));
            // The executed reference changes velocity over a blend as long as the shorter
            // neighbouring segment (`sim::execute`); at the ends, over half the segment.
            let span = match (before, after) {
                (Some(b), Some(a)) => dt[b].min(dt[a]),
                (Some(i), None) | (None, Some(i)) => 0.5 * dt[i],
                (None, None) => 0.0,
            };
            let dof = positions[0].len();
            // The largest acceleration as a share of its joint's limit.
            let worst = (0..dof)
                .map(|j| {
                    let vb = before.map_or(0.0, |i| v[i][j]);
                    let va = after.map_or(0.0, |i| v[i][j]);
                    (va - vb).abs() / span / amax[j]
                })
                .fold(0.0, f64::max);
            if worst > 1.0 + 1e-9 {
                let stretch = worst.sqrt().min(1.5);
                for i in [before, after].into_iter().flatten() {
                    dt[i] *= stretch;
                }
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let mut times_s = Vec::with_capacity(n);
    let mut t = 0.0;
    times_s.push(t);
    for d in &dt {
        t += d;
        times_s.push(t);
    }
    let slowed = dt
        .iter()
        .zip(&nominal)
        .enumerate()
        .filter(|(_, (d, nom))| **d > **nom * 1.001)
        .map(|(i, (d, nom))| (i, nom / d))
        .collect();
    TimedPath { times_s, slowed }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn arm() -> RobotModel {
        RobotModel::from_urdf(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf"),
            "nozzle",
        )
        .unwrap()
    }

    #[test]
    fn limits_are_never_exceeded_and_slow_parts_are_reported() {
        let m = arm();
        // A wavy joint path with a fast wrist swing in the middle.
        let positions: Vec<Vec<f64>> = (0..400)
            .map(|i| {
                let s = i as f64 / 399.0;
                let swing = if (150..250).contains(&i) {
                    2.0 * ((s - 0.375) * 40.0).sin()
                } else {
                    0.0
                };
                vec![0.5 * s, 0.2 * s, -0.3 * s, swing, -0.5, 0.1 * s]
            })
            .collect();
        let tcp: Vec<Point3<f64>> = positions
            .iter()
            .map(|q| Point3::from(m.tool_pose(q).translation.vector))
            .collect();
        let transition = vec![false; 399];
        let options = TimingOptions {
            tcp_speed_m_s: 0.4,
            transition_speed_m_s: 0.8,
            joint_speed_share: 0.8,
            joint_acceleration_rad_s2: 5.0,
            prismatic_acceleration_m_s2: 1.0,
        };
        let timed = time_parameterise(&m, &positions, &tcp, &transition, &options);
        let dt: Vec<f64> = timed.times_s.windows(2).map(|w| w[1] - w[0]).collect();
        let v = velocities(&positions, &dt);
        for seg in &v {
            for (j, vj) in seg.iter().enumerate() {
                assert!(
                    vj.abs() <= m.joints[j].max_velocity * 0.8 * (1.0 + 1e-9),
                    "joint {j} at {vj} rad/s"
                );
            }
        }
        for k in 1..v.len() {
            for (j, (now, before)) in v[k].iter().zip(&v[k - 1]).enumerate() {
                let a = (now - before).abs() / (0.5 * (dt[k] + dt[k - 1]));
                assert!(
                    a <= 5.0 * (1.0 + 1e-6),
                    "joint {j} accelerates at {a} rad/s² at {k}"
                );
            }
        }
        assert!(
            timed.slowed.iter().any(|(i, _)| (150..250).contains(i)),
            "the wrist swing is slowed down"
        );
        // Elsewhere the nozzle keeps close to 400 mm/s.
        let steady = (tcp[320] - tcp[300]).norm() / (timed.times_s[320] - timed.times_s[300]);
        assert!((steady - 0.4).abs() < 0.02, "steady speed {steady} m/s");
    }
}
