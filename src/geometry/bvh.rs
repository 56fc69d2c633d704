//! Spatial queries on a mesh through parry3d's BVH: closest surface point and ray casts.
//!
//! parry3d works in `f32` (glam); queries convert at this boundary, which is precise to about
//! 1e-7 of the part's size.

use std::sync::OnceLock;

use nalgebra::{Point3, Unit, Vector3};
use parry3d::math::Vector as PVector;
use parry3d::query::{PointQuery, Ray, RayCast};
use parry3d::shape::{TriMesh as ParryTriMesh, TriMeshFlags};

use super::TriMesh;

/// A mesh with a bounding-volume hierarchy for fast spatial queries.
pub struct MeshBvh {
    shape: ParryTriMesh,
    mesh: TriMesh,
    bounds: (Point3<f64>, Point3<f64>),
    /// Whether the mesh is closed with its normals outwards, found on the first
    /// [`Self::contains`] that needs it.
    closed_outward: OnceLock<bool>,
}

/// The closest surface point to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// The closest point on the surface.
    pub point: Point3<f64>,
    /// Its distance from the query point.
    pub distance: f64,
    /// A face it lies on.
    pub face: usize,
}

/// Where a ray first hits the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance along the (unit) ray direction.
    pub distance: f64,
    /// The face hit.
    pub face: usize,
}

fn to_parry(p: &Point3<f64>) -> PVector {
    PVector::new(p.x as f32, p.y as f32, p.z as f32)
}

