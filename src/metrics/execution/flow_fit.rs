//! The paint flow that would put the most of the part's area in spec, for the executed path as
//! it is.
//!
//! Why: a path's film can be off the target everywhere by the same factor (its strokes dwell
//! or overlap more than the flow was chosen for), or uneven. The two call for different fixes
//! (the gun's flow or the path), and the in-spec share alone does not tell them apart.
//! Deposition is linear in the gun's flow (`SprayGun::solids_rate_m3_s`: nothing else depends on
//! it), so at flow k × F every face's film is k × its film at F, and the best k follows from one
//! execution exactly. It is a what-if reported beside the execution, never applied to it: the
//! verdict and the in-spec share stay those of the scene's flow.

use serde::Serialize;

use super::thickness::FilmSpec;

/// The flow scales searched: a gun is set within a few-fold of its nominal flow.
pub const FLOW_SCALE_RANGE: (f64, f64) = (0.25, 4.0);

/// The best flow for a film (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FlowFit {
    /// The flow as a multiple of the scene's, within [`FLOW_SCALE_RANGE`].
    pub scale: f64,
    /// That flow, cm³/min.
    pub flow_cc_min: f64,
    /// The area share in spec at that flow.
    pub in_spec: f64,
    /// The area share with film ≥ the spec's absolute threshold at that flow.
    pub thickness_coverage: f64,
}

