//! The mesh collision geometry of a URDF link: its URI resolved to a file (`package://`,
//! `file://`, or a path relative to the URDF), read (STL, OBJ, PLY, COLLADA; metres, as URDF
//! meshes are, a COLLADA file by its own unit), scaled, and reduced to its convex hull's
//! vertices.
//!
//! A hull, not the triangles: the check asks whether a link's volume meets the part, and a
//! link's collision mesh is a closed shell that a hull bounds from outside, so a hull never
//! misses a contact the mesh has; it may report one in a concavity of the link (a link's
//! collision mesh rarely has deep ones, and a false alarm is the safe side for a validation
//! tool). parry's hull is also what rapier's cell uses.

use std::path::{Path, PathBuf};

use nalgebra::Point3;

use crate::geometry::{DegenerateFaces, MeshReadOptions, read_mesh};
use crate::units::LengthUnit;

/// Where `package://NAME/…` URIs are looked up, in order (then the folders above the URDF).
#[derive(Debug, Clone, PartialEq)]
pub struct PackagePaths {
    /// Folders holding package folders (`DIR/NAME/…`), first; a scene's `robot.package_paths`.
    pub dirs: Vec<PathBuf>,
    /// Then the folders of the `ROS_PACKAGE_PATH` environment variable.
    pub ros_package_path: bool,
}

impl Default for PackagePaths {
    /// `ROS_PACKAGE_PATH`, then the folders above the URDF.
    fn default() -> Self {
        Self::with_dirs(Vec::new())
    }
}

impl PackagePaths {
    /// The scene's folders, then `ROS_PACKAGE_PATH`, then the folders above the URDF.
    pub fn with_dirs(dirs: Vec<PathBuf>) -> Self {
        Self { dirs, ros_package_path: true }
    }
}

/// Why a link's mesh could not be used.
#[derive(Debug, Clone, PartialEq)]
pub enum MeshProblem {
    /// The URI names no file covsim can find.
    Unresolved(String),
    /// The file could not be read as a mesh.
    Unreadable(String),
}

impl std::fmt::Display for MeshProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Unresolved(m) | Self::Unreadable(m) => f.write_str(m),
        }
    }
}

/// The file a mesh URI of the URDF at `urdf` names: `package://NAME/rest` through `packages`
/// (then the folders above the URDF, where a description package keeps its `urdf/` folder),
/// `file://` absolute paths, and other paths relative to the URDF's folder.
pub fn resolve_mesh_uri(uri: &str, urdf: &Path, packages: &PackagePaths) -> Result<PathBuf, MeshProblem> {
    let here = urdf.parent().unwrap_or(Path::new("."));
    if let Some(rest) = uri.strip_prefix("package://") {
        let (name, inner) = rest.split_once('/').ok_or_else(|| MeshProblem::Unresolved(format!("'{uri}' names no file inside its package")))?;
        let mut roots: Vec<PathBuf> = packages.dirs.clone();
        if packages.ros_package_path
            && let Some(ros) = std::env::var_os("ROS_PACKAGE_PATH")
        {
            roots.extend(std::env::split_paths(&ros));
        }
        // A package folder beside or above the URDF: `…/NAME/urdf/robot.urdf` has `…` as a
        // root; a URDF kept beside its package folder (`DIR/robot.urdf`, `DIR/NAME/…`) has DIR.
        roots.extend(here.ancestors().map(Path::to_path_buf));
        let candidates: Vec<PathBuf> = roots.iter().map(|r| r.join(name).join(inner)).collect();
        return candidates.iter().find(|c| c.is_file()).cloned().ok_or_else(|| {
            MeshProblem::Unresolved(format!(
                "'{uri}': package '{name}' not found with that file (looked in {}); list its parent folder in the scene's robot.package_paths or ROS_PACKAGE_PATH",
                roots.iter().map(|r| r.display().to_string()).collect::<Vec<_>>().join(", ")
            ))
        });
    }
    let path = match uri.strip_prefix("file://") {
        Some(absolute) => PathBuf::from(absolute),
        None => here.join(uri),
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(MeshProblem::Unresolved(format!("'{uri}': no file {}", path.display())))
    }
}

/// How a URDF's mesh files are read: in metres (a COLLADA file by its own unit), degenerate
/// triangles dropped (they carry no volume or surface).
pub const URDF_MESH_OPTIONS: MeshReadOptions = MeshReadOptions {
    unit: LengthUnit::Metre,
    degenerate_faces: DegenerateFaces::Drop,
};

