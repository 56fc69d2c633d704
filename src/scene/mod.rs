//! Scene files (TOML): the robot and where it stands, the part and where it lies, the gun, the
//! motion limits and the simulation settings. Unknown keys are errors; relative paths are
//! relative to the scene file. `covsim scene defaults` prints [`defaults_toml`].

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::dataset::Category;
use crate::units::LengthUnit;

/// An error loading a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The TOML is malformed or has unknown or missing keys.
    #[error("{path}: {message}", path = path.display())]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A value is out of range.
    #[error("{path}: {key}: {message}", path = path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// A rigid pose: translation in metres, then roll–pitch–yaw in degrees (URDF's convention:
/// R = Rz(yaw)·Ry(pitch)·Rx(roll)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    /// Translation, m.
    pub xyz_m: [f64; 3],
    /// Roll, pitch, yaw, degrees.
    pub rpy_deg: [f64; 3],
}

impl PoseConfig {
    /// The pose as an isometry.
    pub fn isometry(&self) -> Isometry3<f64> {
        let [r, p, y] = self.rpy_deg.map(f64::to_radians);
        Isometry3::from_parts(
            Translation3::new(self.xyz_m[0], self.xyz_m[1], self.xyz_m[2]),
            UnitQuaternion::from_euler_angles(r, p, y),
        )
    }
}

/// The robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// URDF file.
    pub urdf: PathBuf,
    /// The link whose frame is the nozzle TCP (x = spray axis).
    pub tool_link: String,
    /// Pose of the robot's root link in the world.
    pub base: PoseConfig,
    /// Revolute joint positions before the program starts, in joint order, degrees.
    pub home_deg: Vec<f64>,
    /// Prismatic joint positions (a rail) before the program starts, in joint order, mm.
    #[serde(default)]
    pub home_mm: Vec<f64>,
}

/// Where the part comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum PartSource {
    /// A procedural part, as `covsim dataset generate` would make it.
    Procedural {
        /// Its category.
        category: Category,
        /// The dataset seed.
        seed: u64,
        /// The part's index in its category.
        index: usize,
    },
    /// A sample of a dataset folder in the PaintNet layout.
    Dataset {
        /// The dataset root.
        root: PathBuf,
        /// Category folder.
        category: Category,
        /// Sample id.
        id: String,
    },
    /// A mesh file.
    Mesh {
        /// The file.
        file: PathBuf,
        /// Its unit.
        unit: LengthUnit,
        /// The category whose scale normalises it.
        category: Category,
    },
}

/// The part and its pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartConfig {
    /// Where the part comes from.
    pub source: PartSource,
    /// Pose of the part frame in the world (the part's +z is the side the gun comes from).
    pub pose: PoseConfig,
    /// A turntable under the part (vertical axis through the part's centre), if the cell has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turntable: Option<TurntableConfig>,
}

/// A turntable that turns the part between strokes, in steps of 90°, so that each stroke's
/// surface faces the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurntableConfig {
    /// Turning speed, degrees per second (the robot waits while it turns).
    pub speed_deg_s: f64,
}

/// The spray gun.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GunConfig {
    /// Nozzle distance from the deposit point along the spray axis, m.
    pub standoff_m: f64,
    /// Half-angle of the spray cone, degrees.
    pub cone_half_angle_deg: f64,
    /// Paint flow, cm³/min.
    pub flow_cc_min: f64,
}

/// Motion limits and speeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    /// Nozzle speed along strokes, mm/s.
    pub tcp_speed_mm_s: f64,
    /// Nozzle speed on transitions between strokes, mm/s.
    pub transition_speed_mm_s: f64,
    /// Share of the URDF's joint speed limits the program may use (0–1].
    pub joint_speed_share: f64,
    /// Joint acceleration limit, deg/s² (the same for every revolute joint).
    pub joint_acceleration_deg_s2: f64,
    /// Acceleration limit of prismatic joints (a rail), mm/s².
    #[serde(default = "default_prismatic_acceleration")]
    pub prismatic_acceleration_mm_s2: f64,
}

fn default_prismatic_acceleration() -> f64 {
    1000.0
}

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// MuJoCo timestep, s.
    pub timestep_s: f64,
    /// Closed-loop bandwidth of every joint servo, Hz.
    pub servo_bandwidth_hz: f64,
    /// Damping ratio of every joint servo.
    pub servo_damping_ratio: f64,
}

