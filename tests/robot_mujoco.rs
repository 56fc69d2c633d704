//! covsim's forward kinematics against MuJoCo's kinematics of the same URDF file.

use std::path::Path;

use covsim::robot::{RobotModel, RobotSource};
use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_model::MjtObjBase;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Compares the nozzle pose of covsim's FK with MuJoCo's on 200 random configurations of
/// shipped robot `file`.
fn fk_agrees_with_mujoco(file: &str) {
    fk_of_urdf_agrees_with_mujoco(&Path::new(env!("CARGO_MANIFEST_DIR")).join("robots").join(file));
}

/// [`fk_agrees_with_mujoco`] for any URDF, as covsim gives it to MuJoCo (`sim::fk_agreement`:
/// MuJoCo's cell, which also checks that MuJoCo has the chain's joints and the nozzle body).
fn fk_of_urdf_agrees_with_mujoco(urdf: &Path) {
    let arm = RobotModel::from_urdf(urdf, "nozzle").unwrap();
    let agreement = covsim::sim::fk_agreement(&RobotSource::urdf(urdf), &arm, 200, 42).expect("MuJoCo loads the URDF");
    eprintln!("{}: {agreement:?}", urdf.display());
    assert!(agreement.max_position_m < 1e-6, "nozzle position differs by up to {} m", agreement.max_position_m);
    assert!(agreement.max_angle_rad < 1e-9, "orientation differs by up to {} rad", agreement.max_angle_rad);
}

#[test]
fn fk_agrees_with_mujoco_on_random_configurations() {
    fk_agrees_with_mujoco("irb6700_205_280.urdf");
}

#[test]
fn fk_of_the_arm_on_its_rail_agrees_with_mujoco() {
    fk_agrees_with_mujoco("irb6700_205_280_rail.urdf");
}

