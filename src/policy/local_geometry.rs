//! Local geometry: the cloud points nearest the last generated pose, as offsets from that pose's
//! position, which a second PointNet encodes beside the global one for every chunk.
//!
//! The global feature is one vector per part, the same for every chunk, so the network can only
//! tell where it is on the part from the history token. The local patch says what surface lies
//! around the gun now, in the same normalised space as the tokens. The offsets are translated,
//! not rotated into the spray frame: the tokens the network outputs are absolute and world
//! aligned, so world-aligned offsets are what it has to compare them with.
//!
//! Training and planning take the patch from the same place: the last pose of the history
//! token as the network sees it (normalised, then mapped back), so a path's first chunk, whose
//! history is the all-zero token, is centred where that token maps back to.

use super::tokens::{POSE_DIM, POSES_PER_TOKEN, Token, TokenNormalizer};

/// The position of the last pose of a history token given in the network's (min-max mapped)
/// space.
pub fn history_position(normalizer: &TokenNormalizer, history: &Token) -> [f32; 3] {
    let raw = normalizer.denormalize(history);
    let at = (POSES_PER_TOKEN - 1) * POSE_DIM;
    [raw[at], raw[at + 1], raw[at + 2]]
}

/// Appends to `out` the `k` points of `cloud` nearest `centre`, each as its offset from `centre`
/// (k × 3 numbers), nearest first. A cloud of fewer than `k` points repeats its farthest one; an
/// empty cloud gives zeros.
pub fn append_local_patch(cloud: &[[f32; 3]], centre: [f32; 3], k: usize, out: &mut Vec<f32>) {
    if cloud.is_empty() {
        out.extend(std::iter::repeat_n(0.0, 3 * k));
        return;
    }
    let distance = |p: &[f32; 3]| (0..3).map(|c| (p[c] - centre[c]).powi(2)).sum::<f32>();
    let mut order: Vec<(f32, u32)> = cloud.iter().enumerate().map(|(i, p)| (distance(p), i as u32)).collect();
    let take = k.min(order.len());
    if take < order.len() {
        order.select_nth_unstable_by(take, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    }
    let mut nearest = order[..take].to_vec();
    nearest.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for i in 0..k {
        let p = cloud[nearest[i.min(take - 1)].1 as usize];
        out.extend((0..3).map(|c| p[c] - centre[c]));
    }
}

/// The local patches [rows, k, 3] of the rows' clouds around their history tokens; empty when
/// `k` is 0 (no local geometry).
pub fn local_patches<'a>(
    normalizer: &TokenNormalizer,
    rows: impl IntoIterator<Item = (&'a [[f32; 3]], &'a Token)>,
    k: usize,
) -> Vec<f32> {
    let mut out = Vec::new();
    if k == 0 {
        return out;
    }
    for (cloud, history) in rows {
        append_local_patch(cloud, history_position(normalizer, history), k, &mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_patch_holds_the_nearest_points_as_offsets_nearest_first() {
        let cloud: Vec<[f32; 3]> = (0..10).map(|i| [i as f32, 0.0, 0.0]).collect();
        let mut out = Vec::new();
        append_local_patch(&cloud, [3.2, 1.0, 0.0], 3, &mut out);
        // Nearest to x = 3.2: 3, 4, 2 — offsets from (3.2, 1, 0).
        let want = [-0.2, -1.0, 0.0, 0.8, -1.0, 0.0, -1.2, -1.0, 0.0];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{out:?}");
        }
    }

    #[test]
    fn a_small_cloud_repeats_its_farthest_kept_point_and_an_empty_one_gives_zeros() {
        let mut out = Vec::new();
        append_local_patch(&[[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [0.0; 3], 3, &mut out);
        assert_eq!(out, vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        out.clear();
        append_local_patch(&[], [0.0; 3], 2, &mut out);
        assert_eq!(out, vec![0.0; 6]);
    }

    #[test]
    fn the_centre_is_the_last_pose_of_the_denormalised_history() {
        let mut token = [0.0f32; 28];
        token[21..24].copy_from_slice(&[0.5, -0.25, 2.0]);
        let other = [1.0f32; 28];
        let normalizer = TokenNormalizer::fit([&token, &other]);
        let centre = history_position(&normalizer, &normalizer.normalize(&token));
        for (a, b) in centre.iter().zip([0.5, -0.25, 2.0]) {
            assert!((a - b).abs() < 1e-5, "{centre:?}");
        }
    }
}
