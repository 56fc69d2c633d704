//! A bounding-volume hierarchy over a mesh's faces in `f64`, each node with a bounding sphere
//! and a cone bounding its faces' normals: the faces a cone from a point (or the union of cones
//! from a segment of apexes) can reach, with whole clusters skipped when they lie outside the
//! cone or beyond its range, or, on request, when every face in them turns its back to every
//! apex.

use nalgebra::{Point3, Unit, Vector3};

use super::TriMesh;

/// Faces per leaf.
const LEAF_FACES: usize = 8;

/// Slack of the conservative node tests, m: a node is skipped only when it is farther than this
/// from the cone (rounding in the bounds can never drop a face).
const SLACK_M: f64 = 1e-6;

#[derive(Debug, Clone)]
struct Node {
    centre: Point3<f64>,
    radius: f64,
    /// Mean normal of the node's faces; zero when their normals span 90° or more.
    normal_axis: Vector3<f64>,
    /// Cosine and sine of the normal cone's half-angle.
    normal_cos: f64,
    normal_sin: f64,
    /// Leaf: `order[start..start + count]`; inner node: children `start` and `start + 1`.
    start: u32,
    count: u32,
}

/// A cone from `apex` along `axis` with half-angle `half_angle_rad`, cut at `range_m` from the
/// apex; or the union of such cones whose apexes lie on a segment across the axis (a sweep's
/// nozzle travel, [`Self::with_apex_segment`]).
#[derive(Debug, Clone, Copy)]
pub struct RangeCone {
    /// The apex (the segment's start).
    pub apex: Point3<f64>,
    /// The apexes run from `apex` to `apex + apex_span`, perpendicular to the axis (zero: one
    /// apex), m.
    pub apex_span: Vector3<f64>,
    /// The axis.
    pub axis: Unit<Vector3<f64>>,
    /// Cosine of the half-angle.
    pub cos_half: f64,
    /// Sine of the half-angle.
    pub sin_half: f64,
    /// Range from the apex, m.
    pub range_m: f64,
    /// Balls this much outside the cone or beyond its range still count as touching it, m.
    pub slack_m: f64,
    /// The apex may lie anywhere within this distance of `apex` (or of the apex segment): a
    /// union of cones, one per nozzle position of a sweep, m. A leaf is skipped as turned away
    /// only if it turns its back to every such apex.
    pub apex_radius_m: f64,
}

impl RangeCone {
    /// The cone of half-angle `half_angle_rad` (below π/2) and range `range_m`.
    pub fn new(apex: Point3<f64>, axis: Unit<Vector3<f64>>, half_angle_rad: f64, range_m: f64) -> Self {
        Self {
            apex,
            apex_span: Vector3::zeros(),
            axis,
            cos_half: half_angle_rad.cos(),
            sin_half: half_angle_rad.sin(),
            range_m,
            slack_m: SLACK_M,
            apex_radius_m: 0.0,
        }
    }

    /// The union of this cone's copies whose apexes lie within `radius_m` of its apex (or apex
    /// segment): the cone dilated by that much (a point of a copy is within `radius_m` of the
    /// cone itself), on top of the slack.
    pub fn with_apex_radius(self, radius_m: f64) -> Self {
        Self {
            slack_m: self.slack_m + radius_m,
            apex_radius_m: radius_m,
            ..self
        }
    }

    /// The union of this cone's copies whose apexes lie on the segment from its apex to `end`,
    /// whose part along the axis is dropped (fold it into [`Self::with_apex_radius`]). A
    /// sweep's cones along a straight travel fill this much less than one cone dilated by half
    /// the travel, and the union stays convex (a segment plus a convex cone), so sight lines
    /// between its points stay in it.
    pub fn with_apex_segment(self, end: Point3<f64>) -> Self {
        let span = end - self.apex;
        Self {
            apex_span: span - self.axis.into_inner() * span.dot(&self.axis),
            ..self
        }
    }

    /// The apex nearest to `point`: the nearest point of the apex segment, which, the segment
    /// being across the axis, is also the nearest sideways; the union's cone nearest to a ball
    /// (at any depth) is that apex's.
    pub fn nearest_apex(&self, point: &Point3<f64>) -> Point3<f64> {
        let len2 = self.apex_span.norm_squared();
        if len2 == 0.0 {
            return self.apex;
        }
        let t = ((point - self.apex).dot(&self.apex_span) / len2).clamp(0.0, 1.0);
        self.apex + self.apex_span * t
    }

