//! Paths as token sequences, and back.
//!
//! A path (part frame) is normalised (vertex mean, category scale), resampled at equal arc length
//! within strokes, and cut into tokens of [`POSES_PER_TOKEN`] consecutive poses. Each pose is 7
//! numbers: position (3), spray direction (3) and progress, the pose's index over the path's last
//! index (0 … 1). Progress is how the policy says where the path ends: generation stops at the
//! first pose whose progress reaches [`END_PROGRESS`]. A token is 28 numbers. Between strokes the
//! path jumps; a generated step longer than [`STROKE_BREAK`] × the spacing starts a new stroke.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::Normalization;
use crate::trajectory::{Trajectory, resample_equal_arc_length};

/// Poses in one token.
pub const POSES_PER_TOKEN: usize = 4;
/// Numbers per pose: position, direction, progress.
pub const POSE_DIM: usize = 7;
/// Numbers per token.
pub const TOKEN_DIM: usize = POSES_PER_TOKEN * POSE_DIM;
/// Generation ends at the first pose whose progress reaches this.
pub const END_PROGRESS: f64 = 0.99;
/// A step longer than this many resampling spacings starts a new stroke.
pub const STROKE_BREAK: f64 = 3.0;

/// One token: [`POSES_PER_TOKEN`] poses of [`POSE_DIM`] numbers.
pub type Token = [f32; TOKEN_DIM];

/// The tokens of `path` (part frame, metres, with directions) in normalised space, resampled at
/// `spacing` normalised units; the last token is padded by repeating the last pose.
pub fn path_tokens(path: &Trajectory, normalization: &Normalization, spacing: f64) -> Option<Vec<Token>> {
    let normalised = path.map_points(|p| normalization.to_normalized(p));
    let resampled = resample_equal_arc_length(&normalised, spacing);
    let dirs = resampled.directions()?;
    let n = resampled.len();
    let last = (n.max(2) - 1) as f32;
    let poses: Vec<[f32; POSE_DIM]> = resampled
        .points()
        .iter()
        .zip(dirs)
        .enumerate()
        .map(|(i, (p, d))| {
            [
                p.x as f32,
                p.y as f32,
                p.z as f32,
                d.x as f32,
                d.y as f32,
                d.z as f32,
                i as f32 / last,
            ]
        })
        .collect();
    let tokens = poses
        .chunks(POSES_PER_TOKEN)
        .map(|chunk| {
            let mut token = [0.0; TOKEN_DIM];
            for k in 0..POSES_PER_TOKEN {
                let pose = chunk.get(k).unwrap_or(chunk.last().expect("non-empty chunk"));
                token[k * POSE_DIM..(k + 1) * POSE_DIM].copy_from_slice(pose);
            }
            token
        })
        .collect();
    Some(tokens)
}

/// The path of generated `tokens` (normalised space) in the part frame, cut at the end rule (when
/// `cut_at_end`; the oracle's length is taken whole) and split into strokes at long steps; `None`
/// if nothing is left.
pub fn tokens_to_path(tokens: &[Token], normalization: &Normalization, spacing: f64, cut_at_end: bool) -> Option<Trajectory> {
    tokens_to_path_kept(tokens, None, normalization, spacing, cut_at_end)
}

/// What becomes of a generated pose in the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PoseFate {
    /// In the path.
    #[default]
    Kept,
    /// Left out; the stroke goes on from the pose before to the pose after, unless the step is
    /// long (the usual stroke-break rule).
    LeftOut,
    /// Left out, and the stroke is split there: the gun must not travel across it.
    Cut,
}

