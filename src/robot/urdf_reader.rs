//! Reading a [`RobotModel`] from URDF: the chain from the root link to the tool link (its joints
//! checked for finite origins, axes and limits), the collision shapes of every link it carries
//! (primitives and mesh hulls, `link_mesh`), the inertia each joint moves, the links riding off
//! the chain and the joints held there, and the links that cannot be checked.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::BodyInertia;
use super::link_mesh::{PackagePaths, hull_vertices, resolve_mesh_uri};
use super::model::{Joint, JointKind, LinkFrame, LinkShape, RobotError, RobotModel, ShapeKind, UncheckedLink};
use super::source::RobotSource;

/// Why a joint cannot be used, if it cannot: finite origin, a non-zero finite axis, and for
/// limited joints finite limits with lower ≤ upper; a positive finite velocity limit.
fn joint_problem(j: &urdf_rs::Joint, continuous: bool) -> Option<String> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(&*j.origin.xyz) || !finite(&*j.origin.rpy) {
        return Some("its origin is not finite".into());
    }
    let axis = *j.axis.xyz;
    if !finite(&axis) || axis.iter().map(|a| a * a).sum::<f64>() < 1e-24 {
        return Some(format!("its axis {axis:?} is not a direction"));
    }
    let (lower, upper, velocity) = (j.limit.lower, j.limit.upper, j.limit.velocity);
    if !continuous && !(lower.is_finite() && upper.is_finite() && lower <= upper) {
        return Some(format!("limits lower = {lower}, upper = {upper} must be finite with lower ≤ upper"));
    }
    if !(velocity.is_finite() && velocity > 0.0) {
        return Some(format!("velocity limit {velocity} must be positive"));
    }
    None
}

/// Where a URDF's collision meshes are read from.
struct MeshSource<'a> {
    urdf: &'a Path,
    packages: &'a PackagePaths,
}

fn shapes_of(link: &urdf_rs::Link, joint: Option<usize>, frame: Isometry3<f64>, meshes: &MeshSource) -> Result<Vec<LinkShape>, RobotError> {
    link.collision
        .iter()
        .map(|c| {
            let kind = match c.geometry {
                urdf_rs::Geometry::Box { ref size } => ShapeKind::Box {
                    half_extents: [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
                },
                urdf_rs::Geometry::Cylinder { radius, length } => ShapeKind::Cylinder {
                    radius,
                    half_length: length / 2.0,
                },
                urdf_rs::Geometry::Capsule { radius, length } => ShapeKind::Capsule {
                    radius,
                    half_length: length / 2.0,
                },
                urdf_rs::Geometry::Sphere { radius } => ShapeKind::Sphere { radius },
                urdf_rs::Geometry::Mesh { ref filename, ref scale } => {
                    let problem = |problem: String| RobotError::CollisionMesh {
                        path: meshes.urdf.into(),
                        link: link.name.clone(),
                        problem,
                    };
                    let file = resolve_mesh_uri(filename, meshes.urdf, meshes.packages).map_err(|e| problem(e.to_string()))?;
                    let vertices = hull_vertices(&file, scale.as_ref().map_or([1.0; 3], |s| **s)).map_err(|e| problem(e.to_string()))?;
                    ShapeKind::ConvexHull { vertices: vertices.into(), file }
                }
            };
            Ok(LinkShape {
                link: link.name.clone(),
                joint,
                offset: frame * pose_of(&c.origin),
                kind,
            })
        })
        .collect()
}

/// Why a collision shape cannot be checked, if it cannot: its origin finite, its sizes positive
/// and finite.
fn shape_problem(c: &urdf_rs::Collision) -> Option<String> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(&*c.origin.xyz) || !finite(&*c.origin.rpy) {
        return Some("has a non-finite origin".into());
    }
    let sizes: Vec<f64> = match c.geometry {
        urdf_rs::Geometry::Box { ref size } => size.to_vec(),
        urdf_rs::Geometry::Cylinder { radius, length } | urdf_rs::Geometry::Capsule { radius, length } => vec![radius, length],
        urdf_rs::Geometry::Sphere { radius } => vec![radius],
        urdf_rs::Geometry::Mesh { ref scale, .. } => scale.as_ref().map_or_else(Vec::new, |s| s.to_vec()),
    };
    sizes
        .iter()
        .find(|v| !(v.is_finite() && **v > 0.0))
        .map(|v| format!("has a size of {v}, which must be positive"))
}

