//! Whether covsim's kinematics of a robot are MuJoCo's: the nozzle pose of covsim's forward
//! kinematics against MuJoCo's reading of the same URDF (as [`super::mujoco_urdf`] gives it),
//! over random joint positions within the limits. `covsim execute` simulates in MuJoCo and checks
//! with covsim's model, so the two must agree; `examples/fk_vs_mujoco.rs` measures it for any
//! scene's robot.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::engine::JointEngine;
use super::{MujocoEngine, ServoOptions, SimError, build_cell};
use crate::robot::{RobotModel, RobotSource};

/// The largest differences found.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FkAgreement {
    /// Configurations compared.
    pub configurations: usize,
    /// Largest nozzle position difference, m.
    pub max_position_m: f64,
    /// Largest nozzle orientation difference, rad.
    pub max_angle_rad: f64,
}

/// Compares the nozzle pose of `robot` (read from `source`) with MuJoCo's at `configurations`
/// joint positions drawn uniformly within the limits (continuous joints within ±π) from `seed`.
pub fn fk_agreement(source: &RobotSource, robot: &RobotModel, configurations: usize, seed: u64) -> Result<FkAgreement, SimError> {
    let cell = build_cell(source, robot, &ServoOptions::default())?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = FkAgreement {
        configurations,
        max_position_m: 0.0,
        max_angle_rad: 0.0,
    };
    for _ in 0..configurations {
        let q: Vec<f64> = robot
            .joints
            .iter()
            .map(|j| {
                let (lo, hi) = j.sampling_range();
                rng.random_range(lo..=hi)
            })
            .collect();
        let theirs = MujocoEngine::new(&cell, &q).nozzle();
        let ours = robot.tool_pose(&q);
        out.max_position_m = out.max_position_m.max((ours.translation.vector - theirs.translation.vector).norm());
        out.max_angle_rad = out.max_angle_rad.max(ours.rotation.angle_to(&theirs.rotation));
    }
    Ok(out)
}
