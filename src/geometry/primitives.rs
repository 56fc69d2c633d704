//! Simple meshes built in code: test fixtures, benchmark inputs and building blocks of parts.

use nalgebra::Point3;

use super::TriMesh;

/// A flat rectangle `width_m × height_m` in the z = 0 plane, centred on the origin, split into
/// `nx × ny` cells of two triangles each, normals along +z.
pub fn grid_plane(width_m: f64, height_m: f64, nx: usize, ny: usize) -> TriMesh {
    let (nx, ny) = (nx.max(1), ny.max(1));
    let mut vertices = Vec::with_capacity((nx + 1) * (ny + 1));
    for j in 0..=ny {
        for i in 0..=nx {
            vertices.push(Point3::new(
                (i as f64 / nx as f64 - 0.5) * width_m,
                (j as f64 / ny as f64 - 0.5) * height_m,
                0.0,
            ));
        }
    }
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut faces = Vec::with_capacity(2 * nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    TriMesh::new(vertices, faces).expect("a grid with positive size is a valid mesh")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_plane_area_and_counts() {
        let m = grid_plane(2.0, 3.0, 4, 5);
        assert_eq!(m.num_faces(), 40);
        assert_eq!(m.vertices().len(), 30);
        assert!((m.total_area() - 6.0).abs() < 1e-12);
        assert!(m.face_normals().iter().all(|n| (n.z - 1.0).abs() < 1e-12));
    }
}
