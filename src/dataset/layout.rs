//! The PaintNet/MaskPlanner dataset layout on disk, read the same way for covsim's generated
//! benchmark and for the real datasets:
//!
//! ```text
//! ROOT/<category>/train_split.json     ["id", ...]   (ids may also be numbers)
//! ROOT/<category>/test_split.json
//! ROOT/<category>/geometry_shift.json  covsim's geometry-shift split of the test set (optional)
//! ROOT/<category>/<id>/<id>.obj        mesh, millimetres
//! ROOT/<category>/<id>/trajectory.txt  PaintNet trajectory, millimetres
//! ROOT/<category>/<id>/pointcloud.npy  covsim's cached point cloud (optional): float32 (N, 3),
//!                                       normalised by the category scale
//! ROOT/<category>/<id>/part.json       covsim's generator parameters (optional)
//! ```

use std::path::{Path, PathBuf};

use super::splits::GeometryShift;
use crate::geometry::{MeshFileError, MeshReadOptions, TriMesh, read_mesh};
use crate::trajectory::{PathFileError, Trajectory, read_path};
use crate::units::LengthUnit;

/// An error reading or writing a dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A JSON file is malformed.
    #[error("{path}: {message}", path = path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The folder holds no category with split files.
    #[error("{path}: no category folder with train_split.json or test_split.json", path = path.display())]
    NoCategories {
        /// The dataset root.
        path: PathBuf,
    },
    /// A mesh failed to load.
    #[error(transparent)]
    Mesh(#[from] MeshFileError),
    /// A trajectory failed to load.
    #[error(transparent)]
    Path(#[from] PathFileError),
}

/// One category folder of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct CategoryDir {
    /// The folder.
    pub dir: PathBuf,
    /// Its name (the category's, for covsim's datasets).
    pub name: String,
    /// Training ids.
    pub train: Vec<String>,
    /// Test ids.
    pub test: Vec<String>,
    /// covsim's geometry-shift split, where present.
    pub geometry_shift: Option<GeometryShift>,
}

/// A sample: the part's mesh and its demonstration, both in metres.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The id.
    pub id: String,
    /// The mesh.
    pub mesh: TriMesh,
    /// The demonstration.
    pub trajectory: Trajectory,
}

impl CategoryDir {
    /// The folder of sample `id`.
    pub fn sample_dir(&self, id: &str) -> PathBuf {
        self.dir.join(id)
    }

    /// The mesh file of sample `id`.
    pub fn mesh_path(&self, id: &str) -> PathBuf {
        self.dir.join(id).join(format!("{id}.obj"))
    }

    /// The trajectory file of sample `id`.
    pub fn trajectory_path(&self, id: &str) -> PathBuf {
        self.dir.join(id).join("trajectory.txt")
    }

    /// All ids, train then test.
    pub fn ids(&self) -> impl Iterator<Item = &String> {
        self.train.iter().chain(&self.test)
    }

