//! End-to-end tests through the `covsim` binary: the shipped demo, conversions, and bad input
//! (a clear message naming the file, a non-zero exit, never a panic).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn covsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(args)
        .output()
        .expect("covsim runs")
}

fn demo(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes/demo")
        .join(name)
        .display()
        .to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts a clean failure: exit code 1, the message names `needle`, no panic.
fn fails_naming(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(1), "stderr: {e}");
    assert!(!e.contains("panicked"), "panic: {e}");
    for n in needles {
        assert!(e.contains(n), "expected '{n}' in: {e}");
    }
}

fn write(dir: &tempfile::TempDir, name: &str, content: &str) -> String {
    let p: PathBuf = dir.path().join(name);
    std::fs::write(&p, content).unwrap();
    p.display().to_string()
}

/// `covsim metrics` on the demo mesh with a path file of `content` fails naming the file and `needles`.
fn rejects_path(name: &str, content: &str, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = write(&dir, name, content);
    fails_naming(
        &covsim(&["metrics", "--mesh", &demo("panel.obj"), "--path", &path]),
        needles,
    );
}

#[test]
fn metrics_on_the_demo_as_json() {
    let mesh = demo("panel.obj");
    let (path, reference) = (demo("panel_raster.txt"), demo("panel_reference.txt"));
    let o = covsim(&[
        "metrics",
        "--mesh",
        &mesh,
        "--path",
        &path,
        "--reference",
        &reference,
        "--scale-mm",
        "500",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // Passes 75 mm apart, 50 mm spray radius (0.1 × 500 mm), overshooting the edges: all covered.
    assert_eq!(v["coverage"]["within_strokes"]["overlap"], 1.0);
    assert_eq!(v["poses"], 360);
    assert_eq!(v["strokes"], 8);
    assert_eq!(v["faces"], 12000);
    // Identical passes would give 0; these differ, and the release form is 1e4 × the sum of means.
    let pcd = &v["pcd"];
    let sum_of_means = pcd["mean_path_to_reference"].as_f64().unwrap()
        + pcd["mean_reference_to_path"].as_f64().unwrap();
    assert!(sum_of_means > 0.0);
    assert!((pcd["release_1e4_mean"].as_f64().unwrap() - 1e4 * sum_of_means).abs() < 1e-9);
    // Each pass is a smooth arc: jerk inside strokes is tiny next to the stroke-to-stroke jumps.
    assert!(
        v["jerk"]["within_strokes"].as_f64().unwrap() < 1e-6 * v["jerk"]["paper"].as_f64().unwrap()
    );
}

#[test]
fn metrics_table_says_how_segments_join() {
    let o = covsim(&[
        "metrics",
        "--mesh",
        &demo("panel.obj"),
        "--path",
        &demo("panel_raster.txt"),
        "--category",
        "windows",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("across strokes")
            && out.contains("within strokes")
            && out.contains("category windows"),
        "{out}"
    );
    assert!(!out.contains("PCD"), "no reference, no PCD");
}

#[test]
fn path_convert_round_trip_through_csv_and_npy() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("p.csv").display().to_string();
    let npy = dir.path().join("p.npy").display().to_string();
    let txt = dir.path().join("back.txt").display().to_string();
    for (i, o) in [
        (demo("panel_raster.txt"), &csv),
        (csv.clone(), &npy),
        (npy.clone(), &txt),
    ] {
        let r = covsim(&["path", "convert", "--in", &i, "--out", o]);
        assert!(r.status.success(), "{}", stderr(&r));
    }
    let metrics = |p: &str| {
        let o = covsim(&[
            "metrics",
            "--mesh",
            &demo("panel.obj"),
            "--path",
            p,
            "--reference",
            &demo("panel_raster.txt"),
            "--json",
        ]);
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let m = metrics(&txt);
    assert!(
        m["pcd"]["paper_sum"].as_f64().unwrap() < 1e-20,
        "the path survives three conversions"
    );
    assert_eq!(m["strokes"], 8);
}

#[test]
fn path_convert_resamples() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.csv").display().to_string();
    let r = covsim(&[
        "path",
        "convert",
        "--in",
        &demo("panel_raster.txt"),
        "--out",
        &out,
        "--resample-mm",
        "50",
    ]);
    assert!(r.status.success(), "{}", stderr(&r));
    // Each pass is 1.1 m of arc: 22 intervals of 50 mm, 23 poses, 8 passes.
    assert!(
        stderr(&r).contains("184 poses, 8 strokes"),
        "{}",
        stderr(&r)
    );
}

#[test]
fn resampling_a_speed_planned_path_is_refused_rather_than_dropping_its_plan() {
    let dir = tempfile::tempdir().unwrap();
    let planned = write(&dir, "planned.csv", "x,y,z,dx,dy,dz,stroke,speed_scale\n0,0,0,0,0,-1,0,1.0\n0.1,0,0,0,0,-1,0,1.4\n0.2,0,0,0,0,-1,0,0.8\n");
    let out = dir.path().join("r.csv").display().to_string();
    let r = covsim(&["path", "convert", "--in", &planned, "--out", &out, "--resample-mm", "20"]);
    fails_naming(&r, &["planned.csv", "speed plan"]);
    assert!(!std::path::Path::new(&out).exists(), "nothing is written");
}

#[test]
fn missing_mesh_is_named() {
    let o = covsim(&[
        "metrics",
        "--mesh",
        "/nonexistent/part.obj",
        "--path",
        &demo("panel_raster.txt"),
    ]);
    fails_naming(&o, &["/nonexistent/part.obj"]);
}

#[test]
fn empty_mesh_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write(&dir, "empty.stl", "solid e\nendsolid e\n");
    fails_naming(
        &covsim(&[
            "metrics",
            "--mesh",
            &mesh,
            "--path",
            &demo("panel_raster.txt"),
        ]),
        &["empty.stl", "no triangles"],
    );
}

#[test]
fn nan_vertex_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write(&dir, "nan.obj", "v 0 0 0\nv 1 0 NaN\nv 0 1 0\nf 1 2 3\n");
    fails_naming(
        &covsim(&[
            "metrics",
            "--mesh",
            &mesh,
            "--path",
            &demo("panel_raster.txt"),
        ]),
        &["nan.obj", "vertex 1"],
    );
}

