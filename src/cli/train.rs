//! `covsim train`: trains the diffusion policy on a dataset's training split.

use std::path::PathBuf;

use clap::Args;
use covsim::dataset::Category;
use covsim::policy::data::{PartWeights, Split, load_parts};
use covsim::policy::validation::{CurvePoint, ValidationSet, append_curve, process_cpu_s, read_curve, validate};
use covsim::policy::{PolicyConfig, Prediction, TrainOptions, train_with_checkpoints};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset root (`covsim dataset generate` output or the PaintNet layout).
    #[arg(long)]
    data: PathBuf,
    /// Output folder: config.json, normalizer.json, meta.json, model.safetensors (EMA),
    /// checkpoint.safetensors, train_state.json, loss.csv, loss.rrd (with the validation curve),
    /// validation.csv/.jsonl/.png and best/ (with --validate), steps/ (with --keep-checkpoints).
    /// A run there is resumed.
    #[arg(long)]
    out: PathBuf,
    /// Categories to train on [default: all, one joint model].
    #[arg(long, value_delimiter = ',', value_enum)]
    categories: Vec<Category>,
    /// Optimiser steps in all.
    #[arg(long, default_value_t = TrainOptions::default().steps)]
    steps: usize,
    /// Parts per batch.
    #[arg(long, default_value_t = TrainOptions::default().parts_per_batch)]
    parts_per_batch: usize,
    /// Chunks per part (batch = parts × chunks).
    #[arg(long, default_value_t = TrainOptions::default().chunks_per_part)]
    chunks_per_part: usize,
    /// Learning rate.
    #[arg(long, default_value_t = TrainOptions::default().learning_rate)]
    lr: f64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Steps between checkpoints.
    #[arg(long, default_value_t = TrainOptions::default().checkpoint_every)]
    checkpoint_every: usize,
    /// What the network predicts.
    #[arg(long, value_enum, default_value = "epsilon")]
    prediction: Prediction,
    /// Input points per cloud.
    #[arg(long, default_value_t = PolicyConfig::default().points)]
    points: usize,
    /// U-Net widths, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = PolicyConfig::default().unet_widths)]
    unet_widths: Vec<usize>,
    /// Train without the history condition (the "no traj" ablation).
    #[arg(long)]
    no_history: bool,
    /// Width of the global geometry embedding.
    #[arg(long, default_value_t = PolicyConfig::default().geometry_dim)]
    geometry_dim: usize,
    /// Cloud points nearest the last generated pose that a local PointNet encodes for every
    /// chunk (0: none, the paper's design).
    #[arg(long, default_value_t = 0)]
    local_points: usize,
    /// Standard deviation of Gaussian noise on the history tokens in training (min-max mapped
    /// units, tokens span [-1, 1]; 0: none).
    #[arg(long, default_value_t = 0.0)]
    history_noise: f64,
    /// Share of the chunks whose diffusion step is drawn from the lowest --low-steps (0: all
    /// steps alike, the paper): weight on the last denoising steps, which set how close to the
    /// surface a pose ends.
    #[arg(long, default_value_t = 0.0)]
    low_step_share: f64,
    /// The lowest diffusion steps --low-step-share draws from.
    #[arg(long, default_value_t = 10)]
    low_steps: usize,
    /// Chunk positions relative to the last generated pose instead of absolute.
    #[arg(long)]
    relative_tokens: bool,
    /// The U-Net also reads, for every pose it denoises, the offset to the part's nearest
    /// surface point and that point's normal (planning then needs the part's mesh). May be added
    /// to an --init model that lacks it: the new inputs start at zero weight.
    #[arg(long)]
    surface_features: bool,
    /// A 1×1 convolution from the U-Net's input straight to its output (per-pose corrections
    /// at full resolution). May be added to an --init model that lacks it.
    #[arg(long)]
    direct_path: bool,
    /// Across the surface the network outputs a correction to the nearest surface point's
    /// position (held by a noise-dependent skip where the noisy pose is near the surface)
    /// instead of the clean pose outright. Needs --surface-features and --prediction sample; a
    /// model is trained with it from the start (an --init model without it cannot take it on).
    #[arg(long)]
    surface_anchor: bool,
    /// Learning-rate multiplier of the direct path, so that one added to an --init model at zero
    /// weight catches up with the trained network.
    #[arg(long, default_value_t = 1.0)]
    direct_lr_scale: f64,
    /// Weight of the surface term: each predicted pose's squared distance to the part's mesh
    /// (min-max mapped units, × the chunk's ᾱ) added to the loss (0: none, the paper). Needs
    /// --prediction sample and the parts' meshes.
    #[arg(long, default_value_t = 0.0)]
    surface_loss: f64,
    /// How often a category's parts are drawn into batches relative to the others, as
    /// CATEGORY=WEIGHT, comma-separated (e.g. `windows=2`; a category not named keeps 1).
    #[arg(long, value_delimiter = ',', value_parser = parse_category_weight)]
    category_weight: Vec<(Category, f64)>,
    /// At most this many training parts per category.
    #[arg(long)]
    limit_per_category: Option<usize>,
    /// A validation dataset (e.g. `covsim dataset generate --out data/validation --per-category 8
    /// --seed 1`): planned at every checkpoint, the curve written to validation.jsonl and
    /// validation.csv in --out against training CPU time.
    #[arg(long)]
    validate: Option<PathBuf>,
    /// DDIM steps of the validation plans.
    #[arg(long, default_value_t = 10)]
    validate_ddim_steps: usize,
    /// Also keep every checkpoint's EMA model in --out/steps/NNNNNN/ (a model folder each, about
    /// 6 MB), to judge checkpoints afterwards on what the validation curve does not measure,
    /// e.g. a suite that executes each one's paths.
    #[arg(long)]
    keep_checkpoints: bool,
    /// Warm start from a model folder (e.g. `models/covdiff`): its EMA weights and token
    /// normaliser instead of seeded initial weights. Its network config must match the run's,
    /// but for --surface-features, which may be added.
    #[arg(long)]
    init: Option<PathBuf>,
}

