//! The inverse speeds that bring the predicted film into its band: projected, preconditioned
//! gradient descent on a robust loss that never increases.

use super::segment_film::{StrokeSegment, film_um};


/// What the descent minimises: the area-weighted robust squared distance of each face's film
/// outside `low..=high` (in tolerances), over the part, plus `smoothing` times
/// the mean squared change of the inverse speed between neighbouring segments of a stroke.
#[derive(Debug, Clone, Copy)]
pub struct FilmLoss<'a> {
    /// The segments and their nominal film.
    pub segments: &'a [StrokeSegment],
    /// Face areas, m².
    pub areas: &'a [f64],
    /// The band aimed at, µm.
    pub low_um: f64,
    /// Its upper end, µm.
    pub high_um: f64,
    /// The unit of the distance outside the band, µm.
    pub tolerance_um: f64,
    /// Distances past this many units pull no harder.
    pub robust: f64,
    /// Weight of the speed profile's roughness.
    pub smoothing: f64,
}

impl FilmLoss<'_> {
    /// The part's area, m² (the film loss is a mean over it; faces no segment paints add a
    /// constant).
    pub fn area(&self) -> f64 {
        self.areas.iter().sum::<f64>().max(f64::MIN_POSITIVE)
    }

    /// The signed distance of a film outside the band, in tolerances (0 inside).
    fn outside(&self, t: f64) -> f64 {
        if t < self.low_um {
            (t - self.low_um) / self.tolerance_um
        } else if t > self.high_um {
            (t - self.high_um) / self.tolerance_um
        } else {
            0.0
        }
    }

    /// ρ(h) = h² / (1 + (h/c)²) and its derivative.
    fn robust_penalty(&self, h: f64) -> (f64, f64) {
        let s = 1.0 + (h / self.robust).powi(2);
        (h * h / s, 2.0 * h / (s * s))
    }

    /// The loss at `inverse` and its gradient.
    pub fn value_and_gradient(&self, inverse: &[f64], area: f64) -> (f64, Vec<f64>) {
        let film = film_um(self.segments, inverse, self.areas.len());
        let mut value = 0.0;
        // d loss / d film of each face.
        let mut slope = vec![0.0; film.len()];
        for (f, &t) in film.iter().enumerate() {
            let h = self.outside(t);
            if h != 0.0 {
                let (p, dp) = self.robust_penalty(h);
                let w = self.areas[f] / area;
                value += w * p;
                slope[f] = w * dp / self.tolerance_um;
            }
        }
        let mut gradient: Vec<f64> = self
            .segments
            .iter()
            .map(|s| s.film_um.iter().map(|&(f, t)| slope[f as usize] * t).sum())
            .collect();
        let weight = self.smoothing / self.segments.len().max(1) as f64;
        for (k, s) in self.segments.iter().enumerate() {
            if let Some(j) = s.previous {
                let d = inverse[k] - inverse[j];
                value += weight * d * d;
                gradient[k] += 2.0 * weight * d;
                gradient[j] -= 2.0 * weight * d;
            }
        }
        (value, gradient)
    }

    /// The Gauss–Newton diagonal: each segment's own curvature of the loss, the scale of its
    /// steps.
    fn curvature(&self, area: f64) -> Vec<f64> {
        let weight = self.smoothing / self.segments.len().max(1) as f64;
        self.segments
            .iter()
            .map(|s| {
                let film: f64 = s.film_um.iter().map(|&(f, t)| self.areas[f as usize] * (t / self.tolerance_um).powi(2)).sum();
                2.0 * film / area + 4.0 * weight + 1e-12
            })
            .collect()
    }
}

/// The descent's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Descent {
    /// The inverse speed share of every segment.
    pub inverse: Vec<f64>,
    /// The loss at the start and at the end.
    pub loss: (f64, f64),
    /// Steps taken.
    pub iterations: usize,
}

/// Minimises `loss` over inverse speeds within `bounds` (low, high), from `start` (clamped into
/// them), for at most `iterations` accepted or rejected steps. A step that would raise the
/// loss is halved, so the loss never rises.
pub fn descend(loss: &FilmLoss, bounds: (f64, f64), start: &[f64], iterations: usize) -> Descent {
    let area = loss.area();
    let curvature = loss.curvature(area);
    let mut inverse: Vec<f64> = start.iter().map(|u| u.clamp(bounds.0, bounds.1)).collect();
    let (initial, mut gradient) = loss.value_and_gradient(&inverse, area);
    let mut value = initial;
    let mut rate = 1.0;
    let mut taken = 0;
    while taken < iterations && rate > 1e-6 {
        taken += 1;
        let trial: Vec<f64> = inverse
            .iter()
            .zip(&gradient)
            .zip(&curvature)
            .map(|((u, g), c)| (u - rate * g / c).clamp(bounds.0, bounds.1))
            .collect();
        let (trial_value, trial_gradient) = loss.value_and_gradient(&trial, area);
        if trial_value < value {
            let converged = value - trial_value <= 1e-9 * value.max(1e-12);
            (inverse, value, gradient) = (trial, trial_value, trial_gradient);
            rate = (rate * 1.5).min(4.0);
            if converged {
                break;
            }
        } else {
            rate *= 0.5;
        }
    }
    Descent { inverse, loss: (initial, value), iterations: taken }
}
