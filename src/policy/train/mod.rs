//! Training: the DDPM objective on chunks of expert paths, AdamW, EMA weights, periodic
//! checkpoints and exact resumption.
//!
//! Every step draws its batch and noise from a generator seeded by (seed, step), so a run
//! resumed from a checkpoint takes the same steps as one that was never interrupted. A
//! checkpoint holds the weights, the EMA weights and AdamW's moments.

use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::PolicyConfig;
use super::data::{PartWeights, PolicyPart};
use super::model::{PolicyError, PolicyMeta, read_json, write_json};
use super::denoiser::{Gradients, Network, OutputPenalty, PhaseTimes};
use super::optim::{AdamW, ema_update};
use super::schedule::{NoiseSchedule, Prediction};
use super::surface_features::PartSurface;
use super::tokens::TokenNormalizer;
use super::weights_file::{read_weights, write_weights};
use surface_loss::SurfacePenalty;

mod noised_batch;
pub mod surface_loss;

pub use noised_batch::NoisedBatch;

/// Optimisation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Optimiser steps in all (a resumed run continues up to this).
    pub steps: usize,
    /// Parts per batch (each point cloud is encoded once per batch).
    pub parts_per_batch: usize,
    /// Chunks drawn from each part (batch = parts × chunks).
    pub chunks_per_part: usize,
    /// AdamW learning rate.
    pub learning_rate: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Largest EMA decay (the decay warms up as (1 + step) / (10 + step)).
    pub ema_decay: f64,
    /// Seed of initialisation, batches and noise.
    pub seed: u64,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// Gaussian noise on the history tokens, against the drift of a history the policy
    /// generated itself (min-max mapped units; 0: none).
    #[serde(default)]
    pub history_noise: f64,
    /// Warm start: a model folder (`covsim train` output, e.g. `models/covdiff`) whose EMA
    /// weights and token normaliser a fresh run starts from instead of seeded initial weights;
    /// its config must equal the run's. A resumed run takes its normaliser from its own folder.
    #[serde(default)]
    pub init: Option<std::path::PathBuf>,
    /// Share of the chunks whose diffusion step is drawn from the lowest [`Self::low_steps`]
    /// instead of all of them (0: uniform, the paper). The last DDIM steps decide how close to
    /// the surface a pose ends, and their loss is small beside the noisy steps' in a uniform
    /// draw.
    #[serde(default)]
    pub low_step_share: f64,
    /// The lowest diffusion steps that [`Self::low_step_share`] draws from.
    #[serde(default = "default_low_steps")]
    pub low_steps: usize,
    /// Learning-rate multiplier of the direct path (`config.direct_path`), so that a path added
    /// to a trained network at zero weight catches up with it (1: none).
    #[serde(default = "default_direct_lr_scale")]
    pub direct_lr_scale: f64,
    /// Weight of the surface term ([`surface_loss`]): each predicted pose's squared distance to
    /// the part's surface, × the chunk's ᾱ, beside the DDPM loss (0: none, the paper). Needs
    /// sample prediction and every part's mesh.
    #[serde(default)]
    pub surface_loss: f64,
    /// How often a category's parts are drawn into batches relative to the others (1 for a
    /// category not named; none: every part alike, the paper).
    #[serde(default)]
    pub category_weights: Vec<(crate::dataset::Category, f64)>,
}

fn default_direct_lr_scale() -> f64 {
    1.0
}

fn default_low_steps() -> usize {
    10
}

impl Default for TrainOptions {
    /// Batch 128 = 16 parts × 8 chunks, AdamW at 1e-4 (the paper), EMA up to 0.999.
    fn default() -> Self {
        Self {
            steps: 2000,
            parts_per_batch: 16,
            chunks_per_part: 8,
            learning_rate: 1e-4,
            weight_decay: 1e-6,
            ema_decay: 0.999,
            seed: 0,
            checkpoint_every: 100,
            history_noise: 0.0,
            init: None,
            low_step_share: 0.0,
            low_steps: default_low_steps(),
            direct_lr_scale: default_direct_lr_scale(),
            surface_loss: 0.0,
            category_weights: Vec::new(),
        }
    }
}

/// Where a run stands, saved with each checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TrainState {
    step: usize,
    options: TrainOptions,
    config: PolicyConfig,
    wall_s: f64,
}

