//! The rerun log of an evaluation (`.rrd`): the part coloured by film thickness as it builds up,
//! the planned path coloured by time, the executed and reference paths, the robot's links and
//! the gun's cone moving, and coverage / thickness / tracking time series.
//!
//! Entities (world frame, z up): `world/part` (turns with the turntable) holding `mesh` (the
//! film as it builds up), `final_film` (the finished film, static, so it is there at every
//! time), `planned`, `executed`, `reference`; `world/program/<segment>` the robot program's
//! nozzle path coloured by what each part does (approach, stroke, retreat, transition, hop, home);
//! `world/robot/visual/<n>_<link>` one per visual mesh of a link (`robot::visual`), and
//! `world/robot/<n>_<link>` one per collision shape of the links drawn without one (a collision
//! mesh as the hull the check uses), and `world/robot/not_drawn/<n>_<link>` a warning for each
//! link whose visual is not drawn;
//! `world/gun/cone`; `series/*` scalars.
//! Timelines: `sim_time` (seconds) and `step` (simulation step index).
//!
//! The log carries a blueprint (the Rust SDK sends layouts, views' contents and the time
//! panel's state; it cannot set the time cursor): the finished film beside the simulation and
//! its series, the time panel on `sim_time` following the latest data, so the viewer opens on
//! the end of the run.

use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector3};
use re_sdk::log::TimeColumn;
use re_sdk::{RecordingStream, RecordingStreamBuilder, RecordingStreamError};
use re_sdk_types::archetypes::{
    Boxes3D, Cylinders3D, Ellipsoids3D, LineStrips3D, Mesh3D, Points3D, Scalars, TextLog, Transform3D, ViewCoordinates,
};
use re_sdk_types::components::{Color, FillMode, TextLogLevel};
use re_sdk_types::datatypes::Quaternion;

use crate::eval::PathEvaluation;
use crate::metrics::execution::FilmSpec;
use crate::robot::{DEFAULT_LINK_COLOR, LinkShape, RobotModel, ShapeKind, robot_visuals};
use crate::sim::motion::SegmentKind;
use crate::sim::program::ProgramRun;
use crate::spray::face_to_vertex;
use crate::trajectory::Trajectory;

/// The robot and gun are logged at this rate of simulated time, Hz.
const ROBOT_LOG_HZ: f64 = 10.0;

/// Errors writing the log.
#[derive(Debug, thiserror::Error)]
#[error("{path}: rerun: {message}", path = path.display())]
pub struct RrdError {
    /// The file.
    pub path: std::path::PathBuf,
    /// What failed.
    pub message: String,
}

