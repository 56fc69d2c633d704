//! Scene files (TOML): the robot and where it stands, the part and where it lies, the gun, the
//! motion limits and the simulation settings. Unknown keys are errors; relative paths are
//! relative to the scene file. `covsim scene defaults` prints [`defaults_toml`].

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::dataset::Category;
use crate::metrics::execution::FilmSpec;
use crate::spray::{FluxProfile, SprayGun, SweepOptions};
use crate::units::LengthUnit;

mod error;
mod template;

pub use error::SceneError;
pub use template::defaults_toml;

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
    /// Folders holding ROS packages for the URDF's `package://NAME/…` meshes (`DIR/NAME/…`),
    /// relative to the scene file; looked in before `ROS_PACKAGE_PATH` and the folders above
    /// the URDF.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub package_paths: Vec<PathBuf>,
    /// A spray tool to mount on a URDF that has no nozzle link: `tool_link` then names the
    /// nozzle frame covsim adds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<crate::robot::ToolMount>,
}

impl RobotConfig {
    /// Where the robot comes from: the URDF, its package paths, the tool.
    pub fn source(&self) -> crate::robot::RobotSource {
        crate::robot::RobotSource {
            urdf: self.urdf.clone(),
            packages: crate::robot::PackagePaths::with_dirs(self.package_paths.clone()),
            tool: self.tool.clone(),
        }
    }

    /// The robot's kinematic and collision model, its tool mounted, its meshes found through
    /// `package_paths`.
    pub fn load_model(&self) -> Result<crate::robot::RobotModel, crate::robot::RobotError> {
        crate::robot::RobotModel::from_source(&self.source(), &self.tool_link)
    }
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

impl PartSource {
    /// The part's category.
    pub fn category(&self) -> Category {
        match self {
            Self::Procedural { category, .. } | Self::Dataset { category, .. } | Self::Mesh { category, .. } => *category,
        }
    }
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
    /// The table's plate, an obstacle in the collision checks (none: not modelled).
    #[serde(default)]
    pub table: Option<TableConfig>,
}

/// The turntable's plate: a disc right under the part's lowest point, centred on the turning
/// axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    /// Radius, m.
    pub radius_m: f64,
    /// Thickness, m.
    #[serde(default = "default_table_thickness")]
    pub thickness_m: f64,
}

fn default_table_thickness() -> f64 {
    0.05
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
    /// Footprint profile on a plane at the standoff.
    #[serde(default = "default_profile")]
    pub profile: FluxProfile,
    /// Volume share of solids in the paint.
    #[serde(default = "default_solids")]
    pub solids_share: f64,
    /// Share of the solids that stays on a surface filling the cone.
    #[serde(default = "default_transfer_efficiency")]
    pub transfer_efficiency: f64,
    /// Paint farther than this from the nozzle is lost, m.
    #[serde(default = "default_max_range")]
    pub max_range_m: f64,
}

fn default_profile() -> FluxProfile {
    SprayGun::default().profile
}
fn default_solids() -> f64 {
    SprayGun::default().solids_share
}
fn default_transfer_efficiency() -> f64 {
    SprayGun::default().transfer_efficiency
}
fn default_max_range() -> f64 {
    SprayGun::default().max_range_m
}

impl GunConfig {
    /// The gun model of these settings.
    pub fn spray_gun(&self) -> SprayGun {
        SprayGun {
            standoff_m: self.standoff_m,
            cone_half_angle_deg: self.cone_half_angle_deg,
            profile: self.profile,
            flow_cc_min: self.flow_cc_min,
            solids_share: self.solids_share,
            transfer_efficiency: self.transfer_efficiency,
            max_range_m: self.max_range_m,
        }
    }
}

