//! One case of a suite: the part loaded, its path planned by the case's source, the paper's
//! geometric metrics against the expert, and (with execution) the execution-aware ones.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::SuiteError;
use super::config::{Case, HistoryMode, SourceKind, SuiteConfig, part_id};
use super::record::CaseRecord;
use crate::baseline::Regressor;
use crate::dataset::Category;
use crate::eval::{eval_metrics, evaluate_path};
use crate::report::write_rrd;
use crate::geometry::{Normalization, ScaleSource};
use crate::metrics::geometric::{GeometricMetrics, GeometricOptions, geometric_metrics};
use crate::metrics::spray_pose::{SprayPoseMetrics, spray_pose_metrics};
use crate::policy::{GuidedOptions, PlanOptions, Policy, RepairReport, plan_meshes, plan_meshes_guided};
use crate::speed_plan::plan_speeds_in_scene;
use crate::spray::GunBody;
use crate::scene::{PartSource, Scene};
use crate::sim::program::{ScenePart, load_part};
use crate::sim::robot_check::{UnreachablePoses, check_path_on_robot};
use crate::trajectory::{PathWriteOptions, Trajectory, read_path, write_path};

/// Which way a metric gets better.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Better {
    /// Larger is better (coverage).
    Higher,
    /// Smaller is better (PCD, jerk, collisions).
    Lower,
}

/// Every metric a case row can hold: name, better direction (`None`: not compared with a
/// baseline), meaning.
pub const METRICS: &[(&str, Option<Better>, &str)] = &[
    ("pcd", Some(Better::Lower), "PCD against the expert path, ×1e4 mean form (the paper's tables)"),
    ("overlap_coverage", Some(Better::Higher), "overlap coverage, across strokes, r = 0.1"),
    ("area_coverage", Some(Better::Higher), "area coverage, across strokes, r = 0.1"),
    ("jerk", Some(Better::Lower), "the paper's jerk over the whole sequence"),
    ("jerk_within_strokes", Some(Better::Lower), "jerk within strokes only"),
    ("surface_median_mm", Some(Better::Lower), "median distance of the path's points from the part's surface, mm"),
    ("surface_p95_mm", Some(Better::Lower), "95th percentile of that distance, mm"),
    ("inside_share", Some(Better::Lower), "share of the path's points inside the part"),
    ("planned_surface_median_mm", Some(Better::Lower), "median distance of the planner's own points from the surface, before any repair, mm"),
    ("planned_inside_share", Some(Better::Lower), "share of the planner's own points inside the part, before any repair"),
    ("repair_rejected_share", Some(Better::Lower), "share of the planned poses the bounded repair rejected (guided)"),
    ("repair_repaint_share", None, "share of the planned poses left out as repaints of film at the target (guided, repaint_min_useful)"),
    ("repair_moved_max_mm", None, "largest move of a kept pose onto the surface (guided), mm"),
    ("robot_check_left_out_share", Some(Better::Lower), "share of the guided path's poses the check on the scene's robot left out (arm within 10 mm of the part)"),
    ("robot_check_unreachable_share", Some(Better::Lower), "share of the guided path's poses the robot check left out for want of an IK solution (the pose's, its approach's or its retreat's)"),
    ("spray_angle_median_deg", None, "median angle of the spray axis to the inward surface normal, degrees"),
    ("spray_angle_p95_deg", Some(Better::Lower), "its 95th percentile, degrees"),
    ("gun_clearance_min_mm", None, "smallest distance of the gun body from the part over the poses, mm"),
    ("gun_within_10mm_share", Some(Better::Lower), "share of poses with the gun body within 10 mm of the part"),
    ("poses", None, "poses in the path"),
    ("strokes", None, "strokes in the path"),
    ("plan_s", None, "wall time to plan the path, s"),
    ("speed_plan_in_spec_before", None, "the speed plan's film model: area share in spec at the path's nominal speeds"),
    ("speed_plan_in_spec", Some(Better::Higher), "the same at the speeds the plan kept"),
    ("speed_plan_coverage", Some(Better::Higher), "the plan's film model: area share ≥ the coverage threshold at the speeds kept"),
    ("speed_plan_scale_median", None, "median share of the scene's stroke speed the plan gave a segment (weighted by nominal time)"),
    ("speed_plan_flow_median", None, "median share of the gun's flow the plan gave a segment's stroke (weighted by nominal time)"),
    ("speed_plan_s", None, "wall time of the speed plan, s"),
    ("ik_success", Some(Better::Higher), "share of poses the IK reached"),
    ("collision_steps", Some(Better::Lower), "checked steps with the robot touching the part"),
    ("collision_steps_painting", Some(Better::Lower), "the same while painting"),
    ("joint_limit_events", Some(Better::Lower), "joint-limit events in the simulation"),
    ("tracking_rms_mm", Some(Better::Lower), "RMS tracking error of the nozzle, mm"),
    ("cycle_time_s", None, "program duration, s"),
    ("executed_jerk", Some(Better::Lower), "the paper's jerk of the executed path"),
    ("executed_overlap_coverage", Some(Better::Higher), "overlap coverage of the executed path"),
    ("thickness_coverage", Some(Better::Higher), "area share with film ≥ the scene's absolute threshold"),
    ("in_spec", Some(Better::Higher), "area share within target ± tolerance"),
    ("in_spec_best_flow", Some(Better::Higher), "area share within target ± tolerance at the gun flow that maximises it (a what-if: deposition is linear in the flow)"),
    ("best_flow_scale", None, "that flow as a multiple of the scene's"),
    ("film_mean_um", None, "area-weighted mean film, µm"),
    ("film_cov", Some(Better::Lower), "film coefficient of variation"),
    ("transfer_efficiency", Some(Better::Higher), "landed / sprayed paint"),
    ("overspray", Some(Better::Lower), "paint that missed the part / sprayed"),
    ("verdict_pass", Some(Better::Higher), "1 where the execution's verdict (robot and film) is PASS, else 0; its mean is the pass rate"),
    ("eval_s", None, "wall time of execution and deposition, s"),
];

