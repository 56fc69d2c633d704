//! Speed planning: re-timing a path's strokes so that the film it is predicted to lay stays in
//! spec. Film is linear in dwell, so the film of a path whose stroke segments run at shares
//! `s_k` of the scene's stroke speed is `Σ_k c_k / s_k`, `c_k` the film segment `k` lays at that
//! speed ([`segment_film`]). The plan chooses the shares within bounds, smooth along each
//! stroke, to bring as much area as it can into the band ([`descent`]); the robot program then
//! runs each stroke segment at its share ([`Trajectory::speed_scale`]).
//!
//! The film of each segment comes from one of two models ([`FilmModel`]): spray from the planned
//! poses ([`plan_speeds`]: no robot, a fraction of a second), or spray from the program the
//! scene's robot executes ([`plan_speeds_in_scene`]: the robot's blends, accelerations and
//! joint-speed caps included). The executed model re-runs the program after each plan and
//! plans again from what it measured, keeping the timing with the most area in spec plus area
//! painted, the nominal timing (every scale 1) included. Either way the plan aims inside the tolerance by a margin, and
//! evaluation measures the executed film as for any other path.

pub mod descent;
mod options;
mod report;
pub mod segment_film;

use std::time::Instant;

use nalgebra::{Unit, Vector3};

pub use options::{InvalidSpeedPlanOption, SpeedPlanOptions};
pub use report::{FilmModel, SpeedPlanPass, SpeedPlanReport};

use crate::geometry::refine::refine_to_max_edge;
use crate::eval::{check_film_faces, spray_samples};
use crate::metrics::execution::{FilmSpec, ThicknessCoverage, thickness_coverage, weighted_quantile};
use crate::scene::Scene;
use crate::sim::SimError;
use crate::sim::program::{ScenePart, run_program};
use crate::spray::{ConeQuadrature, PaintSurface, SprayGun};
use crate::trajectory::{Trajectory, TrajectoryError};
use descent::{FilmLoss, TimingBounds, descend};
use segment_film::{StrokeSegment, Timing, executed_groups, film_um, planned_samples, set_films, stroke_segments};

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
    /// The program of a timing could not be run.
    #[error("running the program of a speed plan's pass: {0}")]
    Program(#[from] Box<SimError>),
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

/// A plan in progress: the path, its segments and their film at the scene's speed, the pose
/// ranges of their strokes.
struct Planning<'a> {
    process: SprayProcess<'a>,
    options: &'a SpeedPlanOptions,
    path: &'a Trajectory,
    segments: Vec<StrokeSegment>,
    strokes: Vec<std::ops::Range<usize>>,
}

impl<'a> Planning<'a> {
    fn new(process: SprayProcess<'a>, options: &'a SpeedPlanOptions, path: &'a Trajectory) -> Self {
        let (segments, strokes) = stroke_segments(path, process.stroke_speed_m_s);
        Self { process, options, path, segments, strokes }
    }

    /// The scene's speed and the gun's flow on every segment.
    fn nominal(&self) -> Timing {
        Timing::nominal(self.segments.len(), self.strokes.len())
    }