/// The film specification and how finely deposition is resolved.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilmConfig {
    /// Target dry film thickness, µm.
    pub target_um: f64,
    /// Allowed deviation either way, µm.
    pub tolerance_um: f64,
    /// A face counts as painted from this film on, µm.
    pub threshold_um: f64,
    /// Relative coverage threshold, share of the target.
    pub relative_threshold: f64,
    /// The part is refined until no edge is longer than this for deposition, mm.
    pub max_edge_mm: f64,
    /// Paint is deposited from the executed nozzle pose once per this interval, s.
    pub deposition_interval_s: f64,
    /// Consecutive deposition samples whose occlusion is decided at the ends of their sweep
    /// ([`crate::spray::SweepOptions`]); 1: every sample on its own.
    pub sweep_samples: usize,
    /// Film snapshots kept for the log.
    pub snapshots: usize,
    /// The verdict of `covsim eval` fails below this thickness-based coverage (share of the
    /// area with at least `threshold_um`); none: no requirement.
    pub min_coverage: Option<f64>,
    /// The verdict fails below this share of the area within target ± tolerance; none: no
    /// requirement.
    pub min_in_spec: Option<f64>,
}

impl Default for FilmConfig {
    fn default() -> Self {
        let spec = FilmSpec::default();
        Self {
            target_um: spec.target_um,
            tolerance_um: spec.tolerance_um,
            threshold_um: spec.threshold_um,
            relative_threshold: spec.relative_threshold,
            max_edge_mm: 15.0,
            deposition_interval_s: 0.01,
            sweep_samples: SweepOptions::default().max_samples,
            snapshots: 60,
            min_coverage: None,
            min_in_spec: None,
        }
    }
}

impl FilmConfig {
    /// The specification part.
    pub fn spec(&self) -> FilmSpec {
        FilmSpec {
            target_um: self.target_um,
            tolerance_um: self.tolerance_um,
            threshold_um: self.threshold_um,
            relative_threshold: self.relative_threshold,
        }
    }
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
    /// Distance of the clearance point behind each stroke's first and last pose, along the
    /// spray axis: the program approaches and retreats over it, mm.
    #[serde(default = "default_clearance")]
    pub clearance_mm: f64,
    /// Nozzle speed of approaches and retreats, mm/s.
    #[serde(default = "default_approach_speed")]
    pub approach_speed_mm_s: f64,
    /// Distance the transition planner keeps between the robot and the part where it can (the
    /// executed motion cuts the planned path's corners by the servo's tracking error), mm; 0
    /// plans against the exact shapes.
    #[serde(default = "default_planning_margin")]
    pub planning_margin_mm: f64,
    /// Two strokes at one turntable angle whose ends lie within this of each other are joined
    /// by a gun-off hop, the straight joint-space move kept a third of the planning margin from
    /// the part, instead of a retreat, a transition and an approach, mm; 0: never.
    #[serde(default = "default_max_hop")]
    pub max_hop_mm: f64,
}

fn default_prismatic_acceleration() -> f64 {
    1000.0
}

fn default_clearance() -> f64 {
    150.0
}

fn default_approach_speed() -> f64 {
    200.0
}

fn default_planning_margin() -> f64 {
    30.0
}

fn default_max_hop() -> f64 {
    100.0
}

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Simulation timestep (either engine), s.
    pub timestep_s: f64,
    /// Closed-loop bandwidth of every joint servo, Hz.
    pub servo_bandwidth_hz: f64,
    /// Damping ratio of every joint servo.
    pub servo_damping_ratio: f64,
    /// The physics engine that runs the program (`mujoco` or `rapier`).
    #[serde(default)]
    pub engine: crate::sim::EngineKind,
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
    /// The film specification and deposition resolution.
    #[serde(default)]
    pub film: FilmConfig,
    /// Motion limits.
    pub motion: MotionConfig,
    /// Simulation settings.
    pub sim: SimConfig,
}

