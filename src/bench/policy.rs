//! Policy speed against references measured in the same run: covsim's hand-differentiated
//! denoiser, the same network through candle's autograd (what covsim ran before), and, when a
//! Python with PyTorch is given, the PyTorch eager replica in `tools/torch-reference/`.
//!
//! Figures: a training step at the shipped batch (16 parts × 8 chunks, 1024 points: loss,
//! backward, AdamW, EMA), a denoiser call at batch 1 and batched, each at every thread count
//! asked for; rounds are interleaved (covsim, candle, PyTorch, then again) and each figure is
//! reported as min and median over rounds. Whole-path planning per category at K = 10 and
//! K = 100 follows.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::dataset::Category;
use crate::dataset::generate::{GenerateOptions, generate_part};
use crate::geometry::{Normalization, ScaleSource};
use crate::policy::data::PolicyPart;
use crate::policy::denoiser::{MatmulKernel, PhaseTimes};
use crate::policy::tokens::{TOKEN_DIM, path_tokens};
use crate::policy::train::{NoisedBatch, Trainer};
use crate::policy::weights_file::{NamedTensor, NamedTensors, write_weights};
use crate::policy::{PlanOptions, Policy, PolicyError, TrainOptions, plan_meshes};

use super::policy_candle::CandleReference;

/// What to measure.
#[derive(Debug, Clone)]
pub struct PolicyBenchOptions {
    /// The model folder (its config and weights are what every engine runs).
    pub model: PathBuf,
    /// Interleaved rounds.
    pub rounds: usize,
    /// Thread counts.
    pub threads: Vec<usize>,
    /// Training steps timed per round and engine.
    pub train_steps: usize,
    /// Batch-1 calls timed per round.
    pub calls: usize,
    /// Batch of the batched calls.
    pub batched: usize,
    /// Batched calls timed per round.
    pub batched_calls: usize,
    /// A Python with torch and safetensors (`tools/torch-reference/setup.sh`); none skips PyTorch.
    pub torch_python: Option<PathBuf>,
    /// Also time candle's autograd (slow: about a second per training step). Needs a build
    /// with the `candle-reference` feature; without it the candle column stays empty.
    pub candle: bool,
    /// Also time whole-path planning per category.
    pub planning: bool,
    /// A scratch folder (the batch file for PyTorch).
    pub scratch: PathBuf,
}

impl Default for PolicyBenchOptions {
    fn default() -> Self {
        Self {
            model: PathBuf::from("models/covdiff"),
            rounds: 3,
            threads: vec![1, 2],
            train_steps: 10,
            calls: 200,
            batched: 32,
            batched_calls: 40,
            torch_python: None,
            candle: cfg!(feature = "candle-reference"),
            planning: true,
            scratch: std::env::temp_dir().join(format!("covsim-bench-policy-{}", std::process::id())),
        }
    }
}

/// Min and median of one figure over rounds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Stat {
    /// Each round's value.
    pub rounds: Vec<f64>,
    /// The smallest.
    pub min: f64,
    /// The median.
    pub median: f64,
}

impl Stat {
    fn of(rounds: Vec<f64>) -> Self {
        let mut sorted = rounds.clone();
        sorted.sort_by(f64::total_cmp);
        let median = if sorted.is_empty() {
            f64::NAN
        } else if sorted.len() % 2 == 1 {
            sorted[sorted.len() / 2]
        } else {
            (sorted[sorted.len() / 2 - 1] + sorted[sorted.len() / 2]) / 2.0
        };
        Self {
            min: sorted.first().copied().unwrap_or(f64::NAN),
            median,
            rounds,
        }
    }
}

/// One figure: times per step or call (ms) of each engine at one thread count.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// What was timed.
    pub name: String,
    /// Threads.
    pub threads: usize,
    /// covsim, ms.
    pub covsim_ms: Stat,
    /// candle's autograd on the same network, ms (before this engine).
    pub candle_ms: Option<Stat>,
    /// PyTorch eager, ms.
    pub torch_ms: Option<Stat>,
}

