//! Planning: chunk after chunk of deterministic DDIM (η = 0), batched across parts, each chunk
//! conditioned on the part's geometry and the last token generated, concatenated until the
//! progress channel says the path has ended (or at a cap: the longest training path plus one
//! chunk).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::local_geometry::local_patches;
use super::model::{Policy, PolicyError};
use super::schedule::ddim_update_guided;
use super::surface_features::{ChunkSurface, PartSurface, chunk_surface};
use super::tokens::{TOKEN_DIM, Token, absolute_from_history, reaches_end};

/// Options of [`plan_tokens`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanOptions {
    /// DDIM steps K (the paper: 100).
    pub ddim_steps: usize,
    /// Seed of the initial noise. Each batch slot and chunk draws from its own stream: a part's
    /// path depends on its slot and the seed, not on the other parts in the batch (the
    /// Multi-Path source plans its candidates as slots of one batch).
    pub seed: u64,
    /// Give the network zeros instead of the last token as its history (the history ablation of
    /// the paper's Table IV; a model trained with history sees an input it was not trained on).
    pub zero_history: bool,
}

impl Default for PlanOptions {
    fn default() -> Self {
        Self {
            ddim_steps: 100,
            seed: 0,
            zero_history: false,
        }
    }
}

/// The authors' evaluation shortcuts, for comparison only: the ground truth's first token as the
/// first history, and the ground truth's length as the stopping rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Oracle {
    /// The ground truth's first token (normalised space, not min-max mapped).
    pub first_token: Token,
    /// The ground truth's number of tokens.
    pub tokens: usize,
}

