//! Seeded procedural parts, one generator per category, all rectilinear solids ([`CellGrid`]).
//!
//! Frame of every part (metres): x to the right, y up, z towards the gun (the front); the
//! bounding box is centred on the origin. Parameter ranges are documented on each `*Params`
//! type and in `docs/dataset.md`.

mod containers;
mod cuboids;
mod shelves;
mod windows;

use nalgebra::Point3;
use rand::Rng;
use serde::{Deserialize, Serialize};

pub use containers::ContainerParams;
pub use cuboids::CuboidParams;
pub use shelves::ShelfParams;
pub use windows::WindowParams;

use super::{Category, CellGrid};

/// The parameters of one procedural part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "category", rename_all = "lowercase")]
pub enum PartParams {
    /// A window frame.
    Windows(WindowParams),
    /// A box.
    Cuboids(CuboidParams),
    /// An open-front cabinet.
    Shelves(ShelfParams),
    /// An open-top tub.
    Containers(ContainerParams),
}

impl PartParams {
    /// Draws the parameters of a part of `category`.
    pub fn sample(category: Category, rng: &mut impl Rng) -> Self {
        match category {
            Category::Windows => Self::Windows(WindowParams::sample(rng)),
            Category::Cuboids => Self::Cuboids(CuboidParams::sample(rng)),
            Category::Shelves => Self::Shelves(ShelfParams::sample(rng)),
            Category::Containers => Self::Containers(ContainerParams::sample(rng)),
        }
    }

    /// The category.
    pub fn category(&self) -> Category {
        match self {
            Self::Windows(_) => Category::Windows,
            Self::Cuboids(_) => Category::Cuboids,
            Self::Shelves(_) => Category::Shelves,
            Self::Containers(_) => Category::Containers,
        }
    }

    /// The solid.
    pub fn build(&self) -> CellGrid {
        match self {
            Self::Windows(p) => p.build(),
            Self::Cuboids(p) => p.build(),
            Self::Shelves(p) => p.build(),
            Self::Containers(p) => p.build(),
        }
    }
}

/// An axis-aligned box from its centre and full sizes.
fn centred_box(centre: [f64; 3], size: [f64; 3]) -> (Point3<f64>, Point3<f64>) {
    let lo = [0, 1, 2].map(|k| centre[k] - size[k] / 2.0);
    let hi = [0, 1, 2].map(|k| centre[k] + size[k] / 2.0);
    (Point3::from(lo), Point3::from(hi))
}

/// Centres of `n` equal openings across an inner span, separated by bars of width `bar`, and the
/// opening width: the layout of panes, cavities and compartments.
fn openings(span: f64, n: usize, bar: f64) -> (Vec<f64>, f64) {
    let width = (span - bar * (n as f64 - 1.0)) / n as f64;
    let centres = (0..n)
        .map(|i| -span / 2.0 + width / 2.0 + i as f64 * (width + bar))
        .collect();
    (centres, width)
}

/// `drawn` reduced until `fits` accepts it (0 always fits): bar and board counts that leave no
/// opening too small.
fn largest_fitting(drawn: usize, fits: impl Fn(usize) -> bool) -> usize {
    (1..=drawn).rev().find(|&n| fits(n)).unwrap_or(0)
}

/// A value drawn uniformly from `[lo, hi]`, rounded to the millimetre so files stay short.
fn uniform_mm(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    (rng.random_range(lo..=hi) * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn every_category_builds_closed_solids_of_the_right_size() {
        for category in Category::ALL {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let mut radii = Vec::new();
            for _ in 0..40 {
                let params = PartParams::sample(category, &mut rng);
                assert_eq!(params.category(), category);
                let solid = params.build();
                assert!(solid.volume() > 0.0);
                let mesh = solid.to_mesh(0.05);
                let c = mesh.vertex_mean();
                radii.push(
                    mesh.vertices()
                        .iter()
                        .map(|v| (v - c).norm())
                        .fold(0.0, f64::max),
                );
            }
            // The mean part radius lands within 20 % of the real datasets' category scale.
            let mean = radii.iter().sum::<f64>() / radii.len() as f64;
            let scale = category.scale_m();
            assert!(
                (mean / scale - 1.0).abs() < 0.2,
                "{category:?}: mean radius {mean:.3} m vs scale {scale:.3} m"
            );
        }
    }

    #[test]
    fn openings_tile_the_span() {
        let (c, w) = openings(1.0, 3, 0.1);
        assert!((w - 0.8 / 3.0).abs() < 1e-12);
        assert!((c[0] - (-0.5 + w / 2.0)).abs() < 1e-12);
        assert!((c[2] + w / 2.0 - 0.5).abs() < 1e-12);
    }
}
