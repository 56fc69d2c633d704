//! Stroke spacing: the smoothing moves a stroke's poses across it towards the raster's pass
//! spacing from the strokes painted before, within the repair's bound.
//!
//! The network learns from the expert's rasters, passes a footprint radius R apart (50 %
//! overlap), but its strokes wander: on the shipped container scene the distance across to the
//! pass beside a pose was 47–73 mm between the quartiles (the expert's 63–66 mm). With the gun's
//! β = 2 profile the film midway between two passes d apart is 2·(1 − (d/2R)²)^1.5 of a pass's
//! peak: 0.25 at 116 mm, 0.57 at 101 mm, so a band that a stroke 15 mm too far leaves under
//! 25 µm is back over it. A candidate's score cannot choose what every candidate gets wrong
//! alike, and nudging the network's estimate in the DDIM steps (tried, see docs/guided.md) is
//! undone by its last step. So each pose that runs beside an earlier pass (parallel to it, on
//! the same face, 0.3–1.8 spacings off) is given a smoothed place a spacing across from it, and
//! the smoothing moves it there by at most the bound, with its checks. A side with no pass
//! beside it and its face's edge within a spacing draws the pass to half a spacing from the
//! edge, where the expert's raster puts its outermost pass (halfway there where a pass beside
//! it on the other side asks for another place).

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};

use crate::policy::surface_features::PartSurface;

/// Passes nearer than this share of the spacing are taken as painting over, not beside.
const NEAREST_SHARE: f64 = 0.3;
/// Passes farther than this share of the spacing are not neighbours: the point starts a new area.
const REACH_SHARE: f64 = 1.8;
/// Two points are on the same face when their spray axes' cosine is above this.
const SAME_FACE_COS: f64 = 0.9;
/// Two points run side by side when their tangents' |cosine| is above this.
const PARALLEL_COS: f64 = 0.7;
/// Poses of the stroke itself at least this many apart along it may be neighbouring passes (a
/// turnaround brings the stroke back beside itself).
const OWN_PASS_GAP: usize = 8;
/// Passes of the [1, 2, 1] / 4 average over a stroke's shifts.
const SHIFT_SMOOTHING_PASSES: usize = 2;
/// Probes across a stroke per spacing, looking for its face's edge.
const EDGE_PROBES_PER_SPACING: usize = 8;

/// A deposit point with its spray axis and its stroke's tangent (unit vectors).
#[derive(Debug, Clone, Copy)]
struct PassPoint {
    point: Point3<f64>,
    direction: Vector3<f64>,
    tangent: Vector3<f64>,
}

/// The kept deposit points of a path so far, bucketed for neighbour queries.
#[derive(Debug)]
pub(super) struct PaintedPasses {
    cell: f64,
    cells: HashMap<[i64; 3], Vec<PassPoint>>,
}

impl PaintedPasses {
    /// An empty set for passes `spacing` apart (normalised units).
    pub(super) fn new(spacing: f64) -> Self {
        Self { cell: REACH_SHARE * spacing, cells: HashMap::new() }
    }

    fn key(&self, p: &Point3<f64>) -> [i64; 3] {
        [0, 1, 2].map(|k| (p[k] / self.cell).floor() as i64)
    }

    /// Adds a stroke's consecutive kept points with their spray axes; their tangents are
    /// taken from their neighbours. A single point has no tangent and is not added.
    pub(super) fn push_stroke(&mut self, stroke: &[(Point3<f64>, Vector3<f64>)]) {
        let points: Vec<Point3<f64>> = stroke.iter().map(|p| p.0).collect();
        for (j, (point, direction)) in stroke.iter().enumerate() {
            let Some(tangent) = tangent_at(&points, j) else { continue };
            let key = self.key(point);
            self.cells.entry(key).or_default().push(PassPoint { point: *point, direction: *direction, tangent });
        }
    }

    /// Every painted point within one cell of `p`'s.
    fn for_each_near(&self, p: &Point3<f64>, mut f: impl FnMut(&PassPoint)) {
        let [x, y, z] = self.key(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(points) = self.cells.get(&[x + dx, y + dy, z + dz]) {
                        points.iter().for_each(&mut f);
                    }
                }
            }
        }
    }
}

