//! `covsim view`: opens an evaluation's rerun log in the rerun viewer.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;

/// The viewer version that reads covsim's logs.
const RERUN_SDK: &str = "rerun-sdk==0.36.3";

#[derive(Debug, Args)]
pub struct ViewArgs {
    /// An evaluation folder (holding eval.rrd) or an .rrd file.
    run: PathBuf,
}

pub fn run(a: &ViewArgs) -> anyhow::Result<()> {
    let file = if a.run.is_dir() {
        a.run.join("eval.rrd")
    } else {
        a.run.clone()
    };
    if !file.is_file() {
        bail!(
            "{}: no rerun log there (run `covsim eval ... --out {}` first)",
            file.display(),
            a.run.display()
        );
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
            file.display()
        );
    };
    eprintln!("opening {} in {} ...", file.display(), viewer.display());
    let status = std::process::Command::new(&viewer)
        .arg(&file)
        .status()
        .with_context(|| viewer.display().to_string())?;
    if !status.success() {
        bail!("{} exited with {status}", viewer.display());
    }
    Ok(())
}
