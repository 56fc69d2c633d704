//! `covsim dataset`: generate the benchmark, summarise a dataset, check its demonstrations.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};
use covsim::atomic_write::write_atomically;
use covsim::dataset::Category;
use covsim::dataset::generate::{GenerateOptions, generate_dataset};
use covsim::dataset::layout::open_dataset;
use covsim::dataset::quality::{CategoryQuality, SampleQuality, aggregate, sample_quality};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Generate procedural parts with expert demonstrations in the PaintNet layout.
    Generate(GenerateArgs),
    /// Summarise a dataset folder (covsim's or a real PaintNet one).
    Info(InfoArgs),
    /// Measure every demonstration: coverage, jerk, poses, strokes, deposit points inside parts.
    Check(CheckArgs),
}

#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Output folder (created; existing samples with the same ids are replaced).
    #[arg(long)]
    out: PathBuf,
    /// Parts per category.
    #[arg(long, default_value_t = 100)]
    per_category: usize,
    /// Categories to generate [default: all four].
    #[arg(long, value_enum, value_delimiter = ',')]
    categories: Vec<Category>,
    /// Seed of every random choice; the same seed gives byte-identical files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// Dataset folder.
    dir: PathBuf,
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Dataset folder.
    dir: PathBuf,
    /// Spray radius for coverage, normalised.
    #[arg(long, default_value_t = 0.1, value_parser = super::positive_f64)]
    radius: f64,
    /// Write the per-category table as Markdown here (atomically).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write every sample's figures as JSON lines here (atomically).
    #[arg(long)]
    samples_out: Option<PathBuf>,
}

fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({elapsed}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

pub fn run(cmd: &DatasetCommand) -> anyhow::Result<()> {
    match cmd {
        DatasetCommand::Generate(a) => generate(a),
        DatasetCommand::Info(a) => info(a),
        DatasetCommand::Check(a) => check(a),
    }
}

fn generate(a: &GenerateArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.per_category >= 1, "--per-category must be at least 1");
    let options = GenerateOptions {
        per_category: a.per_category,
        categories: if a.categories.is_empty() {
            Category::ALL.to_vec()
        } else {
            a.categories.clone()
        },
        seed: a.seed,
        ..Default::default()
    };
    let bar = progress_bar(
        (options.per_category * options.categories.len()) as u64,
        "generating",
    );
    let start = Instant::now();
    let summary = generate_dataset(&a.out, &options, Some(&bar))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    println!(
        "wrote {} in {:.1} s ({} threads)",
        a.out.display(),
        secs,
        rayon::current_num_threads()
    );
    println!(
        "{:<11} {:>6} {:>6} {:>6} {:>8}",
        "category", "parts", "train", "test", "shifted"
    );
    for s in &summary {
        println!(
            "{:<11} {:>6} {:>6} {:>6} {:>8}",
            s.category.name(),
            s.parts,
            s.train,
            s.test,
            s.shifted
        );
    }
    Ok(())
}

fn info(a: &InfoArgs) -> anyhow::Result<()> {
    let categories = open_dataset(&a.dir)?;
    println!("dataset {}", a.dir.display());
    println!(
        "{:<11} {:>6} {:>6} {:>8} {:>10} {:>10} {:>8} {:>8} {:>10} {:>10} {:>14}",
        "category",
        "train",
        "test",
        "shifted",
        "poses",
        "poses max",
        "strokes",
        "max",
        "length m",
        "scale mm",
        "mahal in/shift"
    );
    for c in &categories {
        let ids: Vec<&String> = c.ids().collect();
        let stats: Vec<(usize, usize, f64)> = ids
            .par_iter()
            .map(|id| {
                let t = covsim::trajectory::read_path(&c.trajectory_path(id), None)?;
                Ok((
                    t.len(),
                    t.strokes().len(),
                    t.length(covsim::trajectory::StrokeJoin::WithinStrokes),
                ))
            })
            .collect::<anyhow::Result<_>>()?;
        let n = stats.len().max(1) as f64;
        let scale = Category::from_name(&c.name)
            .map_or("n/a".to_string(), |k| format!("{:.3}", k.scale_mm()));
        // Mean Mahalanobis distance of the in-domain and the shifted test parts.
        let distances = c.geometry_shift.as_ref().map_or("n/a".to_string(), |s| {
            let mean_of = |ids: &[String]| {
                let d: Vec<f64> = s
                    .test_ids
                    .iter()
                    .zip(&s.mahalanobis)
                    .filter(|(i, _)| ids.contains(i))
                    .map(|(_, d)| *d)
                    .collect();
                d.iter().sum::<f64>() / d.len().max(1) as f64
            };
            format!("{:.2}/{:.2}", mean_of(&s.in_domain), mean_of(&s.shifted))
        });
        println!(
            "{:<11} {:>6} {:>6} {:>8} {:>10.1} {:>10} {:>8.1} {:>8} {:>10.2} {:>10} {:>14}",
            c.name,
            c.train.len(),
            c.test.len(),
            c.geometry_shift
                .as_ref()
                .map_or("n/a".to_string(), |s| s.shifted.len().to_string()),
            stats.iter().map(|s| s.0 as f64).sum::<f64>() / n,
            stats.iter().map(|s| s.0).max().unwrap_or(0),
            stats.iter().map(|s| s.1 as f64).sum::<f64>() / n,
            stats.iter().map(|s| s.1).max().unwrap_or(0),
            stats.iter().map(|s| s.2).sum::<f64>() / n,
            scale,
            distances,
        );
    }
    Ok(())
}

