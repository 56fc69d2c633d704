//! A painting program in a scene, end to end: the part and its path, nozzle targets in the
//! robot's frame, IK, time-parameterisation, MuJoCo execution and collision checks, summarised
//! in an [`ExecutionReport`].

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::Serialize;

use super::{Execution, ServoOptions, SimError, build_cell, execute};
use crate::dataset::Category;
use crate::dataset::generate::{GenerateOptions, generate_part};
use crate::dataset::layout::open_dataset;
use crate::geometry::{MeshBvh, MeshReadOptions, TriMesh, read_mesh};
use crate::robot::{
    IkOptions, JointKind, RobotCollider, RobotModel, TimingOptions, solve_path, time_parameterise,
};
use crate::scene::{PartSource, Scene};
use crate::trajectory::Trajectory;

/// The scene's part: its mesh (part frame, metres), its category and, where the source has one,
/// the expert path.
pub struct ScenePart {
    /// The mesh.
    pub mesh: TriMesh,
    /// The category.
    pub category: Category,
    /// The expert (or dataset) demonstration.
    pub expert: Option<Trajectory>,
}

/// Loads the scene's part.
pub fn load_part(scene: &Scene) -> Result<ScenePart, SimError> {
    Ok(match &scene.part.source {
        PartSource::Procedural {
            category,
            seed,
            index,
        } => {
            let options = GenerateOptions {
                seed: *seed,
                ..Default::default()
            };
            let part = generate_part(*category, *index, &options);
            ScenePart {
                mesh: part.mesh,
                category: *category,
                expert: Some(part.trajectory),
            }
        }
        PartSource::Dataset { root, category, id } => {
            let dirs = open_dataset(root)?;
            let dir = dirs
                .iter()
                .find(|d| d.name == category.name())
                .ok_or_else(|| SimError::MissingSample {
                    root: root.clone(),
                    what: category.name().to_string(),
                })?;
            let sample = dir.load(id)?;
            ScenePart {
                mesh: sample.mesh,
                category: *category,
                expert: Some(sample.trajectory),
            }
        }
        PartSource::Mesh {
            file,
            unit,
            category,
        } => {
            let mesh = read_mesh(
                file,
                &MeshReadOptions {
                    unit: *unit,
                    ..Default::default()
                },
            )?;
            ScenePart {
                mesh,
                category: *category,
                expert: None,
            }
        }
    })
}

/// What `covsim execute` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExecutionReport {
    /// Poses in the path.
    pub poses: usize,
    /// Share of poses with an IK solution.
    pub ik_success_rate: f64,
    /// How many poses had none.
    pub unreachable_poses: usize,
    /// The first unreachable poses (indices), at most 20.
    pub first_unreachable: Vec<usize>,
    /// Unreachable poses in each stroke.
    pub unreachable_per_stroke: Vec<usize>,
    /// Poses where a joint jumped more than the IK's threshold.
    pub ik_jumps: usize,
    /// Programmed duration, s (including turntable moves).
    pub cycle_time_s: f64,
    /// Time spent waiting for the turntable, s.
    pub turntable_wait_s: f64,
    /// Turntable angle of every stroke, degrees.
    pub turntable_angles_deg: Vec<f64>,
    /// Segments slowed below the programmed speed by joint limits.
    pub slowed_segments: usize,
    /// Lowest speed as a share of the programmed one.
    pub min_speed_share: f64,
    /// Largest nozzle tracking error, m.
    pub max_tracking_error_m: f64,
    /// RMS nozzle tracking error, m.
    pub rms_tracking_error_m: f64,
    /// Simulation steps checked for collisions that had one.
    pub collision_steps: usize,
    /// Of those, the steps while a stroke was painted (the rest are transitions between strokes).
    pub collision_steps_painting: usize,
    /// Links that touched the part.
    pub colliding_links: Vec<String>,
    /// Steps with a joint outside its range.
    pub joint_limit_events: usize,
    /// The joints that left their range, with the largest excursion beyond it (rad, or m for
    /// prismatic joints).
    pub joint_limit_excursions: Vec<(String, f64)>,
    /// Simulation steps.
    pub sim_steps: usize,
    /// Wall time of the simulation loop, s.
    pub sim_wall_s: f64,
    /// Simulated seconds per wall-clock second.
    pub real_time_factor: f64,
}