/// A URDF as a ROS description package has it, which MuJoCo cannot read as it is: no `<mujoco>`
/// tag (MuJoCo would fuse the fixed tool link away), a world root link, a `package://` OBJ
/// collision mesh, a COLLADA collision mesh in millimetres and a COLLADA visual. covsim checks
/// both mesh links, and MuJoCo's reading of covsim's in-memory copy (the COLLADA mesh as an OBJ
/// copy) has covsim's kinematics; the user's file is not touched.
#[test]
fn a_ros_layout_urdf_loads_untouched_and_its_fk_agrees_with_mujoco() {
    let dir = tempfile::tempdir().unwrap();
    let pkg = dir.path().join("src/arm_description");
    std::fs::create_dir_all(pkg.join("urdf")).unwrap();
    std::fs::create_dir_all(pkg.join("meshes")).unwrap();
    // A unit cube as OBJ, 8 vertices and 12 triangles.
    let mut obj: String = (0..8).map(|i| format!("v {} {} {}\n", i & 1, (i >> 1) & 1, (i >> 2) & 1)).collect();
    for f in [[1, 3, 2], [2, 3, 4], [5, 6, 7], [6, 8, 7], [1, 2, 5], [2, 6, 5], [3, 7, 4], [4, 7, 8], [1, 5, 3], [3, 5, 7], [2, 4, 6], [4, 8, 6]] {
        obj += &format!("f {} {} {}\n", f[0], f[1], f[2]);
    }
    std::fs::write(pkg.join("meshes/elbow.obj"), obj).unwrap();
    std::fs::write(pkg.join("meshes/upper_arm.dae"), "<COLLADA/>").unwrap();
    // The same cube as COLLADA triangles, 1000 mm of edge in a millimetre file.
    let corners: Vec<String> = (0..8).map(|i| format!("{} {} {}", (i & 1) * 1000, ((i >> 1) & 1) * 1000, ((i >> 2) & 1) * 1000)).collect();
    let triangles = "0 2 1 1 2 3 4 5 6 5 7 6 0 1 4 1 5 4 2 6 3 3 6 7 0 4 2 2 4 6 1 3 5 3 7 5";
    let dae = format!(
        r##"<COLLADA><asset><unit meter="0.001"/></asset><library_geometries><geometry id="g"><mesh>
<source id="p"><float_array count="24">{}</float_array></source><vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
<triangles count="12"><input semantic="VERTEX" source="#v" offset="0"/><p>{triangles}</p></triangles></mesh></geometry></library_geometries></COLLADA>"##,
        corners.join(" ")
    );
    std::fs::write(pkg.join("meshes/upper_arm_collision.dae"), dae).unwrap();
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf")).unwrap();
    let tag = text.find("  <mujoco>").unwrap();
    let end = text.find("</mujoco>").unwrap() + "</mujoco>".len();
    let stock = format!("{}{}", &text[..tag], &text[end..])
        .replacen(
            r#"<collision><origin xyz="0.15 0 0.1"/><geometry><box size="0.5 0.35 0.4"/></geometry></collision>"#,
            r#"<collision><origin xyz="-0.1 -0.175 -0.1"/><geometry><mesh filename="package://arm_description/meshes/elbow.obj" scale="0.5 0.35 0.4"/></geometry></collision>"#,
            1,
        )
        .replacen(
            r#"<collision><origin xyz="0 0 0.64"/><geometry><box size="0.25 0.3 1.5"/></geometry></collision>"#,
            r#"<collision><origin xyz="-0.125 -0.15 -0.11"/><geometry><mesh filename="package://arm_description/meshes/upper_arm_collision.dae" scale="0.25 0.3 1.5"/></geometry></collision>"#,
            1,
        )
        .replacen(
            r#"<link name="link_2">"#,
            r#"<link name="link_2"><visual><geometry><mesh filename="package://arm_description/meshes/upper_arm.dae"/></geometry></visual>"#,
            1,
        )
        .replacen(
            r#"<link name="base_link">"#,
            r#"<link name="world"/><joint name="world_joint" type="fixed"><parent link="world"/><child link="base_link"/></joint><link name="base_link">"#,
            1,
        );
    assert!(!stock.contains("<mujoco") && stock.contains("package://") && stock.contains(".dae"));
    let urdf = pkg.join("urdf/arm.urdf");
    std::fs::write(&urdf, &stock).unwrap();
    let arm = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
    assert_eq!(arm.root_link, "world");
    let checked = arm.checked_links();
    assert!(checked.contains(&"link_2".to_string()) && checked.contains(&"link_3".to_string()) && arm.unchecked_links.is_empty(), "{checked:?} {:?}", arm.unchecked_links);
    // The COLLADA hull is the box it replaced: 0.25 × 0.3 × 1.5 m about (0, 0, 0.64) in link_2.
    let hull = arm.shapes.iter().find(|s| s.link == "link_2").expect("link_2 has a shape");
    let covsim::robot::ShapeKind::ConvexHull { vertices, .. } = &hull.kind else { panic!("link_2's mesh became {:?}", hull.kind) };
    assert_eq!(vertices.len(), 8);
    for v in vertices.iter() {
        let p = hull.offset * v;
        let off = [(p.x.abs() - 0.125).abs(), (p.y.abs() - 0.15).abs(), ((p.z - 0.64).abs() - 0.75).abs()];
        assert!(off.iter().all(|d| *d < 1e-6), "corner {p}");
    }
    fk_of_urdf_agrees_with_mujoco(&urdf);
    assert_eq!(std::fs::read_to_string(&urdf).unwrap(), stock, "the user's file is not edited");
}

