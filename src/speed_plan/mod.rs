//! Speed planning: re-timing a path's strokes so that the film it is predicted to lay stays in
//! spec. Film is linear in dwell, so the film of a path whose stroke segments run at shares
//! `s_k` of the scene's stroke speed is `Σ_k c_k / s_k`, `c_k` the film segment `k` lays at that
//! speed ([`segment_film`]). The plan chooses the shares within bounds, smooth along each
//! stroke, to bring as much area as it can into the band ([`descent`]); the robot program then
//! runs each stroke segment at its share ([`Trajectory::speed_scale`]).
//!
//! The prediction sprays from the planned poses, not the executed ones: it does not see the
//! robot's blends, accelerations or joint-speed caps, which is why the plan aims inside the
//! tolerance by a margin. Evaluation measures the executed film as for any other path.

pub mod descent;
mod options;
pub mod segment_film;

use std::time::Instant;

use serde::Serialize;

pub use options::{InvalidSpeedPlanOption, SpeedPlanOptions};

use crate::geometry::refine::refine_to_max_edge;
use crate::metrics::execution::{FilmSpec, thickness_coverage, weighted_quantile};
use crate::scene::Scene;
use crate::sim::program::ScenePart;
use crate::spray::{ConeQuadrature, PaintSurface, SprayGun};
use crate::trajectory::{Trajectory, TrajectoryError};
use descent::{FilmLoss, descend};
use segment_film::{film_um, stroke_segments};

/// Why a path could not be speed-planned.
#[derive(Debug, thiserror::Error)]
pub enum SpeedPlanError {
    /// The path has no spray directions, so no nozzle poses.
    #[error("a speed plan needs the path's spray directions, and this path has none")]
    NoDirections,
    /// An option is out of range.
    #[error(transparent)]
    Option(#[from] InvalidSpeedPlanOption),
    /// The stroke speed is not a positive speed.
    #[error("the stroke speed is {speed_m_s} m/s, expected a positive speed")]
    StrokeSpeed {
        /// The value given.
        speed_m_s: f64,
    },
    /// The planned scales did not make a valid path (not expected: they lie within the
    /// checked bounds).
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
}

/// The spray process a speed plan predicts the film of.
#[derive(Clone, Copy)]
pub struct SprayProcess<'a> {
    /// The part's film surface.
    pub surface: &'a PaintSurface,
    /// The gun (its standoff places the nozzle behind each deposit point).
    pub gun: &'a SprayGun,
    /// The cone's rays.
    pub quadrature: &'a ConeQuadrature,
    /// The stroke speed a scale of 1 stands for, m/s.
    pub stroke_speed_m_s: f64,
    /// The film's specification.
    pub spec: FilmSpec,
}

/// What a speed plan did, for metrics.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpeedPlanReport {
    /// The options it ran with.
    pub options: SpeedPlanOptions,
    /// Stroke segments planned.
    pub segments: usize,
    /// Predicted area share within target ± tolerance at the scene's stroke speed.
    pub predicted_in_spec_before: f64,
    /// The same with the plan's speeds.
    pub predicted_in_spec_after: f64,
    /// Predicted area share with at least the coverage threshold, at the scene's speed.
    pub predicted_coverage_before: f64,
    /// The same with the plan's speeds.
    pub predicted_coverage_after: f64,
    /// Slowest segment's share of the scene's stroke speed.
    pub scale_min: f64,
    /// Median share, weighted by the segments' nominal time.
    pub scale_median: f64,
    /// Fastest segment's share.
    pub scale_max: f64,
    /// Time spent on strokes at the scene's speed, s.
    pub stroke_time_before_s: f64,
    /// The same with the plan's speeds, s.
    pub stroke_time_after_s: f64,
    /// The loss at the start and at the end of the descent.
    pub loss_before: f64,
    /// See `loss_before`.
    pub loss_after: f64,
    /// Descent steps taken.
    pub iterations: usize,
    /// Wall time of the plan, s.
    pub plan_s: f64,
}

impl SpeedPlanReport {
    /// One line for the terminal.
    pub fn summary(&self) -> String {
        format!(
            "speed plan: {} segments at {:.2}–{:.2} × the stroke speed (median {:.2}); predicted in spec {:.1} → {:.1} %, film ≥ threshold {:.1} → {:.1} %; strokes {:.0} → {:.0} s ({:.1} s)",
            self.segments,
            self.scale_min,
            self.scale_max,
            self.scale_median,
            100.0 * self.predicted_in_spec_before,
            100.0 * self.predicted_in_spec_after,
            100.0 * self.predicted_coverage_before,
            100.0 * self.predicted_coverage_after,
            self.stroke_time_before_s,
            self.stroke_time_after_s,
            self.plan_s
        )
    }
}

