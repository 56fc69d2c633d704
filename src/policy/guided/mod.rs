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
//!   at the standoff behind it) would touch the part is turned about its deposit point by
//!   the least turn within `max_reaim_deg` (5° by default) that clears it, or, where none
//!   does, rejected and the stroke split there.
//!   How far poses were moved and how many were rejected is reported ([`RepairReport`]).
//! - **Choice among candidates.** Several candidates per chunk are denoised in one batch and
//!   scored on what execution will meet: the area newly within the spray radius of the kept
//!   poses, less their mean distance off the surface before repair, the share rejected and the
//!   spray angle to the surface normal, plus an approximate film score (poses dosing the
//!   faces in their footprint by the gun's profile and the incidence: area brought towards the
//!   least dose of the expert's raster, less area dosed past 1.5 × that). The best continues;
//!   the path ends by the model's own rule or when neither coverage nor the film score has
//!   grown for a few chunks.
//! - **Filling thin film.** Where the path has left the approximate film thin, the policy is
//!   restarted there: a new history on the thinnest area (as if the path had just come along
//!   that face, spraying straight at it or, where that is blocked, tilted towards the gun side
//!   as the expert does), one or two chunks denoised, guided, repaired and scored as above, kept
//!   only if they bring film. Each restart is a new stroke. The network plans every pose; the planner
//!   only chooses where it starts again.
//!
//! - **Smoothing the strokes.** The repair keeps the network's scatter along the surface, at
//!   whose kinks the robot slows and the film thickens: each stroke's kept poses are moved a few
//!   passes towards their neighbours' mean, and across the stroke towards the raster's pass
//!   spacing from the passes painted before, back onto the surface, by at most the repair's
//!   bound.
//!
//! Files: [`options`] (the settings and their ranges), [`repair`] (the bounded repair and its
//! report), [`score`] (guidance, the approximate film, the candidates' score and where the film
//! is thin), [`smooth`] (the stroke smoothing), [`spacing`] (the passes beside a stroke and how
//! far across it moves towards the spacing).
//! The plain policy ([`super::plan_tokens`]) stays the paper's method.

mod edges;
mod options;
mod repair;
mod score;
mod smooth;
mod spacing;
#[cfg(test)]
mod tests;

use nalgebra::Point3;

pub use edges::{EdgeLeadReport, lead_past_edges};
pub use options::{GuidedOptions, InvalidGuidedOption};
pub use repair::{GuidedTokens, RepairReport};
use repair::{PoseVerdict, RepairedPose, repair_pose};
use score::{FilmTarget, leave_out_repaints, pull_onto_surfaces, restart_history, score_candidate, thin_film_reach, thin_film_seed};
use smooth::smooth_strokes;

use super::local_geometry::local_patches;
use super::sample::{denoise_chunk_guided, noise};
use super::surface_features::PartSurface;
use super::tokens::{END_PROGRESS, POSE_DIM, POSES_PER_TOKEN, PoseFate, STROKE_BREAK, TOKEN_DIM, Token, reaches_end};
use super::{PlanOptions, Policy, PolicyError};
use crate::geometry::{PointGrid, TriMesh};
use crate::metrics::geometric::coverage_grid;
use crate::spray::{GunBody, SprayGun};

/// A part as the guided planner scores it: its mesh in normalised space.
pub struct GuideSurface {
    /// The mesh's BVH and outward face normals, which the surface features read too.
    part: PartSurface,
    /// The face centroids.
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
            part: PartSurface::new(mesh),
            grid: coverage_grid(mesh.face_centroids(), radius),
            total_area: areas.iter().sum::<f64>().max(1e-30),
            areas,
            scale_m,
        }
    }
}

/// Where one part's planning stands between chunks.
struct PartPlan {
    plan: GuidedTokens,
    /// The next chunk's history (min-max mapped).
    history: Token,
    /// Faces within the spray radius of a kept segment so far.
    covered: Vec<bool>,
    /// Approximate film dose per face so far.
    dose: Vec<f64>,
    /// Chunks in a row without growth.
    stalled: usize,
    last_point: Option<Point3<f64>>,
    /// Restart seeds tried (normalised).
    tried: Vec<Point3<f64>>,
}

/// The chosen candidate of a chunk for one part.
struct ChunkChoice {
    /// Its tokens as the network gave them (part frame, normalised).
    tokens: Vec<Token>,
    /// Its poses repaired, up to the first that ends the path.
    poses: Vec<RepairedPose>,
    new_faces: Vec<usize>,
    /// New coverage or film brought towards the target, whichever is larger (area share).
    gain: f64,
    /// Its approximate film per face.
    added: Vec<(usize, f64)>,
}