/// The convex hull's vertices of the mesh at `file`, scaled per axis by `scale`, in the
/// link's collision frame (metres).
pub fn hull_vertices(file: &Path, scale: [f64; 3]) -> Result<Vec<Point3<f64>>, MeshProblem> {
    let mesh = read_mesh(file, &URDF_MESH_OPTIONS).map_err(|e| MeshProblem::Unreadable(e.to_string()))?;
    let points: Vec<parry3d::math::Vector> = mesh
        .vertices()
        .iter()
        .map(|p| parry3d::math::Vector::new((p.x * scale[0]) as f32, (p.y * scale[1]) as f32, (p.z * scale[2]) as f32))
        .collect();
    let hull = parry3d::shape::ConvexPolyhedron::from_convex_hull(&points)
        .ok_or_else(|| MeshProblem::Unreadable(format!("{}: its vertices span no volume (a flat or empty mesh has no hull)", file.display())))?;
    Ok(hull.points().iter().map(|p| Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z))).collect())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A binary STL of the unit cube's 12 triangles, scaled by `size`.
    pub(crate) fn cube_stl(size: f64) -> Vec<u8> {
        let v = |i: usize| [(i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32].map(|c| c * size as f32);
        let faces = [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]];
        let mut out = vec![0u8; 80];
        out.extend((faces.len() as u32).to_le_bytes());
        for f in faces {
            out.extend([0u8; 12]);
            for i in f {
                for c in v(i) {
                    out.extend(c.to_le_bytes());
                }
            }
            out.extend([0u8; 2]);
        }
        out
    }

    #[test]
    fn package_uris_resolve_through_the_scene_dirs_then_the_folders_above_the_urdf() {
        let dir = tempfile::tempdir().unwrap();
        let pkg = dir.path().join("src/arm_description");
        std::fs::create_dir_all(pkg.join("urdf")).unwrap();
        std::fs::create_dir_all(pkg.join("meshes")).unwrap();
        std::fs::write(pkg.join("meshes/link.stl"), cube_stl(1.0)).unwrap();
        let urdf = pkg.join("urdf/arm.urdf");
        let none = PackagePaths {
            dirs: Vec::new(),
            ros_package_path: false,
        };
        // Found above the URDF: src/ holds the package folder.
        assert_eq!(resolve_mesh_uri("package://arm_description/meshes/link.stl", &urdf, &none).unwrap(), dir.path().join("src/arm_description/meshes/link.stl"));
        // A scene dir comes first.
        let other = dir.path().join("other");
        std::fs::create_dir_all(other.join("arm_description/meshes")).unwrap();
        std::fs::write(other.join("arm_description/meshes/link.stl"), cube_stl(2.0)).unwrap();
        let scene = PackagePaths::with_dirs(vec![other.clone()]);
        assert_eq!(resolve_mesh_uri("package://arm_description/meshes/link.stl", &urdf, &scene).unwrap(), other.join("arm_description/meshes/link.stl"));
        // Relative to the URDF, and file://.
        assert!(resolve_mesh_uri("../meshes/link.stl", &urdf, &none).is_ok());
        let absolute = format!("file://{}", pkg.join("meshes/link.stl").display());
        assert!(resolve_mesh_uri(&absolute, &urdf, &none).is_ok());
        // An unknown package is named with where it was looked for.
        let e = resolve_mesh_uri("package://gripper/meshes/x.stl", &urdf, &none).unwrap_err().to_string();
        assert!(e.contains("package 'gripper'") && e.contains("robot.package_paths"), "{e}");
    }

    #[test]
    fn a_scaled_cubes_hull_has_its_eight_corners() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("c.stl");
        std::fs::write(&file, cube_stl(1.0)).unwrap();
        let hull = hull_vertices(&file, [0.1, 0.2, 0.3]).unwrap();
        assert_eq!(hull.len(), 8, "{hull:?}");
        let max = hull.iter().fold([0.0f64; 3], |m, p| [m[0].max(p.x), m[1].max(p.y), m[2].max(p.z)]);
        assert!((max[0] - 0.1).abs() < 1e-6 && (max[1] - 0.2).abs() < 1e-6 && (max[2] - 0.3).abs() < 1e-6, "{max:?}");
        // The same cube as COLLADA in millimetres, placed 1 m along x by its node.
        let dae = dir.path().join("c.dae");
        std::fs::write(&dae, crate::geometry::mesh_io::dae_tests::cube_dae(1000.0, [1000.0, 0.0, 0.0], 0.001)).unwrap();
        let hull = hull_vertices(&dae, [0.1, 0.2, 0.3]).unwrap();
        assert_eq!(hull.len(), 8, "{hull:?}");
        let min_x = hull.iter().map(|p| p.x).fold(f64::MAX, f64::min);
        assert!((min_x - 0.1).abs() < 1e-6, "{hull:?}");
    }
}