/// The better direction of `metric` (`None` for counts and timings, or an unknown name).
pub fn metric_direction(metric: &str) -> Option<Better> {
    METRICS.iter().find(|(m, _, _)| *m == metric).and_then(|(_, b, _)| *b)
}

/// A source ready to plan.
enum Planner {
    Expert,
    Policy { policy: Box<Policy>, ddim_steps: usize, history: HistoryMode },
    Multipath { policy: Box<Policy>, ddim_steps: usize, candidates: usize },
    Guided { policy: Box<Policy>, ddim_steps: usize, guided: GuidedOptions },
    Regressor(Box<Regressor>, Option<bool>),
    Files { dir: PathBuf, ext: String },
}

/// What every case of a suite shares: the scenes per category and the loaded sources.
pub struct SuiteContext {
    config: SuiteConfig,
    base: PathBuf,
    /// Where case logs go, when the suite writes them.
    logs_dir: Option<PathBuf>,
    /// Where planned paths go, when the suite writes them.
    paths_dir: Option<PathBuf>,
    scenes: BTreeMap<Category, Scene>,
    planners: Vec<Planner>,
}

fn load_policy(base: &Path, model: &str) -> Result<Box<Policy>, SuiteError> {
    let dir = base.join(model);
    Policy::load(&dir).map(Box::new).map_err(|source| SuiteError::Model {
        dir,
        message: source.to_string(),
    })
}

impl SuiteContext {
    /// Loads the scenes of `categories` and every source's model; `base` is the suite file's
    /// folder, `out` the output folder (case logs go to its `logs/`).
    pub fn new(config: &SuiteConfig, base: &Path, out: &Path, categories: &[Category]) -> Result<Self, SuiteError> {
        let mut scenes = BTreeMap::new();
        for &c in categories {
            let mut scene = Scene::load(&config.scene_file(base, c))?;
            if let Some(e) = config.max_edge_mm {
                scene.film.max_edge_mm = e;
            }
            scenes.insert(c, scene);
        }
        let planners = config
            .sources
            .iter()
            .map(|s| {
                Ok(match &s.kind {
                    SourceKind::Expert {} => Planner::Expert,
                    SourceKind::Policy { model, ddim_steps, history } => Planner::Policy {
                        policy: load_policy(base, model)?,
                        ddim_steps: *ddim_steps,
                        history: *history,
                    },
                    SourceKind::Multipath { model, ddim_steps, candidates } => Planner::Multipath {
                        policy: load_policy(base, model)?,
                        ddim_steps: *ddim_steps,
                        candidates: *candidates,
                    },
                    SourceKind::Guided { model, ddim_steps, .. } => Planner::Guided {
                        policy: load_policy(base, model)?,
                        ddim_steps: *ddim_steps,
                        guided: s.kind.guided_options().expect("a guided source has guided options"),
                    },
                    SourceKind::Regressor { model, order } => {
                        let dir = base.join(model);
                        let regressor = Regressor::load(&dir).map_err(|e| SuiteError::Model {
                            dir,
                            message: e.to_string(),
                        })?;
                        Planner::Regressor(Box::new(regressor), *order)
                    }
                    SourceKind::Files { dir, ext } => Planner::Files {
                        dir: base.join(dir),
                        ext: ext.clone(),
                    },
                })
            })
            .collect::<Result<_, SuiteError>>()?;
        let logs_dir = config.logs.then(|| out.join(LOGS_DIR));
        let paths_dir = config.paths.then(|| out.join(PATHS_DIR));
        Ok(Self {
            config: config.clone(),
            base: base.to_path_buf(),
            logs_dir,
            paths_dir,
            scenes,
            planners,
        })
    }

