//! `covsim validate`: a model's figures on a validation dataset, as `train --validate` logs them
//! at every checkpoint; with `--guided N`, the deployable guided planner with N candidates (docs/guided.md).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use covsim::policy::validation::{ValidationSet, validate};
use covsim::policy::{GuidedOptions, Policy};

use super::guided_flags::{GROUP, GuidedFlags};

#[derive(Debug, Args)]
#[command(mut_group(GROUP, |g| g.requires("guided")))]
pub struct ValidateArgs {
    /// Model folder.
    #[arg(long, default_value = super::plan::DEFAULT_MODEL)]
    model: PathBuf,
    /// Validation dataset (e.g. `covsim dataset generate --out data/validation --per-category 8 --seed 1`).
    #[arg(long)]
    data: PathBuf,
    /// DDIM steps K.
    #[arg(long, default_value_t = 10)]
    ddim_steps: usize,
    /// Plan with the deployable guided planner, this many candidates per chunk.
    #[arg(long)]
    guided: Option<usize>,
    /// With --guided: end the path after this many chunks in a row that add under --min-gain.
    #[arg(long, default_value_t = GuidedOptions::default().stall_chunks, requires = "guided")]
    stall_chunks: usize,
    /// With --guided: the share of the area a chunk must add to count as growth.
    #[arg(long, default_value_t = GuidedOptions::default().min_gain, requires = "guided")]
    min_gain: f64,
    /// With --guided: weight of the mean distance off the surface (normalised units) against
    /// the share of area newly covered.
    #[arg(long, default_value_t = GuidedOptions::default().surface_weight, requires = "guided")]
    surface_weight: f64,
    /// Also write the figures as JSON here.
    #[arg(long)]
    out: Option<PathBuf>,
    // Last: the flags' help heading holds for the arguments after them.
    #[command(flatten)]
    guided_flags: GuidedFlags,
}

pub fn run(a: &ValidateArgs) -> anyhow::Result<()> {
    // The flags are checked before the model and the dataset are read.
    let guided = a
        .guided
        .map(|candidates| {
            let base = GuidedOptions { stall_chunks: a.stall_chunks, min_gain: a.min_gain, surface_weight: a.surface_weight, ..Default::default() };
            a.guided_flags.options(candidates, base)
        })
        .transpose()?;
    let policy = Policy::load(&a.model)?;
    // A model of some categories is validated on those, as its training curve was.
    let categories: Vec<covsim::dataset::Category> =
        policy.meta.categories.iter().filter_map(|c| covsim::dataset::Category::from_name(c)).collect();
    let set = ValidationSet::load(&a.data)?.of_categories(&categories);
    if set.parts.is_empty() {
        anyhow::bail!("covsim validate: {} has no parts of the model's categories ({})", a.data.display(), policy.meta.categories.join(", "));
    }
    let started = Instant::now();
    let rows = validate(&policy, &set, a.ddim_steps, guided.as_ref())?;
    println!("| category | parts | no path | overlap coverage | PCD | jerk | surface median, mm | points inside |");
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {:.2} % | {:.2} | {:.4} | {:.1} | {:.1} % |",
            r.category,
            r.parts,
            r.failed,
            100.0 * r.overlap_coverage,
            r.pcd,
            r.jerk,
            r.surface_median_mm,
            100.0 * r.inside_share
        );
    }
    println!(
        "{} parts, K = {}, {}; {:.1} s",
        set.parts.len(),
        a.ddim_steps,
        a.guided.map_or("plain policy".to_string(), |c| format!("guided, {c} candidates")),
        started.elapsed().as_secs_f64()
    );
    if let Some(out) = &a.out {
        covsim::atomic_write::write_json_atomically(out, &rows)?;
    }
    Ok(())
}