/// A scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The robot.
    pub robot: RobotConfig,
    /// The part.
    pub part: PartConfig,
    /// The gun.
    pub gun: GunConfig,
    /// Motion limits.
    pub motion: MotionConfig,
    /// Simulation settings.
    pub sim: SimConfig,
}

impl Default for Scene {
    fn default() -> Self {
        Self {
            robot: RobotConfig {
                urdf: PathBuf::from("../robots/irb6700_205_280.urdf"),
                tool_link: "nozzle".into(),
                base: PoseConfig {
                    xyz_m: [0.0; 3],
                    rpy_deg: [0.0; 3],
                },
                home_deg: vec![0.0, 0.0, 0.0, 0.0, -30.0, 0.0],
                home_mm: Vec::new(),
            },
            part: PartConfig {
                source: PartSource::Procedural {
                    category: Category::Cuboids,
                    seed: 0,
                    index: 0,
                },
                // Part +z (its front) towards the robot, part +y up.
                pose: PoseConfig {
                    xyz_m: [2.3, 0.0, 1.3],
                    rpy_deg: [90.0, 0.0, -90.0],
                },
                turntable: Some(TurntableConfig { speed_deg_s: 60.0 }),
            },
            gun: GunConfig {
                standoff_m: 0.25,
                cone_half_angle_deg: 15.0,
                flow_cc_min: 300.0,
            },
            motion: MotionConfig {
                tcp_speed_mm_s: 400.0,
                transition_speed_mm_s: 800.0,
                joint_speed_share: 0.8,
                joint_acceleration_deg_s2: 300.0,
                prismatic_acceleration_mm_s2: default_prismatic_acceleration(),
            },
            sim: SimConfig {
                timestep_s: 0.002,
                servo_bandwidth_hz: 12.0,
                servo_damping_ratio: 1.0,
            },
        }
    }
}

impl Scene {
    /// Reads and validates a scene; relative paths become relative to the file's folder.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            path: path.into(),
            source,
        })?;
        let mut scene: Scene = toml::from_str(&text).map_err(|e| SceneError::Toml {
            path: path.into(),
            message: e.to_string(),
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        };
        resolve(&mut scene.robot.urdf);
        match &mut scene.part.source {
            PartSource::Dataset { root, .. } => resolve(root),
            PartSource::Mesh { file, .. } => resolve(file),
            PartSource::Procedural { .. } => {}
        }
        scene.validate(path)?;
        Ok(scene)
    }

    fn validate(&self, path: &Path) -> Result<(), SceneError> {
        let invalid = |key, message: String| {
            Err(SceneError::Invalid {
                path: path.into(),
                key,
                message,
            })
        };
        let turntable = self
            .part
            .turntable
            .map(|t| ("part.turntable.speed_deg_s", t.speed_deg_s));
        let positive = [
            ("gun.standoff_m", self.gun.standoff_m),
            ("gun.cone_half_angle_deg", self.gun.cone_half_angle_deg),
            ("motion.tcp_speed_mm_s", self.motion.tcp_speed_mm_s),
            (
                "motion.transition_speed_mm_s",
                self.motion.transition_speed_mm_s,
            ),
            (
                "motion.joint_acceleration_deg_s2",
                self.motion.joint_acceleration_deg_s2,
            ),
            (
                "motion.prismatic_acceleration_mm_s2",
                self.motion.prismatic_acceleration_mm_s2,
            ),
            ("sim.timestep_s", self.sim.timestep_s),
            ("sim.servo_bandwidth_hz", self.sim.servo_bandwidth_hz),
            ("sim.servo_damping_ratio", self.sim.servo_damping_ratio),
        ];
        for (key, v) in positive.into_iter().chain(turntable) {
            if !(v.is_finite() && v > 0.0) {
                return invalid(key, format!("must be positive, got {v}"));
            }
        }
        if !(self.motion.joint_speed_share > 0.0 && self.motion.joint_speed_share <= 1.0) {
            return invalid(
                "motion.joint_speed_share",
                format!("must be in (0, 1], got {}", self.motion.joint_speed_share),
            );
        }
        if self.gun.cone_half_angle_deg >= 90.0 {
            return invalid(
                "gun.cone_half_angle_deg",
                format!("must be below 90, got {}", self.gun.cone_half_angle_deg),
            );
        }
        Ok(())
    }
}

