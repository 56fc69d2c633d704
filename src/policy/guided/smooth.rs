//! Smoothing of the guided path's strokes before the robot runs them.
//!
//! The repair moves a pose onto the surface along the normal and leaves its position along the
//! surface where the network put it, so a stroke carries the network's few millimetres of
//! tangential scatter: on the shipped shelf scene its nozzle turned by 11.5° at the median from
//! one pose to the next (the expert's by 0°), and the robot, slowed at every kink by its joint
//! limits, ran the strokes at 0.16 m/s on average instead of the programmed 0.4. The film grows
//! with the time the gun dwells, so the path painted twice the expert's film over the same length.
//!
//! Each stroke's kept poses are smoothed by a few passes of the mean of their neighbours
//! (positions and spray axes; the stroke's ends stay), and a pose that the repair put on the
//! surface is put back onto it. The move is bounded as the repair's is: a pose moves towards its
//! smoothed place by at most `max_repair_m` from its repaired place, and keeps its repaired
//! place where it would still land farther (the surface bending), where an in-air pose would
//! leave the air for a surface it did not spray, where its gun would come within the margin of
//! the part, or where a step to its neighbour would grow past the stroke break (the path would
//! split there). The spray axes are smoothed likewise, unbounded: their scatter is a fraction of
//! a degree. With the stroke spacing ([`super::spacing`]) a pose's smoothed place is also moved
//! across its stroke towards the raster's pass spacing from the pass beside it, placed before,
//! and a face's outermost pass towards half a spacing from its edge, under the same bound and
//! checks. How far poses moved is reported.

use nalgebra::{Point3, Unit, Vector3};

use super::repair::{GuidedTokens, gun_keeps_margin, pose_point_and_axis, sprays_past_the_part};
use super::spacing::{PaintedPasses, spacing_shifts};
use super::{GuideSurface, GuidedOptions};
use crate::policy::tokens::{END_PROGRESS, POSE_DIM, POSES_PER_TOKEN, PoseFate};
use crate::spray::GunBody;

/// A repaired pose on the surface lies this near it (normalised units): the token stores the
/// nearest point in `f32`.
const ON_SURFACE: f64 = 1e-5;

/// Share of the way to its neighbours' mean a pose moves in each pass.
const PASS_WEIGHT: f64 = 0.5;

/// One kept pose of a stroke: where it is in the tokens and what the repair made of it.
#[derive(Debug, Clone, Copy)]
struct StrokePose {
    token: usize,
    pose: usize,
    point: Point3<f64>,
    direction: Vector3<f64>,
    on_surface: bool,
}

/// The kept poses of `plan` grouped into the strokes the path will have: split where a pose was
/// cut and at steps longer than `step_break` (normalised), and ended at the end rule, as
/// `tokens_to_path_kept` makes them.
fn strokes(plan: &GuidedTokens, surface: &GuideSurface, step_break: f64) -> Vec<Vec<StrokePose>> {
    let mut strokes: Vec<Vec<StrokePose>> = Vec::new();
    let mut cut = true;
    for (t, (token, fates)) in plan.tokens.iter().zip(&plan.fates).enumerate() {
        for (k, fate) in fates.iter().enumerate().take(POSES_PER_TOKEN) {
            let ends = f64::from(token[k * POSE_DIM + POSE_DIM - 1]) >= END_PROGRESS;
            match fate {
                PoseFate::Cut => cut = true,
                PoseFate::LeftOut => {}
                PoseFate::Kept => {
                    let (point, direction) = pose_point_and_axis(&token[k * POSE_DIM..(k + 1) * POSE_DIM]);
                    let pose = StrokePose {
                        token: t,
                        pose: k,
                        point,
                        direction: direction.into_inner(),
                        on_surface: surface.part.bvh.closest_point(&point).distance <= ON_SURFACE,
                    };
                    let long = strokes.last().and_then(|s| s.last()).is_some_and(|p| (point - p.point).norm() > step_break);
                    if cut || long || strokes.is_empty() {
                        strokes.push(Vec::new());
                    }
                    cut = false;
                    strokes.last_mut().expect("a stroke was just opened").push(pose);
                }
            }
            if ends {
                return strokes;
            }
        }
    }
    strokes
}