/// covsim's Newton–Euler dynamics (what the rapier cell's servo uses) against MuJoCo's M(q) and
/// bias forces (what the MuJoCo cell's servo uses) of the same URDF: at rest at 50 random
/// configurations, the torques for random accelerations agree, so both cells apply the same
/// control law to the same arm.
#[test]
fn newton_euler_torques_agree_with_mujocos_mass_matrix_and_gravity() {
    use covsim::sim::{JointEngine, MujocoEngine, ServoOptions, build_cell};
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280_rail.urdf");
    let arm = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
    let cell = build_cell(&RobotSource::urdf(&urdf), &arm, &ServoOptions::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let gravity = nalgebra::Vector3::new(0.0, 0.0, -9.81);
    let mut worst: f64 = 0.0;
    let mut scale: f64 = 0.0;
    for _ in 0..50 {
        let q: Vec<f64> = arm.joints.iter().map(|j| rng.random_range(j.lower..=j.upper)).collect();
        let a: Vec<f64> = (0..arm.dof()).map(|_| rng.random_range(-3.0..3.0)).collect();
        let mut engine = MujocoEngine::new(&cell, &q);
        let theirs = engine.computed_torques(&a);
        let ours = arm.inverse_dynamics(&q, &vec![0.0; arm.dof()], &a, &gravity);
        for (x, y) in ours.iter().zip(&theirs) {
            worst = worst.max((x - y).abs());
            scale = scale.max(y.abs());
        }
    }
    eprintln!("largest torque difference {worst:.3e} N·m (N) of torques up to {scale:.1}");
    assert!(worst < 1e-6 * scale, "{worst} against {scale}");
}

/// The velocity terms too: with random joint velocities and no acceleration, covsim's
/// Newton–Euler torques are MuJoCo's bias forces (Coriolis, centrifugal and gravity).
#[test]
fn newton_euler_velocity_terms_agree_with_mujocos_bias_forces() {
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280_rail.urdf");
    let arm = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
    let model = MjModel::from_xml(&urdf).expect("MuJoCo loads the URDF");
    let mut data = MjData::new(&model);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let gravity = nalgebra::Vector3::new(0.0, 0.0, -9.81);
    let (mut worst, mut scale): (f64, f64) = (0.0, 0.0);
    for _ in 0..50 {
        let q: Vec<f64> = arm.joints.iter().map(|j| rng.random_range(j.lower..=j.upper)).collect();
        let qd: Vec<f64> = (0..arm.dof()).map(|_| rng.random_range(-1.5..1.5)).collect();
        data.qpos_mut().copy_from_slice(&q);
        data.qvel_mut().copy_from_slice(&qd);
        data.forward();
        let ours = arm.inverse_dynamics(&q, &qd, &vec![0.0; arm.dof()], &gravity);
        for (x, y) in ours.iter().zip(data.qfrc_bias()) {
            worst = worst.max((x - y).abs());
            scale = scale.max(y.abs());
        }
    }
    eprintln!("largest bias difference {worst:.3e} of biases up to {scale:.1}");
    assert!(worst < 1e-6 * scale, "{worst} against {scale}");
}

/// A 7-axis arm (the shipped arm on its rail) with two gripper fingers on prismatic joints off
/// the root → tool chain: the fingers are held at zero, in covsim's model and in MuJoCo's
/// reading alike, so MuJoCo has the chain's 7 degrees of freedom, the FK agrees, and the
/// fingers' boxes are checked on the flange.
#[test]
fn gripper_fingers_off_the_chain_are_held_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280_rail.urdf")).unwrap();
    let finger = |side: &str, y: f64| {
        format!(
            r#"<link name="finger_{side}"><inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial><collision><geometry><box size="0.02 0.02 0.08"/></geometry></collision></link>
  <joint name="finger_{side}_joint" type="prismatic"><parent link="link_6"/><child link="finger_{side}"/><origin xyz="0.05 {y} 0"/><axis xyz="0 1 0"/><limit lower="-0.04" upper="0.04" effort="10" velocity="0.1"/></joint>
"#
        )
    };
    let urdf = dir.path().join("gripper.urdf");
    std::fs::write(&urdf, text.replacen("</robot>", &format!("{}{}</robot>", finger("left", 0.12), finger("right", -0.12)), 1)).unwrap();
    let arm = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
    assert_eq!(arm.dof(), 7);
    assert_eq!(arm.held_joints, ["finger_left_joint", "finger_right_joint"]);
    assert!(arm.unchecked_links.is_empty(), "{:?}", arm.unchecked_links);
    let on_flange: Vec<Option<usize>> = arm.shapes.iter().filter(|s| s.link.starts_with("finger")).map(|s| s.joint).collect();
    assert_eq!(on_flange, [Some(6), Some(6)]);
    fk_of_urdf_agrees_with_mujoco(&urdf);
    let cell = covsim::sim::build_cell(&RobotSource::urdf(&urdf), &arm, &covsim::sim::ServoOptions::default()).expect("MuJoCo has the chain's joints only");
    assert_eq!(cell.qpos_address.len(), 7);
}