impl Default for Scene {
    fn default() -> Self {
        Self {
            robot: RobotConfig {
                urdf: PathBuf::from("../robots/irb6700_205_280_rail.urdf"),
                tool_link: "nozzle".into(),
                base: PoseConfig {
                    xyz_m: [0.0; 3],
                    rpy_deg: [0.0; 3],
                },
                home_deg: vec![0.0, 0.0, 0.0, 0.0, -30.0, 0.0],
                home_mm: vec![0.0],
                package_paths: Vec::new(),
                tool: None,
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
                turntable: Some(TurntableConfig {
                    speed_deg_s: 60.0,
                    table: None,
                }),
            },
            gun: GunConfig {
                standoff_m: 0.25,
                cone_half_angle_deg: 15.0,
                flow_cc_min: 300.0,
                profile: default_profile(),
                solids_share: default_solids(),
                transfer_efficiency: default_transfer_efficiency(),
                max_range_m: default_max_range(),
            },
            film: FilmConfig::default(),
            motion: MotionConfig {
                tcp_speed_mm_s: 400.0,
                transition_speed_mm_s: 800.0,
                joint_speed_share: 0.8,
                joint_acceleration_deg_s2: 300.0,
                prismatic_acceleration_mm_s2: default_prismatic_acceleration(),
                clearance_mm: default_clearance(),
                approach_speed_mm_s: default_approach_speed(),
                planning_margin_mm: default_planning_margin(),
                max_hop_mm: default_max_hop(),
            },
            sim: SimConfig {
                timestep_s: 0.002,
                servo_bandwidth_hz: 12.0,
                servo_damping_ratio: 1.0,
                engine: crate::sim::EngineKind::Mujoco,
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
        scene.robot.package_paths.iter_mut().for_each(resolve);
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
        // Poses and home: every number finite (TOML has nan and inf literals).
        let vectors: [(&'static str, &[f64]); 6] = [
            ("robot.base.xyz_m", &self.robot.base.xyz_m),
            ("robot.base.rpy_deg", &self.robot.base.rpy_deg),
            ("part.pose.xyz_m", &self.part.pose.xyz_m),
            ("part.pose.rpy_deg", &self.part.pose.rpy_deg),
            ("robot.home_deg", &self.robot.home_deg),
            ("robot.home_mm", &self.robot.home_mm),
        ];
        for (key, values) in vectors {
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return invalid(key, format!("must be finite numbers, got {v}"));
            }
        }
        let table = self.part.turntable.and_then(|t| t.table);
        let turntable = self
            .part
            .turntable
            .map(|t| ("part.turntable.speed_deg_s", t.speed_deg_s))
            .into_iter()
            .chain(table.map(|t| ("part.turntable.table.radius_m", t.radius_m)))
            .chain(table.map(|t| ("part.turntable.table.thickness_m", t.thickness_m)));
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
            ("motion.clearance_mm", self.motion.clearance_mm),
            ("motion.approach_speed_mm_s", self.motion.approach_speed_mm_s),
            ("film.target_um", self.film.target_um),
            ("film.max_edge_mm", self.film.max_edge_mm),
            ("film.deposition_interval_s", self.film.deposition_interval_s),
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
        for (key, mm) in [("motion.planning_margin_mm", self.motion.planning_margin_mm), ("motion.max_hop_mm", self.motion.max_hop_mm)] {
            if !(mm.is_finite() && (0.0..=1000.0).contains(&mm)) {
                return invalid(key, format!("must be in [0, 1000], got {mm}"));
            }
        }
        for (key, share) in [("film.min_coverage", self.film.min_coverage), ("film.min_in_spec", self.film.min_in_spec)] {
            if let Some(v) = share
                && !(0.0..=1.0).contains(&v)
            {
                return invalid(key, format!("must be a share in [0, 1], got {v}"));
            }
        }
        if let Err((key, message)) = self.gun.spray_gun().validate() {
            return invalid(gun_key(key), message);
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

/// The scene key of a [`SprayGun`] parameter.
fn gun_key(parameter: &str) -> &'static str {
    match parameter {
        "standoff_m" => "gun.standoff_m",
        "flow_cc_min" => "gun.flow_cc_min",
        "max_range_m" => "gun.max_range_m",
        "cone_half_angle_deg" => "gun.cone_half_angle_deg",
        "solids_share" => "gun.solids_share",
        "transfer_efficiency" => "gun.transfer_efficiency",
        "profile.beta" => "gun.profile.beta",
        _ => "gun.profile.sigma_share",
    }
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
            dir.path().join("../robots/irb6700_205_280_rail.urdf"),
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
