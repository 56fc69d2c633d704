//! `covsim execute` end to end on the shipped cuboid scene with small hand-made paths: a front
//! stroke executes cleanly from home to home, an unreachable pose is reported, a path into the
//! part is a collision, and `--strict` turns a FAIL verdict into exit code 3.

use std::path::Path;
use std::process::{Command, Output};

mod common;

fn covsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(args)
        .output()
        .expect("covsim runs")
}

/// Runs a CSV path (part frame, metres) on the cuboid scene and returns report.json.
fn execute(csv: &str) -> serde_json::Value {
    execute_with(csv, &[]).1
}

/// Runs a CSV path with extra flags; returns the exit code, report.json and program.csv.
fn execute_with(csv: &str, flags: &[&str]) -> (i32, serde_json::Value, String) {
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
    ]
    .into_iter()
    .chain(flags.iter().copied())
    .collect::<Vec<_>>());
    let code = o.status.code().expect("an exit code");
    assert!(code == 0 || code == 3, "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("executed.csv")).unwrap();
    // The rail is metres, the arm's joints radians.
    assert!(
        csv.starts_with("time_s,rail_x_m,joint_1_rad"),
        "executed.csv has a header with units: {}",
        csv.lines().next().unwrap_or("")
    );
    let report = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    (code, report, std::fs::read_to_string(out.join("program.csv")).unwrap())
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
    let t = r["cycle"]["stroke_s"].as_f64().unwrap();
    assert!((2.0..4.0).contains(&t), "stroke time {t}");
    // The cycle is home → approach → stroke → retreat → home, every part in the total.
    let c = &r["cycle"];
    let parts: f64 = ["home_s", "approach_s", "stroke_s", "retreat_s", "transition_s", "hop_s", "turntable_wait_s"]
        .iter()
        .map(|k| c[k].as_f64().unwrap())
        .sum();
    assert!((parts - r["cycle_time_s"].as_f64().unwrap()).abs() < 1e-9, "{r}");
    // 150 mm at 200 mm/s each way, at least.
    assert!(c["home_s"].as_f64().unwrap() > 0.0 && c["approach_s"].as_f64().unwrap() > 0.75, "{r}");
    assert_eq!(r["verdict"]["pass"], true, "{r}");
}

/// The front stroke cut in two at x = 0 (0.04 m between the pieces, within the scene's default
/// `motion.max_hop_mm` of 100) is painted as two strokes joined by a hop, the gun off, with no
/// retreat or approach between them; the verdict passes.
#[test]
fn two_pieces_of_a_stroke_are_joined_by_a_hop() {
    let mut csv = String::from("x,y,z,dx,dy,dz,stroke\n");
    for i in (0..=40).filter(|&i| i != 20) {
        csv += &format!("{},0.0,0.30,0,0,-1,{}\n", -0.4 + 0.02 * i as f64, u8::from(i > 20));
    }
    let (code, r, program) = execute_with(&csv, &["--strict"]);
    assert_eq!(code, 0, "{r}");
    let routes: Vec<&str> = r["transitions"].as_array().unwrap().iter().map(|t| t["route"].as_str().unwrap()).collect();
    assert_eq!(routes[1], "hop", "{routes:?}");
    let mut order: Vec<&str> = program.lines().skip(1).map(|l| l.split(',').nth(1).unwrap()).collect();
    order.dedup();
    assert_eq!(order, ["home", "approach", "stroke", "hop", "stroke", "retreat", "home"], "{order:?}");
    // 40 mm at the approach speed (200 mm/s), at least.
    assert!(r["cycle"]["hop_s"].as_f64().unwrap() >= 0.2, "{r}");
}

#[test]
fn the_program_starts_and_ends_at_home_in_program_csv() {
    let (code, r, program) = execute_with(&front_stroke(""), &["--strict"]);
    assert_eq!(code, 0, "{r}");
    let rows: Vec<Vec<&str>> = program.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let kinds: Vec<&str> = rows.iter().map(|r| r[1]).collect();
    assert_eq!(kinds.first(), Some(&"home"));
    assert_eq!(kinds.last(), Some(&"home"));
    // Segments in program order: home, approach, stroke, retreat, home.
    let mut order: Vec<&str> = kinds.clone();
    order.dedup();
    assert_eq!(order, ["home", "approach", "stroke", "retreat", "home"], "{order:?}");
    // Home is the scene's home_deg = [0, 0, 0, 0, −30, 0], rail at 0 (columns 5.. are joints).
    let home: Vec<f64> = rows[0][5..12].iter().map(|v| v.parse().unwrap()).collect();
    let want = [0.0, 0.0, 0.0, 0.0, 0.0, (-30f64).to_radians(), 0.0];
    assert!(home.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6), "{home:?}");
    // Every path pose is commanded once, with the gun's flow (the last column; empty where the
    // gun is off).
    assert_eq!(rows.iter().filter(|r| !r[3].is_empty()).count(), 41);
    assert!(rows.iter().all(|r| r.last() == Some(&if r[3].is_empty() { "" } else { "1.0000" })));
}