impl Figure {
    /// PyTorch's median time over covsim's: ≥ 1 when covsim is at least as fast.
    pub fn speed_vs_torch(&self) -> Option<f64> {
        self.torch_ms.as_ref().map(|t| t.median / self.covsim_ms.median)
    }

    /// candle's median time over covsim's.
    pub fn speed_vs_candle(&self) -> Option<f64> {
        self.candle_ms.as_ref().map(|t| t.median / self.covsim_ms.median)
    }
}

/// covsim's figures with one kernel of the forward pass's products at one thread count.
#[derive(Debug, Clone, Serialize)]
pub struct KernelFigure {
    /// The kernel's name (`COVSIM_MATMUL_KERNEL`).
    pub kernel: String,
    /// Whether its output is the same bits on every CPU.
    pub reproducible: bool,
    /// Threads.
    pub threads: usize,
    /// A training step (the forward through this kernel, the backward through gemm), ms.
    pub train_step_ms: Stat,
    /// A denoiser call at batch 1, ms.
    pub call_ms: Stat,
    /// A batched denoiser call, ms.
    pub batched_ms: Stat,
}

/// One category's planning times.
#[derive(Debug, Clone, Serialize)]
pub struct PlanningTime {
    /// The category.
    pub category: String,
    /// Poses planned at K = 10.
    pub poses_k10: usize,
    /// Wall time at K = 10, s.
    pub k10_s: f64,
    /// Wall time at K = 100, s.
    pub k100_s: f64,
}

/// What the PyTorch replica reported in one run.
#[derive(Debug, Clone, Deserialize, Serialize)]
pub struct TorchRun {
    /// torch's version.
    pub torch: String,
    /// Threads it ran on.
    pub threads: usize,
    /// Parameters loaded (strictly, by name and shape).
    pub parameters: usize,
    /// Its loss on covsim's batch with the model's weights.
    pub loss: f64,
    /// Largest difference of its output from covsim's on that batch.
    pub max_output_diff: f64,
    /// Seconds per training step.
    pub train_step_s: f64,
    /// Milliseconds per batch-1 call.
    pub call_batch1_ms: f64,
    /// Milliseconds per batched call.
    pub call_batched_ms: f64,
}

/// The benchmark's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyBenchReport {
    /// The model's parameter count.
    pub parameters: usize,
    /// covsim's loss on the shared batch with the model's weights.
    pub covsim_loss: f64,
    /// The PyTorch replica's report of its last run (loss and output difference on the
    /// shared batch: the evidence that both run the same network).
    pub torch: Option<TorchRun>,
    /// Batch of the batched calls.
    pub batched: usize,
    /// The figures.
    pub figures: Vec<Figure>,
    /// Where covsim's training step goes, per thread count: mean seconds per step of each phase.
    pub phases: Vec<(usize, PhaseTimes)>,
    /// Whole-path planning per category (part 0 of seed 0), on rayon's default threads.
    pub planning: Vec<PlanningTime>,
    /// The forward pass's kernels against each other (gemm first), rounds interleaved.
    pub kernels: Vec<KernelFigure>,
}

/// Four procedural parts (one per category) as training parts for `policy`'s settings.
fn bench_parts(policy: &Policy) -> Vec<(Category, crate::dataset::generate::GeneratedPart, PolicyPart)> {
    Category::ALL
        .iter()
        .map(|&c| {
            let g = generate_part(c, 0, &GenerateOptions::default());
            let normalization = Normalization::of_mesh(&g.mesh, ScaleSource::Category(c));
            let part = PolicyPart {
                category: c,
                id: "bench".into(),
                points: g.point_cloud[..policy.config.points]
                    .iter()
                    .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                    .collect(),
                tokens: path_tokens(&g.trajectory, &normalization, policy.config.spacing)
                    .expect("expert paths have directions"),
                mesh: Some(normalization.normalize_mesh(&g.mesh)),
                normalization,
            };
            (c, g, part)
        })
        .collect()
}

pub(super) fn ms_since(started: Instant, n: usize) -> f64 {
    started.elapsed().as_secs_f64() * 1e3 / n.max(1) as f64
}

