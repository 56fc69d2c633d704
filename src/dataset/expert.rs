//! The expert planner: a classical raster (boustrophedon) coverage planner for rectilinear parts,
//! the demonstrator of the benchmark and a baseline of its own.
//!
//! Every planar region of the part's surface ([`CellGrid::planar_regions`]) is painted by one
//! continuous stroke: passes along the region's longer side, `pass_spacing_m` apart (from the
//! spray width and the overlap), joined by turnarounds beyond the region's edges wherever that
//! space is free (outside the part). Deposit points lie on the surface; the spray direction is
//! against the surface normal, tilted towards the gun side (+z) when the nozzle would otherwise
//! sit inside the part (narrow cavities, pane edges), and on horizontal faces (tops, bottoms) by
//! at least `horizontal_tilt_deg` so that an arm in front can reach over and under. The gun
//! and wrist behind the nozzle ([`GunBody`], the robot's collision shapes) must stay out of
//! the part too: a region's direction is searched over tilts and sideways rolls until the body
//! is free at its probes, and poses where it still is not are left out (the stroke is split
//! there) rather than sprayed through the part. Regions are
//! painted in a fixed order
//! (front, top, right, bottom, left, back; outermost plane first; then top to bottom, left to
//! right), so the order is consistent across the parts of a category.

use std::cmp::Ordering;

use nalgebra::{Point3, Vector3};

use super::{Category, CellGrid, PlanarRegion};
use crate::geometry::MeshBvh;
pub use crate::spray::GunBody;
use crate::trajectory::{Trajectory, resample_equal_arc_length};

/// Options of the expert planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpertOptions {
    /// Nozzle distance from the surface along the spray axis, m.
    pub standoff_m: f64,
    /// Half-angle of the spray cone, degrees.
    pub cone_half_angle_deg: f64,
    /// Overlap of neighbouring passes, as a share of the spray width (0.5 = 50 %).
    pub overlap: f64,
    /// How far turnarounds go beyond a region's edge, where that space is free, m.
    pub overshoot_m: f64,
    /// Pose spacing after resampling, in normalised units (the datasets' 0.05).
    pub pose_spacing_normalised: f64,
    /// Least tilt of the spray towards the gun side on horizontal faces (tops and bottoms, normal
    /// ±y), degrees: a painter reaches over or under a hung part at an angle, not straight down.
    pub horizontal_tilt_deg: f64,
    /// The gun and wrist behind the nozzle, kept out of the part (none: only the nozzle and the
    /// spray line are checked, the planner before issue 13).
    pub gun_body: Option<GunBody>,
}

impl Default for ExpertOptions {
    fn default() -> Self {
        Self {
            standoff_m: 0.25,
            cone_half_angle_deg: 15.0,
            overlap: 0.5,
            overshoot_m: 0.05,
            pose_spacing_normalised: 0.05,
            horizontal_tilt_deg: 45.0,
            gun_body: Some(GunBody::default()),
        }
    }
}

impl ExpertOptions {
    /// Spray width on a flat surface at the standoff: 2 h tan α, m.
    pub fn spray_width_m(&self) -> f64 {
        2.0 * self.standoff_m * self.cone_half_angle_deg.to_radians().tan()
    }

    /// Distance between neighbouring passes: the spray width less the overlap, m.
    pub fn pass_spacing_m(&self) -> f64 {
        (1.0 - self.overlap) * self.spray_width_m()
    }
}

/// The side the gun comes from: +z in the part frame.
const GUN_SIDE: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);
/// Tilts (from the surface normal towards the gun side) tried when the nozzle is blocked, degrees.
pub(crate) const TILTS_DEG: [f64; 4] = [0.0, 45.0, 60.0, 75.0];

