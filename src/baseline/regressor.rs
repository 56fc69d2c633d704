//! Set regressors of poses or segments from the point cloud, trained with a Chamfer loss: the
//! paper's Point-Wise baseline (λ = 1, poses without order) and a PaintNet-style segment
//! predictor (λ = 4 consecutive poses per output), ordered afterwards by
//! [`order_segments`](super::order_segments).

use std::path::Path;
use std::time::Instant;

use candle_core::{D, DType, Device, Tensor};
use candle_nn::{Linear, Module, VarBuilder, VarMap};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::ordering::{Pose, order_segments};
use crate::dataset::Category;
use crate::geometry::{Normalization, ScaleSource, TriMesh};
use crate::policy::data::PolicyPart;
use crate::policy::model::{read_json, write_json};
use crate::policy::network::PointNetEncoder;
use crate::policy::tokens::{POSE_DIM, POSES_PER_TOKEN, STROKE_BREAK};
use crate::policy::candle_vars::FlatVars;
use crate::policy::optim::AdamW;
use crate::policy::train::{LossPoint, save_tensors, write_loss_csv};
use crate::policy::{PolicyError, normalised_cloud};
use crate::trajectory::Trajectory;

/// Settings of a regressor (saved as config.json beside its weights).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegressorConfig {
    /// Poses per predicted segment λ: 1 is Point-Wise, 4 PaintNet's segments.
    pub poses_per_segment: usize,
    /// Segments predicted per part.
    pub segments: usize,
    /// Input points per cloud.
    pub points: usize,
    /// PointNet widths.
    pub pointnet_widths: Vec<usize>,
    /// Geometry feature size.
    pub geometry_dim: usize,
    /// Hidden width of the decoder.
    pub hidden: usize,
    /// Resampling spacing of the demonstrations, normalised units (the policy's).
    pub spacing: f64,
    /// Order the predicted segments by [`order_segments`] (PaintNet's post-processing); without
    /// it they are used in the network's output order (the paper's Point-Wise protocol).
    #[serde(default = "ordered")]
    pub order: bool,
}

fn ordered() -> bool {
    true
}

impl RegressorConfig {
    /// The paper's Point-Wise baseline: 1024 poses, no order.
    pub fn point_wise() -> Self {
        Self {
            poses_per_segment: 1,
            segments: 1024,
            order: false,
            ..Self::paintnet()
        }
    }

    /// PaintNet-style segments of λ = 4 poses, 256 of them (1024 poses).
    pub fn paintnet() -> Self {
        Self {
            poses_per_segment: POSES_PER_TOKEN,
            segments: 256,
            points: 1024,
            pointnet_widths: vec![64, 128, 256],
            geometry_dim: 256,
            hidden: 256,
            spacing: 0.05,
            order: true,
        }
    }

    /// Numbers per segment: λ × (position, direction).
    pub fn segment_dim(&self) -> usize {
        self.poses_per_segment * 6
    }
}

/// The network: PointNet → MLP → `segments` × λ poses.
pub struct RegressorNet {
    encoder: PointNetEncoder,
    hidden: Linear,
    out: Linear,
    config: RegressorConfig,
}

impl RegressorNet {
    /// Builds the network's variables in `vb`.
    pub fn new(config: &RegressorConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            encoder: PointNetEncoder::new(&config.pointnet_widths, config.geometry_dim, vb.pp("geometry"))?,
            hidden: candle_nn::linear(config.geometry_dim, config.hidden, vb.pp("hidden"))?,
            out: candle_nn::linear(config.hidden, config.segments * config.segment_dim(), vb.pp("out"))?,
            config: config.clone(),
        })
    }

    /// (B, points, 3) → (B, segments, segment_dim).
    pub fn forward(&self, points: &Tensor) -> candle_core::Result<Tensor> {
        let g = self.encoder.forward(points)?;
        let h = self.hidden.forward(&g)?.relu()?;
        let b = points.dim(0)?;
        self.out.forward(&h)?.reshape((b, self.config.segments, self.config.segment_dim()))
    }
}