/// One logged step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossPoint {
    /// The step.
    pub step: usize,
    /// Its loss.
    pub loss: f64,
    /// Wall time since the run began (over resumptions), s.
    pub wall_s: f64,
}

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainReport {
    /// Steps taken in all.
    pub steps: usize,
    /// Steps taken by this call (0 when the checkpoint was already complete).
    pub steps_this_run: usize,
    /// Mean loss of the first and the last 50 steps taken.
    pub first_loss: f64,
    /// See `first_loss`.
    pub last_loss: f64,
    /// Wall time over all resumptions, s.
    pub wall_s: f64,
    /// Steps per second in this call.
    pub steps_per_s: f64,
}

/// The optimisation state of a run: weights, AdamW, EMA, and the data it draws from.
pub struct Trainer<'a> {
    parts: &'a [PolicyPart],
    /// How often each part is drawn.
    weights: PartWeights,
    /// The parts' surfaces, with surface features or the surface term (else empty).
    surfaces: Vec<PartSurface>,
    config: PolicyConfig,
    options: TrainOptions,
    normalizer: TokenNormalizer,
    network: Network,
    schedule: NoiseSchedule,
    /// The weights.
    pub params: Vec<f32>,
    /// The optimiser.
    pub adam: AdamW,
    /// The EMA weights.
    pub ema: Vec<f32>,
    grads: Gradients,
}

impl<'a> Trainer<'a> {
    /// A fresh run: seeded initial weights, zero moments, EMA = weights.
    pub fn new(parts: &'a [PolicyPart], config: &PolicyConfig, options: &TrainOptions) -> Self {
        let network = Network::new(config);
        let params = network.layout().initial_values(options.seed);
        let surfaces = if needs_meshes(config, options) {
            parts
                .par_iter()
                .map(|p| PartSurface::new(p.mesh.as_ref().expect("the surface features and term need every part's mesh (checked by `train`)")))
                .collect()
        } else {
            Vec::new()
        };
        Self {
            parts,
            weights: PartWeights::of_categories(parts, &options.category_weights),
            surfaces,
            normalizer: TokenNormalizer::fit(parts.iter().flat_map(|p| &p.tokens)),
            schedule: NoiseSchedule::cosine(config.diffusion_steps),
            adam: AdamW::new(params.len(), options.learning_rate, options.weight_decay).with_scaled_ranges(
                &network.layout().entries().iter().filter(|e| e.name.starts_with("unet.direct.")).map(|e| e.range()).collect::<Vec<_>>(),
                options.direct_lr_scale,
            ),
            ema: params.clone(),
            grads: Gradients::new(&network),
            params,
            network,
            config: config.clone(),
            options: options.clone(),
        }
    }

    /// Starts from `params` (weights and EMA) with `normalizer` instead of the seeded initial
    /// weights and the normaliser fitted to the parts (a warm start, or a resumed warm start).
    pub fn start_from(&mut self, params: Vec<f32>, normalizer: TokenNormalizer) {
        self.ema.clone_from(&params);
        self.params = params;
        self.normalizer = normalizer;
    }

    /// The network's structure.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// The token normaliser fitted to the parts.
    pub fn normalizer(&self) -> &TokenNormalizer {
        &self.normalizer
    }

    /// The batch and noise of step `step` (0-based): a generator seeded by (seed, step), so a
    /// resumed run draws what an uninterrupted one would.
    pub fn batch(&self, step: usize) -> NoisedBatch {
        let mut rng = ChaCha8Rng::seed_from_u64(self.options.seed.wrapping_mul(0x9E37_79B9).wrapping_add(step as u64 + 1));
        NoisedBatch::draw(self.parts, &self.weights, &self.surfaces, &self.normalizer, &self.config, &self.options, &self.schedule, &mut rng)
    }

    /// Takes step `step`: loss, gradient, AdamW, EMA; returns the loss.
    pub fn step(&mut self, step: usize) -> f32 {
        self.step_timed(step, &mut PhaseTimes::default())
    }