    /// A ball holding every apex: the segment's midpoint and its half-length plus the apex
    /// radius, m.
    pub fn apex_ball(&self) -> (Point3<f64>, f64) {
        (self.apex + self.apex_span * 0.5, 0.5 * self.apex_span.norm() + self.apex_radius_m)
    }

    /// The same cone, counting balls within `slack_m` of it as touching (at least the
    /// rounding slack), on top of any apex radius.
    pub fn with_slack(self, slack_m: f64) -> Self {
        Self {
            slack_m: slack_m.max(SLACK_M) + self.apex_radius_m,
            ..self
        }
    }

    /// Whether the ball of `centre` and `radius` may reach into the cone (conservative: it
    /// may say yes for a ball just outside).
    pub fn may_touch_ball(&self, centre: &Point3<f64>, radius: f64) -> bool {
        let (v, dist) = self.from_nearest_apex(centre);
        self.may_touch(&v, dist, radius)
    }

    /// `None` when the ball of `centre` and `radius` cannot reach into the cone
    /// ([`Self::may_touch_ball`]); otherwise whether it lies wholly inside the cone of the
    /// nearest apex, slack aside, and so inside the union (conservative: it may say no for a
    /// ball just inside).
    pub fn touches_or_holds_ball(&self, centre: &Point3<f64>, radius: f64) -> Option<bool> {
        let (v, dist) = self.from_nearest_apex(centre);
        self.may_touch(&v, dist, radius).then(|| self.holds(&v, dist, radius))
    }

    /// The offset of `centre` from the nearest apex, and its length: the distance to a cone
    /// grows with the distance sideways from its apex at a given depth, so the union's nearest
    /// cone to a ball is the nearest apex's.
    fn from_nearest_apex(&self, centre: &Point3<f64>) -> (Vector3<f64>, f64) {
        let v = centre - self.nearest_apex(centre);
        let dist = v.norm();
        (v, dist)
    }

    /// [`Self::may_touch_ball`] for a ball at `v` (length `dist`) from the nearest apex.
    fn may_touch(&self, v: &Vector3<f64>, dist: f64, radius: f64) -> bool {
        let radius = radius + self.slack_m;
        if dist <= radius {
            return true;
        }
        if dist - radius > self.range_m {
            return false;
        }
        // The ball subtends an angle β around v; it meets the cone when the angle between v and
        // the axis is at most α + β.
        let sin_beta = radius / dist;
        let cos_beta = (1.0 - sin_beta * sin_beta).sqrt();
        let cos_limit = self.cos_half * cos_beta - self.sin_half * sin_beta;
        v.dot(&self.axis) >= cos_limit * dist
    }

    /// Whether a ball at `v` (length `dist`) from the nearest apex lies wholly inside that
    /// apex's cone, slack aside.
    fn holds(&self, v: &Vector3<f64>, dist: f64, radius: f64) -> bool {
        if dist <= radius || dist + radius > self.range_m {
            return false;
        }
        // The ball subtends β around v; it is inside when the angle between v and the axis is
        // at most α − β.
        let sin_beta = radius / dist;
        if sin_beta >= self.sin_half {
            return false;
        }
        let cos_beta = (1.0 - sin_beta * sin_beta).sqrt();
        let cos_limit = self.cos_half * cos_beta + self.sin_half * sin_beta;
        v.dot(&self.axis) >= cos_limit * dist * (1.0 + 1e-12)
    }
}

/// The hierarchy (fewer than 2³¹ nodes).
pub struct FaceTree {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

impl FaceTree {
    /// Builds the tree over `mesh`'s faces with their unit `normals`.
    pub fn new(mesh: &TriMesh, normals: &[Unit<Vector3<f64>>]) -> Self {
        let centroids = mesh.face_centroids();
        let mut order: Vec<u32> = (0..mesh.num_faces() as u32).collect();
        let mut tree = Self {
            nodes: Vec::new(),
            order: Vec::new(),
        };
        if !order.is_empty() {
            tree.nodes.push(leaf_node(mesh, normals, &order, 0));
            tree.split(0, mesh, normals, &centroids, &mut order, 0);
        }
        tree.order = order;
        // The cone query marks nodes with the top bit of their index.
        assert!(tree.nodes.len() < 1 << 31, "a face tree of {} nodes", tree.nodes.len());
        tree
    }