/// A URDF `<origin>` as an isometry (rpy: fixed-axis roll, pitch, yaw).
pub(super) fn pose_of(origin: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = *origin.xyz;
    let [r, p, yaw] = *origin.rpy;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

impl RobotModel {
    /// Reads the chain from `path` ending at link `tool_link`; `package://` meshes through
    /// `ROS_PACKAGE_PATH` and the folders above the URDF.
    pub fn from_urdf(path: &Path, tool_link: &str) -> Result<Self, RobotError> {
        Self::from_source(&RobotSource::urdf(path), tool_link)
    }

    /// The chain of `source` (its tool mounted, its `package://` meshes found through its
    /// package paths) ending at link `tool_link`.
    pub fn from_source(source: &RobotSource, tool_link: &str) -> Result<Self, RobotError> {
        let path = source.urdf.as_path();
        let meshes = MeshSource { urdf: path, packages: &source.packages };
        let robot = source.read(tool_link)?;
        if !robot.links.iter().any(|l| l.name == tool_link) {
            return Err(RobotError::MissingLink {
                path: path.into(),
                link: tool_link.into(),
            });
        }
        // Walk from the tool up to the root through each link's parent joint.
        let mut chain = Vec::new();
        let mut link = tool_link.to_string();
        let mut passed = std::collections::HashSet::new();
        while let Some(j) = robot.joints.iter().find(|j| j.child.link == link) {
            if !passed.insert(link.clone()) {
                return Err(RobotError::Cycle { path: path.into(), link });
            }
            chain.push(j.clone());
            link = j.parent.link.clone();
        }
        chain.reverse();
        let root_link = link;
        for l in &robot.links {
            if let Some(problem) = l.collision.iter().find_map(shape_problem) {
                return Err(RobotError::BadShape {
                    path: path.into(),
                    link: l.name.clone(),
                    problem,
                });
            }
        }
        let link_named = |name: &str| robot.links.iter().find(|l| l.name == name);
        let mut joints: Vec<Joint> = Vec::new();
        let mut shapes = match link_named(&root_link) {
            Some(l) => shapes_of(l, None, Isometry3::identity(), &meshes)?,
            None => Vec::new(),
        };
        // Every modelled link: the movable joint carrying it (none: the root's frame, so it does
        // not move with the arm) and its frame in that joint's.
        let mut carried: Vec<(&str, Option<usize>, Isometry3<f64>)> = vec![(&root_link, None, Isometry3::identity())];
        let mut pending = Isometry3::identity();
        let mut inertias: Vec<BodyInertia> = Vec::new();
        let inertia_of = |link: &str, frame: &Isometry3<f64>| {
            link_named(link).map_or_else(BodyInertia::zero, |l| BodyInertia::of_urdf(&l.inertial, frame))
        };
        for j in &chain {
            let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
            if !finite(&*j.origin.xyz) || !finite(&*j.origin.rpy) {
                return Err(RobotError::BadJoint {
                    path: path.into(),
                    joint: j.name.clone(),
                    problem: "its origin is not finite".into(),
                });
            }
            let origin = pending * pose_of(&j.origin);
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointKind::Revolute
                }
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => {
                    pending = origin;
                    let carrier = joints.len().checked_sub(1);
                    if let Some(l) = link_named(&j.child.link) {
                        shapes.extend(shapes_of(l, carrier, pending, &meshes)?);
                    }
                    carried.push((&j.child.link, carrier, pending));
                    if let Some(body) = inertias.last_mut() {
                        *body = body.merged(&inertia_of(&j.child.link, &pending));
                    }
                    continue;
                }
                ref other => {
                    return Err(RobotError::UnsupportedJoint {
                        path: path.into(),
                        joint: j.name.clone(),
                        kind: format!("{other:?}"),
                    });
                }
            };
            let continuous = matches!(j.joint_type, urdf_rs::JointType::Continuous);
            if let Some(problem) = joint_problem(j, continuous) {
                return Err(RobotError::BadJoint {
                    path: path.into(),
                    joint: j.name.clone(),
                    problem,
                });
            }
            let [ax, ay, az] = *j.axis.xyz;
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                origin,
                axis: Unit::new_normalize(Vector3::new(ax, ay, az)),
                lower: if continuous {
                    -f64::INFINITY
                } else {
                    j.limit.lower
                },
                upper: if continuous {
                    f64::INFINITY
                } else {
                    j.limit.upper
                },
                max_velocity: j.limit.velocity,
            });
            if let Some(l) = link_named(&j.child.link) {
                shapes.extend(shapes_of(l, Some(joints.len() - 1), Isometry3::identity(), &meshes)?);
            }
            carried.push((&j.child.link, Some(joints.len() - 1), Isometry3::identity()));
            inertias.push(inertia_of(&j.child.link, &Isometry3::identity()));
            pending = Isometry3::identity();
        }
        // Links hanging off the chain (a camera on the flange, a bracket on the base, gripper
        // fingers behind their own joints, held at zero) ride with the chain link they hang
        // from: their shapes and mass join its joint's.
        let mut held_joints = Vec::new();
        while let Some(j) = robot
            .joints
            .iter()
            .find(|j| carried.iter().any(|c| c.0 == j.parent.link) && !carried.iter().any(|c| c.0 == j.child.link))
        {
            if !matches!(j.joint_type, urdf_rs::JointType::Fixed) {
                held_joints.push(j.name.clone());
            }
            if !(j.origin.xyz.iter().chain(j.origin.rpy.iter()).all(|v| v.is_finite())) {
                return Err(RobotError::BadJoint {
                    path: path.into(),
                    joint: j.name.clone(),
                    problem: "its origin is not finite".into(),
                });
            }
            let &(_, carrier, parent) = carried.iter().find(|c| c.0 == j.parent.link).expect("found above");
            let frame = parent * pose_of(&j.origin);
            if let Some(l) = link_named(&j.child.link) {
                shapes.extend(shapes_of(l, carrier, frame, &meshes)?);
            }
            if let Some(c) = carrier {
                inertias[c] = inertias[c].merged(&inertia_of(&j.child.link, &frame));
            }
            carried.push((&j.child.link, carrier, frame));
        }
        let modelled = |name: &str| carried.iter().any(|c| c.0 == name);
        let moving = |name: &str| carried.iter().any(|c| c.0 == name && c.1.is_some());
        let unchecked_links = robot
            .links
            .iter()
            .filter_map(|l| {
                let reason = if !modelled(&l.name) {
                    (!l.visual.is_empty() || !l.collision.is_empty()).then_some("not connected to the root → tool chain: covsim does not model it, so it is not checked")
                } else {
                    (moving(&l.name) && !l.visual.is_empty() && l.collision.is_empty()).then_some("visual geometry but no collision geometry")
                }?;
                Some(UncheckedLink {
                    link: l.name.clone(),
                    reason: reason.into(),
                })
            })
            .collect();
        let link_frames = carried
            .iter()
            .map(|&(link, joint, offset)| LinkFrame {
                link: link.to_string(),
                joint,
                offset,
            })
            .collect();
        Ok(Self {
            name: robot.name,
            root_link,
            tool_link: tool_link.into(),
            joints,
            tool_offset: pending,
            shapes,
            inertias,
            unchecked_links,
            held_joints,
            link_frames,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Point3;
    use std::path::PathBuf;

    fn shipped() -> String {
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf")).unwrap()
    }

    fn load(text: &str) -> Result<RobotModel, RobotError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.urdf");
        std::fs::write(&path, text).unwrap();
        RobotModel::from_urdf(&path, "nozzle")
    }

    /// Limits that cannot bound a joint are errors naming the joint, not panics later in IK or
    /// timing (issue 15).
    #[test]
    fn bad_joint_limits_are_named() {
        let good = shipped();
        let first = r#"lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.7453292519943295""#;
        assert!(good.contains(first));
        for (bad, want) in [
            (r#"lower="nan" upper="2.9670597283903604" velocity="1.7453292519943295""#, "lower ≤ upper"),
            (r#"lower="3.0" upper="2.9670597283903604" velocity="1.7453292519943295""#, "lower ≤ upper"),
            (r#"lower="-2.9670597283903604" upper="2.9670597283903604" velocity="0""#, "velocity"),
        ] {
            let err = load(&good.replacen(first, bad, 1)).unwrap_err();
            let message = err.to_string();
            assert!(matches!(err, RobotError::BadJoint { .. }) && message.contains("joint_1") && message.contains(want), "{message}");
        }
        assert!(load(&good).is_ok());
    }

    /// Found by the fuzz tests: a fixed joint's origin and a collision shape's size are checked
    /// too (a NaN tool offset once loaded and posed the nozzle at NaN).
    #[test]
    fn fixed_joint_origins_and_shape_sizes_are_checked() {
        let good = shipped();
        let nan_tool = good.replacen(r#"<origin xyz="0.35 0 0" rpy="0 0 0"/>"#, r#"<origin xyz="NaN 0 0" rpy="0 0 0"/>"#, 1);
        assert_ne!(nan_tool, good);
        let e = load(&nan_tool).unwrap_err().to_string();
        assert!(e.contains("gun_nozzle") && e.contains("origin"), "{e}");
        let first_radius = good.find("radius=\"").unwrap() + "radius=\"".len();
        let negative = format!("{}-{}", &good[..first_radius], &good[first_radius..]);
        let e = load(&negative).unwrap_err();
        assert!(matches!(e, RobotError::BadShape { .. }) && e.to_string().contains("positive"), "{e}");
    }

    /// A chain whose parents loop back is an error, not an endless walk.
    #[test]
    fn a_joint_cycle_is_an_error() {
        let good = shipped();
        // Make the base link a child of the tool's link: the walk up from the tool never ends.
        let cyclic = good.replacen(
            "</robot>",
            r#"<joint name="loop" type="fixed"><parent link="nozzle"/><child link="base_link"/></joint></robot>"#,
            1,
        );
        match load(&cyclic) {
            Err(RobotError::Cycle { .. }) => {}
            other => panic!("{:?}", other.map(|r| r.joints.len())),
        }
    }

    /// The shipped arm in a ROS package's layout (`ws/src/arm_description/urdf/arm.urdf`), its
    /// elbow's box replaced by a `package://` STL mesh of the same size (a unit cube, scaled).
    pub(crate) fn ros_layout_arm(dir: &Path, extra_links: &str) -> PathBuf {
        let pkg = dir.join("src/arm_description");
        std::fs::create_dir_all(pkg.join("urdf")).unwrap();
        std::fs::create_dir_all(pkg.join("meshes")).unwrap();
        std::fs::write(pkg.join("meshes/elbow.stl"), super::super::link_mesh::tests::cube_stl(1.0)).unwrap();
        let box_collision = r#"<collision><origin xyz="0.15 0 0.1"/><geometry><box size="0.5 0.35 0.4"/></geometry></collision>"#;
        let text = shipped();
        assert!(text.contains(box_collision));
        // The cube spans 0–1 on each axis: scaled to the box and moved so that its centre is the box's.
        let mesh = r#"<collision><origin xyz="-0.1 -0.175 -0.1"/><geometry><mesh filename="package://arm_description/meshes/elbow.stl" scale="0.5 0.35 0.4"/></geometry></collision>"#;
        let urdf = pkg.join("urdf/arm.urdf");
        std::fs::write(&urdf, text.replacen(box_collision, mesh, 1).replacen("</robot>", &format!("{extra_links}</robot>"), 1)).unwrap();
        urdf
    }

    /// A `package://` collision mesh becomes a checked hull on its link, spanning the box it
    /// replaces; a link with a visual and no collision geometry is named as unchecked; a finger
    /// behind a joint off the chain is held and checked.
    #[test]
    fn mesh_links_are_checked_and_links_without_collision_geometry_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let extra = r#"<link name="camera"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
            <joint name="camera_mount" type="fixed"><parent link="link_6"/><child link="camera"/></joint>
            <link name="finger"><collision><geometry><box size="0.02 0.02 0.08"/></geometry></collision></link>
            <joint name="finger_joint" type="prismatic"><parent link="nozzle"/><child link="finger"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="10" velocity="0.1"/></joint>"#;
        let urdf = ros_layout_arm(dir.path(), extra);
        let model = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
        let elbow: Vec<&LinkShape> = model.shapes.iter().filter(|s| s.link == "link_3").collect();
        let [elbow] = elbow[..] else { panic!("one shape on the elbow: {elbow:?}") };
        let ShapeKind::ConvexHull { vertices, file } = &elbow.kind else { panic!("{:?}", elbow.kind) };
        assert_eq!(vertices.len(), 8);
        assert!(file.ends_with("meshes/elbow.stl"), "{}", file.display());
        // In the link's frame the hull spans the box it replaced: 0.15 ± 0.25, ± 0.175, 0.1 ± 0.2.
        let world: Vec<Point3<f64>> = vertices.iter().map(|p| elbow.offset * p).collect();
        let span = |axis: usize| world.iter().map(|p| p[axis]).fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        for (axis, (lo, hi)) in [(0, (-0.1, 0.4)), (1, (-0.175, 0.175)), (2, (-0.1, 0.3))] {
            let (a, b) = span(axis);
            assert!((a - lo).abs() < 1e-6 && (b - hi).abs() < 1e-6, "axis {axis}: {a}..{b}");
        }
        assert!(model.checked_links().contains(&"link_3".to_string()));
        let unchecked: Vec<&str> = model.unchecked_links.iter().map(|u| u.link.as_str()).collect();
        assert_eq!(unchecked, ["camera"], "{:?}", model.unchecked_links);
        assert!(model.unchecked_links[0].reason.contains("no collision geometry"));
        // The finger's joint is off the chain: held at zero, its box checked on the flange's joint.
        assert_eq!(model.held_joints, ["finger_joint"]);
        assert_eq!(model.dof(), 6);
        assert_eq!(model.shapes.iter().find(|s| s.link == "finger").map(|s| s.joint), Some(Some(5)));
        // A link fixed to the flange with collision geometry rides with it and is checked.
        let bracket = r#"<link name="bracket"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
            <joint name="bracket_mount" type="fixed"><parent link="link_6"/><child link="bracket"/><origin xyz="0 0.2 0"/></joint>"#;
        let model = RobotModel::from_urdf(&ros_layout_arm(&dir.path().join("b"), bracket), "nozzle").unwrap();
        assert!(model.unchecked_links.is_empty(), "{:?}", model.unchecked_links);
        let on_flange = model.shapes.iter().find(|s| s.link == "bracket").expect("the bracket is checked");
        assert_eq!(on_flange.joint, Some(5));
        assert!((on_flange.offset.translation.vector - Vector3::new(0.0, 0.2, 0.0)).norm() < 1e-12);
        // The shipped arm leaves nothing unchecked.
        assert!(load(&shipped()).unwrap().unchecked_links.is_empty());
    }

    /// A `package://` URI that resolves nowhere is an error naming the link and the URI.
    #[test]
    fn an_unresolvable_mesh_uri_names_the_link_and_the_uri() {
        let good = shipped();
        let bad = good.replacen(r#"<geometry><box size="0.5 0.35 0.4"/></geometry>"#, r#"<geometry><mesh filename="package://nowhere/meshes/elbow.stl"/></geometry>"#, 1);
        assert_ne!(bad, good);
        let e = load(&bad).unwrap_err();
        let message = e.to_string();
        assert!(matches!(e, RobotError::CollisionMesh { .. }) && message.contains("link_3") && message.contains("package://nowhere/meshes/elbow.stl"), "{message}");
    }
}
