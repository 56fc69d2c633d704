//! `covsim scene`: scene files: the documented defaults, and where to stand the part.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use covsim::scene::Scene;
use covsim::sim::placement::{Placement, PlacementOptions, place_part};
use covsim::sim::program::load_part;
use covsim::trajectory::{PathFormat, read_path};

#[derive(Debug, Subcommand)]
pub enum SceneCommand {
    /// Print a complete scene file with every key documented, holding the defaults.
    Defaults,
    /// Search where to stand the part so that the robot reaches the most of the path: the
    /// part's position on a grid around its pose (and its yaw, without a turntable), judged by
    /// the IK of the path's poses; writes the scene with the best `part.pose`.
    Place(PlaceArgs),
}

#[derive(Debug, Args)]
pub struct PlaceArgs {
    /// The scene.
    #[arg(long)]
    scene: PathBuf,
    /// The path to reach, in the part frame [default: the scene part's expert path].
    #[arg(long)]
    path: Option<PathBuf>,
    /// Format of --path [default: from the extension].
    #[arg(long, value_enum)]
    path_format: Option<PathFormat>,
    /// Half-width of the square of positions searched around the part's pose, m.
    #[arg(long, default_value_t = PlacementOptions::default().reach_m)]
    reach_m: f64,
    /// Positions per side of the square.
    #[arg(long, default_value_t = PlacementOptions::default().grid)]
    grid: usize,
    /// Yaws tried without a turntable, in equal steps of a turn.
    #[arg(long, default_value_t = PlacementOptions::default().yaw_steps)]
    yaw_steps: usize,
    /// Heights tried, in equal steps within ±--height-m of the part's (1: its own height only).
    #[arg(long, default_value_t = PlacementOptions::default().heights)]
    heights: usize,
    /// Half of the range of heights searched around the part's, m.
    #[arg(long, default_value_t = PlacementOptions::default().height_m)]
    height_m: f64,
    /// The scene written with the new part pose (TOML).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(cmd: &SceneCommand) -> anyhow::Result<()> {
    match cmd {
        SceneCommand::Defaults => {
            print!("{}", covsim::scene::defaults_toml());
            Ok(())
        }
        SceneCommand::Place(a) => place(a),
    }
}

fn describe(p: &Placement) -> String {
    format!(
        "part at xyz {:.3?} m, rpy {:.1?}°: {:.1} % of the path's poses reached clear of the part (IK reaches {:.1} %, {} with the robot touching the part)",
        p.pose.xyz_m,
        p.pose.rpy_deg,
        100.0 * p.reached_clear(),
        100.0 * p.ik_success,
        p.colliding_poses
    )
}

fn place(a: &PlaceArgs) -> anyhow::Result<()> {
    if !(a.reach_m.is_finite() && a.reach_m >= 0.0) || !(a.height_m.is_finite() && a.height_m >= 0.0) || a.grid == 0 || a.yaw_steps == 0 || a.heights == 0 {
        anyhow::bail!("--reach-m and --height-m must be ≥ 0, --grid, --yaw-steps and --heights ≥ 1");
    }
    let scene = Scene::load(&a.scene)?;
    let part = load_part(&scene)?;
    let path = match &a.path {
        Some(p) => read_path(p, a.path_format)?,
        None => super::execute::scene_expert(&part, &a.scene, "give --path")?,
    };
    let options = PlacementOptions {
        reach_m: a.reach_m,
        grid: a.grid,
        yaw_steps: a.yaw_steps,
        heights: a.heights,
        height_m: a.height_m,
    };
    let yaws = if scene.part.turntable.is_some() { 1 } else { a.yaw_steps };
    eprintln!(
        "scene place: {} placements of {} poses ({} positions × {} heights × {yaws} yaws) ...",
        a.grid * a.grid * a.heights * yaws,
        path.len(),
        a.grid * a.grid,
        a.heights
    );
    let report = place_part(&scene, &part, &path, &options)?;
    eprintln!("before: {}", describe(&report.before));
    eprintln!("after:  {}", describe(&report.after));
    eprintln!("{} placements in {:.1} s", report.candidates, report.search_s);
    let text = placed_scene(&a.scene, &scene, &report.after.pose, &a.out)?;
    std::fs::write(&a.out, text).with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!("wrote {}", a.out.display());
    Ok(())
}

/// The scene file at `path` with `part.pose` set to `pose`; its file paths made absolute when
/// `out` is in another folder, so that they still name the same files.
fn placed_scene(path: &Path, scene: &Scene, pose: &covsim::scene::PoseConfig, out: &Path) -> anyhow::Result<String> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut table: toml::Table = toml::from_str(&text).with_context(|| format!("{}: not TOML", path.display()))?;
    let same_folder = |a: &Path, b: &Path| {
        let folder = |p: &Path| p.parent().map(|d| d.canonicalize().unwrap_or(d.to_path_buf()));
        folder(a) == folder(b)
    };
    let part = table.get_mut("part").and_then(|p| p.as_table_mut()).context("the scene has no [part]")?;
    part.insert("pose".into(), toml::Value::try_from(pose)?);
    if !same_folder(path, out) {
        let abs = |p: &Path| toml::Value::String(std::path::absolute(p).unwrap_or(p.to_path_buf()).display().to_string());
        let robot = table.get_mut("robot").and_then(|r| r.as_table_mut()).context("the scene has no [robot]")?;
        robot.insert("urdf".into(), abs(&scene.robot.urdf));
        if !scene.robot.package_paths.is_empty() {
            robot.insert("package_paths".into(), toml::Value::Array(scene.robot.package_paths.iter().map(|p| abs(p)).collect()));
        }
        let source = table.get_mut("part").and_then(|p| p.get_mut("source")).and_then(|s| s.as_table_mut());
        if let Some(source) = source {
            match &scene.part.source {
                covsim::scene::PartSource::Dataset { root, .. } => {
                    source.insert("root".into(), abs(root));
                }
                covsim::scene::PartSource::Mesh { file, .. } => {
                    source.insert("file".into(), abs(file));
                }
                covsim::scene::PartSource::Procedural { .. } => {}
            }
        }
    }
    Ok(format!("# written by `covsim scene place` from {}\n{}", path.display(), toml::to_string(&table)?))
}
