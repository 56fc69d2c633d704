//! `covsim dataset generate`: procedural parts, expert demonstrations, point clouds and splits,
//! written in the PaintNet layout ([`super::layout`]). Parts are generated in parallel; every
//! part draws from its own random stream (seed, category, index), so the same seed gives
//! byte-identical files whatever the thread count or the categories asked for.

use std::path::Path;

use indicatif::ProgressBar;
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use super::Category;
use super::expert::{ExpertOptions, plan_expert_path};
use super::layout::DatasetError;
use super::parts::PartParams;
use super::splits::{GeometryShift, geometry_features, geometry_shift, train_test_split};
use crate::atomic_write::{write_atomically, write_json_atomically};
use crate::geometry::{
    Normalization, PointCloudOptions, ScaleSource, TriMesh, sample_point_cloud, save_obj,
};
use crate::trajectory::{PathWriteOptions, Trajectory, write_path};
use crate::units::LengthUnit;

/// Options of [`generate_dataset`].
#[derive(Debug, Clone, PartialEq)]
pub struct GenerateOptions {
    /// Parts per category.
    pub per_category: usize,
    /// The categories to generate.
    pub categories: Vec<Category>,
    /// The seed of everything.
    pub seed: u64,
    /// The expert planner's settings.
    pub expert: ExpertOptions,
    /// Longest mesh edge, in normalised units (× the category scale).
    pub mesh_edge_normalised: f64,
    /// Point cloud size and oversampling (its seed is derived per part).
    pub point_cloud: PointCloudOptions,
    /// Share of parts in the training split.
    pub train_share: f64,
    /// Share of the test split marked geometry-shifted.
    pub shifted_share: f64,
}

impl Default for GenerateOptions {
    fn default() -> Self {
        Self {
            per_category: 100,
            categories: Category::ALL.to_vec(),
            seed: 0,
            expert: ExpertOptions::default(),
            mesh_edge_normalised: 0.04,
            point_cloud: PointCloudOptions {
                num_points: 5120,
                oversampling: 2,
                seed: 0,
            },
            train_share: 0.8,
            shifted_share: 0.2,
        }
    }
}

/// One generated part, in metres.
pub struct GeneratedPart {
    /// The generator's parameters.
    pub params: PartParams,
    /// The surface mesh.
    pub mesh: TriMesh,
    /// The expert demonstration.
    pub trajectory: Trajectory,
    /// The point cloud, normalised by the category scale.
    pub point_cloud: Vec<Point3<f64>>,
}

/// What [`generate_dataset`] wrote, per category.
#[derive(Debug, Clone, Serialize)]
pub struct CategorySummary {
    /// The category.
    pub category: Category,
    /// Parts written.
    pub parts: usize,
    /// Training parts.
    pub train: usize,
    /// Test parts.
    pub test: usize,
    /// Test parts marked geometry-shifted.
    pub shifted: usize,
}

fn part_rng(seed: u64, category: Category, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cat = Category::ALL
        .iter()
        .position(|c| *c == category)
        .expect("a listed category") as u64;
    rng.set_stream((cat << 32) | index as u64);
    rng
}

/// The id of part `index`: zero-padded so that names sort in index order.
pub fn part_id(index: usize) -> String {
    format!("{index:05}")
}

/// Generates part `index` of `category`.
pub fn generate_part(category: Category, index: usize, options: &GenerateOptions) -> GeneratedPart {
    let mut rng = part_rng(options.seed, category, index);
    let params = PartParams::sample(category, &mut rng);
    let solid = params.build();
    let mesh = solid.to_mesh(options.mesh_edge_normalised * category.scale_m());
    let trajectory = plan_expert_path(&solid, category, &options.expert);
    let norm = Normalization::of_mesh(&mesh, ScaleSource::Category(category));
    let cloud_options = PointCloudOptions {
        seed: rand::Rng::random(&mut rng),
        ..options.point_cloud
    };
    let point_cloud = sample_point_cloud(&norm.normalize_mesh(&mesh), &cloud_options);
    GeneratedPart {
        params,
        mesh,
        trajectory,
        point_cloud,
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.into(),
        source,
    }
}

