//! Inverse kinematics for spraying: a 5-DoF task (nozzle position and spray axis; the roll
//! about the spray axis is free), solved by damped least squares seeded from the previous
//! solution, with the free roll and the arm's other redundancy spent in the null space on
//! staying near the middle of the joint ranges and near the seed (no wrist flips).

use nalgebra::{DMatrix, DVector, Point3, Unit, Vector3};

use super::RobotModel;

/// Options of the IK solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Iteration cap per pose.
    pub max_iterations: usize,
    /// The solver gives a pose up once its position error has shrunk by less than
    /// [`STALL_SHRINK`] over this many iterations while still above [`STALL_FLOOR_M`]: a pose
    /// out of reach stalls there (the spray axis may go on turning) and would otherwise run
    /// every iteration, for each stroke restart (0: never give up before the cap).
    pub stall_iterations: usize,
    /// Position tolerance, m.
    pub position_tolerance_m: f64,
    /// Spray-axis tolerance, rad.
    pub angle_tolerance_rad: f64,
    /// Damping λ of the least-squares step (near singularities the step shrinks instead of
    /// exploding).
    pub damping: f64,
    /// Null-space gain towards the middle of the joint ranges.
    pub centring_gain: f64,
    /// Null-space gain towards the seed (continuity).
    pub seed_gain: f64,
    /// Largest change of one joint per iteration, rad.
    pub max_step_rad: f64,
    /// Solutions keep this far inside every joint range (rad, or m for prismatic joints), so
    /// that a servo tracking a path along a limit does not overshoot it.
    pub limit_margin: f64,
    /// A change of any joint larger than this between consecutive poses is reported as a jump, rad.
    pub jump_threshold_rad: f64,
    /// Extra starting configurations tried for a stroke whose continuation from the previous
    /// stroke leaves poses unsolved (the seeded solver can end in a local minimum, typically a
    /// wrist pinned at a limit, where another branch reaches every pose).
    pub stroke_restarts: usize,
    /// Seed of the restart configurations (drawn uniformly inside the joint ranges).
    pub restart_seed: u64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            max_iterations: 300,
            stall_iterations: 20,
            position_tolerance_m: 1e-5,
            angle_tolerance_rad: 1e-4,
            damping: 0.02,
            centring_gain: 0.02,
            seed_gain: 0.05,
            max_step_rad: 0.2,
            limit_margin: 2e-3,
            jump_threshold_rad: 0.35,
            stroke_restarts: 12,
            restart_seed: 0,
        }
    }
}

/// Why a pose has no solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The solver did not reach the tolerances (out of reach, or blocked by joint limits).
    #[error(
        "unreachable: {position_error_m:.4} m and {angle_error_rad:.4} rad short after {iterations} iterations"
    )]
    Unreachable {
        /// Remaining position error, m.
        position_error_m: f64,
        /// Remaining spray-axis error, rad.
        angle_error_rad: f64,
        /// Iterations run.
        iterations: usize,
    },
}

/// Combined task error (m + rad) below which damping and secondary objectives fade out.
const FADE_ERROR: f64 = 1e-2;
/// A pose whose best position error over [`IkOptions::stall_iterations`] shrank to more than
/// this share of what it was has stalled: converging poses shrink it geometrically, by far
/// more than 1 % per window.
pub const STALL_SHRINK: f64 = 0.99;
/// Position errors below this never count as stalled: near the solution the spray axis may
/// still be converging while the position waits for it.
pub const STALL_FLOOR_M: f64 = 1e-3;

/// The spray axis of the tool frame: its x axis.
fn spray_axis(model: &RobotModel, q: &[f64]) -> (Point3<f64>, Vector3<f64>) {
    let t = model.tool_pose(q);
    (
        Point3::from(t.translation.vector),
        t.rotation * Vector3::x(),
    )
}

/// Rotation vector taking unit `a` onto unit `b` (perpendicular to `a`).
fn rotation_error(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let c = a.cross(b);
    let s = c.norm();
    let angle = s.atan2(a.dot(b));
    if s > 1e-12 {
        c * (angle / s)
    } else if a.dot(b) > 0.0 {
        Vector3::zeros()
    } else {
        // Opposite: any perpendicular axis will do.
        let p = if a.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        a.cross(&p).normalize() * std::f64::consts::PI
    }
}

