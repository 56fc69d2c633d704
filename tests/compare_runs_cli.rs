//! `covsim compare-runs` end to end on run folders written by hand: the table reads each curve
//! at the equal budget by linear interpolation, names what differs, and draws the curves; a
//! folder that is not a validated run is a clear error.

use std::path::Path;
use std::process::Command;

use covsim::policy::validation::{CategoryValidation, CurvePoint};
use covsim::policy::{PolicyConfig, PolicyMeta, TrainOptions};

fn write_run(dir: &Path, config: &PolicyConfig, options: &TrainOptions, curve: &[(usize, f64, f64)]) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("config.json"), serde_json::to_string(config).unwrap()).unwrap();
    let state = serde_json::json!({ "step": curve.last().unwrap().0, "options": options, "config": config, "wall_s": 1.0 });
    std::fs::write(dir.join("train_state.json"), state.to_string()).unwrap();
    let meta = PolicyMeta {
        categories: vec!["cuboids".into(), "shelves".into()],
        parts: 10,
        steps: curve.last().unwrap().0,
        max_tokens: 100,
    };
    std::fs::write(dir.join("meta.json"), serde_json::to_string(&meta).unwrap()).unwrap();
    let lines: Vec<String> = curve
        .iter()
        .map(|&(step, cpu_s, coverage)| {
            let categories = ["cuboids", "shelves"]
                .iter()
                .enumerate()
                .map(|(k, c)| CategoryValidation {
                    category: c.to_string(),
                    parts: 8,
                    failed: 0,
                    overlap_coverage: coverage - 0.1 * k as f64,
                    pcd: 10.0,
                    jerk: 0.01,
                    surface_median_mm: 10.0,
                    inside_share: 0.0,
                })
                .collect();
            let point = CurvePoint { step, cpu_s, wall_s: cpu_s, loss: 0.1, categories };
            serde_json::to_string(&point).unwrap()
        })
        .collect();
    std::fs::write(dir.join("validation.jsonl"), lines.join("\n")).unwrap();
}

#[test]
fn runs_are_compared_at_an_equal_budget() {
    let dir = tempfile::tempdir().unwrap();
    let (base, local) = (dir.path().join("base"), dir.path().join("local"));
    let options = TrainOptions::default();
    // The baseline runs longer; the variant costs twice the CPU per step.
    write_run(&base, &PolicyConfig::default(), &options, &[(1000, 100.0, 0.6), (2000, 200.0, 0.8), (3000, 300.0, 0.9)]);
    let config = PolicyConfig { local_points: 64, ..Default::default() };
    write_run(&local, &config, &options, &[(1000, 200.0, 0.9), (1500, 300.0, 0.95)]);
    let out = dir.path().join("cmp");
    let o = Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(["compare-runs", base.to_str().unwrap(), local.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("runs.md")).unwrap();
    // The budget is where the shorter run ends: 300 CPU-s and 1500 steps.
    assert!(md.contains("At 0.083 training CPU-hours"), "{md}");
    assert!(md.contains("At 1500 steps"), "{md}");
    let rows: Vec<&str> = md.lines().filter(|l| l.contains("/base |") || l.contains("/local |")).collect();
    // At 300 CPU-s: baseline 90 / 80 (mean 85), the variant 95 / 85 (mean 90, Δ +5).
    assert!(rows[0].contains("| 90.00 | 80.00 | 85.00 | +0.00 |"), "{}", rows[0]);
    assert!(rows[1].contains("local_points = 64") && rows[1].contains("| 95.00 | 85.00 | 90.00 | +5.00 |"), "{}", rows[1]);
    // At 1500 steps the baseline is halfway from 60 to 80 % on cuboids: 70 / 60, mean 65; the
    // variant 95 / 85, Δ +25.
    assert!(rows[2].contains("| 70.00 | 60.00 | 65.00 | +0.00 |"), "{}", rows[2]);
    assert!(rows[3].contains("| 90.00 | +25.00 |"), "{}", rows[3]);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("runs.json")).unwrap()).unwrap();
    assert_eq!(json["budget_steps"], 1500);
    assert!((json["runs"][1]["cpu_s_per_step"].as_f64().unwrap() - 0.2).abs() < 1e-12);
    let (w, h, rgb) = covsim::report::figure::read_png(&out.join("runs.png")).unwrap();
    assert_eq!(w, 1200, "three panels a row");
    assert!(h > 300, "{h}");
    assert!(covsim::report::figure::distinct_colours(&rgb) > 20);
}

#[test]
fn a_folder_without_a_curve_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    write_run(&run, &PolicyConfig::default(), &TrainOptions::default(), &[(1000, 100.0, 0.5)]);
    std::fs::remove_file(run.join("validation.jsonl")).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(["compare-runs", run.to_str().unwrap(), "--out", dir.path().join("cmp").to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("validation.jsonl") && e.contains("--validate") && !e.contains("panicked"), "{e}");
    assert!(!dir.path().join("cmp/runs.md").exists());
}
