//! `covsim dataset` end to end: determinism, the layout, the expert's quality bar on a small
//! sample, and `info`.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

fn covsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_covsim"))
        .args(args)
        .output()
        .expect("covsim runs")
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Every file under `root`, relative path → bytes.
fn files(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).unwrap().display().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_files_and_subsets_agree() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    for dir in [&a, &b] {
        ok(&covsim(&[
            "dataset",
            "generate",
            "--out",
            dir.to_str().unwrap(),
            "--per-category",
            "5",
            "--seed",
            "3",
        ]));
    }
    let (fa, fb) = (files(&a), files(&b));
    // 4 categories × (3 split files + 5 samples × 4 files).
    assert_eq!(fa.len(), 4 * (3 + 5 * 4));
    assert!(fa == fb, "two runs with the same seed differ");
    for name in [
        "train_split.json",
        "test_split.json",
        "geometry_shift.json",
        "00003/00003.obj",
        "00003/trajectory.txt",
        "00003/pointcloud.npy",
        "00003/part.json",
    ] {
        assert!(
            fa.contains_key(&format!("shelves/{name}")),
            "missing shelves/{name}"
        );
    }
    ok(&covsim(&[
        "dataset",
        "generate",
        "--out",
        c.to_str().unwrap(),
        "--per-category",
        "5",
        "--seed",
        "3",
        "--categories",
        "shelves",
    ]));
    let fc = files(&c);
    assert!(
        fc.iter().all(|(k, v)| fa.get(k) == Some(v)),
        "one category alone gives the same files"
    );
    let train: Vec<String> = serde_json::from_slice(&fa["shelves/train_split.json"]).unwrap();
    let test: Vec<String> = serde_json::from_slice(&fa["shelves/test_split.json"]).unwrap();
    assert_eq!((train.len(), test.len()), (4, 1));
    assert!(train.iter().all(|t| !test.contains(t)));
}

#[test]
fn expert_meets_the_quality_bar_and_info_summarises() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("d");
    let d = dir.to_str().unwrap();
    ok(&covsim(&[
        "dataset",
        "generate",
        "--out",
        d,
        "--per-category",
        "6",
        "--seed",
        "11",
    ]));
    let samples = tmp.path().join("samples.jsonl");
    ok(&covsim(&[
        "dataset",
        "check",
        d,
        "--samples-out",
        samples.to_str().unwrap(),
    ]));
    let lines = std::fs::read_to_string(&samples).unwrap();
    let rows: Vec<serde_json::Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 24);
    for r in &rows {
        // 0.98, not 1: the gun-aware expert leaves out poses where the gun or wrist would be in
        // the part (measured: one shelf of these 24 at 98.5 %, every other part ≥ 99.7 %).
        assert!(r["overlap_coverage"].as_f64().unwrap() >= 0.98, "{r}");
        assert!(r["area_coverage"].as_f64().unwrap() >= 0.97, "{r}");
        assert_eq!(r["deposit_points_inside"], 0, "{r}");
    }
    let info = ok(&covsim(&["dataset", "info", d]));
    for cat in ["windows", "cuboids", "shelves", "containers"] {
        assert!(info.lines().any(|l| l.starts_with(cat)), "{info}");
    }
}

#[test]
fn missing_dataset_is_named() {
    let o = covsim(&["dataset", "info", "/nonexistent/dataset"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/dataset"));
}
