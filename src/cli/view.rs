//! `covsim view`: opens rerun logs in the rerun viewer: an evaluation's (`eval.rrd` of an
//! `eval`/`execute` folder), a suite's case logs (`logs/` of a suite folder run with
//! `logs = true`), or an .rrd file.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use covsim::suite::LOGS_DIR;

/// The viewer version that reads covsim's logs.
const RERUN_SDK: &str = "rerun-sdk==0.36.3";

/// More logs than this are listed rather than opened at once.
const MAX_OPEN: usize = 8;

#[derive(Debug, Args)]
pub struct ViewArgs {
    /// An evaluation folder (holding eval.rrd), a suite output folder (holding logs/), or an
    /// .rrd file.
    run: PathBuf,
    /// In a suite folder: open the cases whose key (`category/part/source/seed`) contains this,
    /// e.g. `cuboids/`, `/covdiff/`, `part_0001`.
    #[arg(long)]
    case: Option<String>,
    /// List the logs that would be opened, and open none.
    #[arg(long)]
    list: bool,
}

/// A suite folder's logs: (case key, file), in key order.
fn suite_logs(dir: &Path) -> anyhow::Result<Vec<(String, PathBuf)>> {
    let logs = dir.join(LOGS_DIR);
    if !logs.is_dir() {
        bail!(
            "{}: a suite folder without case logs; add `logs = true` to its suite file (with execution = true) and run it again",
            dir.display()
        );
    }
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&logs).with_context(|| logs.display().to_string())? {
        let path = entry.with_context(|| logs.display().to_string())?.path();
        if path.extension().is_some_and(|e| e == "rrd") {
            let stem = path.file_stem().map_or(String::new(), |s| s.to_string_lossy().into_owned());
            out.push((stem.replace("__", "/"), path));
        }
    }
    out.sort();
    Ok(out)
}

/// The files `a` asks for.
fn chosen_logs(a: &ViewArgs) -> anyhow::Result<Vec<PathBuf>> {
    if !a.run.is_dir() {
        if !a.run.is_file() {
            bail!("{}: no such file or folder", a.run.display());
        }
        return Ok(vec![a.run.clone()]);
    }
    if a.run.join("suite.json").is_file() {
        let logs = suite_logs(&a.run)?;
        let chosen: Vec<&(String, PathBuf)> = logs
            .iter()
            .filter(|(key, _)| a.case.as_ref().is_none_or(|c| key.contains(c.as_str())))
            .collect();
        if chosen.is_empty() {
            let keys: Vec<&str> = logs.iter().take(10).map(|(k, _)| k.as_str()).collect();
            bail!(
                "{}: no case log matches {:?} ({} logs; some keys: {})",
                a.run.display(),
                a.case.as_deref().unwrap_or(""),
                logs.len(),
                keys.join(", ")
            );
        }
        if a.list || chosen.len() > MAX_OPEN {
            for (key, file) in &chosen {
                println!("{key}\t{}", file.display());
            }
            if !a.list {
                bail!(
                    "{} case logs match; choose up to {MAX_OPEN} with --case (a part of the key above)",
                    chosen.len()
                );
            }
            return Ok(Vec::new());
        }
        return Ok(chosen.into_iter().map(|(_, f)| f.clone()).collect());
    }
    let file = a.run.join("eval.rrd");
    if !file.is_file() {
        bail!(
            "{}: no rerun log there (run `covsim eval ... --out {}` first, or give a suite folder)",
            file.display(),
            a.run.display()
        );
    }
    Ok(vec![file])
}

pub fn run(a: &ViewArgs) -> anyhow::Result<()> {
    let files = chosen_logs(a)?;
    if a.list {
        if !a.run.join("suite.json").is_file() {
            for f in &files {
                println!("{}", f.display());
            }
        }
        return Ok(());
    }
    let viewer = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join("rerun"))
            .find(|p| p.is_file())
    });
    let Some(viewer) = viewer else {
        bail!(
            "the rerun viewer is not installed; install it with `pip install {RERUN_SDK}` and run \
             `covsim view {}` again (or `rerun {}`)",
            a.run.display(),
            files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(" ")
        );
    };
    for f in &files {
        eprintln!("opening {} in {} ...", f.display(), viewer.display());
    }
    let status = std::process::Command::new(&viewer)
        .args(&files)
        .status()
        .with_context(|| viewer.display().to_string())?;
    if !status.success() {
        bail!("{} exited with {status}", viewer.display());
    }
    Ok(())
}
