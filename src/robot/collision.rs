//! Robot–part collision checking on the links' primitive shapes against the part's mesh
//! (parry3d), independent of MuJoCo's contacts.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d::shape::{Ball, Capsule, ConvexPolyhedron, Cuboid, Cylinder, RoundShape, Shape};

use super::RobotModel;
use super::model::ShapeKind;
use crate::geometry::MeshBvh;

/// The robot's shapes as parry shapes, ready for repeated queries.
pub struct RobotCollider {
    shapes: Vec<Box<dyn Shape>>,
    /// parry's cylinders and capsules run along y, URDF's along z.
    z_to_y: Vec<Isometry3<f64>>,
    /// A point inside each shape (its frame): a shape whose point is inside the part is buried
    /// in it, touching no surface.
    probes: Vec<Point3<f64>>,
    /// A ball around each shape (its frame, after `z_to_y`) holding the shape and its probe: a
    /// shape whose ball is clear of the part's bounding box can neither touch it nor be inside.
    bounds: Vec<(Point3<f64>, f64)>,
}

impl RobotCollider {
    /// The colliders of `model`'s shapes.
    pub fn new(model: &RobotModel) -> Self {
        Self::inflated(model, 0.0)
    }

    /// The colliders of `model`'s shapes grown by `margin_m` on every side (radii, half
    /// lengths and half extents): a shape free of the part under it stays at least that far from
    /// it, so a planner can leave room for the servo's tracking error.
    pub fn inflated(model: &RobotModel, margin_m: f64) -> Self {
        let quarter = Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        );
        let probes: Vec<Point3<f64>> = model
            .shapes
            .iter()
            .map(|s| match &s.kind {
                ShapeKind::ConvexHull { vertices, .. } => Point3::from(vertices.iter().map(|p| p.coords).sum::<Vector3<f64>>() / vertices.len().max(1) as f64),
                _ => Point3::origin(),
            })
            .collect();
        let (shapes, z_to_y): (Vec<Box<dyn Shape>>, Vec<Isometry3<f64>>) = model
            .shapes
            .iter()
            .map(|s| -> (Box<dyn Shape>, Isometry3<f64>) {
                match s.kind {
                    ShapeKind::Box {
                        half_extents: [x, y, z],
                    } => (
                        Box::new(Cuboid::new(parry3d::math::Vector::new(
                            (x + margin_m) as f32,
                            (y + margin_m) as f32,
                            (z + margin_m) as f32,
                        ))),
                        Isometry3::identity(),
                    ),
                    ShapeKind::Cylinder {
                        radius,
                        half_length,
                    } => (
                        Box::new(Cylinder::new(
                            (half_length + margin_m) as f32,
                            (radius + margin_m) as f32,
                        )),
                        quarter,
                    ),
                    ShapeKind::Capsule {
                        radius,
                        half_length,
                    } => (
                        Box::new(Capsule::new_y(half_length as f32, (radius + margin_m) as f32)),
                        quarter,
                    ),
                    ShapeKind::Sphere { radius } => {
                        (Box::new(Ball::new((radius + margin_m) as f32)), Isometry3::identity())
                    }
                    ShapeKind::ConvexHull { ref vertices, .. } => (hull_shape(vertices, margin_m), Isometry3::identity()),
                }
            })
            .unzip();
        let bounds = shapes
            .iter()
            .zip(&z_to_y)
            .zip(&probes)
            .map(|((shape, z_to_y), probe)| {
                let sphere = shape.compute_local_bounding_sphere();
                let c = sphere.center();
                let centre: Point3<f64> = z_to_y * Point3::new(f64::from(c.x), f64::from(c.y), f64::from(c.z));
                // parry works in f32: a little more, so rounding never turns down a touch.
                let radius = f64::from(sphere.radius()).max((*probe - centre).norm()) * (1.0 + 1e-5) + 1e-6;
                (centre, radius)
            })
            .collect();
        Self { shapes, z_to_y, probes, bounds }
    }

    /// Indices (into `model.shapes`) of the shapes touching `part` (a mesh in the robot's root
    /// frame) or lying inside it, at joint positions `q`.
    pub fn colliding_shapes(&self, model: &RobotModel, q: &[f64], part: &MeshBvh) -> Vec<usize> {
        self.colliding_shapes_among(model, q, &[(part, Isometry3::identity())])
    }

    /// Indices (into `model.shapes`) of the shapes touching or lying inside any of `obstacles`
    /// at joint positions `q`; each obstacle is a mesh with the transform from the robot's root
    /// frame to the mesh's frame (so a turning part is moved by a pose, never rebuilt).
    pub fn colliding_shapes_among(
        &self,
        model: &RobotModel,
        q: &[f64],
        obstacles: &[(&MeshBvh, Isometry3<f64>)],
    ) -> Vec<usize> {
        model
            .shape_poses(q)
            .iter()
            .enumerate()
            .filter(|(i, pose)| {
                let (centre, radius) = &self.bounds[*i];
                obstacles.iter().any(|(mesh, root_to_mesh)| {
                    let pose = root_to_mesh * **pose;
                    if !mesh.ball_may_touch(&(pose * centre), *radius) {
                        return false;
                    }
                    mesh.intersects(self.shapes[*i].as_ref(), &(pose * self.z_to_y[*i]))
                        || mesh.contains(&(pose * self.probes[*i]))
                })
            })
            .map(|(i, _)| i)
            .collect()
    }
}

