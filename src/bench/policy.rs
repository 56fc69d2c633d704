//! Policy speed: training steps per second at batch 128 (against the forward pass alone),
//! DDIM step latency at batch 1 and batched (per part, against batch 1), and whole-path planning
//! time per category at K = 10 and K = 100, all measured in the same run.

use std::path::Path;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use serde::Serialize;

use crate::dataset::Category;
use crate::dataset::generate::{GenerateOptions, generate_part};
use crate::geometry::{Normalization, ScaleSource};
use crate::policy::data::PolicyPart;
use crate::policy::tokens::{TOKEN_DIM, path_tokens};
use crate::policy::{PlanOptions, Policy, PolicyError, TrainOptions, plan_meshes, train};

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
    /// k100_s / k10_s.
    pub ratio: f64,
}

/// The benchmark's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyBenchReport {
    /// Training steps per second at batch 128 (fresh default network, 4 procedural parts).
    pub train_steps_per_s: f64,
    /// Forward passes per second of the same batch without backward or update.
    pub forward_per_s: f64,
    /// One DDIM step (denoiser call) at batch 1, ms.
    pub ddim_step_batch1_ms: f64,
    /// Batch size of the batched measurement.
    pub batch: usize,
    /// One DDIM step at that batch, ms.
    pub ddim_step_batched_ms: f64,
    /// Per-part speed-up of batching: batch × batch-1 time / batched time.
    pub batching_speedup: f64,
    /// Whole-path planning per category (part 0 of seed 0).
    pub planning: Vec<PlanningTime>,
}

/// Runs the benchmark with the policy in `model`; `scratch` receives a throw-away training run.
pub fn run(model: &Path, scratch: &Path, batch: usize) -> Result<PolicyBenchReport, PolicyError> {
    let policy = Policy::load(model)?;
    let ctx = |what: &str| PolicyError::candle(format!("policy benchmark: {what}"));
    // Training speed on a fresh default network and four procedural parts.
    let generated: Vec<_> = Category::ALL
        .iter()
        .map(|&c| (c, generate_part(c, 0, &GenerateOptions::default())))
        .collect();
    let parts: Vec<PolicyPart> = generated
        .iter()
        .map(|(c, g)| {
            let normalization = Normalization::of_mesh(&g.mesh, ScaleSource::Category(*c));
            PolicyPart {
                category: *c,
                id: "bench".into(),
                points: g.point_cloud[..policy.config.points]
                    .iter()
                    .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                    .collect(),
                tokens: path_tokens(&g.trajectory, &normalization, policy.config.spacing)
                    .expect("expert paths have directions"),
                normalization,
            }
        })
        .collect();
    let steps = 6;
    let options = TrainOptions {
        steps,
        checkpoint_every: usize::MAX,
        ..Default::default()
    };
    let _ = std::fs::remove_dir_all(scratch);
    let report = train(&parts, &policy.config, &options, scratch, |_, _| {})?;
    let _ = std::fs::remove_dir_all(scratch);
    // Forward only, same shapes (batch 128, chunk 16).
    let device = Device::Cpu;
    let h = policy.config.chunk_tokens;
    let b = options.parts_per_batch * options.chunks_per_part;
    let x = Tensor::randn(0f32, 1.0, (b, TOKEN_DIM, h), &device).map_err(ctx("input"))?;
    let t = Tensor::full(50f32, b, &device).map_err(ctx("input"))?;
    let clouds = Tensor::randn(0f32, 0.5, (options.parts_per_batch, policy.config.points, 3), &device)
        .map_err(ctx("input"))?;
    let hist = Tensor::zeros((b, TOKEN_DIM), DType::F32, &device).map_err(ctx("input"))?;
    let index = Tensor::from_vec(
        (0..b as u32).map(|i| i / options.chunks_per_part as u32).collect::<Vec<_>>(),
        b,
        &device,
    )
    .map_err(ctx("input"))?;
    let started = Instant::now();
    for _ in 0..steps {
        let g = policy.denoiser.encode_geometry(&clouds).map_err(ctx("forward"))?;
        let g = g.index_select(&index, 0).map_err(ctx("forward"))?;
        policy.denoiser.forward(&x, &t, &g, &hist).map_err(ctx("forward"))?;
    }
    let forward_per_s = steps as f64 / started.elapsed().as_secs_f64();
    // DDIM step latency: one denoiser call at batch 1 and at `batch`.
    let time_call = |n: usize, repeats: usize| -> Result<f64, PolicyError> {
        let x = Tensor::randn(0f32, 1.0, (n, TOKEN_DIM, h), &device).map_err(ctx("input"))?;
        let t = Tensor::full(50f32, n, &device).map_err(ctx("input"))?;
        let g = Tensor::zeros((n, policy.config.geometry_dim), DType::F32, &device).map_err(ctx("input"))?;
        let hist = Tensor::zeros((n, TOKEN_DIM), DType::F32, &device).map_err(ctx("input"))?;
        policy.denoiser.forward(&x, &t, &g, &hist).map_err(ctx("warm-up"))?;
        let started = Instant::now();
        for _ in 0..repeats {
            policy.denoiser.forward(&x, &t, &g, &hist).map_err(ctx("DDIM step"))?;
        }
        Ok(started.elapsed().as_secs_f64() / repeats as f64 * 1e3)
    };
    let single = time_call(1, 50)?;
    let batched = time_call(batch, 10)?;
    // Whole paths per category.
    let mut planning = Vec::new();
    for (c, g) in &generated {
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
            ratio: k100_s / k10_s,
        });
    }
    Ok(PolicyBenchReport {
        train_steps_per_s: report.steps_per_s,
        forward_per_s,
        ddim_step_batch1_ms: single,
        batch,
        ddim_step_batched_ms: batched,
        batching_speedup: batch as f64 * single / batched,
        planning,
    })
}
