//! Deployable planning (`covdiff-guided`, beyond the paper, no ground truth): the policy's
//! chunks made to meet the part the way the robot will.
//!
//! - **Guidance.** In every DDIM step but the last, the positions of the network's clean
//!   estimate are pulled onto the part's surface (those within `guidance_reach`); the next
//!   step is taken from the guided estimate, so the network goes on denoising from a path that
//!   lies on the part. The last step is the network's own.
//! - **Bounded repair.** A pose of the network's last estimate within `max_repair_m` of the
//!   surface is moved onto it; one farther off (unless in free space past an edge, as the
//!   expert's turnarounds are) is rejected: left out of the path, which goes on from the pose
//!   before to the pose after, or splits where the gap is long. A pose whose gun body (nozzle
//!   at the standoff behind it) would touch the part is rejected and the stroke split there.
//!   How far poses were moved and how many were rejected is reported ([`RepairReport`]).
//! - **Choice among candidates.** Several candidates per chunk are denoised in one batch and
//!   scored on what execution will meet: the area newly within the spray radius of the kept
//!   poses, less their mean distance off the surface before repair, the share rejected and the
//!   spray angle to the surface normal, plus an approximate film score (poses dosing the
//!   faces in their footprint: area brought towards the dose of the expert's raster, less area
//!   dosed past 1.5 × that). The best continues; the path ends by the model's own rule or when
//!   neither coverage nor the film score has grown for a few chunks.
//!
//! The plain policy ([`super::plan_tokens`]) stays the paper's method.

use nalgebra::{Point3, Unit, Vector3};
use serde::Serialize;

use super::local_geometry::local_patches;
use super::sample::{denoise_chunk_guided, noise};
use super::tokens::{POSE_DIM, POSES_PER_TOKEN, PoseFate, STROKE_BREAK, TOKEN_DIM, Token, TokenNormalizer, reaches_end};
use super::{PlanOptions, Policy, PolicyError};
use crate::geometry::{MeshBvh, PointGrid, TriMesh};
use crate::metrics::geometric::coverage_grid;
use crate::spray::GunBody;

/// Settings of the guided planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidedOptions {
    /// Candidates denoised per chunk (1: the plain policy's noise, scored for nothing).
    pub candidates: usize,
    /// Spray radius of the coverage score, normalised (the paper's 0.1).
    pub spray_radius: f64,
    /// Weight of the candidate's mean distance off the surface before repair (normalised
    /// units) against the share of the area newly covered.
    pub surface_weight: f64,
    /// Weight of the share of the candidate's points inside the part before repair.
    pub inside_weight: f64,
    /// Weight of the share of the candidate's poses rejected by the repair.
    pub reject_weight: f64,
    /// Weight of the mean of 1 − cos(angle of incidence where the spray axis meets the part) of
    /// kept poses.
    pub angle_weight: f64,
    /// Weight of the film score: the area brought towards the target dose less the area pushed
    /// past 1.5 × the target (see [`film_dose_change`]).
    pub film_weight: f64,
    /// Half-angle of the spray cone, degrees (the expert's): with the standoff it sets the
    /// footprint of the film score.
    pub cone_half_angle_deg: f64,
    /// The path ends after this many chunks in a row that cover less than `min_gain` more and
    /// bring less than `min_gain` of the area's film towards the target.
    pub stall_chunks: usize,
    /// Smallest share of the area a chunk must add to count as growth.
    pub min_gain: f64,
    /// Pull the clean estimate's positions onto the surface in every DDIM step but the last.
    pub surface_guidance: bool,
    /// Positions farther than this from the surface are not pulled (normalised units): a point
    /// that far off is not near any surface it could belong to.
    pub guidance_reach: f64,
    /// Largest move of a pose onto the surface in the repair, metres; a pose farther off is
    /// rejected unless it is in the air past an edge.
    pub max_repair_m: f64,
    /// Nozzle distance behind the deposit point along the spray axis, metres (the expert's;
    /// planners with a scene set the scene's gun standoff).
    pub standoff_m: f64,
    /// The gun body checked at every kept pose (none: not checked).
    pub gun_body: Option<GunBody>,
}

