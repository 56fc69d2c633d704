//! What the guided planner measures of a candidate chunk: surface guidance of the network's
//! estimate, the approximate film, the candidate's score, and where the film is still thin.

use nalgebra::{Point3, Unit, Vector3};

use super::repair::{PoseVerdict, RepairedPose};
use super::{GuideSurface, GuidedOptions};
use crate::dataset::expert::{ExpertOptions, TILTS_DEG, towards_gun_side};
use crate::policy::tokens::{POSE_DIM, POSES_PER_TOKEN, TOKEN_DIM, TokenNormalizer};
use crate::spray::{ConeFlux, GunBody, SprayGun};

/// Pulls the positions of a clean estimate ([b, 28, H], min-max space) within `reach` of the
/// surface of each row onto it.
pub(super) fn pull_onto_surfaces(x0: &mut [f32], h: usize, normalizer: &TokenNormalizer, row_surface: &[&GuideSurface], reach: f64) {
    let value = |v: f32, c: usize| f64::from((v + 1.0) * 0.5 * normalizer.span(c) + normalizer.min[c]);
    let mapped = |v: f64, c: usize| (2.0 * (v as f32 - normalizer.min[c]) / normalizer.span(c) - 1.0).clamp(-1.0, 1.0);
    for (row, surface) in row_surface.iter().enumerate() {
        for t in 0..h {
            for k in 0..POSES_PER_TOKEN {
                let at = |c: usize| (row * TOKEN_DIM + k * POSE_DIM + c) * h + t;
                let p = Point3::new(value(x0[at(0)], k * POSE_DIM), value(x0[at(1)], k * POSE_DIM + 1), value(x0[at(2)], k * POSE_DIM + 2));
                let near = surface.part.bvh.closest_point(&p);
                if near.distance <= reach {
                    for c in 0..3 {
                        x0[at(c)] = mapped(near.point[c], k * POSE_DIM + c);
                    }
                }
            }
        }
    }
}

/// The film a chunk would add, approximately: every kept pose doses each face within the spray
/// footprint's radius R (`film.footprint`) that faces it by the gun's footprint profile at the
/// face's distance from the spray axis ([`FilmTarget::shape`]) times the cosine of incidence.
/// A flat disc would dose a face at 0.9 R as fully as one on the axis, so strokes too far
/// apart would score as a full film over the thin band between them. The target
/// (`film.dose`) is the least dose of the expert's flat raster at 50 % overlap. Returns the faces'
/// dose increments and the change of two area shares against `dose` so far: the area brought
/// towards the target (each face up to it) and the area pushed past 1.5 × the target, both in
/// target-doses per the part's area.
pub(super) fn film_dose_change(poses: &[RepairedPose], surface: &GuideSurface, dose: &[f64], film: &FilmTarget) -> (Vec<(usize, f64)>, f64, f64) {
    let (footprint, target) = (film.footprint, film.dose);
    let centroids = surface.grid.points();
    let mut added: Vec<(usize, f64)> = Vec::new();
    for pose in poses.iter().filter(|p| p.verdict == PoseVerdict::Kept) {
        surface.grid.for_each_near_segment(&pose.point, &pose.point, footprint, |f| {
            let facing = -pose.direction.dot(&surface.part.normals[f]);
            if facing > 0.0 {
                let v = centroids[f] - pose.point;
                let along = v.dot(&pose.direction);
                let axis_distance = (v.norm_squared() - along * along).max(0.0).sqrt();
                let weight = film.shape(axis_distance) * facing;
                if weight > 0.0 {
                    added.push((f, weight));
                }
            }
        });
    }
    added.sort_unstable_by_key(|a| a.0);
    // Merge the doses per face (a face can be reported more than once per pose as well).
    let mut merged: Vec<(usize, f64)> = Vec::new();
    for (f, d) in added {
        match merged.last_mut() {
            Some(last) if last.0 == f => last.1 += d,
            _ => merged.push((f, d)),
        }
    }
    let (mut fill, mut over) = (0.0, 0.0);
    for &(f, d) in &merged {
        let (before, after) = (dose[f], dose[f] + d);
        fill += surface.areas[f] * (after.min(target) - before.min(target));
        over += surface.areas[f] * ((after - 1.5 * target).max(0.0) - (before - 1.5 * target).max(0.0));
    }
    let norm = target * surface.total_area;
    (merged, fill / norm, over / norm)
}