/// The tool as scene data: the shipped arm with its gun and nozzle links taken out, and the
/// nozzle mounted back by `robot.tool` on the flange where the URDF had it (0.35 m along x).
/// covsim's tool pose is the shipped arm's, the gun becomes a cylinder from the flange to the
/// nozzle, MuJoCo's reading agrees, and a tool link the URDF already has is refused.
#[test]
fn a_tool_mounted_from_the_scene_is_the_nozzle_the_urdf_had() {
    use covsim::robot::{ShapeKind, ToolMount};
    let dir = tempfile::tempdir().unwrap();
    let shipped_urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf");
    let text = std::fs::read_to_string(&shipped_urdf).unwrap();
    let cut = |s: &str, from: &str, to: &str| {
        let a = s.find(from).unwrap();
        let b = a + s[a..].find(to).unwrap() + to.len();
        format!("{}{}", &s[..a], &s[b..])
    };
    let bare = cut(&cut(&cut(&cut(&text, "<link name=\"gun\">", "</link>"), "<link name=\"nozzle\"/>", "/>"), "<joint name=\"flange_gun\"", "</joint>"), "<joint name=\"gun_nozzle\"", "</joint>");
    assert!(!bare.contains("<link name=\"nozzle\"") && !bare.contains("<link name=\"gun\">"));
    let urdf = dir.path().join("bare.urdf");
    std::fs::write(&urdf, &bare).unwrap();
    let source = RobotSource {
        tool: Some(ToolMount {
            parent_link: "link_6".into(),
            xyz_m: [0.35, 0.0, 0.0],
            rpy_deg: [0.0; 3],
            gun_radius_m: 0.05,
        }),
        ..RobotSource::urdf(&urdf)
    };
    let ours = RobotModel::from_source(&source, "nozzle").unwrap();
    let shipped = RobotModel::from_urdf(&shipped_urdf, "nozzle").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..50 {
        let q: Vec<f64> = shipped.joints.iter().map(|j| rng.random_range(j.lower..=j.upper)).collect();
        let (a, b) = (ours.tool_pose(&q), shipped.tool_pose(&q));
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-9 && a.rotation.angle_to(&b.rotation) < 1e-9);
    }
    let gun: Vec<_> = ours.shapes.iter().filter(|s| s.link == "nozzle").collect();
    let [gun] = gun[..] else { panic!("{gun:?}") };
    assert!(matches!(gun.kind, ShapeKind::Cylinder { radius, half_length } if radius == 0.05 && (half_length - 0.175).abs() < 1e-12), "{:?}", gun.kind);
    // In the flange's frame the cylinder's centre is halfway to the nozzle, its axis along x.
    assert!((gun.offset.translation.vector - nalgebra::Vector3::new(0.175, 0.0, 0.0)).norm() < 1e-9, "{}", gun.offset.translation.vector);
    assert!((gun.offset.rotation * nalgebra::Vector3::z()).x.abs() > 1.0 - 1e-9);
    let xml = covsim::sim::mujoco_urdf(&source, "nozzle", &[]).unwrap();
    let model = MjModel::from_xml_string(&xml).expect("MuJoCo loads the URDF with the tool");
    let nozzle = model.name_to_id(MjtObjBase::mjOBJ_BODY, "nozzle").expect("the nozzle body is there");
    let mut data = MjData::new(&model);
    let q = [0.3, -0.2, 0.4, 0.5, -0.6, 0.7];
    data.qpos_mut().copy_from_slice(&q);
    data.forward();
    let theirs = nalgebra::Vector3::from(data.xpos()[nozzle]);
    assert!((ours.tool_pose(&q).translation.vector - theirs).norm() < 1e-6);
    // A tool link the URDF already has is refused, naming it.
    let e = RobotModel::from_source(&RobotSource { urdf: shipped_urdf, ..source }, "nozzle").unwrap_err().to_string();
    assert!(e.contains("already has a link 'nozzle'"), "{e}");
}
