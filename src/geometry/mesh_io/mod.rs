//! Reading part meshes from OBJ, STL (ASCII and binary), PLY (ASCII and binary), COLLADA (`.dae`,
//! robot description packages' meshes) and the authors' NPZ (`mesh_vertices`, `mesh_faces`), and
//! writing OBJ.
//!
//! The format follows the file extension. Readers return raw vertices and faces; [`read_mesh`]
//! converts them to metres and validates them into a [`TriMesh`], naming the file in every error.

mod dae;
#[cfg(test)]
pub(crate) use dae::tests as dae_tests;
mod npz;
mod obj;
mod ply;
mod stl;

use std::path::{Path, PathBuf};

use nalgebra::Point3;

use super::mesh::{DegenerateFaces, MeshError, TriMesh};
use crate::atomic_write::write_atomically;
use crate::units::LengthUnit;

pub use dae::ColladaMesh;
pub use obj::write_obj;

/// An error reading or writing a mesh file, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshFileError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The extension names no supported format.
    #[error("{path}: unsupported mesh format (expected .obj, .stl, .ply, .dae or .npz)", path = path.display())]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
    },
    /// The file is not valid in its format.
    #[error("{path}{at}: {message}", path = path.display(),
            at = line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// One-based line, where the format is textual and the parser knows it.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// The file parsed but its geometry is unusable.
    #[error("{path}: {source}", path = path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with the geometry.
        source: MeshError,
    },
}

/// How to interpret a mesh file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MeshReadOptions {
    /// The unit the file's coordinates are in (PaintNet meshes are in millimetres). A COLLADA
    /// file states its own (`<unit meter>`, metres when absent), which wins.
    pub unit: LengthUnit,
    /// What to do with degenerate triangles.
    pub degenerate_faces: DegenerateFaces,
}

impl Default for MeshReadOptions {
    fn default() -> Self {
        Self {
            unit: LengthUnit::Millimetre,
            degenerate_faces: DegenerateFaces::Reject,
        }
    }
}

/// A format reader's output before validation: vertices in file units and faces.
struct RawMesh {
    vertices: Vec<Point3<f64>>,
    faces: Vec<[u64; 3]>,
}

/// A format reader's error: a message and, for text formats, the line.
#[derive(Debug)]
struct ParseError {
    line: Option<usize>,
    message: String,
}

impl ParseError {
    fn new(message: impl Into<String>) -> Self {
        Self {
            line: None,
            message: message.into(),
        }
    }

    /// The error as the file at `path` gives it.
    fn in_file(self, path: &Path) -> MeshFileError {
        MeshFileError::Parse {
            path: path.into(),
            line: self.line,
            message: self.message,
        }
    }
}

/// Reads a mesh (format by extension: `.obj`, `.stl`, `.ply`, `.dae`, `.npz`) into metres.
pub fn read_mesh(path: &Path, options: &MeshReadOptions) -> Result<TriMesh, MeshFileError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let bytes = read_file(path)?;
    let raw = match ext.as_deref() {
        Some("obj") => obj::parse(&bytes),
        Some("stl") => stl::parse(&bytes),
        Some("ply") => ply::parse(&bytes),
        Some("npz") => npz::parse(&bytes),
        Some("dae") => dae::parse(&bytes),
        _ => return Err(MeshFileError::UnsupportedFormat { path: path.into() }),
    }
    .map_err(|e| e.in_file(path))?;
    let invalid = |source| MeshFileError::Invalid {
        path: path.into(),
        source,
    };
    let vertex_count = raw.vertices.len();
    let faces = raw
        .faces
        .iter()
        .enumerate()
        .map(|(face, f)| {
            let mut out = [0u32; 3];
            for (o, &v) in out.iter_mut().zip(f) {
                *o = u32::try_from(v)
                    .ok()
                    .filter(|&v| (v as usize) < vertex_count)
                    .ok_or(MeshError::IndexOutOfRange {
                        face,
                        vertex: v,
                        vertex_count,
                    })?;
            }
            Ok(out)
        })
        .collect::<Result<Vec<_>, MeshError>>()
        .map_err(invalid)?;
    let k = if ext.as_deref() == Some("dae") { 1.0 } else { options.unit.metres_per_unit() };
    let vertices = raw.vertices.into_iter().map(|p| p * k).collect();
    TriMesh::with_degenerate_faces(vertices, faces, options.degenerate_faces).map_err(invalid)
}

