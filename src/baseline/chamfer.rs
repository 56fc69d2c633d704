//! The symmetric Chamfer loss between predicted and demonstrated sets, and its gradient.
//!
//! The loss is the mean over the predictions of the squared distance to the nearest target,
//! plus the mean over the targets of the squared distance to the nearest prediction. Its
//! gradient flows through the minima only: each prediction is pulled towards its nearest
//! target, and towards every target whose nearest prediction it is. Distances are computed as
//! differences (not as |p|² + |t|² − 2p·t), so they are never negative and ties are rare.

/// The loss and its gradient with respect to `pred`, for `batch` sets of vectors of `dim`
/// numbers: `pred` [batch, N, dim] against `target` [batch, M, dim]. Ties go to the first
/// nearest. An empty side contributes nothing.
pub fn chamfer_loss(pred: &[f32], target: &[f32], batch: usize, dim: usize) -> (f32, Vec<f32>) {
    assert!(batch > 0 && dim > 0 && pred.len() % (batch * dim) == 0 && target.len() % (batch * dim) == 0, "whole sets");
    let (n, m) = (pred.len() / (batch * dim), target.len() / (batch * dim));
    let mut grad = vec![0.0f32; pred.len()];
    if n == 0 || m == 0 {
        return (0.0, grad);
    }
    let (w_pred, w_target) = (1.0 / (batch * n) as f32, 1.0 / (batch * m) as f32);
    let squared = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>();
    let (mut to_target, mut to_pred) = (0.0f64, 0.0f64);
    let mut nearest_pred = vec![(f32::INFINITY, 0usize); m];
    for b in 0..batch {
        let p_set = &pred[b * n * dim..(b + 1) * n * dim];
        let t_set = &target[b * m * dim..(b + 1) * m * dim];
        nearest_pred.fill((f32::INFINITY, 0));
        for (i, p) in p_set.chunks(dim).enumerate() {
            let mut best = (f32::INFINITY, 0usize);
            for (j, t) in t_set.chunks(dim).enumerate() {
                let d = squared(p, t);
                if d < best.0 {
                    best = (d, j);
                }
                if d < nearest_pred[j].0 {
                    nearest_pred[j] = (d, i);
                }
            }
            to_target += f64::from(best.0);
            let t = &t_set[best.1 * dim..(best.1 + 1) * dim];
            let g = &mut grad[(b * n + i) * dim..(b * n + i + 1) * dim];
            g.iter_mut().zip(p.iter().zip(t)).for_each(|(g, (p, t))| *g += 2.0 * (p - t) * w_pred);
        }
        for (j, &(d, i)) in nearest_pred.iter().enumerate() {
            to_pred += f64::from(d);
            let (p, t) = (&p_set[i * dim..(i + 1) * dim], &t_set[j * dim..(j + 1) * dim]);
            let g = &mut grad[(b * n + i) * dim..(b * n + i + 1) * dim];
            g.iter_mut().zip(p.iter().zip(t)).for_each(|(g, (p, t))| *g += 2.0 * (p - t) * w_target);
        }
    }
    let loss = to_target / (batch * n) as f64 + to_pred / (batch * m) as f64;
    (loss as f32, grad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::optim::AdamW;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_same_set_in_another_order_costs_nothing_and_a_hand_value_is_met() {
        let a = [0f32, 0.0, 1.0, 0.0, 0.0, 2.0];
        let shuffled = [0f32, 2.0, 0.0, 0.0, 1.0, 0.0];
        let (zero, grad) = chamfer_loss(&a, &shuffled, 1, 2);
        assert_eq!(zero, 0.0);
        assert!(grad.iter().all(|g| *g == 0.0));
        // pred {(0,0)}, target {(0,1), (3,0)}: pred→target 1; target→pred (1 + 9) / 2 = 5.
        let (v, grad) = chamfer_loss(&[0.0, 0.0], &[0.0, 1.0, 3.0, 0.0], 1, 2);
        assert!((v - 6.0).abs() < 1e-6, "{v}");
        // d/dp of (|p − t₁|² + (|p − t₁|² + |p − t₂|²) / 2) at p = 0: 2·(−t₁) + (−t₁ − t₂) = (−3, −3).
        assert!((grad[0] + 3.0).abs() < 1e-6 && (grad[1] + 3.0).abs() < 1e-6, "{grad:?}");
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (batch, n, m, dim) = (2, 5, 7, 3);
        let pred: Vec<f32> = (0..batch * n * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let target: Vec<f32> = (0..batch * m * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (_, grad) = chamfer_loss(&pred, &target, batch, dim);
        let h = 1e-3f32;
        for k in 0..pred.len() {
            let (mut up, mut down) = (pred.clone(), pred.clone());
            up[k] += h;
            down[k] -= h;
            let numeric = (chamfer_loss(&up, &target, batch, dim).0 - chamfer_loss(&down, &target, batch, dim).0) / (2.0 * h);
            // A step this small keeps every nearest neighbour of these random sets.
            assert!((numeric - grad[k]).abs() < 2e-3, "element {k}: numeric {numeric}, analytic {}", grad[k]);
        }
    }

    #[test]
    fn descending_the_gradient_pulls_free_points_onto_a_target_set() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut free: Vec<f32> = (0..16).map(|_| rng.random_range(-1.0..1.0)).collect();
        let target: Vec<f32> = (0..8).flat_map(|i| [(i as f32 / 7.0) * 2.0 - 1.0, 0.5]).collect();
        let mut adam = AdamW::new(16, 0.05, 0.0);
        let first = chamfer_loss(&free, &target, 1, 2).0;
        for _ in 0..300 {
            let (_, grad) = chamfer_loss(&free, &target, 1, 2);
            adam.step(&mut free, &grad);
        }
        let last = chamfer_loss(&free, &target, 1, 2).0;
        assert!(last < 0.05 * first, "{first} → {last}");
    }
}