fn f32x3(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// A pose's translation and rotation as rerun takes them.
fn translation_rotation(pose: &Isometry3<f64>) -> ([f32; 3], Quaternion) {
    let q = pose.rotation.coords;
    (
        f32x3(&Point3::from(pose.translation.vector)),
        Quaternion::from_xyzw([q.x as f32, q.y as f32, q.z as f32, q.w as f32]),
    )
}

fn transform(pose: &Isometry3<f64>) -> Transform3D {
    let (translation, rotation) = translation_rotation(pose);
    Transform3D::from_translation_rotation(translation, rotation)
}

/// Viridis-like colour of `share` in [0, 1] (the PNG's scale); grey for nothing.
fn thickness_colour(um: f64, scale_max_um: f64) -> Color {
    if um <= 0.0 {
        return Color::from_rgb(150, 150, 150);
    }
    let [r, g, b] = super::thickness_png::colormap(um / scale_max_um);
    Color::from_rgb(r as u8, g as u8, b as u8)
}

/// Time colours along a path: dark blue at the start, yellow at the end.
fn time_colours(n: usize) -> Vec<Color> {
    (0..n)
        .map(|i| {
            let [r, g, b] = super::thickness_png::colormap(i as f64 / (n.max(2) - 1) as f64);
            Color::from_rgb(r as u8, g as u8, b as u8)
        })
        .collect()
}

fn strips(path: &Trajectory) -> Vec<Vec<[f32; 3]>> {
    path.strokes()
        .into_iter()
        .map(|r| path.points()[r].iter().map(f32x3).collect())
        .collect()
}

/// Writes a log to `file` whole or not at all: `fill` logs into the recording of `builder`,
/// saved beside `file`, which replaces `file` once flushed.
fn save_log(
    file: &Path,
    builder: RecordingStreamBuilder,
    fill: impl FnOnce(&RecordingStream) -> Result<(), RecordingStreamError>,
) -> Result<(), RrdError> {
    let err = |e: &dyn std::fmt::Display| RrdError {
        path: file.into(),
        message: e.to_string(),
    };
    let tmp = file.with_extension("rrd.partial");
    let rec = builder.save(&tmp).map_err(|e| err(&e))?;
    fill(&rec).map_err(|e| err(&e))?;
    rec.flush_blocking().map_err(|e| err(&e))?;
    drop(rec);
    std::fs::rename(&tmp, file).map_err(|e| err(&e))
}

/// Writes the log of `eval` (path `path`, optional `reference`) to `file`.
pub fn write_rrd(
    file: &Path,
    eval: &PathEvaluation,
    path: &Trajectory,
    reference: Option<&Trajectory>,
    spec: &FilmSpec,
) -> Result<(), RrdError> {
    save_log(file, RecordingStreamBuilder::new("covsim_eval").with_blueprint(eval_blueprint()), |rec| {
        log_all(rec, eval, path, reference, spec)
    })
}

/// The layout: the finished film with the program and the executed path (no robot, no planned
/// path over the film) on the left; the simulation (everything but the finished film) above
/// the series on the right.
fn eval_blueprint() -> re_sdk::blueprint::Blueprint {
    use re_sdk::blueprint::{Blueprint, Horizontal, Spatial3DView, TimePanel, TimeSeriesView, Vertical};
    let result = Spatial3DView::new("finished film")
        .with_origin("/world")
        .with_contents([
            "+ /world/**",
            "- /world/part/mesh",
            "- /world/part/planned",
            "- /world/part/planned_strokes",
            "- /world/robot/**",
            "- /world/gun/**",
        ]);
    let simulation = Spatial3DView::new("simulation")
        .with_origin("/world")
        .with_contents(["+ /world/**", "- /world/part/final_film"]);
    // One plot per unit: coverage (a share), thickness (µm) and tracking error (mm).
    let series = |name: &str, entity: &str| TimeSeriesView::new(name).with_origin("/series").with_contents([format!("+ /series/{entity}")]);
    let plots = Horizontal::new([
        series("film coverage (share ≥ threshold)", "thickness_coverage").into(),
        series("mean film, µm", "mean_thickness_um").into(),
        series("tracking error, mm", "tracking_error_mm").into(),
    ]);
    Blueprint::new(Horizontal::new([
        result.into(),
        Vertical::new([simulation.into(), plots.into()])
            .with_row_shares([3.0, 2.0])
            .into(),
    ]))
    .with_time_panel(
        TimePanel::new()
            .with_timeline("sim_time")
            .with_play_state(re_sdk::blueprint::components::PlayState::Following),
    )
}

/// Colour of a program segment in the log.
/// The colour of links drawn by their collision shapes.
fn robot_colour() -> Color {
    let [r, g, b, a] = DEFAULT_LINK_COLOR;
    Color::from_unmultiplied_rgba(r, g, b, a)
}

fn segment_colour(kind: SegmentKind) -> Color {
    let (r, g, b) = match kind {
        SegmentKind::Home => (130, 130, 130),
        SegmentKind::Approach => (40, 170, 70),
        SegmentKind::Stroke => (30, 90, 220),
        SegmentKind::Retreat => (240, 150, 20),
        SegmentKind::TurntableWait => (0, 0, 0),
        SegmentKind::Transition => (170, 60, 190),
        SegmentKind::Hop => (230, 60, 120),
    };
    Color::from_rgb(r, g, b)
}

/// The program's nozzle path split into runs of one segment kind (a segment takes the kind of
/// the point it ends at), world frame: kind → strips.
fn program_strips(run: &ProgramRun) -> Vec<(SegmentKind, Vec<Vec<[f32; 3]>>)> {
    let points = &run.program.points;
    let mut out: Vec<(SegmentKind, Vec<Vec<[f32; 3]>>)> = Vec::new();
    let world = |i: usize| f32x3(&(run.base * points[i].nozzle.0));
    let mut previous_kind = None;
    for i in 1..points.len() {
        let kind = points[i].kind;
        let slot = match out.iter().position(|(k, _)| *k == kind) {
            Some(s) => s,
            None => {
                out.push((kind, Vec::new()));
                out.len() - 1
            }
        };
        let strips = &mut out[slot].1;
        if previous_kind != Some(kind) || strips.is_empty() {
            strips.push(vec![world(i - 1)]);
        }
        strips.last_mut().expect("a strip was started").push(world(i));
        previous_kind = Some(kind);
    }
    out
}

fn log_all(
    rec: &RecordingStream,
    eval: &PathEvaluation,
    path: &Trajectory,
    reference: Option<&Trajectory>,
    spec: &FilmSpec,
) -> Result<(), RecordingStreamError> {
    let run = &eval.run;
    rec.log_static("world", &ViewCoordinates::RIGHT_HAND_Z_UP())?;
    // The part: geometry once, colours at every film snapshot.
    let mesh = eval.surface.mesh();
    let positions: Vec<[f32; 3]> = mesh.vertices().iter().map(f32x3).collect();
    let triangles: Vec<[u32; 3]> = mesh.faces().to_vec();
    let scale_max_um = 2.0 * spec.target_um;
    // The geometry is static; the colours are not, even the first grey ones: a static component
    // would hide every later value of it (rerun's static data shadows temporal data).
    rec.log_static("world/part/mesh", &Mesh3D::new(positions).with_triangle_indices(triangles))?;
    rec.set_time_sequence("step", 0);
    rec.set_duration_secs("sim_time", 0.0);
    rec.log(
        "world/part/mesh",
        &Mesh3D::update_fields().with_vertex_colors(vec![Color::from_rgb(150, 150, 150); mesh.vertices().len()]),
    )?;
    rec.log_static(
        "world/part/planned",
        &Points3D::new(path.points().iter().map(f32x3))
            .with_colors(time_colours(path.len()))
            .with_radii([0.004f32]),
    )?;
    rec.log_static(
        "world/part/planned_strokes",
        &LineStrips3D::new(strips(path)).with_radii([0.001f32]),
    )?;
    rec.log_static(
        "world/part/executed",
        &LineStrips3D::new(strips(&eval.executed))
            .with_colors([Color::from_rgb(220, 40, 40)])
            .with_radii([0.002f32]),
    )?;
    if let Some(reference) = reference {
        rec.log_static(
            "world/part/reference",
            &LineStrips3D::new(strips(reference))
                .with_colors([Color::from_rgb(40, 160, 220)])
                .with_radii([0.0015f32]),
        )?;
    }
    for (kind, strips) in program_strips(run) {
        rec.log_static(
            format!("world/program/{}", kind.name()),
            &LineStrips3D::new(strips)
                .with_colors([segment_colour(kind)])
                .with_radii([0.0025f32]),
        )?;
    }
    // The robot: each link by its visual meshes where they could be read, else by its collision
    // shapes, static in their own frames (moved below at every logged step).
    let visuals = robot_visuals(&run.robot_source, &run.robot);
    for (n, v) in visuals.meshes.iter().enumerate() {
        rec.log_static(
            format!("world/robot/visual/{n}_{}", v.link),
            &Mesh3D::new(v.vertices.iter().copied())
                .with_triangle_indices(v.triangles.iter().copied())
                .with_vertex_colors(v.vertex_colors.iter().map(|&[r, g, b, a]| Color::from_unmultiplied_rgba(r, g, b, a))),
        )?;
    }
    for (n, (link, why)) in visuals.not_drawn.iter().enumerate() {
        rec.log_static(
            format!("world/robot/not_drawn/{n}_{link}"),
            &TextLog::new(format!("link '{link}': {why}")).with_level(TextLogLevel::WARN),
        )?;
    }
    // The shapes of the links drawn without visual meshes, with their index among all shapes.
    let drawn_shapes: Vec<(usize, &LinkShape)> = run.robot.shapes.iter().enumerate().filter(|(_, s)| !visuals.draws(&s.link)).collect();
    for &(n, shape) in &drawn_shapes {
        let entity = format!("world/robot/{n}_{}", shape.link);
        let colour = robot_colour();
        match shape.kind {
            ShapeKind::Box { half_extents } => rec.log_static(
                entity.as_str(),
                &Boxes3D::from_half_sizes([half_extents.map(|v| v as f32)])
                    .with_colors([colour])
                    .with_fill_mode(FillMode::Solid),
            )?,
            ShapeKind::Cylinder { radius, half_length } | ShapeKind::Capsule { radius, half_length } => {
                rec.log_static(
                    entity.as_str(),
                    &Cylinders3D::from_lengths_and_radii(
                        [2.0 * half_length as f32],
                        [radius as f32],
                    )
                    .with_colors([colour])
                    .with_fill_mode(FillMode::Solid),
                )?
            }
            ShapeKind::Sphere { radius } => rec.log_static(
                entity.as_str(),
                &Ellipsoids3D::from_radii([radius as f32])
                    .with_colors([colour])
                    .with_fill_mode(FillMode::Solid),
            )?,
            // A collision mesh: the hull the check uses, as triangles (as points if parry cannot
            // triangulate it again).
            ShapeKind::ConvexHull { ref vertices, .. } => {
                let points: Vec<parry3d::math::Vector> = vertices.iter().map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32)).collect();
                match parry3d::transformation::try_convex_hull(&points) {
                    Ok((hull, triangles)) => rec.log_static(
                        entity.as_str(),
                        &Mesh3D::new(hull.iter().map(|p| [p.x, p.y, p.z]))
                            .with_triangle_indices(triangles)
                            .with_vertex_colors(vec![colour; hull.len()]),
                    )?,
                    Err(_) => rec.log_static(
                        entity.as_str(),
                        &Points3D::new(points.iter().map(|p| [p.x, p.y, p.z]))
                            .with_colors([colour])
                            .with_radii([0.005f32]),
                    )?,
                }
            }
        }
    }
    let strokes = path.strokes();
    let stroke_at = |t: f64| {
        strokes
            .partition_point(|r| run.pose_times_s[r.start] <= t)
            .saturating_sub(1)
    };
    let steps = &run.execution.steps;
    let dt = steps.get(1).map_or(1.0, |s| s.time_s) - steps.first().map_or(0.0, |s| s.time_s);
    let stride = ((1.0 / ROBOT_LOG_HZ / dt.max(1e-9)).round() as usize).max(1);
    let gun = &eval.run.nozzle;
    let cone_length = 1.2 * eval.gun.standoff_m;
    let cone_radius = cone_length * eval.gun.cone_half_angle_deg.to_radians().tan();
    // The moving things are sent a column per entity (one call for the whole run, not one per
    // entity and step: rerun's per-call cost was most of the log's time), the part's frame as
    // rows where it turns.
    let robot_entities: Vec<(String, Option<usize>, Isometry3<f64>)> = drawn_shapes
        .iter()
        .map(|&(n, shape)| (format!("world/robot/{n}_{}", shape.link), shape.joint, shape.offset))
        .chain(visuals.meshes.iter().enumerate().map(|(n, v)| (format!("world/robot/visual/{n}_{}", v.link), v.joint, v.offset)))
        .collect();
    let mut poses: Vec<Vec<Isometry3<f64>>> = vec![Vec::new(); robot_entities.len()];
    let (mut step_indices, mut times_s) = (Vec::new(), Vec::new());
    let (mut cone_strips, mut cone_lengths, mut tracking_mm) = (Vec::new(), Vec::new(), Vec::new());
    let mut last_stroke = usize::MAX;
    for (i, step) in steps.iter().enumerate().step_by(stride) {
        step_indices.push(i as i64);
        times_s.push(step.time_s);
        let k = stroke_at(step.time_s);
        if k != last_stroke {
            rec.set_time_sequence("step", i as i64);
            rec.set_duration_secs("sim_time", step.time_s);
            rec.log("world/part", &transform(&(run.base * gun.part_in_root_at(gun.angles[k]))))?;
            last_stroke = k;
        }
        let frames = run.robot.joint_frames(&step.joints);
        for (entity, &(_, joint, offset)) in poses.iter_mut().zip(&robot_entities) {
            entity.push(run.base * RobotModel::riding_pose(&frames, joint, &offset));
        }
        // The cone: rays from the nozzle to a circle 1.2 standoffs out, drawn only while painting.
        let nozzle = run.base * step.nozzle;
        let painting = run.painting_stroke(&strokes, step.time_s).is_some();
        let origin = Point3::from(nozzle.translation.vector);
        let rays = if painting { 12 } else { 0 };
        cone_strips.extend((0..rays).map(|j| {
            let phi = std::f64::consts::TAU * j as f64 / 12.0;
            let local = Vector3::new(cone_length, cone_radius * phi.cos(), cone_radius * phi.sin());
            vec![f32x3(&origin), f32x3(&(nozzle * Point3::from(local)))]
        }));
        cone_lengths.push(rays);
        tracking_mm.push(step.tracking_error_m * 1e3);
    }
    let timelines = || {
        [
            TimeColumn::new_sequence("step", step_indices.iter().copied()),
            TimeColumn::new_duration_secs("sim_time", times_s.iter().copied()),
        ]
    };
    for ((entity, _, _), poses) in robot_entities.iter().zip(&poses) {
        let (translations, rotations): (Vec<_>, Vec<_>) = poses.iter().map(translation_rotation).unzip();
        let columns = Transform3D::update_fields()
            .with_many_translation(translations)
            .with_many_quaternion(rotations)
            .columns_of_unit_batches()?;
        rec.send_columns(entity.as_str(), timelines(), columns)?;
    }
    // A row per step with its strips (12 while painting, none else) and one colour, as a log
    // call of the whole cone would write.
    let strips = LineStrips3D::update_fields().with_strips(cone_strips).columns(cone_lengths)?;
    let colours = LineStrips3D::update_fields()
        .with_colors(vec![Color::from_rgb(30, 120, 255); step_indices.len()])
        .columns_of_unit_batches()?;
    rec.send_columns("world/gun/cone", timelines(), strips.chain(colours))?;
    rec.send_columns(
        "series/tracking_error_mm",
        timelines(),
        Scalars::new(tracking_mm).columns_of_unit_batches()?,
    )?;
    // The film as it builds up.
    let areas = eval.surface.areas();
    let total_area: f64 = areas.iter().sum();
    for (t, film_um) in &eval.deposition.snapshots {
        let step = (t / dt.max(1e-9)).round() as i64;
        rec.set_time_sequence("step", step);
        rec.set_duration_secs("sim_time", *t);
        let face: Vec<f64> = film_um.iter().map(|v| f64::from(*v)).collect();
        let vertex = face_to_vertex(mesh, areas, &face);
        rec.log(
            "world/part/mesh",
            &Mesh3D::update_fields()
                .with_vertex_colors(vertex.iter().map(|v| thickness_colour(*v, scale_max_um))),
        )?;
        let covered: f64 = face
            .iter()
            .zip(areas)
            .filter(|(v, _)| **v >= spec.threshold_um)
            .map(|(_, a)| a)
            .sum();
        let mean: f64 = face.iter().zip(areas).map(|(v, a)| v * a).sum::<f64>() / total_area;
        rec.log("series/thickness_coverage", &Scalars::new([covered / total_area]))?;
        rec.log("series/mean_thickness_um", &Scalars::new([mean]))?;
    }
    // The finished film, there at every time.
    let final_um: Vec<f64> = eval.deposition.thickness_m.iter().map(|t| t * 1e6).collect();
    let vertex = face_to_vertex(mesh, areas, &final_um);
    rec.log_static(
        "world/part/final_film",
        &Mesh3D::new(mesh.vertices().iter().map(f32x3))
            .with_triangle_indices(mesh.faces().to_vec())
            .with_vertex_colors(vertex.iter().map(|v| thickness_colour(*v, scale_max_um))),
    )?;
    Ok(())
}