/// Symmetric Chamfer loss between sets: mean over `pred` (B, N, D) of the squared distance to
/// the nearest of `target` (B, M, D), plus the same the other way.
pub fn chamfer_loss(pred: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    let pp = pred.sqr()?.sum_keepdim(D::Minus1)?; // (B, N, 1)
    let tt = target.sqr()?.sum_keepdim(D::Minus1)?.transpose(1, 2)?; // (B, 1, M)
    let cross = pred.matmul(&target.transpose(1, 2)?.contiguous()?)?; // (B, N, M)
    let d = (pp.broadcast_add(&tt)? - (cross * 2.0)?)?.relu()?;
    d.min(D::Minus1)?.mean_all()? + d.min(1)?.mean_all()?
}

/// The demonstration of `part` as segments of λ poses (position, direction), normalised space.
fn target_segments(part: &PolicyPart, lambda: usize) -> Vec<Vec<f32>> {
    let poses: Vec<&[f32]> = part
        .tokens
        .iter()
        .flat_map(|t| (0..POSES_PER_TOKEN).map(move |k| &t[k * POSE_DIM..k * POSE_DIM + 6]))
        .collect();
    poses.chunks(lambda).filter(|c| c.len() == lambda).map(|c| c.concat()).collect()
}

/// Training options of a regressor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegressorTrainOptions {
    /// Optimiser steps.
    pub steps: usize,
    /// Parts per batch.
    pub parts_per_batch: usize,
    /// Learning rate (AdamW).
    pub learning_rate: f64,
    /// Seed of initialisation and batches.
    pub seed: u64,
}

impl Default for RegressorTrainOptions {
    fn default() -> Self {
        Self {
            steps: 2000,
            parts_per_batch: 16,
            learning_rate: 1e-3,
            seed: 0,
        }
    }
}

/// What a regressor's training did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegressorMeta {
    /// Training parts.
    pub parts: usize,
    /// Categories trained on.
    pub categories: Vec<String>,
    /// The options.
    pub options: RegressorTrainOptions,
    /// Mean loss of the first and the last 50 steps.
    pub loss_first_last: (f64, f64),
    /// Wall time, s.
    pub wall_s: f64,
}

/// Trains a regressor on `parts` into `out` (config.json, meta.json, model.safetensors,
/// loss.csv); `progress(step, loss)` after every step.
pub fn train_regressor(
    parts: &[PolicyPart],
    config: &RegressorConfig,
    options: &RegressorTrainOptions,
    out: &Path,
    progress: impl Fn(usize, f64),
) -> Result<RegressorMeta, PolicyError> {
    let ctx = PolicyError::candle;
    std::fs::create_dir_all(out).map_err(|e| PolicyError::File {
        path: out.into(),
        message: e.to_string(),
    })?;
    let device = Device::Cpu;
    let varmap = VarMap::new();
    let net = RegressorNet::new(config, VarBuilder::from_varmap(&varmap, DType::F32, &device)).map_err(ctx("building"))?;
    let vars = FlatVars::new(&varmap);
    let mut params = vars.layout().initial_values(options.seed);
    vars.set(&params).map_err(ctx("initialising"))?;
    let mut adam = AdamW::new(params.len(), options.learning_rate, 0.0);
    let targets: Vec<Vec<Vec<f32>>> = parts.iter().map(|p| target_segments(p, config.poses_per_segment)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed.wrapping_add(1));
    let started = Instant::now();
    let mut history: Vec<LossPoint> = Vec::new();
    let (b, n, dim) = (options.parts_per_batch, config.segments, config.segment_dim());
    for step in 0..options.steps {
        let mut points: Vec<f32> = Vec::with_capacity(b * config.points * 3);
        let mut target: Vec<f32> = Vec::with_capacity(b * n * dim);
        for _ in 0..b {
            let i = rng.random_range(0..parts.len());
            points.extend(parts[i].points[..config.points].iter().flatten());
            // As many demonstration segments as outputs, drawn without order.
            for _ in 0..n {
                target.extend_from_slice(&targets[i][rng.random_range(0..targets[i].len())]);
            }
        }
        let points = Tensor::from_vec(points, (b, config.points, 3), &device).map_err(ctx("points"))?;
        let target = Tensor::from_vec(target, (b, n, dim), &device).map_err(ctx("targets"))?;
        let loss = net.forward(&points).and_then(|p| chamfer_loss(&p, &target)).map_err(ctx("forward"))?;
        let grads = loss.backward().map_err(ctx("backward"))?;
        adam.step(&mut params, &vars.gradient(&grads).map_err(ctx("backward"))?);
        vars.set(&params).map_err(ctx("optimiser step"))?;
        let value = f64::from(loss.to_scalar::<f32>().map_err(ctx("loss"))?);
        history.push(LossPoint {
            step: step + 1,
            loss: value,
            wall_s: started.elapsed().as_secs_f64(),
        });
        progress(step + 1, value);
    }
    save_tensors(&vars.tensors(), &out.join("model.safetensors"))?;
    write_loss_csv(&out.join("loss.csv"), &history)?;
    let mean = |s: &[LossPoint]| s.iter().map(|p| p.loss).sum::<f64>() / s.len().max(1) as f64;
    let k = history.len().min(50);
    let mut categories: Vec<String> = parts.iter().map(|p| p.category.name().to_string()).collect();
    categories.sort();
    categories.dedup();
    let meta = RegressorMeta {
        parts: parts.len(),
        categories,
        options: options.clone(),
        loss_first_last: (mean(&history[..k]), mean(&history[history.len() - k..])),
        wall_s: started.elapsed().as_secs_f64(),
    };
    write_json(&out.join("config.json"), config)?;
    write_json(&out.join("meta.json"), &meta)?;
    Ok(meta)
}