/// Writes a JSON value atomically.
fn write_json(path: &Path, value: &impl Serialize) -> Result<(), DatasetError> {
    write_json_atomically(path, value).map_err(io_error(path))
}

/// Writes a float32 `(N, 3)` NPY point cloud atomically.
pub fn write_point_cloud(path: &Path, points: &[Point3<f64>]) -> Result<(), DatasetError> {
    use npyz::WriterBuilder;
    let mut buf = std::io::Cursor::new(Vec::new());
    (|| -> std::io::Result<()> {
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[points.len() as u64, 3])
            .writer(&mut buf)
            .begin_nd()?;
        for p in points {
            w.extend(p.iter().map(|&c| c as f32))?;
        }
        w.finish()
    })()
    .map_err(io_error(path))?;
    write_atomically(path, |w| w.write_all(buf.get_ref())).map_err(io_error(path))
}

fn write_part(category_dir: &Path, id: &str, part: &GeneratedPart) -> Result<(), DatasetError> {
    let dir = category_dir.join(id);
    std::fs::create_dir_all(&dir).map_err(io_error(&dir))?;
    save_obj(
        &part.mesh,
        &dir.join(format!("{id}.obj")),
        LengthUnit::Millimetre,
    )?;
    write_path(
        &part.trajectory,
        &dir.join("trajectory.txt"),
        &PathWriteOptions::default(),
    )?;
    write_point_cloud(&dir.join("pointcloud.npy"), &part.point_cloud)?;
    write_json(&dir.join("part.json"), &part.params)
}

/// Generates and writes the dataset under `out`, ticking `progress` once per part.
pub fn generate_dataset(
    out: &Path,
    options: &GenerateOptions,
    progress: Option<&ProgressBar>,
) -> Result<Vec<CategorySummary>, DatasetError> {
    let mut summaries = Vec::new();
    for &category in &options.categories {
        let dir = out.join(category.name());
        std::fs::create_dir_all(&dir).map_err(io_error(&dir))?;
        let features = (0..options.per_category)
            .into_par_iter()
            .map(|index| {
                let part = generate_part(category, index, options);
                write_part(&dir, &part_id(index), &part)?;
                if let Some(p) = progress {
                    p.inc(1);
                }
                Ok((part_id(index), geometry_features(&part.mesh)))
            })
            .collect::<Result<Vec<_>, DatasetError>>()?;
        let ids: Vec<String> = features.iter().map(|(id, _)| id.clone()).collect();
        let split_seed = options.seed
            ^ (0x5eed_0000
                + Category::ALL
                    .iter()
                    .position(|c| *c == category)
                    .unwrap_or(0) as u64);
        let (train, test) = train_test_split(&ids, options.train_share, split_seed);
        let by_id: std::collections::HashMap<&String, [f64; 5]> =
            features.iter().map(|(i, f)| (i, *f)).collect();
        let feature_of = |id: &String| by_id[id];
        let train_features: Vec<[f64; 5]> = train.iter().map(feature_of).collect();
        let test_features: Vec<(String, [f64; 5])> =
            test.iter().map(|id| (id.clone(), feature_of(id))).collect();
        let shift: GeometryShift =
            geometry_shift(&train_features, &test_features, options.shifted_share);
        write_json(&dir.join("train_split.json"), &train)?;
        write_json(&dir.join("test_split.json"), &test)?;
        write_json(&dir.join("geometry_shift.json"), &shift)?;
        summaries.push(CategorySummary {
            category,
            parts: ids.len(),
            train: train.len(),
            test: test.len(),
            shifted: shift.shifted.len(),
        });
    }
    Ok(summaries)
}
