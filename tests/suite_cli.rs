//! `covsim suite` end to end: the CI gate against the committed baseline, a regression caught
//! with a readable diff, resume after a kill without redoing or losing rows, and shards that
//! merge into the same rows as one run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn covsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(args)
        .output()
        .expect("covsim runs")
}

fn repo(file: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(file).to_str().unwrap().to_string()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// A geometric-only suite (fast): two procedural parts, the expert and the policy at K = 2.
fn geometric_suite(dir: &Path) -> PathBuf {
    let file = dir.join("geo.toml");
    std::fs::write(
        &file,
        format!(
            r#"
scene = "{scenes}/{{category}}.toml"
execution = false
seeds = [0, 1]
[parts]
procedural = [{{ category = "cuboids", index = 1 }}, {{ category = "windows", index = 14 }}]
[[sources]]
name = "expert"
kind = "expert"
[[sources]]
name = "policy"
kind = "policy"
model = "{model}"
ddim_steps = 2
"#,
            scenes = repo("scenes"),
            model = repo("models/covdiff")
        ),
    )
    .unwrap();
    file
}

/// Rows by key, without the wall-time metrics (which differ between runs).
fn rows(dir: &Path) -> BTreeMap<String, serde_json::Value> {
    std::fs::read_to_string(dir.join("cases.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            let m = v["metrics"].as_object_mut().unwrap();
            m.remove("plan_s");
            m.remove("eval_s");
            (v["key"].as_str().unwrap().to_string(), v)
        })
        .collect()
}

/// summary.png of the CI suite (two categories; geometric coverage, film coverage, in spec and
/// jerk): a PNG two panels wide and four high, with its three sources' colours and real content.
fn check_summary_png(file: &Path) {
    let (w, h, rgb) = covsim::report::figure::read_png(file).unwrap();
    assert_eq!(w, 2 * 300, "two category columns of 300 px");
    assert!(h > 4 * 230 && h < 4 * 230 + 150, "four metric rows: height {h}");
    for series in 0..3 {
        let c = covsim::report::bar_chart::series_colour(series);
        let n = rgb.chunks_exact(3).filter(|p| p == &[c.0, c.1, c.2]).count();
        assert!(n > 2000, "source {series} has {n} pixels of its colour");
    }
    assert!(covsim::report::figure::distinct_colours(&rgb) > 50, "antialiased text and bars");
}

/// The CI suite writes a log per case (2 parts × 3 sources), which `covsim view` lists and picks
/// by key.
fn check_case_logs(out: &Path) {
    let logs: Vec<PathBuf> = std::fs::read_dir(out.join("logs")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(logs.len(), 6, "{logs:?}");
    for log in &logs {
        assert!(std::fs::metadata(log).unwrap().len() > 10_000, "{}", log.display());
    }
    let listed = covsim(&["view", out.to_str().unwrap(), "--list"]);
    assert!(listed.status.success(), "{}", text(&listed));
    assert_eq!(String::from_utf8_lossy(&listed.stdout).lines().count(), 6, "{}", text(&listed));
    let shelves = covsim(&["view", out.to_str().unwrap(), "--case", "shelves/", "--list"]);
    let keys: Vec<String> = String::from_utf8_lossy(&shelves.stdout).lines().map(|l| l.split('\t').next().unwrap().to_string()).collect();
    assert_eq!(keys.len(), 3, "{}", text(&shelves));
    assert!(keys.iter().all(|k| k.starts_with("shelves/")), "{keys:?}");
    let none = covsim(&["view", out.to_str().unwrap(), "--case", "no-such-case"]);
    assert!(!none.status.success());
    assert!(text(&none).contains("no case log matches"), "{}", text(&none));
}

#[test]
fn the_ci_suite_matches_its_committed_baseline_and_a_worse_baseline_fails_readably() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ci");
    let out_s = out.to_str().unwrap();
    let baseline = repo("suites/ci.baseline.json");
    let o = covsim(&["suite", "--config", &repo("suites/ci.toml"), "--out", out_s, "--baseline", &baseline]);
    let t = text(&o);
    assert!(o.status.success(), "the CI suite regressed against suites/ci.baseline.json:\n{t}");
    assert!(t.contains("0 regressed"), "{t}");
    for f in ["cases.jsonl", "cases.csv", "aggregate.json", "aggregate.csv", "summary.md", "summary.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    check_summary_png(&out.join("summary.png"));
    check_case_logs(&out);
    // A baseline whose expert covered 5 points more on the film: this run is a regression.
    let mut groups: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&baseline).unwrap()).unwrap();
    for g in groups.as_array_mut().unwrap() {
        if g["source"] == "expert" {
            let m = &mut g["metrics"]["thickness_coverage"]["mean"];
            *m = serde_json::json!(m.as_f64().unwrap() + 0.05);
        }
    }
    let better = dir.path().join("better.json");
    std::fs::write(&better, serde_json::to_string(&groups).unwrap()).unwrap();
    // The rows are all there, so this run only compares (resumes every case).
    let o = covsim(&["suite", "--config", &repo("suites/ci.toml"), "--out", out_s, "--baseline", better.to_str().unwrap()]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("0 run now"), "{t}");
    assert!(t.contains("REGRESSED expert/cuboids/all thickness_coverage"), "{t}");
}

