//! Training data: every part of a dataset split as its point cloud and its expert path's tokens,
//! both in the part's normalised space (vertex mean, category scale), held in memory; and the
//! batches drawn from them.

use std::path::Path;

use indicatif::{ParallelProgressIterator, ProgressBar, ProgressStyle};
use rand::Rng;
use rayon::prelude::*;

use super::local_geometry::{append_local_patch, history_position};
use super::tokens::{TOKEN_DIM, Token, TokenNormalizer, path_tokens, relative_to_history};
use crate::dataset::Category;
use crate::dataset::layout::{CategoryDir, DatasetError, open_dataset};
use crate::geometry::{Normalization, ScaleSource, TriMesh};

/// One part ready for training or planning.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyPart {
    /// The category.
    pub category: Category,
    /// The sample id.
    pub id: String,
    /// The first `points` points of its farthest-point cloud (normalised).
    pub points: Vec<[f32; 3]>,
    /// Its expert path's tokens (normalised space, not yet min-max mapped).
    pub tokens: Vec<Token>,
    /// Its normalisation.
    pub normalization: Normalization,
    /// Its mesh in the normalised space, for the surface features (`None` in fixtures without
    /// one).
    pub mesh: Option<TriMesh>,
}

/// Which split to load.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// The training split.
    Train,
    /// The test split.
    Test,
}

/// Errors loading the data.
#[derive(Debug, thiserror::Error)]
pub enum PolicyDataError {
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A point cloud file is missing or unreadable.
    #[error("{path}: {message}", path = path.display())]
    PointCloud {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A cloud has fewer points than the model needs.
    #[error("{path}: {got} points, the model needs {need}", path = path.display())]
    TooFewPoints {
        /// The file.
        path: std::path::PathBuf,
        /// Points in it.
        got: usize,
        /// Points needed.
        need: usize,
    },
    /// No parts matched.
    #[error("{root}: no parts in the requested categories and split", root = root.display())]
    Empty {
        /// The dataset root.
        root: std::path::PathBuf,
    },
}

/// Reads a float32 `(N, 3)` point cloud.
pub fn read_point_cloud(path: &Path) -> Result<Vec<[f32; 3]>, PolicyDataError> {
    let err = |message: String| PolicyDataError::PointCloud {
        path: path.into(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| err(e.to_string()))?;
    let shape = npy.shape().to_vec();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(err(format!("shape {shape:?}, expected (N, 3)")));
    }
    let values: Vec<f32> = npy.into_vec().map_err(|e| err(e.to_string()))?;
    Ok(values.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn load_part(
    dir: &CategoryDir,
    category: Category,
    id: &str,
    points: usize,
    spacing: f64,
) -> Result<Option<PolicyPart>, PolicyDataError> {
    let sample = dir.load(id)?;
    let cloud_path = dir.sample_dir(id).join("pointcloud.npy");
    let cloud = read_point_cloud(&cloud_path)?;
    if cloud.len() < points {
        return Err(PolicyDataError::TooFewPoints {
            path: cloud_path,
            got: cloud.len(),
            need: points,
        });
    }
    let normalization = Normalization::of_mesh(&sample.mesh, ScaleSource::Category(category));
    Ok(path_tokens(&sample.trajectory, &normalization, spacing).map(|tokens| PolicyPart {
        category,
        id: id.to_string(),
        points: cloud[..points].to_vec(),
        tokens,
        mesh: Some(normalization.normalize_mesh(&sample.mesh)),
        normalization,
    }))
}

/// Loads `split` of the categories `categories` (all when empty) of the dataset at `root`, with a
/// progress bar. Parts whose path has no directions are skipped.
pub fn load_parts(
    root: &Path,
    split: Split,
    categories: &[Category],
    points: usize,
    spacing: f64,
    limit_per_category: Option<usize>,
) -> Result<Vec<PolicyPart>, PolicyDataError> {
    let mut jobs = Vec::new();
    for dir in open_dataset(root)? {
        let Some(category) = Category::from_name(&dir.name) else {
            continue;
        };
        if !categories.is_empty() && !categories.contains(&category) {
            continue;
        }
        let ids = match split {
            Split::Train => dir.train.clone(),
            Split::Test => dir.test.clone(),
        };
        let take = limit_per_category.unwrap_or(ids.len());
        for id in ids.into_iter().take(take) {
            jobs.push((dir.clone(), category, id));
        }
    }
    if jobs.is_empty() {
        return Err(PolicyDataError::Empty { root: root.into() });
    }
    let bar = ProgressBar::new(jobs.len() as u64).with_style(
        ProgressStyle::with_template("loading parts {bar:30} {pos}/{len} {eta}")
            .expect("a valid template"),
    );
    let parts: Result<Vec<Option<PolicyPart>>, PolicyDataError> = jobs
        .par_iter()
        .progress_with(bar)
        .map(|(dir, category, id)| load_part(dir, *category, id, points, spacing))
        .collect();
    Ok(parts?.into_iter().flatten().collect())
}

/// A training batch in plain arrays: clouds of the parts drawn, and per chunk its part, history
/// and target (all min-max normalised, channels first).
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// (parts, points, 3) flattened.
    pub points: Vec<f32>,
    /// Parts in the batch.
    pub parts: usize,
    /// For every chunk, the index of its part in the batch.
    pub part_of_chunk: Vec<u32>,
    /// For every part of the batch, its index in the parts drawn from.
    pub drawn: Vec<usize>,
    /// (chunks, 28) flattened: the token before the chunk (with the history noise), zeros at
    /// the start of a path.
    pub history: Vec<f32>,
    /// (chunks, local points, 3) flattened: the local patch around each history (empty without
    /// local geometry).
    pub local: Vec<f32>,
    /// (chunks, 28, H) flattened: the chunk's tokens, channels first; past the end of the path
    /// the last token repeats.
    pub target: Vec<f32>,
}

/// What a batch holds and how its histories are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchShape {
    /// Parts drawn.
    pub parts_per_batch: usize,
    /// Chunks drawn from each part.
    pub chunks_per_part: usize,
    /// Tokens per chunk.
    pub chunk_tokens: usize,
    /// Standard deviation of the Gaussian noise added to each history token that is not a
    /// path's start (min-max mapped units; 0: none, and no random numbers drawn for it).
    pub history_noise: f64,
    /// Points of each chunk's local patch (0: none).
    pub local_points: usize,
    /// Targets relative to the history's last pose (`tokens::relative_to_history`).
    pub relative_tokens: bool,
}

/// How often each training part is drawn into a batch, relative to the others: a weight per
/// category (1 for a category not named). Weights all 1 draw as a uniform draw does, with the
/// same random numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct PartWeights {
    /// The running sum of the parts' weights; empty when every weight is 1.
    cumulative: Vec<f64>,
}

