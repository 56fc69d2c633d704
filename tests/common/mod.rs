//! Inputs shared by the end-to-end tests.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The demo panel's raster (`scenes/demo/panel_raster.txt`) pushed 0.3 m along its spray axis
/// (the nozzle 5 cm beyond the panel's surface, the gun through the panel), written as CSV in
/// `dir`; its path.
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