pub fn run(a: &TrainArgs) -> anyhow::Result<()> {
    let categories = &a.categories;
    let config = PolicyConfig {
        points: a.points,
        unet_widths: a.unet_widths.clone(),
        prediction: a.prediction,
        use_history: !a.no_history,
        geometry_dim: a.geometry_dim,
        local_points: a.local_points,
        relative_tokens: a.relative_tokens,
        surface_features: a.surface_features,
        direct_path: a.direct_path,
        surface_anchor: a.surface_anchor,
        ..Default::default()
    };
    config.validate().map_err(|e| anyhow::anyhow!("covsim train: {e}"))?;
    if !(a.history_noise.is_finite() && a.history_noise >= 0.0) {
        anyhow::bail!("covsim train: --history-noise {} must be a standard deviation ≥ 0", a.history_noise);
    }
    if !(a.direct_lr_scale.is_finite() && a.direct_lr_scale > 0.0) {
        anyhow::bail!("covsim train: --direct-lr-scale {} must be positive", a.direct_lr_scale);
    }
    if !(a.surface_loss.is_finite() && a.surface_loss >= 0.0) {
        anyhow::bail!("covsim train: --surface-loss {} must be a weight ≥ 0", a.surface_loss);
    }
    if !(0.0..=1.0).contains(&a.low_step_share) || a.low_steps == 0 {
        anyhow::bail!("covsim train: --low-step-share {} must lie in [0, 1] and --low-steps {} be at least 1", a.low_step_share, a.low_steps);
    }
    let options = TrainOptions {
        steps: a.steps,
        parts_per_batch: a.parts_per_batch,
        chunks_per_part: a.chunks_per_part,
        learning_rate: a.lr,
        seed: a.seed,
        checkpoint_every: a.checkpoint_every,
        history_noise: a.history_noise,
        init: a.init.clone(),
        low_step_share: a.low_step_share,
        low_steps: a.low_steps,
        direct_lr_scale: a.direct_lr_scale,
        surface_loss: a.surface_loss,
        category_weights: category_weights(&a.category_weight)?,
        ..Default::default()
    };
    let parts = load_parts(
        &a.data,
        Split::Train,
        categories,
        config.points,
        config.spacing,
        a.limit_per_category,
    )?;
    if !parts.iter().any(|p| PartWeights::weight_of(p.category, &options.category_weights) > 0.0) {
        anyhow::bail!("covsim train: --category-weight leaves no part of {} with a weight above 0", a.data.display());
    }
    eprintln!(
        "training on {} parts, batch {} × {} chunks of {} tokens, {} steps",
        parts.len(),
        options.parts_per_batch,
        options.chunks_per_part,
        config.chunk_tokens,
        options.steps
    );
    let bar = ProgressBar::new(options.steps as u64).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps, loss {msg} [{elapsed} < {eta}]")
            .expect("a valid template"),
    );
    // A model of some categories is validated on those.
    let validation = a
        .validate
        .as_deref()
        .map(ValidationSet::load)
        .transpose()?
        .map(|set| if categories.is_empty() { set } else { set.of_categories(categories) });
    if let (Some(set), Some(dir)) = (&validation, &a.validate)
        && set.parts.is_empty()
    {
        anyhow::bail!("covsim train: {} has no validation parts of the categories trained on", dir.display());
    }
    // Training CPU: this process's, less the validation's, on top of the curve's last point
    // (or, for a run resumed without a curve, its earlier wall time at this run's CPU/wall ratio).
    let resumed_wall_s = covsim::policy::train::loss_history(&a.out).last().map_or(0.0, |p| p.wall_s);
    let mut prior_cpu_s = read_curve(&a.out).last().map(|p| p.cpu_s);
    let (cpu_at_start, wall_at_start) = (process_cpu_s().unwrap_or(0.0), std::time::Instant::now());
    let mut validation_cpu_s = 0.0;
    let on_checkpoint = |step: usize, wall_s: f64| -> Result<(), covsim::policy::PolicyError> {
        if a.keep_checkpoints {
            copy_model_files(&a.out, &a.out.join("steps").join(format!("{step:06}")))?;
        }
        let Some(set) = &validation else { return Ok(()) };
        let before = process_cpu_s().unwrap_or(0.0);
        let train_cpu = before - cpu_at_start - validation_cpu_s;
        // Estimated once, at the first checkpoint, and kept, so that the curve stays monotone.
        let prior = *prior_cpu_s.get_or_insert_with(|| {
            resumed_wall_s * train_cpu / wall_at_start.elapsed().as_secs_f64().max(1e-9)
        });
        let policy = covsim::policy::Policy::load(&a.out)?;
        let categories = validate(&policy, set, a.validate_ddim_steps, None)?;
        let history = covsim::policy::train::loss_history(&a.out);
        let recent = &history[history.len().saturating_sub(100)..];
        let point = CurvePoint {
            step,
            cpu_s: prior + train_cpu,
            wall_s,
            loss: recent.iter().map(|p| p.loss).sum::<f64>() / recent.len().max(1) as f64,
            categories,
        };
        append_curve(&a.out, &point)?;
        keep_if_best(&a.out, &point)?;
        write_curve_png(&a.out).map_err(|e| covsim::policy::PolicyError::File {
            path: a.out.join("validation.png"),
            message: e.to_string(),
        })?;
        validation_cpu_s += process_cpu_s().unwrap_or(0.0) - before;
        let mean = point.categories.iter().map(|c| c.overlap_coverage).sum::<f64>() / point.categories.len().max(1) as f64;
        bar.println(format!(
            "step {step}: validation overlap coverage {:.2} % (mean of categories; {}), {:.2} CPU-h",
            100.0 * mean,
            point.categories.iter().map(|c| format!("{} {:.1} %", c.category, 100.0 * c.overlap_coverage)).collect::<Vec<_>>().join(", "),
            point.cpu_s / 3600.0
        ));
        Ok(())
    };
    let report = train_with_checkpoints(
        &parts,
        &config,
        &options,
        &a.out,
        |step, loss| {
            bar.set_position(step as u64);
            bar.set_message(format!("{loss:.4}"));
        },
        on_checkpoint,
    )?;
    bar.finish();
    covsim::report::write_loss_rrd(
        &a.out.join("loss.rrd"),
        &covsim::policy::train::loss_history(&a.out),
        &read_curve(&a.out),
    )?;
    write_curve_png(&a.out)?;
    println!(
        "{} steps ({} now, {:.2} steps/s); loss {:.4} → {:.4} (means of the first and last 50); {:.0} s in all; wrote {}",
        report.steps,
        report.steps_this_run,
        report.steps_per_s,
        report.first_loss,
        report.last_loss,
        report.wall_s,
        a.out.display()
    );
    Ok(())
}

