//! The MuJoCo model of the robot cell: the arm from its URDF with a servo per joint.
//!
//! MuJoCo loads the URDF itself (so its kinematics are MuJoCo's own reading of the file); the
//! servos are general actuators, force = kp·(ctrl − q) − kv·q̇, with kp and kv set per joint from
//! the joint's inertia at the home pose for a common bandwidth and damping ratio, so light wrist
//! joints and heavy shoulder joints respond alike. The part is not in MuJoCo: robot–part
//! collisions are checked on the part's mesh (MuJoCo would collide with its convex hull).

use std::path::Path;

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_editing::MjSpec;
use mujoco_rs::wrappers::mj_model::MjtObjBase;

use super::SimError;
use crate::robot::RobotModel;

/// Servo and integrator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoOptions {
    /// Simulation timestep, s.
    pub timestep_s: f64,
    /// Closed-loop bandwidth of every joint servo, Hz.
    pub bandwidth_hz: f64,
    /// Damping ratio of every joint servo.
    pub damping_ratio: f64,
}

impl Default for ServoOptions {
    fn default() -> Self {
        Self { timestep_s: 0.002, bandwidth_hz: 12.0, damping_ratio: 1.0 }
    }
}

/// The compiled cell: the MuJoCo model and where to find the arm's joints and nozzle in it.
pub struct Cell {
    /// The compiled model.
    pub model: MjModel,
    /// qpos address of each joint of the [`RobotModel`], in its order.
    pub qpos_address: Vec<usize>,
    /// dof (qvel) address of each joint.
    pub dof_address: Vec<usize>,
    /// The nozzle body.
    pub nozzle_body: usize,
    /// Servo velocity gain per joint (for velocity feed-forward).
    pub kv: Vec<f64>,
}

fn model_error(e: impl std::fmt::Display, urdf: &Path) -> SimError {
    SimError::Model { path: urdf.into(), message: e.to_string() }
}

/// Compiles the cell for `robot` (read from `urdf`) with `options`.
pub fn build_cell(urdf: &Path, robot: &RobotModel, options: &ServoOptions) -> Result<Cell, SimError> {
    // First pass: MuJoCo's own model of the URDF, for joint addresses and inertias.
    let mut spec = MjSpec::from_xml(urdf).map_err(|e| model_error(e, urdf))?;
    let bare = spec.compile().map_err(|e| model_error(e, urdf))?;
    let joint_ids: Vec<usize> = robot
        .joints
        .iter()
        .map(|j| {
            bare.name_to_id(MjtObjBase::mjOBJ_JOINT, &j.name)
                .ok_or_else(|| model_error(format!("MuJoCo has no joint '{}'", j.name), urdf))
        })
        .collect::<Result<_, _>>()?;
    let dof_address: Vec<usize> = joint_ids.iter().map(|&j| bare.jnt_dofadr()[j] as usize).collect();
    let inertia: Vec<f64> = dof_address.iter().map(|&d| bare.dof_m0()[d]).collect();
    let omega = std::f64::consts::TAU * options.bandwidth_hz;
    let kp: Vec<f64> = inertia.iter().map(|m| m * omega * omega).collect();
    let kv: Vec<f64> = inertia.iter().map(|m| 2.0 * options.damping_ratio * omega * m).collect();
    // Second pass: the same model with servos, the timestep and no contacts (checked elsewhere).
    let xml = spec.save_xml_string(1 << 22).map_err(|e| model_error(e, urdf))?;
    let actuators: String = robot
        .joints
        .iter()
        .zip(kp.iter().zip(&kv))
        .map(|(j, (kp, kv))| {
            format!(
                "<general name=\"servo_{n}\" joint=\"{n}\" gainprm=\"{kp}\" biastype=\"affine\" biasprm=\"0 {nkp} {nkv}\"/>",
                n = j.name,
                nkp = -kp,
                nkv = -kv
            )
        })
        .collect();
    let option = format!(
        "<option timestep=\"{}\" integrator=\"implicitfast\"><flag contact=\"disable\"/></option>",
        options.timestep_s
    );
    let close = xml.rfind("</mujoco>").ok_or_else(|| model_error("saved model has no </mujoco>", urdf))?;
    let open_end = xml.find("<mujoco").and_then(|s| xml[s..].find('>').map(|e| s + e + 1))
        .ok_or_else(|| model_error("saved model has no <mujoco>", urdf))?;
    let full = format!("{}{option}{}<actuator>{actuators}</actuator>{}", &xml[..open_end], &xml[open_end..close], &xml[close..]);
    let model = MjModel::from_xml_string(&full).map_err(|e| model_error(e, urdf))?;
    let qpos_address = joint_ids.iter().map(|&j| model.jnt_qposadr()[j] as usize).collect();
    let nozzle_body = model
        .name_to_id(MjtObjBase::mjOBJ_BODY, &robot.tool_link)
        .ok_or_else(|| model_error(format!("MuJoCo has no body '{}'", robot.tool_link), urdf))?;
    Ok(Cell { model, qpos_address, dof_address, nozzle_body, kv })
}