impl PartWeights {
    /// The weights of `parts` from `category_weights` (category, weight ≥ 0; at least one part
    /// must keep a positive weight, which `covsim train` checks).
    pub fn of_categories(parts: &[PolicyPart], category_weights: &[(Category, f64)]) -> Self {
        let weight = |p: &PolicyPart| Self::weight_of(p.category, category_weights);
        if parts.iter().all(|p| weight(p) == 1.0) {
            return Self { cumulative: Vec::new() };
        }
        let cumulative = parts
            .iter()
            .scan(0.0, |sum, p| {
                *sum += weight(p);
                Some(*sum)
            })
            .collect();
        Self { cumulative }
    }

    /// The weight of `category` in `category_weights` (1 where it is not named).
    pub fn weight_of(category: Category, category_weights: &[(Category, f64)]) -> f64 {
        category_weights.iter().find(|(c, _)| *c == category).map_or(1.0, |&(_, w)| w)
    }

    /// Every part drawn alike.
    pub fn uniform() -> Self {
        Self { cumulative: Vec::new() }
    }

    /// The index of a part drawn from `rng`, among `n` parts.
    fn draw(&self, n: usize, rng: &mut impl Rng) -> usize {
        match self.cumulative.last() {
            None => rng.random_range(0..n),
            Some(&total) => {
                let u = rng.random::<f64>() * total;
                self.cumulative.partition_point(|&c| c <= u).min(n - 1)
            }
        }
    }
}

