//! A painting program in a scene, end to end: the part and its path, nozzle targets in the
//! robot's frame, IK, time-parameterisation, execution in the scene's engine and collision checks, summarised
//! in an [`ExecutionReport`].

use std::time::Instant;

use nalgebra::{Isometry3, Point3};

pub use super::execution_report::{CollisionStep, CycleTime, ExecutionReport};
pub use super::home::home_configuration;
pub use super::robot_check::load_part;
pub use super::scene_part::ScenePart;
use super::motion::{
    CollisionChecker, MotionOptions, RobotProgram, Route, SegmentKind, build_program,
};
pub use super::nozzle_targets::NozzleTargets;
use super::verdict::Verdict;
use super::{EngineKind, Execution, MujocoEngine, RapierCell, RapierObstacles, ServoOptions, SimError, build_cell, execute};
use crate::limits::{MAX_SIM_STEPS, ResourceLimit};
use crate::robot::{
    IkOptions, RobotModel, RobotSource, TimingOptions, solve_path, time_parameterise_at_speeds,
};
use crate::scene::Scene;
use crate::trajectory::Trajectory;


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
    /// Where the robot was read from (its URDF, package paths and tool): the log reads its
    /// visual meshes from there.
    pub robot_source: RobotSource,
    /// The nozzle targets, turntable angles and part placement.
    pub nozzle: NozzleTargets,
    /// Planned time of every pose, s.
    pub pose_times_s: Vec<f64>,
    /// The share of the gun's flow each stroke is sprayed at (the path's flow scales; 1 without).
    pub stroke_flow_scales: Vec<f64>,
    /// Planned joint positions of every pose.
    pub joint_path: Vec<Vec<f64>>,
    /// The whole program: every commanded point from home to home.
    pub program: RobotProgram,
    /// Planned time of every commanded point, s.
    pub program_times_s: Vec<f64>,
    /// Times of the checked simulation steps that were in collision, s, in order; each stands
    /// for the [`ProgramRun::collision_check_interval_s`] from it.
    pub collision_times_s: Vec<f64>,
    /// Time between collision checks, s.
    pub collision_check_interval_s: f64,
    /// Wall time of each phase.
    pub timings: ProgramTimings,
}

/// Wall time of each phase of [`run_program`], s (`covsim bench eval` reports them).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ProgramTimings {
    /// Loading the robot, nozzle targets and IK of every pose.
    pub ik_s: f64,
    /// The program around the strokes: approaches, retreats, transitions (routes, RRT) and their
    /// collision checks.
    pub motion_planning_s: f64,
    /// Time-parameterisation.
    pub timing_s: f64,
    /// Building the engine's model of the cell.
    pub cell_build_s: f64,
    /// The servo loop in the engine.
    pub stepping_s: f64,
    /// Collision checks of the executed steps.
    pub collision_checks_s: f64,
    /// The report's passes over the steps (speeds, accelerations, limits).
    pub report_s: f64,
}

impl ProgramRun {
    /// Whether the robot was in collision at `t_s` (by the check that stands for that time).
    pub fn in_collision_at(&self, t_s: f64) -> bool {
        let after = self
            .collision_times_s
            .partition_point(|&t| t <= t_s + 1e-12);
        after > 0
            && t_s < self.collision_times_s[after - 1] + self.collision_check_interval_s - 1e-12
    }