/// A hull's parry shape, rounded by `margin_m` (a hull of vertices the model's loader made from
/// a mesh with volume, so parry's hull of them exists).
fn hull_shape(vertices: &[Point3<f64>], margin_m: f64) -> Box<dyn Shape> {
    let points: Vec<parry3d::math::Vector> = vertices.iter().map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    let hull = ConvexPolyhedron::from_convex_hull(&points).expect("the loader's hull has volume");
    if margin_m > 0.0 {
        Box::new(RoundShape {
            inner_shape: hull,
            border_radius: margin_m as f32,
        })
    } else {
        Box::new(hull)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::CellGrid;
    use nalgebra::Point3;
    use std::path::Path;

    #[test]
    fn a_gun_driven_into_a_block_collides() {
        let model = RobotModel::from_urdf(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf"),
            "nozzle",
        )
        .unwrap();
        let collider = RobotCollider::new(&model);
        assert_eq!(
            model.shapes.len(),
            8,
            "base, six links and the gun each have a primitive"
        );
        // At zero the gun's cylinder spans x 1.7225–2.0225 m at z = 2.26 m (flange at x = 1.7025).
        let block = |near_x: f64| {
            let solid = CellGrid::from_boxes(
                &[(Point3::new(near_x, -0.5, 1.5), Point3::new(3.0, 0.5, 3.0))],
                &[],
            );
            MeshBvh::new(&solid.to_mesh(0.1))
        };
        assert!(
            collider
                .colliding_shapes(&model, &[0.0; 6], &block(2.1))
                .is_empty(),
            "8 cm clear"
        );
        let hits = collider.colliding_shapes(&model, &[0.0; 6], &block(1.95));
        assert!(
            !hits.is_empty() && hits.iter().all(|&i| model.shapes[i].link == "gun"),
            "{hits:?}"
        );
        // Buried deep inside a large block, the wrist counts too (no surface contact needed).
        let buried = collider.colliding_shapes(&model, &[0.0; 6], &block(1.0));
        assert!(
            buried.iter().any(|&i| model.shapes[i].link == "link_5"),
            "{buried:?}"
        );
        // The gun's tip is 77.5 mm short of the block at 2.1 m: a 50 mm margin keeps it free,
        // a 100 mm one does not.
        let clear = block(2.1);
        assert!(RobotCollider::inflated(&model, 0.05).colliding_shapes(&model, &[0.0; 6], &clear).is_empty());
        let near = RobotCollider::inflated(&model, 0.10).colliding_shapes(&model, &[0.0; 6], &clear);
        assert!(near.iter().any(|&i| model.shapes[i].link == "gun"), "{near:?}");
    }

    /// A block through the elbow of the arm whose elbow is a `package://` STL mesh: the
    /// collision is reported on that link, and only there.
    #[test]
    fn a_block_through_a_mesh_link_is_reported_on_that_link() {
        let dir = tempfile::tempdir().unwrap();
        let urdf = crate::robot::urdf_reader::tests::ros_layout_arm(dir.path(), "");
        let model = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
        let q = [0.0; 6];
        let (i, elbow) = model.shapes.iter().enumerate().find(|(_, s)| s.link == "link_3").unwrap();
        let ShapeKind::ConvexHull { vertices, .. } = &elbow.kind else { panic!("{:?}", elbow.kind) };
        let centre = vertices.iter().map(|p| p.coords).sum::<Vector3<f64>>() / vertices.len() as f64;
        let at = model.shape_poses(&q)[i] * Point3::from(centre);
        // A 4 cm block in the hull's lower part (clear of the forearm's cylinder above it),
        // and one 5 cm beyond its side face (0.175 m to the side of its centre).
        let block = |c: Point3<f64>| {
            let h = Vector3::new(0.02, 0.02, 0.02);
            MeshBvh::new(&CellGrid::from_boxes(&[(c - h, c + h)], &[]).to_mesh(0.01))
        };
        let frame = model.shape_poses(&q)[i].rotation;
        let (up, side) = (frame * Vector3::z(), frame * Vector3::y());
        let hits = RobotCollider::new(&model).colliding_shapes(&model, &q, &block(at - up * 0.15));
        assert!(!hits.is_empty() && hits.iter().all(|&h| model.shapes[h].link == "link_3"), "{hits:?}");
        let beside = block(at + side * 0.245);
        let free = RobotCollider::new(&model).colliding_shapes(&model, &q, &beside);
        assert!(!free.contains(&i), "{free:?}");
        // A 5 cm margin reaches it.
        let near = RobotCollider::inflated(&model, 0.05).colliding_shapes(&model, &q, &beside);
        assert!(near.contains(&i), "{near:?}");
    }
}
