//! Where a robot comes from: its URDF file, where its `package://` meshes live, and the spray
//! tool a scene mounts on it. covsim's model and MuJoCo's both read the robot through
//! [`RobotSource::read`], so the two always see the same links and joints; the user's file is
//! never edited.

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::RobotError;
use super::link_mesh::PackagePaths;

/// A spray tool mounted on a link of a URDF that has none (scene key `robot.tool`): the nozzle
/// frame (x = spray axis) at a pose in the parent link's frame, and the gun as a cylinder of
/// `gun_radius_m` from the parent link's origin to the nozzle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolMount {
    /// The link the gun is mounted on (a ROS arm's flange is `tool0`).
    pub parent_link: String,
    /// The nozzle's position in the parent link's frame, m.
    pub xyz_m: [f64; 3],
    /// The nozzle frame's roll, pitch, yaw in the parent link's frame, degrees (URDF order).
    #[serde(default)]
    pub rpy_deg: [f64; 3],
    /// Radius of the gun's collision cylinder, m.
    pub gun_radius_m: f64,
}

impl ToolMount {
    /// The nozzle frame in the parent link's frame.
    pub fn pose(&self) -> Isometry3<f64> {
        let [r, p, y] = self.rpy_deg.map(f64::to_radians);
        Isometry3::from_parts(Translation3::new(self.xyz_m[0], self.xyz_m[1], self.xyz_m[2]), UnitQuaternion::from_euler_angles(r, p, y))
    }
}

/// A robot's URDF with where its meshes are found and the tool mounted on it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSource {
    /// The URDF file.
    pub urdf: PathBuf,
    /// Where `package://` meshes are looked up.
    pub packages: PackagePaths,
    /// A tool to mount, named by the model's tool link (none: the URDF has its nozzle link).
    pub tool: Option<ToolMount>,
}

impl RobotSource {
    /// The URDF at `urdf` as it is, its meshes through `ROS_PACKAGE_PATH` and the folders above it.
    pub fn urdf(urdf: impl Into<PathBuf>) -> Self {
        Self {
            urdf: urdf.into(),
            packages: PackagePaths::default(),
            tool: None,
        }
    }

    /// The URDF parsed, with the tool mounted as link `tool_link` when there is one.
    pub fn read(&self, tool_link: &str) -> Result<urdf_rs::Robot, RobotError> {
        let path = &self.urdf;
        let mut robot = urdf_rs::read_file(path).map_err(|e| RobotError::Urdf {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let Some(tool) = &self.tool else {
            return Ok(robot);
        };
        let problem = |problem: String| RobotError::BadTool { path: path.clone(), problem };
        if !robot.links.iter().any(|l| l.name == tool.parent_link) {
            return Err(problem(format!("robot.tool.parent_link '{}' is not a link of the URDF", tool.parent_link)));
        }
        if robot.links.iter().any(|l| l.name == tool_link) {
            return Err(problem(format!("the URDF already has a link '{tool_link}': with robot.tool, robot.tool_link names the nozzle frame covsim adds; give another name, or drop robot.tool to use that link")));
        }
        let finite = tool.xyz_m.iter().chain(&tool.rpy_deg).all(|v| v.is_finite());
        if !finite || !(tool.gun_radius_m.is_finite() && tool.gun_radius_m > 0.0) {
            return Err(problem(format!("robot.tool needs a finite pose and gun_radius_m > 0 (got xyz_m {:?}, rpy_deg {:?}, gun_radius_m {})", tool.xyz_m, tool.rpy_deg, tool.gun_radius_m)));
        }
        let pose = tool.pose();
        // The gun: a cylinder from the parent's origin to the nozzle, in the nozzle's frame.
        let back = pose.inverse() * nalgebra::Point3::origin();
        let length = back.coords.norm();
        let mut collision = Vec::new();
        if length > 1e-6 {
            let along = UnitQuaternion::rotation_between(&Vector3::z(), &back.coords).unwrap_or_else(|| UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0));
            let (r, p, y) = along.euler_angles();
            let mid = back.coords / 2.0;
            collision.push(urdf_rs::Collision {
                name: Some("gun".into()),
                origin: urdf_rs::Pose {
                    xyz: urdf_rs::Vec3([mid.x, mid.y, mid.z]),
                    rpy: urdf_rs::Vec3([r, p, y]),
                },
                geometry: urdf_rs::Geometry::Cylinder { radius: tool.gun_radius_m, length },
            });
        }
        robot.links.push(urdf_rs::Link {
            name: tool_link.into(),
            inertial: urdf_rs::Inertial::default(),
            visual: Vec::new(),
            collision,
        });
        let (r, p, y) = pose.rotation.euler_angles();
        robot.joints.push(urdf_rs::Joint {
            name: format!("{tool_link}_mount"),
            joint_type: urdf_rs::JointType::Fixed,
            origin: urdf_rs::Pose {
                xyz: urdf_rs::Vec3(tool.xyz_m),
                rpy: urdf_rs::Vec3([r, p, y]),
            },
            parent: urdf_rs::LinkName { link: tool.parent_link.clone() },
            child: urdf_rs::LinkName { link: tool_link.into() },
            axis: urdf_rs::Axis::default(),
            limit: urdf_rs::JointLimit::default(),
            calibration: None,
            dynamics: None,
            mimic: None,
            safety_controller: None,
        });
        Ok(robot)
    }
}
