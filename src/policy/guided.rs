//! Coverage-aware planning (`covdiff-guided`, beyond the paper, no ground truth): at each chunk
//! several candidates are denoised in one batch, each is scored on the part's own mesh (the
//! surface area it newly brings within the spray radius, less its points' distance off the
//! surface and a penalty for points inside the part), and the best one continues the path; the
//! path ends by the model's own rule or when coverage has stopped growing. The plain policy
//! ([`super::plan_tokens`]) stays the paper's method.

use nalgebra::Point3;

use super::local_geometry::local_patches;
use super::sample::{denoise_chunk, noise};
use super::tokens::{POSE_DIM, POSES_PER_TOKEN, STROKE_BREAK, TOKEN_DIM, Token, reaches_end};
use super::{PlanOptions, Policy, PolicyError};
use crate::geometry::{MeshBvh, PointGrid, TriMesh};
use crate::metrics::geometric::coverage_grid;

/// Settings of the guided planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidedOptions {
    /// Candidates denoised per chunk (1: the plain policy's samples, scored for nothing).
    pub candidates: usize,
    /// Spray radius of the coverage score, normalised (the paper's 0.1).
    pub spray_radius: f64,
    /// Weight of the mean distance off the surface (normalised units) against the share of the
    /// area newly covered.
    pub surface_weight: f64,
    /// Weight of the share of points inside the part.
    pub inside_weight: f64,
    /// The path ends after this many chunks in a row that cover less than `min_gain` more.
    pub stall_chunks: usize,
    /// Smallest share of the area a chunk must add to count as growth.
    pub min_gain: f64,
    /// Move every point of the finished path to the nearest point of the surface (directions
    /// kept): the path's points are where paint lands, and the network places them only to
    /// about 15 mm.
    pub project_to_surface: bool,
}

impl Default for GuidedOptions {
    /// 8 candidates; a chunk's 64 poses newly cover up to ~5–10 % of a part, and 10 mm off the
    /// surface (0.01 normalised) costs as much as 2 % of new area; stop after 3 chunks adding
    /// under 0.1 %; points projected onto the surface.
    fn default() -> Self {
        Self {
            candidates: 8,
            spray_radius: 0.1,
            surface_weight: 2.0,
            inside_weight: 0.05,
            stall_chunks: 3,
            min_gain: 1e-3,
            project_to_surface: true,
        }
    }
}

/// A part as the guided planner scores it: its mesh in normalised space.
pub struct GuideSurface {
    bvh: MeshBvh,
    grid: PointGrid,
    areas: Vec<f64>,
    total_area: f64,
}

impl GuideSurface {
    /// The surface of `mesh` (already normalised) for a spray radius of `radius`.
    pub fn new(mesh: &TriMesh, radius: f64) -> Self {
        let areas = mesh.face_areas();
        Self {
            bvh: MeshBvh::new(mesh),
            grid: coverage_grid(mesh.face_centroids(), radius),
            total_area: areas.iter().sum::<f64>().max(1e-30),
            areas,
        }
    }
}

/// The positions of a chunk's poses, cut after the first that reaches the end.
fn chunk_points(tokens: &[Token]) -> (Vec<Point3<f64>>, bool) {
    let mut points = Vec::new();
    for token in tokens {
        for k in 0..POSES_PER_TOKEN {
            let pose = &token[k * POSE_DIM..(k + 1) * POSE_DIM];
            points.push(Point3::new(f64::from(pose[0]), f64::from(pose[1]), f64::from(pose[2])));
            if f64::from(pose[6]) >= super::tokens::END_PROGRESS {
                return (points, true);
            }
        }
    }
    (points, false)
}

