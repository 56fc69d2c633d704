//! Train/test splits and the paper's geometry-shift split: test parts far (in Mahalanobis
//! distance, in a geometric feature space fitted on the training parts) from the training set.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::geometry::TriMesh;

/// Names of the entries of [`geometry_features`].
pub const FEATURE_NAMES: [&str; 5] = ["size_x_m", "size_y_m", "size_z_m", "area_m2", "volume_m3"];

/// The geometric features of a part: bounding-box size, surface area and enclosed volume
/// (divergence theorem; meaningful for closed meshes).
pub fn geometry_features(mesh: &TriMesh) -> [f64; 5] {
    let (lo, hi) = mesh.bounds();
    let volume = mesh.signed_volume();
    [
        hi.x - lo.x,
        hi.y - lo.y,
        hi.z - lo.z,
        mesh.total_area(),
        volume.abs(),
    ]
}

/// Splits `ids` into train and test at random (seeded): `train_share` of them, rounded, train.
/// Both lists come back sorted.
pub fn train_test_split(ids: &[String], train_share: f64, seed: u64) -> (Vec<String>, Vec<String>) {
    let mut shuffled = ids.to_vec();
    shuffled.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let n_train = ((ids.len() as f64) * train_share).round() as usize;
    let mut test = shuffled.split_off(n_train.min(ids.len()));
    shuffled.sort();
    test.sort();
    (shuffled, test)
}

/// The geometry-shift split of a test set, as saved in `geometry_shift.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeometryShift {
    /// The feature names.
    pub features: Vec<String>,
    /// Mean of the training features.
    pub train_mean: Vec<f64>,
    /// Test ids close to the training distribution.
    pub in_domain: Vec<String>,
    /// Test ids farthest from it (the shifted subset).
    pub shifted: Vec<String>,
    /// Mahalanobis distance of every test id, in the order of `test_ids`.
    pub test_ids: Vec<String>,
    /// The distances.
    pub mahalanobis: Vec<f64>,
}

/// Marks the `shifted_share` of test parts farthest from the training parts as shifted.
///
/// The covariance gets a small ridge (1e-9 of its trace) so that a constant feature does not
/// make it singular.
pub fn geometry_shift(
    train: &[[f64; 5]],
    test: &[(String, [f64; 5])],
    shifted_share: f64,
) -> GeometryShift {
    let d = FEATURE_NAMES.len();
    let n = train.len().max(1) as f64;
    let mean = DVector::from_fn(d, |k, _| train.iter().map(|f| f[k]).sum::<f64>() / n);
    let mut cov = DMatrix::zeros(d, d);
    for f in train {
        let x = DVector::from_column_slice(f) - &mean;
        cov += &x * x.transpose();
    }
    cov /= (n - 1.0).max(1.0);
    let ridge = 1e-9 * cov.trace().max(1e-12);
    for k in 0..d {
        cov[(k, k)] += ridge;
    }
    let inv = cov.try_inverse().unwrap_or_else(|| DMatrix::identity(d, d));
    let distances: Vec<f64> = test
        .iter()
        .map(|(_, f)| {
            let x = DVector::from_column_slice(f) - &mean;
            (x.transpose() * &inv * &x)[(0, 0)].max(0.0).sqrt()
        })
        .collect();
    let mut order: Vec<usize> = (0..test.len()).collect();
    order.sort_by(|&a, &b| distances[b].total_cmp(&distances[a]).then(a.cmp(&b)));
    let n_shifted = ((test.len() as f64) * shifted_share).round() as usize;
    let mut shifted: Vec<String> = order[..n_shifted]
        .iter()
        .map(|&i| test[i].0.clone())
        .collect();
    let mut in_domain: Vec<String> = order[n_shifted..]
        .iter()
        .map(|&i| test[i].0.clone())
        .collect();
    shifted.sort();
    in_domain.sort();
    GeometryShift {
        features: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
        train_mean: mean.iter().copied().collect(),
        in_domain,
        shifted,
        test_ids: test.iter().map(|(id, _)| id.clone()).collect(),
        mahalanobis: distances,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_disjoint_seeded_and_sized() {
        let ids: Vec<String> = (0..50).map(|i| format!("{i:03}")).collect();
        let (train, test) = train_test_split(&ids, 0.8, 1);
        assert_eq!((train.len(), test.len()), (40, 10));
        assert!(train.iter().all(|t| !test.contains(t)));
        assert_eq!(
            train_test_split(&ids, 0.8, 1),
            (train.clone(), test.clone())
        );
        assert_ne!(train_test_split(&ids, 0.8, 2).1, test);
    }

    #[test]
    fn outliers_are_the_shifted_ones() {
        // Training features on a unit spread; one test part 10σ out along x, the rest central.
        let train: Vec<[f64; 5]> = (0..100)
            .map(|i| {
                [
                    1.0 + 0.1 * ((i % 10) as f64 - 4.5),
                    2.0 + 0.01 * (i / 10) as f64,
                    0.5,
                    3.0 + 0.001 * i as f64,
                    0.1 + 0.002 * ((i * 7) % 13) as f64,
                ]
            })
            .collect();
        let mut test: Vec<(String, [f64; 5])> =
            (0..9).map(|i| (format!("in{i}"), train[i * 11])).collect();
        test.push(("far".into(), [5.0, 2.05, 0.5, 3.05, 0.11]));
        let s = geometry_shift(&train, &test, 0.2);
        assert_eq!(s.shifted.len(), 2);
        assert!(s.shifted.contains(&"far".to_string()));
        assert_eq!(s.in_domain.len(), 8);
        let far = s.test_ids.iter().position(|i| i == "far").unwrap();
        assert!(s.mahalanobis[far] > 10.0);
    }
}
