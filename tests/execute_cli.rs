//! `covsim execute` end to end on the shipped cuboid scene with small hand-made paths: a front
//! stroke executes cleanly, an unreachable pose is reported, a path into the part is a collision.

use std::path::Path;
use std::process::{Command, Output};

fn covsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(args)
        .output()
        .expect("covsim runs")
}

/// Runs a CSV path (part frame, metres) on the cuboid scene and returns report.json.
fn execute(csv: &str) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.csv");
    std::fs::write(&path, csv).unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cuboids.toml");
    let out = dir.path().join("run");
    let o = covsim(&[
        "execute",
        "--scene",
        scene.to_str().unwrap(),
        "--path",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("executed.csv")).unwrap();
    assert!(
        csv.starts_with("time_s,q1_rad"),
        "executed.csv has a header"
    );
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// A horizontal stroke 0.8 m long at z = 0.30 m in the part frame, sprayed along −z towards the
/// front face of the scene's cuboid (0.989 × 1.113 × 0.369 m, front face at z = 0.1845 m), with an
/// optional extra pose appended.
fn front_stroke(extra: &str) -> String {
    let mut s = String::from("x,y,z,dx,dy,dz,stroke\n");
    for i in 0..=40 {
        s += &format!("{},0.0,0.30,0,0,-1,0\n", -0.4 + 0.02 * i as f64);
    }
    s + extra
}

#[test]
fn a_front_stroke_executes_cleanly() {
    let r = execute(&front_stroke(""));
    assert_eq!(r["ik_success_rate"], 1.0, "{r}");
    assert_eq!(r["collision_steps"], 0, "{r}");
    assert_eq!(r["joint_limit_events"], 0, "{r}");
    assert!(r["max_tracking_error_m"].as_f64().unwrap() < 5e-3, "{r}");
    // 0.8 m at 400 mm/s, plus accelerating from and to rest.
    let t = r["cycle_time_s"].as_f64().unwrap();
    assert!((2.0..4.0).contains(&t), "cycle time {t}");
}

#[test]
fn an_unreachable_pose_is_reported() {
    let r = execute(&front_stroke("0.0,0.0,8.0,0,0,-1,0\n"));
    assert_eq!(r["unreachable_poses"], 1, "{r}");
    assert_eq!(r["first_unreachable"][0], 41, "{r}");
}

#[test]
fn driving_the_gun_into_the_part_is_a_collision() {
    // The same stroke with the deposit points at z = −0.20 m: the nozzle, 0.25 m before them at
    // z = 0.05 m, is inside the box.
    let csv = front_stroke("").replace(",0.30,0,0,-1", ",-0.20,0,0,-1");
    let r = execute(&csv);
    assert!(r["collision_steps"].as_u64().unwrap() > 0, "{r}");
    assert!(
        r["colliding_links"]
            .as_array()
            .unwrap()
            .iter()
            .any(|l| l == "gun"),
        "{r}"
    );
}