fn from_parry(v: PVector) -> Point3<f64> {
    Point3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

/// A parry pose from an nalgebra isometry.
pub fn to_parry_pose(iso: &nalgebra::Isometry3<f64>) -> parry3d::math::Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    parry3d::math::Pose::from_parts(
        PVector::new(t.x as f32, t.y as f32, t.z as f32),
        parry3d::math::Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// A shape's own bounding box placed in the mesh frame: its centre, its three axes and its
/// half-extents along them.
struct PlacedBox {
    centre: PVector,
    axes: [PVector; 3],
    half: PVector,
}

impl PlacedBox {
    fn new(local: &parry3d::bounding_volume::Aabb, pose: &parry3d::math::Pose) -> Self {
        Self {
            centre: *pose * local.center(),
            axes: [PVector::X, PVector::Y, PVector::Z].map(|a| pose.rotation * a),
            half: local.half_extents(),
        }
    }

    /// Whether the axis-aligned `aabb` may touch the box: it is not apart from it along any of
    /// the box's axes. Conservative by a few of `f32`'s rounding steps at the parts' scale.
    fn may_touch(&self, aabb: &parry3d::bounding_volume::Aabb) -> bool {
        const SLACK_M: f32 = 1e-5;
        let (centre, half) = (aabb.center(), aabb.half_extents());
        let offset = centre - self.centre;
        self.axes.iter().enumerate().all(|(i, axis)| {
            offset.dot(*axis).abs() <= half.dot(axis.abs()) + self.half[i] + SLACK_M
        })
    }
}

impl MeshBvh {
    /// Whether `shape` at `pose` (mesh frame) touches the surface.
    ///
    /// parry's own test visits every triangle whose box meets the shape's box in the mesh frame,
    /// which for a long link turned off the axes is far larger than the link. Here the hierarchy's
    /// nodes must also meet the shape's own box, placed at `pose` (a separating-axis test on that
    /// box's three axes); a node turned down lies apart from the shape. Every touch parry finds is
    /// found, and parry's false touches on such nodes are not: its GJK test answers touch for a
    /// cylinder whose cap lies a few mm from a triangle (2.7 mm, checked in `f64`, on the CI
    /// suite's plain-policy shelf case).
    pub fn intersects(
        &self,
        shape: &dyn parry3d::shape::Shape,
        pose: &nalgebra::Isometry3<f64>,
    ) -> bool {
        use parry3d::bounding_volume::BoundingVolume;
        use parry3d::query::QueryDispatcher;
        let pose = to_parry_pose(pose);
        if shape.as_ball().is_some() {
            // parry answers a ball with a point query on the whole mesh, not triangle by triangle.
            return parry3d::query::intersection_test(&parry3d::math::Pose::IDENTITY, &self.shape, &pose, shape)
                .is_ok_and(|i| i.intersecting);
        }
        let local = shape.compute_local_aabb();
        let placed = PlacedBox::new(&local, &pose);
        let mesh_frame_box = shape.compute_aabb(&pose);
        let dispatcher = parry3d::query::DefaultQueryDispatcher;
        self.shape
            .bvh()
            .leaves(|node| {
                let aabb = node.aabb();
                aabb.intersects(&mesh_frame_box) && placed.may_touch(&aabb)
            })
            .any(|face| {
                let triangle = self.shape.triangle(face);
                dispatcher
                    .intersection_test(&pose, &triangle, shape)
                    .is_ok_and(|result| result.intersecting)
            })
    }

    /// The distance from `shape` at `pose` (mesh frame) to the surface; 0 where they touch.
    pub fn distance_to(&self, shape: &dyn parry3d::shape::Shape, pose: &nalgebra::Isometry3<f64>) -> f64 {
        parry3d::query::distance(&parry3d::math::Pose::IDENTITY, &self.shape, &to_parry_pose(pose), shape)
            .map_or(0.0, |d| f64::from(d.distance.max(0.0)))
    }

    /// Builds the hierarchy over `mesh`.
    pub fn new(mesh: &TriMesh) -> Self {
        let vertices = mesh.vertices().iter().map(to_parry).collect();
        let shape =
            ParryTriMesh::with_flags(vertices, mesh.faces().to_vec(), TriMeshFlags::empty())
                .expect("a validated TriMesh is a valid parry mesh");
        Self {
            shape,
            bounds: mesh.bounds(),
            mesh: mesh.clone(),
            closed_outward: OnceLock::new(),
        }
    }

    /// Whether the ball of `centre` and `radius` may touch the mesh's bounding box (a
    /// conservative test: a ball it turns down is clear of the mesh and every point inside it).
    pub fn ball_may_touch(&self, centre: &Point3<f64>, radius: f64) -> bool {
        let (lo, hi) = &self.bounds;
        let nearest = centre.sup(lo).inf(hi);
        (centre - nearest).norm() <= radius
    }

    /// Number of faces.
    pub fn num_faces(&self) -> usize {
        self.shape.num_triangles()
    }

    /// The surface point closest to `p`.
    pub fn closest_point(&self, p: &Point3<f64>) -> SurfacePoint {
        let (proj, _) = self.shape.project_local_point_and_get_feature(to_parry(p));
        let point = from_parry(proj.point);
        SurfacePoint {
            point,
            distance: (point - p).norm(),
            face: proj.subshape as usize,
        }
    }

    /// The first face hit by the ray from `origin` along `direction` within `max_distance`.
    pub fn cast_ray(
        &self,
        origin: &Point3<f64>,
        direction: &Unit<Vector3<f64>>,
        max_distance: f64,
    ) -> Option<RayHit> {
        let d = direction.into_inner();
        let ray = Ray::new(
            to_parry(origin),
            PVector::new(d.x as f32, d.y as f32, d.z as f32),
        );
        let hit = self
            .shape
            .cast_local_ray_and_get_normal(&ray, max_distance as f32, false)?;
        Some(RayHit {
            distance: f64::from(hit.time_of_impact),
            face: hit.subshape as usize,
        })
    }
}

/// Points this close to the surface are on it (parry works in f32), m.
const ON_SURFACE_M: f64 = 1e-5;
/// Winding number above which a point off the surface is inside (it is 1 inside, 0 outside).
const STRICTLY_INSIDE_WINDING: f64 = 0.9;

impl MeshBvh {
    /// Whether `p` is strictly inside the closed surface (a point on the surface is not).
    ///
    /// Three skewed rays count their crossings: all even is a quick "outside". Otherwise a point
    /// within 10 µm of the surface is on it; beyond that, on a closed outward-oriented mesh all
    /// three odd is "inside" (a wrong parity needs a ray to graze an edge, and all three grazing
    /// at once does not happen in practice), and elsewhere the generalised winding number
    /// decides (1 inside, 0 outside), linear in the faces: where the rays disagree, and on an
    /// open or inward mesh, where parity says nothing (under an open sheet every ray crosses it
    /// once; the winding number is ½ there, so the point is not inside).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        // Skewed directions (normalised below), unlikely to graze the axis-aligned edges of parts.
        const DIRECTIONS: [[f64; 3]; 3] = [
            [0.5773, 0.5774, 0.5775],
            [-0.6123, 0.3536, 0.7072],
            [0.2673, -0.8018, 0.5345],
        ];
        let odd = DIRECTIONS.map(|d| {
            let dir = Unit::new_normalize(Vector3::from(d));
            let mut origin = *p;
            let mut crossings = 0u32;
            while let Some(hit) = self.cast_ray(&origin, &dir, 1e6) {
                crossings += 1;
                origin += dir.into_inner() * (hit.distance + 1e-6);
                if crossings > 100_000 {
                    break;
                }
            }
            crossings % 2 == 1
        });
        odd.iter().any(|&o| o)
            && self.closest_point(p).distance > ON_SURFACE_M
            && ((odd.iter().all(|&o| o) && *self.closed_outward.get_or_init(|| self.mesh.is_closed_outward()))
                || self.winding_number(p) > STRICTLY_INSIDE_WINDING)
    }

    /// The generalised winding number of the surface around `p`: the solid angle it subtends
    /// over 4π (1 inside a closed outward-oriented surface, 0 outside). Linear in the faces.
    pub fn winding_number(&self, p: &Point3<f64>) -> f64 {
        // Van Oosterom and Strackee's solid angle of each triangle, in f64 on the original mesh.
        let total: f64 = (0..self.mesh.num_faces())
            .map(|i| {
                let [a, b, c] = self.mesh.triangle(i).map(|v| v - p);
                let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
                let det = a.dot(&b.cross(&c));
                let den = la * lb * lc + a.dot(&b) * lc + b.dot(&c) * la + c.dot(&a) * lb;
                2.0 * det.atan2(den)
            })
            .sum();
        total / (4.0 * std::f64::consts::PI)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;

    #[test]
    fn closest_point_and_ray_on_a_plane() {
        let plane = grid_plane(2.0, 2.0, 10, 10);
        let bvh = MeshBvh::new(&plane);
        let q = bvh.closest_point(&Point3::new(0.33, -0.21, 0.5));
        assert!((q.distance - 0.5).abs() < 1e-6);
        assert!((q.point - Point3::new(0.33, -0.21, 0.0)).norm() < 1e-6);

        let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
        let hit = bvh
            .cast_ray(&Point3::new(0.05, 0.05, 2.0), &down, 10.0)
            .unwrap();
        assert!((hit.distance - 2.0).abs() < 1e-6);
        let [a, b, c] = plane.triangle(hit.face);
        let (lo, hi) = (a.inf(&b).inf(&c), a.sup(&b).sup(&c));
        assert!(
            lo.x <= 0.05 && 0.05 <= hi.x && lo.y <= 0.05 && 0.05 <= hi.y,
            "the face under the ray"
        );
        assert!(
            bvh.cast_ray(&Point3::new(0.05, 0.05, 2.0), &down, 1.0)
                .is_none(),
            "out of range"
        );
        assert!(
            bvh.cast_ray(&Point3::new(3.0, 0.0, 2.0), &down, 10.0)
                .is_none(),
            "beside the plane"
        );
    }

    /// A 1 × 0.5 × 0.3 m box open at the top over a cavity 0.2 m deep, walls 0.1–0.2 m thick
    /// (the part of the `contains` tests).
    fn box_with_cavity() -> TriMesh {
        crate::dataset::CellGrid::from_boxes(
            &[(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.5, 0.3))],
            &[(Point3::new(0.2, 0.1, 0.1), Point3::new(0.8, 0.4, 0.5))],
        )
        .to_mesh(0.1)
    }

    #[test]
    fn contains_on_a_closed_box() {
        let bvh = MeshBvh::new(&box_with_cavity());
        for p in [[0.1, 0.25, 0.15], [0.5, 0.25, 0.05], [0.9, 0.45, 0.25]] {
            assert!(bvh.contains(&Point3::from(p)), "{p:?} is in the wall");
        }
        for p in [[0.5, 0.25, 0.2], [1.5, 0.25, 0.15], [0.5, 0.25, -0.1]] {
            assert!(!bvh.contains(&Point3::from(p)), "{p:?} is outside");
        }
        assert!((bvh.winding_number(&Point3::new(0.1, 0.25, 0.15)) - 1.0).abs() < 1e-4);
        assert!(bvh.winding_number(&Point3::new(0.5, 0.25, 0.2)).abs() < 1e-4);
        // On the cavity floor, and on the floor next to the cavity wall (a concave edge): not inside.
        assert!(!bvh.contains(&Point3::new(0.5, 0.25, 0.1)));
        assert!(!bvh.contains(&Point3::new(0.2, 0.25, 0.1)));
        assert!((bvh.winding_number(&Point3::new(0.5, 0.25, 0.1)) - 0.5).abs() < 1e-4);
    }

    /// Under an open sheet every ray crosses it once, so parity alone would say "inside": the
    /// winding number (½ there) says not.
    #[test]
    fn nothing_is_inside_an_open_sheet() {
        let bvh = MeshBvh::new(&grid_plane(2.0, 2.0, 10, 10));
        for p in [[0.1, 0.2, -0.3], [-0.5, 0.3, -0.05], [0.3, -0.2, 0.4]] {
            assert!(!bvh.contains(&Point3::from(p)), "{p:?}");
        }
        assert!((bvh.winding_number(&Point3::new(0.1, 0.2, -0.3)).abs() - 0.5).abs() < 0.2);
    }

    /// Trusting three agreeing odd parities gives the winding number's answer: over random
    /// points in and around a part with a cavity (a third of them 10 mm off the planes of its
    /// faces), `contains` is the winding number's inside test wherever the point is off the
    /// surface, and both answers occur.
    #[test]
    fn contains_agrees_with_the_winding_number() {
        use rand::{Rng, SeedableRng};
        let bvh = MeshBvh::new(&box_with_cavity());
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut inside = 0;
        for i in 0..600 {
            let mut p = Point3::new(rng.random_range(-0.1..1.1), rng.random_range(-0.1..0.6), rng.random_range(-0.1..0.4));
            if i % 3 == 0 {
                p = p.map(|v: f64| (v * 20.0).round() / 20.0 + 0.01);
            }
            if bvh.closest_point(&p).distance <= ON_SURFACE_M {
                continue;
            }
            let by_winding = bvh.winding_number(&p) > STRICTLY_INSIDE_WINDING;
            assert_eq!(bvh.contains(&p), by_winding, "{p:?}");
            inside += usize::from(by_winding);
        }
        assert!(inside > 50 && inside < 500, "{inside} of 600 inside");
    }

    /// The placed-box cull changes no answer: over random poses of long, thin and rounded shapes
    /// (a rounded hull among them) around a part with a cavity (touching it, inside its wall and
    /// clear of it), the test gives parry's own `intersection_test`, and both answers occur.
    #[test]
    fn intersects_agrees_with_parrys_own_test() {
        use parry3d::shape::{Capsule, Cuboid, RoundShape, Shape};
        use rand::{Rng, SeedableRng};
        let solid = crate::dataset::CellGrid::from_boxes(
            &[(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.6, 0.4))],
            &[(Point3::new(0.2, 0.1, 0.1), Point3::new(0.8, 0.5, 0.5))],
        );
        let bvh = MeshBvh::new(&solid.to_mesh(0.04));
        let shapes: Vec<Box<dyn Shape>> = vec![
            Box::new(Cuboid::new(PVector::new(0.6, 0.03, 0.05))),
            Box::new(Capsule::new_y(0.4, 0.04)),
            Box::new(RoundShape { inner_shape: Cuboid::new(PVector::new(0.3, 0.02, 0.02)), border_radius: 0.01 }),
            Box::new(parry3d::shape::Ball::new(0.08)),
            Box::new(parry3d::shape::Cylinder::new(0.15, 0.05)),
            // What the robot's mesh links become (`robot::collision`'s hull shapes).
            Box::new(RoundShape {
                inner_shape: parry3d::shape::ConvexPolyhedron::from_convex_hull(&[
                    PVector::new(-0.2, -0.05, -0.03),
                    PVector::new(0.25, -0.04, -0.02),
                    PVector::new(0.2, 0.06, -0.03),
                    PVector::new(-0.15, 0.05, 0.04),
                    PVector::new(0.0, 0.0, 0.08),
                ])
                .unwrap(),
                border_radius: 0.01,
            }),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut answers = [0usize; 2];
        for _ in 0..3000 {
            let t = Vector3::new(rng.random_range(-0.4..1.4), rng.random_range(-0.4..1.0), rng.random_range(-0.4..0.8));
            let r = Vector3::new(rng.random_range(-3.2..3.2), rng.random_range(-3.2..3.2), rng.random_range(-3.2..3.2));
            let pose = nalgebra::Isometry3::new(t, r);
            for shape in &shapes {
                let parry = parry3d::query::intersection_test(&parry3d::math::Pose::IDENTITY, &bvh.shape, &to_parry_pose(&pose), shape.as_ref())
                    .unwrap()
                    .intersecting;
                assert_eq!(bvh.intersects(shape.as_ref(), &pose), parry, "pose {pose}");
                answers[usize::from(parry)] += 1;
            }
        }
        assert!(answers.iter().all(|&n| n > 500), "both answers: {answers:?}");
    }

    /// parry's GJK answers touch for this cylinder (radius 80 mm, 360 mm long) and triangle, both
    /// taken from a robot check of the CI suite; every corner of the triangle lies past the
    /// cylinder's cap, 2.7 mm from it at the nearest (sampled in `f64`), and the box cull says so.
    #[test]
    fn a_cylinder_clear_of_a_triangle_by_its_cap_does_not_touch_it() {
        let corners = [[0.1665, 0.007, 0.16804762], [0.1665, 0.007, 0.185], [0.1665, 0.023770833, 0.185]];
        let mesh = TriMesh::new(corners.map(Point3::from).to_vec(), vec![[0, 1, 2]]).unwrap();
        let bvh = MeshBvh::new(&mesh);
        let cylinder = parry3d::shape::Cylinder::new(0.18, 0.08);
        let rotation = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.19125526, -0.09721501, 0.71139216, -0.6692472));
        let pose = nalgebra::Isometry3::from_parts(Vector3::new(0.11264642, 0.08068696, 0.36824247).into(), rotation);
        let into_cylinder = pose.inverse();
        for c in &corners {
            assert!((into_cylinder * Point3::from(*c)).y > 0.18, "past the cap");
        }
        let parry = parry3d::query::intersection_test(&parry3d::math::Pose::IDENTITY, &bvh.shape, &to_parry_pose(&pose), &cylinder).unwrap();
        assert!(parry.intersecting, "parry's false touch (if parry fixes it, this case no longer shows the cull's gain)");
        assert!(!bvh.intersects(&cylinder, &pose));
    }
}