impl Default for GuidedOptions {
    /// 8 candidates; a chunk's 64 poses newly cover up to ~5–10 % of a part, and 10 mm off the
    /// surface (0.01 normalised) costs as much as 2 % of new area, every rejected pose 0.1 % per
    /// share point, 20° off the normal (1 − cos = 0.06) 0.6 %; stop after 3 chunks adding under
    /// 0.1 %; the film score as much as the new area; guidance within 0.1 normalised (the spray
/// radius); repair up to 10 mm (4 % of the standoff: the film changes by about 8 %, within a
/// ±30 % spec; at 5 mm the shipped model's paths lose half their poses, docs/guided.md); the gun
    /// body of the shipped robots at the expert's 0.25 m standoff.
    fn default() -> Self {
        Self {
            candidates: 8,
            spray_radius: 0.1,
            surface_weight: 2.0,
            inside_weight: 0.05,
            reject_weight: 0.1,
            angle_weight: 0.1,
            film_weight: 1.0,
            cone_half_angle_deg: 15.0,
            stall_chunks: 3,
            min_gain: 1e-3,
            surface_guidance: true,
            guidance_reach: 0.1,
            max_repair_m: 0.010,
            standoff_m: 0.25,
            gun_body: Some(GunBody::default()),
        }
    }
}

/// A part as the guided planner scores it: its mesh in normalised space.
pub struct GuideSurface {
    bvh: MeshBvh,
    normals: Vec<Unit<Vector3<f64>>>,
    grid: PointGrid,
    areas: Vec<f64>,
    total_area: f64,
    /// Metres per normalised unit.
    scale_m: f64,
}

impl GuideSurface {
    /// The surface of `mesh` (already normalised, `scale_m` metres per unit) for a spray
    /// radius of `radius` (normalised).
    pub fn new(mesh: &TriMesh, scale_m: f64, radius: f64) -> Self {
        let areas = mesh.face_areas();
        Self {
            bvh: MeshBvh::new(mesh),
            normals: mesh.face_normals(),
            grid: coverage_grid(mesh.face_centroids(), radius),
            total_area: areas.iter().sum::<f64>().max(1e-30),
            areas,
            scale_m,
        }
    }
}

/// What the bounded repair did to a planned path: how far the network's poses were moved onto
/// the surface, and how many were rejected instead.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RepairReport {
    /// Poses the network planned (up to the end rule).
    pub planned_poses: usize,
    /// Poses rejected because they lay farther than the bound off the surface, inside the part
    /// or in front of a face.
    pub rejected_off_surface: usize,
    /// Poses kept where the network put them: in free space, the spray axis missing the part
    /// within the standoff (turnarounds beyond an edge).
    pub kept_in_air: usize,
    /// Poses rejected because the gun body would touch the part there.
    pub rejected_gun: usize,
    /// The bound, mm.
    pub max_repair_mm: f64,
    /// Median distance of the network's planned points from the surface, before repair, mm.
    pub raw_surface_median_mm: f64,
    /// Its 95th percentile, mm.
    pub raw_surface_p95_mm: f64,
    /// Share of the planned points inside the part before repair.
    pub raw_inside_share: f64,
    /// Median move of the kept poses on the surface, mm.
    pub moved_median_mm: f64,
    /// Largest move of a kept pose, mm.
    pub moved_max_mm: f64,
}

impl RepairReport {
    /// Share of the planned poses rejected.
    pub fn rejected_share(&self) -> f64 {
        (self.rejected_off_surface + self.rejected_gun) as f64 / self.planned_poses.max(1) as f64
    }
}

/// A guided path as tokens (normalised space), each pose kept or rejected, with the repair's
/// measurements per pose.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GuidedTokens {
    /// The tokens, kept poses moved onto the surface, rejected ones as the network placed them.
    pub tokens: Vec<Token>,
    /// Per token, what becomes of each of its poses: kept, left out (off the surface: the stroke
    /// goes on over the short gap) or cut (the gun would touch the part: the stroke is split).
    pub fates: Vec<[PoseFate; POSES_PER_TOKEN]>,
    /// Per pose up to the end rule: the network's distance off the surface (normalised), and
    /// whether it was inside.
    raw: Vec<(f64, bool)>,
    /// Per kept pose: how far it was moved (normalised).
    moved: Vec<f64>,
    kept_in_air: usize,
    rejected_off_surface: usize,
    rejected_gun: usize,
}