/// Reads a COLLADA file with its faces' colours (in metres, by the file's own unit); the
/// colours are what [`read_mesh`] drops.
pub fn read_collada(path: &Path) -> Result<ColladaMesh, MeshFileError> {
    dae::parse_collada(&read_file(path)?).map_err(|e| e.in_file(path))
}

/// The bytes of the mesh file at `path`.
fn read_file(path: &Path) -> Result<Vec<u8>, MeshFileError> {
    std::fs::read(path).map_err(|source| MeshFileError::Io {
        path: path.into(),
        source,
    })
}

/// Writes a mesh as OBJ in the given unit, atomically.
pub fn save_obj(mesh: &TriMesh, path: &Path, unit: LengthUnit) -> Result<(), MeshFileError> {
    write_atomically(path, |w| write_obj(mesh, unit, w)).map_err(|source| MeshFileError::Io {
        path: path.into(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write(dir: &Path, name: &str, content: &[u8]) -> PathBuf {
        let p = dir.join(name);
        std::fs::File::create(&p)
            .unwrap()
            .write_all(content)
            .unwrap();
        p
    }

    const TETRA_OBJ: &str = "# tetrahedron\nv 0 0 0\nv 1000 0 0\nv 0 1000 0\nv 0 0 1000\n\
                             f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

    fn tetra_area_m2() -> f64 {
        1.5 + 3f64.sqrt() / 2.0
    }

    #[test]
    fn obj_round_trip_in_millimetres() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "t.obj", TETRA_OBJ.as_bytes());
        let m = read_mesh(&p, &MeshReadOptions::default()).unwrap();
        assert_eq!(m.num_faces(), 4);
        assert!((m.total_area() - tetra_area_m2()).abs() < 1e-12);
        let out = dir.path().join("out.obj");
        save_obj(&m, &out, LengthUnit::Millimetre).unwrap();
        let back = read_mesh(&out, &MeshReadOptions::default()).unwrap();
        assert_eq!(back.faces(), m.faces());
        for (a, b) in back.vertices().iter().zip(m.vertices()) {
            assert!((a - b).norm() < 1e-12);
        }
    }

    #[test]
    fn obj_quads_are_triangulated_and_objects_merged() {
        let dir = tempfile::tempdir().unwrap();
        let text = "o a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\no b\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf 5 6 7\n";
        let p = write(dir.path(), "q.obj", text.as_bytes());
        let opts = MeshReadOptions {
            unit: LengthUnit::Metre,
            ..Default::default()
        };
        let m = read_mesh(&p, &opts).unwrap();
        assert_eq!(m.num_faces(), 3);
        assert!((m.total_area() - 1.5).abs() < 1e-12);
    }

    fn tetra_stl_binary() -> Vec<u8> {
        let v = [
            [0.0f32, 0.0, 0.0],
            [1000.0, 0.0, 0.0],
            [0.0, 1000.0, 0.0],
            [0.0, 0.0, 1000.0],
        ];
        let faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        let mut b = vec![0u8; 80];
        b.extend_from_slice(&(faces.len() as u32).to_le_bytes());
        for f in faces {
            b.extend_from_slice(&[0u8; 12]);
            for i in f {
                for c in v[i] {
                    b.extend_from_slice(&c.to_le_bytes());
                }
            }
            b.extend_from_slice(&[0u8; 2]);
        }
        b
    }

    #[test]
    fn stl_binary_and_ascii() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "t.stl", &tetra_stl_binary());
        let m = read_mesh(&p, &MeshReadOptions::default()).unwrap();
        assert_eq!(m.num_faces(), 4);
        assert_eq!(m.vertices().len(), 4, "shared corners are merged");
        assert!((m.total_area() - tetra_area_m2()).abs() < 1e-9);

        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n\
                     endloop\nendfacet\nendsolid t\n";
        let p = write(dir.path(), "a.stl", ascii.as_bytes());
        let opts = MeshReadOptions {
            unit: LengthUnit::Metre,
            ..Default::default()
        };
        let m = read_mesh(&p, &opts).unwrap();
        assert_eq!(m.num_faces(), 1);
        assert!((m.total_area() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn ply_ascii_and_binary() {
        let dir = tempfile::tempdir().unwrap();
        let ascii = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                     property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
                     0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        let p = write(dir.path(), "s.ply", ascii.as_bytes());
        let opts = MeshReadOptions {
            unit: LengthUnit::Metre,
            ..Default::default()
        };
        let m = read_mesh(&p, &opts).unwrap();
        assert_eq!(m.num_faces(), 2, "a quad becomes two triangles");
        assert!((m.total_area() - 1.0).abs() < 1e-12);

        let mut bin =
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\n\
                        property double y\nproperty double z\nelement face 1\n\
                        property list uchar uint vertex_index\nend_header\n"
                .to_vec();
        for c in [0.0f64, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0, 0.0] {
            bin.extend_from_slice(&c.to_le_bytes());
        }
        bin.push(3);
        for i in [0u32, 1, 2] {
            bin.extend_from_slice(&i.to_le_bytes());
        }
        let p = write(dir.path(), "b.ply", &bin);
        let m = read_mesh(&p, &opts).unwrap();
        assert!((m.total_area() - 2.0).abs() < 1e-12);
    }

    /// An NPY file written by hand: magic, version 1.0, a padded header dict, little-endian data.
    fn npy(descr: &str, shape: (usize, usize), data: &[u8]) -> Vec<u8> {
        let mut header = format!(
            "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({}, {}), }}",
            shape.0, shape.1
        );
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(data);
        out
    }

    fn npz(arrays: &[(&str, Vec<u8>)]) -> Vec<u8> {
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        for (name, bytes) in arrays {
            zip.start_file(*name, options).unwrap();
            zip.write_all(bytes).unwrap();
        }
        zip.finish().unwrap().into_inner()
    }

    #[test]
    fn npz_with_mesh_arrays() {
        let dir = tempfile::tempdir().unwrap();
        let vertices: Vec<u8> = [0.0f32, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 100.0, 0.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let faces: Vec<u8> = [0i64, 1, 2].iter().flat_map(|v| v.to_le_bytes()).collect();
        let bytes = npz(&[
            ("mesh_vertices.npy", npy("<f4", (3, 3), &vertices)),
            ("mesh_faces.npy", npy("<i8", (1, 3), &faces)),
        ]);
        let p = write(dir.path(), "sample.npz", &bytes);
        let mesh = read_mesh(&p, &MeshReadOptions::default()).unwrap();
        assert_eq!(mesh.num_faces(), 1);
        assert!(
            (mesh.total_area() - 0.005).abs() < 1e-12,
            "half of 0.1 m × 0.1 m"
        );
        let e = error_text("other.npz", &npz(&[("traj.npy", npy("<f8", (0, 3), &[]))]));
        assert!(e.contains("mesh_vertices"), "{e}");
    }

    fn error_text(name: &str, content: &[u8]) -> String {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), name, content);
        let e = read_mesh(&p, &MeshReadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains(name), "error names the file: {e}");
        e
    }

    #[test]
    fn missing_file_is_named() {
        let e = read_mesh(
            Path::new("/nonexistent/part.obj"),
            &MeshReadOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("/nonexistent/part.obj") && e.contains("No such file"),
            "{e}"
        );
    }

    #[test]
    fn bad_meshes_give_named_errors() {
        assert!(error_text("empty.obj", b"# nothing\n").contains("no triangles"));
        assert!(
            error_text("nan.obj", b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n").contains("non-finite")
        );
        assert!(
            error_text("inf.obj", b"v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n").contains("non-finite")
        );
        assert!(
            error_text("deg.obj", b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n").contains("degenerate")
        );
        assert!(
            error_text("range.obj", b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 9\n").contains("vertex")
        );
        assert!(error_text("part.step", b"ISO-10303-21;").contains("unsupported mesh format"));
        assert!(error_text("junk.stl", b"not an stl").contains("junk.stl"));
        let e = error_text(
            "bad.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\nabc\n",
        );
        assert!(e.contains("bad.ply"), "{e}");
    }
}
