//! `covsim scene place` end to end: a part stood too far from the robot is moved back into its
//! reach, and the scene it writes loads, with the part where the search put it.

use std::path::Path;
use std::process::Command;

fn place(scene: &Path, out: &Path) -> String {
    place_with(scene, out, &["--reach-m", "0.4", "--grid", "3"])
}

fn place_with(scene: &Path, out: &Path, search: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(["scene", "place", "--scene", scene.to_str().unwrap()])
        .args(search)
        .args(["--out", out.to_str().unwrap()])
        .output()
        .expect("covsim runs");
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{err}");
    err
}

/// The share reached clear of the part after "before:" or "after:" in place's report.
fn reach(report: &str, which: &str) -> f64 {
    let line = report.lines().find(|l| l.starts_with(which)).unwrap_or_else(|| panic!("no {which} in {report}"));
    let at = line.find("°: ").unwrap() + "°: ".len();
    line[at..].split(' ').next().unwrap().parse().unwrap()
}

/// The shipped shelves scene with its part at `xyz` (written as in the TOML, e.g. "3.3, 0.4, 1.8")
/// instead of [2.5, 0.0, 1.8], saved as `dir/name` with its paths made absolute.
fn shelves_with_part_at(dir: &Path, name: &str, xyz: &str) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenes/shelves.toml")).unwrap();
    let moved = text
        .replace("pose = { xyz_m = [2.5, 0.0, 1.8]", &format!("pose = {{ xyz_m = [{xyz}]"))
        .replace("\"../", &format!("\"{}/", root.display()));
    assert!(moved.contains(&format!("[{xyz}]")));
    let scene = dir.join(name);
    std::fs::write(&scene, moved).unwrap();
    scene
}

#[test]
fn a_part_out_of_reach_is_moved_back_and_the_written_scene_loads() {
    let dir = tempfile::tempdir().unwrap();
    // 0.8 m farther from the robot and 0.4 m to the side than the shipped scene has it.
    let scene = shelves_with_part_at(dir.path(), "far.toml", "3.3, 0.4, 1.8");
    let out = dir.path().join("placed/shelves.toml");
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    let report = place(&scene, &out);
    let (before, after) = (reach(&report, "before:"), reach(&report, "after:"));
    assert!(before < 95.0 && after > before && after >= 99.0, "{report}");
    // Placed again, the written scene is where the search left it: nothing better nearby.
    let again = place(&out, &dir.path().join("again.toml"));
    assert_eq!(reach(&again, "before:"), after, "{again}");
    let written = std::fs::read_to_string(&out).unwrap();
    assert!(written.contains("[part.pose]") && !written.contains("[3.3, 0.4, 1.8]"), "the part was moved: {written}");
}

/// With `--heights`, the search also moves the part up and down: a part stood 1.4 m too high for
/// the arm is lowered back, where a search at its own height finds nothing better.
#[test]
fn a_part_too_high_is_lowered_back_when_heights_are_searched() {
    let dir = tempfile::tempdir().unwrap();
    let scene = shelves_with_part_at(dir.path(), "high.toml", "2.5, 0.0, 3.2");
    let flat = place_with(&scene, &dir.path().join("flat.toml"), &["--grid", "1"]);
    assert_eq!(reach(&flat, "after:"), reach(&flat, "before:"), "one position, the part's own: {flat}");
    let lowered = place_with(&scene, &dir.path().join("lowered.toml"), &["--grid", "1", "--heights", "3", "--height-m", "1.4"]);
    let (before, after) = (reach(&lowered, "before:"), reach(&lowered, "after:"));
    assert!(before < 50.0 && after >= 99.0 && lowered.contains("[2.500, 0.000, 1.800] m"), "{lowered}");
}
