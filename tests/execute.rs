//! Execution in MuJoCo: a straight stroke over a plate is tracked within a stated bound
//! (2 mm at most, 0.5 mm rms).

mod common;

use covsim::robot::RobotSource;
use covsim::sim::{MujocoEngine, ServoOptions, build_cell, execute};

#[test]
fn straight_stroke_is_tracked_within_two_millimetres() {
    let common::PlateStroke { urdf, robot, tcp, joints, times_s } = common::plate_stroke();
    let servo = ServoOptions::default();
    let cell = build_cell(&RobotSource::urdf(&urdf), &robot, &servo).unwrap();
    let run = execute(&mut MujocoEngine::new(&cell, &joints[0]), &servo, &robot, &joints, &times_s, 0.5);
    eprintln!(
        "cycle {:.2} s, max tracking error {:.3} mm, rms {:.3} mm, {} steps in {:.3} s",
        times_s.last().unwrap() - times_s[0],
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