/// The offset from `other` to `p` across `p`'s stroke, within the plane across the spray axis
/// (the surface's tangent plane where the gun sprays straight at it; `p.tangent` lies in it),
/// when `other` is a pass beside it.
fn lateral_offset(p: &PassPoint, other: &PassPoint, spacing: f64) -> Option<Vector3<f64>> {
    if p.direction.dot(&other.direction) < SAME_FACE_COS || p.tangent.dot(&other.tangent).abs() < PARALLEL_COS {
        return None;
    }
    let v = p.point - other.point;
    let across = v - p.tangent * v.dot(&p.tangent) - p.direction * v.dot(&p.direction);
    let d = across.norm();
    // Mostly across the stroke, not ahead of or behind the point along it.
    (d >= NEAREST_SHARE * spacing && d <= REACH_SHARE * spacing && d >= 0.5 * v.norm()).then_some(across)
}

/// The unit tangent at pose `j` of consecutive `points` (central difference; one-sided at the
/// ends); none where the neighbours coincide.
fn tangent_at(points: &[Point3<f64>], j: usize) -> Option<Vector3<f64>> {
    (points[(j + 1).min(points.len() - 1)] - points[j.saturating_sub(1)]).try_normalize(1e-12)
}

/// How far the face under `p` reaches from it towards `side` (unit, across the stroke in the
/// plane across the spray axis), when its edge is within `limit`, with the direction along the
/// face it set out in. It walks the surface from `p`'s nearest point in steps of `spacing` /
/// [`EDGE_PROBES_PER_SPACING`], `side` taken into the plane of the face under each step (a
/// tilted gun's is not in it, and a curved face turns): the edge is where a step's nearest
/// surface point is farther than half a step (past a rim) or on a face turned by more than
/// the same-face angle from the last (a crease, convex or concave). The nearest point of that
/// step is on the edge, which gives its place. None where `p` is not on the surface or the
/// face reaches past `limit`.
fn face_reach(surface: &PartSurface, p: &PassPoint, side: &Vector3<f64>, spacing: f64, limit: f64) -> Option<(f64, Vector3<f64>)> {
    let step = spacing / EDGE_PROBES_PER_SPACING as f64;
    let under = surface.bvh.closest_point(&p.point);
    if under.distance > 0.5 * step {
        return None;
    }
    let in_plane = |normal: &Vector3<f64>| (side - normal * normal.dot(side)).try_normalize(1e-6);
    let (mut at, mut normal) = (under.point, surface.normals[under.face].into_inner());
    let first = in_plane(&normal)?;
    // An edge at the limit counts: parry's f32 projections round the steps' sum either way.
    let limit = limit + 1e-3 * step;
    let mut walked = 0.0;
    while walked <= limit {
        let along = in_plane(&normal)?;
        let near = surface.bvh.closest_point(&(at + along * step));
        let next_normal = surface.normals[near.face].into_inner();
        let advance = (near.point - at).dot(&along).clamp(0.0, step);
        if near.distance > 0.5 * step || next_normal.dot(&normal) < SAME_FACE_COS {
            let edge = walked + advance;
            return (edge <= limit).then_some((edge, first));
        }
        // A step that makes no headway is at a rim whose nearest point stays put.
        if advance <= 1e-3 * step {
            return Some((walked, first));
        }
        walked += advance;
        (at, normal) = (near.point, next_normal);
    }
    None
}