    fn loss(&self) -> FilmLoss<'_> {
        let (spec, half_band) = (self.process.spec, (1.0 - self.options.margin_share) * self.process.spec.tolerance_um);
        FilmLoss {
            segments: &self.segments,
            areas: self.process.surface.areas(),
            low_um: spec.target_um - half_band,
            high_um: spec.target_um + half_band,
            tolerance_um: spec.tolerance_um,
            robust: self.options.robust_tolerances,
            smoothing: self.options.smoothing,
            strokes: self.strokes.len(),
            flow_weight: self.options.flow_weight,
        }
    }

    /// A plan from `start` within the options' bounds.
    fn descend_from(&self, start: &Timing) -> descent::Descent {
        let bounds = TimingBounds {
            inverse: (1.0 / self.options.max_scale, 1.0 / self.options.min_scale),
            flow: (self.options.min_flow_scale, self.options.max_flow_scale),
        };
        descend(&self.loss(), bounds, start, self.options.iterations)
    }

    /// The film model's coverage at `timing`.
    fn coverage(&self, timing: &Timing) -> ThicknessCoverage {
        let areas = self.process.surface.areas();
        thickness_coverage(&film_um(&self.segments, timing, areas.len()), areas, &self.process.spec, None)
    }

    /// The path with every pose's speed scale from its segment's inverse speed, and its flow
    /// scale from its stroke's flow (none where every stroke runs at the gun's flow).
    fn timed(&self, timing: &Timing) -> Result<Trajectory, TrajectoryError> {
        let mut scales = vec![1.0; self.path.len()];
        for (segment, u) in self.segments.iter().zip(&timing.inverse) {
            scales[segment.pose] = 1.0 / u;
            // A stroke's first pose ends its approach, not a stroke segment: it takes its
            // first segment's scale so that the plan reads as one speed per stretch.
            if segment.previous.is_none() {
                scales[segment.pose - 1] = 1.0 / u;
            }
        }
        let flows = timing.flow.iter().any(|&g| g != 1.0).then(|| {
            let mut flows = vec![1.0; self.path.len()];
            for (stroke, &g) in self.strokes.iter().zip(&timing.flow) {
                flows[stroke.clone()].fill(g);
            }
            flows
        });
        self.path.clone().with_speed_scales(Some(scales))?.with_flow_scales(flows)
    }

    /// What the plan did: `before` and `after` the film model's coverage at the nominal and
    /// the chosen timing.
    fn report(&self, film_model: FilmModel, after: &Timing, coverage: (ThicknessCoverage, ThicknessCoverage), search: Search) -> SpeedPlanReport {
        let scales: Vec<f64> = after.inverse.iter().map(|u| 1.0 / u).collect();
        let nominal: Vec<f64> = self.segments.iter().map(|s| s.nominal_s).collect();
        let flows: Vec<f64> = self.segments.iter().map(|s| after.flow[s.stroke]).collect();
        let (b, a) = coverage;
        SpeedPlanReport {
            options: *self.options,
            film_model,
            segments: self.segments.len(),
            in_spec_before: b.in_spec,
            in_spec_after: a.in_spec,
            coverage_before: b.absolute,
            coverage_after: a.absolute,
            scale_min: scales.iter().copied().reduce(f64::min).unwrap_or(1.0),
            scale_median: weighted_quantile(&scales, &nominal, 0.5).unwrap_or(1.0),
            scale_max: scales.iter().copied().reduce(f64::max).unwrap_or(1.0),
            stroke_time_before_s: nominal.iter().sum(),
            stroke_time_after_s: nominal.iter().zip(&after.inverse).map(|(t, u)| t * u).sum(),
            flow_min: flows.iter().copied().reduce(f64::min).unwrap_or(1.0),
            flow_median: weighted_quantile(&flows, &nominal, 0.5).unwrap_or(1.0),
            flow_max: flows.iter().copied().reduce(f64::max).unwrap_or(1.0),
            strokes_thinned: after.flow.iter().filter(|&&g| g < 1.0).count(),
            loss_before: search.loss.0,
            loss_after: search.loss.1,
            iterations: search.iterations,
            passes: search.passes,
            chosen_pass: search.chosen_pass,
            plan_s: search.started.elapsed().as_secs_f64(),
        }
    }
}

/// How a plan was searched for.
struct Search {
    loss: (f64, f64),
    iterations: usize,
    passes: Vec<SpeedPlanPass>,
    chosen_pass: Option<usize>,
    started: Instant,
}

/// Checks the options, the stroke speed and the path; the path's spray directions.
fn check<'p>(stroke_speed_m_s: f64, path: &'p Trajectory, options: &SpeedPlanOptions) -> Result<&'p [Unit<Vector3<f64>>], SpeedPlanError> {
    options.check()?;
    if !(stroke_speed_m_s.is_finite() && stroke_speed_m_s > 0.0) {
        return Err(SpeedPlanError::StrokeSpeed { speed_m_s: stroke_speed_m_s });
    }
    path.directions().ok_or(SpeedPlanError::NoDirections)
}

/// `path` with a speed scale on every pose chosen to bring the film predicted from its planned
/// poses into spec, and what the plan did. A speed plan the path already carries is replaced.
pub fn plan_speeds(
    process: &SprayProcess,
    path: &Trajectory,
    options: &SpeedPlanOptions,
) -> Result<(Trajectory, SpeedPlanReport), SpeedPlanError> {
    let directions = check(process.stroke_speed_m_s, path, options)?;
    plan_from_planned_poses(process, path, directions, options)
}

/// [`plan_speeds`] on checked input.
fn plan_from_planned_poses(
    process: &SprayProcess,
    path: &Trajectory,
    directions: &[Unit<Vector3<f64>>],
    options: &SpeedPlanOptions,
) -> Result<(Trajectory, SpeedPlanReport), SpeedPlanError> {
    let clock = Instant::now();
    let mut planning = Planning::new(*process, options, path);
    let (samples, groups) = planned_samples(path, directions, &planning.segments, process.gun, options.sample_spacing_m);
    let nominal = planning.nominal();
    set_films(&mut planning.segments, &samples, &groups, &nominal, (process.surface, process.gun, process.quadrature));
    let descent = planning.descend_from(&nominal);
    let coverage = (planning.coverage(&nominal), planning.coverage(&descent.timing));
    let search = Search { loss: descent.loss, iterations: descent.iterations, passes: Vec::new(), chosen_pass: None, started: clock };
    let report = planning.report(FilmModel::PlannedPoses, &descent.timing, coverage, search);
    Ok((planning.timed(&descent.timing)?, report))
}