    /// Splits node `index` (covering `order[offset..offset + count]`) at the median of its
    /// centroids along their widest axis, recursively.
    fn split(
        &mut self,
        index: usize,
        mesh: &TriMesh,
        normals: &[Unit<Vector3<f64>>],
        centroids: &[Point3<f64>],
        order: &mut [u32],
        offset: usize,
    ) {
        let count = self.nodes[index].count as usize;
        if count <= LEAF_FACES {
            return;
        }
        let faces = &mut order[offset..offset + count];
        let (lo, hi) = faces.iter().fold(
            (Point3::from(Vector3::repeat(f64::MAX)), Point3::from(Vector3::repeat(f64::MIN))),
            |(lo, hi), &f| (lo.inf(&centroids[f as usize]), hi.sup(&centroids[f as usize])),
        );
        let axis = (hi - lo).imax();
        let half = count / 2;
        faces.select_nth_unstable_by(half, |a, b| {
            centroids[*a as usize][axis].total_cmp(&centroids[*b as usize][axis])
        });
        let first = self.nodes.len();
        self.nodes.push(leaf_node(mesh, normals, &faces[..half], offset));
        self.nodes.push(leaf_node(mesh, normals, &faces[half..], offset + half));
        self.nodes[index].start = first as u32;
        self.nodes[index].count = 0;
        self.split(first, mesh, normals, centroids, order, offset);
        self.split(first + 1, mesh, normals, centroids, order, offset + half);
    }