/// The direction from a surface point of outward normal `n` (unit) towards the nozzle, tilted
/// from the normal towards the gun side by `tilt_deg`, as a painter reaches into a recess from
/// where the gun comes; the normal itself where it is the gun side.
pub(crate) fn towards_gun_side(n: &Vector3<f64>, tilt_deg: f64) -> Vector3<f64> {
    let t = tilt_deg.to_radians();
    let towards_nozzle = n * t.cos() + GUN_SIDE * t.sin();
    if towards_nozzle.norm() < 1e-9 { *n } else { towards_nozzle.normalize() }
}
/// Offset off the surface for free-space tests, m.
const CLEARANCE_EPS_M: f64 = 1e-4;

/// The painter's rank of a region's normal: front, top, right, bottom, left, back.
fn normal_rank(r: &PlanarRegion) -> u8 {
    match (r.axis, r.sign > 0) {
        (2, true) => 0,
        (1, true) => 1,
        (0, true) => 2,
        (1, false) => 3,
        (0, false) => 4,
        _ => 5,
    }
}

/// The painting order of regions (see the module documentation).
fn painting_order(a: &PlanarRegion, b: &PlanarRegion) -> Ordering {
    let centre = |r: &PlanarRegion| {
        r.point(
            0.5 * (r.bounds[0].0 + r.bounds[0].1),
            0.5 * (r.bounds[1].0 + r.bounds[1].1),
        )
    };
    let (ca, cb) = (centre(a), centre(b));
    normal_rank(a)
        .cmp(&normal_rank(b))
        .then((-f64::from(a.sign) * a.offset).total_cmp(&(-f64::from(b.sign) * b.offset)))
        .then(cb.y.total_cmp(&ca.y))
        .then(ca.x.total_cmp(&cb.x))
        .then(cb.z.total_cmp(&ca.z))
}

/// Whether the straight segment from `a` to `b` stays out of the solid (sampled).
fn is_free(solid: &CellGrid, a: &Point3<f64>, b: &Point3<f64>) -> bool {
    (1..=8).all(|s| !solid.contains(&(a + (b - a) * (f64::from(s) / 8.0))))
}

/// [`is_free`] sampled every millimetre near `a` and every 5 mm beyond: a spray line tilted
/// towards a thin wall must not jump it.
fn is_free_densely(solid: &CellGrid, a: &Point3<f64>, b: &Point3<f64>) -> bool {
    let length = (b - a).norm();
    let near = (1..=10).map(|k| 1e-3 * f64::from(k));
    let far = (1..=(length / 5e-3).floor() as usize).map(|k| 5e-3 * k as f64);
    near.chain(far)
        .filter(|&s| s <= length)
        .all(|s| !solid.contains(&(a + (b - a) * (s / length.max(1e-12)))))
}