/// One `--category-weight` item: CATEGORY=WEIGHT, a finite weight ≥ 0.
fn parse_category_weight(item: &str) -> Result<(Category, f64), String> {
    let (name, weight) = item.split_once('=').ok_or_else(|| format!("'{item}' is not CATEGORY=WEIGHT (e.g. windows=2)"))?;
    let category = Category::from_name(&name.trim().to_lowercase()).ok_or_else(|| {
        let names: Vec<&str> = Category::ALL.iter().map(|c| c.name()).collect();
        format!("'{name}' is not a category ({})", names.join(", "))
    })?;
    let weight: f64 = weight.trim().parse().map_err(|_| format!("'{weight}' is not a number"))?;
    if !(weight.is_finite() && weight >= 0.0) {
        return Err(format!("the weight {weight} of {name} must be finite and ≥ 0"));
    }
    Ok((category, weight))
}

/// The `--category-weight` items in one form whatever their order: by category, weights of 1
/// (the default) dropped, so that a run resumes with the same items given otherwise; a category
/// named twice is an error.
fn category_weights(items: &[(Category, f64)]) -> anyhow::Result<Vec<(Category, f64)>> {
    let mut weights = items.to_vec();
    weights.sort_by_key(|&(c, _)| c);
    if let Some(w) = weights.windows(2).find(|w| w[0].0 == w[1].0) {
        anyhow::bail!("covsim train: --category-weight names {} twice", w[0].0.name());
    }
    weights.retain(|&(_, w)| w != 1.0);
    Ok(weights)
}