    /// Loads sample `id` (mesh in millimetres, PaintNet trajectory).
    pub fn load(&self, id: &str) -> Result<Sample, DatasetError> {
        let options = MeshReadOptions {
            unit: LengthUnit::Millimetre,
            ..Default::default()
        };
        Ok(Sample {
            id: id.to_string(),
            mesh: read_mesh(&self.mesh_path(id), &options)?,
            trajectory: read_path(&self.trajectory_path(id), None)?,
        })
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.into(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| DatasetError::Json {
        path: path.into(),
        message: e.to_string(),
    })
}

/// Reads a split file: a JSON array of ids, strings or integers.
pub fn read_split(path: &Path) -> Result<Vec<String>, DatasetError> {
    let bad = |message: String| DatasetError::Json {
        path: path.into(),
        message,
    };
    let serde_json::Value::Array(items) = read_json(path)? else {
        return Err(bad("expected a JSON array of sample ids".into()));
    };
    items
        .iter()
        .enumerate()
        .map(|(i, v)| match v {
            serde_json::Value::String(s) => Ok(s.clone()),
            serde_json::Value::Number(n) if n.is_u64() => Ok(n.to_string()),
            other => Err(bad(format!("entry {i} is {other}, not a sample id"))),
        })
        .collect()
}

/// Opens a dataset root: every sub-folder with a split file is a category, sorted by name.
pub fn open_dataset(root: &Path) -> Result<Vec<CategoryDir>, DatasetError> {
    let entries = std::fs::read_dir(root).map_err(|source| DatasetError::Io {
        path: root.into(),
        source,
    })?;
    let mut dirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("train_split.json").is_file() || p.join("test_split.json").is_file())
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(DatasetError::NoCategories { path: root.into() });
    }
    dirs.into_iter()
        .map(|dir| {
            let split = |name: &str| {
                let p = dir.join(name);
                if p.is_file() {
                    read_split(&p)
                } else {
                    Ok(Vec::new())
                }
            };
            let shift_path = dir.join("geometry_shift.json");
            let geometry_shift = if shift_path.is_file() {
                let v = read_json(&shift_path)?;
                Some(serde_json::from_value(v).map_err(|e| DatasetError::Json {
                    path: shift_path,
                    message: e.to_string(),
                })?)
            } else {
                None
            };
            Ok(CategoryDir {
                name: dir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                train: split("train_split.json")?,
                test: split("test_split.json")?,
                geometry_shift,
                dir,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A PaintNet-format fixture written by hand (not with covsim's writers): one category, a
    /// unit tetrahedron in millimetres and a four-pose trajectory in two strokes.
    fn handmade_fixture(root: &Path) {
        let cat = root.join("cuboids");
        std::fs::create_dir_all(cat.join("7")).unwrap();
        std::fs::create_dir_all(cat.join("s2")).unwrap();
        std::fs::write(cat.join("train_split.json"), "[7]").unwrap();
        std::fs::write(cat.join("test_split.json"), "[\"s2\"]").unwrap();
        let obj = "v 0 0 0\nv 100 0 0\nv 0 100 0\nv 0 0 100\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
        let traj = "X;Y;Z;A;B;C;strokeId\n0;0;220;0;90;0;0\n50;0;220;0;90;0;0\n\
                    50;50;220;0;90;0;1\n0;50;220;0;90;0;1\n";
        for id in ["7", "s2"] {
            std::fs::write(cat.join(id).join(format!("{id}.obj")), obj).unwrap();
            std::fs::write(cat.join(id).join("trajectory.txt"), traj).unwrap();
        }
    }

    #[test]
    fn reads_a_handmade_paintnet_folder() {
        let dir = tempfile::tempdir().unwrap();
        handmade_fixture(dir.path());
        let cats = open_dataset(dir.path()).unwrap();
        assert_eq!(cats.len(), 1);
        let c = &cats[0];
        assert_eq!(
            (c.name.as_str(), c.train.clone(), c.test.clone()),
            ("cuboids", vec!["7".to_string()], vec!["s2".to_string()])
        );
        assert!(c.geometry_shift.is_none());
        let s = c.load("7").unwrap();
        assert_eq!(s.mesh.num_faces(), 4);
        assert!((s.mesh.total_area() - 0.01 * (1.5 + 3f64.sqrt() / 2.0)).abs() < 1e-12);
        assert_eq!(s.trajectory.len(), 4);
        assert_eq!(s.trajectory.strokes().len(), 2);
        assert!((s.trajectory.points()[1].x - 0.05).abs() < 1e-12);
        assert!(
            (s.trajectory.directions().unwrap()[0].z + 1.0).abs() < 1e-12,
            "B = 90° sprays along −z"
        );
    }

    #[test]
    fn bad_datasets_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let e = open_dataset(dir.path()).unwrap_err().to_string();
        assert!(e.contains("no category folder"), "{e}");
        std::fs::create_dir(dir.path().join("windows")).unwrap();
        std::fs::write(dir.path().join("windows/train_split.json"), "{\"a\": 1}").unwrap();
        let e = open_dataset(dir.path()).unwrap_err().to_string();
        assert!(e.contains("train_split.json") && e.contains("array"), "{e}");
    }
}
