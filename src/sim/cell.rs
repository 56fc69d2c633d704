//! The MuJoCo model of the robot cell: the arm from its URDF with a servo per joint.
//!
//! MuJoCo loads the URDF itself (so its kinematics and dynamics are MuJoCo's own reading of the
//! file), as covsim prepares it in memory ([`mujoco_urdf`]; the user's file is never edited):
//! mesh URIs resolved to absolute paths (MuJoCo reads no `package://`), COLLADA collision meshes
//! converted to OBJ (MuJoCo reads no COLLADA), visuals dropped (covsim draws and checks from its
//! own model), and MuJoCo's compiler told not
//! to fuse fixed links, so that the tool link stays a body. The joints are driven by a computed-torque controller (see [`super::execute`]), so the
//! model carries no actuators. The part is not in MuJoCo: robot–part collisions are checked on the
//! part's mesh (MuJoCo would collide with its convex hull), and contacts are disabled.

use std::path::Path;

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_editing::MjSpec;
use mujoco_rs::wrappers::mj_model::MjtObjBase;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};

use super::SimError;
use super::engine::JointEngine;
use crate::robot::{RobotModel, RobotSource, resolve_mesh_uri};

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
        Self {
            timestep_s: 0.002,
            bandwidth_hz: 12.0,
            damping_ratio: 1.0,
        }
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
    /// The servo settings.
    pub servo: ServoOptions,
}

fn model_error(e: impl std::fmt::Display, urdf: &Path) -> SimError {
    SimError::Model {
        path: urdf.into(),
        message: e.to_string(),
    }
}

/// MuJoCo's compiler settings for a URDF: fixed links kept as bodies (the tool link is one),
/// inertias MuJoCo would reject balanced.
const MUJOCO_COMPILER: &str = r#"<mujoco><compiler fusestatic="false" discardvisual="true" balanceinertia="true"/></mujoco>"#;

/// The URDF of `source` as MuJoCo is given it: its tool mounted as `tool_link`, every mesh URI
/// resolved through its package paths to an absolute path (a COLLADA mesh to its OBJ copy,
/// [`mujoco_readable`]), the visuals dropped, the `held` joints (off the chain) fixed at their
/// zero, and [`MUJOCO_COMPILER`]'s settings.
pub fn mujoco_urdf(source: &RobotSource, tool_link: &str, held: &[String]) -> Result<String, SimError> {
    let (urdf, packages) = (source.urdf.as_path(), &source.packages);
    let mut robot = source.read(tool_link)?;
    for j in robot.joints.iter_mut().filter(|j| held.contains(&j.name)) {
        j.joint_type = urdf_rs::JointType::Fixed;
    }
    for link in &mut robot.links {
        link.visual.clear();
        for c in &mut link.collision {
            if let urdf_rs::Geometry::Mesh { filename, .. } = &mut c.geometry {
                let file = resolve_mesh_uri(filename, urdf, packages).map_err(|e| model_error(format!("link '{}': collision mesh {e}", link.name), urdf))?;
                let file = file.canonicalize().unwrap_or(file);
                let file = mujoco_readable(&file).map_err(|e| model_error(format!("link '{}': collision mesh {e}", link.name), urdf))?;
                *filename = file.to_string_lossy().into_owned();
            }
        }
    }
    let xml = urdf_rs::write_to_string(&robot).map_err(|e| model_error(e, urdf))?;
    let open_end = xml
        .find("<robot")
        .and_then(|s| xml[s..].find('>').map(|e| s + e + 1))
        .ok_or_else(|| model_error("the URDF has no <robot> element", urdf))?;
    Ok(format!("{}{MUJOCO_COMPILER}{}", &xml[..open_end], &xml[open_end..]))
}

/// The version of the COLLADA → OBJ conversion: part of a cached copy's name, so that a change
/// of the reader never serves copies the old one made.
const COLLADA_COPY_VERSION: u32 = 1;

/// The mesh file MuJoCo is given for `file`: the file itself, or for COLLADA an OBJ copy (metres,
/// the file's own transforms and unit applied; the URDF's `scale` stays on the element) in
/// covsim's mesh cache, a folder of the user's own under the system's temporary folder. A copy
/// is named by a hash of the source's bytes and [`COLLADA_COPY_VERSION`], so a changed file or
/// reader gets a new copy and an unchanged one is converted once.
fn mujoco_readable(file: &Path) -> Result<std::path::PathBuf, String> {
    use std::hash::{Hash, Hasher};
    if !file.extension().is_some_and(|e| e.eq_ignore_ascii_case("dae")) {
        return Ok(file.into());
    }
    let bytes = std::fs::read(file).map_err(|e| format!("{}: {e}", file.display()))?;
    // SipHash with fixed keys: the same name in every run.
    let mut hasher = std::hash::DefaultHasher::new();
    (COLLADA_COPY_VERSION, &bytes).hash(&mut hasher);
    let cache = mesh_cache_dir();
    let copy = cache.join(format!("{:016x}.obj", hasher.finish()));
    if !copy.is_file() {
        let mesh = crate::geometry::read_mesh(file, &crate::robot::URDF_MESH_OPTIONS).map_err(|e| e.to_string())?;
        std::fs::create_dir_all(&cache).map_err(|e| format!("{}: {e}", cache.display()))?;
        crate::geometry::save_obj(&mesh, &copy, crate::units::LengthUnit::Metre).map_err(|e| e.to_string())?;
    }
    Ok(copy)
}