    /// The suite file's folder.
    pub fn base(&self) -> &Path {
        &self.base
    }

    fn scene_of(&self, part: &PartSource) -> Scene {
        let mut scene = self.scenes[&part.category()].clone();
        scene.part.source = part.clone();
        scene
    }

    /// The case's path, with the guided planner's repair report.
    fn plan(&self, case: &Case, part: &ScenePart, expert: Option<&Trajectory>) -> Result<(Trajectory, Option<RepairReport>), String> {
        match &self.planners[case.source] {
            Planner::Guided { policy, ddim_steps, guided } => {
                let options = PlanOptions {
                    ddim_steps: *ddim_steps,
                    seed: case.seed,
                    ..Default::default()
                };
                let scene = self.scene_of(&case.part);
                let guided = guided.with_gun(&scene.gun.spray_gun());
                let planned = plan_meshes_guided(policy, &[(&part.mesh, part.category)], &options, &guided)
                    .map_err(|e| e.to_string())?
                    .pop()
                    .flatten()
                    .ok_or("the planner produced no path")?;
                Ok((planned.path, Some(planned.repair)))
            }
            _ => self.plan_path(case, part, expert).map(|p| (p, None)),
        }
    }

    fn plan_path(&self, case: &Case, part: &ScenePart, expert: Option<&Trajectory>) -> Result<Trajectory, String> {
        let no_path = || "the planner produced no path".to_string();
        let meshes = [(&part.mesh, part.category)];
        match &self.planners[case.source] {
            Planner::Expert => expert.cloned().ok_or_else(|| "the part is a mesh without an expert path".to_string()),
            Planner::Policy { policy, ddim_steps, history } => {
                let options = PlanOptions {
                    ddim_steps: *ddim_steps,
                    seed: case.seed,
                    zero_history: *history == HistoryMode::Zeros,
                };
                plan_meshes(policy, &meshes, &options)
                    .map_err(|e| e.to_string())?
                    .pop()
                    .flatten()
                    .ok_or_else(no_path)
            }
            Planner::Multipath { policy, ddim_steps, candidates } => {
                // The candidates are one batch of the same cloud: each batch slot draws its own noise.
                let batch = vec![meshes[0]; *candidates];
                let options = PlanOptions {
                    ddim_steps: *ddim_steps,
                    seed: case.seed,
                    ..Default::default()
                };
                let paths = plan_meshes(policy, &batch, &options).map_err(|e| e.to_string())?;
                let normalization = Normalization::of_mesh(&part.mesh, ScaleSource::Category(part.category));
                let score = |p: &Trajectory| {
                    geometric_metrics(&part.mesh, p, None, &normalization, &GeometricOptions::default())
                        .map(|m| (m.coverage.across_strokes.overlap, -m.jerk.paper))
                        .unwrap_or((f64::NEG_INFINITY, f64::NEG_INFINITY))
                };
                paths
                    .into_iter()
                    .flatten()
                    .map(|p| (score(&p), p))
                    .max_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal))
                    .map(|(_, p)| p)
                    .ok_or_else(no_path)
            }
            Planner::Guided { .. } => unreachable!("planned by plan()"),
            Planner::Regressor(r, order) => r
                .plan_mesh(&part.mesh, part.category, case.seed, *order)
                .map_err(|e| e.to_string())?
                .ok_or_else(no_path),
            Planner::Files { dir, ext } => {
                let file = dir.join(part.category.name()).join(format!("{}.{ext}", part_id(&case.part)));
                read_path(&file, None).map_err(|e| e.to_string())
            }
        }
    }

    /// Writes one of `case`'s files (`what`: its log, its path file) as `dir/name`. The folder is
    /// made here, not before the suite starts, so a suite that cannot start leaves `out` alone. A
    /// file that cannot be written is a warning: it costs the file, not the case's metrics.
    fn write_case_file(&self, case: &Case, dir: &Path, name: &str, what: &str, write: impl FnOnce(&Path) -> Result<(), String>) {
        let written = std::fs::create_dir_all(dir)
            .map_err(|e| format!("{}: {e}", dir.display()))
            .and_then(|()| write(&dir.join(name)));
        if let Err(e) = written {
            eprintln!("warning: {}: no {what} ({e})", case.key(&self.config));
        }
    }

    /// Runs `case`; a failure is a row with its reason, not an error.
    pub fn run(&self, case: &Case) -> CaseRecord {
        let mut record = CaseRecord {
            key: case.key(&self.config),
            category: case.part.category().name().to_string(),
            part: part_id(&case.part),
            domain: case.domain.clone(),
            source: self.config.sources[case.source].name.clone(),
            seed: case.seed,
            error: None,
            metrics: BTreeMap::new(),
        };
        if let Err(e) = self.measure(case, &mut record.metrics) {
            record.error = Some(e);
        }
        record.metrics.retain(|_, v| v.is_finite());
        record
    }

    fn measure(&self, case: &Case, m: &mut BTreeMap<String, f64>) -> Result<(), String> {
        let scene = self.scene_of(&case.part);
        let part = load_part(&scene).map_err(|e| e.to_string())?;
        // A user's mesh has no expert path: the expert source cannot run on it, and the other
        // sources' rows have no PCD.
        let expert = part.expert.clone();
        let started = Instant::now();
        let (mut path, repair) = self.plan(case, &part, expert.as_ref())?;
        m.insert("plan_s".into(), started.elapsed().as_secs_f64());
        if repair.is_some() && self.config.execution {
            // The guided planner sees the robot (`covsim eval --planner guided`).
            let (kept, check) = check_path_on_robot(&scene, &part, &path, UnreachablePoses::LeaveOut).map_err(|e| e.to_string())?;
            let planned = (check.poses_left_out + check.poses_kept).max(1) as f64;
            m.insert("robot_check_left_out_share".into(), check.poses_left_out as f64 / planned);
            m.insert("robot_check_unreachable_share".into(), check.unreachable_left_out as f64 / planned);
            path = kept;
        }
        if self.config.execution && self.config.sources[case.source].speed_plans() {
            let (timed, report) = plan_speeds_in_scene(&scene, &part, &path, &self.config.sources[case.source].speed_plan_options()).map_err(|e| e.to_string())?;
            for (name, v) in [
                ("speed_plan_in_spec_before", report.in_spec_before),
                ("speed_plan_in_spec", report.in_spec_after),
                ("speed_plan_coverage", report.coverage_after),
                ("speed_plan_scale_median", report.scale_median),
                ("speed_plan_flow_median", report.flow_median),
                ("speed_plan_s", report.plan_s),
            ] {
                m.insert(name.into(), v);
            }
            path = timed;
        }
        if let Some(dir) = &self.paths_dir {
            self.write_case_file(case, dir, &path_file_name(&case.key(&self.config)), "path file", |file| {
                write_path(&path, file, &PathWriteOptions::default()).map_err(|e| e.to_string())
            });
        }
        let normalization = Normalization::of_mesh(&part.mesh, ScaleSource::Category(part.category));
        let g = geometric_metrics(&part.mesh, &path, expert.as_ref(), &normalization, &GeometricOptions::default())
            .map_err(|e| e.to_string())?;
        insert_geometric(m, &g);
        // The planner's own points: before the guided planner's repair, else the path's.
        let (raw_median, raw_inside) = repair.map_or((g.surface.median_mm, g.surface.inside_share), |r| (r.raw_surface_median_mm, r.raw_inside_share));
        m.insert("planned_surface_median_mm".into(), raw_median);
        m.insert("planned_inside_share".into(), raw_inside);
        if let Some(r) = &repair {
            m.insert("repair_rejected_share".into(), r.rejected_share());
            m.insert("repair_repaint_share".into(), r.repaint_share());
            m.insert("repair_moved_max_mm".into(), r.moved_max_mm);
        }
        if !self.config.execution {
            insert_spray_poses(m, spray_pose_metrics(&part.mesh, &path, scene.gun.standoff_m, &GunBody::default()));
            return Ok(());
        }
        let started = Instant::now();
        let eval = evaluate_path(&scene, &part, &path).map_err(|e| e.to_string())?;
        // The evaluation measured the planned poses beside the program.
        insert_spray_poses(m, eval.planned_spray_poses);
        let spec = scene.film.spec();
        let e = eval_metrics(&part, "", &path, &eval, None, &scene).map_err(|e| e.to_string())?;
        let eval_s = started.elapsed().as_secs_f64();
        if let Some(dir) = &self.logs_dir {
            self.write_case_file(case, dir, &log_file_name(&case.key(&self.config)), "log", |file| {
                write_rrd(file, &eval, &path, None, &spec).map_err(|e| e.to_string())
            });
        }
        let r = &e.execution.report;
        let p = &e.paint;
        for (name, v) in [
            ("ik_success", r.ik_success_rate),
            ("collision_steps", r.collision_steps as f64),
            ("collision_steps_painting", r.collision_steps_painting as f64),
            ("joint_limit_events", r.joint_limit_events as f64),
            ("tracking_rms_mm", r.rms_tracking_error_m * 1e3),
            ("cycle_time_s", r.cycle_time_s),
            ("executed_jerk", e.executed.jerk.paper),
            ("executed_overlap_coverage", e.executed.coverage.across_strokes.overlap),
            ("thickness_coverage", p.coverage.absolute),
            ("in_spec", p.coverage.in_spec),
            ("in_spec_best_flow", p.flow_fit.in_spec),
            ("best_flow_scale", p.flow_fit.scale),
            ("film_mean_um", p.thickness.mean_um),
            ("film_cov", p.thickness.cov),
            ("transfer_efficiency", p.transfer_efficiency),
            ("overspray", p.overspray_share),
            ("verdict_pass", f64::from(u8::from(r.verdict.pass))),
            ("eval_s", eval_s),
        ] {
            m.insert(name.into(), v);
        }
        Ok(())
    }
}