/// The executed program: the report, the per-step record and what is needed to place it in the
/// part's frame.
pub struct ProgramRun {
    /// The summary.
    pub report: ExecutionReport,
    /// Every simulation step (robot root frame).
    pub execution: Execution,
    /// The robot root frame in the world.
    pub base: Isometry3<f64>,
    /// The robot.
    pub robot: RobotModel,
    /// The nozzle targets, turntable angles and part placement.
    pub nozzle: NozzleTargets,
    /// Planned time of every pose, s.
    pub pose_times_s: Vec<f64>,
    /// Planned joint positions of every pose.
    pub joint_path: Vec<Vec<f64>>,
}

impl ProgramRun {
    /// The stroke being painted at time `t_s`, if any (the gun is off between strokes).
    pub fn painting_stroke(&self, strokes: &[std::ops::Range<usize>], t_s: f64) -> Option<usize> {
        let k = strokes
            .partition_point(|r| self.pose_times_s[r.start] <= t_s)
            .checked_sub(1)?;
        (t_s <= self.pose_times_s[strokes[k].end - 1]).then_some(k)
    }
}

/// The turntable angle of every stroke: the multiple of 90° that turns the stroke's mean spray
/// direction most nearly away from the robot (so the surface faces it); with no turntable, 0.
/// Strokes sprayed vertically keep the previous angle.
fn turntable_angles(
    path: &Trajectory,
    part_world: &Isometry3<f64>,
    base: &Isometry3<f64>,
    turntable: bool,
) -> Vec<f64> {
    let strokes = path.strokes();
    if !turntable {
        return vec![0.0; strokes.len()];
    }
    let dirs = path.directions().expect("checked by the caller");
    // Horizontal direction from the robot's base towards the part.
    let away = (part_world.translation.vector - base.translation.vector).xy();
    let away = if away.norm() > 1e-9 {
        away.normalize()
    } else {
        nalgebra::Vector2::x()
    };
    let mut previous = 0.0;
    strokes
        .iter()
        .map(|r| {
            let mean: Vector3<f64> = r
                .clone()
                .map(|i| part_world.rotation * dirs[i].into_inner())
                .sum();
            let horizontal = mean.xy();
            if horizontal.norm() < 0.3 * r.len() as f64 {
                return previous;
            }
            let best = (0..4)
                .map(|k| f64::from(k) * std::f64::consts::FRAC_PI_2)
                .max_by(|a, b| {
                    let score = |t: f64| {
                        (nalgebra::Rotation2::new(t) * horizontal)
                            .normalize()
                            .dot(&away)
                    };
                    score(*a).total_cmp(&score(*b))
                })
                .unwrap_or(0.0);
            // Turn the short way: −90° rather than +270°.
            let best = if best > std::f64::consts::PI {
                best - std::f64::consts::TAU
            } else {
                best
            };
            previous = best;
            best
        })
        .collect()
}

/// Where the nozzle must be for every pose of a path: the turntable angle of every stroke and
/// the nozzle targets (position and spray axis) in the robot's root frame.
pub struct NozzleTargets {
    /// The robot root frame in the world.
    pub base: Isometry3<f64>,
    /// Turntable angle of every stroke, rad.
    pub angles: Vec<f64>,
    /// Nozzle position and spray axis of every pose, root frame.
    pub targets: Vec<(Point3<f64>, Unit<Vector3<f64>>)>,
    /// The part in the root frame at a turntable angle: pivot about the vertical through the
    /// part's vertex mean.
    pivot_world: Point3<f64>,
    part_world: Isometry3<f64>,
}