/// The kept poses of `poses` in order, each with the paint it lays (`laid`) and the part of it
/// brought towards the target (`fill`), in target-doses per the part's area, against `dose` and
/// the poses before it that `lays` let paint: `lays(index, laid, fill)` says whether the pose's
/// dose counts for the poses after it.
fn useful_paint(poses: &[RepairedPose], surface: &GuideSurface, dose: &[f64], film: &FilmTarget, mut lays: impl FnMut(usize, f64, f64) -> bool) {
    let mut dose = dose.to_vec();
    for (i, pose) in poses.iter().enumerate().filter(|(_, p)| p.verdict == PoseVerdict::Kept) {
        let (added, fill, _) = film_dose_change(std::slice::from_ref(pose), surface, &dose, film);
        let laid = added.iter().map(|&(f, d)| surface.areas[f] * d).sum::<f64>() / (film.dose * surface.total_area);
        if lays(i, laid, fill) {
            for (f, d) in added {
                dose[f] += d;
            }
        }
    }
}

/// Where a restart chunk's paint leaves the thin film: the number of its poses up to the last
/// kept pose that lays at least `min_useful` of its dose on thin film (brought towards the
/// target, against `dose` and the poses before it), when a kept pose after that one lays paint
/// and fails the test; none where no painting pose fails it after the last that passes (the
/// chunk is kept whole, its rejected or in-air poses at the end as they are). A restart runs
/// from a thin patch a footprint or two across for up to two chunks (128 poses); past its patch
/// it repaints film already laid, the area over spec.
pub(super) fn thin_film_reach(poses: &[RepairedPose], surface: &GuideSurface, dose: &[f64], film: &FilmTarget, min_useful: f64) -> Option<usize> {
    let (mut reach, mut left) = (0, false);
    useful_paint(poses, surface, dose, film, |i, laid, fill| {
        if laid > 0.0 {
            if fill >= min_useful * laid {
                (reach, left) = (i + 1, false);
            } else {
                left = true;
            }
        }
        true
    });
    // A pose left out as a repaint lays paint that is of no use: one after the last useful
    // pose fails the test as well.
    left |= poses[reach..].iter().any(|p| p.verdict == PoseVerdict::Repaint);
    left.then_some(reach)
}

/// Leaves out the kept poses of `poses` that would lay paint but less than `min_useful` of it
/// on film under the target (against `dose` and the poses before them that paint), as
/// [`PoseVerdict::Repaint`]: the network's second coat over film already laid, which puts
/// the film past the spec. The stroke is cut there, so the gun is off. A run of fewer than
/// `min_run` such poses stays kept: cutting it would leave strokes of a pose or two, and
/// bridging it would spray its chord anyway. Poses that lay no paint (in the air past an
/// edge) stay.
pub(super) fn leave_out_repaints(poses: &mut [RepairedPose], surface: &GuideSurface, dose: &[f64], film: &FilmTarget, min_useful: f64, min_run: usize) {
    let mut repaint = vec![false; poses.len()];
    useful_paint(poses, surface, dose, film, |i, laid, fill| {
        repaint[i] = laid > 0.0 && fill < min_useful * laid;
        !repaint[i]
    });
    let mut start = 0;
    for run in repaint.chunk_by(|a, b| a == b) {
        if run[0] && run.len() >= min_run.max(1) {
            for pose in &mut poses[start..start + run.len()] {
                pose.verdict = PoseVerdict::Repaint;
            }
        }
        start += run.len();
    }
}