/// The folder of a suite's case logs, inside its output folder.
pub const LOGS_DIR: &str = "logs";

/// The log file of the case `key` (`category/part/source/seed` → `category__part__source__seed.rrd`).
pub fn log_file_name(key: &str) -> String {
    format!("{}.rrd", case_file_stem(key))
}

/// A case key as a file name (`/` cannot be in one).
fn case_file_stem(key: &str) -> String {
    key.replace('/', "__")
}

/// The folder of a suite's planned paths, inside its output folder.
pub const PATHS_DIR: &str = "paths";

/// The path file of the case `key` in [`PATHS_DIR`].
pub fn path_file_name(key: &str) -> String {
    format!("{}.csv", case_file_stem(key))
}

/// The planned poses' spray angle and gun clearance, where the path has directions.
fn insert_spray_poses(m: &mut BTreeMap<String, f64>, poses: Option<SprayPoseMetrics>) {
    if let Some(s) = poses {
        m.insert("spray_angle_median_deg".into(), s.spray_angle_median_deg);
        m.insert("spray_angle_p95_deg".into(), s.spray_angle_p95_deg);
        m.insert("gun_clearance_min_mm".into(), s.gun_clearance_min_mm);
        m.insert("gun_within_10mm_share".into(), s.gun_within_10mm_share);
    }
}