/// Plans every cloud like [`super::plan_tokens`] (no oracle), choosing among candidates at each
/// chunk by the score on `surfaces[i]` (normalised meshes); each part's tokens.
pub fn plan_tokens_guided(
    policy: &Policy,
    clouds: &[Vec<[f32; 3]>],
    surfaces: &[GuideSurface],
    options: &PlanOptions,
    guided: &GuidedOptions,
) -> Result<Vec<Vec<Token>>, PolicyError> {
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
    let mut paths: Vec<Vec<Token>> = vec![Vec::new(); n];
    let mut history: Vec<Token> = vec![[0.0; TOKEN_DIM]; n];
    let mut covered: Vec<Vec<bool>> = surfaces.iter().map(|s| vec![false; s.areas.len()]).collect();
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
        let values = denoise_chunk(policy, &geometry, &hist, &local, x, rows.len(), options.ddim_steps);
        // Token `t` of batch row `row`, normalised (min-max) space.
        let normalised_token = |row: usize, t: usize| -> Token {
            let mut token = [0.0; TOKEN_DIM];
            token.copy_from_slice(&values[(row * h + t) * TOKEN_DIM..(row * h + t + 1) * TOKEN_DIM]);
            token
        };
        let mut still = Vec::new();
        for (a, &i) in active.iter().enumerate() {
            let surface = &surfaces[i];
            let mut best: Option<(f64, usize, Vec<usize>, f64)> = None;
            for k in 0..c {
                let row = a * c + k;
                let tokens: Vec<Token> = (0..h).map(|t| policy.normalizer.denormalize(&normalised_token(row, t))).collect();
                let (points, _) = chunk_points(&tokens);
                // Area newly within the radius of the chunk's segments (joined to the path).
                let mut new_faces = Vec::new();
                let mut previous = last_point[i];
                for p in &points {
                    let a = previous.filter(|q| (p - q).norm() <= step_break).unwrap_or(*p);
                    surface.grid.for_each_near_segment(&a, p, guided.spray_radius, |f| {
                        if !covered[i][f] {
                            new_faces.push(f);
                        }
                    });
                    previous = Some(*p);
                }
                new_faces.sort_unstable();
                new_faces.dedup();
                let gain: f64 = new_faces.iter().map(|&f| surface.areas[f]).sum::<f64>() / surface.total_area;
                let off: f64 = points.iter().map(|p| surface.bvh.closest_point(p).distance).sum::<f64>() / points.len().max(1) as f64;
                let inside = points.iter().filter(|p| surface.bvh.contains(p)).count() as f64 / points.len().max(1) as f64;
                let score = gain - guided.surface_weight * off - guided.inside_weight * inside;
                // A candidate with non-finite values never wins over a finite one.
                let score = if score.is_nan() { f64::NEG_INFINITY } else { score };
                if best.as_ref().is_none_or(|(s, ..)| score > *s) {
                    best = Some((score, k, new_faces, gain));
                }
            }
            let (_, k, new_faces, gain) = best.expect("at least one candidate");
            for f in new_faces {
                covered[i][f] = true;
            }
            stalled[i] = if gain < guided.min_gain { stalled[i] + 1 } else { 0 };
            let row = a * c + k;
            let mut done = false;
            for t in 0..h {
                let normalised = normalised_token(row, t);
                let token = policy.normalizer.denormalize(&normalised);
                paths[i].push(token);
                if !options.zero_history {
                    history[i] = normalised;
                }
                let (points, _) = chunk_points(std::slice::from_ref(&token));
                last_point[i] = points.last().copied();
                if reaches_end(&token) || paths[i].len() >= cap {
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
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Category;
    use crate::dataset::generate::{GenerateOptions, generate_part};
    use crate::geometry::{Normalization, ScaleSource};
    use crate::policy::{normalised_cloud, plan_tokens};

    fn shipped() -> Policy {
        Policy::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/covdiff")).unwrap()
    }

    /// One candidate and no stall rule: the guided planner draws the plain policy's noise and
    /// keeps every chunk, so it plans exactly the plain policy's tokens.
    #[test]
    fn one_candidate_without_the_stall_rule_is_the_plain_policy() {
        let policy = shipped();
        let part = generate_part(Category::Windows, 3, &GenerateOptions::default());
        let norm = Normalization::of_mesh(&part.mesh, ScaleSource::Category(Category::Windows));
        let cloud = normalised_cloud(&part.mesh, &norm, policy.config.points, 0);
        let options = PlanOptions {
            ddim_steps: 4,
            ..Default::default()
        };
        let plain = plan_tokens(&policy, &[cloud.clone()], None, &options).unwrap();
        let surface = GuideSurface::new(&norm.normalize_mesh(&part.mesh), 0.1);
        let guided = GuidedOptions {
            candidates: 1,
            stall_chunks: usize::MAX,
            ..Default::default()
        };
        let ours = plan_tokens_guided(&policy, &[cloud], &[surface], &options, &guided).unwrap();
        assert_eq!(ours, plain);
    }

    /// The first chunk is chosen among candidates that include the plain policy's own first
    /// chunk (candidate 0, the same noise and history), so with the score reduced to the distance
    /// off the surface it lies no farther off than the plain one. (Later chunks follow different
    /// histories, so the whole paths need not compare the same way.)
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
        let mean_off = |tokens: &[Token]| {
            let (points, _) = chunk_points(&tokens[..h.min(tokens.len())]);
            points.iter().map(|p| bvh.closest_point(p).distance).sum::<f64>() / points.len() as f64
        };
        let plain = plan_tokens(&policy, &[cloud.clone()], None, &options).unwrap().pop().unwrap();
        let guided = GuidedOptions {
            candidates: 6,
            surface_weight: 1e6,
            inside_weight: 0.0,
            stall_chunks: usize::MAX,
            ..Default::default()
        };
        let ours = plan_tokens_guided(&policy, &[cloud], &[GuideSurface::new(&mesh, 0.1)], &options, &guided).unwrap().pop().unwrap();
        let (a, b) = (mean_off(&plain), mean_off(&ours));
        eprintln!("first chunk's mean distance off the surface: plain {a:.4}, guided {b:.4} (normalised)");
        // The area term weighs at most 1 against 1e6 × the distance.
        assert!(b <= a + 1e-6, "guided {b} vs plain {a}");
    }
}