/// What every chunk of [`plan_tokens_guided`] shares.
struct ChunkPlanner<'a> {
    policy: &'a Policy,
    clouds: &'a [Vec<[f32; 3]>],
    surfaces: &'a [GuideSurface],
    options: &'a PlanOptions,
    guided: &'a GuidedOptions,
    geometry: Vec<f32>,
    bodies: Vec<Option<GunBody>>,
    film: Vec<FilmTarget>,
    step_break: f64,
}

impl ChunkPlanner<'_> {
    /// The most tokens a path may have: one chunk past the longest training path.
    fn cap(&self) -> usize {
        self.policy.meta.max_tokens + self.policy.config.chunk_tokens
    }

    /// Denoises chunk number `chunk` for every part of `active` (candidates in one batch), repairs
    /// and scores each candidate and returns each part's best.
    fn choose(&self, parts: &[PartPlan], active: &[usize], chunk: usize) -> Vec<ChunkChoice> {
        let (policy, guided) = (self.policy, self.guided);
        let (h, c, gd) = (policy.config.chunk_tokens, guided.candidates.max(1), policy.config.geometry_dim);
        // Rows: every active part × its candidates; candidate 0 draws the plain policy's noise.
        let rows: Vec<(usize, usize)> = active.iter().flat_map(|&i| (0..c).map(move |k| (i, k))).collect();
        let geometry: Vec<f32> = rows.iter().flat_map(|&(i, _)| self.geometry[i * gd..(i + 1) * gd].iter().copied()).collect();
        let hist: Vec<f32> = rows.iter().flat_map(|&(i, _)| parts[i].history).collect();
        let local = local_patches(&policy.normalizer, rows.iter().map(|&(i, _)| (self.clouds[i].as_slice(), &parts[i].history)), policy.config.local_points);
        let x: Vec<f32> = rows
            .iter()
            .flat_map(|&(i, k)| noise(i, chunk, self.options.seed ^ (k as u64).wrapping_mul(0xD1B5_4A32_D192_ED03), TOKEN_DIM * h))
            .collect();
        let row_surface: Vec<&GuideSurface> = rows.iter().map(|&(i, _)| &self.surfaces[i]).collect();
        // Relative tokens are guided in their relative form, which the surface cannot read.
        let guide = guided.surface_guidance && !policy.config.relative_tokens;
        let row_part: Vec<&PartSurface> = row_surface.iter().map(|s| &s.part).collect();
        let values = denoise_chunk_guided(policy, &geometry, &hist, &local, &row_part, x, rows.len(), self.options.ddim_steps, |x0| {
            if guide {
                pull_onto_surfaces(x0, h, &policy.normalizer, &row_surface, guided.guidance_reach);
            }
        });
        // The tokens of batch row `row`, part frame (normalised).
        let row_tokens = |row: usize| -> Vec<Token> {
            (0..h)
                .map(|t| {
                    let mut token = [0.0; TOKEN_DIM];
                    token.copy_from_slice(&values[(row * h + t) * TOKEN_DIM..(row * h + t + 1) * TOKEN_DIM]);
                    policy.normalizer.denormalize(&token)
                })
                .collect()
        };
        active
            .iter()
            .enumerate()
            .map(|(a, &i)| {
                let (surface, part) = (&self.surfaces[i], &parts[i]);
                let mut best: Option<(f64, ChunkChoice)> = None;
                for k in 0..c {
                    let tokens = row_tokens(a * c + k);
                    let mut poses = Vec::new();
                    'tokens: for token in &tokens {
                        for pose in token.chunks(POSE_DIM) {
                            let r = repair_pose(pose, surface, guided, self.bodies[i].as_ref());
                            poses.push(r);
                            if r.ends_path {
                                break 'tokens;
                            }
                        }
                    }
                    if guided.repaint_min_useful > 0.0 {
                        leave_out_repaints(&mut poses, surface, &part.dose, &self.film[i], guided.repaint_min_useful, STROKE_BREAK as usize);
                    }
                    let (score, new_faces, gain, added) = score_candidate(&poses, surface, &part.covered, &part.dose, &self.film[i], part.last_point, self.step_break, guided);
                    if best.as_ref().is_none_or(|(s, _)| score > *s) {
                        best = Some((score, ChunkChoice { tokens, poses, new_faces, gain, added }));
                    }
                }
                best.expect("at least one candidate").1
            })
            .collect()
    }

    /// Appends `choice` to part `i`'s path; whether the path reached its end (the model's end
    /// or the length cap).
    fn commit(&self, part: &mut PartPlan, i: usize, choice: ChunkChoice) -> bool {
        let (policy, guided) = (self.policy, self.guided);
        let cap = self.cap();
        for f in choice.new_faces {
            part.covered[f] = true;
        }
        for (f, d) in choice.added {
            part.dose[f] += d;
        }
        let plan = &mut part.plan;
        for (poses, mut token) in choice.poses.chunks(POSES_PER_TOKEN).zip(choice.tokens) {
            let mut fates = [PoseFate::LeftOut; POSES_PER_TOKEN];
            for (j, pose) in poses.iter().enumerate() {
                plan.raw.push((pose.raw_distance, pose.raw_inside));
                // A repaint too: the network goes on from where the pose lies on the surface,
                // as from a painted one, though the gun is off there.
                if matches!(pose.verdict, PoseVerdict::Kept | PoseVerdict::Repaint) {
                    for ax in 0..3 {
                        token[j * POSE_DIM + ax] = pose.point[ax] as f32;
                    }
                }
                match pose.verdict {
                    PoseVerdict::Kept => {
                        fates[j] = PoseFate::Kept;
                        if pose.moved > 0.0 || pose.raw_distance * self.surfaces[i].scale_m <= guided.max_repair_m {
                            plan.moved.push(pose.moved);
                        } else {
                            plan.kept_in_air += 1;
                        }
                        if pose.reaimed > 0.0 {
                            plan.reaimed.push(pose.reaimed);
                            for ax in 0..3 {
                                token[j * POSE_DIM + 3 + ax] = pose.direction[ax] as f32;
                            }
                        }
                        part.last_point = Some(pose.point);
                    }
                    PoseVerdict::OffSurface => plan.rejected_off_surface += 1,
                    PoseVerdict::Repaint => {
                        fates[j] = PoseFate::Cut;
                        plan.repaint_left_out += 1;
                    }
                    PoseVerdict::GunTouches => {
                        fates[j] = PoseFate::Cut;
                        plan.rejected_gun += 1;
                    }
                }
            }
            plan.tokens.push(token);
            plan.fates.push(fates);
            // The history is the path as it will be painted: the repaired token.
            if !self.options.zero_history {
                part.history = policy.normalizer.normalize(&token);
            }
            if reaches_end(&token) || plan.tokens.len() >= cap {
                return true;
            }
        }
        false
    }

    /// `choice`, a restart's chunk for part `i`, up to its last pose that lays at least
    /// `fill_min_useful` of its dose on thin film, where a painting pose after it does not
    /// ([`thin_film_reach`]), rescored; as it was where none leaves the thin film.
    fn trim_to_thin_film(&self, mut choice: ChunkChoice, part: &PartPlan, i: usize) -> ChunkChoice {
        let (surface, film) = (&self.surfaces[i], &self.film[i]);
        let Some(reach) = thin_film_reach(&choice.poses, surface, &part.dose, film, self.guided.fill_min_useful) else {
            return choice;
        };
        choice.poses.truncate(reach);
        choice.tokens.truncate(reach.div_ceil(POSES_PER_TOKEN));
        let (_, new_faces, gain, added) = score_candidate(&choice.poses, surface, &part.covered, &part.dose, film, part.last_point, self.step_break, self.guided);
        ChunkChoice { new_faces, gain, added, ..choice }
    }

    /// Restarts the policy where part `i`'s film is thin: a new history there, or none when no
    /// thin area is left worth a restart.
    fn restart(&self, part: &mut PartPlan, i: usize) -> Option<()> {
        let (surface, guided) = (&self.surfaces[i], self.guided);
        // The history ablation gives the network no history, so there is no way to restart it.
        if self.options.zero_history {
            return None;
        }
        let standoff = guided.standoff_m / surface.scale_m;
        let seed = thin_film_seed(surface, &part.dose, &self.film[i], guided.fill_below, guided.fill_min_gain, &part.tried, guided.spray_radius, standoff, self.bodies[i].as_ref())?;
        part.tried.push(seed.point);
        part.history = self.policy.normalizer.normalize(&restart_history(&seed, self.policy.config.spacing));
        part.last_point = None;
        Some(())
    }
}