#[test]
fn a_killed_suite_resumes_without_redoing_or_losing_cases() {
    let dir = tempfile::tempdir().unwrap();
    let suite = geometric_suite(dir.path());
    let out = dir.path().join("run");
    let args = ["suite", "--config", suite.to_str().unwrap(), "--out", out.to_str().unwrap()];
    let o = covsim(&args);
    assert!(o.status.success(), "{}", text(&o));
    // Two parts × (expert + policy × two seeds).
    assert!(text(&o).contains("6 cases (6 run now, 0 resumed"), "{}", text(&o));
    let full = rows(&out);
    assert_eq!(full.len(), 6);
    // As if killed after three cases, in the middle of writing the fourth.
    let jsonl = out.join("cases.jsonl");
    let lines: Vec<String> = std::fs::read_to_string(&jsonl).unwrap().lines().map(String::from).collect();
    std::fs::write(&jsonl, format!("{}\n{}", lines[..3].join("\n"), &lines[3][..20])).unwrap();
    let o = covsim(&args);
    assert!(text(&o).contains("6 cases (3 run now, 3 resumed"), "{}", text(&o));
    let after: Vec<String> = std::fs::read_to_string(&jsonl).unwrap().lines().map(String::from).collect();
    assert_eq!(after[..3], lines[..3], "finished rows were rewritten");
    assert_eq!(rows(&out), full, "resumed rows differ from an uninterrupted run");
    // Another suite into the same folder is refused, and the rows stay.
    let other = dir.path().join("other.toml");
    std::fs::write(&other, std::fs::read_to_string(&suite).unwrap().replace("seeds = [0, 1]", "seeds = [0]")).unwrap();
    let o = covsim(&["suite", "--config", other.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("different suite"), "{}", text(&o));
    assert_eq!(rows(&out), full);
}

#[test]
fn shards_merge_into_the_rows_of_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let suite = geometric_suite(dir.path());
    let suite = suite.to_str().unwrap();
    let whole = dir.path().join("whole");
    assert!(covsim(&["suite", "--config", suite, "--out", whole.to_str().unwrap()]).status.success());
    let mut shard_dirs = Vec::new();
    for i in 0..2 {
        let d = dir.path().join(format!("shard{i}"));
        let o = covsim(&["suite", "--config", suite, "--out", d.to_str().unwrap(), "--shard", &format!("{i}/2")]);
        assert!(o.status.success(), "{}", text(&o));
        shard_dirs.push(d.to_str().unwrap().to_string());
    }
    let merged = dir.path().join("merged");
    let mut args = vec!["suite-merge", "--config", suite, "--out", merged.to_str().unwrap()];
    args.extend(shard_dirs.iter().map(String::as_str));
    let o = covsim(&args);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(rows(&merged), rows(&whole));
    // A missing shard is reported.
    let o = covsim(&["suite-merge", "--config", suite, "--out", dir.path().join("half").to_str().unwrap(), &shard_dirs[0]]);
    assert!(text(&o).contains("have no row in any shard"), "{}", text(&o));
    // A shard folder of another shard is refused.
    let o = covsim(&["suite", "--config", suite, "--out", &shard_dirs[0], "--shard", "1/2"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("shard"), "{}", text(&o));
}

/// A suite that fails before its first case (its model is missing) leaves `--out` unstamped, so
/// the corrected suite then runs there; a `--baseline` that is not an aggregate file fails before
/// any case runs.
#[test]
fn a_suite_that_cannot_start_leaves_its_folder_free_and_a_bad_baseline_fails_first() {
    let dir = tempfile::tempdir().unwrap();
    let good = geometric_suite(dir.path());
    let text_of = std::fs::read_to_string(&good).unwrap();
    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, text_of.replace("models/covdiff", "models/no-such-model")).unwrap();
    let out = dir.path().join("out");
    let o = covsim(&["suite", "--config", broken.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("no-such-model"), "{}", text(&o));
    assert!(!out.join("suite.json").exists(), "not stamped");
    // A baseline that is not an aggregate file: refused before the cases run (no rows written).
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{ not json").unwrap();
    let o = covsim(&["suite", "--config", good.to_str().unwrap(), "--out", out.to_str().unwrap(), "--baseline", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("bad.json"), "{}", text(&o));
    assert!(!out.join("cases.jsonl").exists(), "no case ran");
    // The corrected suite runs in the same folder.
    let o = covsim(&["suite", "--config", good.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert_eq!(rows(&out).len(), 6, "2 parts × (expert + policy × 2 seeds)");
}