/// The score of a candidate's repaired poses: new area within the radius of its kept
/// segments (joined to the path's last kept point), less the penalties; and the faces it adds.
#[allow(clippy::too_many_arguments)]
pub(super) fn score_candidate(poses: &[RepairedPose], surface: &GuideSurface, covered: &[bool], dose: &[f64], film: &FilmTarget, last_point: Option<Point3<f64>>, step_break: f64, guided: &GuidedOptions) -> (f64, Vec<usize>, f64, Vec<(usize, f64)>) {
    let mut new_faces = Vec::new();
    let mut previous = last_point;
    let kept: Vec<&RepairedPose> = poses.iter().filter(|p| p.verdict == PoseVerdict::Kept).collect();
    for pose in poses {
        if pose.verdict != PoseVerdict::Kept {
            previous = None;
            continue;
        }
        let p = pose.point;
        let a = previous.filter(|q| (p - q).norm() <= step_break).unwrap_or(p);
        surface.grid.for_each_near_segment(&a, &p, guided.spray_radius, |f| {
            if !covered[f] {
                new_faces.push(f);
            }
        });
        previous = Some(p);
    }
    new_faces.sort_unstable();
    new_faces.dedup();
    let n = poses.len().max(1) as f64;
    let gain: f64 = new_faces.iter().map(|&f| surface.areas[f]).sum::<f64>() / surface.total_area;
    let off = poses.iter().map(|p| p.raw_distance).sum::<f64>() / n;
    let inside = poses.iter().filter(|p| p.raw_inside).count() as f64 / n;
    let rejected = poses.iter().filter(|p| p.verdict.rejected()).count() as f64 / n;
    let angle = kept.iter().map(|p| p.angle_cost).sum::<f64>() / kept.len().max(1) as f64;
    let (added, fill, over) = film_dose_change(poses, surface, dose, film);
    let score = gain - guided.surface_weight * off - guided.inside_weight * inside - guided.reject_weight * rejected - guided.angle_weight * angle + guided.film_weight * (fill - over);
    // A candidate with non-finite values never wins over a finite one.
    // Growth, for the stall rule: new area within the radius, or film brought towards the
    // target (a thin frame is within the radius after its first passes, its film is not).
    (if score.is_nan() { f64::NEG_INFINITY } else { score }, new_faces, gain.max(fill), added)
}

/// The film's dose target and footprint of a part: what [`film_dose_change`] and [`thin_film_seed`]
/// measure against.
#[derive(Debug, Clone, Copy)]
pub(super) struct FilmTarget {
    /// Radius R of a pose's spray footprint, normalised.
    pub(super) footprint: f64,
    /// Doses of the least-dosed face of the expert's raster (a pose's dose is 1 on its axis).
    pub(super) dose: f64,
    /// The gun's flux, whose footprint profile weighs the doses.
    flux: ConeFlux,
    /// The profile on the spray axis, per m².
    axis_density: f64,
    /// Metres per normalised unit.
    scale_m: f64,
}

impl FilmTarget {
    /// The target of `gun` on a part of `scale_m` metres per normalised unit, with poses
    /// `pose_spacing` apart (normalised) along strokes `footprint` apart (50 % overlap, the
    /// expert's raster). The raster's least dose is found numerically, for any profile: the dose
    /// across one stroke is the profile summed over the poses passing, and a face between
    /// strokes gets that of each stroke within R.
    pub(super) fn new(gun: SprayGun, scale_m: f64, pose_spacing: f64) -> Self {
        let footprint = gun.footprint_radius_m() / scale_m;
        let flux = gun.flux();
        let mut target = Self { footprint, dose: 0.0, flux, axis_density: flux.footprint_density(0.0), scale_m };
        const STEPS: usize = 400;
        let dx = 2.0 * footprint / STEPS as f64;
        // Dose across one stroke at a lateral offset y: Σ over poses ≈ ∫ shape dx / spacing.
        let across = |y: f64| -> f64 {
            (0..STEPS).map(|i| {
                let x = -footprint + (i as f64 + 0.5) * dx;
                target.shape((x * x + y * y).sqrt())
            }).sum::<f64>() * dx / pose_spacing
        };
        target.dose = (0..=STEPS / 4)
            .map(|i| {
                let y = footprint * i as f64 / (STEPS / 4) as f64;
                across(y) + across(footprint - y)
            })
            .fold(f64::INFINITY, f64::min);
        target
    }

    /// The footprint profile at `axis_distance` (normalised) from the spray axis, relative to
    /// its value on the axis (1 there; 0 past R, and at R for β > 1).
    pub(super) fn shape(&self, axis_distance: f64) -> f64 {
        self.flux.footprint_density(axis_distance * self.scale_m) / self.axis_density
    }
}

