//! The guided planner's tests (the shipped model on generated parts).

use super::*;
use crate::dataset::Category;
use crate::dataset::generate::{GenerateOptions, generate_part};
use crate::geometry::{MeshBvh, Normalization, ScaleSource};
use crate::policy::{normalised_cloud, plan_tokens};

/// The positions of a chunk's poses.
fn chunk_points(tokens: &[Token]) -> (Vec<Point3<f64>>, ()) {
    let points = tokens
        .iter()
        .flat_map(|t| t.chunks(POSE_DIM).map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))))
        .collect();
    (points, ())
}

/// Generated part `index` of `category`: its normalisation, its normalised cloud of the
/// policy's size (seed 0) and its normalised mesh.
fn normalised_part(policy: &Policy, category: Category, index: usize) -> (Normalization, Vec<[f32; 3]>, TriMesh) {
    let part = generate_part(category, index, &GenerateOptions::default());
    let norm = Normalization::of_mesh(&part.mesh, ScaleSource::Category(category));
    let cloud = normalised_cloud(&part.mesh, &norm, policy.config.points, 0);
    let mesh = norm.normalize_mesh(&part.mesh);
    (norm, cloud, mesh)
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
    let (norm, cloud, mesh) = normalised_part(&policy, Category::Windows, 3);
    let options = PlanOptions {
        ddim_steps: 4,
        ..Default::default()
    };
    let plain = plan_tokens(&policy, &[cloud.clone()], &[PartSurface::new(&mesh)], None, &options).unwrap().pop().unwrap();
    let guided = GuidedOptions {
        candidates: 1,
        stall_chunks: usize::MAX,
        surface_guidance: false,
        // The repair alone (the smoothing moves kept poses on by up to the bound again; the
        // restarts and the repaints' cuts change the path after and within it).
        smooth_passes: 0,
        fill_restarts: 0,
        repaint_min_useful: 0.0,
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
    let (norm, cloud, mesh) = normalised_part(&policy, Category::Cuboids, 2);
    let options = PlanOptions {
        ddim_steps: 4,
        ..Default::default()
    };
    let bvh = MeshBvh::new(&mesh);
    let plain = plan_tokens(&policy, &[cloud.clone()], &[PartSurface::new(&mesh)], None, &options).unwrap().pop().unwrap();
    let (points, ()) = chunk_points(&plain[..h]);
    let a = points.iter().map(|p| bvh.closest_point(p).distance).sum::<f64>() / points.len() as f64;
    let guided = GuidedOptions {
        candidates: 6,
        surface_weight: 1e6,
        surface_guidance: false,
        stall_chunks: usize::MAX,
        // The main path alone.
        fill_restarts: 0,
        repaint_min_useful: 0.0,
        ..Default::default()
    };
    let ours = plan_tokens_guided(&policy, &[cloud], &[GuideSurface::new(&mesh, norm.scale_m, 0.1)], &options, &guided).unwrap().pop().unwrap();
    let raw = &ours.raw[..points.len().min(ours.raw.len())];
    let b = raw.iter().map(|r| r.0).sum::<f64>() / raw.len() as f64;
    eprintln!("first chunk's mean distance off the surface: plain {a:.4}, guided {b:.4} (normalised)");
    // The other terms weigh at most a few units against 1e6 × the distance.
    assert!(b <= a + 1e-6, "guided {b} vs plain {a}");
}

/// Guidance pulls the network's chunks towards the surface: with it, the network's own last
/// estimate lies closer to the part at the median than without (the same candidate, noise and
/// parts), on the mean over 4 shelves. Per part the two paths part ways after their first chunk
/// (their histories differ), and the difference is within that divergence on some parts (part 1
/// at the 15 mm bound: 5.9 mm guided, 5.6 unguided); the first chunk alone is compared in the
/// test above.
#[test]
fn guidance_brings_the_networks_points_nearer_the_surface() {
    let policy = shipped();
    let options = PlanOptions {
        ddim_steps: 10,
        ..Default::default()
    };
    let parts: Vec<_> = (0..4).map(|i| normalised_part(&policy, Category::Shelves, i)).collect();
    let mean_median = |surface_guidance: bool| {
        let guided = GuidedOptions {
            candidates: 1,
            surface_guidance,
            stall_chunks: usize::MAX,
            // The main path alone.
            fill_restarts: 0,
            repaint_min_useful: 0.0,
            ..Default::default()
        };
        let medians: Vec<f64> = parts
            .iter()
            .map(|(norm, cloud, mesh)| {
                let plan = plan_tokens_guided(&policy, &[cloud.clone()], &[GuideSurface::new(mesh, norm.scale_m, 0.1)], &options, &guided).unwrap().pop().unwrap();
                plan.report(norm.scale_m, &guided).raw_surface_median_mm
            })
            .collect();
        medians.iter().sum::<f64>() / medians.len() as f64
    };
    let (off, on) = (mean_median(false), mean_median(true));
    eprintln!("the network's surface median, mean over 4 shelves: {off:.2} mm unguided, {on:.2} mm guided");
    assert!(on < off, "guided {on} mm, unguided {off} mm");
}

/// A path cut short (it stalls after its first chunk) leaves most of the part's film thin: the
/// restarts on thin film plan more of it after the same first chunk, each restart a separator
/// token of cut poses (a new stroke) and a chunk whose poses lie on the surface or in the air
/// as the main path's do.
#[test]
fn restarts_on_thin_film_paint_what_a_short_path_left_thin() {
    let policy = shipped();
    let h = policy.config.chunk_tokens;
    let (norm, cloud, mesh) = normalised_part(&policy, Category::Windows, 5);
    let surface = GuideSurface::new(&mesh, norm.scale_m, 0.1);
    let options = PlanOptions {
        ddim_steps: 4,
        ..Default::default()
    };
    let guided = |fill_restarts: usize| GuidedOptions {
        candidates: 2,
        stall_chunks: 1,
        min_gain: 2.0,
        fill_restarts,
        fill_chunks: 1,
        // The mechanics, whatever the repair rejects of a 4-step chunk.
        fill_max_rejected: 1.0,
        // The restarts alone.
        repaint_min_useful: 0.0,
        ..Default::default()
    };
    let plan = |fill_restarts: usize| plan_tokens_guided(&policy, &[cloud.clone()], std::slice::from_ref(&surface), &options, &guided(fill_restarts)).unwrap().pop().unwrap();
    let (short, filled) = (plan(0), plan(3));
    assert_eq!(short.tokens.len(), h, "the main path stalls after its first chunk");
    assert_eq!(short.tokens[..], filled.tokens[..h], "the path before the restarts is the same");
    let report = filled.report(norm.scale_m, &guided(3));
    eprintln!("{} restarts, {} poses planned in them; {report:?}", report.fill_restarts, report.fill_planned_poses);
    assert!((1..=3).contains(&report.fill_restarts), "a one-chunk path leaves thin film worth a restart");
    assert_eq!(filled.fates[h], [PoseFate::Cut; POSES_PER_TOKEN], "a restart begins with a separator");
    assert!(filled.tokens.len() > h + report.fill_restarts);
    let bound = guided(3).max_repair_m / norm.scale_m;
    let bvh = MeshBvh::new(&mesh);
    for (t, (token, fates)) in filled.tokens.iter().zip(&filled.fates).enumerate().skip(h) {
        for (k, pose) in token.chunks(POSE_DIM).enumerate() {
            let p = Point3::new(f64::from(pose[0]), f64::from(pose[1]), f64::from(pose[2]));
            let d = bvh.closest_point(&p).distance;
            // Kept poses are on the surface or in the air, past the bound and outside the part.
            assert!(fates[k] != PoseFate::Kept || d < 1e-5 || (d > bound && !bvh.contains(&p)), "restart token {t} pose {k}: {d}");
        }
    }
}