/// The curve's score of a checkpoint: its overlap coverage, the mean of the categories.
fn score(point: &CurvePoint) -> f64 {
    point.categories.iter().map(|c| c.overlap_coverage).sum::<f64>() / point.categories.len().max(1) as f64
}

/// validation.png of the model folder `out` from its curve, the best checkpoint marked; nothing
/// without a curve.
fn write_curve_png(out: &std::path::Path) -> Result<(), covsim::report::PngError> {
    let curve = read_curve(out);
    if curve.is_empty() {
        return Ok(());
    }
    let best: Option<CurvePoint> =
        std::fs::read_to_string(out.join("best/validation.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    let title = format!("validation curve of {} (K = 10, own stopping rule)", out.display());
    covsim::report::curve_png::write_validation_png(&out.join("validation.png"), &curve, best.map(|b| b.step), &title)
}

/// Copies the model files of `out` to `out/best/` when `point` scores at least as well as the
/// checkpoint kept there (or none is): the checkpoint to ship, since each checkpoint overwrites
/// the model.
fn keep_if_best(out: &std::path::Path, point: &CurvePoint) -> Result<(), covsim::policy::PolicyError> {
    let best = out.join("best");
    let kept: Option<CurvePoint> = std::fs::read_to_string(best.join("validation.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    if kept.is_some_and(|k| k.step < point.step && score(point) < score(&k)) {
        return Ok(());
    }
    // The label first: a run killed while copying leaves files without a score, replaced by
    // the next checkpoint, never files under an older checkpoint's score.
    let label = best.join("validation.json");
    if label.exists() {
        std::fs::remove_file(&label).map_err(|e| io_error(&label, e))?;
    }
    copy_model_files(out, &best)?;
    covsim::atomic_write::write_json_atomically(&label, point).map_err(|e| io_error(&best, e))
}

/// Copies the model files of the run folder `out` (its last checkpoint's EMA model) into `to`,
/// each file through a temporary name.
fn copy_model_files(out: &std::path::Path, to: &std::path::Path) -> Result<(), covsim::policy::PolicyError> {
    std::fs::create_dir_all(to).map_err(|e| io_error(to, e))?;
    for f in ["config.json", "normalizer.json", "meta.json", "model.safetensors", "loss.csv"] {
        let (from, dest) = (out.join(f), to.join(f));
        let tmp = to.join(format!(".{f}.tmp"));
        std::fs::copy(&from, &tmp).and_then(|_| std::fs::rename(&tmp, &dest)).map_err(|e| io_error(&dest, e))?;
    }
    Ok(())
}

fn io_error(path: &std::path::Path, e: std::io::Error) -> covsim::policy::PolicyError {
    covsim::policy::PolicyError::File {
        path: path.into(),
        message: e.to_string(),
    }
}