    /// The faces in the tree's order (leaf by leaf): the order of the slots
    /// [`Self::for_each_face_in_cone`] reports.
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// Calls `f(slot, inside)` once for every face of every leaf that may reach into `cone`,
    /// `slot` being the face's position in [`Self::order`] (faces of a leaf are neighbours
    /// there) and `inside` whether the whole leaf lies in the cone (then so does the face);
    /// with `front_only`, leaves whose faces all turn their back to every apex (normal · (apex
    /// − x) ≤ 0 over the whole leaf, for every apex in [`RangeCone::apex_ball`]) are skipped too.
    /// `stack` is scratch space.
    pub fn for_each_face_in_cone(
        &self,
        cone: &RangeCone,
        front_only: bool,
        stack: &mut Vec<u32>,
        mut f: impl FnMut(usize, bool),
    ) {
        // A node inside the cone is marked on the stack, so that its subtree is not tested
        // against the cone again.
        const INSIDE: u32 = 1 << 31;
        let (apex_centre, apex_radius) = cone.apex_ball();
        stack.clear();
        if !self.nodes.is_empty() {
            stack.push(0);
        }
        while let Some(entry) = stack.pop() {
            let node = &self.nodes[(entry & !INSIDE) as usize];
            let mut inside = entry & INSIDE != 0;
            if !inside {
                match cone.touches_or_holds_ball(&node.centre, node.radius) {
                    None => continue,
                    Some(holds) => inside = holds,
                }
            }
            if front_only && turns_its_back(node, &apex_centre, apex_radius) {
                continue;
            }
            if node.count == 0 {
                let mark = if inside { INSIDE } else { 0 };
                stack.push(node.start | mark);
                stack.push((node.start + 1) | mark);
            } else {
                for slot in node.start as usize..(node.start + node.count) as usize {
                    f(slot, inside);
                }
            }
        }
    }
}

/// Whether every face of `node` turns its back, over the whole node's ball, to every point
/// within `apex_radius` of `apex`.
fn turns_its_back(node: &Node, apex: &Point3<f64>, apex_radius: f64) -> bool {
    if node.normal_cos <= 0.0 {
        return false;
    }
    let w = apex - node.centre;
    let dist = w.norm();
    // Directions from the node's ball to the apex's ball lie within β of w, sin β = (r + ρ) / d.
    let radius = node.radius + apex_radius + SLACK_M;
    if dist <= radius {
        return false;
    }
    // The directions from the ball to the apex lie within β of w; the normals within θ of the
    // axis; all back-facing when the angle between axis and w is at least 90° + θ + β.
    let sin_beta = radius / dist;
    let cos_beta = (1.0 - sin_beta * sin_beta).sqrt();
    // cos(θ + β) > 0 keeps θ + β below 90°.
    let cos_sum = node.normal_cos * cos_beta - node.normal_sin * sin_beta;
    if cos_sum <= 0.0 {
        return false;
    }
    let sin_sum = node.normal_sin * cos_beta + node.normal_cos * sin_beta;
    node.normal_axis.dot(&w) <= -(sin_sum + 1e-9) * dist
}

/// A node over `faces` (a leaf until split) starting at `offset` in the tree's order.
fn leaf_node(mesh: &TriMesh, normals: &[Unit<Vector3<f64>>], faces: &[u32], offset: usize) -> Node {
    let (lo, hi) = faces.iter().flat_map(|&f| mesh.triangle(f as usize)).fold(
        (Point3::from(Vector3::repeat(f64::MAX)), Point3::from(Vector3::repeat(f64::MIN))),
        |(lo, hi), v| (lo.inf(&v), hi.sup(&v)),
    );
    let centre = nalgebra::center(&lo, &hi);
    let radius = faces
        .iter()
        .flat_map(|&f| mesh.triangle(f as usize))
        .map(|v| (v - centre).norm())
        .fold(0.0, f64::max);
    let sum: Vector3<f64> = faces.iter().map(|&f| normals[f as usize].into_inner()).sum();
    let (normal_axis, normal_cos) = match Unit::try_new(sum, 1e-12) {
        Some(axis) => {
            let cos = faces
                .iter()
                .map(|&f| normals[f as usize].dot(&axis))
                .fold(1.0, f64::min);
            // A little looser than measured, so rounding never tightens the cone.
            (axis.into_inner(), cos - 1e-9)
        }
        None => (Vector3::zeros(), -1.0),
    };
    Node {
        centre,
        radius,
        normal_axis,
        normal_cos,
        normal_sin: (1.0 - normal_cos * normal_cos).max(0.0).sqrt(),
        start: offset as u32,
        count: faces.len() as u32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A closed unit box centred on the origin, edges at most `edge_m`, normals outwards.
    fn closed_box(edge_m: f64) -> TriMesh {
        let (lo, hi) = (Point3::new(-0.5, -0.5, -0.5), Point3::new(0.5, 0.5, 0.5));
        crate::dataset::cell_grid::CellGrid::from_boxes(&[(lo, hi)], &[]).to_mesh(edge_m)
    }

    /// Whether `x` lies in the cone from `apex` along `axis` with half-angle cosine `cos_half`,
    /// within `range` of the apex.
    fn in_cone(x: &Point3<f64>, apex: &Point3<f64>, axis: &Unit<Vector3<f64>>, cos_half: f64, range: f64) -> bool {
        let w = x - apex;
        let d = w.norm();
        d <= range && w.dot(axis) >= cos_half * d
    }

    #[test]
    fn the_cone_query_finds_every_face_whose_centroid_is_in_the_cone() {
        let mesh = closed_box(0.09);
        let normals = mesh.face_normals();
        let centroids = mesh.face_centroids();
        let tree = FaceTree::new(&mesh, &normals);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut stack = Vec::new();
        let mut inside_total = 0;
        for _ in 0..200 {
            let apex = Point3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
            let axis = Unit::new_normalize(Point3::origin() - apex + Vector3::new(rng.random_range(-0.5..0.5), 0.2, -0.1));
            let cone = RangeCone::new(apex, axis, rng.random_range(0.05..0.6), rng.random_range(0.5..3.0));
            for front_only in [false, true] {
                let mut found = vec![0u32; mesh.num_faces()];
                let mut inside = vec![false; mesh.num_faces()];
                tree.for_each_face_in_cone(&cone, front_only, &mut stack, |slot, whole_leaf_inside| {
                    let f = tree.order()[slot] as usize;
                    found[f] += 1;
                    inside[f] = whole_leaf_inside;
                });
                let in_this_cone = |x: &Point3<f64>| in_cone(x, &apex, &axis, cone.cos_half, cone.range_m);
                inside_total += inside.iter().filter(|&&x| x).count();
                for (f, corners) in (0..mesh.num_faces()).map(|f| (f, mesh.triangle(f))) {
                    if inside[f] {
                        assert!(corners.iter().all(in_this_cone), "face {f} reported inside is not");
                    }
                }
                for (f, c) in centroids.iter().enumerate() {
                    assert!(found[f] <= 1, "face {f} reported twice");
                    let centroid_inside = in_this_cone(c);
                    let front = normals[f].dot(&(apex - c)) > 0.0;
                    if centroid_inside && (front || !front_only) {
                        assert_eq!(found[f], 1, "face {f} in the cone was not reported");
                    }
                }
            }
        }
        assert!(inside_total > 0, "some leaves lie wholly inside the cones");
    }

    #[test]
    fn a_segment_of_apexes_finds_every_face_of_each_cone_and_fewer_than_one_dilated_cone() {
        let mesh = closed_box(0.05);
        let normals = mesh.face_normals();
        let centroids = mesh.face_centroids();
        let tree = FaceTree::new(&mesh, &normals);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut stack = Vec::new();
        let (mut segment_total, mut dilated_total) = (0, 0);
        for _ in 0..100 {
            let start = Point3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5), rng.random_range(0.8..1.5));
            let axis = Unit::new_normalize(Point3::origin() - start + Vector3::new(rng.random_range(-0.3..0.3), 0.1, 0.0));
            // A travel across the axis, with a part along it that the segment drops.
            let across = axis.cross(&Vector3::new(rng.random_range(-1.0..1.0), 1.0, 0.3)).normalize() * rng.random_range(0.05..0.5);
            let end = start + across + axis.into_inner() * 0.02;
            let (half_angle, range) = (rng.random_range(0.1..0.5), rng.random_range(1.0..3.0));
            let cone = RangeCone::new(start, axis, half_angle, range)
                .with_apex_segment(end)
                .with_apex_radius(0.02);
            assert!(cone.apex_span.dot(&axis).abs() < 1e-12, "the span is across the axis");
            let dilated = RangeCone::new(start + across * 0.5, axis, half_angle, range).with_apex_radius(0.5 * across.norm() + 0.02);
            for front_only in [false, true] {
                let mut found = vec![false; mesh.num_faces()];
                tree.for_each_face_in_cone(&cone, front_only, &mut stack, |slot, _| found[tree.order()[slot] as usize] = true);
                // Every face whose centroid is in the cone of an apex along the travel (the
                // axial part included) is found.
                for k in 0..=8 {
                    let apex = start + (end - start) * (k as f64 / 8.0);
                    for (f, c) in centroids.iter().enumerate() {
                        let inside = in_cone(c, &apex, &axis, half_angle.cos(), range);
                        let front = normals[f].dot(&(apex - c)) > 0.0;
                        if inside && (front || !front_only) {
                            assert!(found[f], "face {f} in the cone from apex {k} was not reported");
                        }
                    }
                }
                segment_total += found.iter().filter(|&&x| x).count();
                tree.for_each_face_in_cone(&dilated, front_only, &mut stack, |_, _| dilated_total += 1);
            }
        }
        assert!(
            segment_total < dilated_total,
            "the segment's union ({segment_total} faces) is tighter than the dilated cone ({dilated_total})"
        );
    }

    #[test]
    fn back_facing_leaves_are_skipped() {
        let plane = grid_plane(1.0, 1.0, 40, 40);
        let normals = plane.face_normals();
        let tree = FaceTree::new(&plane, &normals);
        let below = RangeCone::new(Point3::new(0.0, 0.0, -0.5), Unit::new_normalize(Vector3::z()), 0.4, 2.0);
        let above = RangeCone::new(Point3::new(0.0, 0.0, 0.5), Unit::new_normalize(-Vector3::z()), 0.4, 2.0);
        let count = |cone: &RangeCone, front_only| {
            let mut n = 0;
            tree.for_each_face_in_cone(cone, front_only, &mut Vec::new(), |_, _| n += 1);
            n
        };
        assert!(normals[0].z > 0.0, "the plane faces +z");
        assert_eq!(count(&below, true), 0, "seen from below, every face turns its back");
        assert!(count(&below, false) > 0);
        assert_eq!(count(&above, true), count(&above, false));
    }
}
