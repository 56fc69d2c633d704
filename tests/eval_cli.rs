//! `covsim eval` end to end on the shipped demo scene: all four outputs are written, the numbers
//! in metrics.json are consistent, the rerun log passes `rerun rrd verify` (when the viewer of
//! PyPI rerun-sdk==0.36.3 is installed), and bad input is a clear error.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;

fn covsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(args)
        .output()
        .expect("covsim runs")
}

fn demo(file: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes/demo")
        .join(file)
        .to_str()
        .unwrap()
        .to_string()
}

/// The `rerun` executable on PATH, if any.
fn rerun_cli() -> Option<PathBuf> {
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join("rerun"))
        .find(|p| p.is_file())
}

#[test]
fn eval_writes_metrics_report_log_and_map() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = covsim(&[
        "eval",
        "--scene",
        &demo("panel.toml"),
        "--path",
        &demo("panel_raster.txt"),
        "--reference",
        &demo("panel_reference.txt"),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("| metric"), "the table is printed: {stdout}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let paint = &m["paint"];
    // The paint's balance sheet closes (face sum + ray quadrature + air losses).
    assert!(f(&paint["balance_error"]).abs() < 0.02, "{}", paint["balance_error"]);
    assert!(f(&paint["transfer_efficiency"]) > 0.0 && f(&paint["transfer_efficiency"]) <= 0.7);
    for key in ["absolute", "relative", "in_spec", "reference_p10"] {
        let share = f(&paint["coverage"][key]);
        assert!((0.0..=1.0).contains(&share), "{key} = {share}");
    }
    // The raster covers the (single-sided) panel with passes 50 % overlapped.
    assert!(f(&paint["coverage"]["absolute"]) > 0.9);
    assert!(f(&paint["thickness"]["mean_um"]) > 0.0);
    assert!(m["planned"]["pcd"].is_object() && m["executed"]["pcd"].is_object());
    assert_eq!(f(&m["execution"]["report"]["ik_success_rate"]), 1.0);
    assert!(m["reference_paint"].is_object());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("| metric") && report.contains("thickness.png"));
    // thickness.png: four named 360 px views, the colour bar and the caption; real content.
    let (w, h, rgb) = covsim::report::figure::read_png(&out.join("thickness.png")).unwrap();
    assert_eq!((w, h), (720, 2 * (360 + 26) + 84 + 30));
    assert!(covsim::report::figure::distinct_colours(&rgb) > 100);
    let rrd = out.join("eval.rrd");
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
    match rerun_cli() {
        Some(rerun) => {
            let v = Command::new(&rerun)
                .args(["rrd", "verify", rrd.to_str().unwrap()])
                .output()
                .unwrap();
            assert!(
                v.status.success(),
                "rerun rrd verify failed:\n{}{}",
                String::from_utf8_lossy(&v.stdout),
                String::from_utf8_lossy(&v.stderr)
            );
            // The finished film, the program's segments and a blueprint are in the log.
            let p = Command::new(&rerun).args(["rrd", "print", rrd.to_str().unwrap()]).output().unwrap();
            let printed = String::from_utf8_lossy(&p.stdout);
            for what in ["/world/part/final_film", "/world/program/stroke", "/world/program/approach", "/viewport", "/time_panel"] {
                assert!(printed.contains(what), "{what} is not in the log");
            }
        }
        None => eprintln!(
            "SKIPPED `rerun rrd verify`: no `rerun` on PATH (pip install rerun-sdk==0.36.3 to run it)"
        ),
    }
}

