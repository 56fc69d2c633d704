//! The inverse speeds and stroke flows that bring the predicted film into its band: projected,
//! preconditioned gradient descent on a robust loss that never increases.

use super::segment_film::{StrokeSegment, Timing, film_um};

/// What the descent minimises: the area-weighted robust squared distance of each face's film
/// outside `low..=high` (in tolerances), over the part, plus `smoothing` times
/// the mean squared change of the inverse speed between neighbouring segments of a stroke, plus
/// `flow_weight` times the mean squared change of the strokes' flow from the gun's.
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
    /// Strokes (the flow variables).
    pub strokes: usize,
    /// Weight of the flow's change from the gun's.
    pub flow_weight: f64,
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

    /// The smoothing's weight of each neighbouring pair of segments (the mean over segments).
    fn smoothing_per_segment(&self) -> f64 {
        self.smoothing / self.segments.len().max(1) as f64
    }

    /// The flows' pull of each stroke (the mean over strokes).
    fn flow_weight_per_stroke(&self) -> f64 {
        self.flow_weight / self.strokes.max(1) as f64
    }

    /// Σ area × (film / tolerance)² over a film's faces: a film column's Gauss–Newton curvature,
    /// times the part's area / 2.
    fn squared_tolerances(&self, film: impl Iterator<Item = (u32, f64)>) -> f64 {
        film.map(|(f, t)| self.areas[f as usize] * (t / self.tolerance_um).powi(2)).sum::<f64>()
    }

    /// ρ(h) = h² / (1 + (h/c)²) and its derivative.
    fn robust_penalty(&self, h: f64) -> (f64, f64) {
        let s = 1.0 + (h / self.robust).powi(2);
        (h * h / s, 2.0 * h / (s * s))
    }

    /// The loss at `timing` and its gradient (per segment's inverse speed, per stroke's flow).
    pub fn value_and_gradient(&self, timing: &Timing, area: f64) -> (f64, Timing) {
        let film = film_um(self.segments, timing, self.areas.len());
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
        // d loss / d dose of each segment.
        let by_dose: Vec<f64> = self
            .segments
            .iter()
            .map(|s| s.film_um.iter().map(|&(f, t)| slope[f as usize] * t).sum())
            .collect();
        let mut gradient = Timing { inverse: Vec::with_capacity(by_dose.len()), flow: vec![0.0; self.strokes] };
        for ((s, g), u) in self.segments.iter().zip(&by_dose).zip(&timing.inverse) {
            gradient.inverse.push(g * timing.flow[s.stroke]);
            gradient.flow[s.stroke] += g * u;
        }
        let weight = self.smoothing_per_segment();
        for (k, s) in self.segments.iter().enumerate() {
            if let Some(j) = s.previous {
                let d = timing.inverse[k] - timing.inverse[j];
                value += weight * d * d;
                gradient.inverse[k] += 2.0 * weight * d;
                gradient.inverse[j] -= 2.0 * weight * d;
            }
        }
        let flow_weight = self.flow_weight_per_stroke();
        for (g, flow) in gradient.flow.iter_mut().zip(&timing.flow) {
            value += flow_weight * (flow - 1.0).powi(2);
            *g += 2.0 * flow_weight * (flow - 1.0);
        }
        (value, gradient)
    }

    /// The Gauss–Newton diagonal at `timing`: each variable's own curvature of the loss, the
    /// scale of its steps.
    fn curvature(&self, timing: &Timing, area: f64) -> Timing {
        let weight = self.smoothing_per_segment();
        let inverse = self
            .segments
            .iter()
            .map(|s| {
                let g = timing.flow[s.stroke];
                2.0 * self.squared_tolerances(s.film_um.iter().map(|&(f, t)| (f, g * t))) / area + 4.0 * weight + 1e-12
            })
            .collect();
        // A stroke's flow moves the film of all its segments at once: its column is their
        // films at their inverse speeds, summed per face.
        let mut columns: Vec<Vec<(u32, f64)>> = vec![Vec::new(); self.strokes];
        for (s, u) in self.segments.iter().zip(&timing.inverse) {
            columns[s.stroke].extend(s.film_um.iter().map(|&(f, t)| (f, u * t)));
        }
        let flow_weight = self.flow_weight_per_stroke();
        let flow = columns
            .into_iter()
            .map(|mut column| {
                column.sort_unstable_by_key(|e| e.0);
                let merged = column.chunk_by(|a, b| a.0 == b.0).map(|run| (run[0].0, run.iter().map(|e| e.1).sum::<f64>()));
                2.0 * self.squared_tolerances(merged) / area + 2.0 * flow_weight + 1e-12
            })
            .collect();
        Timing { inverse, flow }
    }
}

/// The descent's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Descent {
    /// The inverse speed share of every segment and the flow share of every stroke.
    pub timing: Timing,
    /// The loss at the start and at the end.
    pub loss: (f64, f64),
    /// Steps taken.
    pub iterations: usize,
}

/// The bounds of a descent's variables: (low, high) of the inverse speeds and of the flows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingBounds {
    /// Inverse speed shares.
    pub inverse: (f64, f64),
    /// Flow shares.
    pub flow: (f64, f64),
}

impl TimingBounds {
    /// `timing` clamped into the bounds.
    fn clamp(&self, timing: &Timing) -> Timing {
        Timing {
            inverse: timing.inverse.iter().map(|u| u.clamp(self.inverse.0, self.inverse.1)).collect(),
            flow: timing.flow.iter().map(|g| g.clamp(self.flow.0, self.flow.1)).collect(),
        }
    }
}

/// Minimises `loss` over timings within `bounds`, from `start` (clamped into them), for at
/// most `iterations` accepted or rejected steps. A step that would raise the loss is halved,
/// so the loss never rises.
pub fn descend(loss: &FilmLoss, bounds: TimingBounds, start: &Timing, iterations: usize) -> Descent {
    let area = loss.area();
    let mut timing = bounds.clamp(start);
    let curvature = loss.curvature(&timing, area);
    let (initial, mut gradient) = loss.value_and_gradient(&timing, area);
    let mut value = initial;
    let mut rate = 1.0;
    let mut taken = 0;
    let step = |x: &[f64], g: &[f64], c: &[f64], rate: f64| -> Vec<f64> { x.iter().zip(g).zip(c).map(|((x, g), c)| x - rate * g / c).collect() };
    while taken < iterations && rate > 1e-6 {
        taken += 1;
        let trial = bounds.clamp(&Timing {
            inverse: step(&timing.inverse, &gradient.inverse, &curvature.inverse, rate),
            flow: step(&timing.flow, &gradient.flow, &curvature.flow, rate),
        });
        let (trial_value, trial_gradient) = loss.value_and_gradient(&trial, area);
        if trial_value < value {
            let converged = value - trial_value <= 1e-9 * value.max(1e-12);
            (timing, value, gradient) = (trial, trial_value, trial_gradient);
            rate = (rate * 1.5).min(4.0);
            if converged {
                break;
            }
        } else {
            rate *= 0.5;
        }
    }
    Descent { timing, loss: (initial, value), iterations: taken }
}