fn check(a: &CheckArgs) -> anyhow::Result<()> {
    let categories = open_dataset(&a.dir)?;
    let total: usize = categories.iter().map(|c| c.ids().count()).sum();
    // Empty splits would make a table of 0 parts with infinite minima: refuse them by name.
    let empty: Vec<&str> = categories.iter().filter(|c| c.ids().next().is_none()).map(|c| c.name.as_str()).collect();
    if !empty.is_empty() {
        anyhow::bail!(
            "{}: no samples listed in the train and test splits of {}",
            a.dir.display(),
            empty.join(", ")
        );
    }
    let bar = progress_bar(total as u64, "checking");
    let mut per_sample: Vec<SampleQuality> = Vec::new();
    let mut table: Vec<CategoryQuality> = Vec::new();
    for c in &categories {
        let ids: Vec<&String> = c.ids().collect();
        let samples = ids
            .par_iter()
            .map(|id| {
                let q = sample_quality(c, id, a.radius);
                bar.inc(1);
                q
            })
            .collect::<Result<Vec<_>, _>>()?;
        table.push(aggregate(&c.name, &samples));
        per_sample.extend(samples);
    }
    bar.finish_and_clear();
    let md = quality_markdown(&a.dir.display().to_string(), a.radius, &table);
    print!("{md}");
    if let Some(out) = &a.out {
        write_atomically(out, |w| w.write_all(md.as_bytes()))
            .with_context(|| out.display().to_string())?;
    }
    if let Some(out) = &a.samples_out {
        write_atomically(out, |w| {
            for s in &per_sample {
                writeln!(w, "{}", serde_json::to_string(s).expect("serialisable"))?;
            }
            Ok(())
        })
        .with_context(|| out.display().to_string())?;
    }
    Ok(())
}

fn quality_markdown(dir: &str, radius: f64, table: &[CategoryQuality]) -> String {
    let mut s = format!(
        "Demonstration quality of `{dir}` (`covsim dataset check`, spray radius {radius} normalised, category scales; \
         coverage with segments across strokes, the paper's protocol, unless marked within)\n\n"
    );
    s += "| category | parts | overlap mean | overlap min | area mean | area min | overlap within mean | jerk (paper) | jerk within strokes | poses mean | poses max | strokes mean | strokes max | parts with deposit points inside |\n";
    s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for q in table {
        s += &format!(
            "| {} | {} | {:.2} % | {:.2} % | {:.2} % | {:.2} % | {:.2} % | {:.4} | {:.2e} | {:.0} | {} | {:.1} | {} | {} |\n",
            q.category,
            q.parts,
            100.0 * q.overlap_mean,
            100.0 * q.overlap_min,
            100.0 * q.area_mean,
            100.0 * q.area_min,
            100.0 * q.overlap_within_mean,
            q.jerk_mean,
            q.jerk_within_mean,
            q.poses_mean,
            q.poses_max,
            q.strokes_mean,
            q.strokes_max,
            q.parts_with_inside_points
        );
    }
    s
}