/// How far each pose of a stroke (`points`, spray axes `directions`) would move across it to lie
/// `spacing` (normalised) from the nearest pass beside it, at most `max_shift`: of `painted`, or
/// of the stroke itself at least [`OWN_PASS_GAP`] poses back, where those poses would be after
/// their own shifts (a stroke with several turnarounds spaces each pass from the one before as
/// it will be). A side of the stroke with no pass beside it and the edge of its face on
/// `surface` between half a spacing and a spacing away draws it to half a spacing from the
/// edge, where the expert's raster puts its outermost pass (a face narrower than that on both
/// sides: to its middle); else the band along the edge is left with the thin flank of one pass.
/// Where a pass beside it on the other side asks for another place, it goes halfway between
/// the two. At a turnaround the stroke's own legs are not beside it (not parallel), so its apex
/// is drawn towards the face's edge ahead in the same way. Zero where neither applies. The
/// shifts are then averaged with their neighbours' so that the stroke stays smooth where its
/// neighbour changes.
pub(super) fn spacing_shifts(points: &[Point3<f64>], directions: &[Vector3<f64>], painted: &PaintedPasses, surface: &PartSurface, spacing: f64, max_shift: f64) -> Vec<Vector3<f64>> {
    let n = points.len();
    let passes: Vec<Option<PassPoint>> = (0..n)
        .map(|j| {
            let direction = directions[j].try_normalize(1e-12)?;
            // The tangent within the plane across the spray axis, where the offsets are measured.
            let along = tangent_at(points, j)?;
            let tangent = (along - direction * along.dot(&direction)).try_normalize(1e-9)?;
            Some(PassPoint { point: points[j], direction, tangent })
        })
        .collect();
    let mut shifts: Vec<Vector3<f64>> = vec![Vector3::zeros(); n];
    for j in 0..n {
        let Some(p) = passes[j] else { continue };
        // Across the stroke, in the plane across the spray axis.
        let Some(side) = p.direction.cross(&p.tangent).try_normalize(1e-9) else { continue };
        let mut nearest: Option<Vector3<f64>> = None;
        // Whether a pass lies beside it on the side `side` points to, and on the other.
        let mut beside = [false; 2];
        let mut consider = |other: &PassPoint| {
            if let Some(across) = lateral_offset(&p, other, spacing) {
                beside[usize::from(across.dot(&side) > 0.0)] = true;
                if nearest.is_none_or(|b| across.norm() < b.norm()) {
                    nearest = Some(across);
                }
            }
        };
        painted.for_each_near(&p.point, &mut consider);
        for (i, own) in passes.iter().enumerate().take(j.saturating_sub(OWN_PASS_GAP - 1)) {
            if let Some(own) = own {
                consider(&PassPoint { point: own.point + shifts[i], ..*own });
            }
        }
        let to_pass = nearest.map(|across| across * ((spacing - across.norm()) / across.norm()));
        // The face's edge on each side with no pass beside it, within a spacing.
        let reach = |sign: f64, free: bool| if free { face_reach(surface, &p, &(side * sign), spacing, spacing) } else { None };
        let to_edge = match (reach(1.0, !beside[0]), reach(-1.0, !beside[1])) {
            (Some((a, toward)), Some((b, _))) => Some(toward * (0.5 * (a - b))),
            (Some((a, toward)), None) | (None, Some((a, toward))) if a > 0.5 * spacing => Some(toward * (a - 0.5 * spacing)),
            _ => None,
        };
        // Two places asked for (the pass on one side, the edge on the other): halfway between.
        let shift = match (to_pass, to_edge) {
            (Some(a), Some(b)) => (a + b) * 0.5,
            (a, b) => a.or(b).unwrap_or_else(Vector3::zeros),
        };
        shifts[j] = if shift.norm() > max_shift { shift * (max_shift / shift.norm()) } else { shift };
    }
    for _ in 0..SHIFT_SMOOTHING_PASSES {
        let s0 = shifts.clone();
        for j in 1..n.saturating_sub(1) {
            shifts[j] = (s0[j - 1] + s0[j] * 2.0 + s0[j + 1]) * 0.25;
        }
    }
    shifts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;

    /// A plane wider than every test's passes: no edge within reach.
    fn open_plane() -> PartSurface {
        PartSurface::new(&grid_plane(10.0, 10.0, 4, 4))
    }

    fn pass(y: f64, x0: f64, n: usize) -> Vec<(Point3<f64>, Vector3<f64>)> {
        (0..n).map(|i| (Point3::new(x0 + 0.05 * i as f64, y, 0.0), -Vector3::z())).collect()
    }

    /// A point beside a parallel pass on the same face is measured across the stroke only; one
    /// ahead of it along the stroke, on another face, or on a crossing pass is not a neighbour.
    #[test]
    fn lateral_offset_is_across_parallel_passes_of_the_same_face() {
        let spacing = 0.1;
        let mut painted = PaintedPasses::new(spacing);
        painted.push_stroke(&pass(0.0, 0.0, 20));
        let p = PassPoint { point: Point3::new(0.52, 0.15, 0.003), direction: -Vector3::z(), tangent: -Vector3::x() };
        let mut offsets = Vec::new();
        painted.for_each_near(&p.point, |o| offsets.extend(lateral_offset(&p, o, spacing)));
        assert!(!offsets.is_empty());
        for o in &offsets {
            assert!((o - Vector3::new(0.0, 0.15, 0.0)).norm() < 1e-12, "{o:?}");
        }
        let other_face = PassPoint { direction: Vector3::x(), ..p };
        let crossing = PassPoint { tangent: Vector3::y(), ..p };
        let ahead = PassPoint { point: Point3::new(1.2, 0.05, 0.0), tangent: Vector3::x(), ..p };
        for q in [other_face, crossing, ahead] {
            let mut any = false;
            painted.for_each_near(&q.point, |o| any |= lateral_offset(&q, o, spacing).is_some());
            assert!(!any, "{q:?}");
        }
    }

    /// A pass 0.13 beside a painted one moves 0.03 towards it for a spacing of 0.1, one 0.07
    /// beside moves 0.03 away; a pass with nothing beside it, or the first poses of a stroke
    /// coming back beside itself within fewer than 8 poses, does not move.
    #[test]
    fn shifts_bring_a_pass_to_the_spacing_from_the_one_beside_it() {
        let (spacing, plane) = (0.1, open_plane());
        let mut painted = PaintedPasses::new(spacing);
        painted.push_stroke(&pass(0.0, 0.0, 30));
        for (y, expected) in [(0.13, -0.03), (0.07, 0.03), (0.5, 0.0)] {
            let stroke = pass(y, 0.3, 12);
            let (points, directions): (Vec<_>, Vec<_>) = stroke.into_iter().unzip();
            for shift in spacing_shifts(&points, &directions, &painted, &plane, spacing, 1.0) {
                assert!((shift - Vector3::new(0.0, expected, 0.0)).norm() < 1e-9, "{y}: {shift:?}");
            }
        }
        // Out 4 poses and back 0.13 beside: the return's poses are within 8 of their outward
        // twins only near the turn.
        let mut points: Vec<Point3<f64>> = (0..10).map(|i| Point3::new(0.05 * i as f64, 2.0, 0.0)).collect();
        points.extend((0..10).rev().map(|i| Point3::new(0.05 * i as f64, 2.13, 0.0)));
        let directions = vec![-Vector3::z(); points.len()];
        let shifts = spacing_shifts(&points, &directions, &PaintedPasses::new(spacing), &plane, spacing, 1.0);
        assert!(shifts[..10].iter().all(|s| s.norm() < 1e-12), "the outward pass has nothing before it");
        assert!(shifts[16..19].iter().all(|s| (s.y + 0.03).abs() < 1e-9), "{:?}", &shifts[16..19]);
    }

    /// A stroke along x on a strip 1 wide in y (edges at y = ±0.5), spacing 0.1: 0.1 from an
    /// edge with nothing between, it moves to 0.05 from it; 0.08 from it with a pass 0.1 to its
    /// other side, it moves the 0.03 to 0.05 from it too; on a strip 0.08 wide it moves to the
    /// middle; in the open, or with passes beside it on both sides, the edge does not move it;
    /// a gun tilted across the stroke is moved along the face.
    #[test]
    fn a_pass_near_an_edge_moves_to_half_a_spacing_from_it() {
        let spacing = 0.1;
        let strip = PartSurface::new(&grid_plane(4.0, 1.0, 40, 40));
        let shift_of = |surface: &PartSurface, y: f64, painted: &PaintedPasses| {
            let (points, directions): (Vec<_>, Vec<_>) = pass(y, -0.3, 12).into_iter().unzip();
            spacing_shifts(&points, &directions, painted, surface, spacing, 1.0)
        };
        let expect = |shifts: Vec<Vector3<f64>>, dy: f64, what: &str| {
            for s in shifts {
                assert!((s - Vector3::new(0.0, dy, 0.0)).norm() < 2e-3, "{what}: {s:?} against {dy}");
            }
        };
        let none = PaintedPasses::new(spacing);
        expect(shift_of(&strip, 0.4, &none), 0.05, "0.1 from the edge");
        // A gun tilted 45° across the stroke: measured and moved along the face.
        let (points, _): (Vec<_>, Vec<_>) = pass(0.4, -0.3, 12).into_iter().unzip();
        let tilted = vec![Vector3::new(0.0, 1.0, -1.0).normalize(); points.len()];
        expect(spacing_shifts(&points, &tilted, &none, &strip, spacing, 1.0), 0.05, "a tilted gun 0.1 from the edge");
        expect(shift_of(&strip, -0.4, &none), -0.05, "0.1 from the other edge");
        expect(shift_of(&strip, 0.0, &none), 0.0, "in the middle of the strip");
        let mut inner = PaintedPasses::new(spacing);
        inner.push_stroke(&pass(0.32, -0.5, 30));
        expect(shift_of(&strip, 0.42, &inner), 0.015, "a pass 0.1 inside (no move), the edge 0.08 outside (0.03)");
        let mut near = PaintedPasses::new(spacing);
        near.push_stroke(&pass(0.34, -0.5, 30));
        expect(shift_of(&strip, 0.42, &near), 0.025, "a pass 0.08 inside (0.02 out), the edge 0.08 outside (0.03)");
        let narrow = PartSurface::new(&grid_plane(4.0, 0.08, 40, 8));
        expect(shift_of(&narrow, 0.02, &none), -0.02, "a strip 0.08 wide");
        let mut both = PaintedPasses::new(spacing);
        both.push_stroke(&pass(0.48, -0.5, 30));
        both.push_stroke(&pass(0.28, -0.5, 30));
        expect(shift_of(&strip, 0.38, &both), 0.0, "passes on both sides, 0.1 off each, the edge 0.12 off");
        let mut edge_side = PaintedPasses::new(spacing);
        edge_side.push_stroke(&pass(0.5, -0.5, 30));
        edge_side.push_stroke(&pass(0.3, -0.5, 30));
        expect(shift_of(&strip, 0.4, &edge_side), 0.0, "a pass on the edge's side: the edge does not count");
    }

    /// On a solid box's top face (edges at y = 0 and 1, the side faces meeting it at a right
    /// angle), a pass 0.1 from the edge moves to 0.05 from it: the edge is measured along the
    /// face to where the side turns away, whichever face the nearest point past it is on.
    #[test]
    fn the_edge_of_a_solid_face_is_found_where_the_side_turns_away() {
        use crate::dataset::CellGrid;
        let spacing = 0.1;
        let block = PartSurface::new(&CellGrid::from_boxes(&[(Point3::new(-2.0, 0.0, 0.0), Point3::new(2.0, 1.0, 0.2))], &[]).to_mesh(0.05));
        let (points, directions): (Vec<_>, Vec<_>) = (0..12).map(|i| (Point3::new(-0.3 + 0.05 * i as f64, 0.9, 0.2), -Vector3::z())).unzip();
        for s in spacing_shifts(&points, &directions, &PaintedPasses::new(spacing), &block, spacing, 1.0) {
            assert!((s - Vector3::new(0.0, 0.05, 0.0)).norm() < 2e-3, "{s:?}");
        }
        let p = PassPoint { point: points[5], direction: -Vector3::z(), tangent: Vector3::x() };
        let (edge, toward) = face_reach(&block, &p, &Vector3::y(), spacing, spacing).expect("the edge 0.1 off");
        assert!((edge - 0.1).abs() < 1e-5 && (toward - Vector3::y()).norm() < 1e-9, "{edge} {toward:?}");
        assert!(face_reach(&block, &p, &-Vector3::y(), spacing, spacing).is_none(), "the far edge is 0.9 off");
    }
}
