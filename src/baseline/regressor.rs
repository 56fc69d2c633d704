//! Set regressors of poses or segments from the point cloud, trained with a Chamfer loss: the
//! paper's Point-Wise baseline (λ = 1, poses without order) and a PaintNet-style segment
//! predictor (λ = 4 consecutive poses per output), ordered afterwards by
//! [`order_segments`](super::order_segments).

use std::path::Path;
use std::time::Instant;

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::chamfer::chamfer_loss;
use super::ordering::{Pose, order_segments};
use crate::dataset::Category;
use crate::geometry::{Normalization, ScaleSource, TriMesh};
use crate::policy::data::PolicyPart;
use crate::policy::denoiser::{Linear, ParamLayout, PointNet, Scope};
use crate::policy::model::{read_json, write_json};
use crate::policy::optim::AdamW;
use crate::policy::tokens::{POSE_DIM, POSES_PER_TOKEN, STROKE_BREAK};
use crate::policy::train::{LossPoint, write_loss_csv};
use crate::policy::weights_file::{read_weights, write_weights};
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

/// The network: PointNet → Linear → ReLU → Linear → `segments` × λ poses, on the policy's
/// hand-differentiated layers (`policy::denoiser`), its parameters in one flat buffer.
pub struct RegressorNet {
    encoder: PointNet,
    hidden: Linear,
    out: Linear,
    layout: ParamLayout,
    config: RegressorConfig,
}

impl RegressorNet {
    /// The network of `config`; its tensors are named `geometry.*`, `hidden.*` and `out.*`.
    pub fn new(config: &RegressorConfig) -> Self {
        let mut layout = ParamLayout::default();
        let mut root = Scope::root(&mut layout);
        let encoder = PointNet::new(&mut root.pp("geometry"), &config.pointnet_widths, config.geometry_dim);
        let hidden = Linear::new(&mut root.pp("hidden"), config.geometry_dim, config.hidden);
        let out = Linear::new(&mut root.pp("out"), config.hidden, config.segments * config.segment_dim());
        Self {
            encoder,
            hidden,
            out,
            layout,
            config: config.clone(),
        }
    }

    /// Where every parameter lies.
    pub fn layout(&self) -> &ParamLayout {
        &self.layout
    }

    /// `parts` clouds [parts, points, 3] → [parts, segments, segment_dim].
    pub fn forward(&self, params: &[f32], points: &[f32], parts: usize) -> Vec<f32> {
        let g = self.encoder.encode(params, points, parts);
        let mut h = self.hidden.forward(params, &g, parts);
        h.iter_mut().for_each(|v| *v = v.max(0.0));
        self.out.forward(params, &h, parts)
    }

    /// The Chamfer loss of the prediction for `parts` clouds against `target` [parts,
    /// segments, segment_dim], and its gradient with respect to every parameter.
    pub fn loss_and_gradient(&self, params: &[f32], points: &[f32], parts: usize, target: &[f32]) -> (f32, Vec<f32>) {
        let (g, cache) = self.encoder.forward(params, points, parts);
        let z = self.hidden.forward(params, &g, parts);
        let h: Vec<f32> = z.iter().map(|v| v.max(0.0)).collect();
        let y = self.out.forward(params, &h, parts);
        let (loss, dy) = chamfer_loss(&y, target, parts, self.config.segment_dim());
        let mut grad = vec![0.0; self.layout.len()];
        let mut dh = self.out.backward(params, &mut grad, &h, &dy, parts, true).expect("input gradient requested");
        dh.iter_mut().zip(&z).for_each(|(d, &z)| {
            if z <= 0.0 {
                *d = 0.0;
            }
        });
        let dg = self.hidden.backward(params, &mut grad, &g, &dh, parts, true).expect("input gradient requested");
        self.encoder.backward(params, &mut grad, &cache, &dg);
        (loss, grad)
    }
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
    std::fs::create_dir_all(out).map_err(|e| PolicyError::File {
        path: out.into(),
        message: e.to_string(),
    })?;
    let net = RegressorNet::new(config);
    let mut params = net.layout().initial_values(options.seed);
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
        let (loss, grad) = net.loss_and_gradient(&params, &points, b, &target);
        adam.step(&mut params, &grad);
        let value = f64::from(loss);
        history.push(LossPoint {
            step: step + 1,
            loss: value,
            wall_s: started.elapsed().as_secs_f64(),
        });
        progress(step + 1, value);
    }
    write_weights(&net.layout().to_tensors(&params, ""), &out.join("model.safetensors"))?;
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
    params: Vec<f32>,
}