#[test]
fn strict_fails_a_path_driven_into_the_part_with_exit_code_3() {
    let csv = front_stroke("").replace(",0.30,0,0,-1", ",-0.20,0,0,-1");
    let (code, r, _) = execute_with(&csv, &["--strict"]);
    assert_eq!(code, 3, "{r}");
    assert_eq!(r["verdict"]["pass"], false, "{r}");
    let reasons = r["verdict"]["reasons"].to_string();
    assert!(reasons.contains("while painting"), "{reasons}");
    // Without --strict the same run exits 0 and still says FAIL.
    let (code, r, _) = execute_with(&csv, &[]);
    assert_eq!((code, &r["verdict"]["pass"]), (0, &serde_json::Value::Bool(false)));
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

/// Every shipped scene's expert path (gun-aware, and checked on the scene's robot) executes
/// with no collision while painting or in any inserted move, every transition keeps to its
/// programmed speed, and `--strict` passes.
#[test]
fn every_shipped_experts_program_is_collision_free() {
    for category in ["cuboids", "windows", "shelves", "containers"] {
        let dir = tempfile::tempdir().unwrap();
        let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenes/{category}.toml"));
        let out = dir.path().join("run");
        let o = covsim(&["execute", "--scene", scene.to_str().unwrap(), "--strict", "--out", out.to_str().unwrap()]);
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        assert_eq!(o.status.code(), Some(0), "{category}: {}", r["verdict"]);
        assert_eq!(r["collision_steps"], 0, "{category}: {}", r["collision_steps_by_segment"]);
        assert_eq!(r["failed_transitions"], 0, "{category}");
        // Transitions keep to their programmed speed within the verdict's margin.
        let (max, programmed) = (r["max_transition_speed_mm_s"].as_f64().unwrap(), r["transition_speed_mm_s"].as_f64().unwrap());
        assert!(max <= programmed * 1.10, "{category}: {max} mm/s against {programmed}");
    }
}

/// The move home is routed as transitions are. One stroke along a container's inner wall (the
/// guided planner's last stroke on test part 8, `tests/fixtures/containers-8-last-stroke.csv`):
/// the straight joint move from its retreat to home puts the gun through the rim (14 checked
/// steps in collision when that move was not searched), and a searched route is free.
#[test]
fn the_move_home_is_routed_around_the_part() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenes/containers.toml")).unwrap();
    let part_8 = text
        .replace("\"../robots", &format!("\"{}/robots", root.display()))
        .replace("index = 0 }", "index = 8 }");
    assert_ne!(part_8, text);
    let scene = dir.path().join("containers-8.toml");
    std::fs::write(&scene, part_8).unwrap();
    let out = dir.path().join("run");
    let path = root.join("tests/fixtures/containers-8-last-stroke.csv");
    let o = covsim(&["execute", "--scene", scene.to_str().unwrap(), "--path", path.to_str().unwrap(), "--strict", "--out", out.to_str().unwrap()]);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", r["verdict"]);
    assert_eq!(r["collision_steps"], 0, "{}", r["collision_steps_by_segment"]);
    let home = r["transitions"].as_array().unwrap().last().unwrap().clone();
    assert!(home["to_stroke"].is_null(), "the last move goes home: {home}");
    assert!(home["route"] != "direct" && home["route"] != "failed", "a searched route home: {home}");
}

