//! What a speed plan did, for metrics.json and the terminal.

use serde::Serialize;

use super::SpeedPlanOptions;

/// Where a plan's film of each segment came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FilmModel {
    /// Sprayed from the planned poses at the planned speeds.
    PlannedPoses,
    /// Measured on the program the scene's robot executes.
    ExecutedProgram,
}

/// One run of the program in a plan on the executed model: the timing measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpeedPlanPass {
    /// The plan's loss of the film measured.
    pub loss: f64,
    /// Measured area share within target ± tolerance.
    pub in_spec: f64,
    /// Measured area share with at least the coverage threshold.
    pub coverage: f64,
    /// The program's cycle time, s.
    pub cycle_time_s: f64,
    /// Stroke segments the program ran slower than planned (joint-speed limits).
    pub slowed_segments: usize,
}

/// What a speed plan did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpeedPlanReport {
    /// The options it ran with.
    pub options: SpeedPlanOptions,
    /// Where the film of each segment came from.
    pub film_model: FilmModel,
    /// Stroke segments planned.
    pub segments: usize,
    /// The film model's area share within target ± tolerance at the path's nominal speeds.
    pub in_spec_before: f64,
    /// The same at the plan's speeds.
    pub in_spec_after: f64,
    /// The film model's area share with at least the coverage threshold, nominal speeds.
    pub coverage_before: f64,
    /// The same at the plan's speeds.
    pub coverage_after: f64,
    /// Slowest segment's share of the scene's stroke speed.
    pub scale_min: f64,
    /// Median share, weighted by the segments' nominal time.
    pub scale_median: f64,
    /// Fastest segment's share.
    pub scale_max: f64,
    /// Time on strokes at the scene's stroke speed, s (from the planned lengths).
    pub stroke_time_before_s: f64,
    /// The same at the plan's speeds, s.
    pub stroke_time_after_s: f64,
    /// Least flow share of a segment's stroke (1: the gun's flow).
    pub flow_min: f64,
    /// Median flow share, weighted by the segments' nominal time.
    pub flow_median: f64,
    /// Largest flow share of a segment's stroke.
    pub flow_max: f64,
    /// Strokes sprayed at less than the gun's flow.
    pub strokes_thinned: usize,
    /// The loss at the nominal speeds.
    pub loss_before: f64,
    /// The loss of the chosen timing.
    pub loss_after: f64,
    /// Descent steps taken, over all passes.
    pub iterations: usize,
    /// The program runs of a plan on the executed model, the nominal timing first.
    pub passes: Vec<SpeedPlanPass>,
    /// The pass whose timing was kept.
    pub chosen_pass: Option<usize>,
    /// Wall time of the plan, s.
    pub plan_s: f64,
}

impl SpeedPlanReport {
    /// One line for the terminal.
    pub fn summary(&self) -> String {
        let model = match self.film_model {
            FilmModel::PlannedPoses => "predicted from the planned poses".to_string(),
            FilmModel::ExecutedProgram => format!(
                "measured on the executed program; run {} of {} kept, run 1 the nominal timing",
                self.chosen_pass.unwrap_or(0) + 1,
                self.passes.len()
            ),
        };
        let flow = if self.flow_min != 1.0 || self.flow_max != 1.0 {
            format!(", flow {:.2}–{:.2} × the gun's (median {:.2}; {} strokes thinned)", self.flow_min, self.flow_max, self.flow_median, self.strokes_thinned)
        } else {
            String::new()
        };
        format!(
            "speed plan: {} segments at {:.2}–{:.2} × the stroke speed (median {:.2}){flow}; in spec {:.1} → {:.1} %, film ≥ threshold {:.1} → {:.1} % ({model}); strokes {:.0} → {:.0} s; {:.1} s",
            self.segments,
            self.scale_min,
            self.scale_max,
            self.scale_median,
            100.0 * self.in_spec_before,
            100.0 * self.in_spec_after,
            100.0 * self.coverage_before,
            100.0 * self.coverage_after,
            self.stroke_time_before_s,
            self.stroke_time_after_s,
            self.plan_s
        )
    }
}
