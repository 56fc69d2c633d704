//! Where the nozzle must be for a path in a scene: the turntable angle of every stroke, the
//! nozzle targets in the robot's root frame, and the part (and turntable plate) as it stands at
//! any angle.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::SimError;
use super::scene_part::ScenePart;
use super::turntable::table_mesh;
use crate::geometry::TriMesh;
use crate::scene::Scene;
use crate::trajectory::Trajectory;

/// The turntable angle of every stroke: the multiple of 90° that turns the stroke's mean spray
/// direction most nearly away from the robot (so the surface faces it); with no turntable, 0.
/// Strokes sprayed vertically keep the previous angle.
fn turntable_angles(
    path: &Trajectory,
    part_world: &Isometry3<f64>,
    base: &Isometry3<f64>,
    turntable: bool,
) -> Vec<f64> {
    let strokes = path.strokes();
    if !turntable {
        return vec![0.0; strokes.len()];
    }
    let dirs = path.directions().expect("checked by the caller");
    // Horizontal direction from the robot's base towards the part.
    let away = (part_world.translation.vector - base.translation.vector).xy();
    let away = if away.norm() > 1e-9 {
        away.normalize()
    } else {
        nalgebra::Vector2::x()
    };
    let mut previous = 0.0;
    strokes
        .iter()
        .map(|r| {
            let mean: Vector3<f64> = r
                .clone()
                .map(|i| part_world.rotation * dirs[i].into_inner())
                .sum();
            let horizontal = mean.xy();
            if horizontal.norm() < 0.3 * r.len() as f64 {
                return previous;
            }
            let best = (0..4)
                .map(|k| f64::from(k) * std::f64::consts::FRAC_PI_2)
                .max_by(|a, b| {
                    let score = |t: f64| {
                        (nalgebra::Rotation2::new(t) * horizontal)
                            .normalize()
                            .dot(&away)
                    };
                    score(*a).total_cmp(&score(*b))
                })
                .unwrap_or(0.0);
            // Turn the short way: −90° rather than +270°.
            let best = if best > std::f64::consts::PI {
                best - std::f64::consts::TAU
            } else {
                best
            };
            previous = best;
            best
        })
        .collect()
}

/// Where the nozzle must be for every pose of a path: the turntable angle of every stroke and
/// the nozzle targets (position and spray axis) in the robot's root frame.
#[derive(Debug, Clone)]
pub struct NozzleTargets {
    /// The robot root frame in the world.
    pub base: Isometry3<f64>,
    /// Turntable angle of every stroke, rad.
    pub angles: Vec<f64>,
    /// Nozzle position and spray axis of every pose, root frame.
    pub targets: Vec<(Point3<f64>, Unit<Vector3<f64>>)>,
    /// The part in the root frame at a turntable angle: pivot about the vertical through the
    /// part's vertex mean.
    pivot_world: Point3<f64>,
    part_world: Isometry3<f64>,
    /// The turntable's plate in the robot's root frame, when the scene models it.
    table: Option<TriMesh>,
}

impl NozzleTargets {
    /// Computes the targets of `path` (part frame, with spray directions) on `part` in `scene`.
    pub fn new(scene: &Scene, part: &ScenePart, path: &Trajectory) -> Result<Self, SimError> {
        let dirs = path.directions().ok_or(SimError::NoDirections)?;
        let base = scene.robot.base.isometry();
        let part_world = scene.part.pose.isometry();
        let angles = turntable_angles(path, &part_world, &base, scene.part.turntable.is_some());
        let pivot_world = part_world * part.mesh.vertex_mean();
        let mut this = Self {
            base,
            angles,
            targets: Vec::with_capacity(path.len()),
            pivot_world,
            part_world,
            table: None,
        };
        if let Some(table) = scene.part.turntable.and_then(|t| t.table) {
            let lowest_z = part.mesh.vertices().iter().map(|p| (part_world * p).z).fold(f64::INFINITY, f64::min);
            let world = table_mesh(&pivot_world, lowest_z, table.radius_m, table.thickness_m);
            this.table = Some(world.map_vertices(|p| base.inverse() * p));
        }
        // Back from the deposit point along the spray axis.
        let standoff = scene.gun.standoff_m;
        for (range, &angle) in path.strokes().iter().zip(&this.angles) {
            let frame = this.part_in_root_at(angle);
            for i in range.clone() {
                let (p, d) = (path.points()[i], dirs[i].into_inner());
                this.targets.push((
                    frame * (p - d * standoff),
                    Unit::new_normalize(frame.rotation * d),
                ));
            }
        }
        Ok(this)
    }

    /// The turntable's plate in the robot's root frame, when the scene models it.
    pub fn table(&self) -> Option<&TriMesh> {
        self.table.as_ref()
    }

    /// The part frame in the robot's root frame with the turntable at `angle` (rad).
    pub fn part_in_root_at(&self, angle: f64) -> Isometry3<f64> {
        let pivot = self.pivot_world.coords;
        let turn = Isometry3::from_parts(
            Translation3::from(pivot),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
        ) * Translation3::from(-pivot);
        self.base.inverse() * turn * self.part_world
    }
}