/// Where to restart the policy to fill the film: the thin face (dose below `below` × the target)
/// with the most thin area within the spray radius around it, among faces that a pose can spray
/// at with the gun free and the spray line clear of the part, and that are not within the radius
/// of a seed `tried` before. A pose sprays straight at the face, or, where that is blocked,
/// tilted towards the gun side as the expert's raster is (45–75° on a face upright to z: a
/// window's reveals and a container's walls, where a gun on the normal would stand in the
/// part; never steeper than 75° to the face's normal); a top or a bottom at least by the
/// expert's horizontal tilt (45°), as the demonstrations spray it. Its point, outward normal
/// and spray direction; none when the thin area near the best seed is under `min_area` of the
/// part's.
#[allow(clippy::too_many_arguments)]
pub(super) fn thin_film_seed(surface: &GuideSurface, dose: &[f64], target: &FilmTarget, below: f64, min_area: f64, tried: &[Point3<f64>], radius: f64, standoff: f64, body: Option<&GunBody>) -> Option<RestartSeed> {
    let centroids = surface.grid.points();
    let thin: Vec<usize> = (0..dose.len())
        .filter(|&f| dose[f] < below * target.dose && tried.iter().all(|t| (centroids[f] - t).norm() > radius))
        .collect();
    // A bounded number of seeds is weighed (a part has up to ~10⁵ faces): every k-th thin face.
    let stride = thin.len().div_ceil(400).max(1);
    let horizontal_tilt_deg = ExpertOptions::default().horizontal_tilt_deg;
    let mut best: Option<(f64, usize, Unit<Vector3<f64>>)> = None;
    for &f in thin.iter().step_by(stride) {
        let mut area = 0.0;
        surface.grid.for_each_near_segment(&centroids[f], &centroids[f], radius, |g| {
            if dose[g] < below * target.dose {
                area += surface.areas[g];
            }
        });
        if best.is_some_and(|(a, _, _)| area <= a) {
            continue;
        }
        let n = surface.part.normals[f].into_inner();
        let free = |w: &Vector3<f64>| {
            let clear_line = surface.part.bvh.cast_ray(&(centroids[f] + n * SEED_LIFT), &Unit::new_unchecked(*w), standoff).is_none();
            clear_line && body.is_none_or(|b| b.is_free(&surface.part.bvh, &(centroids[f] + w * standoff), &-w))
        };
        // The demonstrations spray a top or a bottom (normal ±y) tilted by at least the
        // expert's horizontal tilt: a seed straight down would be a history the network never saw.
        let least_tilt = if n.iamax() == 1 { horizontal_tilt_deg } else { 0.0 };
        // A face along ±z has no tilt towards the gun side (the expert tries only its normal).
        let tilts = if n.z.abs() < 1.0 - 1e-9 { TILTS_DEG.len() } else { 1 };
        // The tilt blends the normal with +z, a true tilt only on a face upright to z: on one
        // turned away from the gun it can graze the face, which the demonstrations never do.
        let Some(towards_nozzle) = TILTS_DEG[..tilts]
            .iter()
            .map(|&t| towards_gun_side(&n, t.max(least_tilt)))
            .find(|w| w.dot(&n) >= MIN_SEED_INCIDENCE_COS && free(w))
        else {
            continue;
        };
        best = Some((area, f, Unit::new_normalize(-towards_nozzle)));
    }
    let (area, f, spray) = best?;
    (area / surface.total_area >= min_area).then(|| RestartSeed { point: centroids[f], normal: surface.part.normals[f], spray })
}

/// Where and how a restart on thin film begins ([`thin_film_seed`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct RestartSeed {
    /// The thin face's centroid (normalised part frame).
    pub point: Point3<f64>,
    /// The face's outward normal.
    pub normal: Unit<Vector3<f64>>,
    /// The spray direction of the restart's history (into the face).
    pub spray: Unit<Vector3<f64>>,
}

/// How far off its face a restart seed's spray line is tested for the part (normalised): past
/// the face itself in f32.
const SEED_LIFT: f64 = 1e-4;

/// The least cosine of a restart seed's spray to its face's normal: just under cos 75°, the
/// expert's steepest tilt.
const MIN_SEED_INCIDENCE_COS: f64 = 0.25;

