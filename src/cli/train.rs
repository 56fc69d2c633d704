//! `covsim train`: trains the diffusion policy on a dataset's training split.

use std::path::PathBuf;

use clap::Args;
use covsim::dataset::Category;
use covsim::policy::data::{Split, load_parts};
use covsim::policy::{PolicyConfig, Prediction, TrainOptions, train};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset root (`covsim dataset generate` output or the PaintNet layout).
    #[arg(long)]
    data: PathBuf,
    /// Output folder: config.json, normalizer.json, meta.json, model.safetensors (EMA),
    /// checkpoint.safetensors, train_state.json, loss.csv, loss.rrd. A run there is resumed.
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
    /// At most this many training parts per category.
    #[arg(long)]
    limit_per_category: Option<usize>,
}

pub fn run(a: &TrainArgs) -> anyhow::Result<()> {
    let categories = &a.categories;
    let config = PolicyConfig {
        points: a.points,
        unet_widths: a.unet_widths.clone(),
        prediction: a.prediction,
        use_history: !a.no_history,
        ..Default::default()
    };
    let options = TrainOptions {
        steps: a.steps,
        parts_per_batch: a.parts_per_batch,
        chunks_per_part: a.chunks_per_part,
        learning_rate: a.lr,
        seed: a.seed,
        checkpoint_every: a.checkpoint_every,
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
    let report = train(&parts, &config, &options, &a.out, |step, loss| {
        bar.set_position(step as u64);
        bar.set_message(format!("{loss:.4}"));
    })?;
    bar.finish();
    covsim::report::write_loss_rrd(
        &a.out.join("loss.rrd"),
        &covsim::policy::train::loss_history(&a.out),
    )?;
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