impl Regressor {
    /// Loads the regressor in `dir`.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let config: RegressorConfig = read_json(&dir.join("config.json"))?;
        let meta: RegressorMeta = read_json(&dir.join("meta.json"))?;
        let weights = dir.join("model.safetensors");
        let net = RegressorNet::new(&config);
        let params = net.layout().from_tensors(&read_weights(&weights)?, "").map_err(|e| PolicyError::File {
            path: weights.clone(),
            message: format!("{e} (is config.json the one these weights were trained with?)"),
        })?;
        Ok(Self { config, meta, net, params })
    }

    /// The predicted segments for normalised `clouds` (each of `config.points` points),
    /// normalised space, unit directions.
    pub fn predict(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Vec<Vec<Pose>>>, PolicyError> {
        assert!(clouds.iter().all(|c| c.len() == self.config.points), "clouds of the configured size");
        let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
        let values = self.net.forward(&self.params, &flat, clouds.len());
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

    fn tiny_config() -> RegressorConfig {
        RegressorConfig {
            poses_per_segment: 2,
            segments: 3,
            points: 16,
            pointnet_widths: vec![8, 12],
            geometry_dim: 6,
            hidden: 10,
            spacing: 0.05,
            order: true,
        }
    }

    fn random(n: usize, rng: &mut impl Rng) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    #[test]
    fn the_gradient_matches_finite_differences_through_the_whole_network() {
        let config = tiny_config();
        let net = RegressorNet::new(&config);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let params: Vec<f32> = net.layout().initial_values(1).iter().map(|v| v + rng.random_range(-0.1..0.1)).collect();
        let parts = 2;
        let points = random(parts * config.points * 3, &mut rng);
        let target = random(parts * config.segments * config.segment_dim(), &mut rng);
        let (_, grad) = net.loss_and_gradient(&params, &points, parts, &target);
        let loss = |p: &[f32]| f64::from(net.loss_and_gradient(p, &points, parts, &target).0);
        let h = 1e-3;
        let (mut checked, mut worst) = (0, 0.0f64);
        for k in (0..params.len()).step_by(7) {
            let (mut up, mut down) = (params.clone(), params.clone());
            up[k] += h;
            down[k] -= h;
            let numeric = (loss(&up) - loss(&down)) / (2.0 * f64::from(h));
            let error = (numeric - f64::from(grad[k])).abs() / (1.0 + numeric.abs());
            worst = worst.max(error);
            checked += 1;
        }
        // f32 central differences at h = 1e-3 resolve a gradient to about 1e-3 of the loss's scale;
        // a max or a ReLU switching within the step shows as one outlier, not as a pattern.
        assert!(checked > 50 && worst < 2e-2, "{checked} parameters checked, worst relative error {worst}");
    }

    #[test]
    fn the_shipped_paintnet_weights_predict_what_candle_predicted() {
        use candle_core::{DType, Device, Module, Tensor};
        use candle_nn::VarBuilder;
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/paintnet");
        let regressor = Regressor::load(&dir).unwrap();
        let config = &regressor.config;
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let clouds: Vec<Vec<[f32; 3]>> = (0..2)
            .map(|_| (0..config.points).map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]).collect())
            .collect();
        let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
        let ours = regressor.net.forward(&regressor.params, &flat, 2);
        // The candle network the baselines were trained with, on the same file.
        let device = Device::Cpu;
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&[dir.join("model.safetensors")], DType::F32, &device) }.unwrap();
        let encoder = crate::policy::network::PointNetEncoder::new(&config.pointnet_widths, config.geometry_dim, vb.pp("geometry")).unwrap();
        let hidden = candle_nn::linear(config.geometry_dim, config.hidden, vb.pp("hidden")).unwrap();
        let out = candle_nn::linear(config.hidden, config.segments * config.segment_dim(), vb.pp("out")).unwrap();
        let points = Tensor::from_vec(flat, (2, config.points, 3), &device).unwrap();
        let theirs: Vec<f32> = out
            .forward(&hidden.forward(&encoder.forward(&points).unwrap()).unwrap().relu().unwrap())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(ours.len(), theirs.len());
        let worst = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        // Different summation orders of the same f32 products: a few ulps of values of order 1.
        assert!(worst < 1e-4, "largest difference {worst}");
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
            mesh: None,
        };
        let pairs = target_segments(&part, 2);
        assert_eq!(pairs.len(), 4);
        assert_eq!((pairs[0][0], pairs[0][6], pairs[1][0]), (0.0, 1.0, 2.0));
        let poses = target_segments(&part, 1);
        assert_eq!(poses.len(), 8);
        assert_eq!(poses[0].len(), 6);
    }
}