/// Plans every cloud like [`super::plan_tokens`] (no oracle), guided and repaired on
/// `surfaces[i]` (normalised meshes) and choosing among candidates at each chunk, then filling
/// thin film by restarts; each part's tokens with the repair's verdicts.
pub fn plan_tokens_guided(
    policy: &Policy,
    clouds: &[Vec<[f32; 3]>],
    surfaces: &[GuideSurface],
    options: &PlanOptions,
    guided: &GuidedOptions,
) -> Result<Vec<GuidedTokens>, PolicyError> {
    let config = &policy.config;
    let n = clouds.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
    let planner = ChunkPlanner {
        policy,
        clouds,
        surfaces,
        options,
        guided,
        geometry: policy.denoiser.encode_geometry(&flat, n),
        bodies: surfaces.iter().map(|s| guided.gun_body.map(|b| b.scaled(1.0 / s.scale_m))).collect(),
        // The film score's footprint radius and target dose per part (normalised units).
        film: surfaces
            .iter()
            .map(|s| {
                let gun = SprayGun {
                    standoff_m: guided.standoff_m,
                    cone_half_angle_deg: guided.cone_half_angle_deg,
                    profile: guided.profile,
                    ..Default::default()
                };
                FilmTarget::new(gun, s.scale_m, config.spacing)
            })
            .collect(),
        step_break: STROKE_BREAK * config.spacing,
    };
    let mut parts: Vec<PartPlan> = surfaces
        .iter()
        .map(|s| PartPlan {
            plan: GuidedTokens::default(),
            history: [0.0; TOKEN_DIM],
            covered: vec![false; s.areas.len()],
            dose: vec![0.0; s.areas.len()],
            stalled: 0,
            last_point: None,
            tried: Vec::new(),
        })
        .collect();
    let mut active: Vec<usize> = (0..n).collect();
    let mut chunk = 0;
    while !active.is_empty() {
        let choices = planner.choose(&parts, &active, chunk);
        let mut still = Vec::new();
        for (choice, &i) in choices.into_iter().zip(&active) {
            let part = &mut parts[i];
            part.stalled = if choice.gain < guided.min_gain { part.stalled + 1 } else { 0 };
            if !planner.commit(part, i, choice) && part.stalled < guided.stall_chunks {
                still.push(i);
            }
        }
        active = still;
        chunk += 1;
    }
    fill_thin_film(&planner, &mut parts, chunk);
    for (i, part) in parts.iter_mut().enumerate() {
        let spacing = guided.stroke_spacing.then_some(planner.film[i].footprint);
        part.plan.smoothed = smooth_strokes(&mut part.plan, &surfaces[i], guided, planner.bodies[i].as_ref(), planner.step_break, guided.smooth_passes, spacing);
    }
    Ok(parts.into_iter().map(|p| p.plan).collect())
}