    /// [`Trainer::step`], adding the network's phase times to `times`.
    pub fn step_timed(&mut self, step: usize, times: &mut PhaseTimes) -> f32 {
        let batch = self.batch(step);
        let penalty = (self.options.surface_loss > 0.0).then(|| SurfacePenalty {
            rows: batch.part_index.iter().map(|&i| &self.surfaces[i]).collect(),
            weights: batch.steps.iter().map(|&t| self.options.surface_loss * self.schedule.alphas_cumprod[t as usize]).collect(),
            normalizer: &self.normalizer,
        });
        let mut training = batch.as_training(self.config.prediction);
        training.penalty = penalty.as_ref().map(|p| p as &(dyn OutputPenalty + Sync));
        let loss = self.network.loss_and_gradient_timed(&self.params, &training, &mut self.grads, times);
        self.adam.step(&mut self.params, self.grads.sum());
        let decay = self.options.ema_decay.min((1.0 + step as f64) / (10.0 + step as f64));
        ema_update(&mut self.ema, &self.params, decay);
        loss
    }
}

/// Whether a run needs its parts' meshes: for the surface features or the surface term.
fn needs_meshes(config: &PolicyConfig, options: &TrainOptions) -> bool {
    config.surface_features || options.surface_loss > 0.0
}

pub(crate) fn write_loss_csv(path: &Path, history: &[LossPoint]) -> Result<(), PolicyError> {
    crate::atomic_write::write_atomically(path, |w| {
        writeln!(w, "step,loss,wall_s")?;
        for p in history {
            writeln!(w, "{},{:.6},{:.1}", p.step, p.loss, p.wall_s)?;
        }
        Ok(())
    })
    .map_err(|e| PolicyError::File {
        path: path.into(),
        message: e.to_string(),
    })
}

fn read_loss_csv(path: &Path, up_to: usize) -> Vec<LossPoint> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            Some(LossPoint {
                step: f.next()?.parse().ok()?,
                loss: f.next()?.parse().ok()?,
                wall_s: f.next()?.parse().ok()?,
            })
        })
        .filter(|p| p.step <= up_to)
        .collect()
}

/// Trains a policy on `parts` into `out` (created), resuming from the checkpoint there when its
/// settings match; `progress(step, loss)` is called after every step.
pub fn train(
    parts: &[PolicyPart],
    config: &PolicyConfig,
    options: &TrainOptions,
    out: &Path,
    progress: impl FnMut(usize, f64),
) -> Result<TrainReport, PolicyError> {
    train_with_checkpoints(parts, config, options, out, progress, |_, _| Ok(()))
}