/// A complete scene file with every key documented, holding the defaults.
pub fn defaults_toml() -> String {
    let s = Scene::default();
    let (b, p) = (s.robot.base, s.part.pose);
    let PartSource::Procedural {
        category,
        seed,
        index,
    } = s.part.source
    else {
        unreachable!("the default part is procedural")
    };
    format!(
        r#"# covsim scene. Lengths in metres unless a key says otherwise; relative paths are relative
# to this file.

[robot]
urdf = "{urdf}"            # the arm (URDF)
tool_link = "{tool}"                                   # nozzle TCP link; its x axis is the spray axis
home_deg = {home:?}              # revolute joint positions before the program starts, degrees
# home_mm = [0.0]                 # prismatic joints (a rail, see robots/README.md), mm
base = {{ xyz_m = {bx:?}, rpy_deg = {br:?} }}   # root link pose in the world (rpy: URDF convention)

[part]
# kind = "procedural": category, seed and index as in `covsim dataset generate`
# kind = "dataset":    root = "../data/benchmark", category = "cuboids", id = "00000"
# kind = "mesh":       file = "part.obj", unit = "mm", category = "cuboids" (a path must then be given)
source = {{ kind = "procedural", category = "{cat}", seed = {seed}, index = {index} }}
pose = {{ xyz_m = {px:?}, rpy_deg = {pr:?} }}   # part frame in the world; part +z faces the gun
turntable = {{ speed_deg_s = {tt:?} }}       # optional: turns the part in 90° steps between strokes

[gun]
standoff_m = {standoff:?}            # nozzle to deposit point along the spray axis
cone_half_angle_deg = {cone:?}
flow_cc_min = {flow:?}             # paint flow, cm^3/min

[motion]
tcp_speed_mm_s = {tcp:?}            # nozzle speed along strokes
transition_speed_mm_s = {trans:?}     # nozzle speed between strokes
joint_speed_share = {share:?}          # share of the URDF joint speed limits the program may use
joint_acceleration_deg_s2 = {acc:?}  # acceleration limit, every revolute joint
prismatic_acceleration_mm_s2 = {lin_acc:?}  # acceleration limit of prismatic joints (a rail)

[sim]
timestep_s = {dt:?}             # MuJoCo timestep
servo_bandwidth_hz = {bw:?}     # closed-loop bandwidth of every joint servo
servo_damping_ratio = {zeta:?}     # damping ratio of every joint servo
"#,
        urdf = s.robot.urdf.display(),
        tool = s.robot.tool_link,
        home = s.robot.home_deg,
        bx = b.xyz_m,
        br = b.rpy_deg,
        cat = category.name(),
        px = p.xyz_m,
        pr = p.rpy_deg,
        tt = s.part.turntable.map_or(0.0, |t| t.speed_deg_s),
        standoff = s.gun.standoff_m,
        cone = s.gun.cone_half_angle_deg,
        flow = s.gun.flow_cc_min,
        tcp = s.motion.tcp_speed_mm_s,
        trans = s.motion.transition_speed_mm_s,
        share = s.motion.joint_speed_share,
        acc = s.motion.joint_acceleration_deg_s2,
        lin_acc = s.motion.prismatic_acceleration_mm_s2,
        dt = s.sim.timestep_s,
        bw = s.sim.servo_bandwidth_hz,
        zeta = s.sim.servo_damping_ratio,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_the_documented_file() {
        let parsed: Scene = toml::from_str(&defaults_toml()).unwrap();
        assert_eq!(parsed, Scene::default());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.toml");
        std::fs::write(&p, defaults_toml().replace("flow_cc_min", "flow_l_min")).unwrap();
        let e = Scene::load(&p).unwrap_err().to_string();
        assert!(e.contains("s.toml") && e.contains("flow_l_min"), "{e}");
        std::fs::write(
            &p,
            defaults_toml().replace("tcp_speed_mm_s = 400.0", "tcp_speed_mm_s = -1.0"),
        )
        .unwrap();
        let e = Scene::load(&p).unwrap_err().to_string();
        assert!(e.contains("motion.tcp_speed_mm_s"), "{e}");
        std::fs::write(&p, defaults_toml()).unwrap();
        let s = Scene::load(&p).unwrap();
        assert_eq!(
            s.robot.urdf,
            dir.path().join("../robots/irb6700_205_280.urdf"),
            "relative to the file"
        );
    }

    #[test]
    fn default_part_pose_turns_the_front_towards_the_robot() {
        let iso = Scene::default().part.pose.isometry();
        let front = iso.rotation * nalgebra::Vector3::z();
        let up = iso.rotation * nalgebra::Vector3::y();
        assert!((front - nalgebra::Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((up - nalgebra::Vector3::z()).norm() < 1e-12);
    }
}
