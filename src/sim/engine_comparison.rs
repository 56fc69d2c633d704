//! The same program in two engines, side by side: where their executed nozzle paths part (the
//! steps are on the same clock, so step by step), and each engine's tracking error, collision
//! steps, contacts and speed.

use serde::Serialize;

use super::EngineKind;
use super::program::ProgramRun;

/// One engine's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EngineFigures {
    /// The engine.
    pub engine: EngineKind,
    /// Largest tracking error, mm.
    pub max_tracking_error_mm: f64,
    /// Root-mean-square tracking error, mm.
    pub rms_tracking_error_mm: f64,
    /// covsim's collision check: checked steps in collision.
    pub collision_steps: usize,
    /// The engine's own contacts with the part, steps (`None`: the engine has none).
    pub engine_contact_steps: Option<usize>,
    /// Simulation steps.
    pub steps: usize,
    /// Wall time of the servo loop, s.
    pub wall_s: f64,
    /// Steps per second of wall time.
    pub steps_per_s: f64,
}

impl EngineFigures {
    /// The figures of `run`.
    pub fn of(run: &ProgramRun) -> Self {
        let r = &run.report;
        Self {
            engine: r.engine,
            max_tracking_error_mm: r.max_tracking_error_m * 1e3,
            rms_tracking_error_mm: r.rms_tracking_error_m * 1e3,
            collision_steps: r.collision_steps,
            engine_contact_steps: r.engine_contact_steps,
            steps: r.sim_steps,
            wall_s: r.sim_wall_s,
            steps_per_s: r.sim_steps as f64 / r.sim_wall_s.max(1e-9),
        }
    }
}

/// Two engines on one program.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EngineComparison {
    /// Steps compared (those both runs have).
    pub steps_compared: usize,
    /// Largest distance between the two executed nozzle positions at the same step, mm.
    pub max_nozzle_difference_mm: f64,
    /// Root-mean-square of that distance, mm.
    pub rms_nozzle_difference_mm: f64,
    /// Where the largest difference is, s.
    pub max_difference_at_s: f64,
    /// Each engine's figures, in the order compared.
    pub engines: [EngineFigures; 2],
    /// Steps per second of the second engine over the first's (same program, same run).
    pub speed_ratio: f64,
}

/// Compares `a` with `b` (the same program in two engines).
pub fn compare_engines(a: &ProgramRun, b: &ProgramRun) -> EngineComparison {
    let (sa, sb) = (&a.execution.steps, &b.execution.steps);
    let n = sa.len().min(sb.len());
    let (mut max, mut sum_sq, mut at) = (0.0f64, 0.0, 0.0);
    for (x, y) in sa.iter().zip(sb).take(n) {
        let d = (x.nozzle.translation.vector - y.nozzle.translation.vector).norm();
        sum_sq += d * d;
        if d > max {
            (max, at) = (d, x.time_s);
        }
    }
    let engines = [EngineFigures::of(a), EngineFigures::of(b)];
    EngineComparison {
        steps_compared: n,
        max_nozzle_difference_mm: max * 1e3,
        rms_nozzle_difference_mm: (sum_sq / n.max(1) as f64).sqrt() * 1e3,
        max_difference_at_s: at,
        speed_ratio: engines[1].steps_per_s / engines[0].steps_per_s.max(1e-9),
        engines,
    }
}

impl EngineComparison {
    /// The comparison as a Markdown table.
    pub fn markdown(&self) -> String {
        let [a, b] = &self.engines;
        let contacts = |f: &EngineFigures| f.engine_contact_steps.map_or("— (contacts off)".to_string(), |c| c.to_string());
        format!(
            "| | {} | {} |\n|---|---|---|\n\
             | tracking error max / rms, mm | {:.2} / {:.3} | {:.2} / {:.3} |\n\
             | collision steps (covsim's check) | {} | {} |\n\
             | engine's own contact steps | {} | {} |\n\
             | steps, wall s, steps/s | {}, {:.2}, {:.0} | {}, {:.2}, {:.0} |\n\n\
             Executed nozzle paths apart: max {:.3} mm (at {:.2} s), rms {:.4} mm over {} steps; {} runs at {:.2}× the steps/s of {}.\n",
            a.engine.name(),
            b.engine.name(),
            a.max_tracking_error_mm,
            a.rms_tracking_error_mm,
            b.max_tracking_error_mm,
            b.rms_tracking_error_mm,
            a.collision_steps,
            b.collision_steps,
            contacts(a),
            contacts(b),
            a.steps,
            a.wall_s,
            a.steps_per_s,
            b.steps,
            b.wall_s,
            b.steps_per_s,
            self.max_nozzle_difference_mm,
            self.max_difference_at_s,
            self.rms_nozzle_difference_mm,
            self.steps_compared,
            b.engine.name(),
            self.speed_ratio,
            a.engine.name(),
        )
    }
}