/// [`tokens_to_path`] with the fate of every pose of each token (when given): left-out poses
/// are skipped, and the stroke is split at a cut one.
pub fn tokens_to_path_kept(tokens: &[Token], fates: Option<&[[PoseFate; POSES_PER_TOKEN]]>, normalization: &Normalization, spacing: f64, cut_at_end: bool) -> Option<Trajectory> {
    let kept = fates;
    assert!(fates.is_none_or(|f| f.len() >= tokens.len()), "one fate per pose of every token");
    let mut points = Vec::new();
    let mut dirs = Vec::new();
    let mut strokes = Vec::new();
    let mut stroke = 0u32;
    let mut gap = false;
    'outer: for (i, token) in tokens.iter().enumerate() {
        for k in 0..POSES_PER_TOKEN {
            let pose = &token[k * POSE_DIM..(k + 1) * POSE_DIM];
            let ends = cut_at_end && f64::from(pose[6]) >= END_PROGRESS;
            let fate = kept.map_or(PoseFate::Kept, |f| f[i][k]);
            if fate != PoseFate::Kept {
                gap |= fate == PoseFate::Cut;
            } else {
                let p = Point3::new(f64::from(pose[0]), f64::from(pose[1]), f64::from(pose[2]));
                let d = Vector3::new(f64::from(pose[3]), f64::from(pose[4]), f64::from(pose[5]));
                let p = normalization.to_part_frame(&p);
                if let Some(prev) = points.last() {
                    let prev: &Point3<f64> = prev;
                    if gap || (p - prev).norm() > STROKE_BREAK * spacing * normalization.scale_m {
                        stroke += 1;
                    }
                }
                gap = false;
                points.push(p);
                dirs.push(if d.norm() > 1e-6 { d } else { -Vector3::z() });
                strokes.push(stroke);
            }
            if ends {
                break 'outer;
            }
        }
    }
    // Strokes of one pose paint nothing and cannot be timed: dropped.
    let mut counts = std::collections::HashMap::new();
    for s in &strokes {
        *counts.entry(*s).or_insert(0usize) += 1;
    }
    if kept.is_some() && counts.values().any(|&n| n < 2) {
        let keep: Vec<bool> = strokes.iter().map(|s| counts[s] >= 2).collect();
        fn filter<T>(v: Vec<T>, keep: &[bool]) -> Vec<T> {
            v.into_iter().zip(keep).filter(|(_, k)| **k).map(|(x, _)| x).collect()
        }
        points = filter(points, &keep);
        dirs = filter(dirs, &keep);
        strokes = filter(strokes, &keep);
    }
    Trajectory::new(points, Some(dirs), strokes).ok()
}

/// Whether a generated token reaches the end of the path.
pub fn reaches_end(token: &Token) -> bool {
    (0..POSES_PER_TOKEN).any(|k| f64::from(token[k * POSE_DIM + POSE_DIM - 1]) >= END_PROGRESS)
}

/// The positions of every pose of `token` made relative to the last pose of `history`, both in
/// the min-max mapped space: (p − h) / 2, which stays in [−1, 1] as the denoiser's clipped
/// estimate requires. Done channel by channel in the mapped space, so
/// [`absolute_from_history`] undoes it exactly whatever the channels' ranges.
pub fn relative_to_history(token: &mut [f32], history: &[f32]) {
    let at = (POSES_PER_TOKEN - 1) * POSE_DIM;
    for k in 0..POSES_PER_TOKEN {
        for c in 0..3 {
            let v = &mut token[k * POSE_DIM + c];
            *v = 0.5 * (*v - history[at + c]);
        }
    }
}

/// The inverse of [`relative_to_history`]: 2·r + h.
pub fn absolute_from_history(token: &mut [f32], history: &[f32]) {
    let at = (POSES_PER_TOKEN - 1) * POSE_DIM;
    for k in 0..POSES_PER_TOKEN {
        for c in 0..3 {
            let v = &mut token[k * POSE_DIM + c];
            *v = 2.0 * *v + history[at + c];
        }
    }
}

/// Per-channel min-max map of tokens to [−1, 1], fitted on the training tokens and saved with
/// the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TokenNormalizer {
    /// Smallest value of each channel.
    pub min: Vec<f32>,
    /// Largest value of each channel.
    pub max: Vec<f32>,
}

