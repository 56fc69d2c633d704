//! Execution in MuJoCo: a straight stroke over a plate is tracked within a stated bound
//! (2 mm at most, 0.5 mm rms).

use std::path::Path;

use covsim::robot::{IkOptions, RobotModel, TimingOptions, solve_path, time_parameterise};
use covsim::sim::{MujocoEngine, ServoOptions, build_cell, execute};
use nalgebra::{Point3, Unit, Vector3};

#[test]
fn straight_stroke_is_tracked_within_two_millimetres() {
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf");
    let robot = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
    let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
    // A 1 m pass at 5 mm spacing, the nozzle 0.25 m above a plate at z = 0.8 m.
    let targets: Vec<_> = (0..=200)
        .map(|i| (Point3::new(1.9, -0.5 + 0.005 * i as f64, 1.05), down))
        .collect();
    let joints = solve_path(
        &robot,
        &targets,
        &[0..targets.len()],
        &[0.0, 0.0, 0.0, 0.0, -0.5, 0.0],
        &IkOptions::default(),
    );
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
    let servo = ServoOptions::default();
    let cell = build_cell(&urdf, &robot, &servo).unwrap();
    let run = execute(&mut MujocoEngine::new(&cell, &joints.positions[0]), &servo, &robot, &joints.positions, &timed.times_s, 0.5);
    eprintln!(
        "cycle {:.2} s, max tracking error {:.3} mm, rms {:.3} mm, {} steps in {:.3} s",
        timed.cycle_time_s(),
        run.max_tracking_error_m * 1e3,
        run.rms_tracking_error_m * 1e3,
        run.steps.len(),
        run.wall_s
    );
    assert!(run.limit_events.is_empty());
    // Computed torque at 12 Hz: the error stays small except where the piecewise-linear reference
    // changes speed (from rest at the start), measured 1.3 mm at most and 0.2 mm rms.
    assert!(
        run.max_tracking_error_m < 2e-3,
        "max tracking error {} m",
        run.max_tracking_error_m
    );
    assert!(
        run.rms_tracking_error_m < 0.5e-3,
        "rms tracking error {} m",
        run.rms_tracking_error_m
    );
    // The executed nozzle ends where the stroke ends.
    let last = run.steps.last().unwrap().nozzle.translation.vector;
    assert!((last - tcp[200].coords).norm() < 1e-3);
}