/// covsim's denoiser call at batch `n`, ms per call.
fn time_covsim_calls(policy: &Policy, n: usize, calls: usize) -> f64 {
    let h = policy.config.chunk_tokens;
    let x: Vec<f32> = (0..n * TOKEN_DIM * h).map(|i| ((i as f32) * 0.37).sin()).collect();
    let t = vec![50.0; n];
    let g = vec![0.0; n * policy.config.geometry_dim];
    let hist = vec![0.0; n * TOKEN_DIM];
    let local = vec![0.0; n * 3 * policy.config.local_points];
    let surface = vec![0.0; n * policy.denoiser.network().surface_dim() * h];
    policy.denoiser.forward(&x, &t, &g, &hist, &local, &surface);
    let started = Instant::now();
    for _ in 0..calls {
        std::hint::black_box(policy.denoiser.forward(&x, &t, &g, &hist, &local, &surface));
    }
    ms_since(started, calls)
}

/// Writes the shared batch, with covsim's output on it, for the PyTorch replica.
fn write_batch_file(policy: &Policy, batch: &NoisedBatch, path: &Path) -> Result<f64, PolicyError> {
    let (chunks, h, n, gd) = (batch.steps.len(), policy.config.chunk_tokens, policy.config.points, policy.config.geometry_dim);
    let parts_geometry = policy.denoiser.encode_geometry(&batch.points, batch.parts);
    let geometry: Vec<f32> = batch
        .part_of_chunk
        .iter()
        .flat_map(|&p| parts_geometry[p as usize * gd..(p as usize + 1) * gd].iter().copied())
        .collect();
    let output = policy.denoiser.forward(&batch.noisy, &batch.steps, &geometry, &batch.history, &batch.local, &batch.surface);
    let target = batch.as_training(policy.config.prediction).target;
    let loss = output.iter().zip(target).map(|(o, t)| f64::from(o - t).powi(2)).sum::<f64>() / output.len() as f64;
    let chunk = vec![chunks, TOKEN_DIM, h];
    // Indices as f32 (exact below 2^24); the replica reads them with `.long()`.
    let index: Vec<f32> = batch.part_of_chunk.iter().map(|&p| p as f32).collect();
    let tensor = |shape: Vec<usize>, values: &[f32]| NamedTensor::new(shape, values.to_vec());
    let map = NamedTensors::from([
        ("points".to_string(), tensor(vec![batch.parts, n, 3], &batch.points)),
        ("part_of_chunk".to_string(), tensor(vec![chunks], &index)),
        ("history".to_string(), tensor(vec![chunks, TOKEN_DIM], &batch.history)),
        ("noisy".to_string(), tensor(chunk.clone(), &batch.noisy)),
        ("clean".to_string(), tensor(chunk.clone(), &batch.clean)),
        ("noise".to_string(), tensor(chunk.clone(), &batch.noise)),
        ("steps".to_string(), tensor(vec![chunks], &batch.steps)),
        ("covsim_output".to_string(), tensor(chunk, &output)),
    ]);
    write_weights(&map, path)?;
    Ok(loss)
}

/// Runs the PyTorch replica once.
fn run_torch(python: &Path, options: &PolicyBenchOptions, batch_file: &Path, threads: usize) -> Result<TorchRun, PolicyError> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/torch-reference/denoiser.py");
    let fail = |message: String| PolicyError::File {
        path: python.into(),
        message,
    };
    let out = Command::new(python)
        .arg(&script)
        .arg("--model")
        .arg(&options.model)
        .arg("--batch")
        .arg(batch_file)
        .args(["--threads", &threads.to_string()])
        .args(["--train-steps", &options.train_steps.to_string()])
        .args(["--calls", &options.calls.to_string()])
        .args(["--batched", &options.batched.to_string()])
        .args(["--batched-calls", &options.batched_calls.to_string()])
        .output()
        .map_err(|e| fail(format!("cannot run the PyTorch replica {}: {e}", script.display())))?;
    if !out.status.success() {
        return Err(fail(format!(
            "the PyTorch replica failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
        )));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| fail(format!("unreadable PyTorch report: {e}")))
}