/// A history token for a restart at `seed`: four poses a spacing apart ending at its point,
/// along its face's tangent nearest the gun side (+z; the x axis on a face along ±z), spraying
/// along its spray direction, at mid-path
/// progress (so the network paints on rather than ends). Part-frame normalised values, not yet
/// min-max mapped.
pub(super) fn restart_history(seed: &RestartSeed, spacing: f64) -> [f32; TOKEN_DIM] {
    let (point, spray) = (&seed.point, &seed.spray);
    let n = seed.normal.into_inner();
    let up = Vector3::z() - n * n.z;
    let along = if up.norm() > 0.2 { up.normalize() } else { (Vector3::x() - n * n.x).normalize() };
    let mut token = [0.0f32; TOKEN_DIM];
    for k in 0..POSES_PER_TOKEN {
        let p = point - along * (spacing * (POSES_PER_TOKEN - 1 - k) as f64);
        let pose = &mut token[k * POSE_DIM..(k + 1) * POSE_DIM];
        for c in 0..3 {
            pose[c] = p[c] as f32;
            pose[3 + c] = spray[c] as f32;
        }
        pose[6] = 0.5;
    }
    token
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spray::FluxProfile;

    /// A 1 m plane of 64 × 64 cells at z = 0 (normalised at 1 m per unit), the default gun's
    /// film target with poses 0.025 apart, and that spacing.
    fn unit_plane() -> (GuideSurface, FilmTarget, f64) {
        let plane = crate::geometry::primitives::grid_plane(1.0, 1.0, 64, 64);
        let spacing = 0.025;
        (GuideSurface::new(&plane, 1.0, 0.1), FilmTarget::new(SprayGun::default(), 1.0, spacing), spacing)
    }

    /// A pose kept by the repair at `point`, spraying along `direction`, as planned.
    fn kept_pose(point: Point3<f64>, direction: Unit<Vector3<f64>>) -> RepairedPose {
        RepairedPose {
            point,
            direction,
            raw_distance: 0.0,
            raw_inside: false,
            moved: 0.0,
            reaimed: 0.0,
            verdict: PoseVerdict::Kept,
            angle_cost: 0.0,
            ends_path: false,
        }
    }

    /// The least dose of the expert's raster at 50 % overlap, per pose spacing δ along the
    /// strokes: a β = 2 pass doses (4R / 3δ)·(1 − y²/R²)^1.5 at y across, least on a pass (4R / 3δ);
    /// a flat (β = 1) pass 2√(R² − y²)/δ, least on a pass too (2R / δ). The profile weight falls
    /// from 1 on the axis.
    #[test]
    fn the_target_is_the_least_dose_of_the_raster() {
        let (scale_m, spacing) = (0.5, 0.05);
        for (beta, per_r) in [(2.0, 4.0 / 3.0), (1.0, 2.0)] {
            let gun = SprayGun { profile: FluxProfile::Beta { beta }, ..Default::default() };
            let target = FilmTarget::new(gun, scale_m, spacing);
            assert!((target.footprint - gun.footprint_radius_m() / scale_m).abs() < 1e-12);
            let expected = per_r * target.footprint / spacing;
            assert!((target.dose / expected - 1.0).abs() < 1e-3, "β = {beta}: {} against {expected}", target.dose);
        }
        let target = FilmTarget::new(SprayGun::default(), scale_m, spacing);
        let r = target.footprint;
        assert!((target.shape(0.0) - 1.0).abs() < 1e-12);
        assert!((target.shape(0.5 * r) - 0.75).abs() < 1e-9, "β = 2: 1 − y²/R²");
        assert_eq!(target.shape(1.1 * r), 0.0);
    }

    /// A restart's stroke runs along x over a plane, from thin film (x > 0, no paint) into film
    /// at the target (x < 0): it is kept over the thin half and ends within a footprint radius
    /// into the painted one, where its dose stops landing on thin film. Without the threshold
    /// it is kept whole, and so is one over the thin half whose last pose is rejected.
    #[test]
    fn a_restart_ends_where_its_paint_leaves_the_thin_film() {
        let (surface, film, spacing) = unit_plane();
        let dose: Vec<f64> = surface.grid.points().iter().map(|c| if c.x < 0.0 { film.dose } else { 0.0 }).collect();
        let pose = |x: f64, verdict| RepairedPose { verdict, ..kept_pose(Point3::new(x, 0.0, 0.0), -Vector3::z_axis()) };
        let mut poses: Vec<RepairedPose> = (0..25).map(|i| pose(0.3 - spacing * i as f64, PoseVerdict::Kept)).collect();
        let reach = thin_film_reach(&poses, &surface, &dose, &film, 0.3).expect("it runs into the painted half");
        let last_x = poses[reach - 1].point.x;
        assert!(reach >= 13, "every pose over the thin half is kept: {reach}");
        assert!(reach < poses.len() && last_x >= -film.footprint, "ends {last_x} into the painted half (R = {})", film.footprint);
        assert_eq!(thin_film_reach(&poses, &surface, &dose, &film, 0.0), None, "every pose lays paint");
        // Over the thin half only, then rejected: kept whole.
        poses.truncate(12);
        poses.push(pose(-0.3, PoseVerdict::OffSurface));
        assert_eq!(thin_film_reach(&poses, &surface, &dose, &film, 0.3), None);
    }

    /// A stroke along x over a plane whose half x < 0 holds film past the target: the poses
    /// whose footprint lies on that film are left out as repaints, those over the bare half
    /// and those whose footprint reaches half a radius into it are kept, and so is a pose
    /// laying no paint (in the air, its axis away from the plane). Over the bare half, three
    /// passes along one line: the first is kept whole (all its paint is useful), the third's
    /// middle poses repaint the film the first two laid (a pass's axis gets a full dose), and a
    /// run shorter than the least stays kept. A share of 0 leaves none out.
    #[test]
    fn poses_over_film_at_the_target_are_left_out_as_repaints() {
        let (surface, film, spacing) = unit_plane();
        let r = film.footprint;
        let dose: Vec<f64> = surface.grid.points().iter().map(|c| if c.x < 0.0 { 1.5 * film.dose } else { 0.0 }).collect();
        let pose = |x: f64, y: f64, down: bool| kept_pose(Point3::new(x, y, 0.0), if down { -Vector3::z_axis() } else { Vector3::z_axis() });
        let xs: Vec<f64> = (0..25).map(|i| -0.3 + spacing * i as f64).collect();
        let stroke: Vec<RepairedPose> = xs.iter().map(|&x| pose(x, 0.0, true)).chain([pose(0.0, 0.0, false)]).collect();
        let mut poses = stroke.clone();
        leave_out_repaints(&mut poses, &surface, &dose, &film, 0.1, 3);
        for (p, &x) in poses.iter().zip(&xs) {
            if x < -r {
                assert_eq!(p.verdict, PoseVerdict::Repaint, "x = {x:.3} (R = {r:.3})");
            } else if x >= -0.5 * r {
                assert_eq!(p.verdict, PoseVerdict::Kept, "x = {x:.3} (R = {r:.3})");
            }
        }
        assert!(poses.iter().any(|p| p.verdict == PoseVerdict::Repaint));
        assert_eq!(poses.last().unwrap().verdict, PoseVerdict::Kept, "a pose laying no paint stays");
        assert!(!PoseVerdict::Repaint.rejected() && PoseVerdict::OffSurface.rejected() && PoseVerdict::GunTouches.rejected());
        // Three passes along y = 0.2 over the bare half.
        let line: Vec<f64> = (0..12).map(|i| 0.1 + spacing * i as f64).collect();
        let passes: Vec<RepairedPose> = (0..3).flat_map(|_| line.iter().map(|&x| pose(x, 0.2, true))).collect();
        let mut three = passes.clone();
        leave_out_repaints(&mut three, &surface, &dose, &film, 0.3, 3);
        let verdicts: Vec<PoseVerdict> = three.iter().map(|p| p.verdict).collect();
        assert!(verdicts[..12].iter().all(|&v| v == PoseVerdict::Kept), "{verdicts:?}");
        assert!(verdicts[24 + 4..24 + 8].iter().all(|&v| v == PoseVerdict::Repaint), "{verdicts:?}");
        // Leaving out only runs of 13 or more keeps every pose here: no run is that long.
        let mut long_only = passes.clone();
        leave_out_repaints(&mut long_only, &surface, &dose, &film, 0.3, 13);
        assert!(long_only.iter().all(|p| p.verdict == PoseVerdict::Kept));
        let mut all = stroke;
        leave_out_repaints(&mut all, &surface, &dose, &film, 0.0, 3);
        assert!(all.iter().all(|p| p.verdict == PoseVerdict::Kept), "a share of 0 leaves none out");
    }

    /// A restart's chunk whose last poses were left out as repaints ends at its last useful
    /// pose, as it would if they were kept and failed the test.
    #[test]
    fn a_repaint_after_the_last_useful_pose_ends_a_restart() {
        let (surface, film, spacing) = unit_plane();
        let dose: Vec<f64> = surface.grid.points().iter().map(|c| if c.x < 0.0 { film.dose } else { 0.0 }).collect();
        let mut poses: Vec<RepairedPose> = (0..25).map(|i| kept_pose(Point3::new(0.3 - spacing * i as f64, 0.0, 0.0), -Vector3::z_axis())).collect();
        let kept = thin_film_reach(&poses, &surface, &dose, &film, 0.3).expect("it runs into the painted half");
        leave_out_repaints(&mut poses, &surface, &dose, &film, 0.3, 3);
        assert!(poses[kept..].iter().any(|p| p.verdict == PoseVerdict::Repaint));
        assert_eq!(thin_film_reach(&poses, &surface, &dose, &film, 0.3), Some(kept));
    }

    /// A thin patch on a wall facing +x (1 m, normalised at 1 m per unit), with a plate 0.15 in
    /// front of it up to just above the patch (z = 0.05): a pose spraying straight at the patch
    /// would spray the plate, so the seed tilts towards the gun side (+z), at the first of the
    /// expert's tilts whose spray line clears the plate (45°: the line passes the plate's plane
    /// at z = 0.15, above its top). Without the plate it sprays straight at the wall. An open
    /// top is sprayed at the expert's least tilt of a horizontal face, not straight down.
    #[test]
    fn a_blocked_restart_seed_sprays_tilted_towards_the_gun_side_and_a_top_at_the_least_tilt() {
        use crate::geometry::primitives::grid_plane;
        let facing_x = |p: &Point3<f64>| Point3::new(p.z, p.y, -p.x);
        let wall = grid_plane(1.0, 1.0, 32, 32).map_vertices(facing_x);
        let plate = grid_plane(0.4, 1.0, 4, 8).map_vertices(|p| facing_x(p) + Vector3::new(0.15, 0.0, -0.15));
        let target = FilmTarget::new(SprayGun::default(), 1.0, 0.025);
        let seed = |mesh: &crate::geometry::TriMesh| {
            let surface = GuideSurface::new(mesh, 1.0, 0.1);
            let centroids = surface.grid.points();
            // Thin only on the wall, within 0.05 of its centre.
            let dose: Vec<f64> = (0..centroids.len())
                .map(|f| if (centroids[f] - Point3::origin()).norm() < 0.05 { 0.0 } else { 10.0 * target.dose })
                .collect();
            thin_film_seed(&surface, &dose, &target, 0.5, 1e-4, &[], 0.1, 0.25, None).expect("a thin patch worth a restart")
        };
        let RestartSeed { point, normal, spray } = seed(&wall);
        assert!(point.x.abs() < 1e-9 && (normal.into_inner() - Vector3::x()).norm() < 1e-9);
        assert!((spray.into_inner() + Vector3::x()).norm() < 1e-9, "straight at the open wall: {spray:?}");
        let RestartSeed { point, spray, .. } = seed(&wall.merged(&plate));
        assert!(point.x.abs() < 1e-9, "the seed is on the wall: {point:?}");
        let tilted = -Vector3::new(1.0, 0.0, 1.0).normalize();
        assert!((spray.into_inner() - tilted).norm() < 1e-9, "45° towards +z past the plate: {spray:?}");
        // An open top (normal +y) is sprayed at the demonstrations' least tilt, 45°, not
        // straight down.
        let top = grid_plane(1.0, 1.0, 32, 32).map_vertices(|p| Point3::new(p.x, p.z, -p.y));
        let RestartSeed { normal, spray, .. } = seed(&top);
        assert!((normal.into_inner() - Vector3::y()).norm() < 1e-9);
        let tilted = -Vector3::new(0.0, 1.0, 1.0).normalize();
        assert!((spray.into_inner() - tilted).norm() < 1e-9, "a top at 45° towards +z: {spray:?}");
    }
}