/// `covsim-mesh-cache-UID` in the system's temporary folder: one per user, so nobody reads
/// copies another user could have placed.
fn mesh_cache_dir() -> std::path::PathBuf {
    #[cfg(unix)]
    let owner = {
        use std::os::unix::fs::MetadataExt;
        std::fs::metadata("/proc/self").map(|m| m.uid().to_string()).unwrap_or_else(|_| "user".into())
    };
    #[cfg(not(unix))]
    let owner = std::env::var("USERNAME").unwrap_or_else(|_| "user".into());
    std::env::temp_dir().join(format!("covsim-mesh-cache-{owner}"))
}

/// Compiles the cell for `robot` (read from `source`) with `options`.
pub fn build_cell(source: &RobotSource, robot: &RobotModel, options: &ServoOptions) -> Result<Cell, SimError> {
    let urdf = source.urdf.as_path();
    let mut spec = MjSpec::from_xml_string(&mujoco_urdf(source, &robot.tool_link, &robot.held_joints)?).map_err(|e| model_error(e, urdf))?;
    spec.compile().map_err(|e| model_error(e, urdf))?;
    let xml = spec
        .save_xml_string(1 << 22)
        .map_err(|e| model_error(e, urdf))?;
    let option = format!(
        "<option timestep=\"{}\" integrator=\"implicitfast\"><flag contact=\"disable\"/></option>",
        options.timestep_s
    );
    let open_end = xml
        .find("<mujoco")
        .and_then(|s| xml[s..].find('>').map(|e| s + e + 1))
        .ok_or_else(|| model_error("saved model has no <mujoco>", urdf))?;
    let full = format!("{}{option}{}", &xml[..open_end], &xml[open_end..]);
    let model = MjModel::from_xml_string(&full).map_err(|e| model_error(e, urdf))?;
    let joint_ids: Vec<usize> = robot
        .joints
        .iter()
        .map(|j| {
            model
                .name_to_id(MjtObjBase::mjOBJ_JOINT, &j.name)
                .ok_or_else(|| model_error(format!("MuJoCo has no joint '{}'", j.name), urdf))
        })
        .collect::<Result<_, _>>()?;
    let qpos_address = joint_ids
        .iter()
        .map(|&j| model.jnt_qposadr()[j] as usize)
        .collect();
    let dof_address = joint_ids
        .iter()
        .map(|&j| model.jnt_dofadr()[j] as usize)
        .collect();
    // The servo drives the chain's joints only and the joints off it are fixed above; a joint
    // MuJoCo has beyond them would get no torque and fall, so such a model is refused.
    let nv = model.ffi().nv as usize;
    if nv != robot.dof() {
        return Err(model_error(
            format!("MuJoCo has {nv} degrees of freedom, the chain to '{}' {}: joints off the chain are not supported", robot.tool_link, robot.dof()),
            urdf,
        ));
    }
    let nozzle_body = model
        .name_to_id(MjtObjBase::mjOBJ_BODY, &robot.tool_link)
        .ok_or_else(|| model_error(format!("MuJoCo has no body '{}'", robot.tool_link), urdf))?;
    Ok(Cell {
        model,
        qpos_address,
        dof_address,
        nozzle_body,
        servo: *options,
    })
}

/// The cell running: MuJoCo's state of the arm, ready to read (its kinematics, M and bias
/// forces are those of the current state, by `mj_step1`).
pub struct MujocoEngine<'a> {
    cell: &'a Cell,
    data: MjData<&'a MjModel>,
    mass: Vec<f64>,
}

impl<'a> MujocoEngine<'a> {
    /// The arm of `cell` at rest at joint positions `q0`.
    pub fn new(cell: &'a Cell, q0: &[f64]) -> Self {
        let mut data = MjData::new(&cell.model);
        for (k, &adr) in cell.qpos_address.iter().enumerate() {
            data.qpos_mut()[adr] = q0[k];
        }
        data.forward();
        data.step1();
        let nv = cell.model.ffi().nv as usize;
        Self {
            cell,
            data,
            mass: vec![0.0; nv * nv],
        }
    }
}

impl JointEngine for MujocoEngine<'_> {
    fn time_s(&self) -> f64 {
        self.data.time()
    }

    fn state(&self) -> (Vec<f64>, Vec<f64>) {
        (
            self.cell.qpos_address.iter().map(|&a| self.data.qpos()[a]).collect(),
            self.cell.dof_address.iter().map(|&d| self.data.qvel()[d]).collect(),
        )
    }

    fn nozzle(&self) -> Isometry3<f64> {
        let p = self.data.xpos()[self.cell.nozzle_body];
        let m = self.data.xmat()[self.cell.nozzle_body];
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]));
        Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), UnitQuaternion::from_rotation_matrix(&rotation))
    }

    fn computed_torques(&mut self, accelerations: &[f64]) -> Vec<f64> {
        let nv = self.mass.len().isqrt();
        self.data.full_m(&mut self.mass).expect("an nv × nv buffer");
        let mut wanted = vec![0.0; nv];
        for (k, &d) in self.cell.dof_address.iter().enumerate() {
            wanted[d] = accelerations[k];
        }
        self.cell
            .dof_address
            .iter()
            .map(|&r| (0..nv).map(|c| self.mass[r * nv + c] * wanted[c]).sum::<f64>() + self.data.qfrc_bias()[r])
            .collect()
    }

    fn step(&mut self, torques: &[f64]) {
        for (k, &d) in self.cell.dof_address.iter().enumerate() {
            self.data.qfrc_applied_mut()[d] = torques[k];
        }
        self.data.step2();
        self.data.step1();
    }
}
