//! `covsim suite` and `covsim suite-merge`: regression suites over parts × path sources × seeds.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use covsim::suite::{Shard, SuiteConfig, SuiteOutcome, compare, merge_shards, missing_cases, read_aggregates, run_suite};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, Args)]
pub struct SuiteArgs {
    /// Suite file (TOML; see docs/suites.md).
    #[arg(long)]
    config: PathBuf,
    /// Output folder: cases.jsonl (a row per finished case; a rerun resumes from it), cases.csv,
    /// aggregate.json, aggregate.csv, summary.md, summary.png.
    #[arg(long)]
    out: PathBuf,
    /// Run only shard i of n (0-based), e.g. `--shard $SLURM_ARRAY_TASK_ID/8`; merge the shard
    /// folders with `covsim suite-merge`.
    #[arg(long)]
    shard: Option<Shard>,
    /// Compare the aggregates with this file (an aggregate.json) and exit 1 if anything regressed
    /// beyond the suite's tolerances.
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// Cases run at once [default: the number of cores].
    #[arg(long)]
    jobs: Option<usize>,
}

#[derive(Debug, Args)]
pub struct SuiteMergeArgs {
    /// The suite file every shard ran.
    #[arg(long)]
    config: PathBuf,
    /// Output folder of the merged suite.
    #[arg(long)]
    out: PathBuf,
    /// Compare the merged aggregates with this file and exit 1 on a regression.
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// The shard folders.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
}

fn load(config: &Path) -> anyhow::Result<(SuiteConfig, PathBuf)> {
    let suite = SuiteConfig::load(config)?;
    let base = config.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    Ok((suite, base))
}

/// Prints where the outputs are and compares with the baseline; an error if anything regressed.
fn finish(config: &SuiteConfig, out: &Path, outcome: &SuiteOutcome, baseline: Option<&Baseline>) -> anyhow::Result<()> {
    let failed = outcome.rows.iter().filter(|r| r.error.is_some()).count();
    println!(
        "{} cases ({} run now, {} resumed, {} failed); wrote {} and summary.png",
        outcome.rows.len(),
        outcome.ran,
        outcome.resumed,
        failed,
        out.join("summary.md").display()
    );
    let Some((file, base)) = baseline else { return Ok(()) };
    let comparison = compare(config, base, &outcome.aggregates);
    print!("{}", comparison.report());
    if comparison.regressed() {
        bail!("regressed against the baseline {}", file.display());
    }
    Ok(())
}

/// A `--baseline` file and its aggregates, read before the suite runs.
type Baseline = (PathBuf, Vec<covsim::suite::AggregateRow>);

/// Reads `--baseline` up front, so that a bad file fails before any case runs.
fn read_baseline(file: Option<&Path>) -> anyhow::Result<Option<Baseline>> {
    file.map(|f| Ok((f.to_path_buf(), read_aggregates(f)?))).transpose()
}

pub fn run(a: &SuiteArgs) -> anyhow::Result<()> {
    let (config, base) = load(&a.config)?;
    let baseline = read_baseline(a.baseline.as_deref())?;
    let total = covsim::suite::shard_cases(config.cases(&base)?, a.shard).len();
    eprintln!("{}: {total} cases{}", a.config.display(), a.shard.map_or(String::new(), |s| format!(" (shard {}/{})", s.index, s.count)));
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} cases [{elapsed} < {eta}] {msg}").expect("a valid template"),
    );
    let started = Instant::now();
    let progress = |done: usize, total: usize, row: &covsim::suite::CaseRecord| {
        bar.set_position(done as u64);
        bar.set_message(row.key.clone());
        if bar.is_hidden() {
            let status = row.error.as_deref().map_or("ok".to_string(), |e| format!("FAILED: {e}"));
            eprintln!("[{done}/{total}, {:.0} s] {} {status}", started.elapsed().as_secs_f64(), row.key);
        }
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(a.jobs.unwrap_or(0)).build().context("thread pool")?;
    let outcome = pool.install(|| run_suite(&config, &base, &a.out, a.shard, progress))?;
    bar.finish_and_clear();
    finish(&config, &a.out, &outcome, baseline.as_ref())
}

pub fn run_merge(a: &SuiteMergeArgs) -> anyhow::Result<()> {
    let (config, base) = load(&a.config)?;
    let baseline = read_baseline(a.baseline.as_deref())?;
    let outcome = merge_shards(&config, &base, &a.shards, &a.out)?;
    let missing = missing_cases(&config, &base, &outcome.rows)?;
    if !missing.is_empty() {
        eprintln!("warning: {} cases have no row in any shard, e.g. {}", missing.len(), missing[0]);
    }
    finish(&config, &a.out, &outcome, baseline.as_ref())
}