/// Solves one pose: nozzle at `position` (root frame) spraying along `direction`, from `seed`.
pub fn solve_pose(
    model: &RobotModel,
    position: &Point3<f64>,
    direction: &Unit<Vector3<f64>>,
    seed: &[f64],
    options: &IkOptions,
) -> Result<Vec<f64>, IkError> {
    let n = model.dof();
    let mut q = DVector::from_column_slice(seed);
    let seed_v = q.clone();
    let mid = DVector::from_fn(n, |i, _| {
        let j = &model.joints[i];
        if j.lower.is_finite() && j.upper.is_finite() {
            0.5 * (j.lower + j.upper)
        } else {
            0.0
        }
    });
    let range = DVector::from_fn(n, |i, _| {
        let j = &model.joints[i];
        if j.lower.is_finite() && j.upper.is_finite() {
            (j.upper - j.lower).max(1e-6)
        } else {
            2.0 * std::f64::consts::TAU
        }
    });
    let mut errors = (f64::INFINITY, f64::INFINITY);
    // The best position error after each iteration, for the stall test.
    let mut best = Vec::with_capacity(options.max_iterations);
    let mut iterations = options.max_iterations;
    for iteration in 0..options.max_iterations {
        let (p, a) = spray_axis(model, q.as_slice());
        let e_p = position - p;
        let e_r = rotation_error(&a, direction);
        errors = (e_p.norm(), e_r.norm());
        if errors.0 < options.position_tolerance_m && errors.1 < options.angle_tolerance_rad {
            return Ok(q.iter().copied().collect());
        }
        best.push(best.last().map_or(errors.0, |&b: &f64| b.min(errors.0)));
        let w = options.stall_iterations;
        if w > 0 && iteration >= w && errors.0 > STALL_FLOOR_M && best[iteration] > STALL_SHRINK * best[iteration - w] {
            iterations = iteration;
            break;
        }
        // Task Jacobian: linear rows, and angular rows without the free roll about the spray axis.
        let full = model.jacobian(q.as_slice());
        let roll_free = nalgebra::Matrix3::identity() - a * a.transpose();
        let mut jac = DMatrix::zeros(6, n);
        jac.view_mut((0, 0), (3, n)).copy_from(&full.rows(0, 3));
        jac.view_mut((3, 0), (3, n))
            .copy_from(&(roll_free * full.rows(3, 3)));
        let err = DVector::from_iterator(6, e_p.iter().chain(e_r.iter()).copied());
        // Damping and the secondary objectives fade out near the solution: damped steps leave a
        // residual error proportional to them, and the last iterations should be Gauss–Newton.
        let fade = ((errors.0 + errors.1) / FADE_ERROR).min(1.0);
        let damping = (options.damping * fade).max(1e-6);
        let jjt = &jac * jac.transpose() + DMatrix::identity(6, 6) * damping.powi(2);
        let Some(inv) = jjt.try_inverse() else { break };
        let pinv = jac.transpose() * inv;
        let mut dq = &pinv * err;
        // Null space: towards mid-range and towards the seed, without disturbing the task.
        let gradient = (-(q.clone() - &mid).component_div(&range.component_mul(&range))
            * options.centring_gain
            - (q.clone() - &seed_v) * options.seed_gain)
            * fade;
        let null = DMatrix::identity(n, n) - &pinv * &jac;
        dq += null * gradient;
        let largest = dq.amax();
        if largest > options.max_step_rad {
            dq *= options.max_step_rad / largest;
        }
        q += dq;
        for (i, j) in model.joints.iter().enumerate() {
            let margin = options.limit_margin.min(0.25 * (j.upper - j.lower));
            q[i] = q[i].clamp(j.lower + margin, j.upper - margin);
        }
        if iteration + 1 == options.max_iterations {
            let (p, a) = spray_axis(model, q.as_slice());
            errors = ((position - p).norm(), rotation_error(&a, direction).norm());
        }
    }
    Err(IkError::Unreachable {
        position_error_m: errors.0,
        angle_error_rad: errors.1,
        iterations,
    })
}

/// Joint positions along a path, with what went wrong where.
#[derive(Debug, Clone, PartialEq)]
pub struct JointPath {
    /// One configuration per pose (a failed pose repeats the previous configuration).
    pub positions: Vec<Vec<f64>>,
    /// Poses without a solution, with the reason.
    pub failures: Vec<(usize, IkError)>,
    /// Poses where some joint moved more than the jump threshold from the previous pose.
    pub jumps: Vec<usize>,
}

impl JointPath {
    /// Share of poses solved.
    pub fn success_rate(&self) -> f64 {
        1.0 - self.failures.len() as f64 / self.positions.len().max(1) as f64
    }
}