/// A turntable plate under the cuboid: the expert's bottom strokes would put the gun into it, so
/// the robot check leaves them out, and the program that remains is collision-free against part
/// and plate.
#[test]
fn a_modelled_turntable_plate_is_an_obstacle() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenes/cuboids.toml")).unwrap();
    let with_table = text
        .replace("\"../robots", &format!("\"{}/robots", root.display()))
        .replace("turntable = { speed_deg_s = 60.0 }", "turntable = { speed_deg_s = 60.0, table = { radius_m = 0.5 } }");
    assert_ne!(with_table, text);
    let scene = dir.path().join("table.toml");
    std::fs::write(&scene, with_table).unwrap();
    let report = |scene: &Path, name: &str| -> (String, serde_json::Value) {
        let out = dir.path().join(name);
        let o = covsim(&["execute", "--scene", scene.to_str().unwrap(), "--strict", "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
        let r = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        (String::from_utf8_lossy(&o.stderr).to_string(), r)
    };
    let (_, free) = report(&root.join("scenes/cuboids.toml"), "free");
    let (stderr, table) = report(&scene, "table");
    assert!(table["poses"].as_u64() < free["poses"].as_u64(), "{} vs {}", table["poses"], free["poses"]);
    assert!(stderr.contains("poses left out"), "{stderr}");
    assert_eq!(table["collision_steps"], 0);
}

/// The cuboid expert's program in MuJoCo and in rapier (`--engine both`): both pass, neither
/// collides (covsim's check, and rapier's own narrow phase), and their executed nozzle paths
/// agree. The tolerance, from the servo: both engines impose the same error law (bandwidth
/// 12 Hz, ζ = 1) on the same reference, so their nozzles differ only by what each integrator
/// and model does to a tracking error that is itself at most ~2.5 mm; MuJoCo's implicit and
/// rapier's semi-implicit steps differ at O((ωΔt)²) ≈ 2 % of it (ωΔt = 0.15), so a few hundredths
/// of a millimetre typically, up to tenths where the error peaks (leaving home). Held to 1 mm
/// at most and 0.1 mm rms.
#[test]
fn both_engines_run_the_cuboid_program_alike() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cuboids.toml");
    let out = dir.path().join("both");
    let o = covsim(&["execute", "--scene", scene.to_str().unwrap(), "--engine", "both", "--strict", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("engines.json")).unwrap()).unwrap();
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    assert!(f(&c["max_nozzle_difference_mm"]) < 1.0, "{c}");
    assert!(f(&c["rms_nozzle_difference_mm"]) < 0.1, "{c}");
    assert_eq!(c["engines"][0]["engine"], "mujoco");
    assert_eq!(c["engines"][1]["engine"], "rapier");
    for e in c["engines"].as_array().unwrap() {
        assert_eq!(e["collision_steps"], 0, "{e}");
        assert!(f(&e["max_tracking_error_mm"]) < 5.0, "{e}");
    }
    assert_eq!(c["engines"][1]["engine_contact_steps"], 0, "rapier's narrow phase sees no contact");
    assert!(c["engines"][0]["engine_contact_steps"].is_null(), "MuJoCo has contacts off");
    let rapier: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("rapier/report.json")).unwrap()).unwrap();
    assert_eq!(rapier["engine"], "rapier");
    assert!(std::fs::metadata(out.join("engines.rrd")).unwrap().len() > 10_000);
    assert!(std::fs::read_to_string(out.join("engines.md")).unwrap().contains("| tracking error"));
}

/// rapier's own narrow phase sees the gun driven through the demo panel, as covsim's check does.
#[test]
fn rapier_reports_the_contacts_of_a_raster_driven_through_the_panel() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/demo");
    let bad = common::raster_driven_through_the_panel(dir.path());
    let out = dir.path().join("run");
    let o = covsim(&["execute", "--scene", demo.join("panel.toml").to_str().unwrap(), "--path", bad.to_str().unwrap(), "--engine", "rapier", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["engine"], "rapier");
    assert!(r["collision_steps"].as_u64().unwrap() > 0, "covsim's check: {}", r["collision_steps"]);
    assert!(r["engine_contact_steps"].as_u64().unwrap() > 0, "rapier's narrow phase: {}", r["engine_contact_steps"]);
}

/// A link the collision check cannot see is never passed over: the shipped arm with a camera
/// fixed to its flange that has a visual and no collision geometry runs the same clean front
/// stroke, and the verdict fails naming the camera; report.json lists the checked links.
#[test]
fn a_link_without_collision_geometry_fails_the_verdict_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let urdf = std::fs::read_to_string(root.join("robots/irb6700_205_280_rail.urdf")).unwrap();
    let camera = r#"<link name="camera"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
  <joint name="camera_mount" type="fixed"><parent link="link_6"/><child link="camera"/><origin xyz="0 0.15 0"/></joint>
</robot>"#;
    std::fs::write(dir.path().join("arm.urdf"), urdf.replacen("</robot>", camera, 1)).unwrap();
    let scene = std::fs::read_to_string(root.join("scenes/cuboids.toml")).unwrap();
    let ours = scene.replace("\"../robots/irb6700_205_280_rail.urdf\"", "\"arm.urdf\"");
    assert_ne!(ours, scene);
    std::fs::write(dir.path().join("scene.toml"), ours.replace("\"../", &format!("\"{}/", root.display()))).unwrap();
    let path = dir.path().join("p.csv");
    std::fs::write(&path, front_stroke("")).unwrap();
    let out = dir.path().join("run");
    let o = covsim(&["execute", "--scene", dir.path().join("scene.toml").to_str().unwrap(), "--path", path.to_str().unwrap(), "--strict", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["unchecked_links"][0]["link"], "camera", "{}", r["unchecked_links"]);
    let reasons = r["verdict"]["reasons"].to_string();
    assert!(reasons.contains("link 'camera' was not checked"), "{reasons}");
    assert_eq!(r["collision_steps"], 0, "the stroke itself is clean");
    let checked: Vec<&str> = r["checked_links"].as_array().unwrap().iter().map(|l| l.as_str().unwrap()).collect();
    assert_eq!(checked, ["rail", "base_link", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6", "gun"]);
}