impl GuidedTokens {
    /// The repair's report, lengths in mm (`scale_m` metres per normalised unit).
    pub fn report(&self, scale_m: f64, max_repair_m: f64) -> RepairReport {
        let sorted = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v
        };
        let q = |v: &[f64], q: f64| if v.is_empty() { 0.0 } else { v[((v.len() - 1) as f64 * q).round() as usize] * scale_m * 1e3 };
        let raw = sorted(self.raw.iter().map(|r| r.0).collect());
        let moved = sorted(self.moved.clone());
        RepairReport {
            planned_poses: self.raw.len(),
            rejected_off_surface: self.rejected_off_surface,
            kept_in_air: self.kept_in_air,
            rejected_gun: self.rejected_gun,
            max_repair_mm: max_repair_m * 1e3,
            raw_surface_median_mm: q(&raw, 0.5),
            raw_surface_p95_mm: q(&raw, 0.95),
            raw_inside_share: self.raw.iter().filter(|r| r.1).count() as f64 / self.raw.len().max(1) as f64,
            moved_median_mm: q(&moved, 0.5),
            moved_max_mm: moved.last().map_or(0.0, |m| m * scale_m * 1e3),
        }
    }
}

/// One pose of a candidate after the repair.
#[derive(Debug, Clone, Copy)]
struct RepairedPose {
    point: Point3<f64>,
    direction: Unit<Vector3<f64>>,
    /// The network's distance off the surface (normalised) and whether it was inside.
    raw_distance: f64,
    raw_inside: bool,
    moved: f64,
    verdict: PoseVerdict,
    /// 1 − cos of the angle between the spray and the inward normal.
    angle_cost: f64,
    ends_path: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PoseVerdict {
    Kept,
    OffSurface,
    GunTouches,
}

/// The repair of pose `pose` (7 numbers, normalised space) on `surface`:
/// - within the bound of the surface: moved onto it;
/// - farther off, in free space, with the spray axis from the nozzle missing the part: kept
///   where it is, as the expert's turnarounds beyond a region's edge are (the spray passes the
///   part's edge; its paint is measured like any other);
/// - otherwise (inside the part, or in front of a face at the wrong standoff): rejected;
///
/// and, kept, rejected as well where the gun body would touch the part.
fn repair_pose(pose: &[f32], surface: &GuideSurface, guided: &GuidedOptions, body: Option<&GunBody>) -> RepairedPose {
    let p = Point3::new(f64::from(pose[0]), f64::from(pose[1]), f64::from(pose[2]));
    let d = Vector3::new(f64::from(pose[3]), f64::from(pose[4]), f64::from(pose[5]));
    let direction = Unit::new_normalize(if d.norm() > 1e-6 { d } else { -Vector3::z() });
    let near = surface.bvh.closest_point(&p);
    let raw_inside = surface.bvh.contains(&p);
    let standoff = guided.standoff_m / surface.scale_m;
    let ends_path = f64::from(pose[6]) >= super::tokens::END_PROGRESS;
    let on_surface = near.distance * surface.scale_m <= guided.max_repair_m;
    let point = if on_surface { near.point } else { p };
    let nozzle = point - direction.into_inner() * standoff;
    // In the air: the spray axis from the nozzle meets no part within twice the standoff (a
    // pose past a thin wall's far side has a wall in front of its nozzle, and is not).
    let in_air = !on_surface && !raw_inside && surface.bvh.cast_ray(&(p - direction.into_inner() * standoff), &direction, 2.0 * standoff).is_none();
    let verdict = if !on_surface && !in_air {
        PoseVerdict::OffSurface
    } else if body.is_some_and(|b| !b.is_free(&surface.bvh, &nozzle, &direction)) {
        PoseVerdict::GunTouches
    } else {
        PoseVerdict::Kept
    };
    // The angle of incidence where the spray axis meets the part (none: it passes by).
    let angle_cost = surface
        .bvh
        .cast_ray(&nozzle, &direction, 2.0 * standoff)
        .map_or(0.0, |hit| 1.0 - (-direction.dot(&surface.normals[hit.face])).clamp(-1.0, 1.0));
    RepairedPose {
        point,
        direction,
        raw_distance: near.distance,
        raw_inside,
        moved: if on_surface { near.distance } else { 0.0 },
        verdict,
        angle_cost,
        ends_path,
    }
}

/// Pulls the positions of a clean estimate ([b, 28, H], min-max space) within `reach` of the
/// surface of each row onto it.
fn pull_onto_surfaces(x0: &mut [f32], h: usize, normalizer: &TokenNormalizer, row_surface: &[&GuideSurface], reach: f64) {
    let value = |v: f32, c: usize| f64::from((v + 1.0) * 0.5 * normalizer.span(c) + normalizer.min[c]);
    let mapped = |v: f64, c: usize| (2.0 * (v as f32 - normalizer.min[c]) / normalizer.span(c) - 1.0).clamp(-1.0, 1.0);
    for (row, surface) in row_surface.iter().enumerate() {
        for t in 0..h {
            for k in 0..POSES_PER_TOKEN {
                let at = |c: usize| (row * TOKEN_DIM + k * POSE_DIM + c) * h + t;
                let p = Point3::new(value(x0[at(0)], k * POSE_DIM), value(x0[at(1)], k * POSE_DIM + 1), value(x0[at(2)], k * POSE_DIM + 2));
                let near = surface.bvh.closest_point(&p);
                if near.distance <= reach {
                    for c in 0..3 {
                        x0[at(c)] = mapped(near.point[c], k * POSE_DIM + c);
                    }
                }
            }
        }
    }
}

/// The film a chunk would add, approximately: every kept pose doses the faces within the spray
/// footprint's radius `footprint` that face it by one; a flat raster at 50 % overlap (the
/// expert's) gives every face π·r / spacing doses, the `target`. Returns the faces' dose
/// increments and the change of two area shares against `dose` so far: the area brought
/// towards the target (each face up to it) and the area pushed past 1.5 × the target, both in
/// target-doses per the part's area.
fn film_dose_change(poses: &[RepairedPose], surface: &GuideSurface, dose: &[f64], footprint: f64, target: f64) -> (Vec<(usize, f64)>, f64, f64) {
    let mut added: Vec<(usize, f64)> = Vec::new();
    for pose in poses.iter().filter(|p| p.verdict == PoseVerdict::Kept) {
        surface.grid.for_each_near_segment(&pose.point, &pose.point, footprint, |f| {
            if -pose.direction.dot(&surface.normals[f]) > 0.2 {
                added.push((f, 1.0));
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

/// The score of a candidate's repaired poses: new area within the radius of its kept
/// segments (joined to the path's last kept point), less the penalties; and the faces it adds.
#[allow(clippy::too_many_arguments)]
fn score_candidate(poses: &[RepairedPose], surface: &GuideSurface, covered: &[bool], dose: &[f64], film: (f64, f64), last_point: Option<Point3<f64>>, step_break: f64, guided: &GuidedOptions) -> (f64, Vec<usize>, f64, Vec<(usize, f64)>) {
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
    let rejected = (poses.len() - kept.len()) as f64 / n;
    let angle = kept.iter().map(|p| p.angle_cost).sum::<f64>() / kept.len().max(1) as f64;
    let (added, fill, over) = film_dose_change(poses, surface, dose, film.0, film.1);
    let score = gain - guided.surface_weight * off - guided.inside_weight * inside - guided.reject_weight * rejected - guided.angle_weight * angle + guided.film_weight * (fill - over);
    // A candidate with non-finite values never wins over a finite one.
    // Growth, for the stall rule: new area within the radius, or film brought towards the
    // target (a thin frame is within the radius after its first passes, its film is not).
    (if score.is_nan() { f64::NEG_INFINITY } else { score }, new_faces, gain.max(fill), added)
}

/// Plans every cloud like [`super::plan_tokens`] (no oracle), guided and repaired on
/// `surfaces[i]` (normalised meshes) and choosing among candidates at each chunk; each part's
/// tokens with the repair's verdicts.
pub fn plan_tokens_guided(
    policy: &Policy,
    clouds: &[Vec<[f32; 3]>],
    surfaces: &[GuideSurface],
    options: &PlanOptions,
    guided: &GuidedOptions,
) -> Result<Vec<GuidedTokens>, PolicyError> {
    let config = &policy.config;
    let (h, n, c) = (config.chunk_tokens, clouds.len(), guided.candidates.max(1));
    if n == 0 {
        return Ok(Vec::new());
    }
    let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
    let gd = config.geometry_dim;
    let geometry_all = policy.denoiser.encode_geometry(&flat, n);
    let cap = policy.meta.max_tokens + h;
    let step_break = STROKE_BREAK * config.spacing;
    let bodies: Vec<Option<GunBody>> = surfaces.iter().map(|s| guided.gun_body.map(|b| b.scaled(1.0 / s.scale_m))).collect();
    let mut plans: Vec<GuidedTokens> = vec![GuidedTokens::default(); n];
    let mut history: Vec<Token> = vec![[0.0; TOKEN_DIM]; n];
    let mut covered: Vec<Vec<bool>> = surfaces.iter().map(|s| vec![false; s.areas.len()]).collect();
    let mut dose: Vec<Vec<f64>> = surfaces.iter().map(|s| vec![0.0; s.areas.len()]).collect();
    // The film score's footprint radius and target dose per part (normalised units).
    let film: Vec<(f64, f64)> = surfaces
        .iter()
        .map(|s| {
            let footprint = guided.standoff_m * guided.cone_half_angle_deg.to_radians().tan() / s.scale_m;
            (footprint, std::f64::consts::PI * footprint / config.spacing)
        })
        .collect();
    let mut stalled = vec![0usize; n];
    let mut last_point: Vec<Option<Point3<f64>>> = vec![None; n];
    let mut active: Vec<usize> = (0..n).collect();
    let mut chunk = 0;
    while !active.is_empty() {
        // Rows: every active part × its candidates; candidate 0 draws the plain policy's noise.
        let rows: Vec<(usize, usize)> = active.iter().flat_map(|&i| (0..c).map(move |k| (i, k))).collect();
        let geometry: Vec<f32> = rows.iter().flat_map(|&(i, _)| geometry_all[i * gd..(i + 1) * gd].iter().copied()).collect();
        let hist: Vec<f32> = rows.iter().flat_map(|&(i, _)| history[i]).collect();
        let local = local_patches(&policy.normalizer, rows.iter().map(|&(i, _)| (clouds[i].as_slice(), &history[i])), config.local_points);
        let x: Vec<f32> = rows
            .iter()
            .flat_map(|&(i, k)| noise(i, chunk, options.seed ^ (k as u64).wrapping_mul(0xD1B5_4A32_D192_ED03), TOKEN_DIM * h))
            .collect();
        let row_surface: Vec<&GuideSurface> = rows.iter().map(|&(i, _)| &surfaces[i]).collect();
        // Relative tokens are guided in their relative form, which the surface cannot read.
        let guide = guided.surface_guidance && !config.relative_tokens;
        let values = denoise_chunk_guided(policy, &geometry, &hist, &local, x, rows.len(), options.ddim_steps, |x0| {
            if guide {
                pull_onto_surfaces(x0, h, &policy.normalizer, &row_surface, guided.guidance_reach);
            }
        });
        // Token `t` of batch row `row`, normalised (min-max) space.
        let normalised_token = |row: usize, t: usize| -> Token {
            let mut token = [0.0; TOKEN_DIM];
            token.copy_from_slice(&values[(row * h + t) * TOKEN_DIM..(row * h + t + 1) * TOKEN_DIM]);
            token
        };
        let mut still = Vec::new();
        for (a, &i) in active.iter().enumerate() {
            let surface = &surfaces[i];
            // Each candidate's poses repaired, up to the first that ends the path.
            let repaired: Vec<Vec<RepairedPose>> = (0..c)
                .map(|k| {
                    let mut poses = Vec::new();
                    'tokens: for t in 0..h {
                        let token = policy.normalizer.denormalize(&normalised_token(a * c + k, t));
                        for pose in token.chunks(POSE_DIM) {
                            let r = repair_pose(pose, surface, guided, bodies[i].as_ref());
                            poses.push(r);
                            if r.ends_path {
                                break 'tokens;
                            }
                        }
                    }
                    poses
                })
                .collect();
            let mut best: Option<(f64, usize, Vec<usize>, f64, Vec<(usize, f64)>)> = None;
            for (k, poses) in repaired.iter().enumerate() {
                let (score, new_faces, gain, added) = score_candidate(poses, surface, &covered[i], &dose[i], film[i], last_point[i], step_break, guided);
                if best.as_ref().is_none_or(|(s, ..)| score > *s) {
                    best = Some((score, k, new_faces, gain, added));
                }
            }
            let (_, k, new_faces, gain, added) = best.expect("at least one candidate");
            for f in new_faces {
                covered[i][f] = true;
            }
            for (f, d) in added {
                dose[i][f] += d;
            }
            stalled[i] = if gain < guided.min_gain { stalled[i] + 1 } else { 0 };
            let plan = &mut plans[i];
            let mut done = false;
            for (t, poses) in repaired[k].chunks(POSES_PER_TOKEN).enumerate() {
                let mut token = policy.normalizer.denormalize(&normalised_token(a * c + k, t));
                let mut fates = [PoseFate::LeftOut; POSES_PER_TOKEN];
                for (j, pose) in poses.iter().enumerate() {
                    plan.raw.push((pose.raw_distance, pose.raw_inside));
                    match pose.verdict {
                        PoseVerdict::Kept => {
                            fates[j] = PoseFate::Kept;
                            if pose.moved > 0.0 || pose.raw_distance * surfaces[i].scale_m <= guided.max_repair_m {
                                plan.moved.push(pose.moved);
                            } else {
                                plan.kept_in_air += 1;
                            }
                            for ax in 0..3 {
                                token[j * POSE_DIM + ax] = pose.point[ax] as f32;
                            }
                            last_point[i] = Some(pose.point);
                        }
                        PoseVerdict::OffSurface => plan.rejected_off_surface += 1,
                        PoseVerdict::GunTouches => {
                            fates[j] = PoseFate::Cut;
                            plan.rejected_gun += 1;
                        }
                    }
                }
                plan.tokens.push(token);
                plan.fates.push(fates);
                // The history is the path as it will be painted: the repaired token.
                if !options.zero_history {
                    history[i] = policy.normalizer.normalize(&token);
                }
                if reaches_end(&token) || plan.tokens.len() >= cap {
                    done = true;
                    break;
                }
            }
            if !done && stalled[i] < guided.stall_chunks {
                still.push(i);
            }
        }
        active = still;
        chunk += 1;
    }
    Ok(plans)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Category;
    use crate::dataset::generate::{GenerateOptions, generate_part};
    use crate::geometry::{Normalization, ScaleSource};
    use crate::policy::{normalised_cloud, plan_tokens};

    /// The positions of a chunk's poses.
    fn chunk_points(tokens: &[Token]) -> (Vec<Point3<f64>>, ()) {
        let points = tokens
            .iter()
            .flat_map(|t| t.chunks(POSE_DIM).map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))))
            .collect();
        (points, ())
    }

    fn shipped() -> Policy {
        Policy::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/covdiff")).unwrap()
    }

    /// One candidate, no guidance and no stall rule: the guided planner draws the plain
    /// policy's noise, so its first chunk is the plain policy's, each kept pose moved onto the
    /// surface by at most the bound, and every pose it leaves where it was rejected or kept in
    /// the air. (Later chunks are conditioned on the repaired history, so they may differ.)
    #[test]
    fn one_unguided_candidate_repairs_the_plain_policys_first_chunk_within_the_bound() {
        let policy = shipped();
        let h = policy.config.chunk_tokens;
        let part = generate_part(Category::Windows, 3, &GenerateOptions::default());
        let norm = Normalization::of_mesh(&part.mesh, ScaleSource::Category(Category::Windows));
        let cloud = normalised_cloud(&part.mesh, &norm, policy.config.points, 0);
        let options = PlanOptions {
            ddim_steps: 4,
            ..Default::default()
        };
        let plain = plan_tokens(&policy, &[cloud.clone()], None, &options).unwrap().pop().unwrap();
        let mesh = norm.normalize_mesh(&part.mesh);
        let guided = GuidedOptions {
            candidates: 1,
            stall_chunks: usize::MAX,
            surface_guidance: false,
            ..Default::default()
        };
        let ours = plan_tokens_guided(&policy, &[cloud], &[GuideSurface::new(&mesh, norm.scale_m, 0.1)], &options, &guided).unwrap().pop().unwrap();
        let bound = guided.max_repair_m / norm.scale_m;
        let (mut kept, mut moved) = (0, 0);
        for t in 0..h {
            for k in 0..POSES_PER_TOKEN {
                let (a, b) = (&plain[t][k * POSE_DIM..(k + 1) * POSE_DIM], &ours.tokens[t][k * POSE_DIM..(k + 1) * POSE_DIM]);
                // Direction and progress are the network's.
                assert_eq!(a[3..], b[3..], "token {t} pose {k}");
                let step = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() as f64;
                if ours.fates[t][k] == PoseFate::Kept {
                    kept += 1;
                    moved += usize::from(step > 0.0);
                    assert!(step <= bound + 1e-6, "token {t} pose {k} moved {step} > {bound}");
                } else {
                    assert_eq!(step, 0.0, "a rejected pose stays where the network put it");
                }
            }
        }
        eprintln!("first chunk: {kept} of {} poses kept, {moved} moved", h * POSES_PER_TOKEN);
        assert!(kept > 0 && moved > 0);
    }

    /// The first chunk is chosen among candidates that include the unguided plain policy's own
    /// first chunk (candidate 0, the same noise and history), so with the score reduced to the
    /// distance off the surface, the chosen chunk lies no farther off before repair.
    #[test]
    fn the_first_chunk_is_at_least_as_close_to_the_surface_as_the_plain_one() {
        let policy = shipped();
        let h = policy.config.chunk_tokens;
        let part = generate_part(Category::Cuboids, 2, &GenerateOptions::default());
        let norm = Normalization::of_mesh(&part.mesh, ScaleSource::Category(Category::Cuboids));
        let cloud = normalised_cloud(&part.mesh, &norm, policy.config.points, 0);
        let options = PlanOptions {
            ddim_steps: 4,
            ..Default::default()
        };
        let mesh = norm.normalize_mesh(&part.mesh);
        let bvh = MeshBvh::new(&mesh);
        let plain = plan_tokens(&policy, &[cloud.clone()], None, &options).unwrap().pop().unwrap();
        let (points, ()) = chunk_points(&plain[..h]);
        let a = points.iter().map(|p| bvh.closest_point(p).distance).sum::<f64>() / points.len() as f64;
        let guided = GuidedOptions {
            candidates: 6,
            surface_weight: 1e6,
            surface_guidance: false,
            stall_chunks: usize::MAX,
            ..Default::default()
        };
        let ours = plan_tokens_guided(&policy, &[cloud], &[GuideSurface::new(&mesh, norm.scale_m, 0.1)], &options, &guided).unwrap().pop().unwrap();
        let raw = &ours.raw[..points.len().min(ours.raw.len())];
        let b = raw.iter().map(|r| r.0).sum::<f64>() / raw.len() as f64;
        eprintln!("first chunk's mean distance off the surface: plain {a:.4}, guided {b:.4} (normalised)");
        // The other terms weigh at most a few units against 1e6 × the distance.
        assert!(b <= a + 1e-6, "guided {b} vs plain {a}");
    }

    /// Guidance pulls the network's chunks towards the surface: with it, the network's own
    /// last estimate lies closer to the part at the median than without (the same candidate,
    /// noise and part).
    #[test]
    fn guidance_brings_the_networks_points_nearer_the_surface() {
        let policy = shipped();
        let part = generate_part(Category::Shelves, 1, &GenerateOptions::default());
        let norm = Normalization::of_mesh(&part.mesh, ScaleSource::Category(Category::Shelves));
        let cloud = normalised_cloud(&part.mesh, &norm, policy.config.points, 0);
        let mesh = norm.normalize_mesh(&part.mesh);
        let options = PlanOptions {
            ddim_steps: 10,
            ..Default::default()
        };
        let median = |surface_guidance: bool| {
            let guided = GuidedOptions {
                candidates: 1,
                surface_guidance,
                stall_chunks: usize::MAX,
                ..Default::default()
            };
            let plan = plan_tokens_guided(&policy, &[cloud.clone()], &[GuideSurface::new(&mesh, norm.scale_m, 0.1)], &options, &guided).unwrap().pop().unwrap();
            plan.report(norm.scale_m, guided.max_repair_m).raw_surface_median_mm
        };
        let (off, on) = (median(false), median(true));
        eprintln!("the network's surface median: {off:.1} mm unguided, {on:.1} mm guided");
        assert!(on < off, "guided {on} mm, unguided {off} mm");
    }
}