/// One region's stroke: its corner points (before resampling) and one spray direction.
fn region_stroke(
    solid: &CellGrid,
    surface: Option<&MeshBvh>,
    region: &PlanarRegion,
    options: &ExpertOptions,
) -> (Vec<Point3<f64>>, Vector3<f64>) {
    let n = region.normal();
    let lift = n * CLEARANCE_EPS_M;
    let extent = |k: usize| region.bounds[k].1 - region.bounds[k].0;
    let (along, across) = if extent(0) >= extent(1) {
        (0, 1)
    } else {
        (1, 0)
    };
    let at = |u: f64, v: f64| {
        let mut c = [0.0; 2];
        c[along] = u;
        c[across] = v;
        region.point(c[0], c[1])
    };
    let (u0, u1) = region.bounds[along];
    let (v0, v1) = region.bounds[across];
    let passes = ((v1 - v0) / options.pass_spacing_m()).ceil().max(1.0) as usize;
    // Overshoot beyond an edge only where the space beyond it, just off the plane, is free.
    let reach = |edge: f64, dir: f64, v: f64| {
        let beyond = edge + dir * options.overshoot_m;
        if is_free(solid, &(at(edge, v) + lift), &(at(beyond, v) + lift)) {
            beyond
        } else {
            edge
        }
    };
    let mut points = Vec::with_capacity(2 * passes);
    for k in 0..passes {
        let v = v0 + (k as f64 + 0.5) * (v1 - v0) / passes as f64;
        let (start, end) = (reach(u0, -1.0, v), reach(u1, 1.0, v));
        if k % 2 == 0 {
            points.extend([at(start, v), at(end, v)]);
        } else {
            points.extend([at(end, v), at(start, v)]);
        }
    }
    // The least tilt at which the nozzle, seen from every corner and the centre, is in free space.
    let probes: Vec<Point3<f64>> = points
        .iter()
        .copied()
        .chain([at(0.5 * (u0 + u1), 0.5 * (v0 + v1))])
        .map(|p| p + lift)
        .collect();
    let spray_from = |tilt_deg: f64| towards_gun_side(&n, tilt_deg);
    let tilt_possible = n.dot(&GUN_SIDE).abs() < 1.0 - 1e-9;
    let least_tilt = if region.axis == 1 {
        options.horizontal_tilt_deg
    } else {
        0.0
    };
    let free_at = |w: &Vector3<f64>| {
        probes.iter().all(|p| {
            let line_free = if options.gun_body.is_some() { is_free_densely } else { is_free };
            line_free(solid, p, &(p + w * options.standoff_m))
                && options
                    .gun_body
                    .zip(surface)
                    .is_none_or(|(body, part)| body.is_free(part, &(p + w * options.standoff_m), &-w))
        })
    };
    let towards_gun = TILTS_DEG
        .iter()
        .take(if tilt_possible { TILTS_DEG.len() } else { 1 })
        .map(|&t| spray_from(t.max(least_tilt)));
    // With the gun body checked, sideways rolls too: the spray tilted within the region's plane
    // as well as towards the gun side.
    let (ua, va) = ((region.axis + 1) % 3, (region.axis + 2) % 3);
    let sideways: Vec<Vector3<f64>> = if options.gun_body.is_some() {
        let mut out = Vec::new();
        for &t in &TILTS_DEG[1..] {
            for axis in [ua, va] {
                for sign in [1.0, -1.0] {
                    let mut side = Vector3::zeros();
                    side[axis] = sign;
                    let t = t.max(least_tilt).to_radians();
                    out.push((n * t.cos() + (side + GUN_SIDE).normalize() * t.sin()).normalize());
                }
            }
        }
        out
    } else {
        Vec::new()
    };
    let towards_nozzle = towards_gun
        .chain(sideways)
        .find(|w| w.dot(&n) > 0.0 && free_at(w))
        .unwrap_or_else(|| {
            spray_from(if tilt_possible {
                TILTS_DEG[TILTS_DEG.len() - 1]
            } else {
                0.0
            })
        });
    (points, -towards_nozzle)
}

