//! How the denoiser's work is split over threads: a batch is cut into contiguous shards, one
//! rayon task each, and every layer of a shard runs on that task's thread. A step then has a
//! handful of parallel regions instead of one per layer, and each thread's activations stay in
//! its own cache.

use std::ops::Range;

use rayon::prelude::*;

/// Shards of a training batch. Fixed, so that a step's arithmetic (the order of the gradient
/// sums), and with it a resumed run, does not depend on the number of threads; four keep two
/// or four cores busy with matrix products of 512 rows and more.
pub(crate) const TRAINING_SHARDS: usize = 4;

/// `0..n` cut into at most `shards` contiguous ranges of nearly equal length (none empty).
pub(crate) fn ranges(n: usize, shards: usize) -> Vec<Range<usize>> {
    let shards = shards.clamp(1, n.max(1));
    (0..shards).map(|i| i * n / shards..(i + 1) * n / shards).collect()
}

/// `f` of every range, in parallel on rayon's pool, in the order of `ranges`.
pub(crate) fn map_ranges<T: Send>(ranges: &[Range<usize>], f: impl Fn(Range<usize>) -> T + Sync + Send) -> Vec<T> {
    match ranges {
        [one] => vec![f(one.clone())],
        _ => ranges.par_iter().map(|r| f(r.clone())).collect(),
    }
}

/// Shards of an inference batch of `n`: one per thread.
pub(crate) fn inference_shards(n: usize) -> Vec<Range<usize>> {
    ranges(n, rayon::current_num_threads())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_cover_everything_once() {
        assert_eq!(ranges(10, 4), vec![0..2, 2..5, 5..7, 7..10]);
        assert_eq!(ranges(3, 4), vec![0..1, 1..2, 2..3]);
        assert_eq!(ranges(0, 4), vec![0..0]);
        assert_eq!(map_ranges(&ranges(10, 3), |r| r.len()), vec![3, 3, 4]);
    }
}