/// Runs the benchmark; `progress` hears what is being timed.
pub fn run(options: &PolicyBenchOptions, progress: impl Fn(&str) + Sync) -> Result<PolicyBenchReport, PolicyError> {
    let policy = Policy::load(&options.model)?;
    if options.torch_python.is_some() && policy.config.local_points > 0 {
        return Err(PolicyError::File {
            path: options.model.join("config.json"),
            message: "the PyTorch replica (tools/torch-reference/) has no local geometry encoder: bench this model without --torch".into(),
        });
    }
    if options.torch_python.is_some() && policy.config.surface_anchor {
        return Err(PolicyError::File {
            path: options.model.join("config.json"),
            message: "the PyTorch replica (tools/torch-reference/) has no surface anchor (its loss would miss the skip term): bench this model without --torch".into(),
        });
    }
    let generated = bench_parts(&policy);
    let parts: Vec<PolicyPart> = generated.iter().map(|(_, _, p)| p.clone()).collect();
    let train_options = TrainOptions {
        learning_rate: 3e-4,
        checkpoint_every: usize::MAX,
        ..Default::default()
    };
    let mut trainer = Trainer::new(&parts, &policy.config, &train_options);
    trainer.params = policy.denoiser.params().to_vec();
    trainer.ema = trainer.params.clone();
    let shared = trainer.batch(0);
    std::fs::create_dir_all(&options.scratch).map_err(|e| PolicyError::File {
        path: options.scratch.clone(),
        message: e.to_string(),
    })?;
    let batch_file = options.scratch.join("batch.safetensors");
    let covsim_loss = write_batch_file(&policy, &shared, &batch_file)?;
    let reference = if options.candle { CandleReference::new(&policy)? } else { None };
    let names = ["training step (batch 16 × 8)", "denoiser call, batch 1", "denoiser call, batched"];
    let mut times: Vec<[Vec<f64>; 3]> = vec![Default::default(); options.threads.len() * names.len()];
    let mut last_torch = None;
    let mut phases = vec![PhaseTimes::default(); options.threads.len()];
    let mut step = 0;
    for round in 0..options.rounds {
        for (ti, &threads) in options.threads.iter().enumerate() {
            let pool = thread_pool(options, threads)?;
            progress(&format!("round {}/{}, {threads} thread(s): covsim", round + 1, options.rounds));
            pool.install(|| -> Result<(), PolicyError> {
                trainer.step(step);
                let started = Instant::now();
                for _ in 0..options.train_steps {
                    step += 1;
                    std::hint::black_box(trainer.step_timed(step, &mut phases[ti]));
                }
                times[ti * 3][0].push(ms_since(started, options.train_steps));
                times[ti * 3 + 1][0].push(time_covsim_calls(&policy, 1, options.calls));
                times[ti * 3 + 2][0].push(time_covsim_calls(&policy, options.batched, options.batched_calls));
                if let Some(net) = &reference {
                    progress(&format!("round {}/{}, {threads} thread(s): candle", round + 1, options.rounds));
                    times[ti * 3][1].push(net.time_steps(&policy, &shared, 2)?);
                    times[ti * 3 + 1][1].push(net.time_calls(&policy, 1, options.calls / 4)?);
                    times[ti * 3 + 2][1].push(net.time_calls(&policy, options.batched, options.batched_calls / 4)?);
                }
                Ok(())
            })?;
            if let Some(python) = &options.torch_python {
                progress(&format!("round {}/{}, {threads} thread(s): PyTorch", round + 1, options.rounds));
                let t = run_torch(python, options, &batch_file, threads)?;
                times[ti * 3][2].push(t.train_step_s * 1e3);
                times[ti * 3 + 1][2].push(t.call_batch1_ms);
                times[ti * 3 + 2][2].push(t.call_batched_ms);
                last_torch = Some(t);
            }
        }
    }
    let _ = std::fs::remove_dir_all(&options.scratch);
    let mut figures = Vec::new();
    for (ti, &threads) in options.threads.iter().enumerate() {
        for (fi, name) in names.iter().enumerate() {
            let [covsim, candle, torch] = std::mem::take(&mut times[ti * 3 + fi]);
            let name = if fi == 2 { format!("denoiser call, batch {}", options.batched) } else { name.to_string() };
            figures.push(Figure {
                name,
                threads,
                covsim_ms: Stat::of(covsim),
                candle_ms: (!candle.is_empty()).then(|| Stat::of(candle)),
                torch_ms: (!torch.is_empty()).then(|| Stat::of(torch)),
            });
        }
    }
    let kernels = time_kernels(&policy, &mut trainer, options, &progress)?;
    let mut planning = Vec::new();
    if options.planning {
        for (c, g, _) in &generated {
            progress(&format!("planning {}", c.name()));
            let time_k = |k: usize| -> Result<(f64, usize), PolicyError> {
                let started = Instant::now();
                let path = plan_meshes(&policy, &[(&g.mesh, *c)], &PlanOptions { ddim_steps: k, ..Default::default() })?
                    .pop()
                    .flatten();
                Ok((started.elapsed().as_secs_f64(), path.map_or(0, |p| p.len())))
            };
            let (k10_s, poses_k10) = time_k(10)?;
            let (k100_s, _) = time_k(100)?;
            planning.push(PlanningTime {
                category: c.name().to_string(),
                poses_k10,
                k10_s,
                k100_s,
            });
        }
    }
    let per_step = 1.0 / (options.rounds * options.train_steps) as f64;
    let phases = options
        .threads
        .iter()
        .zip(phases)
        .map(|(&t, p)| (t, p.scaled(per_step)))
        .collect();
    Ok(PolicyBenchReport {
        phases,
        parameters: policy.denoiser.network().layout().len(),
        covsim_loss,
        torch: last_torch,
        batched: options.batched,
        figures,
        planning,
        kernels,
    })
}