/// The expert path for a part of `category` (its solid in metres, part frame): one stroke per
/// planar region in painting order, resampled to equal spacing; with a gun body, poses where it
/// would be in the part are left out and their stroke split there.
pub fn plan_expert_path(solid: &CellGrid, category: Category, options: &ExpertOptions) -> Trajectory {
    let mut regions = solid.planar_regions();
    regions.sort_by(painting_order);
    // The part's surface for the gun body's tests (coarse triangles: the solid is rectilinear).
    let surface = options.gun_body.map(|_| MeshBvh::new(&solid.to_mesh(1.0)));
    let (mut points, mut directions, mut strokes) = (Vec::new(), Vec::new(), Vec::new());
    for (id, region) in regions.iter().enumerate() {
        let (p, d) = region_stroke(solid, surface.as_ref(), region, options);
        directions.extend(std::iter::repeat_n(d, p.len()));
        strokes.extend(std::iter::repeat_n(id as u32, p.len()));
        points.extend(p);
    }
    let raw = Trajectory::new(points, Some(directions), strokes)
        .expect("finite raster of a finite solid");
    let path = resample_equal_arc_length(&raw, options.pose_spacing_normalised * category.scale_m());
    let (Some(body), Some(surface)) = (options.gun_body, surface.as_ref()) else {
        return path;
    };
    let dirs = path.directions().expect("the expert's paths have directions");
    let free = |i: usize| {
        let (p, d) = (path.points()[i], dirs[i].into_inner());
        let nozzle = p - d * options.standoff_m;
        body.is_free(surface, &nozzle, &d) && is_free_densely(solid, &p, &nozzle)
    };
    // A part with no free pose at all keeps the unchecked path: the execution's collision check
    // then reports it (a trajectory cannot be empty).
    path.keeping(free).unwrap_or(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::parts::{ContainerParams, CuboidParams, PartParams};
    use crate::geometry::{Normalization, ScaleSource};
    use crate::metrics::geometric::{GeometricOptions, geometric_metrics};

    #[test]
    fn pass_spacing_follows_the_spray_width() {
        let o = ExpertOptions::default();
        // 2 · 0.25 · tan 15° = 0.1340 m wide, 50 % overlap.
        assert!((o.spray_width_m() - 0.133975).abs() < 1e-6);
        assert!((o.pass_spacing_m() - 0.0669873).abs() < 1e-6);
    }

    #[test]
    fn cuboid_gets_six_strokes_front_first_covering_everything() {
        let p = PartParams::Cuboids(CuboidParams {
            width_m: 1.2,
            height_m: 0.8,
            depth_m: 0.5,
        });
        let solid = p.build();
        let path = plan_expert_path(&solid, Category::Cuboids, &ExpertOptions::default());
        assert_eq!(path.strokes().len(), 6);
        let first = path.directions().unwrap()[0];
        assert!(
            (first.z + 1.0).abs() < 1e-12,
            "the front (+z) face comes first, sprayed along −z"
        );
        assert!(
            path.points().iter().all(|q| !solid.contains(q)),
            "no deposit point inside the part"
        );
        let mesh = solid.to_mesh(0.035);
        let norm = Normalization::of_mesh(&mesh, ScaleSource::Category(Category::Cuboids));
        let m = geometric_metrics(&mesh, &path, None, &norm, &GeometricOptions::default()).unwrap();
        assert!(
            m.coverage.within_strokes.overlap >= 0.99,
            "{:?}",
            m.coverage
        );
        // Poses 0.05 normalised apart along the strokes.
        let step = 0.05 * Category::Cuboids.scale_m();
        let (a, b) = path
            .segments(crate::trajectory::StrokeJoin::WithinStrokes)
            .next()
            .unwrap();
        assert!(((path.points()[b] - path.points()[a]).norm() - step).abs() < 0.2 * step);
    }

    #[test]
    fn container_interior_is_sprayed_from_the_open_side() {
        let p = PartParams::Containers(ContainerParams {
            width_m: 1.0,
            length_m: 0.7,
            depth_m: 0.6,
            wall_m: 0.02,
            bottom_m: 0.02,
        });
        let solid = p.build();
        let path = plan_expert_path(&solid, Category::Containers, &ExpertOptions::default());
        let dirs = path.directions().unwrap();
        for (q, d) in path.points().iter().zip(dirs) {
            assert!(!solid.contains(q), "deposit point {q} inside the part");
            // Inside the tub (|x| < 0.48, |y| < 0.33, z below the rim) the gun must come from +z.
            if q.x.abs() < 0.47 && q.y.abs() < 0.32 && q.z < 0.29 && q.z > -0.27 {
                assert!(d.z < -0.5, "interior pose at {q} sprayed along {d:?}");
            }
        }
    }

    #[test]
    fn nozzles_stay_outside_the_part_in_every_category() {
        use rand::SeedableRng;
        let options = ExpertOptions::default();
        for category in Category::ALL {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            for _ in 0..5 {
                let solid = PartParams::sample(category, &mut rng).build();
                let path = plan_expert_path(&solid, category, &options);
                let dirs = path.directions().unwrap();
                let blocked = path
                    .points()
                    .iter()
                    .zip(dirs)
                    .filter(|(p, d)| solid.contains(&(*p - d.into_inner() * options.standoff_m)))
                    .count();
                assert_eq!(
                    blocked,
                    0,
                    "{category:?}: {blocked} of {} nozzles inside the part",
                    path.len()
                );
                assert!(
                    path.points().iter().all(|p| !solid.contains(p)),
                    "{category:?}: deposit point inside"
                );
            }
        }
    }
}