/// Smooths the strokes of `plan` in place (module docs) with `passes` passes on `surface`, the
/// gun `body` checked at every moved pose; with a pass `spacing` (normalised), a pose's smoothed
/// place is also moved across its stroke towards that spacing from the passes before it, or
/// half of it from its face's edge ([`super::spacing`]). The moves of the poses that moved
/// (normalised).
#[allow(clippy::too_many_arguments)]
pub(super) fn smooth_strokes(plan: &mut GuidedTokens, surface: &GuideSurface, guided: &GuidedOptions, body: Option<&GunBody>, step_break: f64, passes: usize, spacing: Option<f64>) -> Vec<f64> {
    let standoff = guided.standoff_m / surface.scale_m;
    let max_move = guided.max_repair_m / surface.scale_m;
    let mut moves = Vec::new();
    // With no room to move (a zero bound) the strokes stay as repaired, axes included.
    if passes == 0 || max_move <= 0.0 {
        return moves;
    }
    // The passes placed so far, which the stroke spacing measures against.
    let mut painted = spacing.map(PaintedPasses::new);
    for stroke in strokes(plan, surface, step_break) {
        if stroke.len() < 3 {
            if let Some(painted) = &mut painted {
                painted.push_stroke(&stroke.iter().map(|p| (p.point, p.direction)).collect::<Vec<_>>());
            }
            continue;
        }
        let mut points: Vec<Point3<f64>> = stroke.iter().map(|p| p.point).collect();
        let mut directions: Vec<Vector3<f64>> = stroke.iter().map(|p| p.direction).collect();
        for _ in 0..passes {
            let (p0, d0) = (points.clone(), directions.clone());
            for j in 1..stroke.len() - 1 {
                let mean = Point3::from((p0[j - 1].coords + p0[j + 1].coords) * 0.5);
                points[j] = p0[j] + (mean - p0[j]) * PASS_WEIGHT;
                let axis = d0[j] + ((d0[j - 1] + d0[j + 1]) * 0.5 - d0[j]) * PASS_WEIGHT;
                directions[j] = if axis.norm() > 1e-9 { axis.normalize() } else { d0[j] };
            }
        }
        if let (Some(spacing), Some(painted)) = (spacing, &painted) {
            let shifts = spacing_shifts(&points, &directions, painted, &surface.part, spacing, max_move);
            for j in 1..stroke.len() - 1 {
                points[j] += shifts[j];
            }
        }
        // Each pose's place, or none where it keeps its repaired one.
        let mut placed: Vec<Option<(Point3<f64>, Unit<Vector3<f64>>)>> = vec![None; stroke.len()];
        for j in 1..stroke.len() - 1 {
            placed[j] = place(&stroke[j], &points[j], &directions[j], surface, guided, body, max_move, standoff);
        }
        // The path splits a stroke at a step longer than the break: a pose whose smoothed step
        // to a neighbour would be keeps its repaired place (which may lengthen its neighbours'
        // steps in turn; each pose goes back at most once).
        let at = |placed: &[Option<(Point3<f64>, Unit<Vector3<f64>>)>], j: usize| placed[j].map_or(stroke[j].point, |(p, _)| p);
        let mut reverted = true;
        while reverted {
            reverted = false;
            for j in 1..stroke.len() - 1 {
                if placed[j].is_some() && ((at(&placed, j) - at(&placed, j - 1)).norm() > step_break || (at(&placed, j + 1) - at(&placed, j)).norm() > step_break) {
                    placed[j] = None;
                    reverted = true;
                }
            }
        }
        if let Some(painted) = &mut painted {
            painted.push_stroke(&(0..stroke.len()).map(|j| (at(&placed, j), placed[j].map_or(stroke[j].direction, |(_, d)| d.into_inner()))).collect::<Vec<_>>());
        }
        for (original, place) in stroke.iter().zip(&placed) {
            let Some((point, direction)) = place else { continue };
            let token = &mut plan.tokens[original.token];
            let k = original.pose * POSE_DIM;
            for c in 0..3 {
                token[k + c] = point[c] as f32;
                token[k + 3 + c] = direction[c] as f32;
            }
            let moved = (point - original.point).norm();
            if moved > 0.0 {
                moves.push(moved);
            }
        }
    }
    moves
}

