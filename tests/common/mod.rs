//! Inputs shared by the end-to-end tests.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The demo panel's raster (`scenes/demo/panel_raster.txt`) pushed 0.3 m along its spray axis
/// (the nozzle 5 cm beyond the panel's surface, the gun through the panel), written as CSV in
/// `dir`; its path.
#[allow(dead_code)] // not every test binary that shares this module uses it
pub fn raster_driven_through_the_panel(dir: &Path) -> PathBuf {
    let raster = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/demo/panel_raster.txt");
    let csv = dir.join("raster.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(["path", "convert", "--in", raster.to_str().unwrap(), "--out", csv.to_str().unwrap()])
        .output()
        .expect("covsim runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let mut pushed = format!("{}\n", lines.next().unwrap());
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let p: Vec<String> = (0..3).map(|i| format!("{}", v[i] + 0.3 * v[i + 3])).collect();
        pushed += &format!("{},{},{},{},{}\n", p.join(","), v[3], v[4], v[5], v[6]);
    }
    let bad = dir.join("through.csv");
    std::fs::write(&bad, pushed).unwrap();
    bad
}

/// A straight stroke over a plate on the IRB 6700 (a 1 m pass at 5 mm spacing, the nozzle 0.25 m
/// above a plate at z = 0.8 m, spraying down), solved and timed: the robot, its URDF, the nozzle
/// targets, the joint positions and their times.
#[allow(dead_code)] // not every test binary that shares this module uses it
pub struct PlateStroke {
    pub urdf: PathBuf,
    pub robot: covsim::robot::RobotModel,
    pub tcp: Vec<nalgebra::Point3<f64>>,
    pub joints: Vec<Vec<f64>>,
    pub times_s: Vec<f64>,
}

#[allow(dead_code)]
pub fn plate_stroke() -> PlateStroke {
    use covsim::robot::{IkOptions, RobotModel, TimingOptions, solve_path, time_parameterise};
    use nalgebra::{Point3, Unit, Vector3};
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf");
    let robot = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
    let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
    let targets: Vec<_> = (0..=200).map(|i| (Point3::new(1.9, -0.5 + 0.005 * i as f64, 1.05), down)).collect();
    let joints = solve_path(&robot, &targets, &[0..targets.len()], &[0.0, 0.0, 0.0, 0.0, -0.5, 0.0], &IkOptions::default());
    assert!(joints.failures.is_empty());
    let tcp: Vec<_> = targets.iter().map(|(p, _)| *p).collect();
    let options = TimingOptions {
        tcp_speed_m_s: 0.4,
        transition_speed_m_s: 0.8,
        joint_speed_share: 0.8,
        joint_acceleration_rad_s2: 5.0,
        prismatic_acceleration_m_s2: 1.0,
    };
    let timed = time_parameterise(&robot, &joints.positions, &tcp, &[false; 200], &options);
    PlateStroke {
        urdf,
        robot,
        tcp,
        joints: joints.positions,
        times_s: timed.times_s,
    }
}