#[test]
fn a_missing_path_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let o = covsim(&[
        "eval",
        "--scene",
        &demo("panel.toml"),
        "--path",
        "no/such/path.txt",
        "--out",
        dir.path().join("run").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no/such/path.txt"), "{err}");
}

#[test]
fn a_mesh_part_without_a_path_asks_for_one() {
    let dir = tempfile::tempdir().unwrap();
    let o = covsim(&[
        "eval",
        "--scene",
        &demo("panel.toml"),
        "--out",
        dir.path().join("run").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("give --path") && err.contains("--planner guided"), "{err}");
}

/// A mesh part without a path, planned by the guided planner: the path executes, and
/// metrics.json reports what the bounded repair did (every kept pose moved by at most the
/// bound) and the planned poses' spray angle and gun clearance.
#[test]
fn the_guided_planner_plans_a_mesh_part_and_reports_its_repair() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = covsim(&[
        "eval",
        "--scene",
        &demo("panel.toml"),
        "--planner",
        "guided",
        "--ddim-steps",
        "2",
        "--candidates",
        "2",
        "--max-repair-mm",
        "8",
        "--max-reaim-deg",
        "10",
        "--fill-restarts",
        "2",
        "--smooth-passes",
        "3",
        "--edge-leads",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    // The verdict may fail (a 2-step plan is rough); the run itself must complete.
    assert!(o.status.success() || o.status.code() == Some(3), "{err}");
    assert!(err.contains("before repair"), "{err}");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let repair = &m["repair"];
    assert_eq!(repair["max_repair_mm"].as_f64(), Some(8.0), "{repair}");
    assert!(repair["moved_max_mm"].as_f64().unwrap() <= 8.0 + 1e-6, "{repair}");
    // The smoothing moves a pose by at most the same bound from its repaired place.
    assert!(repair["smooth_moved_max_mm"].as_f64().unwrap() <= 8.0 + 1e-6, "{repair}");
    assert!(repair["smoothed_poses"].as_u64().is_some(), "{repair}");
    // With --edge-leads the poses added past the part's edges and the turns cut there are
    // reported apart from the network's.
    for key in ["edge_lead_poses", "turns_cut", "turn_poses_cut"] {
        assert!(repair["edge_leads"][key].as_u64().is_some(), "{key}: {repair}");
    }
    // A re-aimed pose is turned by at most the bound.
    assert_eq!(repair["max_reaim_deg"].as_f64(), Some(10.0), "{repair}");
    assert!(repair["reaim_max_deg"].as_f64().unwrap() <= 10.0 + 1e-9, "{repair}");
    let planned = repair["planned_poses"].as_u64().unwrap();
    let rejected = repair["rejected_off_surface"].as_u64().unwrap() + repair["rejected_gun"].as_u64().unwrap();
    assert!(planned > rejected, "{repair}");
    assert!(m["path_source"].as_str().unwrap().starts_with("guided"), "{}", m["path_source"]);
    // The guided planner re-times its strokes by default (--no-speed-plan leaves them).
    assert_eq!(m["speed_plan"]["film_model"], "executed_program", "{}", m["speed_plan"]);
    assert!(out.join("path.csv").is_file());
    let poses = &m["planned_spray_poses"];
    assert!(poses["gun_within_10mm_share"].as_f64().is_some_and(|s| (0.0..=1.0).contains(&s)), "{poses}");
}

#[test]
fn view_says_how_to_install_the_viewer_or_names_the_missing_log() {
    let dir = tempfile::tempdir().unwrap();
    let o = covsim(&["view", dir.path().to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no rerun log"), "{err}");
}

/// `--strict`: the demo raster passes; the same raster pushed 0.3 m along its spray axis (the
/// nozzle 5 cm beyond the panel's surface, the gun through the panel) fails with exit code 3 and
/// its reasons in metrics.json.
#[test]
fn strict_passes_the_demo_raster_and_fails_it_driven_through_the_panel() {
    let dir = tempfile::tempdir().unwrap();
    let run = |path: &str, out: &str| {
        let out = dir.path().join(out);
        let o = covsim(&["eval", "--scene", &demo("panel.toml"), "--path", path, "--strict", "--out", out.to_str().unwrap()]);
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
        (o.status.code(), m)
    };
    let (code, m) = run(&demo("panel_raster.txt"), "good");
    assert_eq!(code, Some(0), "{}", m["execution"]["report"]["verdict"]);
    assert_eq!(m["execution"]["report"]["verdict"]["pass"], true);
    let bad = common::raster_driven_through_the_panel(dir.path());
    let (code, m) = run(bad.to_str().unwrap(), "bad");
    assert_eq!(code, Some(3), "{}", m["execution"]["report"]["verdict"]);
    let verdict = &m["execution"]["report"]["verdict"];
    assert_eq!(verdict["pass"], false);
    assert!(verdict["reasons"].to_string().contains("collision"), "{verdict}");
}

#[test]
fn a_speed_plan_keeps_its_best_measured_timing_and_its_path_file_replays_it() {
    let dir = tempfile::tempdir().unwrap();
    let (planned, replayed) = (dir.path().join("planned"), dir.path().join("replayed"));
    let o = covsim(&["eval", "--scene", &demo("panel.toml"), "--path", &demo("panel_raster.txt"), "--speed-plan", "--out", planned.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |dir: &Path| -> serde_json::Value { serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap() };
    let m = read(&planned);
    let plan = &m["speed_plan"];
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    assert_eq!(plan["film_model"], "executed_program");
    // The nominal timing and one run per plan, the kept one the most area in spec plus area
    // painted of them.
    let passes = plan["passes"].as_array().unwrap();
    assert_eq!(passes.len(), 1 + plan["options"]["executed_passes"].as_u64().unwrap() as usize);
    let merit = |p: &serde_json::Value| f(&p["in_spec"]) + f(&p["coverage"]);
    let best = passes.iter().map(merit).fold(f64::NEG_INFINITY, f64::max);
    let chosen = &passes[plan["chosen_pass"].as_u64().unwrap() as usize];
    assert_eq!(merit(chosen), best);
    assert!(merit(chosen) >= merit(&passes[0]));
    assert_eq!(f(&plan["in_spec_after"]), f(&chosen["in_spec"]));
    // The raster lays 98.4 % of the panel in spec at the scene's speed; re-timed it lays more,
    // by the plan's own measure and by evaluation's, which agree within a point (8 × 16 rays
    // against 16 × 32).
    assert!(f(&plan["in_spec_after"]) > f(&plan["in_spec_before"]), "{plan}");
    assert!((f(&m["paint"]["coverage"]["in_spec"]) - f(&plan["in_spec_after"])).abs() < 0.01, "{}", m["paint"]["coverage"]);
    let options = &plan["options"];
    assert!(f(&plan["scale_min"]) >= f(&options["min_scale"]) - 1e-9 && f(&plan["scale_max"]) <= f(&options["max_scale"]) + 1e-9, "{plan}");
    assert!(f(&plan["flow_min"]) >= f(&options["min_flow_scale"]) - 1e-9 && f(&plan["flow_max"]) <= f(&options["max_flow_scale"]) + 1e-9, "{plan}");
    // path.csv carries the timing: evaluating it runs the same program.
    let path = planned.join("path.csv");
    assert!(std::fs::read_to_string(&path).unwrap().lines().next().unwrap().contains("speed_scale"));
    let o = covsim(&["eval", "--scene", &demo("panel.toml"), "--path", path.to_str().unwrap(), "--out", replayed.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = read(&replayed);
    let cycle = |m: &serde_json::Value| f(&m["execution"]["report"]["cycle_time_s"]);
    assert!((cycle(&m) - cycle(&r)).abs() < 1e-9, "{} vs {}", cycle(&m), cycle(&r));
    assert_eq!(m["paint"]["coverage"]["in_spec"], r["paint"]["coverage"]["in_spec"]);
    assert!(r["speed_plan"].is_null(), "the replay plans nothing");
}

/// A path file's `flow_scale` column sprays its strokes at that share of the gun's flow: the
/// same program, the film and the paint sprayed and landed scaled by it (deposition is linear in
/// the flow), the transfer efficiency unchanged.
#[test]
fn a_flow_scale_column_scales_the_film_of_the_same_program() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("raster.csv");
    let o = covsim(&["path", "convert", "--in", &demo("panel_raster.txt"), "--out", csv.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let thinned: String = std::iter::once(format!("{header},flow_scale")).chain(lines.map(|l| format!("{l},0.6"))).map(|l| l + "\n").collect();
    let thinned_csv = dir.path().join("thinned.csv");
    std::fs::write(&thinned_csv, thinned).unwrap();
    let eval = |path: &Path, out: &str| -> serde_json::Value {
        let out = dir.path().join(out);
        let o = covsim(&["eval", "--scene", &demo("panel.toml"), "--path", path.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap()
    };
    let (full, thin) = (eval(&csv, "full"), eval(&thinned_csv, "thin"));
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let cycle = |m: &serde_json::Value| f(&m["execution"]["report"]["cycle_time_s"]);
    assert_eq!(cycle(&full), cycle(&thin), "the flow does not change the program");
    for key in ["sprayed_cc", "landed_cc"] {
        let ratio = f(&thin["paint"][key]) / f(&full["paint"][key]);
        assert!((ratio - 0.6).abs() < 1e-9, "{key}: {ratio}");
    }
    assert!((f(&thin["paint"]["transfer_efficiency"]) - f(&full["paint"]["transfer_efficiency"])).abs() < 1e-12);
    // A flow that changes within a stroke is refused, naming the file.
    let bad = dir.path().join("bad.csv");
    let text = std::fs::read_to_string(&thinned_csv).unwrap();
    let mut rows: Vec<String> = text.lines().map(str::to_string).collect();
    rows[3] = rows[3].replace(",0.6", ",0.7");
    std::fs::write(&bad, rows.join("\n") + "\n").unwrap();
    let o = covsim(&["eval", "--scene", &demo("panel.toml"), "--path", bad.to_str().unwrap(), "--out", dir.path().join("bad").to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("bad.csv") && e.contains("set per stroke"), "{e}");
}

/// A speed plan's range out of order is refused before anything runs, naming the flag.
#[test]
fn a_bad_speed_or_flow_range_names_its_flag() {
    let dir = tempfile::tempdir().unwrap();
    for (flag, value, field) in [("--speed-scale-range", "2,1", "max_scale"), ("--flow-scale-range", "0.8,0.5", "max_flow_scale")] {
        let out = dir.path().join(field);
        let o = covsim(&["eval", "--scene", &demo("panel.toml"), "--path", &demo("panel_raster.txt"), "--speed-plan", flag, value, "--out", out.to_str().unwrap()]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(flag) && e.contains(field), "{e}");
        assert!(!out.join("metrics.json").exists());
    }
}