impl NozzleTargets {
    /// Computes the targets of `path` (part frame, with spray directions) on `part` in `scene`.
    pub fn new(scene: &Scene, part: &ScenePart, path: &Trajectory) -> Result<Self, SimError> {
        let dirs = path.directions().ok_or(SimError::NoDirections)?;
        let base = scene.robot.base.isometry();
        let part_world = scene.part.pose.isometry();
        let angles = turntable_angles(path, &part_world, &base, scene.part.turntable.is_some());
        let pivot_world = part_world * part.mesh.vertex_mean();
        let mut this = Self {
            base,
            angles,
            targets: Vec::with_capacity(path.len()),
            pivot_world,
            part_world,
        };
        // Back from the deposit point along the spray axis.
        let standoff = scene.gun.standoff_m;
        for (range, &angle) in path.strokes().iter().zip(&this.angles) {
            let frame = this.part_in_root_at(angle);
            for i in range.clone() {
                let (p, d) = (path.points()[i], dirs[i].into_inner());
                this.targets.push((
                    frame * (p - d * standoff),
                    Unit::new_normalize(frame.rotation * d),
                ));
            }
        }
        Ok(this)
    }

    /// The part frame in the robot's root frame with the turntable at `angle` (rad).
    pub fn part_in_root_at(&self, angle: f64) -> Isometry3<f64> {
        let pivot = self.pivot_world.coords;
        let turn = Isometry3::from_parts(
            Translation3::from(pivot),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
        ) * Translation3::from(-pivot);
        self.base.inverse() * turn * self.part_world
    }
}

/// The scene's home configuration in the robot's joint order and units (rad, m): revolute joints
/// from `robot.home_deg`, prismatic ones from `robot.home_mm`.
pub fn home_configuration(scene: &Scene, robot: &RobotModel) -> Result<Vec<f64>, SimError> {
    let revolute = robot
        .joints
        .iter()
        .filter(|j| j.kind == JointKind::Revolute)
        .count();
    let prismatic = robot.dof() - revolute;
    let (deg, mm) = (&scene.robot.home_deg, &scene.robot.home_mm);
    if deg.len() != revolute || mm.len() != prismatic {
        return Err(SimError::HomeLength {
            got_deg: deg.len(),
            revolute,
            got_mm: mm.len(),
            prismatic,
        });
    }
    let (mut deg, mut mm) = (deg.iter(), mm.iter());
    Ok(robot
        .joints
        .iter()
        .map(|j| match j.kind {
            JointKind::Revolute => deg.next().expect("counted").to_radians(),
            JointKind::Prismatic => mm.next().expect("counted") * 1e-3,
        })
        .collect())
}

/// The largest excursion beyond its range of every joint that left it.
fn limit_excursions(robot: &RobotModel, execution: &Execution) -> Vec<(String, f64)> {
    let mut worst = vec![0.0f64; robot.dof()];
    for step in &execution.steps {
        for (w, (j, &q)) in worst.iter_mut().zip(robot.joints.iter().zip(&step.joints)) {
            *w = w.max(j.lower - q).max(q - j.upper);
        }
    }
    robot
        .joints
        .iter()
        .zip(worst)
        .filter(|(_, w)| *w > 1e-6)
        .map(|(j, w)| (j.name.clone(), w))
        .collect()
}

/// Collision checks run on every this many simulation steps.
const COLLISION_STRIDE: usize = 10;

