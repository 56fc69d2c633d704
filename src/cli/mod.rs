//! Command-line interface: clap definitions and one module per subcommand.

mod bench;
mod compare_runs;
mod dataset;
mod eval;
mod execute;
mod guided_flags;
mod metrics;
mod paper_tables;
mod path;
mod plan;
mod scene;
mod suite;
mod train;
mod train_baseline;
mod validate;
mod view;

use clap::{Parser, Subcommand};

/// A `--strict` run whose verdict is FAIL: `main` exits with code 3 for it.
#[derive(Debug, thiserror::Error)]
#[error("verdict FAIL (--strict): {reasons}")]
pub struct VerdictFailed {
    /// The reasons, joined.
    pub reasons: String,
}

/// Prints a verdict; with `strict`, a FAIL becomes [`VerdictFailed`].
pub(crate) fn conclude(verdict: &covsim::sim::Verdict, strict: bool) -> anyhow::Result<()> {
    if verdict.pass {
        println!("verdict: PASS");
        return Ok(());
    }
    println!("verdict: FAIL");
    for r in &verdict.reasons {
        println!("  - {r}");
    }
    if strict {
        return Err(VerdictFailed {
            reasons: verdict.reasons.join("; "),
        }
        .into());
    }
    Ok(())
}

/// covsim plans spray-painting coverage paths and checks them.
#[derive(Debug, Parser)]
#[command(name = "covsim", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The paper's geometric metrics of a path on a part: PCD, coverage, jerk, length.
    Metrics(metrics::MetricsArgs),
    /// Trajectory files: convert between formats, resample.
    #[command(subcommand)]
    Path(path::PathCommand),
    /// Benchmark datasets: generate, summarise, check demonstrations.
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Scene files: print a documented default.
    #[command(subcommand)]
    Scene(scene::SceneCommand),
    /// Evaluate a path on a scene: execution, paint deposition, geometric beside
    /// execution-aware metrics; writes metrics.json, report.md, eval.rrd, thickness.png.
    Eval(eval::EvalArgs),
    /// Plan paths with the trained diffusion policy: a mesh, a scene's part, or a test split.
    Plan(plan::PlanArgs),
    /// Train the diffusion policy on a dataset.
    Train(train::TrainArgs),
    /// Train a baseline: Point-Wise pose regression or PaintNet-style segments.
    TrainBaseline(train_baseline::TrainBaselineArgs),
    /// A model on a validation dataset (the validation curve's figures), plain or guided.
    Validate(validate::ValidateArgs),
    /// Training runs side by side on their validation curves at an equal budget (CPU-hours and
    /// steps): runs.md, runs.json, runs.png.
    CompareRuns(compare_runs::CompareRunsArgs),
    /// Run a regression suite (parts × path sources × seeds), resumable, optionally sharded,
    /// compared with a baseline.
    Suite(suite::SuiteArgs),
    /// The paper's Tables I–IV from the paper suites (results/paper-tables.md).
    PaperTables(paper_tables::PaperTablesArgs),
    /// Merge the folders of a sharded suite.
    SuiteMerge(suite::SuiteMergeArgs),
    /// Open an evaluation's rerun log in the rerun viewer.
    View(view::ViewArgs),
    /// Execute a path on a scene's robot in MuJoCo: IK, timing, tracking, collisions.
    Execute(execute::ExecuteArgs),
    /// Benchmarks, each against a baseline measured in the same run.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    // Refused here, before any work, rather than silently replaced deep in a forward pass.
    covsim::policy::denoiser::MatmulKernel::from_env()?;
    match cli.command {
        Command::Metrics(args) => metrics::run(&args),
        Command::Path(cmd) => path::run(&cmd),
        Command::Dataset(cmd) => dataset::run(&cmd),
        Command::Scene(cmd) => scene::run(&cmd),
        Command::Eval(args) => eval::run(&args),
        Command::View(args) => view::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Plan(args) => plan::run(&args),
        Command::TrainBaseline(args) => train_baseline::run(&args),
        Command::Validate(args) => validate::run(&args),
        Command::CompareRuns(args) => compare_runs::run(&args),
        Command::Suite(args) => suite::run(&args),
        Command::SuiteMerge(args) => suite::run_merge(&args),
        Command::PaperTables(args) => paper_tables::run(&args),
        Command::Execute(args) => execute::run(&args),
        Command::Bench(cmd) => bench::run(&cmd),
    }
}

/// Parses a positive, finite number (a clap value parser).
fn positive_f64(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("must be positive and finite, got {s}"))
    }
}
