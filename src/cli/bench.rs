//! `covsim bench`: benchmarks against baselines measured in the same run.

use clap::{Args, Subcommand};
use covsim::bench::coverage::{CoverageBenchOptions, run as run_coverage};

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Coverage on the point grid against brute force at the paper's scale.
    Coverage(CoverageArgs),
    /// A 60 s program through covsim's MuJoCo servo loop against bare MuJoCo stepping.
    Execute(ExecuteArgs),
    /// The whole eval of each scene's expert path, phase by phase, against the program's real
    /// duration; the deposition in sweeps against every sample on its own and against testing every face.
    Eval(EvalArgs),
    /// Policy speed: training steps/s, DDIM step latency (batch 1 vs batched), planning time per
    /// category at K = 10 and K = 100.
    Policy(PolicyArgs),
}

#[derive(Debug, Args)]
pub struct PolicyArgs {
    /// The model folder.
    #[arg(long, default_value = "models/covdiff")]
    model: std::path::PathBuf,
    /// Interleaved rounds (each figure: min and median over rounds).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Thread counts to time at.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Training steps per round.
    #[arg(long, default_value_t = 10)]
    train_steps: usize,
    /// Batch-1 denoiser calls per round.
    #[arg(long, default_value_t = 200)]
    calls: usize,
    /// Batch of the batched denoiser calls.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// A Python with torch and safetensors, for the PyTorch reference
    /// (`tools/torch-reference/setup.sh` makes vendor/torch-venv/bin/python).
    #[arg(long)]
    torch: Option<std::path::PathBuf>,
    /// Skip candle's autograd (the engine covsim used before; about 1 s per training step).
    /// It is timed only in a build with the `candle-reference` feature
    /// (`cargo run --release --features candle-reference -- bench policy`).
    #[arg(long)]
    no_candle: bool,
    /// Skip whole-path planning per category.
    #[arg(long)]
    no_planning: bool,
    /// Also write the table (Markdown) to this file and the numbers beside it (.json).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Scenes to run [default: the four shipped category scenes].
    #[arg(long, num_args = 1..)]
    scenes: Vec<std::path::PathBuf>,
    /// Spray samples (spread over the program) on which the cone query is checked against
    /// testing every face.
    #[arg(long, default_value_t = 100)]
    samples: usize,
    /// Also write the table (Markdown) to this file and the numbers beside it (.json).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct ExecuteArgs {
    /// The arm.
    #[arg(long, default_value = "robots/irb6700_205_280.urdf")]
    urdf: std::path::PathBuf,
    /// Length of the program, s.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct CoverageArgs {
    /// Faces of the test surface.
    #[arg(long, default_value_t = CoverageBenchOptions::default().faces)]
    faces: usize,
    /// Poses of the test path.
    #[arg(long, default_value_t = CoverageBenchOptions::default().poses)]
    poses: usize,
    /// Timed repetitions of covsim's implementation (the median is reported).
    #[arg(long, default_value_t = CoverageBenchOptions::default().repeats)]
    repeats: usize,
    /// Skip the brute-force baseline.
    #[arg(long)]
    no_brute_force: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(cmd: &BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::Policy(a) => {
            if a.rounds == 0 || a.threads.contains(&0) || a.train_steps == 0 || a.calls == 0 || a.batch == 0 {
                anyhow::bail!("--rounds, --threads, --train-steps, --calls and --batch must be positive");
            }
            let options = covsim::bench::policy::PolicyBenchOptions {
                model: a.model.clone(),
                rounds: a.rounds,
                threads: a.threads.clone(),
                train_steps: a.train_steps,
                calls: a.calls,
                batched: a.batch,
                batched_calls: (a.calls / 5).max(1),
                torch_python: a.torch.clone(),
                candle: !a.no_candle && cfg!(feature = "candle-reference"),
                planning: !a.no_planning,
                ..Default::default()
            };
            if !a.no_candle && !options.candle {
                eprintln!("no candle column: this build lacks the `candle-reference` feature (cargo run --release --features candle-reference -- bench policy)");
            }
            eprintln!("policy benchmark with {} ...", a.model.display());
            let r = covsim::bench::policy::run(&options, |what| eprintln!("  {what}"))?;
            let table = covsim::bench::policy::markdown(&r);
            if let Some(out) = &a.out {
                covsim::atomic_write::write_atomically(out, |w| w.write_all(table.as_bytes()))?;
                covsim::atomic_write::write_json_atomically(&out.with_extension("json"), &r)?;
            }
            if a.json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print!("{table}");
            }
            Ok(())
        }
        BenchCommand::Eval(a) => {
            let scenes = if a.scenes.is_empty() {
                ["windows", "cuboids", "shelves", "containers"]
                    .iter()
                    .map(|c| std::path::PathBuf::from(format!("scenes/{c}.toml")))
                    .collect()
            } else {
                a.scenes.clone()
            };
            let scratch = std::env::temp_dir().join(format!("covsim-bench-{}", std::process::id()));
            let progress = indicatif::ProgressBar::new(scenes.len() as u64).with_style(
                indicatif::ProgressStyle::with_template("eval benchmark {pos}/{len} {wide_msg} [{elapsed}]")?,
            );
            let mut results = Vec::new();
            for scene in &scenes {
                progress.set_message(scene.display().to_string());
                let r = covsim::bench::eval::run_scene(scene, a.samples, &scratch)?;
                progress.inc(1);
                progress.println(format!(
                    "{}: eval {:.2} s for a {:.1} s program ({:.1}x real time); deposition {:.2} s, {:.1}x faster than each sample on its own",
                    r.scene.display(),
                    r.eval_wall_s,
                    r.program_s,
                    r.real_time_factor,
                    r.phases.deposition_s,
                    r.deposition_speedup
                ));
                results.push(r);
            }
            progress.finish_and_clear();
            // Best effort: the scratch outputs are only there to be timed.
            let _ = std::fs::remove_dir_all(&scratch);
            let table = covsim::bench::eval::markdown(&results);
            if let Some(out) = &a.out {
                covsim::atomic_write::write_atomically(out, |w| w.write_all(table.as_bytes()))?;
                covsim::atomic_write::write_json_atomically(&out.with_extension("json"), &results)?;
            }
            if a.json {
                println!("{}", serde_json::to_string_pretty(&results)?);
            } else {
                print!("{table}");
            }
            Ok(())
        }
        BenchCommand::Execute(a) => {
            let r = covsim::bench::execute::run(&a.urdf, a.seconds)?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                println!("program {:.1} s, {} steps of MuJoCo", r.program_s, r.steps);
                println!(
                    "covsim loop: {:.3} s, {:.0} steps/s, {:.0}x real time",
                    r.covsim_wall_s, r.covsim_steps_per_s, r.real_time_factor
                );
                println!(
                    "bare mj_step: {:.0} steps/s; covsim's loop takes {:.2}x the bare time",
                    r.bare_steps_per_s, r.overhead_ratio
                );
                println!("max tracking error {:.2} mm", r.max_tracking_error_m * 1e3);
                println!(
                    "rapier cell, same loop and program: {:.0} steps/s, {:.3}x MuJoCo's; max tracking error {:.2} mm",
                    r.rapier_steps_per_s,
                    r.rapier_speed_ratio,
                    r.rapier_max_tracking_error_m * 1e3
                );
            }
            Ok(())
        }
        BenchCommand::Coverage(a) => {
            let options = CoverageBenchOptions {
                faces: a.faces,
                poses: a.poses,
                repeats: a.repeats,
                brute_force: !a.no_brute_force,
                ..Default::default()
            };
            if !a.json {
                eprintln!(
                    "coverage benchmark: {} faces x {} poses, one thread ...",
                    a.faces, a.poses
                );
            }
            let r = run_coverage(&options);
            if a.json {
                println!("{}", serde_json::to_string_pretty(&r)?);
                return Ok(());
            }
            println!(
                "faces {}, poses {}, segments {}, covered {:.1} %",
                r.faces,
                r.poses,
                r.segments,
                100.0 * r.covered_share
            );
            println!(
                "point grid: build {:.1} ms + queries {:.1} ms = {:.1} ms (median of {})",
                r.grid_build_s * 1e3,
                r.grid_query_s * 1e3,
                r.grid_total_s * 1e3,
                options.repeats
            );
            if let (Some(b), Some(s), Some(agree)) = (r.brute_force_s, r.speedup, r.agree) {
                println!(
                    "brute force: {:.2} s; speed-up {:.0}x; same faces covered: {}",
                    b,
                    s,
                    if agree { "yes" } else { "NO" }
                );
                anyhow::ensure!(agree, "the grid and brute force disagree");
            }
            Ok(())
        }
    }
}