/// A pool of `threads` threads for the timed rounds.
fn thread_pool(options: &PolicyBenchOptions, threads: usize) -> Result<rayon::ThreadPool, PolicyError> {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| PolicyError::File {
        path: options.model.clone(),
        message: format!("thread pool: {e}"),
    })
}

/// Every kernel this CPU runs, gemm first, at every thread count: a training step and the
/// denoiser calls, rounds interleaved. The process's kernel is restored afterwards.
fn time_kernels(
    policy: &Policy,
    trainer: &mut Trainer,
    options: &PolicyBenchOptions,
    progress: &(impl Fn(&str) + Sync),
) -> Result<Vec<KernelFigure>, PolicyError> {
    let before = MatmulKernel::selected();
    let timed = time_each_kernel(policy, trainer, options, progress);
    before.select();
    timed
}

/// [`time_kernels`]' rounds, leaving the last kernel selected.
fn time_each_kernel(
    policy: &Policy,
    trainer: &mut Trainer,
    options: &PolicyBenchOptions,
    progress: &(impl Fn(&str) + Sync),
) -> Result<Vec<KernelFigure>, PolicyError> {
    let mut kernels: Vec<MatmulKernel> = MatmulKernel::ALL.into_iter().filter(|k| k.is_supported()).collect();
    kernels.sort_by_key(|k| k.is_reproducible());
    let mut times = vec![[Vec::new(), Vec::new(), Vec::new()]; options.threads.len() * kernels.len()];
    let mut step = 1_000_000;
    for round in 0..options.rounds {
        for (ti, &threads) in options.threads.iter().enumerate() {
            let pool = thread_pool(options, threads)?;
            for (ki, &kernel) in kernels.iter().enumerate() {
                progress(&format!("round {}/{}, {threads} thread(s): the {} kernel", round + 1, options.rounds, kernel.name()));
                kernel.select();
                let slot = &mut times[ti * kernels.len() + ki];
                // The portable kernel is the software FMA of CPUs without one: a few steps tell.
                let train_steps = if kernel == MatmulKernel::Portable { options.train_steps.min(2) } else { options.train_steps };
                pool.install(|| {
                    trainer.step(step);
                    let started = Instant::now();
                    for _ in 0..train_steps {
                        step += 1;
                        std::hint::black_box(trainer.step(step));
                    }
                    slot[0].push(ms_since(started, train_steps));
                    slot[1].push(time_covsim_calls(policy, 1, options.calls));
                    slot[2].push(time_covsim_calls(policy, options.batched, options.batched_calls));
                });
            }
        }
    }
    let mut out = Vec::new();
    for (ti, &threads) in options.threads.iter().enumerate() {
        for (ki, &kernel) in kernels.iter().enumerate() {
            let [train, call, batched] = std::mem::take(&mut times[ti * kernels.len() + ki]);
            out.push(KernelFigure {
                kernel: kernel.name().to_string(),
                reproducible: kernel.is_reproducible(),
                threads,
                train_step_ms: Stat::of(train),
                call_ms: Stat::of(call),
                batched_ms: Stat::of(batched),
            });
        }
    }
    Ok(out)
}