/// The initial noise of chunk `chunk` of part `part`: its own stream, so a part's path does not
/// depend on the other parts in its batch.
pub(crate) fn noise(part: usize, chunk: usize, seed: u64, len: usize) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(
        seed ^ ((part as u64) << 32) ^ (chunk as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    (0..len).map(|_| super::schedule::normal(&mut rng)).collect()
}

/// One chunk denoised for each of `b` batch rows from their initial noise `x` ([b, 28, H]),
/// geometry embeddings, histories, local patches and surfaces (one per row when the model reads
/// surface features, else none): the rows' H tokens each, row-major, normalised (min-max) space.
#[allow(clippy::too_many_arguments)]
pub(crate) fn denoise_chunk(policy: &Policy, geometry: &[f32], hist: &[f32], local: &[f32], surfaces: &[&PartSurface], x: Vec<f32>, b: usize, ddim_steps: usize) -> Vec<f32> {
    denoise_chunk_guided(policy, geometry, hist, local, surfaces, x, b, ddim_steps, |_| {})
}

/// [`denoise_chunk`] with `guide` applied to the clean estimate ([b, 28, H], min-max space) of
/// every DDIM step but the last: the last step's estimate is the network's own, so what a
/// guided planner does to it afterwards stays visible. Relative tokens are guided in their
/// relative form, which only a guide that knows the history can read.
#[allow(clippy::too_many_arguments)]
pub(crate) fn denoise_chunk_guided(
    policy: &Policy,
    geometry: &[f32],
    hist: &[f32],
    local: &[f32],
    surfaces: &[&PartSurface],
    mut x: Vec<f32>,
    b: usize,
    ddim_steps: usize,
    mut guide: impl FnMut(&mut [f32]),
) -> Vec<f32> {
    let (config, h) = (&policy.config, policy.config.chunk_tokens);
    let timesteps = policy.schedule.ddim_timesteps(ddim_steps);
    for (k, &t) in timesteps.iter().enumerate() {
        let steps = vec![t as f32; b];
        let alpha_bars = vec![policy.schedule.alpha_bar(t as isize); b];
        let anchor = config.surface_anchor.then_some(&alpha_bars[..]);
        let surface = if config.surface_features {
            chunk_surface(&x, h, &policy.normalizer, surfaces, anchor)
        } else {
            ChunkSurface { features: Vec::new(), skip: Vec::new() }
        };
        let mut output = policy.denoiser.forward(&x, &steps, geometry, hist, local, &surface.features);
        output.iter_mut().zip(&surface.skip).for_each(|(o, s)| *o += s);
        let next = timesteps.get(k + 1);
        let prev = next.map_or(-1, |&p| p as isize);
        ddim_update_guided(
            config.prediction,
            &mut x,
            &output,
            policy.schedule.alpha_bar(t as isize),
            policy.schedule.alpha_bar(prev),
            |x0| {
                if next.is_some() {
                    guide(x0);
                }
            },
        );
    }
    // (b, 28, H) → per row, H tokens.
    let mut tokens: Vec<f32> = (0..b * h)
        .flat_map(|row| {
            let (j, k) = (row / h, row % h);
            let x = &x;
            (0..TOKEN_DIM).map(move |c| x[(j * TOKEN_DIM + c) * h + k])
        })
        .collect();
    if config.relative_tokens {
        for (row, token) in tokens.chunks_mut(TOKEN_DIM).enumerate() {
            let j = row / h;
            absolute_from_history(token, &hist[j * TOKEN_DIM..(j + 1) * TOKEN_DIM]);
        }
    }
    tokens
}

/// Plans every cloud (normalised, `config.points` points each); returns each part's tokens
/// (normalised space). `surfaces` holds each part's surface (normalised) for a model that reads
/// surface features, and may be empty for one that does not. `oracles`, when given, holds one
/// per cloud.
pub fn plan_tokens(
    policy: &Policy,
    clouds: &[Vec<[f32; 3]>],
    surfaces: &[PartSurface],
    oracles: Option<&[Oracle]>,
    options: &PlanOptions,
) -> Result<Vec<Vec<Token>>, PolicyError> {
    let config = &policy.config;
    let h = config.chunk_tokens;
    let n = clouds.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    if config.surface_features && surfaces.len() != n {
        return Err(PolicyError::features_need_mesh(format!("part {} of {n}", surfaces.len().min(n - 1))));
    }
    let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
    let gd = config.geometry_dim;
    let geometry_all = policy.denoiser.encode_geometry(&flat, n);
    let cap = policy.meta.max_tokens + h;
    let mut paths: Vec<Vec<Token>> = vec![Vec::new(); n];
    let mut history: Vec<Token> = (0..n)
        .map(|i| match oracles {
            Some(o) => policy.normalizer.normalize(&o[i].first_token),
            None => [0.0; TOKEN_DIM],
        })
        .collect();
    let mut active: Vec<usize> = (0..n).collect();
    let mut chunk = 0;
    while !active.is_empty() {
        let b = active.len();
        let geometry: Vec<f32> = active.iter().flat_map(|&i| geometry_all[i * gd..(i + 1) * gd].iter().copied()).collect();
        let hist: Vec<f32> = active.iter().flat_map(|&i| history[i]).collect();
        let local = local_patches(&policy.normalizer, active.iter().map(|&i| (clouds[i].as_slice(), &history[i])), config.local_points);
        let x: Vec<f32> = active
            .iter()
            .flat_map(|&i| noise(i, chunk, options.seed, TOKEN_DIM * h))
            .collect();
        let row_surfaces: Vec<&PartSurface> = if config.surface_features { active.iter().map(|&i| &surfaces[i]).collect() } else { Vec::new() };
        let values = denoise_chunk(policy, &geometry, &hist, &local, &row_surfaces, x, b, options.ddim_steps);
        let mut still = Vec::new();
        for (j, &i) in active.iter().enumerate() {
            let mut done = false;
            for k in 0..h {
                let start = (j * h + k) * TOKEN_DIM;
                let mut normalised = [0.0; TOKEN_DIM];
                normalised.copy_from_slice(&values[start..start + TOKEN_DIM]);
                let token = policy.normalizer.denormalize(&normalised);
                paths[i].push(token);
                if !options.zero_history {
                    history[i] = normalised;
                }
                let oracle_end = oracles.is_some_and(|o| paths[i].len() >= o[i].tokens);
                if oracle_end || (oracles.is_none() && reaches_end(&token)) || paths[i].len() >= cap {
                    done = true;
                    break;
                }
            }
            if !done {
                still.push(i);
            }
        }
        active = still;
        chunk += 1;
    }
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Tensor};
    use candle_nn::VarBuilder;

    use super::*;
    use crate::dataset::Category;
    use crate::dataset::generate::{GenerateOptions, generate_part};
    use crate::geometry::{Normalization, ScaleSource};
    use crate::policy::network;
    use crate::policy::schedule::ddim_update;
    use crate::policy::normalised_cloud;

    /// The chunks of one part planned as before this engine: the same DDIM loop with candle's
    /// forward pass of the network (`policy::network`) on the same weights.
    fn candle_rollout(policy: &Policy, dir: &std::path::Path, cloud: &[[f32; 3]], surface: &PartSurface, chunks: usize, k: usize) -> Vec<f32> {
        assert!(!policy.config.surface_anchor, "this rollout adds no anchor's skip term");
        let dev = Device::Cpu;
        // SAFETY: the shipped weights are read-only for the test's duration.
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&[dir.join("model.safetensors")], DType::F32, &dev) }.unwrap();
        let net = network::Denoiser::new(&policy.config, vb).unwrap();
        let h = policy.config.chunk_tokens;
        let flat: Vec<f32> = cloud.iter().flatten().copied().collect();
        let g = net.encode_geometry(&Tensor::from_vec(flat, (1, cloud.len(), 3), &dev).unwrap()).unwrap();
        let mut history = vec![0.0f32; TOKEN_DIM];
        let timesteps = policy.schedule.ddim_timesteps(k);
        let mut out = Vec::new();
        for chunk in 0..chunks {
            let mut x = noise(0, chunk, 0, TOKEN_DIM * h);
            let hist = Tensor::from_slice(&history, (1, TOKEN_DIM), &dev).unwrap();
            for (i, &t) in timesteps.iter().enumerate() {
                let mut xt = Tensor::from_slice(&x, (1, TOKEN_DIM, h), &dev).unwrap();
                if policy.config.surface_features {
                    let f = chunk_surface(&x, h, &policy.normalizer, &[surface], None).features;
                    let f = Tensor::from_slice(&f, (1, f.len() / h, h), &dev).unwrap();
                    xt = Tensor::cat(&[&xt, &f], 1).unwrap();
                }
                let steps = Tensor::full(t as f32, 1, &dev).unwrap();
                let o: Vec<f32> = net.forward(&xt, &steps, &g, &hist, None).unwrap().flatten_all().unwrap().to_vec1().unwrap();
                let prev = timesteps.get(i + 1).map_or(-1, |&p| p as isize);
                let (a, p) = (policy.schedule.alpha_bar(t as isize), policy.schedule.alpha_bar(prev));
                ddim_update(policy.config.prediction, &mut x, &o, a, p);
            }
            // The chunk's last token (channels first) is the next history.
            history = (0..TOKEN_DIM).map(|c| x[c * h + h - 1]).collect();
            out.extend((0..h).flat_map(|j| (0..TOKEN_DIM).map(move |c| (c, j))).map(|(c, j)| x[c * h + j]));
        }
        out
    }

    /// The shipped model plans the same path with this engine as with candle's: three chunks
    /// of a cuboid at K = 10 (the oracle length keeps the stopping rule out of the comparison).
    #[test]
    fn the_shipped_model_samples_the_path_candle_sampled() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/covdiff");
        let policy = Policy::load(&dir).unwrap();
        let part = generate_part(Category::Cuboids, 0, &GenerateOptions::default());
        let normalization = Normalization::of_mesh(&part.mesh, ScaleSource::Category(Category::Cuboids));
        let cloud = normalised_cloud(&part.mesh, &normalization, policy.config.points, 0);
        // plan_tokens reads the surface only for a model with surface features.
        let surfaces = [PartSurface::new(&normalization.normalize_mesh(&part.mesh))];
        let h = policy.config.chunk_tokens;
        let oracle = Oracle {
            first_token: policy.normalizer.denormalize(&[0.0; TOKEN_DIM]),
            tokens: 3 * h,
        };
        let ours = plan_tokens(&policy, &[cloud.clone()], &surfaces, Some(&[oracle]), &PlanOptions { ddim_steps: 10, ..Default::default() })
            .unwrap()
            .pop()
            .unwrap();
        let theirs = candle_rollout(&policy, &dir, &cloud, &surfaces[0], 3, 10);
        assert_eq!(ours.len(), 3 * h);
        let worst = ours
            .iter()
            .flat_map(|t| policy.normalizer.normalize(t))
            .zip(&theirs)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        // Measured 2.3e-6 (the 1500-step model), 6.3e-7 (15000 steps). Normalised tokens lie in [−1, 1]; the forward passes agree to ~1e-6 and each chunk's
        // history carries the difference on, so 1e-4 over 3 chunks × 10 steps is generous and
        // still far below anything visible (1e-4 normalised ≈ 0.1 mm on a part).
        eprintln!("largest token difference {worst:.2e}");
        assert!(worst < 1e-4, "tokens differ by up to {worst}");
    }
}