/// The restarts on thin film: per part up to `fill_restarts` restarts of up to `fill_chunks`
/// chunks each, every chunk kept only if it adds `fill_min_gain` and the repair rejects at most
/// `fill_max_rejected` of its poses. A kept restart begins a new
/// stroke: a token of cut poses separates it, and the path's progress is kept below the end
/// so that the restarts are read as part of it.
fn fill_thin_film(planner: &ChunkPlanner, parts: &mut [PartPlan], mut chunk: usize) {
    let guided = planner.guided;
    let cap = planner.cap();
    let n = parts.len();
    let mut restarts_left = vec![guided.fill_restarts; n];
    // Per part: chunks run in its current restart (0: it needs a new one).
    let mut in_restart = vec![0usize; n];
    loop {
        let mut active = Vec::new();
        for i in 0..n {
            if in_restart[i] == 0 {
                if restarts_left[i] == 0 || parts[i].plan.tokens.len() >= cap || planner.restart(&mut parts[i], i).is_none() {
                    restarts_left[i] = 0;
                    continue;
                }
                restarts_left[i] -= 1;
            }
            active.push(i);
        }
        if active.is_empty() {
            return;
        }
        let choices = planner.choose(parts, &active, chunk);
        for (choice, &i) in choices.into_iter().zip(&active) {
            let planned = choice.poses.len();
            let choice = planner.trim_to_thin_film(choice, &parts[i], i);
            let trimmed = planned - choice.poses.len();
            let rejected = choice.poses.iter().filter(|p| p.verdict.rejected()).count();
            if choice.poses.is_empty() || choice.gain < guided.fill_min_gain || rejected as f64 > guided.fill_max_rejected * choice.poses.len() as f64 {
                in_restart[i] = 0;
                continue;
            }
            let part = &mut parts[i];
            part.plan.fill_trimmed_poses += trimmed;
            if in_restart[i] == 0 {
                for token in &mut part.plan.tokens {
                    for k in 0..POSES_PER_TOKEN {
                        let progress = &mut token[k * POSE_DIM + POSE_DIM - 1];
                        *progress = progress.min((END_PROGRESS - 1e-3) as f32);
                    }
                }
                part.plan.tokens.push([0.0; TOKEN_DIM]);
                part.plan.fates.push([PoseFate::Cut; POSES_PER_TOKEN]);
                part.plan.fill_restarts += 1;
            }
            part.plan.fill_planned_poses += choice.poses.len();
            let ended = planner.commit(part, i, choice) || trimmed > 0;
            in_restart[i] = if ended || in_restart[i] + 1 >= guided.fill_chunks { 0 } else { in_restart[i] + 1 };
        }
        chunk += 1;
    }
}
