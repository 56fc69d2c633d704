//! Film-thickness statistics and thickness-based coverage, all weighted by face area.

use serde::Serialize;

/// The film specification a thickness map is judged against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilmSpec {
    /// Target dry film thickness, µm.
    pub target_um: f64,
    /// Allowed deviation from the target either way, µm.
    pub tolerance_um: f64,
    /// Absolute coverage threshold: a face is painted when its film is at least this, µm.
    pub threshold_um: f64,
    /// Relative coverage threshold, as a share of the target.
    pub relative_threshold: f64,
}

impl Default for FilmSpec {
    /// 50 ± 15 µm, painted from 25 µm, relative threshold half the target.
    fn default() -> Self {
        Self {
            target_um: 50.0,
            tolerance_um: 15.0,
            threshold_um: 25.0,
            relative_threshold: 0.5,
        }
    }
}

/// Area-weighted statistics of a film.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ThicknessStats {
    /// Mean, µm.
    pub mean_um: f64,
    /// Standard deviation, µm.
    pub std_um: f64,
    /// Coefficient of variation (std / mean).
    pub cov: f64,
    /// Thinnest face, µm.
    pub min_um: f64,
    /// Thickest face, µm.
    pub max_um: f64,
    /// 5th percentile by area, µm.
    pub p5_um: f64,
    /// 95th percentile by area, µm.
    pub p95_um: f64,
}

/// Thickness-based coverage: area shares whose film reaches a threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ThicknessCoverage {
    /// Film ≥ the absolute threshold.
    pub absolute: f64,
    /// The absolute threshold, µm.
    pub absolute_threshold_um: f64,
    /// Film ≥ the relative threshold × target.
    pub relative: f64,
    /// That threshold, µm.
    pub relative_threshold_um: f64,
    /// MaskPlanner's rule: film ≥ the 10th percentile of the reference's non-zero film; `None`
    /// without a reference.
    pub reference_p10: Option<f64>,
    /// That threshold, µm.
    pub reference_p10_um: Option<f64>,
    /// Film within target ± tolerance.
    pub in_spec: f64,
}

/// The area-weighted `q`-quantile (0–1) of `values`; `None` when the total weight is zero.
pub fn weighted_quantile(values: &[f64], weights: &[f64], q: f64) -> Option<f64> {
    let mut order: Vec<usize> = (0..values.len()).filter(|&i| weights[i] > 0.0).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let total: f64 = order.iter().map(|&i| weights[i]).sum();
    if total <= 0.0 {
        return None;
    }
    let mut seen = 0.0;
    for &i in &order {
        seen += weights[i];
        if seen >= q * total {
            return Some(values[i]);
        }
    }
    order.last().map(|&i| values[i])
}

/// Statistics of `thickness_um` weighted by `areas`.
pub fn thickness_stats(thickness_um: &[f64], areas: &[f64]) -> ThicknessStats {
    let total: f64 = areas.iter().sum();
    let mean = thickness_um.iter().zip(areas).map(|(t, a)| t * a).sum::<f64>() / total;
    let var = thickness_um
        .iter()
        .zip(areas)
        .map(|(t, a)| a * (t - mean).powi(2))
        .sum::<f64>()
        / total;
    let quantile = |q| weighted_quantile(thickness_um, areas, q).unwrap_or(0.0);
    ThicknessStats {
        mean_um: mean,
        std_um: var.sqrt(),
        cov: if mean > 0.0 { var.sqrt() / mean } else { 0.0 },
        min_um: thickness_um.iter().copied().fold(f64::INFINITY, f64::min),
        max_um: thickness_um.iter().copied().fold(0.0, f64::max),
        p5_um: quantile(0.05),
        p95_um: quantile(0.95),
    }
}

/// Area share of faces for which `keep(thickness)` holds.
fn area_share(thickness_um: &[f64], areas: &[f64], keep: impl Fn(f64) -> bool) -> f64 {
    let total: f64 = areas.iter().sum();
    thickness_um
        .iter()
        .zip(areas)
        .filter(|(t, _)| keep(**t))
        .map(|(_, a)| a)
        .sum::<f64>()
        / total
}

/// Thickness-based coverage of `thickness_um` against `spec`, and MaskPlanner's rule when the
/// reference's film on the same faces is given.
pub fn thickness_coverage(
    thickness_um: &[f64],
    areas: &[f64],
    spec: &FilmSpec,
    reference_um: Option<&[f64]>,
) -> ThicknessCoverage {
    let relative_threshold_um = spec.relative_threshold * spec.target_um;
    let reference_p10_um = reference_um.and_then(|r| {
        let nonzero: Vec<f64> = areas
            .iter()
            .zip(r)
            .map(|(a, t)| if *t > 0.0 { *a } else { 0.0 })
            .collect();
        weighted_quantile(r, &nonzero, 0.10)
    });
    ThicknessCoverage {
        absolute: area_share(thickness_um, areas, |t| t >= spec.threshold_um),
        absolute_threshold_um: spec.threshold_um,
        relative: area_share(thickness_um, areas, |t| t >= relative_threshold_um),
        relative_threshold_um,
        reference_p10: reference_p10_um.map(|p| area_share(thickness_um, areas, |t| t >= p)),
        reference_p10_um,
        in_spec: area_share(thickness_um, areas, |t| {
            (t - spec.target_um).abs() <= spec.tolerance_um
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_of_a_two_level_film() {
        // A quarter of the area at 20 µm, three quarters at 60 µm.
        let t = [20.0, 60.0, 60.0, 60.0];
        let a = [1.0; 4];
        let s = thickness_stats(&t, &a);
        assert!((s.mean_um - 50.0).abs() < 1e-12);
        assert!((s.std_um - 300f64.sqrt()).abs() < 1e-12);
        assert_eq!((s.min_um, s.max_um, s.p5_um, s.p95_um), (20.0, 60.0, 20.0, 60.0));
        let c = thickness_coverage(&t, &a, &FilmSpec::default(), Some(&[0.0, 10.0, 30.0, 40.0]));
        assert_eq!(c.absolute, 0.75);
        assert_eq!(c.in_spec, 0.75);
        // Reference p10 over its non-zero faces is 10 µm: every face reaches it.
        assert_eq!(c.reference_p10_um, Some(10.0));
        assert_eq!(c.reference_p10, Some(1.0));
    }

    #[test]
    fn area_weights_count() {
        let t = [0.0, 100.0];
        let a = [3.0, 1.0];
        assert_eq!(weighted_quantile(&t, &a, 0.5), Some(0.0));
        assert_eq!(weighted_quantile(&t, &a, 0.9), Some(100.0));
        assert!((thickness_stats(&t, &a).mean_um - 25.0).abs() < 1e-12);
    }
}
