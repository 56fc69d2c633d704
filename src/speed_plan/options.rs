//! What a speed plan may change and what it aims at.

use serde::Serialize;

/// Options of [`super::plan_speeds`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpeedPlanOptions {
    /// Slowest stroke segment, as a share of the scene's stroke speed.
    pub min_scale: f64,
    /// Fastest stroke segment, as a share of the scene's stroke speed (the robot's joint
    /// limits may slow it further; the program reports that).
    pub max_scale: f64,
    /// Least share of the gun's flow a stroke may be sprayed at (the flow is set per stroke,
    /// while the gun is off): where the robot cannot run a stroke fast enough to thin its film.
    pub min_flow_scale: f64,
    /// Largest share of the gun's flow a stroke may be sprayed at.
    pub max_flow_scale: f64,
    /// Weight of the mean squared change of the strokes' flow from the gun's, against the film's
    /// loss: the plan changes the speed before the flow.
    pub flow_weight: f64,
    /// The film of a segment is predicted from spray samples this far apart along it, m.
    pub sample_spacing_m: f64,
    /// The plan aims at target ± (1 − this) × tolerance, leaving this share of the tolerance
    /// to what the prediction does not see (the robot's blends and accelerations).
    pub margin_share: f64,
    /// Faces more than this many tolerances outside the band pull no harder than this: a face
    /// no speed can bring into spec does not decide the plan.
    pub robust_tolerances: f64,
    /// Weight of the squared change of the inverse speed from one segment to the next within a
    /// stroke, against the film's loss (smooth speed profiles).
    pub smoothing: f64,
    /// Most descent steps of each plan.
    pub iterations: usize,
    /// Plans made from the film of the executed program, each run and measured
    /// ([`super::plan_speeds_in_scene`]); 0: one plan from the planned poses.
    pub executed_passes: usize,
}

impl Default for SpeedPlanOptions {
    fn default() -> Self {
        Self {
            min_scale: 0.5,
            max_scale: 2.5,
            min_flow_scale: 0.5,
            max_flow_scale: 1.0,
            flow_weight: 0.1,
            sample_spacing_m: 0.015,
            margin_share: 0.3,
            robust_tolerances: 2.0,
            smoothing: 1.0,
            iterations: 300,
            executed_passes: 2,
        }
    }
}

/// A speed plan option outside its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("speed plan option {name} = {value}: expected {expected}")]
pub struct InvalidSpeedPlanOption {
    /// The option's name.
    pub name: &'static str,
    /// The value given.
    pub value: f64,
    /// What it must be.
    pub expected: &'static str,
}

impl SpeedPlanOptions {
    /// Checks every option's range.
    pub fn check(&self) -> Result<(), InvalidSpeedPlanOption> {
        let fail = |name, value, expected| Err(InvalidSpeedPlanOption { name, value, expected });
        if !(self.min_scale.is_finite() && self.min_scale > 0.0) {
            return fail("min_scale", self.min_scale, "a positive number");
        }
        if !(self.max_scale.is_finite() && self.max_scale >= self.min_scale) {
            return fail("max_scale", self.max_scale, "a finite number at least min_scale");
        }
        if !(self.min_flow_scale.is_finite() && self.min_flow_scale > 0.0) {
            return fail("min_flow_scale", self.min_flow_scale, "a positive number");
        }
        if !(self.max_flow_scale.is_finite() && self.max_flow_scale >= self.min_flow_scale) {
            return fail("max_flow_scale", self.max_flow_scale, "a finite number at least min_flow_scale");
        }
        if !(self.flow_weight.is_finite() && self.flow_weight >= 0.0) {
            return fail("flow_weight", self.flow_weight, "a non-negative number");
        }
        if !(self.sample_spacing_m.is_finite() && self.sample_spacing_m > 0.0) {
            return fail("sample_spacing_m", self.sample_spacing_m, "a positive length");
        }
        if !(0.0..1.0).contains(&self.margin_share) {
            return fail("margin_share", self.margin_share, "a share in [0, 1)");
        }
        if !(self.robust_tolerances.is_finite() && self.robust_tolerances > 0.0) {
            return fail("robust_tolerances", self.robust_tolerances, "a positive number");
        }
        if !(self.smoothing.is_finite() && self.smoothing >= 0.0) {
            return fail("smoothing", self.smoothing, "a non-negative number");
        }
        Ok(())
    }
}
