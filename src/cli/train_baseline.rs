//! `covsim train-baseline`: trains a baseline regressor (Point-Wise or PaintNet-style segments)
//! on a dataset's training split.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use covsim::baseline::{RegressorConfig, RegressorTrainOptions, train_regressor};
use covsim::dataset::Category;
use covsim::policy::data::{Split, load_parts};
use indicatif::{ProgressBar, ProgressStyle};

/// Which baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BaselineKind {
    /// Poses regressed as a set, without order (λ = 1, 1024 poses).
    PointWise,
    /// PaintNet-style segments of λ = 4 poses (256 of them), ordered and stitched afterwards.
    Paintnet,
}

#[derive(Debug, Args)]
pub struct TrainBaselineArgs {
    /// Which baseline.
    #[arg(long, value_enum)]
    kind: BaselineKind,
    /// Dataset root.
    #[arg(long)]
    data: PathBuf,
    /// Output folder: config.json, meta.json, model.safetensors, loss.csv.
    #[arg(long)]
    out: PathBuf,
    /// Categories to train on [default: all, one joint model].
    #[arg(long, value_delimiter = ',', value_enum)]
    categories: Vec<Category>,
    /// Optimiser steps.
    #[arg(long, default_value_t = RegressorTrainOptions::default().steps)]
    steps: usize,
    /// Parts per batch.
    #[arg(long, default_value_t = RegressorTrainOptions::default().parts_per_batch)]
    parts_per_batch: usize,
    /// Learning rate.
    #[arg(long, default_value_t = RegressorTrainOptions::default().learning_rate)]
    lr: f64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// At most this many training parts per category.
    #[arg(long)]
    limit_per_category: Option<usize>,
}

pub fn run(a: &TrainBaselineArgs) -> anyhow::Result<()> {
    let categories = &a.categories;
    let config = match a.kind {
        BaselineKind::PointWise => RegressorConfig::point_wise(),
        BaselineKind::Paintnet => RegressorConfig::paintnet(),
    };
    let options = RegressorTrainOptions {
        steps: a.steps,
        parts_per_batch: a.parts_per_batch,
        learning_rate: a.lr,
        seed: a.seed,
    };
    let parts = load_parts(&a.data, Split::Train, categories, config.points, config.spacing, a.limit_per_category)?;
    eprintln!(
        "training {:?} on {} parts: {} segments of {} poses, batch {}, {} steps",
        a.kind,
        parts.len(),
        config.segments,
        config.poses_per_segment,
        options.parts_per_batch,
        options.steps
    );
    let bar = ProgressBar::new(options.steps as u64).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps, loss {msg} [{elapsed} < {eta}]").expect("a valid template"),
    );
    let meta = train_regressor(&parts, &config, &options, &a.out, |step, loss| {
        bar.set_position(step as u64);
        bar.set_message(format!("{loss:.4}"));
    })?;
    bar.finish();
    println!(
        "{} steps; loss {:.4} → {:.4} (means of the first and last 50); {:.0} s; wrote {}",
        options.steps,
        meta.loss_first_last.0,
        meta.loss_first_last.1,
        meta.wall_s,
        a.out.display()
    );
    Ok(())
}