fn insert_geometric(m: &mut BTreeMap<String, f64>, g: &GeometricMetrics) {
    m.insert("pcd".into(), g.pcd.as_ref().map_or(f64::NAN, |p| p.release_1e4_mean));
    m.insert("overlap_coverage".into(), g.coverage.across_strokes.overlap);
    m.insert("area_coverage".into(), g.coverage.across_strokes.area);
    m.insert("jerk".into(), g.jerk.paper);
    m.insert("jerk_within_strokes".into(), g.jerk.within_strokes.unwrap_or(f64::NAN));
    m.insert("surface_median_mm".into(), g.surface.median_mm);
    m.insert("surface_p95_mm".into(), g.surface.p95_mm);
    m.insert("inside_share".into(), g.surface.inside_share);
    m.insert("poses".into(), g.poses as f64);
    m.insert("strokes".into(), g.strokes as f64);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_metric_is_named_once_and_directions_are_known() {
        let mut names: Vec<&str> = METRICS.iter().map(|(n, _, _)| *n).collect();
        names.sort();
        let n = names.len();
        names.dedup();
        assert_eq!(names.len(), n);
        assert_eq!(metric_direction("overlap_coverage"), Some(Better::Higher));
        assert_eq!(metric_direction("pcd"), Some(Better::Lower));
        assert_eq!(metric_direction("poses"), None);
        assert_eq!(metric_direction("no such metric"), None);
        // Every metric a row can hold is listed, with its meaning for summary.md.
        for name in ["speed_plan_in_spec", "robot_check_unreachable_share", "best_flow_scale"] {
            assert!(names.contains(&name), "{name}");
        }
    }
}