/// [`train`], calling `on_checkpoint(step, wall_s)` after each checkpoint is written (the
/// model folder then holds that step's EMA model), e.g. to validate it.
pub fn train_with_checkpoints(
    parts: &[PolicyPart],
    config: &PolicyConfig,
    options: &TrainOptions,
    out: &Path,
    mut progress: impl FnMut(usize, f64),
    mut on_checkpoint: impl FnMut(usize, f64) -> Result<(), PolicyError>,
) -> Result<TrainReport, PolicyError> {
    let file_err = |path: &Path, e: std::io::Error| PolicyError::File {
        path: path.into(),
        message: e.to_string(),
    };
    if options.surface_loss > 0.0 && config.prediction != Prediction::Sample {
        return Err(PolicyError::Settings {
            message: "the surface term (--surface-loss) needs sample prediction (--prediction sample): it acts on the predicted poses".into(),
        });
    }
    if options.surface_loss > 0.0 && config.relative_tokens {
        return Err(PolicyError::Settings {
            message: "the surface term (--surface-loss) needs absolute positions: it cannot be combined with relative tokens (--relative-tokens)".into(),
        });
    }
    if needs_meshes(config, options)
        && let Some(p) = parts.iter().find(|p| p.mesh.is_none())
    {
        return Err(PolicyError::NeedsMesh {
            part: format!("{}/{}", p.category.name(), p.id),
            needs: if config.surface_features { "the model reads surface features (--surface-features)" } else { "the run trains with the surface term (--surface-loss)" },
        });
    }
    std::fs::create_dir_all(out).map_err(|e| file_err(out, e))?;
    let mut run = Trainer::new(parts, config, options);
    let checkpoint = out.join("checkpoint.safetensors");
    let state_path = out.join("train_state.json");
    let resuming = checkpoint.is_file() && state_path.is_file();
    if resuming {
        // A resumed run keeps the token space it was trained in: a warm start's normaliser is
        // the init model's, saved in the run's folder, whether or not --init is given again.
        let state: TrainState = read_json(&state_path)?;
        if let Some(init) = &state.options.init {
            run.start_from(run.params.clone(), read_json(&out.join("normalizer.json"))?);
            if options.init.as_ref().is_some_and(|i| i != init) {
                eprintln!("warning: {} was warm-started from {}; resuming it, --init {} is ignored", out.display(), init.display(), options.init.as_ref().map_or(String::new(), |i| i.display().to_string()));
            }
        } else if let Some(init) = &options.init {
            eprintln!("warning: {} is a run from seeded weights; resuming it, --init {} is ignored", out.display(), init.display());
        }
    } else if let Some(init) = &options.init {
        let model = super::Policy::load(init)?;
        // A run may add the surface features or the direct path to its init model: the weights
        // are widened (zeros on what is new), so the run starts from the model's own output.
        let (m, c) = (&model.config, config);
        let comparable = PolicyConfig {
            surface_features: c.surface_features,
            direct_path: c.direct_path,
            ..m.clone()
        };
        let drops = (m.surface_features && !c.surface_features) || (m.direct_path && !c.direct_path);
        if comparable != *c || drops {
            return Err(PolicyError::File {
                path: init.join("config.json"),
                message: "--init: the model's network config differs from the run's (give the same --unet-widths, --points, --prediction, --surface-anchor and conditioning flags; only --surface-features and --direct-path may be added)".into(),
            });
        }
        // Neither is dropped, so the configs differ exactly where the run adds one.
        let widens = m != c;
        let params = if widens {
            run.network()
                .layout()
                .widened_from(model.denoiser.network().layout(), model.denoiser.params())
                .map_err(|e| PolicyError::File {
                    path: init.join("model.safetensors"),
                    message: format!("--init: {e}"),
                })?
        } else {
            model.denoiser.params().to_vec()
        };
        eprintln!(
            "warm start from {} ({} steps){}",
            init.display(),
            model.meta.steps,
            if widens { ", the added inputs and paths at zero weight" } else { "" }
        );
        run.start_from(params, model.normalizer.clone());
    }
    let normalizer = run.normalizer().clone();
    let layout = run.network().layout().clone();
    let mut start = 0;
    let mut wall_before = 0.0;
    if resuming {
        let state: TrainState = read_json(&state_path)?;
        let changed = settings_changed(&state, config, options);
        if !changed.is_empty() {
            // Starting afresh would overwrite the run's checkpoint and curve.
            return Err(PolicyError::File {
                path: state_path.clone(),
                message: format!(
                    "holds a run with other settings ({}): resume it with its own settings, or train into another --out",
                    changed.join(", ")
                ),
            });
        }
        let saved = read_weights(&checkpoint)?;
        let restore = |prefix: &str| {
            layout.from_tensors(&saved, prefix).map_err(|e| PolicyError::File {
                path: checkpoint.clone(),
                message: e.to_string(),
            })
        };
        run.params = restore("model.")?;
        run.ema = restore("ema.")?;
        run.adam.m = restore("adam_m.")?;
        run.adam.v = restore("adam_v.")?;
        run.adam.step = state.step;
        start = state.step;
        wall_before = state.wall_s;
        eprintln!("resuming {} at step {start}", out.display());
    }
    let loss_csv = out.join("loss.csv");
    let mut history = read_loss_csv(&loss_csv, start);
    let max_tokens = parts.iter().map(|p| p.tokens.len()).max().unwrap_or(0);
    let mut categories: Vec<String> = parts.iter().map(|p| p.category.name().to_string()).collect();
    categories.sort();
    categories.dedup();
    let started = Instant::now();
    let tensors = |values: &[f32], prefix: &str| layout.to_tensors(values, prefix);
    let save = |step: usize, params: &[f32], adam: &AdamW, ema: &[f32], history: &[LossPoint], wall_s: f64| -> Result<(), PolicyError> {
        let mut map = tensors(params, "model.");
        map.extend(tensors(ema, "ema."));
        map.extend(tensors(&adam.m, "adam_m."));
        map.extend(tensors(&adam.v, "adam_v."));
        write_weights(&map, &checkpoint)?;
        write_weights(&tensors(ema, ""), &out.join("model.safetensors"))?;
        write_json(&out.join("config.json"), config)?;
        write_json(&out.join("normalizer.json"), &normalizer)?;
        write_json(
            &out.join("meta.json"),
            &PolicyMeta {
                categories: categories.clone(),
                parts: parts.len(),
                steps: step,
                max_tokens,
            },
        )?;
        write_loss_csv(&loss_csv, history)?;
        write_json(
            &state_path,
            &TrainState {
                step,
                options: options.clone(),
                config: config.clone(),
                wall_s,
            },
        )
    };
    for step in start..options.steps {
        let loss = run.step(step);
        let loss = f64::from(loss);
        let wall_s = wall_before + started.elapsed().as_secs_f64();
        history.push(LossPoint {
            step: step + 1,
            loss,
            wall_s,
        });
        progress(step + 1, loss);
        if (step + 1) % options.checkpoint_every == 0 || step + 1 == options.steps {
            save(step + 1, &run.params, &run.adam, &run.ema, &history, wall_s)?;
            on_checkpoint(step + 1, wall_s)?;
        }
    }
    if start >= options.steps && !out.join("model.safetensors").is_file() {
        save(start, &run.params, &run.adam, &run.ema, &history, wall_before)?;
    }
    let mean = |points: &[LossPoint]| points.iter().map(|p| p.loss).sum::<f64>() / points.len().max(1) as f64;
    let k = history.len().min(50);
    let steps_this_run = options.steps.saturating_sub(start);
    Ok(TrainReport {
        steps: options.steps.max(start),
        steps_this_run,
        first_loss: mean(&history[..k]),
        last_loss: mean(&history[history.len() - k..]),
        wall_s: wall_before + started.elapsed().as_secs_f64(),
        steps_per_s: steps_this_run as f64 / started.elapsed().as_secs_f64().max(1e-9),
    })
}