/// The report as a Markdown table.
pub fn markdown(report: &PolicyBenchReport) -> String {
    let mut s = String::new();
    let fmt = |x: Option<&Stat>| x.map_or("—".to_string(), |x| format!("{:.2} / {:.2}", x.min, x.median));
    let ratio = |x: Option<f64>| x.map_or("—".to_string(), |x| format!("{x:.2}×"));
    s.push_str(&format!("{} parameters; covsim's loss on the shared batch {:.6}", report.parameters, report.covsim_loss));
    if let Some(t) = &report.torch {
        s.push_str(&format!(
            "; PyTorch {} (loaded {} parameters strictly): loss {:.6}, largest output difference {:.2e}",
            t.torch, t.parameters, t.loss, t.max_output_diff
        ));
    }
    s.push_str("\n\n| figure | threads | covsim ms (min / median) | candle autograd ms | PyTorch eager ms | covsim speed vs PyTorch | vs candle |\n|---|---|---|---|---|---|---|\n");
    for f in &report.figures {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            f.name,
            f.threads,
            fmt(Some(&f.covsim_ms)),
            fmt(f.candle_ms.as_ref()),
            fmt(f.torch_ms.as_ref()),
            ratio(f.speed_vs_torch()),
            ratio(f.speed_vs_candle())
        ));
    }
    s.push_str("\nWhere covsim's training step goes (mean ms per step; the rest is drawing the batch, AdamW and EMA):\n\n| threads | PointNet forward | per chunk: condition, U-Net, loss, backward | PointNet backward | gradient sum |\n|---|---|---|---|---|\n");
    for (t, p) in &report.phases {
        s.push_str(&format!(
            "| {t} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
            p.pointnet_forward_s * 1e3,
            p.chunks_s * 1e3,
            p.pointnet_backward_s * 1e3,
            p.gradient_sum_s * 1e3
        ));
    }
    if !report.kernels.is_empty() {
        s.push_str(&format!(
            "\nThe forward pass's kernels (`COVSIM_MATMUL_KERNEL`), ms min / median and the median's time over gemm's at the same \
             threads (> 1: slower than gemm):\n\n| kernel | same bits on every CPU | threads | training step | × gemm | call, batch 1 | × gemm | call, batch {} | × gemm |\n|---|---|---|---|---|---|---|---|---|\n",
            report.batched
        ));
        for k in &report.kernels {
            let gemm = report.kernels.iter().find(|g| g.threads == k.threads && !g.reproducible);
            let over = |get: fn(&KernelFigure) -> &Stat| gemm.map_or("—".to_string(), |g| format!("{:.2}", get(k).median / get(g).median));
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                k.kernel,
                if k.reproducible { "yes" } else { "no" },
                k.threads,
                fmt(Some(&k.train_step_ms)),
                over(|f| &f.train_step_ms),
                fmt(Some(&k.call_ms)),
                over(|f| &f.call_ms),
                fmt(Some(&k.batched_ms)),
                over(|f| &f.batched_ms),
            ));
        }
    }
    if !report.planning.is_empty() {
        s.push_str("\n| category | poses (K = 10) | plan K = 10, s | plan K = 100, s |\n|---|---|---|---|\n");
        for p in &report.planning {
            s.push_str(&format!("| {} | {} | {:.3} | {:.3} |\n", p.category, p.poses_k10, p.k10_s, p.k100_s));
        }
    }
    s
}
