//! Where to stand the part in the cell (`covsim scene place`): a search over the part's pose in
//! the robot's workspace for the one that lets the robot reach the most of the path.
//!
//! What it searches: the part's position on a square grid around its pose in the scene, by
//! default at its height (with `heights` > 1, also at that many heights in equal steps within
//! ±`height_m`: for an arm whose shoulder is far above or below the part), and, without a
//! turntable, its yaw about the vertical in equal steps (with one, the turntable sets the yaw
//! stroke by stroke). Each pose is
//! judged as the program would meet it: the path's nozzle targets solved by the same IK as
//! `covsim execute`. It picks the pose with the most path poses reached, a pose counting as
//! reached when IK solves it with the robot clear of the part (a placement that reaches more
//! poses by pushing the arm through the part is no better); among equals, the one with more IK
//! solutions, then the nearest to where the part stood. Cost: one IK pass over the path per
//! candidate (grid² × heights × yaw steps, 9 × 9 × 1 × 8 = 648 by default), a few ms to 100 ms
//! each.

use std::time::Instant;

use serde::Serialize;

use super::SimError;
use super::collision_checker::CollisionChecker;
use super::nozzle_targets::NozzleTargets;
use super::home::home_configuration;
use super::scene_part::ScenePart;
use crate::robot::{IkOptions, solve_path};
use crate::scene::{PoseConfig, Scene};
use crate::trajectory::Trajectory;

/// What `covsim scene place` searches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacementOptions {
    /// Half-width of the square of positions searched around the part's pose, m.
    pub reach_m: f64,
    /// Positions per side of the square (odd keeps the original position among them).
    pub grid: usize,
    /// Yaws tried without a turntable, in equal steps of a turn.
    pub yaw_steps: usize,
    /// Heights tried (odd keeps the original among them; 1: the part's own height only).
    pub heights: usize,
    /// Half of the range of heights searched around the part's, m.
    pub height_m: f64,
}

impl Default for PlacementOptions {
    /// ±0.8 m in 9 × 9 positions (0.2 m apart) at the part's height, 8 yaws (45° apart).
    fn default() -> Self {
        Self {
            reach_m: 0.8,
            grid: 9,
            yaw_steps: 8,
            heights: 1,
            height_m: 0.4,
        }
    }
}

/// One placement of the part and how the robot meets the path there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Placement {
    /// The part's pose in the world.
    pub pose: PoseConfig,
    /// Share of the path's poses with an IK solution.
    pub ik_success: f64,
    /// Path poses whose IK configuration has the robot touching the part.
    pub colliding_poses: usize,
    /// Poses in the path.
    pub poses: usize,
}

impl Placement {
    /// Share of the path's poses that IK solves with the robot clear of the part.
    pub fn reached_clear(&self) -> f64 {
        self.ik_success - self.colliding_poses as f64 / self.poses.max(1) as f64
    }
}

/// The search's result: the scene's placement and the best one found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlacementReport {
    /// The part where the scene stands it.
    pub before: Placement,
    /// The best placement found.
    pub after: Placement,
    /// Placements tried.
    pub candidates: usize,
    /// Wall time of the search, s.
    pub search_s: f64,
}

/// How the robot of `scene` meets `path` with `part` standing at `pose`.
fn judge(scene: &Scene, part: &ScenePart, path: &Trajectory, pose: PoseConfig, robot: &crate::robot::RobotModel, home: &[f64]) -> Result<Placement, SimError> {
    let mut placed = scene.clone();
    placed.part.pose = pose;
    let nozzle = NozzleTargets::new(&placed, part, path)?;
    let joints = solve_path(robot, &nozzle.targets, &path.strokes(), home, &IkOptions::default());
    let failed: std::collections::HashSet<usize> = joints.failures.iter().map(|(i, _)| *i).collect();
    let checker = CollisionChecker::new(robot, &nozzle, &part.mesh, &[]);
    let mut colliding_poses = 0;
    for (s, stroke) in path.strokes().iter().enumerate() {
        let angle = nozzle.angles[s];
        colliding_poses += stroke.clone().filter(|i| !failed.contains(i) && !checker.colliding_shapes(&joints.positions[*i], angle).is_empty()).count();
    }
    Ok(Placement {
        pose,
        ik_success: joints.success_rate(),
        colliding_poses,
        poses: path.len(),
    })
}

/// Searches the part's placement in `scene` for `path` (part frame) with `options`.
pub fn place_part(scene: &Scene, part: &ScenePart, path: &Trajectory, options: &PlacementOptions) -> Result<PlacementReport, SimError> {
    let started = Instant::now();
    let robot = scene.robot.load_model()?;
    let home = home_configuration(scene, &robot)?;
    let original = scene.part.pose;
    let before = judge(scene, part, path, original, &robot, &home)?;
    let n = options.grid.max(1);
    let steps = |count: usize, half: f64, k: usize| if count == 1 { 0.0 } else { half * (2.0 * k as f64 / (count - 1) as f64 - 1.0) };
    let offset = |k: usize| steps(n, options.reach_m, k);
    let levels = options.heights.max(1);
    let lift = |l: usize| steps(levels, options.height_m, l);
    let yaws = if scene.part.turntable.is_some() { 1 } else { options.yaw_steps.max(1) };
    let mut best = before.clone();
    let mut best_shift = 0.0;
    let mut candidates = 1;
    for l in 0..levels {
        for i in 0..n {
            for j in 0..n {
                for k in 0..yaws {
                    let mut pose = original;
                    pose.xyz_m[0] += offset(i);
                    pose.xyz_m[1] += offset(j);
                    pose.xyz_m[2] += lift(l);
                    pose.rpy_deg[2] += 360.0 * k as f64 / yaws as f64;
                    if pose == original {
                        continue;
                    }
                    candidates += 1;
                    let p = judge(scene, part, path, pose, &robot, &home)?;
                    let shift = offset(i).hypot(offset(j)).hypot(lift(l)) + (k as f64).min((yaws - k) as f64) * 1e-3;
                    let better = (p.reached_clear(), p.ik_success) > (best.reached_clear(), best.ik_success)
                        || ((p.reached_clear(), p.ik_success) == (best.reached_clear(), best.ik_success) && shift < best_shift);
                    if better {
                        best = p;
                        best_shift = shift;
                    }
                }
            }
        }
    }
    Ok(PlacementReport {
        before,
        after: best,
        candidates,
        search_s: started.elapsed().as_secs_f64(),
    })
}