    /// The stroke being painted at time `t_s`, if any (the gun is off between strokes).
    pub fn painting_stroke(&self, strokes: &[std::ops::Range<usize>], t_s: f64) -> Option<usize> {
        let k = strokes
            .partition_point(|r| self.pose_times_s[r.start] <= t_s)
            .checked_sub(1)?;
        (t_s <= self.pose_times_s[strokes[k].end - 1]).then_some(k)
    }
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

/// Share of the transition speed at which joint-space moves (transitions, home) are timed: the
/// nozzle speed is not linear in the joints, and the executed motion runs up to 1 % over its
/// reference's (the blended reference of `sim::execute`; measured on the shipped scenes: at
/// most 764 mm/s for 760 programmed), so this leaves room below the transition speed. (With the
/// piecewise-linear reference before, the servo overshot by up to 13 % and the share was 0.85.)
const JOINT_MOVE_SPEED_SHARE: f64 = 0.95;

/// Collision checks run on every this many simulation steps.
const COLLISION_STRIDE: usize = 10;

/// The unreachable poses and collision steps the report lists by name (the first of each).
const FIRST_LISTED: usize = 20;

/// The index of the commanded point that ends the segment running at time `t_s`.
fn segment_end_at(program: &RobotProgram, times_s: &[f64], t_s: f64) -> usize {
    times_s
        .partition_point(|&t| t <= t_s)
        .clamp(1, program.points.len() - 1)
}

/// The segment of the program running at some time.
#[derive(Debug, Clone, Copy)]
struct SegmentAt {
    /// The index of the commanded point that ends it.
    end: usize,
    /// Its kind.
    kind: SegmentKind,
    /// The part's turntable angle then, rad.
    turntable_rad: f64,
}

/// The segment running at time `t_s` of the program, and the part's angle then.
fn segment_at(program: &RobotProgram, times_s: &[f64], t_s: f64) -> SegmentAt {
    let points = &program.points;
    let j = segment_end_at(program, times_s, t_s);
    let (a, b) = (&points[j - 1], &points[j]);
    let turntable_rad = if b.kind == SegmentKind::TurntableWait {
        let span = (times_s[j] - times_s[j - 1]).max(1e-12);
        let s = ((t_s - times_s[j - 1]) / span).clamp(0.0, 1.0);
        a.turntable_rad + (b.turntable_rad - a.turntable_rad) * s
    } else {
        b.turntable_rad
    };
    SegmentAt { end: j, kind: b.kind, turntable_rad }
}

/// Executes `path` (part frame, metres, with spray directions) on `part` in `scene`: the whole
/// program from home to home ([`build_program`]), timed, run in the scene's engine and checked for
/// collisions against the part as it stands at every checked step.
pub fn run_program(
    scene: &Scene,
    part: &ScenePart,
    path: &Trajectory,
) -> Result<ProgramRun, SimError> {
    let mut timings = ProgramTimings::default();
    let clock = Instant::now();
    let robot = scene.robot.load_model()?;
    let home = home_configuration(scene, &robot)?;
    let nozzle = NozzleTargets::new(scene, part, path)?;
    let (base, angles, targets) = (nozzle.base, &nozzle.angles, &nozzle.targets);
    let strokes = path.strokes();
    let joints = solve_path(&robot, targets, &strokes, &home, &IkOptions::default());
    timings.ik_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let m = &scene.motion;
    let checker = CollisionChecker::new(&robot, &nozzle, &part.mesh, &super::route::route_margins_m(m.planning_margin_mm * 1e-3));
    let motion = MotionOptions::for_scene(m);
    let program = build_program(
        &robot,
        &checker,
        &home,
        targets,
        &joints.positions,
        &strokes,
        angles,
        &motion,
    );
    timings.motion_planning_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let timing = TimingOptions {
        tcp_speed_m_s: m.tcp_speed_mm_s * 1e-3,
        transition_speed_m_s: m.transition_speed_mm_s * 1e-3,
        joint_speed_share: m.joint_speed_share,
        joint_acceleration_rad_s2: m.joint_acceleration_deg_s2.to_radians(),
        prismatic_acceleration_m_s2: m.prismatic_acceleration_mm_s2 * 1e-3,
    };
    let points = &program.points;
    let speeds: Vec<f64> = points[1..]
        .iter()
        .map(|p| match p.kind {
            // A speed plan sets each stroke segment's share of the scene's stroke speed.
            SegmentKind::Stroke => timing.tcp_speed_m_s * p.pose.map_or(1.0, |i| path.speed_scale(i)),
            // A hop moves near the part, as an approach does.
            SegmentKind::Approach | SegmentKind::Retreat | SegmentKind::Hop => m.approach_speed_mm_s * 1e-3,
            SegmentKind::Home | SegmentKind::Transition | SegmentKind::TurntableWait => {
                timing.transition_speed_m_s * JOINT_MOVE_SPEED_SHARE
            }
        })
        .collect();
    let positions: Vec<Vec<f64>> = points.iter().map(|p| p.joints.clone()).collect();
    let tcp: Vec<Point3<f64>> = points.iter().map(|p| p.nozzle.0).collect();
    let mut timed = time_parameterise_at_speeds(&robot, &positions, &tcp, &speeds, &timing);
    // The robot stands at a wait point while the turntable turns to the next stroke's angle.
    if let Some(t) = scene.part.turntable {
        for j in 1..points.len() {
            if points[j].kind == SegmentKind::TurntableWait {
                let turn_s = (points[j].turntable_rad - points[j - 1].turntable_rad)
                    .abs()
                    .to_degrees()
                    / t.speed_deg_s;
                let have = timed.times_s[j] - timed.times_s[j - 1];
                if turn_s > have {
                    for time in &mut timed.times_s[j..] {
                        *time += turn_s - have;
                    }
                }
            }
        }
    }
    let times = &timed.times_s;
    timings.timing_s = clock.elapsed().as_secs_f64();
    let mut cycle = CycleTime::default();
    for j in 1..points.len() {
        let d = times[j] - times[j - 1];
        match points[j].kind {
            SegmentKind::Home => cycle.home_s += d,
            SegmentKind::Approach => cycle.approach_s += d,
            SegmentKind::Stroke => cycle.stroke_s += d,
            SegmentKind::Retreat => cycle.retreat_s += d,
            SegmentKind::Transition => cycle.transition_s += d,
            SegmentKind::Hop => cycle.hop_s += d,
            SegmentKind::TurntableWait => cycle.turntable_wait_s += d,
        }
    }
    let mut pose_times_s = vec![0.0; path.len()];
    for (p, &t) in points.iter().zip(times) {
        if let Some(i) = p.pose {
            pose_times_s[i] = t;
        }
    }
    let servo = ServoOptions {
        timestep_s: scene.sim.timestep_s,
        bandwidth_hz: scene.sim.servo_bandwidth_hz,
        damping_ratio: scene.sim.servo_damping_ratio,
    };
    let duration_s = times.last().copied().unwrap_or(0.0);
    ResourceLimit::check(
        &format!("sim.timestep_s = {}", scene.sim.timestep_s),
        "simulation steps",
        duration_s / scene.sim.timestep_s,
        MAX_SIM_STEPS,
        &format!("a {duration_s:.3e} s program; poses far apart, or a timestep too small"),
    )?;
    let clock = Instant::now();
    let execution = match scene.sim.engine {
        EngineKind::Mujoco => {
            let cell = build_cell(&scene.robot.source(), &robot, &servo)?;
            timings.cell_build_s = clock.elapsed().as_secs_f64();
            execute(&mut MujocoEngine::new(&cell, &positions[0]), &servo, &robot, &positions, times, 0.5)
        }
        EngineKind::Rapier => {
            let (schedule, schedule_times, placement) = (program.clone(), times.to_vec(), nozzle.clone());
            let obstacles = RapierObstacles {
                part: part.mesh.clone(),
                part_pose_at: Box::new(move |t| placement.part_in_root_at(segment_at(&schedule, &schedule_times, t).turntable_rad)),
                table: nozzle.table().cloned(),
            };
            let mut cell = RapierCell::new(&robot, &positions[0], servo.timestep_s, Some(obstacles));
            timings.cell_build_s = clock.elapsed().as_secs_f64();
            execute(&mut cell, &servo, &robot, &positions, times, 0.5)
        }
    };
    timings.stepping_s = execution.wall_s;
    let clock = Instant::now();
    let mut colliding = std::collections::BTreeSet::new();
    let (mut collision_steps, mut collision_steps_painting, mut collision_steps_program) =
        (0, 0, 0);
    let mut collision_steps_by_segment = std::collections::BTreeMap::new();
    let mut collision_times_s = Vec::new();
    let mut first_collisions = Vec::new();
    for step in execution.steps.iter().step_by(COLLISION_STRIDE) {
        let at = segment_at(&program, times, step.time_s);
        let kind = at.kind;
        let hits = checker.colliding_shapes(&step.joints, at.turntable_rad);
        if !hits.is_empty() {
            if first_collisions.len() < FIRST_LISTED {
                first_collisions.push(CollisionStep {
                    time_s: step.time_s,
                    segment: kind.name().to_string(),
                    stroke: program.points[at.end].stroke,
                    links: hits.iter().map(|&i| robot.shapes[i].link.clone()).collect::<std::collections::BTreeSet<_>>().into_iter().collect(),
                });
            }
            collision_times_s.push(step.time_s);
            collision_steps += 1;
            *collision_steps_by_segment
                .entry(kind.name().to_string())
                .or_insert(0) += 1;
            if kind == SegmentKind::Stroke {
                collision_steps_painting += 1;
            } else {
                collision_steps_program += 1;
            }
            colliding.extend(hits.into_iter().map(|i| robot.shapes[i].link.clone()));
        }
    }
    timings.collision_checks_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    // The executed nozzle speed in the moves between strokes.
    let mut max_transition_speed = 0.0f64;
    for w in execution.steps.windows(2) {
        let kind = segment_at(&program, times, w[1].time_s).kind;
        if matches!(kind, SegmentKind::Transition | SegmentKind::Home) {
            let d = (w[1].nozzle.translation.vector - w[0].nozzle.translation.vector).norm();
            max_transition_speed =
                max_transition_speed.max(d / (w[1].time_s - w[0].time_s).max(1e-12));
        }
    }
    let failed_transitions = program
        .transitions
        .iter()
        .filter(|t| t.route == Route::Failed)
        .count();
    // Slowed segments of strokes only: the inserted moves are timed by joint limits by design.
    let slowed_strokes: Vec<f64> = timed
        .slowed
        .iter()
        .filter(|(i, _)| points[i + 1].kind == SegmentKind::Stroke)
        .map(|(_, share)| *share)
        .collect();
    let mut report = ExecutionReport {
        engine: scene.sim.engine,
        poses: path.len(),
        ik_success_rate: joints.success_rate(),
        unreachable_poses: joints.failures.len(),
        first_unreachable: joints.failures.iter().take(FIRST_LISTED).map(|(i, _)| *i).collect(),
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
        cycle,
        turntable_wait_s: cycle.turntable_wait_s,
        turntable_angles_deg: angles.iter().map(|a| a.to_degrees()).collect(),
        slowed_segments: slowed_strokes.len(),
        min_speed_share: slowed_strokes.iter().copied().fold(1.0, f64::min),
        max_tracking_error_m: execution.max_tracking_error_m,
        rms_tracking_error_m: execution.rms_tracking_error_m,
        collision_steps,
        collision_steps_painting,
        collision_steps_program,
        first_collisions,
        collision_steps_by_segment,
        engine_contact_steps: execution.engine_contact_times_s.as_ref().map(Vec::len),
        transition_planning_s: program.transitions.iter().map(|t| t.planning_s).sum(),
        transitions: program.transitions.clone(),
        failed_transitions,
        short_clearances: program.short_clearances.clone(),
        transition_speed_mm_s: m.transition_speed_mm_s,
        max_transition_speed_mm_s: max_transition_speed * 1e3,
        max_joint_acceleration_deg_s2: execution
            .max_revolute_acceleration(&robot, ((0.01 / scene.sim.timestep_s).round() as usize).max(1))
            .to_degrees(),
        joint_acceleration_limit_deg_s2: m.joint_acceleration_deg_s2,
        colliding_links: colliding.into_iter().collect(),
        checked_links: robot.checked_links(),
        unchecked_links: robot.unchecked_links.clone(),
        held_joints: robot.held_joints.clone(),
        joint_limit_events: execution.limit_events.len(),
        joint_limit_excursions: limit_excursions(&robot, &execution),
        sim_steps: execution.steps.len(),
        sim_wall_s: execution.wall_s,
        real_time_factor: execution.sim_duration_s / execution.wall_s.max(1e-9),
        verdict: Verdict::default(),
    };
    report.verdict = Verdict::of_execution(&report);
    timings.report_s = clock.elapsed().as_secs_f64();
    let joint_path = joints.positions;
    Ok(ProgramRun {
        report,
        execution,
        base,
        robot,
        robot_source: scene.robot.source(),
        pose_times_s,
        stroke_flow_scales: path.strokes().iter().map(|r| path.flow_scale(r.start)).collect(),
        joint_path,
        nozzle,
        program_times_s: timed.times_s,
        program,
        collision_times_s,
        collision_check_interval_s: COLLISION_STRIDE as f64 * scene.sim.timestep_s,
        timings,
    })
}
