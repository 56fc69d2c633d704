//! The engine seam: the servo loop ([`super::execute`]) and the program around it are the same
//! whatever simulates the arm; an engine only holds the state, answers the computed-torque
//! question (which torques give these joint accelerations now) and integrates a step.
//! [`super::MujocoEngine`] and [`super::RapierCell`] are the two.

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

/// Which physics engine runs the program.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum EngineKind {
    /// MuJoCo 3.17: the arm as MuJoCo reads the URDF; M and the bias forces from MuJoCo.
    #[default]
    Mujoco,
    /// rapier3d 0.36: the arm as a reduced-coordinate multibody built from covsim's reading of
    /// the URDF; M and the bias from covsim's Newton–Euler dynamics; the part and turntable as
    /// rapier colliders whose contacts rapier's narrow phase reports.
    Rapier,
}

impl EngineKind {
    /// Its name in files and flags.
    pub fn name(self) -> &'static str {
        match self {
            Self::Mujoco => "mujoco",
            Self::Rapier => "rapier",
        }
    }
}

/// A simulated arm the servo loop drives, one step at a time.
pub trait JointEngine {
    /// Simulated time, s.
    fn time_s(&self) -> f64;
    /// Joint positions and velocities now (the robot's joint order and units).
    fn state(&self) -> (Vec<f64>, Vec<f64>);
    /// The nozzle frame now, robot root frame.
    fn nozzle(&self) -> Isometry3<f64>;
    /// The joint torques that give `accelerations` at the current state:
    /// M(q)·q̈ + bias(q, q̇), from the engine's own or from covsim's model of the arm.
    fn computed_torques(&mut self, accelerations: &[f64]) -> Vec<f64>;
    /// Applies `torques` and integrates one timestep.
    fn step(&mut self, torques: &[f64]);
    /// Whether the engine's own collision detection sees the robot touching the part now;
    /// `None` where the engine does not model the part (MuJoCo: contacts disabled).
    fn part_contact(&self) -> Option<bool> {
        None
    }
}
