//! `covsim plan`: paths from the trained diffusion policy, for a mesh, a scene's part, or a
//! dataset split (with the paper's metrics beside the expert's on the same parts).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use covsim::dataset::Category;
use covsim::dataset::layout::open_dataset;
use covsim::geometry::{MeshReadOptions, Normalization, ScaleSource, read_mesh};
use covsim::metrics::geometric::{GeometricOptions, geometric_metrics};
use covsim::policy::data::{Split, load_parts};
use covsim::geometry::TriMesh;
use covsim::policy::{GuidedOptions, PlanOptions, Policy, RepairReport, plan_meshes, plan_meshes_guided, plan_parts};
use covsim::scene::Scene;
use covsim::sim::program::load_part;
use covsim::trajectory::{PathWriteOptions, Trajectory, write_path};
use covsim::units::LengthUnit;
use serde::Serialize;

use super::guided_flags::{GROUP, GuidedFlags};

/// The shipped model.
pub const DEFAULT_MODEL: &str = "models/covdiff";

#[derive(Debug, Args)]
#[command(mut_group(GROUP, |g| g.requires("guided")))]
pub struct PlanArgs {
    /// A mesh to plan for (needs --category).
    #[arg(long, conflicts_with_all = ["scene", "data"])]
    mesh: Option<PathBuf>,
    /// Unit of --mesh.
    #[arg(long, value_enum, default_value = "mm")]
    unit: LengthUnit,
    /// Category of --mesh (sets the normalisation scale).
    #[arg(long, value_enum)]
    category: Option<Category>,
    /// A scene whose part to plan for (with --guided its gun sets the standoff, footprint and
    /// film profile).
    #[arg(long, conflicts_with = "data")]
    scene: Option<PathBuf>,
    /// A dataset: plan every part of its test split.
    #[arg(long)]
    data: Option<PathBuf>,
    /// At most this many test parts per category (with --data).
    #[arg(long)]
    limit_per_category: Option<usize>,
    /// The model folder.
    #[arg(long, default_value = DEFAULT_MODEL)]
    model: PathBuf,
    /// DDIM steps K.
    #[arg(long, default_value_t = 100)]
    ddim_steps: usize,
    /// Seed of the initial noise (and of the point cloud of --mesh / --scene).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The authors' evaluation shortcuts, for comparison only (with --data): the ground truth's
    /// first token as the first history and its length as the stopping rule.
    #[arg(long)]
    oracle: bool,
    /// Plan with the deployable guided planner (`covdiff-guided`): N candidates per chunk,
    /// surface guidance in the DDIM steps, the bounded repair and the execution-aware score
    /// (docs/guided.md). Without it, the paper's plain policy.
    #[arg(long, value_name = "N")]
    guided: Option<usize>,
    /// Output: a path file (--mesh, --scene; format from the extension) or a folder (--data).
    #[arg(long)]
    out: PathBuf,
    // Last: the flags' help heading holds for the arguments after them.
    #[command(flatten)]
    guided_flags: GuidedFlags,
}

/// Plans `mesh` with the plain policy, or the guided planner when `guided` is given; prints
/// what the guided planner's repair did.
pub fn plan_one(policy: &Policy, mesh: &TriMesh, category: Category, options: &PlanOptions, guided: Option<&GuidedOptions>) -> anyhow::Result<(Trajectory, Option<RepairReport>)> {
    let meshes = [(mesh, category)];
    let Some(g) = guided else {
        let path = plan_meshes(policy, &meshes, options)?.pop().flatten().context("the policy produced no path")?;
        return Ok((path, None));
    };
    let planned = plan_meshes_guided(policy, &meshes, options, g)?
        .pop()
        .flatten()
        .context("the guided planner kept no path (every pose rejected)")?;
    let r = &planned.repair;
    eprintln!(
        "guided, {} candidates: the network's points {:.1} mm off the surface at the median ({:.1} % inside) before repair; {} of {} poses rejected ({} off the surface by more than {:.0} mm, {} with the gun touching the part), {} more turned up to {:.0}° to clear the gun ({:.0}° at most); kept poses moved {:.1} mm at the median, {:.1} mm at most; {} restarts on thin film ({} of the poses, {} more left out past the thin film); {} left out as repaints of film at the target; strokes smoothed: {} poses moved {:.1} mm at the median, {:.1} mm at most; {} poses added to carry strokes past the part's edges, {} turns back at an edge cut ({} poses)",
        g.candidates,
        r.raw_surface_median_mm,
        100.0 * r.raw_inside_share,
        r.rejected_off_surface + r.rejected_gun,
        r.planned_poses,
        r.rejected_off_surface,
        r.max_repair_mm,
        r.rejected_gun,
        r.reaimed_poses,
        r.max_reaim_deg,
        r.reaim_max_deg,
        r.moved_median_mm,
        r.moved_max_mm,
        r.fill_restarts,
        r.fill_planned_poses,
        r.fill_trimmed_poses,
        r.repaint_left_out,
        r.smoothed_poses,
        r.smooth_moved_median_mm,
        r.smooth_moved_max_mm,
        r.edge_leads.edge_lead_poses,
        r.edge_leads.turns_cut,
        r.edge_leads.turn_poses_cut
    );
    Ok((planned.path, Some(planned.repair)))
}