/// Draws `shape.parts_per_batch` parts (by `weights`) and `shape.chunks_per_part` chunks of
/// `shape.chunk_tokens` tokens from each.
pub fn draw_batch(parts: &[PolicyPart], weights: &PartWeights, normalizer: &TokenNormalizer, shape: &BatchShape, rng: &mut impl Rng) -> Batch {
    let n_points = parts[0].points.len();
    let chunk_tokens = shape.chunk_tokens;
    let mut batch = Batch {
        points: Vec::with_capacity(shape.parts_per_batch * n_points * 3),
        parts: shape.parts_per_batch,
        part_of_chunk: Vec::new(),
        drawn: Vec::new(),
        history: Vec::new(),
        local: Vec::new(),
        target: Vec::new(),
    };
    for p in 0..shape.parts_per_batch {
        let drawn = weights.draw(parts.len(), rng);
        batch.drawn.push(drawn);
        let part = &parts[drawn];
        batch.points.extend(part.points.iter().flatten());
        let n = part.tokens.len();
        for _ in 0..shape.chunks_per_part {
            let start = rng.random_range(0..n);
            batch.part_of_chunk.push(p as u32);
            let mut history = [0.0; TOKEN_DIM];
            if start > 0 {
                history = normalizer.normalize(&part.tokens[start - 1]);
                if shape.history_noise > 0.0 {
                    for v in &mut history {
                        *v += (shape.history_noise * f64::from(super::schedule::normal(rng))) as f32;
                    }
                }
            }
            batch.history.extend(history);
            if shape.local_points > 0 {
                let centre = history_position(normalizer, &history);
                append_local_patch(&part.points, centre, shape.local_points, &mut batch.local);
            }
            let tokens: Vec<Token> = (0..chunk_tokens)
                .map(|k| {
                    let mut token = normalizer.normalize(&part.tokens[(start + k).min(n - 1)]);
                    if shape.relative_tokens {
                        relative_to_history(&mut token, &history);
                    }
                    token
                })
                .collect();
            for c in 0..TOKEN_DIM {
                batch.target.extend(tokens.iter().map(|t| t[c]));
            }
        }
    }
    batch
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::policy::tokens::absolute_from_history;
    use crate::policy::train::tests::zigzag_part;

    fn shape(relative_tokens: bool, local_points: usize, history_noise: f64) -> BatchShape {
        BatchShape {
            parts_per_batch: 2,
            chunks_per_part: 5,
            chunk_tokens: 4,
            history_noise,
            local_points,
            relative_tokens,
        }
    }

    /// Relative targets mapped back with their batch's history are the absolute targets of the
    /// same draw; local patches are k points per chunk; a path's start keeps its zero history.
    #[test]
    fn relative_targets_local_patches_and_history_noise_are_what_planning_undoes() {
        let parts = vec![zigzag_part(12)];
        let normalizer = TokenNormalizer::fit(parts.iter().flat_map(|p| &p.tokens));
        let draw = |s: &BatchShape| draw_batch(&parts, &PartWeights::uniform(), &normalizer, s, &mut ChaCha8Rng::seed_from_u64(7));
        let (absolute, relative) = (draw(&shape(false, 0, 0.0)), draw(&shape(true, 6, 0.0)));
        assert_eq!(absolute.history, relative.history);
        assert!(absolute.local.is_empty());
        assert_eq!(relative.local.len(), 10 * 6 * 3);
        let h = 4;
        for chunk in 0..10 {
            let history = &relative.history[chunk * TOKEN_DIM..(chunk + 1) * TOKEN_DIM];
            for k in 0..h {
                let token = |b: &Batch| -> Vec<f32> { (0..TOKEN_DIM).map(|c| b.target[(chunk * TOKEN_DIM + c) * h + k]).collect() };
                let mut back = token(&relative);
                absolute_from_history(&mut back, history);
                let want = token(&absolute);
                assert!(back.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-6), "chunk {chunk} token {k}");
            }
        }
        // Without noise every history is the zero start or a token of the path; with noise no
        // history but the start's is.
        let clean: Vec<Token> = parts[0].tokens.iter().map(|t| normalizer.normalize(t)).collect();
        let on_path = |b: &Batch| -> Vec<bool> {
            b.history
                .chunks(TOKEN_DIM)
                .filter(|row| row.iter().any(|&v| v != 0.0))
                .map(|row| clean.iter().any(|t| t.as_slice() == row))
                .collect()
        };
        assert!(on_path(&absolute).iter().all(|&x| x));
        let noisy = on_path(&draw(&shape(false, 0, 0.1)));
        assert!(!noisy.is_empty() && noisy.iter().all(|&x| !x), "{noisy:?}");
    }

    /// A category at weight 3 beside one at 1 fills 3/4 of the draws (binomial, 4000 draws:
    /// σ ≈ 0.007, the tolerance 5σ); weight 0 draws none of it; weights all 1 draw the very
    /// parts a uniform draw does, so a run without weights repeats what it drew before.
    #[test]
    fn category_weights_set_how_often_parts_are_drawn() {
        let mut parts: Vec<PolicyPart> = (0..4).map(|_| zigzag_part(6)).collect();
        for (i, p) in parts.iter_mut().enumerate() {
            p.category = if i < 2 { Category::Windows } else { Category::Cuboids };
        }
        let draws = |weights: &PartWeights| -> Vec<usize> {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            (0..4000).map(|_| weights.draw(parts.len(), &mut rng)).collect()
        };
        let windows_share = |d: &[usize]| d.iter().filter(|&&i| i < 2).count() as f64 / d.len() as f64;
        let tripled = draws(&PartWeights::of_categories(&parts, &[(Category::Windows, 3.0)]));
        assert!((windows_share(&tripled) - 0.75).abs() < 0.035, "{}", windows_share(&tripled));
        assert!((0..4).all(|i| tripled.contains(&i)), "every part is drawn");
        let none = draws(&PartWeights::of_categories(&parts, &[(Category::Windows, 0.0)]));
        assert_eq!(windows_share(&none), 0.0);
        let ones = PartWeights::of_categories(&parts, &[(Category::Windows, 1.0)]);
        assert_eq!(ones, PartWeights::uniform());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let uniform: Vec<usize> = (0..4000).map(|_| rng.random_range(0..parts.len())).collect();
        assert_eq!(draws(&ones), uniform);
    }
}
