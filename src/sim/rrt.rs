//! RRT-Connect (Kuffner & LaValle 2000) in joint space, for the transitions that the waypoint
//! routes cannot free: two trees grown from the start and the goal towards random
//! configurations, each extension answered by the other tree trying to connect, then the path
//! shortened by random shortcuts. Generic over the validity tests so that it is tested on a
//! plane with a wall.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Settings of [`rrt_connect`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RrtOptions {
    /// Largest step of a tree extension (Euclidean in joint space).
    pub step: f64,
    /// Extensions tried before giving up.
    pub max_iterations: usize,
    /// Shortcut attempts on a found path.
    pub shortcuts: usize,
    /// Seed of the sampling.
    pub seed: u64,
}

impl Default for RrtOptions {
    /// Steps of 0.15, 3000 extensions, 100 shortcuts, seed 0.
    fn default() -> Self {
        Self {
            step: 0.15,
            max_iterations: 3000,
            shortcuts: 100,
            seed: 0,
        }
    }
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// `a` moved towards `b` by at most `step`.
fn steer(a: &[f64], b: &[f64], step: f64) -> Vec<f64> {
    let d = distance(a, b);
    if d <= step {
        return b.to_vec();
    }
    a.iter().zip(b).map(|(x, y)| x + (y - x) * step / d).collect()
}

struct Tree {
    nodes: Vec<(Vec<f64>, usize)>,
}

impl Tree {
    fn nearest(&self, q: &[f64]) -> usize {
        (0..self.nodes.len())
            .min_by(|&i, &j| distance(&self.nodes[i].0, q).total_cmp(&distance(&self.nodes[j].0, q)))
            .expect("a tree has its root")
    }

    /// The configurations from the root to node `i`.
    fn path_to(&self, mut i: usize) -> Vec<Vec<f64>> {
        let mut out = vec![self.nodes[i].0.clone()];
        while i != 0 {
            i = self.nodes[i].1;
            out.push(self.nodes[i].0.clone());
        }
        out.reverse();
        out
    }
}

/// A collision-free path from `start` to `goal` (both included) whose every edge passes
/// `edge_free`, with configurations sampled uniformly in `bounds` (lower, upper per joint);
/// `None` within the budget.
pub fn rrt_connect(
    start: &[f64],
    goal: &[f64],
    bounds: &[(f64, f64)],
    mut edge_free: impl FnMut(&[f64], &[f64]) -> bool,
    options: &RrtOptions,
) -> Option<Vec<Vec<f64>>> {
    if edge_free(start, goal) {
        return Some(vec![start.to_vec(), goal.to_vec()]);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut trees = [
        Tree {
            nodes: vec![(start.to_vec(), 0)],
        },
        Tree {
            nodes: vec![(goal.to_vec(), 0)],
        },
    ];
    for iteration in 0..options.max_iterations {
        let (grow, other) = if iteration % 2 == 0 { (0, 1) } else { (1, 0) };
        let sample: Vec<f64> = bounds.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
        let near = trees[grow].nearest(&sample);
        let new = steer(&trees[grow].nodes[near].0, &sample, options.step);
        if !edge_free(&trees[grow].nodes[near].0, &new) {
            continue;
        }
        trees[grow].nodes.push((new.clone(), near));
        let new_index = trees[grow].nodes.len() - 1;
        // The other tree connects towards the new node as far as it can.
        let mut at = trees[other].nearest(&new);
        loop {
            let from = trees[other].nodes[at].0.clone();
            let next = steer(&from, &new, options.step);
            if !edge_free(&from, &next) {
                break;
            }
            trees[other].nodes.push((next.clone(), at));
            at = trees[other].nodes.len() - 1;
            if distance(&next, &new) < 1e-12 {
                let (a, b) = (trees[grow].path_to(new_index), trees[other].path_to(at));
                let (mut from_start, from_goal) = if grow == 0 { (a, b) } else { (b, a) };
                from_start.pop();
                from_start.extend(from_goal.into_iter().rev());
                return Some(shortcut(from_start, &mut edge_free, &mut rng, options.shortcuts));
            }
        }
    }
    None
}

/// Random shortcuts: joins two waypoints directly wherever that edge is free.
fn shortcut(
    mut path: Vec<Vec<f64>>,
    edge_free: &mut impl FnMut(&[f64], &[f64]) -> bool,
    rng: &mut ChaCha8Rng,
    attempts: usize,
) -> Vec<Vec<f64>> {
    for _ in 0..attempts {
        if path.len() < 3 {
            break;
        }
        let i = rng.random_range(0..path.len() - 2);
        let j = rng.random_range(i + 2..path.len());
        if edge_free(&path[i], &path[j]) {
            path.drain(i + 1..j);
        }
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A point in the unit square with a wall at x = 0.5 open only for y > 0.8: the straight
    /// way from (0.1, 0.1) to (0.9, 0.1) is blocked, the found path goes through the gap.
    #[test]
    fn finds_the_gap_in_a_wall() {
        let blocked = |p: &[f64]| (p[0] - 0.5).abs() < 0.05 && p[1] < 0.8;
        let edge_free = |a: &[f64], b: &[f64]| {
            (0..=50).all(|k| {
                let s = k as f64 / 50.0;
                !blocked(&[a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s])
            })
        };
        let path = rrt_connect(&[0.1, 0.1], &[0.9, 0.1], &[(0.0, 1.0), (0.0, 1.0)], edge_free, &RrtOptions {
            step: 0.05,
            ..Default::default()
        })
        .expect("a path through the gap");
        assert_eq!(path.first().unwrap(), &vec![0.1, 0.1]);
        assert_eq!(path.last().unwrap(), &vec![0.9, 0.1]);
        assert!(path.windows(2).all(|w| edge_free(&w[0], &w[1])), "every edge is free");
        assert!(path.iter().any(|p| p[1] > 0.8), "through the gap");
    }

    /// A goal walled in completely is not reached.
    #[test]
    fn gives_up_on_an_enclosed_goal() {
        let inside = |p: &[f64]| (p[0] - 0.8).abs() < 0.1 && (p[1] - 0.8).abs() < 0.1;
        let wall = |p: &[f64]| (p[0] - 0.8).abs().max((p[1] - 0.8).abs()) < 0.15 && !inside(p);
        let edge_free = |a: &[f64], b: &[f64]| {
            (0..=50).all(|k| {
                let s = k as f64 / 50.0;
                !wall(&[a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s])
            })
        };
        let options = RrtOptions {
            step: 0.05,
            max_iterations: 500,
            ..Default::default()
        };
        assert!(rrt_connect(&[0.1, 0.1], &[0.8, 0.8], &[(0.0, 1.0), (0.0, 1.0)], edge_free, &options).is_none());
    }
}