/// Writes a training loss curve (`series/loss` on the `step` timeline) to `file`.
pub fn write_loss_rrd(
    file: &Path,
    history: &[crate::policy::train::LossPoint],
    curve: &[crate::policy::validation::CurvePoint],
) -> Result<(), RrdError> {
    save_log(file, RecordingStreamBuilder::new("covsim_train"), |rec| {
        for p in history {
            rec.set_time_sequence("step", p.step as i64);
            rec.log("series/loss", &Scalars::new([p.loss]))?;
        }
        // The validation curve on the same step timeline, and on a timeline of training CPU time.
        for p in curve {
            rec.set_time_sequence("step", p.step as i64);
            rec.set_duration_secs("training_cpu", p.cpu_s);
            for c in &p.categories {
                let log = |what: &str, v: f64| rec.log(format!("validation/{what}/{}", c.category), &Scalars::new([v]));
                log("overlap_coverage", c.overlap_coverage)?;
                log("surface_median_mm", c.surface_median_mm)?;
                log("inside_share", c.inside_share)?;
            }
        }
        Ok(())
    })
}

/// Writes the log of one program in two engines to `file`: the part (`part`, its frame, placed
/// as at the start), each engine's executed nozzle path (`world/<engine>/executed`, static) and
/// the nozzle at every logged instant, and the distance between the two nozzles over time
/// (`series/nozzle_difference_mm`).
pub fn write_engines_rrd(file: &Path, part: &crate::geometry::TriMesh, a: &ProgramRun, b: &ProgramRun) -> Result<(), RrdError> {
    save_log(file, RecordingStreamBuilder::new("covsim_engines"), |rec| {
        rec.log_static("world", &ViewCoordinates::RIGHT_HAND_Z_UP())?;
        let placed = a.base * a.nozzle.part_in_root_at(a.nozzle.angles.first().copied().unwrap_or(0.0));
        rec.log_static(
            "world/part",
            &Mesh3D::new(part.vertices().iter().map(|p| f32x3(&(placed * p))))
                .with_triangle_indices(part.faces().to_vec())
                .with_vertex_colors(vec![Color::from_rgb(150, 150, 150); part.vertices().len()]),
        )?;
        let colours = [Color::from_rgb(220, 40, 40), Color::from_rgb(40, 120, 230)];
        for (run, colour) in [a, b].into_iter().zip(colours) {
            let path: Vec<[f32; 3]> = run.execution.steps.iter().map(|s| f32x3(&Point3::from((run.base * s.nozzle).translation.vector))).collect();
            rec.log_static(
                format!("world/{}/executed", run.report.engine.name()),
                &LineStrips3D::new([path]).with_colors([colour]).with_radii([0.0015f32]),
            )?;
        }
        let steps = a.execution.steps.len().min(b.execution.steps.len());
        let dt = a.execution.steps.get(1).map_or(1.0, |s| s.time_s) - a.execution.steps.first().map_or(0.0, |s| s.time_s);
        let stride = ((1.0 / ROBOT_LOG_HZ / dt.max(1e-9)).round() as usize).max(1);
        for i in (0..steps).step_by(stride) {
            let (x, y) = (&a.execution.steps[i], &b.execution.steps[i]);
            rec.set_time_sequence("step", i as i64);
            rec.set_duration_secs("sim_time", x.time_s);
            for (run, s) in [(a, x), (b, y)] {
                rec.log(
                    format!("world/{}/nozzle", run.report.engine.name()),
                    &Points3D::new([f32x3(&Point3::from((run.base * s.nozzle).translation.vector))]).with_radii([0.01f32]),
                )?;
            }
            let d = (x.nozzle.translation.vector - y.nozzle.translation.vector).norm() * 1e3;
            rec.log("series/nozzle_difference_mm", &Scalars::new([d]))?;
        }
        Ok(())
    })
}
