//! What the rerun log draws of a robot: each modelled link's visual meshes (STL, OBJ, PLY,
//! COLLADA), placed where the link rides, coloured by the COLLADA file's materials or the URDF's
//! `<material>`.
//!
//! Read only when a log is written, not with the model: visual meshes are often far larger than
//! collision meshes and nothing else needs them. A link whose visuals are primitives or could not
//! be read is drawn by its collision shapes instead; [`RobotVisuals::not_drawn`] says which and
//! why, and the log shows that text.

use nalgebra::Isometry3;

use super::link_mesh::{URDF_MESH_OPTIONS, resolve_mesh_uri};
use super::urdf_reader::pose_of;
use super::{RobotModel, RobotSource};
use crate::geometry::{read_collada, read_mesh};

/// The colour of a visual that states none (covsim's robot orange), RGBA.
pub const DEFAULT_LINK_COLOR: [u8; 4] = [230, 140, 30, 255];

/// One visual mesh of a link, in the link's visual frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkVisual {
    /// The link.
    pub link: String,
    /// The movable joint whose frame carries it (none: the root frame).
    pub joint: Option<usize>,
    /// The visual's frame in that joint's frame.
    pub offset: Isometry3<f64>,
    /// Vertices, m, scaled by the URDF's `scale`.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles.
    pub triangles: Vec<[u32; 3]>,
    /// One colour per vertex, RGBA.
    pub vertex_colors: Vec<[u8; 4]>,
}

/// A robot's visual meshes and the links drawn otherwise.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RobotVisuals {
    /// The meshes read.
    pub meshes: Vec<LinkVisual>,
    /// Links with a visual that is not drawn as a mesh, and why.
    pub not_drawn: Vec<(String, String)>,
}

impl RobotVisuals {
    /// Whether `link` is drawn by its visual meshes.
    pub fn draws(&self, link: &str) -> bool {
        self.meshes.iter().any(|m| m.link == link)
    }
}

