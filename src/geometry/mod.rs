//! Part geometry: the triangle mesh, its file formats, surface point clouds, normalisation and
//! BVH-backed spatial queries.

pub mod bvh;
pub mod face_tree;
mod mesh;
pub mod mesh_io;
pub mod normalization;
pub mod point_grid;
pub mod primitives;
pub mod refine;
pub mod sampling;

pub use bvh::{MeshBvh, to_parry_pose};
pub use mesh::{DegenerateFaces, MeshError, TriMesh, point_bounds};
pub use mesh_io::{ColladaMesh, MeshFileError, MeshReadOptions, read_collada, read_mesh, save_obj};
pub use normalization::{Normalization, ScaleSource};
pub use point_grid::PointGrid;
pub use refine::{refine_to_max_edge, refined_faces_bound};
pub use sampling::{PointCloudOptions, sample_point_cloud};