/// The flow scale k in `range` at which the most area of the film `thickness_um` (at flow
/// `flow_cc_min`, faces weighted by `areas`) lies within `spec`'s target ± tolerance. A face of
/// film t is in spec for k in [(target − tol) / t, (target + tol) / t]; a sweep over those
/// intervals' ends finds the stretches of k that hold the most area; the fit keeps the nominal
/// flow (k = 1) where it lies in one, else takes the middle of the one nearest it (and the
/// nominal flow when no face can be brought into spec).
pub fn fit_flow(thickness_um: &[f64], areas: &[f64], spec: &FilmSpec, flow_cc_min: f64, range: (f64, f64)) -> FlowFit {
    let (lo_um, hi_um) = (spec.target_um - spec.tolerance_um, spec.target_um + spec.tolerance_um);
    // Each face's stretch of k, clipped to the range (none where it lies outside).
    let stretch = |t: f64| (t > 0.0).then(|| ((lo_um / t).max(range.0), (hi_um / t).min(range.1))).filter(|(open, close)| open <= close);
    // (k, area change): an interval opens before one closes at the same k (both ends count).
    let mut events: Vec<(f64, f64)> = Vec::new();
    for (&t, &a) in thickness_um.iter().zip(areas) {
        if let Some((open, close)) = stretch(t).filter(|_| a > 0.0) {
            events.push((open, a));
            events.push((close, -a));
        }
    }
    events.sort_by(|x, y| x.0.total_cmp(&y.0).then(y.1.total_cmp(&x.1)));
    // After event i the area held until event i + 1 is `held[i]`.
    let held: Vec<f64> = events.iter().scan(0.0, |area, e| {
        *area += e.1;
        Some(*area)
    }).collect();
    let best = held.iter().copied().fold(0.0, f64::max);
    // The best stretches run from an opening to the next event: the nominal flow where it lies
    // in one, else the middle of the one nearest it (the film centred in the spec, not at its
    // edge).
    let mut scale: Option<(f64, f64)> = None;
    for (i, &(k, change)) in events.iter().enumerate() {
        if change > 0.0 && best > 0.0 && held[i] >= best * (1.0 - 1e-12) {
            let until = events.get(i + 1).map_or(k, |e| e.0);
            let (pick, off) = if (k..=until).contains(&1.0) { (1.0, 0.0) } else { (0.5 * (k + until), (1.0f64.clamp(k, until) - 1.0).abs()) };
            if scale.is_none_or(|(_, best_off)| off < best_off) {
                scale = Some((pick, off));
            }
        }
    }
    let scale = scale.map(|(k, _)| k);
    let scale = scale.unwrap_or(1.0).clamp(range.0, range.1);
    let total: f64 = areas.iter().sum();
    // In spec by the same intervals the sweep used, so that rounding cannot drop a face at a
    // stretch's end.
    let in_spec = thickness_um.iter().zip(areas).filter(|(t, _)| stretch(**t).is_some_and(|(open, close)| open <= scale && scale <= close)).map(|(_, a)| a).sum::<f64>();
    let painted = thickness_um.iter().zip(areas).filter(|(t, _)| scale * **t >= spec.threshold_um).map(|(_, a)| a).sum::<f64>();
    FlowFit {
        scale,
        flow_cc_min: scale * flow_cc_min,
        in_spec: in_spec / total,
        thickness_coverage: painted / total,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A film twice the target everywhere is in spec at half the flow (the middle of k from
    /// 0.35 to 0.65), wholly; one at the target already keeps the nominal flow.
    #[test]
    fn a_uniform_film_is_brought_to_the_target() {
        let spec = FilmSpec::default();
        let fit = fit_flow(&[100.0; 4], &[1.0; 4], &spec, 300.0, FLOW_SCALE_RANGE);
        assert!((fit.scale - 0.5).abs() < 1e-12, "{fit:?}");
        assert!((fit.flow_cc_min - 150.0).abs() < 1e-9);
        assert_eq!((fit.in_spec, fit.thickness_coverage), (1.0, 1.0));
        let at_target = fit_flow(&[50.0; 3], &[1.0; 3], &spec, 300.0, FLOW_SCALE_RANGE);
        assert!((at_target.scale - 1.0).abs() < 1e-12 && at_target.in_spec == 1.0, "{at_target:?}");
    }

    /// Three quarters of the area at 100 µm and a quarter at 40: no flow brings both into spec
    /// (35–65 needs k in [0.35, 0.65] for one and [0.875, 1.625] for the other), so the fit
    /// takes the larger area's stretch, k = 0.5, where the thin quarter falls to 20 µm and below
    /// the 25 µm threshold.
    #[test]
    fn the_larger_area_wins_when_no_flow_fits_both() {
        let fit = fit_flow(&[100.0, 100.0, 100.0, 40.0], &[1.0; 4], &FilmSpec::default(), 300.0, FLOW_SCALE_RANGE);
        assert!((fit.scale - 0.5).abs() < 1e-12, "{fit:?}");
        assert_eq!((fit.in_spec, fit.thickness_coverage), (0.75, 0.75));
        // By area, not by face count: the thin face now weighs 4, and its stretch holds the
        // nominal flow, which is kept.
        let fit = fit_flow(&[100.0, 100.0, 100.0, 40.0], &[1.0, 1.0, 1.0, 4.0], &FilmSpec::default(), 300.0, FLOW_SCALE_RANGE);
        assert!(fit.scale == 1.0 && (fit.in_spec - 4.0 / 7.0).abs() < 1e-12, "{fit:?}");
    }

    /// Overlapping stretches add up; intervals that only touch count both faces; an unpainted
    /// part, or one too thin for any flow in the range, keeps the nominal flow.
    #[test]
    fn overlaps_add_and_hopeless_films_keep_a_flow_in_range() {
        // 60 µm fits k in [0.583, 1.083], 45 in [0.778, 1.444]: both in [0.778, 1.083].
        let fit = fit_flow(&[60.0, 45.0], &[1.0, 1.0], &FilmSpec::default(), 300.0, FLOW_SCALE_RANGE);
        assert!(fit.in_spec == 1.0 && fit.scale > 0.778 && fit.scale < 1.083, "{fit:?}");
        // 65 µm fits k in [0.538, 1], 35 in [1, 1.857]: only k = 1 holds both.
        let touching = fit_flow(&[65.0, 35.0], &[1.0, 1.0], &FilmSpec::default(), 300.0, FLOW_SCALE_RANGE);
        assert_eq!((touching.scale, touching.in_spec), (1.0, 1.0), "{touching:?}");
        // A film of 5 µm needs k ≥ 7, past the range: clipped away, nothing fits.
        let clipped = fit_flow(&[5.0, 100.0], &[1.0, 1.0], &FilmSpec::default(), 300.0, FLOW_SCALE_RANGE);
        assert!((clipped.scale - 0.5).abs() < 1e-12 && clipped.in_spec == 0.5, "{clipped:?}");
        let bare = fit_flow(&[0.0; 3], &[1.0; 3], &FilmSpec::default(), 300.0, FLOW_SCALE_RANGE);
        assert_eq!((bare.scale, bare.in_spec), (1.0, 0.0));
        let thin = fit_flow(&[1.0; 2], &[1.0; 2], &FilmSpec::default(), 300.0, FLOW_SCALE_RANGE);
        assert_eq!((thin.scale, thin.in_spec), (1.0, 0.0));
    }
}