/// Where `original` goes given its smoothed `point` and `axis`: towards the point by at most
/// `max_move` (normalised), back onto the surface if it was on it, or none where it keeps its
/// repaired place (the module docs' rules).
#[allow(clippy::too_many_arguments)]
fn place(original: &StrokePose, point: &Point3<f64>, axis: &Vector3<f64>, surface: &GuideSurface, guided: &GuidedOptions, body: Option<&GunBody>, max_move: f64, standoff: f64) -> Option<(Point3<f64>, Unit<Vector3<f64>>)> {
    let direction = Unit::new_normalize(*axis);
    let step = point - original.point;
    let length = step.norm();
    // Within the bound by a margin, so that parry's f32 projection does not land just past it;
    // a projection that lands farther (the surface bends) is tried again from half as far.
    let mut reach = if length > 0.0 { (max_move * (1.0 - 1e-4) / length).min(1.0) } else { 0.0 };
    let mut placed = None;
    for _ in 0..3 {
        let toward = original.point + step * reach;
        let at = if original.on_surface { surface.part.bvh.closest_point(&toward).point } else { toward };
        if (at - original.point).norm() <= max_move {
            placed = Some(at);
            break;
        }
        reach *= 0.5;
    }
    let point = placed?;
    // An in-air pose stays in the air, past the bound and spraying past the part, as the repair
    // keeps them: not moved off its turnaround towards a face it would spray at another standoff.
    let stays = original.on_surface
        || (surface.part.bvh.closest_point(&point).distance > max_move && !surface.part.bvh.contains(&point) && sprays_past_the_part(surface, &point, &direction, standoff));
    let nozzle = point - direction.into_inner() * standoff;
    (stays && gun_keeps_margin(surface, guided, body, &nozzle, &direction)).then_some((point, direction))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;
    use crate::policy::tokens::{TOKEN_DIM, Token};

    /// A stroke along x over the plane z = 0 whose poses scatter ±3 mm across it (y), spraying
    /// straight down with the axis tilted ±2° the same way: smoothed, its turn from pose to pose
    /// falls, every pose stays on the plane, no pose moves more than the bound and the ends stay.
    #[test]
    fn a_scattered_stroke_is_straightened_on_the_surface_within_the_bound() {
        let plane = grid_plane(4.0, 4.0, 16, 16);
        let surface = GuideSurface::new(&plane, 1.0, 0.1);
        let tilt = 2f64.to_radians();
        let poses: Vec<[f32; POSE_DIM]> = (0..24)
            .map(|i| {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                [-0.5 + 0.02 * i as f32, (0.003 * s) as f32, 0.0, 0.0, (tilt.sin() * s) as f32, -tilt.cos() as f32, 0.5]
            })
            .collect();
        let mut plan = plan_of(&poses, vec![[PoseFate::Kept; POSES_PER_TOKEN]; poses.len() / POSES_PER_TOKEN]);
        let before = plan.clone();
        let turn = |plan: &GuidedTokens| {
            let points: Vec<Vector3<f64>> = plan.tokens.iter().flat_map(|t| t.chunks(POSE_DIM).map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))).collect();
            points.windows(3).map(|w| (w[1] - w[0]).angle(&(w[2] - w[1])).to_degrees()).sum::<f64>() / (points.len() - 2) as f64
        };
        let guided = GuidedOptions::default();
        let moves = smooth_strokes(&mut plan, &surface, &guided, None, 0.1, 4, None);
        assert_eq!(moves.len(), 22, "every pose but the stroke's ends moves");
        assert!(moves.iter().all(|&m| m <= guided.max_repair_m / surface.scale_m), "{moves:?}");
        let (was, is) = (turn(&before), turn(&plan));
        assert!(is < 0.25 * was, "mean turn {was:.1}° → {is:.1}°");
        for token in &plan.tokens {
            for k in 0..POSES_PER_TOKEN {
                assert!(token[k * POSE_DIM + 2].abs() < 1e-6, "on the plane");
            }
        }
        let first = |p: &GuidedTokens| p.tokens[0][..POSE_DIM].to_vec();
        let last = |p: &GuidedTokens| p.tokens[5][(POSES_PER_TOKEN - 1) * POSE_DIM..].to_vec();
        assert_eq!(first(&plan), first(&before));
        assert_eq!(last(&plan), last(&before));
    }

    /// A plan of `poses` (4 to a token, the last token padded with zeros) with `fates`.
    fn plan_of(poses: &[[f32; POSE_DIM]], fates: Vec<[PoseFate; POSES_PER_TOKEN]>) -> GuidedTokens {
        let tokens = poses
            .chunks(POSES_PER_TOKEN)
            .map(|chunk| {
                let mut token: Token = [0.0; TOKEN_DIM];
                for (k, p) in chunk.iter().enumerate() {
                    token[k * POSE_DIM..(k + 1) * POSE_DIM].copy_from_slice(p);
                }
                token
            })
            .collect();
        GuidedTokens { tokens, fates, ..Default::default() }
    }

    /// Poses zigzagging ±3 mm across x at 20 mm steps over the plane z = 0, spraying straight
    /// down, with progress from `progress(i)`.
    fn zigzag(n: usize, progress: impl Fn(usize) -> f32) -> Vec<[f32; POSE_DIM]> {
        (0..n).map(|i| [0.02 * i as f32, if i % 2 == 0 { 0.003 } else { -0.003 }, 0.0, 0.0, 0.0, -1.0, progress(i)]).collect()
    }

    /// Poses past the end rule are not in the path: they are neither smoothed nor pull the
    /// stroke's last poses towards them.
    #[test]
    fn poses_past_the_end_rule_are_left_alone() {
        let plane = grid_plane(4.0, 4.0, 16, 16);
        let surface = GuideSurface::new(&plane, 1.0, 0.1);
        let mut plan = plan_of(&zigzag(8, |i| if i == 3 { 0.995 } else { 0.5 }), vec![[PoseFate::Kept; POSES_PER_TOKEN]; 2]);
        let after_end = plan.tokens[1];
        let moves = smooth_strokes(&mut plan, &surface, &GuidedOptions::default(), None, 0.1, 4, None);
        assert_eq!(moves.len(), 2, "the interior of the 4 poses up to the end");
        assert_eq!(plan.tokens[1], after_end);
    }

    /// With a zero bound nothing may move: the strokes stay as repaired, axes included.
    #[test]
    fn a_zero_bound_leaves_the_strokes_as_repaired() {
        let plane = grid_plane(4.0, 4.0, 16, 16);
        let surface = GuideSurface::new(&plane, 1.0, 0.1);
        let mut tilted = zigzag(4, |_| 0.5);
        for (k, pose) in tilted.iter_mut().enumerate() {
            pose[4] = 0.01 * k as f32;
        }
        let mut plan = plan_of(&tilted, vec![[PoseFate::Kept; POSES_PER_TOKEN]]);
        let token = plan.tokens[0];
        let guided = GuidedOptions { max_repair_m: 0.0, ..Default::default() };
        assert!(smooth_strokes(&mut plan, &surface, &guided, None, 0.1, 4, None).is_empty());
        assert_eq!(plan.tokens[0], token);
    }

    /// A cut pose splits the stroke: each half keeps its own ends.
    #[test]
    fn a_cut_splits_the_strokes_that_are_smoothed() {
        let plane = grid_plane(4.0, 4.0, 16, 16);
        let surface = GuideSurface::new(&plane, 1.0, 0.1);
        let fates = vec![[PoseFate::Kept; POSES_PER_TOKEN], [PoseFate::Cut, PoseFate::Kept, PoseFate::Kept, PoseFate::Kept]];
        let mut plan = plan_of(&zigzag(8, |_| 0.5), fates);
        let moves = smooth_strokes(&mut plan, &surface, &GuidedOptions::default(), None, 0.1, 4, None);
        // Strokes of 4 and 3 poses: 2 + 1 interior poses.
        assert_eq!(moves.len(), 3);
    }

    /// A raster of two passes 90 mm apart (a turnaround between) over a plane, the footprint
    /// radius 67 mm: with the stroke spacing the return pass moves across towards 67 mm by the
    /// bound (15 mm, to 75 mm) and stays on the plane; without it, it stays 90 mm off.
    #[test]
    fn the_stroke_spacing_moves_a_pass_towards_the_spacing_within_the_bound() {
        let plane = grid_plane(4.0, 4.0, 32, 32);
        let surface = GuideSurface::new(&plane, 1.0, 0.1);
        let (gap, spacing) = (0.09f32, 0.067);
        let mut poses: Vec<[f32; POSE_DIM]> = (0..20).map(|i| [-0.5 + 0.04 * i as f32, 0.0, 0.0, 0.0, 0.0, -1.0, 0.5]).collect();
        poses.extend((0..20).rev().map(|i| [-0.5 + 0.04 * i as f32, gap, 0.0, 0.0, 0.0, -1.0, 0.5]));
        let fates = vec![[PoseFate::Kept; POSES_PER_TOKEN]; poses.len() / POSES_PER_TOKEN];
        let guided = GuidedOptions::default();
        // One stroke with a turnaround (spaced against itself), or two strokes split by a cut
        // pose at the turn (the second spaced against the first as placed).
        let mut cut = fates.clone();
        cut[5][0] = PoseFate::Cut;
        for fates in [fates, cut] {
            let mean_y_of_return = |spacing: Option<f64>| {
                let mut plan = plan_of(&poses, fates.clone());
                smooth_strokes(&mut plan, &surface, &guided, None, 0.1, 4, spacing);
                let all: Vec<&[f32]> = plan.tokens.iter().flat_map(|t| t.chunks(POSE_DIM)).collect();
                assert!(all.iter().all(|p| p[2].abs() < 1e-6), "on the plane");
                all[25..35].iter().map(|p| f64::from(p[1])).sum::<f64>() / 10.0
            };
            let without = mean_y_of_return(None);
            let with = mean_y_of_return(Some(spacing));
            assert!((without - f64::from(gap)).abs() < 1e-3, "{without}");
            assert!((with - (f64::from(gap) - guided.max_repair_m)).abs() < 2e-3, "{with}");
        }
    }
}