/// One stroke solved from one starting configuration.
struct StrokeSolution {
    positions: Vec<Vec<f64>>,
    failures: Vec<(usize, IkError)>,
    jumps: Vec<usize>,
}

/// Solves the poses `range` of `targets` in order, each seeded from the previous solution and
/// the first from `seed`; gives up once more than `give_up_after` poses failed.
fn solve_stroke(
    model: &RobotModel,
    targets: &[(Point3<f64>, Unit<Vector3<f64>>)],
    range: std::ops::Range<usize>,
    seed: &[f64],
    give_up_after: usize,
    options: &IkOptions,
) -> Option<StrokeSolution> {
    let mut out = StrokeSolution {
        positions: Vec::with_capacity(range.len()),
        failures: Vec::new(),
        jumps: Vec::new(),
    };
    let mut seed = seed.to_vec();
    let first = range.start;
    for i in range {
        let (p, d) = &targets[i];
        match solve_pose(model, p, d, &seed, options) {
            Ok(q) => {
                if i > first
                    && q.iter()
                        .zip(&seed)
                        .any(|(a, b)| (a - b).abs() > options.jump_threshold_rad)
                {
                    out.jumps.push(i);
                }
                seed = q;
            }
            Err(e) => {
                out.failures.push((i, e));
                if out.failures.len() > give_up_after {
                    return None;
                }
            }
        }
        out.positions.push(seed.clone());
    }
    Some(out)
}

