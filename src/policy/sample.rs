//! Planning: chunk after chunk of deterministic DDIM (η = 0), batched across parts, each chunk
//! conditioned on the part's geometry and the last token generated, concatenated until the
//! progress channel says the path has ended (or at a cap: the longest training path plus one
//! chunk).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::model::{Policy, PolicyError};
use super::schedule::ddim_update;
use super::tokens::{TOKEN_DIM, Token, reaches_end};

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
fn noise(part: usize, chunk: usize, seed: u64, len: usize) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(
        seed ^ ((part as u64) << 32) ^ (chunk as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    (0..len).map(|_| super::train::normal(&mut rng)).collect()
}

/// Plans every cloud (normalised, `config.points` points each); returns each part's tokens
/// (normalised space). `oracles`, when given, holds one per cloud.
pub fn plan_tokens(
    policy: &Policy,
    clouds: &[Vec<[f32; 3]>],
    oracles: Option<&[Oracle]>,
    options: &PlanOptions,
) -> Result<Vec<Vec<Token>>, PolicyError> {
    let config = &policy.config;
    let h = config.chunk_tokens;
    let n = clouds.len();
    if n == 0 {
        return Ok(Vec::new());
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
    let timesteps = policy.schedule.ddim_timesteps(options.ddim_steps);
    let mut chunk = 0;
    while !active.is_empty() {
        let b = active.len();
        let geometry: Vec<f32> = active.iter().flat_map(|&i| geometry_all[i * gd..(i + 1) * gd].iter().copied()).collect();
        let hist: Vec<f32> = active.iter().flat_map(|&i| history[i]).collect();
        let mut x: Vec<f32> = active
            .iter()
            .flat_map(|&i| noise(i, chunk, options.seed, TOKEN_DIM * h))
            .collect();
        for (k, &t) in timesteps.iter().enumerate() {
            let steps = vec![t as f32; b];
            let output = policy.denoiser.forward(&x, &steps, &geometry, &hist);
            let prev = timesteps.get(k + 1).map_or(-1, |&p| p as isize);
            ddim_update(
                config.prediction,
                &mut x,
                &output,
                policy.schedule.alpha_bar(t as isize),
                policy.schedule.alpha_bar(prev),
            );
        }
        // (b, 28, H) → per part, H tokens.
        let values: Vec<f32> = (0..b * h)
            .flat_map(|row| {
                let (j, k) = (row / h, row % h);
                let x = &x;
                (0..TOKEN_DIM).map(move |c| x[(j * TOKEN_DIM + c) * h + k])
            })
            .collect();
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
