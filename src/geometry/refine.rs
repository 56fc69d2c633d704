//! Conforming refinement of a mesh to a maximum edge length, so that per-face quantities (film
//! thickness) are resolved finely enough to be mapped.
//!
//! Every pass splits all edges longer than the limit at their midpoints (a shared edge gets one
//! shared midpoint, so no T-junctions appear) and re-triangulates each face by how many of its
//! edges were split: one (2 triangles), two (3) or three (4, the regular split). Passes repeat
//! until no edge is too long. Orientation is kept, so a closed, consistently oriented mesh stays so.

use std::collections::HashMap;

use nalgebra::Point3;

use super::TriMesh;

/// An upper bound on the faces [`refine_to_max_edge`] makes: a face whose longest edge is `L`
/// ends up with at most 4^⌈log₂(L / max_edge_m)⌉ faces (the regular split, each level halving
/// every edge); refinement splits only the long edges, so it makes no more.
pub fn refined_faces_bound(mesh: &TriMesh, max_edge_m: f64) -> f64 {
    (0..mesh.num_faces())
        .map(|i| {
            let [a, b, c] = mesh.triangle(i);
            let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
            let levels = (longest / max_edge_m).log2().ceil().max(0.0);
            4f64.powf(levels)
        })
        .sum()
}

/// Refines `mesh` until no edge is longer than `max_edge_m`.
///
/// # Panics
/// If `max_edge_m` is not positive and finite.
pub fn refine_to_max_edge(mesh: &TriMesh, max_edge_m: f64) -> TriMesh {
    assert!(
        max_edge_m.is_finite() && max_edge_m > 0.0,
        "max_edge_m must be positive, got {max_edge_m}"
    );
    let mut vertices: Vec<Point3<f64>> = mesh.vertices().to_vec();
    let mut faces: Vec<[u32; 3]> = mesh.faces().to_vec();
    let limit_sq = max_edge_m * max_edge_m;
    loop {
        let mut midpoints: HashMap<(u32, u32), u32> = HashMap::new();
        let mut split = |a: u32, b: u32, vertices: &mut Vec<Point3<f64>>| -> Option<u32> {
            let (pa, pb) = (vertices[a as usize], vertices[b as usize]);
            if (pb - pa).norm_squared() <= limit_sq {
                return None;
            }
            let key = (a.min(b), a.max(b));
            Some(*midpoints.entry(key).or_insert_with(|| {
                vertices.push(nalgebra::center(&pa, &pb));
                (vertices.len() - 1) as u32
            }))
        };
        let mut next = Vec::with_capacity(faces.len() * 2);
        let mut changed = false;
        for &[a, b, c] in &faces {
            let (ab, bc, ca) = (
                split(a, b, &mut vertices),
                split(b, c, &mut vertices),
                split(c, a, &mut vertices),
            );
            changed |= ab.is_some() || bc.is_some() || ca.is_some();
            match (ab, bc, ca) {
                (None, None, None) => next.push([a, b, c]),
                (Some(m), None, None) => next.extend([[a, m, c], [m, b, c]]),
                (None, Some(m), None) => next.extend([[a, b, m], [a, m, c]]),
                (None, None, Some(m)) => next.extend([[a, b, m], [m, b, c]]),
                (Some(x), Some(y), None) => next.extend([[a, x, c], [x, b, y], [x, y, c]]),
                (None, Some(y), Some(z)) => next.extend([[a, b, z], [z, b, y], [z, y, c]]),
                (Some(x), None, Some(z)) => next.extend([[a, x, z], [x, b, c], [x, c, z]]),
                (Some(x), Some(y), Some(z)) => {
                    next.extend([[a, x, z], [x, b, y], [z, y, c], [x, y, z]]);
                }
            }
        }
        faces = next;
        if !changed {
            break;
        }
    }
    TriMesh::new(vertices, faces).expect("midpoint splits of a valid mesh are valid")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::cell_grid::CellGrid;

    fn longest_edge(mesh: &TriMesh) -> f64 {
        (0..mesh.num_faces())
            .map(|i| {
                let [a, b, c] = mesh.triangle(i);
                (b - a).norm().max((c - b).norm()).max((a - c).norm())
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn the_face_bound_holds_and_is_not_loose_by_more_than_its_levels() {
        let solid = CellGrid::from_boxes(
            &[(Point3::new(0.0, 0.0, 0.0), Point3::new(0.3, 0.2, 0.1))],
            &[],
        );
        let mesh = solid.to_mesh(0.1);
        for edge in [0.2, 0.05, 0.012] {
            let bound = refined_faces_bound(&mesh, edge);
            let faces = refine_to_max_edge(&mesh, edge).num_faces() as f64;
            assert!(faces <= bound && bound <= 16.0 * faces, "{edge} m: {faces} faces, bound {bound}");
        }
        assert_eq!(refined_faces_bound(&mesh, 10.0), mesh.num_faces() as f64);
    }

    #[test]
    fn refines_below_the_limit_keeping_area_volume_and_watertightness() {
        // An L-shaped block: a box with a notch cut out of one corner.
        let grid = CellGrid::from_boxes(
            &[(Point3::origin(), Point3::new(0.3, 0.14, 0.1))],
            &[(Point3::new(0.1, 0.07, 0.05), Point3::new(0.3, 0.14, 0.1))],
        );
        let mesh = grid.to_mesh(1.0);
        let fine = refine_to_max_edge(&mesh, 0.012);
        assert!(longest_edge(&fine) <= 0.012 + 1e-12);
        assert!(fine.num_faces() > 10 * mesh.num_faces());
        assert!((fine.total_area() - mesh.total_area()).abs() < 1e-12);
        assert!((fine.signed_volume() - mesh.signed_volume()).abs() < 1e-12);
        // Conforming: every directed edge has exactly one opposite twin.
        crate::dataset::cell_grid::tests::assert_watertight(&fine);
    }

    #[test]
    fn a_fine_mesh_is_unchanged() {
        let mesh = crate::geometry::primitives::grid_plane(1.0, 1.0, 10, 10);
        let same = refine_to_max_edge(&mesh, 1.0);
        assert_eq!(same, mesh);
    }
}