/// A trained regressor, ready to plan.
pub struct Regressor {
    /// Its settings.
    pub config: RegressorConfig,
    /// What training recorded.
    pub meta: RegressorMeta,
    net: RegressorNet,
    device: Device,
}

impl Regressor {
    /// Loads the regressor in `dir`.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let config: RegressorConfig = read_json(&dir.join("config.json"))?;
        let meta: RegressorMeta = read_json(&dir.join("meta.json"))?;
        let weights = dir.join("model.safetensors");
        let device = Device::Cpu;
        // SAFETY: the file is mapped read-only and not modified while the regressor lives.
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&[&weights], DType::F32, &device) }
            .map_err(PolicyError::candle(weights.display().to_string()))?;
        let net = RegressorNet::new(&config, vb).map_err(PolicyError::candle(weights.display().to_string()))?;
        Ok(Self { config, meta, net, device })
    }

    /// The predicted segments for normalised `clouds`, normalised space, unit directions.
    pub fn predict(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Vec<Vec<Pose>>>, PolicyError> {
        let ctx = PolicyError::candle;
        let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
        let points = Tensor::from_vec(flat, (clouds.len(), self.config.points, 3), &self.device).map_err(ctx("clouds"))?;
        let out = self.net.forward(&points).map_err(ctx("forward"))?;
        let values: Vec<f32> = out.flatten_all().and_then(|t| t.to_vec1()).map_err(ctx("output"))?;
        let lambda = self.config.poses_per_segment;
        Ok(values
            .chunks(self.config.segments * self.config.segment_dim())
            .map(|part| {
                part.chunks(self.config.segment_dim())
                    .map(|s| {
                        s.chunks(6)
                            .take(lambda)
                            .map(|p| {
                                let v = |i: usize| f64::from(p[i]);
                                let d = Vector3::new(v(3), v(4), v(5));
                                let d = if d.norm() > 1e-6 { d.normalize() } else { -Vector3::z() };
                                (Point3::new(v(0), v(1), v(2)), d)
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect())
    }

    /// A path for `mesh` (part frame, metres) of `category`: predicted segments, ordered and
    /// stitched when `order` (default: the model's setting), else in output order with a new
    /// stroke at every long step; `None` if nothing was predicted.
    pub fn plan_mesh(&self, mesh: &TriMesh, category: Category, seed: u64, order: Option<bool>) -> Result<Option<Trajectory>, PolicyError> {
        let normalization = Normalization::of_mesh(mesh, ScaleSource::Category(category));
        let cloud = normalised_cloud(mesh, &normalization, self.config.points, seed);
        let segments = self.predict(&[cloud])?.pop().unwrap_or_default();
        let break_distance = STROKE_BREAK * self.config.spacing;
        let (poses, strokes) = if order.unwrap_or(self.config.order) {
            order_segments(&segments, break_distance)
        } else {
            in_output_order(&segments, break_distance)
        };
        if poses.is_empty() {
            return Ok(None);
        }
        let points = poses.iter().map(|(p, _)| normalization.to_part_frame(p)).collect();
        let dirs = poses.iter().map(|(_, d)| *d).collect();
        Ok(Trajectory::new(points, Some(dirs), strokes).ok())
    }
}

/// The segments' poses in the network's output order, a new stroke at every step longer than
/// `break_distance`.
fn in_output_order(segments: &[Vec<Pose>], break_distance: f64) -> (Vec<Pose>, Vec<u32>) {
    let poses: Vec<Pose> = segments.iter().flatten().copied().collect();
    let mut strokes = Vec::with_capacity(poses.len());
    let mut stroke = 0u32;
    for (i, p) in poses.iter().enumerate() {
        if i > 0 && (p.0 - poses[i - 1].0).norm() > break_distance {
            stroke += 1;
        }
        strokes.push(stroke);
    }
    (poses, strokes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chamfer_loss_is_zero_for_the_same_set_in_another_order_and_matches_a_hand_value() {
        let device = Device::Cpu;
        let a = Tensor::from_vec(vec![0f32, 0.0, 1.0, 0.0, 0.0, 2.0], (1, 3, 2), &device).unwrap();
        let shuffled = Tensor::from_vec(vec![0f32, 2.0, 0.0, 0.0, 1.0, 0.0], (1, 3, 2), &device).unwrap();
        let zero = chamfer_loss(&a, &shuffled).unwrap().to_scalar::<f32>().unwrap();
        assert!(zero.abs() < 1e-6, "{zero}");
        // pred {(0,0)}, target {(0,1), (3,0)}: pred→target 1; target→pred (1 + 9) / 2 = 5.
        let p = Tensor::from_vec(vec![0f32, 0.0], (1, 1, 2), &device).unwrap();
        let t = Tensor::from_vec(vec![0f32, 1.0, 3.0, 0.0], (1, 2, 2), &device).unwrap();
        let v = chamfer_loss(&p, &t).unwrap().to_scalar::<f32>().unwrap();
        assert!((v - 6.0).abs() < 1e-5, "{v}");
    }

    #[test]
    fn chamfer_training_pulls_free_points_onto_a_target_set() {
        // The loss's gradient flows through the minima: 8 free points fitted to 8 targets.
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
        let free = vb.get_with_hints((1, 8, 2), "free", candle_nn::Init::Const(0.0)).unwrap();
        let vars = FlatVars::new(&varmap);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut params: Vec<f32> = (0..16).map(|_| rng.random_range(-1.0..1.0)).collect();
        vars.set(&params).unwrap();
        let target: Vec<f32> = (0..8).flat_map(|i| [(i as f32 / 7.0) * 2.0 - 1.0, 0.5]).collect();
        let target = Tensor::from_vec(target, (1, 8, 2), &device).unwrap();
        let mut adam = AdamW::new(16, 0.05, 0.0);
        let first = chamfer_loss(&free, &target).unwrap().to_scalar::<f32>().unwrap();
        for _ in 0..300 {
            let loss = chamfer_loss(&free, &target).unwrap();
            adam.step(&mut params, &vars.gradient(&loss.backward().unwrap()).unwrap());
            vars.set(&params).unwrap();
        }
        let last = chamfer_loss(&free, &target).unwrap().to_scalar::<f32>().unwrap();
        assert!(last < 0.05 * first, "{first} → {last}");
    }

    #[test]
    fn segments_of_a_demonstration_keep_consecutive_poses_together() {
        let mut token = [0f32; crate::policy::tokens::TOKEN_DIM];
        for k in 0..POSES_PER_TOKEN {
            token[k * POSE_DIM] = k as f32;
        }
        let part = PolicyPart {
            category: Category::Cuboids,
            id: "0".into(),
            points: vec![],
            tokens: vec![token, token],
            normalization: Normalization {
                center_m: [0.0; 3],
                scale_m: 1.0,
            },
        };
        let pairs = target_segments(&part, 2);
        assert_eq!(pairs.len(), 4);
        assert_eq!((pairs[0][0], pairs[0][6], pairs[1][0]), (0.0, 1.0, 2.0));
        let poses = target_segments(&part, 1);
        assert_eq!(poses.len(), 8);
        assert_eq!(poses[0].len(), 6);
    }
}