/// Executes `path` (part frame, metres, with spray directions) on `part` in `scene`.
pub fn run_program(
    scene: &Scene,
    part: &ScenePart,
    path: &Trajectory,
) -> Result<ProgramRun, SimError> {
    let robot = RobotModel::from_urdf(&scene.robot.urdf, &scene.robot.tool_link)?;
    let home = home_configuration(scene, &robot)?;
    let nozzle = NozzleTargets::new(scene, part, path)?;
    let (base, angles, targets) = (nozzle.base, &nozzle.angles, &nozzle.targets);
    let strokes = path.strokes();
    let part_in_root_at = |angle: f64| nozzle.part_in_root_at(angle);
    let joints = solve_path(&robot, targets, &strokes, &home, &IkOptions::default());
    let transitions: Vec<bool> = path.stroke_ids().windows(2).map(|w| w[0] != w[1]).collect();
    let tcp: Vec<Point3<f64>> = targets.iter().map(|(p, _)| *p).collect();
    let m = &scene.motion;
    let timing = TimingOptions {
        tcp_speed_m_s: m.tcp_speed_mm_s * 1e-3,
        transition_speed_m_s: m.transition_speed_mm_s * 1e-3,
        joint_speed_share: m.joint_speed_share,
        joint_acceleration_rad_s2: m.joint_acceleration_deg_s2.to_radians(),
        prismatic_acceleration_m_s2: m.prismatic_acceleration_mm_s2 * 1e-3,
    };
    let mut timed = time_parameterise(&robot, &joints.positions, &tcp, &transitions, &timing);
    // The robot waits at the end of a stroke while the turntable turns to the next stroke's angle.
    let mut turntable_s = 0.0;
    if let Some(t) = scene.part.turntable {
        for (k, pair) in angles.windows(2).enumerate() {
            let turn_s = (pair[1] - pair[0]).abs().to_degrees() / t.speed_deg_s;
            let seg = strokes[k].end - 1;
            let have = timed.times_s[seg + 1] - timed.times_s[seg];
            if turn_s > have {
                for time in &mut timed.times_s[seg + 1..] {
                    *time += turn_s - have;
                }
                turntable_s += turn_s - have;
            }
        }
    }
    let servo = ServoOptions {
        timestep_s: scene.sim.timestep_s,
        bandwidth_hz: scene.sim.servo_bandwidth_hz,
        damping_ratio: scene.sim.servo_damping_ratio,
    };
    let cell = build_cell(&scene.robot.urdf, &robot, &servo)?;
    let execution = execute(&cell, &robot, &joints.positions, &timed.times_s, 0.5);
    // One BVH per turntable angle used; each step is checked against the part as it stands then.
    let mut meshes: Vec<(f64, MeshBvh)> = Vec::new();
    for &a in angles {
        if !meshes.iter().any(|(b, _)| *b == a) {
            let frame = part_in_root_at(a);
            meshes.push((a, MeshBvh::new(&part.mesh.map_vertices(|p| frame * p))));
        }
    }
    let stroke_start_times: Vec<f64> = strokes.iter().map(|r| timed.times_s[r.start]).collect();
    let collider = RobotCollider::new(&robot);
    let mut colliding = std::collections::BTreeSet::new();
    let mut collision_steps = 0;
    let mut collision_steps_painting = 0;
    for step in execution.steps.iter().step_by(COLLISION_STRIDE) {
        let stroke = stroke_start_times
            .partition_point(|&t| t <= step.time_s)
            .saturating_sub(1);
        let angle = angles[stroke];
        let part_mesh = &meshes
            .iter()
            .find(|(b, _)| *b == angle)
            .expect("a BVH per angle")
            .1;
        let hits = collider.colliding_shapes(&robot, &step.joints, part_mesh);
        if !hits.is_empty() {
            collision_steps += 1;
            if step.time_s <= timed.times_s[strokes[stroke].end - 1] {
                collision_steps_painting += 1;
            }
            colliding.extend(hits.into_iter().map(|i| robot.shapes[i].link.clone()));
        }
    }
    let report = ExecutionReport {
        poses: path.len(),
        ik_success_rate: joints.success_rate(),
        unreachable_poses: joints.failures.len(),
        first_unreachable: joints.failures.iter().take(20).map(|(i, _)| *i).collect(),
        unreachable_per_stroke: strokes
            .iter()
            .map(|r| {
                joints
                    .failures
                    .iter()
                    .filter(|(i, _)| r.contains(i))
                    .count()
            })
            .collect(),
        ik_jumps: joints.jumps.len(),
        cycle_time_s: timed.cycle_time_s(),
        turntable_wait_s: turntable_s,
        turntable_angles_deg: angles.iter().map(|a| a.to_degrees()).collect(),
        slowed_segments: timed.slowed.len(),
        min_speed_share: timed.slowed.iter().map(|(_, s)| *s).fold(1.0, f64::min),
        max_tracking_error_m: execution.max_tracking_error_m,
        rms_tracking_error_m: execution.rms_tracking_error_m,
        collision_steps,
        collision_steps_painting,
        colliding_links: colliding.into_iter().collect(),
        joint_limit_events: execution.limit_events.len(),
        joint_limit_excursions: limit_excursions(&robot, &execution),
        sim_steps: execution.steps.len(),
        sim_wall_s: execution.wall_s,
        real_time_factor: execution.sim_duration_s / execution.wall_s.max(1e-9),
    };
    let joint_path = joints.positions;
    Ok(ProgramRun {
        report,
        execution,
        base,
        robot,
        pose_times_s: timed.times_s,
        joint_path,
        nozzle,
    })
}