/// Rays of the cone for a speed plan's film: fewer than evaluation's, the plan needs each
/// segment's film, not the film's last per cent.
pub fn plan_quadrature(gun: &SprayGun) -> ConeQuadrature {
    ConeQuadrature::new(gun, 8, 16)
}

/// `path` on `scene`'s part (its film surface, gun, stroke speed and spec) with a speed scale
/// on every pose chosen from the film of the program the scene's robot executes: the program
/// at the path's nominal speeds is run and its film measured per segment, a plan is made from
/// it, and that is repeated for [`SpeedPlanOptions::executed_passes`] plans, each run once
/// more. The timing with the most measured area in spec plus area with film at the coverage
/// threshold is kept (the nominal one included), so the plan never makes that worse on its
/// film model; a plan whose program cannot run ends the search there. With no passes, the plan
/// is [`plan_speeds`]'s.
pub fn plan_speeds_in_scene(
    scene: &Scene,
    part: &ScenePart,
    path: &Trajectory,
    options: &SpeedPlanOptions,
) -> Result<(Trajectory, SpeedPlanReport), SpeedPlanError> {
    let stroke_speed_m_s = scene.motion.tcp_speed_mm_s * 1e-3;
    let directions = check(stroke_speed_m_s, path, options)?;
    check_film_faces(scene, part).map_err(Box::new)?;
    let surface = PaintSurface::new(refine_to_max_edge(&part.mesh, scene.film.max_edge_mm * 1e-3));
    let gun = scene.gun.spray_gun();
    let quadrature = plan_quadrature(&gun);
    let process = SprayProcess {
        surface: &surface,
        gun: &gun,
        quadrature: &quadrature,
        stroke_speed_m_s,
        spec: scene.film.spec(),
    };
    if options.executed_passes == 0 {
        return plan_from_planned_poses(&process, path, directions, options);
    }
    let clock = Instant::now();
    let mut planning = Planning::new(process, options, path);
    let mut asked = planning.nominal();
    let mut passes: Vec<SpeedPlanPass> = Vec::new();
    let mut coverages = Vec::new();
    // (timing, pass) of the best timing measured so far.
    let mut best: Option<(Timing, usize)> = None;
    let mut iterations = 0;
    for pass in 0..=options.executed_passes {
        let timed = planning.timed(&asked)?;
        let run = match run_program(scene, part, &timed) {
            Ok(run) => run,
            // A plan's timing the program cannot run (a resource limit at slower speeds) ends
            // the search with the best timing measured; the nominal one must run.
            Err(_) if pass > 0 => break,
            Err(e) => return Err(Box::new(e).into()),
        };
        let samples = spray_samples(scene, &timed, &run);
        let groups = executed_groups(&planning.segments, &run.pose_times_s, &samples);
        // Each segment's film is taken as proportional to the inverse speed asked of it. Where the
        // robot ran it slower (joint speeds, the accelerations at a stroke's ends) that
        // overstates its response; measured on the shipped scenes, it still plans better than
        // the speed the segment ran at, or that speed as a floor (docs/speed-plan.md).
        set_films(&mut planning.segments, &samples, &groups, &asked, (&surface, &gun, &quadrature));
        let loss = planning.loss();
        let measured = loss.value_and_gradient(&asked, loss.area()).0;
        let coverage = planning.coverage(&asked);
        passes.push(SpeedPlanPass {
            loss: measured,
            in_spec: coverage.in_spec,
            coverage: coverage.absolute,
            cycle_time_s: run.report.cycle_time_s,
            slowed_segments: run.report.slowed_segments,
        });
        coverages.push(coverage);
        // The timing kept is the one with the most area in spec plus area painted to the
        // threshold: a plan may not buy spec with bare film.
        let merit = |p: &SpeedPlanPass| p.in_spec + p.coverage;
        if best.as_ref().is_none_or(|&(_, b)| merit(&passes[pass]) > merit(&passes[b])) {
            best = Some((asked.clone(), pass));
        }
        if pass < options.executed_passes {
            let descent = planning.descend_from(&asked);
            iterations += descent.iterations;
            asked = descent.timing;
        }
    }
    let (chosen, chosen_pass) = best.expect("at least one pass ran");
    let search = Search {
        loss: (passes[0].loss, passes[chosen_pass].loss),
        iterations,
        chosen_pass: Some(chosen_pass),
        passes,
        started: clock,
    };
    let report = planning.report(FilmModel::ExecutedProgram, &chosen, (coverages[0], coverages[chosen_pass]), search);
    Ok((planning.timed(&chosen)?, report))
}

#[cfg(test)]
mod tests;
