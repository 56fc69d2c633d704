//! Translational jerk of a position sequence, as the paper defines it:
//! J = 1/(T−3) Σ_{t=2}^{T−2} ‖p[t+2] − 3p[t+1] + 3p[t] − p[t−1]‖².

use nalgebra::Point3;

use crate::trajectory::{Trajectory, TrajectoryError};

/// Sum of squared third differences over `points` and how many there are.
fn third_differences(points: &[Point3<f64>]) -> (f64, usize) {
    let sum = points
        .windows(4)
        .map(|w| (w[3].coords - 3.0 * w[2].coords + 3.0 * w[1].coords - w[0].coords).norm_squared())
        .sum();
    (sum, points.len().saturating_sub(3))
}

/// The paper's jerk over the whole sequence (across strokes). Needs at least 4 poses.
pub fn jerk(points: &[Point3<f64>]) -> Result<f64, TrajectoryError> {
    if points.len() < 4 {
        return Err(TrajectoryError::TooFewPoses {
            what: "jerk",
            needed: 4,
            got: points.len(),
        });
    }
    let (sum, n) = third_differences(points);
    Ok(sum / n as f64)
}

/// The same mean taken only over windows of 4 poses inside one stroke, so the jumps between
/// strokes do not count. `None` when no stroke has 4 poses.
pub fn jerk_within_strokes(path: &Trajectory) -> Option<f64> {
    let (sum, n) = path
        .strokes()
        .into_iter()
        .map(|r| third_differences(&path.points()[r]))
        .fold((0.0, 0), |(s, n), (s2, n2)| (s + s2, n + n2));
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_has_zero_jerk() {
        let p: Vec<_> = (0..20)
            .map(|i| Point3::new(0.1 * i as f64, -0.05 * i as f64, 1.0))
            .collect();
        assert!(jerk(&p).unwrap().abs() < 1e-24);
        // Constant acceleration has zero third difference too.
        let q: Vec<_> = (0..20)
            .map(|i| Point3::new((i * i) as f64, 0.0, 0.0))
            .collect();
        assert_eq!(jerk(&q).unwrap(), 0.0);
    }

    #[test]
    fn cubic_has_closed_form_jerk() {
        // x(t) = a·(h t)³: the third difference is 6 a h³ at every t, so J = 36 a² h⁶.
        let (a, h) = (2.0, 0.1);
        let p: Vec<_> = (0..50)
            .map(|t| Point3::new(a * (h * t as f64).powi(3), 0.0, 0.0))
            .collect();
        let expected = 36.0 * a * a * h.powi(6);
        assert!((jerk(&p).unwrap() - expected).abs() < 1e-9 * expected);
    }

    #[test]
    fn needs_four_poses() {
        let p = vec![Point3::origin(); 3];
        assert_eq!(
            jerk(&p),
            Err(TrajectoryError::TooFewPoses {
                what: "jerk",
                needed: 4,
                got: 3
            })
        );
    }

    #[test]
    fn within_strokes_ignores_the_jump() {
        let pts: Vec<_> = (0..8)
            .map(|i| Point3::new(i as f64 + if i >= 4 { 10.0 } else { 0.0 }, 0.0, 0.0))
            .collect();
        let t = Trajectory::new(pts.clone(), None, vec![0, 0, 0, 0, 1, 1, 1, 1]).unwrap();
        assert_eq!(jerk_within_strokes(&t), Some(0.0));
        assert!(jerk(&pts).unwrap() > 0.0);
    }
}