/// Solves a sequence of nozzle poses (root frame) stroke by stroke. Within a stroke every pose
/// is seeded from the previous solution (continuity); a stroke starts from the end of the
/// previous one, and where that leaves poses unsolved, from up to
/// [`IkOptions::stroke_restarts`] other configurations, keeping the start that solves the most
/// poses (ties: the one nearest the previous configuration). `strokes` are consecutive ranges
/// covering `targets`; the first stroke is seeded from `start`.
pub fn solve_path(
    model: &RobotModel,
    targets: &[(Point3<f64>, Unit<Vector3<f64>>)],
    strokes: &[std::ops::Range<usize>],
    start: &[f64],
    options: &IkOptions,
) -> JointPath {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(options.restart_seed);
    let mut path = JointPath {
        positions: Vec::with_capacity(targets.len()),
        failures: Vec::new(),
        jumps: Vec::new(),
    };
    let mut previous = start.to_vec();
    for range in strokes {
        let distance = |q: &[f64]| -> f64 {
            q.iter()
                .zip(&previous)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let mut best = solve_stroke(model, targets, range.clone(), &previous, usize::MAX, options)
            .expect("no give-up limit");
        let mut best_distance = best.positions.first().map_or(0.0, |q| distance(q));
        for _ in 0..options.stroke_restarts {
            if best.failures.is_empty() {
                break;
            }
            let seed: Vec<f64> = model
                .joints
                .iter()
                .map(|j| {
                    let (lo, hi) = j.sampling_range();
                    rng.random_range(lo..hi)
                })
                .collect();
            // The start pose alone first: most random configurations fail it.
            let Ok(first) = solve_pose(model, &targets[range.start].0, &targets[range.start].1, &seed, options)
            else {
                continue;
            };
            if let Some(candidate) =
                solve_stroke(model, targets, range.clone(), &first, best.failures.len(), options)
            {
                let d = distance(&candidate.positions[0]);
                if candidate.failures.len() < best.failures.len()
                    || (candidate.failures.len() == best.failures.len() && d < best_distance)
                {
                    best = candidate;
                    best_distance = d;
                }
            }
        }
        if let Some(last) = best.positions.last() {
            previous = last.clone();
        }
        path.positions.extend(best.positions);
        path.failures.extend(best.failures);
        path.jumps.extend(best.jumps);
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn arm() -> RobotModel {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf");
        RobotModel::from_urdf(&path, "nozzle").unwrap()
    }

    #[test]
    fn zero_pose_matches_the_published_dimensions() {
        let m = arm();
        assert_eq!(m.dof(), 6);
        // Nozzle at zero: x = 0.32 + 1.1825 + 0.2 + 0.35 (gun), z = 0.78 + 1.28 + 0.2.
        let t = m.tool_pose(&[0.0; 6]);
        assert!((t.translation.vector - Vector3::new(2.0525, 0.0, 2.26)).norm() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = arm();
        let q = [0.3, -0.2, 0.4, 0.5, -0.6, 0.7];
        let jac = m.jacobian(&q);
        let h = 1e-7;
        for i in 0..6 {
            let mut qp = q;
            qp[i] += h;
            let dp = (m.tool_pose(&qp).translation.vector - m.tool_pose(&q).translation.vector) / h;
            assert!(
                (dp - jac.fixed_view::<3, 1>(0, i)).norm() < 1e-5,
                "joint {i}"
            );
        }
    }

    #[test]
    fn reaches_a_pose_and_reports_an_unreachable_one() {
        let m = arm();
        let home = [0.0, 0.0, 0.0, 0.0, -0.5, 0.0];
        let target = Point3::new(1.8, 0.3, 1.2);
        let down = Unit::new_normalize(Vector3::new(0.2, 0.0, -1.0));
        let q = solve_pose(&m, &target, &down, &home, &IkOptions::default()).unwrap();
        assert!(m.within_limits(&q));
        let t = m.tool_pose(&q);
        assert!((Point3::from(t.translation.vector) - target).norm() < 1e-5);
        assert!((t.rotation * Vector3::x() - down.into_inner()).norm() < 2e-4);
        let far = Point3::new(6.0, 0.0, 1.0);
        let Err(IkError::Unreachable { iterations, position_error_m, .. }) = solve_pose(&m, &far, &down, &home, &IkOptions::default()) else {
            panic!("a point 6 m away is out of reach");
        };
        // Stretched out towards it, the arm stalls and is given up well before the cap, no
        // farther short than the cap leaves it (measured: 2.83 m at 100 iterations, 2.90 at 300).
        let capped = IkOptions { stall_iterations: 0, ..Default::default() };
        let Err(IkError::Unreachable { iterations: all, position_error_m: capped_error, .. }) = solve_pose(&m, &far, &down, &home, &capped) else {
            panic!("still out of reach");
        };
        assert_eq!(all, capped.max_iterations);
        assert!(iterations < all / 2, "gave up after {iterations} iterations");
        assert!(position_error_m <= 1.01 * capped_error, "{position_error_m} vs {capped_error}");
    }

    #[test]
    fn a_straight_stroke_is_continuous() {
        let m = arm();
        let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
        // A 1 m pass at 4 mm steps, 0.25 m above a table at z = 0.8.
        let targets: Vec<_> = (0..=250)
            .map(|i| (Point3::new(1.9, -0.5 + 0.004 * i as f64, 1.05), down))
            .collect();
        let path = solve_path(
            &m,
            &targets,
            &[0..targets.len()],
            &[0.0, 0.0, 0.0, 0.0, -0.5, 0.0],
            &IkOptions::default(),
        );
        assert!(path.failures.is_empty(), "{:?}", path.failures.first());
        assert!(path.jumps.is_empty(), "jumps at {:?}", path.jumps);
        let largest_step = path
            .positions
            .windows(2)
            .skip(1)
            .flat_map(|w| {
                w[0].iter()
                    .zip(&w[1])
                    .map(|(a, b)| (a - b).abs())
                    .collect::<Vec<_>>()
            })
            .fold(0.0, f64::max);
        assert!(
            largest_step < 0.02,
            "largest joint step between 4 mm poses: {largest_step} rad"
        );
    }

    #[test]
    fn a_stroke_stuck_at_a_joint_limit_is_restarted_from_another_configuration() {
        let m = arm();
        // Seeded at joint 1 = −160°, the short way to a stroke at +160° crosses ±180°, where
        // joint 1 stops at −170°: the continuation is stuck, another start is not.
        let seed = [(-160f64).to_radians(), 0.0, 0.0, 0.0, -0.5, 0.0];
        let (c, s) = (160f64.to_radians().cos(), 160f64.to_radians().sin());
        let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
        let targets: Vec<_> = (0..20)
            .map(|i| {
                let r = 1.8 + 0.01 * i as f64;
                (Point3::new(r * c, r * s, 1.2), down)
            })
            .collect();
        let strokes = [0..targets.len()];
        let stuck = solve_path(
            &m,
            &targets,
            &strokes,
            &seed,
            &IkOptions {
                stroke_restarts: 0,
                ..Default::default()
            },
        );
        assert_eq!(stuck.failures.len(), targets.len(), "continuation alone is stuck");
        let restarted = solve_path(&m, &targets, &strokes, &seed, &IkOptions::default());
        assert!(restarted.failures.is_empty(), "{:?}", restarted.failures.first());
        assert!(restarted.jumps.is_empty(), "jumps at {:?}", restarted.jumps);
        for q in &restarted.positions {
            assert!(m.within_limits(q));
        }
    }
}
