//! The regression corpus of hostile inputs (issue 15): each case once panicked, hung, aborted on
//! an allocation or passed silently. Every run is bounded in time, so a hang fails the test
//! instead of stalling it; each must end with a clear error naming the setting or file.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Exit code, stdout and stderr of covsim run with `args`, killed after `limit`.
fn covsim_within(args: &[&str], limit: Duration) -> (Option<i32>, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("covsim runs");
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if started.elapsed() > limit {
            child.kill().unwrap();
            panic!("covsim {args:?} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let (mut out, mut err) = (String::new(), String::new());
    child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status.code(), out, err)
}

/// Runs covsim and asserts it fails cleanly (exit 1, no panic, no abort) naming every needle.
fn fails_naming(args: &[&str], needles: &[&str]) {
    let (code, _, err) = covsim_within(args, Duration::from_secs(60));
    assert_eq!(code, Some(1), "{args:?}: {err}");
    assert!(!err.contains("panicked") && !err.contains("memory allocation"), "{err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: {n:?} not in {err:?}");
    }
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The demo panel scene with absolute paths and `edit` applied to its text, written in `dir`.
fn demo_scene(dir: &tempfile::TempDir, edit: impl Fn(String) -> String) -> String {
    let text = std::fs::read_to_string(root().join("scenes/demo/panel.toml")).unwrap();
    let robots = root().join("robots").display().to_string();
    let mesh = root().join("scenes/demo/panel.obj").display().to_string();
    let text = text
        .replace("\"../../robots", &format!("\"{robots}"))
        .replace("file = \"panel.obj\"", &format!("file = \"{mesh}\""));
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, edit(text)).unwrap();
    path.display().to_string()
}

fn write(dir: &tempfile::TempDir, name: &str, content: &str) -> String {
    let path = dir.path().join(name);
    std::fs::write(&path, content).unwrap();
    path.display().to_string()
}

#[test]
fn resampling_that_would_allocate_without_bound_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(&dir, "p.csv", "x,y,z,dx,dy,dz,stroke\n0,0,0,0,0,-1,0\n1e9,0,0,0,0,-1,0\n");
    let out = dir.path().join("out.csv").display().to_string();
    // 1e9 m at 1 mm: 1e12 poses.
    fails_naming(&["path", "convert", "--in", &path, "--out", &out, "--resample-mm", "1"], &["--resample-mm 1", "poses", "limit"]);
    let small = write(&dir, "q.csv", "x,y,z,dx,dy,dz,stroke\n0,0,0,0,0,-1,0\n1,0,0,0,0,-1,0\n");
    fails_naming(&["path", "convert", "--in", &small, "--out", &out, "--resample-mm", "1e-300"], &["--resample-mm", "poses"]);
    assert!(!Path::new(&out).exists(), "no output is written");
}

#[test]
fn metrics_of_a_path_far_beyond_the_part_end() {
    // Poses 1e15 mm out: coverage once cut each segment into ~1e13 pieces.
    let dir = tempfile::tempdir().unwrap();
    let path = write(&dir, "far.csv", "x,y,z,dx,dy,dz,stroke\n-1e12,0,0,0,0,-1,0\n1e12,0,0,0,0,-1,0\n1e12,1,0,0,0,-1,0\n-1e12,1,0,0,0,-1,0\n");
    let mesh = root().join("scenes/demo/panel.obj").display().to_string();
    let (code, out, err) = covsim_within(
        &["metrics", "--mesh", &mesh, "--mesh-unit", "mm", "--category", "windows", "--path", &path, "--json"],
        Duration::from_secs(60),
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("coverage"), "{out}");
}

#[test]
fn a_film_edge_too_fine_is_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let scene = demo_scene(&dir, |t| format!("{t}\n[film]\nmax_edge_mm = 1e-4\n"));
    let path = root().join("scenes/demo/panel_raster.txt").display().to_string();
    let out = dir.path().join("eval");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("metrics.json"), "an earlier result").unwrap();
    fails_naming(&["eval", "--scene", &scene, "--path", &path, "--out", out.to_str().unwrap()], &["film.max_edge_mm", "faces", "limit"]);
    // The failed run leaves the folder as it was: the earlier file, no staging folder.
    assert_eq!(std::fs::read_to_string(out.join("metrics.json")).unwrap(), "an earlier result");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);
    // A failed run into a new folder leaves none, and nothing beside it.
    let fresh = dir.path().join("fresh");
    fails_naming(&["eval", "--scene", &scene, "--path", &path, "--out", fresh.to_str().unwrap()], &["film.max_edge_mm"]);
    assert!(!fresh.exists());
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(left.len(), 2, "scene.toml and eval/ only: {left:?}");
}