fn to_u8(c: [f32; 4]) -> [u8; 4] {
    c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// The visual meshes of `model`'s links as `source` describes them. Reading never fails the
/// caller: a visual that cannot be read is listed in `not_drawn`.
pub fn robot_visuals(source: &RobotSource, model: &RobotModel) -> RobotVisuals {
    let mut out = RobotVisuals::default();
    let robot = match source.read(&model.tool_link) {
        Ok(r) => r,
        Err(e) => {
            out.not_drawn.push((model.root_link.clone(), format!("the URDF could not be read again: {e}")));
            return out;
        }
    };
    let named_color = |name: &str| {
        robot
            .materials
            .iter()
            .find(|m| m.name == name)
            .and_then(|m| m.color.as_ref())
            .map(|c| c.rgba.map(|v| v as f32))
    };
    for frame in &model.link_frames {
        let Some(link) = robot.links.iter().find(|l| l.name == frame.link) else { continue };
        let mut link_meshes = Vec::new();
        for visual in &link.visual {
            let urdf_rs::Geometry::Mesh { filename, scale } = &visual.geometry else {
                out.not_drawn.push((link.name.clone(), "a primitive visual: drawn by its collision shapes".into()));
                link_meshes.clear();
                break;
            };
            let urdf_color = visual.material.as_ref().and_then(|m| m.color.as_ref().map(|c| c.rgba.map(|v| v as f32)).or_else(|| named_color(&m.name)));
            let read = resolve_mesh_uri(filename, &source.urdf, &source.packages).map_err(|e| e.to_string()).and_then(|file| {
                let is_dae = file.extension().is_some_and(|e| e.eq_ignore_ascii_case("dae"));
                if is_dae {
                    read_collada(&file).map(|m| (m.vertices, m.faces, m.face_colors)).map_err(|e| e.to_string())
                } else {
                    read_mesh(&file, &URDF_MESH_OPTIONS).map(|m| (m.vertices().to_vec(), m.faces().to_vec(), Vec::new())).map_err(|e| e.to_string())
                }
            });
            let (vertices, faces, face_colors) = match read {
                Ok(mesh) => mesh,
                Err(e) => {
                    out.not_drawn.push((link.name.clone(), format!("visual mesh not read ({e}): drawn by its collision shapes")));
                    link_meshes.clear();
                    break;
                }
            };
            let s = scale.as_ref().map_or([1.0; 3], |s| [s[0], s[1], s[2]]);
            let fallback = urdf_color.map_or(DEFAULT_LINK_COLOR, to_u8);
            // A vertex takes the colour of the last face using it: COLLADA primitives of other
            // materials have vertices of their own (the reader adds each primitive's).
            let mut vertex_colors = vec![fallback; vertices.len()];
            for (f, c) in faces.iter().zip(&face_colors) {
                if let Some(c) = c {
                    for &v in f {
                        vertex_colors[v as usize] = to_u8(*c);
                    }
                }
            }
            link_meshes.push(LinkVisual {
                link: link.name.clone(),
                joint: frame.joint,
                offset: frame.offset * pose_of(&visual.origin),
                vertices: vertices.iter().map(|v| [(v.x * s[0]) as f32, (v.y * s[1]) as f32, (v.z * s[2]) as f32]).collect(),
                triangles: faces,
                vertex_colors,
            });
        }
        out.meshes.extend(link_meshes);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::link_mesh::tests::cube_stl;

    #[test]
    fn mesh_visuals_are_read_coloured_and_placed_and_the_rest_named() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("body.stl"), cube_stl(1.0)).unwrap();
        std::fs::write(dir.path().join("paint.dae"), crate::geometry::mesh_io::dae_tests::cube_dae(1000.0, [0.0; 3], 0.001)).unwrap();
        let urdf = dir.path().join("arm.urdf");
        std::fs::write(
            &urdf,
            r#"<robot name="a">
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="base"><visual><origin xyz="0 0 1"/><geometry><mesh filename="body.stl" scale="0.1 0.1 0.1"/></geometry><material name="grey"/></visual></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="arm"><visual><geometry><mesh filename="paint.dae"/></geometry></visual></link>
  <joint name="j2" type="fixed"><parent link="arm"/><child link="nozzle"/><origin xyz="1 0 0"/></joint>
  <link name="nozzle"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
  <joint name="j3" type="fixed"><parent link="nozzle"/><child link="lamp"/></joint>
  <link name="lamp"><visual><geometry><mesh filename="missing.stl"/></geometry></visual></link>
</robot>"#,
        )
        .unwrap();
        let model = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
        let visuals = robot_visuals(&RobotSource::urdf(&urdf), &model);
        assert!(visuals.draws("base") && visuals.draws("arm") && !visuals.draws("nozzle") && !visuals.draws("lamp"), "{visuals:?}");
        let base = visuals.meshes.iter().find(|m| m.link == "base").unwrap();
        assert_eq!(base.vertex_colors[0], [128, 128, 128, 255], "the URDF material by name");
        assert!(base.vertices.iter().all(|v| v.iter().all(|c| (0.0..=0.1 + 1e-6).contains(c))), "scaled by the URDF");
        assert_eq!(base.offset.translation.vector.z, 1.0);
        let arm = visuals.meshes.iter().find(|m| m.link == "arm").unwrap();
        assert_eq!((arm.joint, arm.vertex_colors[0]), (Some(0), [204, 26, 26, 255]), "the COLLADA material");
        let reasons: Vec<&str> = visuals.not_drawn.iter().map(|(l, _)| l.as_str()).collect();
        assert_eq!(reasons, ["nozzle", "lamp"], "{:?}", visuals.not_drawn);
        assert!(visuals.not_drawn[1].1.contains("missing.stl"), "{:?}", visuals.not_drawn);
    }
}