impl TokenNormalizer {
    /// Fits the ranges of `tokens`.
    pub fn fit<'a>(tokens: impl IntoIterator<Item = &'a Token>) -> Self {
        let mut min = vec![f32::INFINITY; TOKEN_DIM];
        let mut max = vec![f32::NEG_INFINITY; TOKEN_DIM];
        for t in tokens {
            for c in 0..TOKEN_DIM {
                min[c] = min[c].min(t[c]);
                max[c] = max[c].max(t[c]);
            }
        }
        Self { min, max }
    }

    /// The range of channel `c` (at least 1e-6).
    pub(crate) fn span(&self, c: usize) -> f32 {
        (self.max[c] - self.min[c]).max(1e-6)
    }

    /// Channel `c`'s value of a mapped number `v` (one channel of [`Self::denormalize`], in the
    /// same f32 arithmetic).
    pub(crate) fn channel_value(&self, v: f32, c: usize) -> f64 {
        f64::from((v + 1.0) * 0.5 * self.span(c) + self.min[c])
    }

    /// Channel `c`'s mapped number of a value (the inverse of [`Self::channel_value`], in f64).
    pub(crate) fn channel_mapped(&self, value: f64, c: usize) -> f64 {
        2.0 * (value - f64::from(self.min[c])) / f64::from(self.span(c)) - 1.0
    }

    /// `token` mapped to [−1, 1].
    pub fn normalize(&self, token: &Token) -> Token {
        let mut out = [0.0; TOKEN_DIM];
        for c in 0..TOKEN_DIM {
            out[c] = 2.0 * (token[c] - self.min[c]) / self.span(c) - 1.0;
        }
        out
    }

    /// A [−1, 1] token mapped back.
    pub fn denormalize(&self, token: &Token) -> Token {
        let mut out = [0.0; TOKEN_DIM];
        for c in 0..TOKEN_DIM {
            out[c] = (token[c] + 1.0) * 0.5 * self.span(c) + self.min[c];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_strokes() -> Trajectory {
        let mut points = Vec::new();
        let mut strokes = Vec::new();
        for s in 0..2 {
            for i in 0..=40 {
                points.push(Point3::new(0.01 * i as f64, 0.3 * s as f64, 0.0));
                strokes.push(s);
            }
        }
        let n = points.len();
        Trajectory::new(points, Some(vec![-Vector3::z(); n]), strokes).unwrap()
    }

    /// Three tokens of one straight stroke, spacing 0.01 (break at 0.03): leaving out one pose
    /// keeps one stroke, cutting one splits it in two, and a pose left alone between two cuts
    /// is dropped (a one-pose stroke paints nothing).
    #[test]
    fn left_out_poses_bridge_the_stroke_and_cut_ones_split_it() {
        let tokens: Vec<Token> = (0..3)
            .map(|t| {
                let mut token = [0.0; TOKEN_DIM];
                for k in 0..POSES_PER_TOKEN {
                    let pose = &mut token[k * POSE_DIM..(k + 1) * POSE_DIM];
                    pose[0] = 0.01 * (t * POSES_PER_TOKEN + k) as f32;
                    pose[5] = -1.0;
                }
                token
            })
            .collect();
        let norm = Normalization { center_m: [0.0; 3], scale_m: 1.0 };
        let strokes = |fates: &[[PoseFate; POSES_PER_TOKEN]]| {
            let path = tokens_to_path_kept(&tokens, Some(fates), &norm, 0.01, false).unwrap();
            (path.len(), path.strokes().len())
        };
        use PoseFate::{Cut, Kept, LeftOut};
        assert_eq!(strokes(&[[Kept; 4]; 3]), (12, 1));
        assert_eq!(strokes(&[[Kept; 4], [Kept, LeftOut, Kept, Kept], [Kept; 4]]), (11, 1));
        assert_eq!(strokes(&[[Kept; 4], [Kept, Cut, Kept, Kept], [Kept; 4]]), (11, 2));
        assert_eq!(strokes(&[[Kept; 4], [Cut, Kept, Cut, Kept], [Kept; 4]]), (9, 2));
    }

    #[test]
    fn relative_tokens_are_undone_stay_in_range_and_move_positions_only() {
        let history: Token = std::array::from_fn(|i| 1.0 - i as f32 * 0.05);
        let token: Token = std::array::from_fn(|i| -1.0 + i as f32 * 0.05);
        let mut relative = token;
        relative_to_history(&mut relative, &history);
        for k in 0..POSES_PER_TOKEN {
            for c in 0..POSE_DIM {
                let i = k * POSE_DIM + c;
                let want = if c < 3 { 0.5 * (token[i] - history[21 + c]) } else { token[i] };
                assert!((relative[i] - want).abs() < 1e-6, "channel {i}");
                assert!(relative[i].abs() <= 1.0, "channel {i} leaves [-1, 1]");
            }
        }
        absolute_from_history(&mut relative, &history);
        assert!(relative.iter().zip(&token).all(|(a, b)| (a - b).abs() < 1e-6));
    }

    #[test]
    fn a_path_survives_tokens_and_back() {
        let path = two_strokes();
        let norm = Normalization {
            center_m: [0.2, 0.15, 0.0],
            scale_m: 0.5,
        };
        let tokens = path_tokens(&path, &norm, 0.02).unwrap();
        // 0.4 m strokes at 0.01 m (0.02 normalised): 41 poses each, 82 in all → 21 tokens.
        assert_eq!(tokens.len(), 21);
        let back = tokens_to_path(&tokens, &norm, 0.02, true).unwrap();
        assert_eq!(back.len(), 82, "the padding stops at the end");
        assert_eq!(back.strokes().len(), 2);
        // Without the end rule (the oracle's length) every token is kept, padding included.
        assert_eq!(tokens_to_path(&tokens, &norm, 0.02, false).unwrap().len(), 21 * POSES_PER_TOKEN);
        for (a, b) in back.points().iter().zip(path.points()) {
            assert!((a - b).norm() < 1e-6);
        }
        let n = TokenNormalizer::fit(&tokens);
        for t in &tokens {
            let u = n.normalize(t);
            assert!(u.iter().all(|v| (-1.0 - 1e-6..=1.0 + 1e-6).contains(v)));
            let w = n.denormalize(&u);
            assert!(w.iter().zip(t).all(|(a, b)| (a - b).abs() < 1e-5));
        }
    }
}