/// Loads the model; the hint to train one only where there is none (a damaged model's error
/// names its file and the problem).
fn load_policy(model: &Path) -> anyhow::Result<Policy> {
    if !model.join("config.json").is_file() {
        anyhow::bail!(
            "{}: no trained policy there (no config.json; train one with `covsim train --data DIR --out {}`)",
            model.display(),
            model.display()
        );
    }
    Ok(Policy::load(model)?)
}

pub fn run(a: &PlanArgs) -> anyhow::Result<()> {
    let options = PlanOptions {
        ddim_steps: a.ddim_steps,
        seed: a.seed,
        ..Default::default()
    };
    if let Some(data) = &a.data {
        if a.guided.is_some() {
            bail!("--guided plans a --mesh or a --scene; for a dataset's parts use a suite with a source of kind \"guided\" (docs/suites.md)");
        }
        return plan_split(a, data, &options);
    }
    if a.oracle {
        bail!("--oracle needs --data: the oracle takes the ground truth's first token and length");
    }
    let policy = load_policy(&a.model)?;
    // A scene's gun sets the guided planner's standoff, footprint and film profile, as in eval.
    let (mesh, category, gun) = match (&a.mesh, &a.scene) {
        (Some(m), _) => {
            let category = a.category.context("--mesh needs --category (its normalisation scale)")?;
            let mesh = read_mesh(
                m,
                &MeshReadOptions {
                    unit: a.unit,
                    ..Default::default()
                },
            )?;
            if let Some(w) = Normalization::scale_warning(&mesh, category) {
                eprintln!("warning: {}: {w} (read with --unit {})", m.display(), a.unit.symbol());
            }
            (mesh, category, None)
        }
        (None, Some(s)) => {
            let scene = Scene::load(s)?;
            let part = load_part(&scene)?;
            (part.mesh, part.category, Some(scene.gun.spray_gun()))
        }
        (None, None) => bail!("give --mesh, --scene or --data"),
    };
    let guided = a
        .guided
        .map(|candidates| a.guided_flags.options(candidates, GuidedOptions::default()))
        .transpose()?
        .map(|g| match &gun {
            Some(gun) => g.with_gun(gun),
            None => g,
        });
    let started = Instant::now();
    let (path, _) = plan_one(&policy, &mesh, category, &options, guided.as_ref())?;
    write_path(&path, &a.out, &PathWriteOptions::default())?;
    println!(
        "{} poses in {} strokes, K = {}, {:.1} s; wrote {}",
        path.len(),
        path.strokes().len(),
        a.ddim_steps,
        started.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// Means over one group of parts.
#[derive(Debug, Clone, Default, Serialize)]
struct GroupMetrics {
    parts: usize,
    failed: usize,
    pcd: f64,
    overlap: f64,
    area: f64,
    jerk: f64,
    expert_overlap: f64,
    expert_area: f64,
    expert_jerk: f64,
    poses: f64,
    expert_poses: f64,
    surface_median_mm: f64,
    inside_share: f64,
}

fn plan_split(a: &PlanArgs, data: &Path, options: &PlanOptions) -> anyhow::Result<()> {
    let policy = load_policy(&a.model)?;
    let parts = load_parts(
        data,
        Split::Test,
        &[],
        policy.config.points,
        policy.config.spacing,
        a.limit_per_category,
    )?;
    let shifted: Vec<(String, String)> = open_dataset(data)?
        .into_iter()
        .flat_map(|d| {
            let name = d.name.clone();
            d.geometry_shift
                .map(|s| s.shifted)
                .unwrap_or_default()
                .into_iter()
                .map(move |id| (name.clone(), id))
        })
        .collect();
    eprintln!("planning {} test parts, K = {} ...", parts.len(), options.ddim_steps);
    let started = Instant::now();
    let mut paths = Vec::with_capacity(parts.len());
    // Batches of 64 parts keep the progress visible and the memory small.
    for (k, batch) in parts.chunks(64).enumerate() {
        paths.extend(plan_parts(&policy, batch, options, a.oracle)?);
        eprintln!("  {} / {} parts, {:.0} s", (k * 64 + batch.len()).min(parts.len()), parts.len(), started.elapsed().as_secs_f64());
    }
    let plan_s = started.elapsed().as_secs_f64();
    let dirs = open_dataset(data)?;
    let mut groups: BTreeMap<(String, &'static str), GroupMetrics> = BTreeMap::new();
    for (part, path) in parts.iter().zip(&paths) {
        let cat = part.category.name().to_string();
        let group = if shifted.iter().any(|(c, id)| *c == cat && *id == part.id) {
            "shifted"
        } else {
            "in-domain"
        };
        let g = groups.entry((cat.clone(), group)).or_default();
        g.parts += 1;
        let Some(path) = path else {
            g.failed += 1;
            continue;
        };
        let dir = dirs.iter().find(|d| d.name == cat).expect("the part's category is in the dataset");
        let sample = dir.load(&part.id)?;
        let out = a.out.join("paths").join(&cat).join(format!("{}.txt", part.id));
        std::fs::create_dir_all(out.parent().expect("a parent")).with_context(|| out.display().to_string())?;
        write_path(path, &out, &PathWriteOptions::default())?;
        let norm = Normalization::of_mesh(&sample.mesh, ScaleSource::Category(part.category));
        let expert: &Trajectory = &sample.trajectory;
        let m = geometric_metrics(&sample.mesh, path, Some(expert), &norm, &GeometricOptions::default())?;
        let e = geometric_metrics(&sample.mesh, expert, None, &norm, &GeometricOptions::default())?;
        g.pcd += m.pcd.map_or(0.0, |p| p.release_1e4_mean);
        g.overlap += m.coverage.across_strokes.overlap;
        g.area += m.coverage.across_strokes.area;
        g.jerk += m.jerk.paper;
        g.poses += path.len() as f64;
        g.expert_overlap += e.coverage.across_strokes.overlap;
        g.expert_area += e.coverage.across_strokes.area;
        g.expert_jerk += e.jerk.paper;
        g.expert_poses += expert.len() as f64;
        g.surface_median_mm += m.surface.median_mm;
        g.inside_share += m.surface.inside_share;
    }
    let mut table = String::from(
        "| category | split | parts | no path | PCD (policy vs expert) | overlap cov. policy / expert | area cov. policy / expert | jerk policy / expert | poses policy / expert | surface median, mm | points inside |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for ((cat, group), g) in &mut groups {
        let n = (g.parts - g.failed).max(1) as f64;
        for v in [
            &mut g.pcd,
            &mut g.overlap,
            &mut g.area,
            &mut g.jerk,
            &mut g.expert_overlap,
            &mut g.expert_area,
            &mut g.expert_jerk,
            &mut g.poses,
            &mut g.expert_poses,
            &mut g.surface_median_mm,
            &mut g.inside_share,
        ] {
            *v /= n;
        }
        table.push_str(&format!(
            "| {cat} | {group} | {} | {} | {:.2} | {:.2} / {:.2} % | {:.2} / {:.2} % | {:.4} / {:.4} | {:.0} / {:.0} | {:.1} | {:.1} % |\n",
            g.parts,
            g.failed,
            g.pcd,
            100.0 * g.overlap,
            100.0 * g.expert_overlap,
            100.0 * g.area,
            100.0 * g.expert_area,
            g.jerk,
            g.expert_jerk,
            g.poses,
            g.expert_poses,
            g.surface_median_mm,
            100.0 * g.inside_share
        ));
    }
    let header = format!(
        "Policy `{}` ({} steps) on the test split of `{}`: K = {} DDIM steps, seed {}, {}; planning {:.0} s for {} parts.\nMetrics in normalised space (category scale), coverage with r = 0.1 across strokes, PCD ×1e4 mean form against the expert path.\n\n",
        a.model.display(),
        policy.meta.steps,
        data.display(),
        options.ddim_steps,
        options.seed,
        if a.oracle { "ORACLE (ground-truth first token and length)" } else { "own stopping rule (no ground truth)" },
        plan_s,
        parts.len()
    );
    std::fs::create_dir_all(&a.out).with_context(|| a.out.display().to_string())?;
    let md = a.out.join("summary.md");
    covsim::atomic_write::write_atomically(&md, |w| write!(w, "{header}{table}"))
        .with_context(|| md.display().to_string())?;
    let json = a.out.join("summary.json");
    let rows: Vec<_> = groups.iter().map(|((c, g), m)| (c.clone(), *g, m.clone())).collect();
    covsim::atomic_write::write_json_atomically(&json, &rows).with_context(|| json.display().to_string())?;
    println!("{header}{table}");
    Ok(())
}