/// `path` with a speed scale on every pose chosen to bring its predicted film into spec, and
/// what the plan did. A speed plan the path already carries is replaced.
pub fn plan_speeds(
    process: &SprayProcess,
    path: &Trajectory,
    options: &SpeedPlanOptions,
) -> Result<(Trajectory, SpeedPlanReport), SpeedPlanError> {
    options.check()?;
    let speed = process.stroke_speed_m_s;
    if !(speed.is_finite() && speed > 0.0) {
        return Err(SpeedPlanError::StrokeSpeed { speed_m_s: speed });
    }
    let directions = path.directions().ok_or(SpeedPlanError::NoDirections)?;
    let clock = Instant::now();
    let segments = stroke_segments(
        path,
        directions,
        process.surface,
        process.gun,
        process.quadrature,
        speed,
        options.sample_spacing_m,
    );
    let spec = process.spec;
    let half_band = (1.0 - options.margin_share) * spec.tolerance_um;
    let loss = FilmLoss {
        segments: &segments,
        areas: process.surface.areas(),
        low_um: spec.target_um - half_band,
        high_um: spec.target_um + half_band,
        tolerance_um: spec.tolerance_um,
        robust: options.robust_tolerances,
        smoothing: options.smoothing,
    };
    let bounds = (1.0 / options.max_scale, 1.0 / options.min_scale);
    let descent = descend(&loss, bounds, options.iterations);
    let scales: Vec<f64> = descent.inverse.iter().map(|u| 1.0 / u).collect();
    let mut pose_scales = vec![1.0; path.len()];
    for (segment, &s) in segments.iter().zip(&scales) {
        pose_scales[segment.pose] = s;
        // A stroke's first pose ends its approach, not a stroke segment: it takes its first
        // segment's scale so that the plan reads as one speed per stretch.
        if segment.previous.is_none() {
            pose_scales[segment.pose - 1] = s;
        }
    }
    let areas = process.surface.areas();
    let coverage = |inverse: &[f64]| thickness_coverage(&film_um(&segments, inverse, areas.len()), areas, &spec, None);
    let (before, after) = (coverage(&vec![1.0; segments.len()]), coverage(&descent.inverse));
    let nominal: Vec<f64> = segments.iter().map(|s| s.nominal_s).collect();
    let (scale_min, scale_max) = scales.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &s| (lo.min(s), hi.max(s)));
    let report = SpeedPlanReport {
        options: *options,
        segments: segments.len(),
        predicted_in_spec_before: before.in_spec,
        predicted_in_spec_after: after.in_spec,
        predicted_coverage_before: before.absolute,
        predicted_coverage_after: after.absolute,
        scale_min: if segments.is_empty() { 1.0 } else { scale_min },
        scale_median: weighted_quantile(&scales, &nominal, 0.5).unwrap_or(1.0),
        scale_max: if segments.is_empty() { 1.0 } else { scale_max },
        stroke_time_before_s: nominal.iter().sum(),
        stroke_time_after_s: nominal.iter().zip(&descent.inverse).map(|(t, u)| t * u).sum(),
        loss_before: descent.loss.0,
        loss_after: descent.loss.1,
        iterations: descent.iterations,
        plan_s: clock.elapsed().as_secs_f64(),
    };
    Ok((path.clone().with_speed_scales(Some(pose_scales))?, report))
}

/// Rays of the cone for a speed plan's prediction: fewer than evaluation's, the plan needs
/// each segment's film, not the film's last per cent.
pub fn plan_quadrature(gun: &SprayGun) -> ConeQuadrature {
    ConeQuadrature::new(gun, 8, 16)
}

/// [`plan_speeds`] for `path` on `scene`'s part: its film surface, gun, stroke speed and spec.
pub fn plan_speeds_in_scene(
    scene: &Scene,
    part: &ScenePart,
    path: &Trajectory,
    options: &SpeedPlanOptions,
) -> Result<(Trajectory, SpeedPlanReport), SpeedPlanError> {
    let surface = PaintSurface::new(refine_to_max_edge(&part.mesh, scene.film.max_edge_mm * 1e-3));
    let gun = scene.gun.spray_gun();
    let quadrature = plan_quadrature(&gun);
    let process = SprayProcess {
        surface: &surface,
        gun: &gun,
        quadrature: &quadrature,
        stroke_speed_m_s: scene.motion.tcp_speed_mm_s * 1e-3,
        spec: scene.film.spec(),
    };
    plan_speeds(&process, path, options)
}

#[cfg(test)]
mod tests;