/// The settings a resumed run must share with its checkpoint, as `key: saved → asked` for each
/// that differs: the network and diffusion config, the seed and the history noise (the batches
/// depend on them). The length, learning rate and checkpoint interval may change.
fn settings_changed(state: &TrainState, config: &PolicyConfig, options: &TrainOptions) -> Vec<String> {
    let mut changed = Vec::new();
    if let (Ok(serde_json::Value::Object(saved)), Ok(serde_json::Value::Object(asked))) =
        (serde_json::to_value(&state.config), serde_json::to_value(config))
    {
        for (key, value) in &asked {
            if saved.get(key) != Some(value) {
                changed.push(format!("{key}: {} → {value}", saved.get(key).map_or("none".to_string(), |v| v.to_string())));
            }
        }
    }
    if state.options.seed != options.seed {
        changed.push(format!("seed: {} → {}", state.options.seed, options.seed));
    }
    if state.options.history_noise != options.history_noise {
        changed.push(format!("history_noise: {} → {}", state.options.history_noise, options.history_noise));
    }
    if state.options.direct_lr_scale != options.direct_lr_scale {
        changed.push(format!("direct_lr_scale: {} → {}", state.options.direct_lr_scale, options.direct_lr_scale));
    }
    if state.options.surface_loss != options.surface_loss {
        changed.push(format!("surface_loss: {} → {}", state.options.surface_loss, options.surface_loss));
    }
    if state.options.category_weights != options.category_weights {
        let show = |w: &[(crate::dataset::Category, f64)]| if w.is_empty() { "none".to_string() } else { w.iter().map(|(c, x)| format!("{}={x}", c.name())).collect::<Vec<_>>().join(",") };
        changed.push(format!("category_weights: {} → {}", show(&state.options.category_weights), show(&options.category_weights)));
    }
    if (state.options.low_step_share, state.options.low_steps) != (options.low_step_share, options.low_steps) {
        changed.push(format!(
            "low steps: {} of {} → {} of {}",
            state.options.low_step_share, state.options.low_steps, options.low_step_share, options.low_steps
        ));
    }
    changed
}

/// The optimisation settings of the run in `out` (its `train_state.json`).
pub fn read_train_options(out: &Path) -> Result<TrainOptions, PolicyError> {
    let state: TrainState = read_json(&out.join("train_state.json"))?;
    Ok(state.options)
}

/// The loss history of a run folder (`loss.csv`).
pub fn loss_history(out: &Path) -> Vec<LossPoint> {
    read_loss_csv(&out.join("loss.csv"), usize::MAX)
}

#[cfg(test)]
pub(crate) mod tests;