#[test]
fn degenerate_triangles_are_named_and_can_be_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let panel = std::fs::read_to_string(demo("panel.obj")).unwrap();
    let mesh = write(&dir, "deg.obj", &format!("{panel}f 1 1 2\n"));
    let path = demo("panel_raster.txt");
    fails_naming(
        &covsim(&["metrics", "--mesh", &mesh, "--path", &path]),
        &["deg.obj", "degenerate", "face 12000"],
    );
    let o = covsim(&[
        "metrics",
        "--mesh",
        &mesh,
        "--path",
        &path,
        "--drop-degenerate",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn wrong_column_count_names_file_and_line() {
    rejects_path(
        "cols.txt",
        "X;Y;Z;A;B;C;strokeId\n0;0;0;0;90;0;0\n1;0;0;0;90;0\n",
        &["cols.txt:3", "7"],
    );
}

#[test]
fn header_only_path_is_named() {
    rejects_path("head.csv", "x,y,z\n", &["head.csv", "no poses"]);
}

#[test]
fn too_few_poses_for_jerk_is_named() {
    rejects_path(
        "three.csv",
        "x,y,z\n0,0,0\n0.1,0,0\n0.2,0,0\n",
        &["three.csv", "jerk", "at least 4"],
    );
}

#[test]
fn nan_in_path_is_named_with_line() {
    rejects_path(
        "nan.csv",
        "x,y,z\n0,0,0\n0.1,NaN,0\n",
        &["nan.csv:3", "not finite"],
    );
}

#[test]
fn bad_flags_are_rejected_by_the_parser() {
    let o = covsim(&[
        "metrics", "--mesh", "m.obj", "--path", "p.txt", "--radius", "-1",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = covsim(&[
        "metrics",
        "--mesh",
        "m.obj",
        "--path",
        "p.txt",
        "--scale-mm",
        "500",
        "--category",
        "shelves",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// `validate --guided`'s settings are checked as `plan`'s and `eval`'s are, naming the flag,
/// before the model or the dataset is read (the folder given does not exist).
#[test]
fn validate_names_a_guided_flag_out_of_range() {
    let o = covsim(&["validate", "--data", "no-such-validation-set", "--guided", "4", "--max-reaim-deg", "95"]);
    fails_naming(&o, &["--max-reaim-deg 95", "0 to 90"]);
    let o = covsim(&["validate", "--data", "no-such-validation-set", "--guided", "0"]);
    fails_naming(&o, &["at least one candidate"]);
}

/// The guided planner's flags are one definition in `plan`, `eval` and `validate`: each takes
/// every one of them; `plan` and `validate` refuse them without `--guided`, and `eval` without
/// `--planner guided` (a setting silently ignored would hide that the plain policy planned).
#[test]
fn guided_flags_are_the_same_in_plan_eval_and_validate_and_need_guided() {
    for command in ["plan", "eval", "validate"] {
        let o = covsim(&[command, "--help"]);
        let help = String::from_utf8_lossy(&o.stdout);
        for flag in ["--max-repair-mm", "--max-reaim-deg", "--fill-restarts", "--fill-max-rejected", "--repaint-min-useful", "--smooth-passes", "--no-stroke-spacing", "--keep-stroke-order", "--edge-leads"] {
            assert!(help.lines().any(|l| l.trim_start().starts_with(flag)), "covsim {command} --help lacks {flag}");
        }
    }
    let o = covsim(&["plan", "--mesh", "no-such.obj", "--category", "windows", "--out", "p.csv", "--fill-restarts", "3"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--guided"), "{}", stderr(&o));
    let o = covsim(&["validate", "--data", "no-such-validation-set", "--edge-leads"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--guided"), "{}", stderr(&o));
    // eval refuses a guided setting for another planner (checked before the scene is read).
    let o = covsim(&["eval", "--scene", "no-such-scene.toml", "--planner", "policy", "--fill-restarts", "3", "--out", "no-such-out"]);
    fails_naming(&o, &["--fill-restarts", "--planner guided"]);
    // Out of its range, the new setting is named as the others are.
    let o = covsim(&["validate", "--data", "no-such-validation-set", "--guided", "4", "--fill-max-rejected", "1.5"]);
    fails_naming(&o, &["--fill-max-rejected 1.5", "a share from 0 to 1"]);
}

#[test]
fn failed_conversion_keeps_the_earlier_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = write(&dir, "keep.csv", "x,y,z\n1,2,3\n");
    let bad = write(&dir, "bad.txt", "X;Y;Z;A;B;C;strokeId\n1;2\n");
    fails_naming(
        &covsim(&["path", "convert", "--in", &bad, "--out", &out]),
        &["bad.txt:2"],
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "x,y,z\n1,2,3\n");
}

#[test]
fn unreadable_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    // A folder where a file is expected cannot be read (permissions do not stop root).
    let folder = dir.path().join("folder.obj");
    std::fs::create_dir(&folder).unwrap();
    let folder = folder.display().to_string();
    fails_naming(
        &covsim(&[
            "metrics",
            "--mesh",
            &folder,
            "--path",
            &demo("panel_raster.txt"),
        ]),
        &["folder.obj"],
    );
    let as_path = dir.path().join("folder.txt");
    std::fs::create_dir(&as_path).unwrap();
    let as_path = as_path.display().to_string();
    fails_naming(
        &covsim(&["metrics", "--mesh", &demo("panel.obj"), "--path", &as_path]),
        &["folder.txt"],
    );
    let binary = write(&dir, "binary.txt", "\u{0}\u{1}X;Y");
    fails_naming(
        &covsim(&["metrics", "--mesh", &demo("panel.obj"), "--path", &binary]),
        &["binary.txt"],
    );
}