#[test]
fn a_timestep_too_small_is_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let scene = demo_scene(&dir, |t| t.replace("timestep_s = 0.002", "timestep_s = 1e-9"));
    let path = root().join("scenes/demo/panel_raster.txt").display().to_string();
    let out = dir.path().join("run").display().to_string();
    fails_naming(&["execute", "--scene", &scene, "--path", &path, "--out", &out], &["sim.timestep_s", "simulation steps"]);
    // Poses 1e12 mm apart: a stroke of 3.97e9 s at the programmed speed.
    let far = write(&dir, "far.csv", "x,y,z,dx,dy,dz,stroke\n0,0,0,0,0,-1,0\n1e9,0,0,0,0,-1,0\n");
    let demo = root().join("scenes/demo/panel.toml").display().to_string();
    fails_naming(&["execute", "--scene", &demo, "--path", &far, "--out", &out], &["simulation steps", "poses far apart"]);
}

#[test]
fn non_finite_scene_numbers_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = root().join("scenes/demo/panel_raster.txt").display().to_string();
    let out = dir.path().join("run").display().to_string();
    for (from, to, key) in [
        ("base = { xyz_m = [0.0, 0.0, 0.0]", "base = { xyz_m = [nan, 0.0, 0.0]", "robot.base.xyz_m"),
        ("rpy_deg = [90.0, 0.0, -90.0]", "rpy_deg = [90.0, inf, -90.0]", "part.pose.rpy_deg"),
        ("home_deg = [0.0, 0.0, 0.0, 0.0, -30.0, 0.0]", "home_deg = [0.0, nan, 0.0, 0.0, -30.0, 0.0]", "robot.home_deg"),
    ] {
        let scene = demo_scene(&dir, |t| {
            assert!(t.contains(from), "{from}");
            t.replace(from, to)
        });
        fails_naming(&["execute", "--scene", &scene, "--path", &path, "--out", &out], &[key, "finite"]);
    }
}

#[test]
fn a_dataset_with_empty_splits_is_refused_naming_the_category() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("cuboids")).unwrap();
    write(&dir, "cuboids/train_split.json", "[]");
    write(&dir, "cuboids/test_split.json", "[]");
    fails_naming(&["dataset", "check", dir.path().to_str().unwrap()], &["no samples", "cuboids"]);
}

#[test]
fn a_damaged_model_is_named_by_its_file_not_called_missing() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model");
    std::fs::create_dir(&model).unwrap();
    for f in ["config.json", "normalizer.json", "model.safetensors"] {
        std::fs::copy(root().join("models/covdiff").join(f), model.join(f)).unwrap();
    }
    let config = std::fs::read_to_string(model.join("config.json")).unwrap();
    std::fs::write(model.join("config.json"), config.replacen("\"chunk_tokens\": 16", "\"chunk_tokens\": \"16\"", 1)).unwrap();
    let mesh = root().join("scenes/demo/panel.obj").display().to_string();
    let out = dir.path().join("p.csv").display().to_string();
    let args = ["plan", "--model", model.to_str().unwrap(), "--mesh", &mesh, "--unit", "mm", "--category", "windows", "--out", &out];
    let (code, _, err) = covsim_within(&args, Duration::from_secs(60));
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("config.json") && err.contains("invalid type"), "{err}");
    assert!(!err.contains("no trained policy"), "{err}");
    let missing = dir.path().join("none");
    fails_naming(
        &["plan", "--model", missing.to_str().unwrap(), "--mesh", &mesh, "--unit", "mm", "--category", "windows", "--out", &out],
        &["no trained policy there", "covsim train"],
    );
}

#[test]
fn messages_say_their_cause_once_and_list_valid_names() {
    let (code, _, err) = covsim_within(&["metrics", "--mesh", "/no/such/mesh.obj", "--path", "/no/such.csv"], Duration::from_secs(60));
    assert_eq!(code, Some(1));
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
    let mesh = root().join("scenes/demo/panel.obj").display().to_string();
    let (code, _, err) = covsim_within(&["plan", "--mesh", &mesh, "--category", "window", "--out", "/tmp/x.csv"], Duration::from_secs(60));
    assert_eq!(code, Some(2), "a usage error");
    assert!(err.contains("windows") && err.contains("containers"), "{err}");
}

#[test]
fn a_mesh_far_too_large_is_refused_and_a_unit_mistake_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let huge = write(&dir, "huge.obj", "v 0 0 0\nv 1e308 0 0\nv 0 1e308 0\nf 1 2 3\n");
    let path = root().join("scenes/demo/panel_raster.txt").display().to_string();
    fails_naming(&["metrics", "--mesh", &huge, "--path", &path], &["huge.obj", "vertex 1", "unit"]);
    // The millimetre panel read as metres: 570× a window's size.
    let mesh = root().join("scenes/demo/panel.obj").display().to_string();
    let (code, _, err) = covsim_within(
        &["metrics", "--mesh", &mesh, "--mesh-unit", "m", "--category", "windows", "--path", &path],
        Duration::from_secs(60),
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("warning") && err.contains("is its unit right"), "{err}");
}
