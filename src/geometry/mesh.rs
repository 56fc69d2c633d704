//! The triangle mesh of a part, validated on construction, with per-face geometry.

use nalgebra::{Point3, Unit, Vector3};

/// What can be wrong with a mesh's vertices and faces (the file is named by [`MeshFileError`]).
///
/// [`MeshFileError`]: crate::geometry::MeshFileError
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// The mesh has no triangles at all.
    #[error("the mesh has no triangles")]
    Empty,
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate ({x}, {y}, {z})")]
    NonFiniteVertex {
        /// Zero-based vertex index.
        vertex: usize,
        /// The coordinates as read.
        x: f64,
        /// The coordinates as read.
        y: f64,
        /// The coordinates as read.
        z: f64,
    },
    /// A vertex lies farther from the origin than any part could (the mesh's areas and normals
    /// would overflow).
    #[error("vertex {vertex} has a coordinate of {coordinate:e} m, beyond ±{limit:e} m: is the unit right?")]
    TooFar {
        /// Zero-based vertex index.
        vertex: usize,
        /// The coordinate, in metres.
        coordinate: f64,
        /// The bound ([`crate::limits::MAX_COORDINATE_M`]).
        limit: f64,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {vertex}, but the mesh has {vertex_count} vertices")]
    IndexOutOfRange {
        /// Zero-based face index.
        face: usize,
        /// The offending (zero-based) vertex index.
        vertex: u64,
        /// How many vertices the mesh has.
        vertex_count: usize,
    },
    /// Faces with (numerically) zero area or a repeated vertex.
    #[error(
        "{count} degenerate triangle(s) (zero area or a repeated vertex), the first is face {first}; \
         repair the mesh or drop them (--drop-degenerate)"
    )]
    Degenerate {
        /// How many faces are degenerate.
        count: usize,
        /// Zero-based index of the first one.
        first: usize,
    },
    /// Every face was degenerate and dropping them left nothing.
    #[error("all {count} triangles are degenerate")]
    AllDegenerate {
        /// How many faces there were.
        count: usize,
    },
}

/// What to do with degenerate triangles when building a mesh.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum DegenerateFaces {
    /// Reject the mesh, naming the first degenerate face.
    #[default]
    Reject,
    /// Drop them silently (their area is zero, so no area-weighted quantity changes).
    Drop,
}

/// A triangle mesh in metres, in the part frame unless said otherwise.
///
/// Always non-empty, with finite vertices, in-range indices and no degenerate faces.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    vertices: Vec<Point3<f64>>,
    faces: Vec<[u32; 3]>,
}

/// A triangle's area below this fraction of the squared bounding-box diagonal counts as zero.
const DEGENERATE_RELATIVE_AREA: f64 = 1e-14;

impl TriMesh {
    /// Builds a mesh, rejecting empty, non-finite, out-of-range and degenerate input.
    pub fn new(vertices: Vec<Point3<f64>>, faces: Vec<[u32; 3]>) -> Result<Self, MeshError> {
        Self::with_degenerate_faces(vertices, faces, DegenerateFaces::Reject)
    }

    /// Builds a mesh with an explicit policy for degenerate faces.
    pub fn with_degenerate_faces(
        vertices: Vec<Point3<f64>>,
        mut faces: Vec<[u32; 3]>,
        policy: DegenerateFaces,
    ) -> Result<Self, MeshError> {
        if faces.is_empty() {
            return Err(MeshError::Empty);
        }
        if let Some((vertex, p)) = vertices
            .iter()
            .enumerate()
            .find(|(_, p)| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::NonFiniteVertex {
                vertex,
                x: p.x,
                y: p.y,
                z: p.z,
            });
        }
        let limit = crate::limits::MAX_COORDINATE_M;
        if let Some((vertex, c)) = vertices
            .iter()
            .enumerate()
            .find_map(|(i, p)| p.coords.iter().find(|c| c.abs() > limit).map(|c| (i, *c)))
        {
            return Err(MeshError::TooFar {
                vertex,
                coordinate: c,
                limit,
            });
        }
        for (face, f) in faces.iter().enumerate() {
            if let Some(&v) = f.iter().find(|&&v| v as usize >= vertices.len()) {
                return Err(MeshError::IndexOutOfRange {
                    face,
                    vertex: u64::from(v),
                    vertex_count: vertices.len(),
                });
            }
        }
        let (lo, hi) = point_bounds(&vertices);
        let min_area = DEGENERATE_RELATIVE_AREA * (hi - lo).norm_squared();
        let is_degenerate = |f: &[u32; 3]| {
            f[0] == f[1]
                || f[1] == f[2]
                || f[0] == f[2]
                || triangle_area(&triangle_of(&vertices, f)) <= min_area
        };
        let degenerate: Vec<usize> = faces
            .iter()
            .enumerate()
            .filter(|(_, f)| is_degenerate(f))
            .map(|(i, _)| i)
            .collect();
        if !degenerate.is_empty() {
            match policy {
                DegenerateFaces::Reject => {
                    return Err(MeshError::Degenerate {
                        count: degenerate.len(),
                        first: degenerate[0],
                    });
                }
                DegenerateFaces::Drop => {
                    let count = faces.len();
                    faces.retain(|f| !is_degenerate(f));
                    if faces.is_empty() {
                        return Err(MeshError::AllDegenerate { count });
                    }
                }
            }
        }
        Ok(Self { vertices, faces })
    }

    /// The vertices.
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.vertices
    }

    /// The faces, as counter-clockwise vertex index triples (the normal follows the right hand).
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// Number of triangles.
    pub fn num_faces(&self) -> usize {
        self.faces.len()
    }

    /// The three corners of face `i`.
    pub fn triangle(&self, i: usize) -> [Point3<f64>; 3] {
        triangle_of(&self.vertices, &self.faces[i])
    }

    /// Centroid of every face.
    pub fn face_centroids(&self) -> Vec<Point3<f64>> {
        (0..self.num_faces())
            .map(|i| {
                let [a, b, c] = self.triangle(i);
                Point3::from((a.coords + b.coords + c.coords) / 3.0)
            })
            .collect()
    }

    /// Area of every face, in square metres.
    pub fn face_areas(&self) -> Vec<f64> {
        (0..self.num_faces())
            .map(|i| triangle_area(&self.triangle(i)))
            .collect()
    }

    /// Unit normal of every face, by the right-hand rule on its vertex order.
    pub fn face_normals(&self) -> Vec<Unit<Vector3<f64>>> {
        (0..self.num_faces())
            .map(|i| {
                let [a, b, c] = self.triangle(i);
                Unit::new_normalize((b - a).cross(&(c - a)))
            })
            .collect()
    }

    /// Total surface area, in square metres.
    pub fn total_area(&self) -> f64 {
        self.face_areas().iter().sum()
    }

    /// Mean of the vertices (the centre used by normalisation).
    pub fn vertex_mean(&self) -> Point3<f64> {
        let sum = self
            .vertices
            .iter()
            .fold(Vector3::zeros(), |acc, p| acc + p.coords);
        Point3::from(sum / self.vertices.len() as f64)
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        point_bounds(&self.vertices)
    }

    /// Enclosed volume by the divergence theorem, m³: positive when the normals point outwards,
    /// meaningful for closed meshes.
    pub fn signed_volume(&self) -> f64 {
        (0..self.num_faces())
            .map(|i| {
                let [a, b, c] = self.triangle(i).map(|v| v.coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// Whether the mesh is closed and consistently oriented with its normals outwards: every
    /// directed edge appears once and its reverse once (so every edge joins exactly two faces
    /// that agree on its direction), and every connected body encloses a positive volume. A segment between two
    /// points outside such a surface that crosses it leaves the solid through a face whose
    /// normal points along the segment's end.
    pub fn is_closed_outward(&self) -> bool {
        let mut edges: Vec<u64> = self
            .faces
            .iter()
            .flat_map(|f| (0..3).map(move |k| (u64::from(f[k]) << 32) | u64::from(f[(k + 1) % 3])))
            .collect();
        edges.sort_unstable();
        if edges.windows(2).any(|w| w[0] == w[1]) {
            return false;
        }
        let reversed = |e: u64| (e << 32) | (e >> 32);
        if !edges.iter().all(|&e| edges.binary_search(&reversed(e)).is_ok()) {
            return false;
        }
        // Every connected body must enclose a positive volume: a flipped body inside a larger
        // outward one would leave the total positive.
        let mut parent: Vec<u32> = (0..self.vertices.len() as u32).collect();
        fn root(parent: &mut [u32], mut v: u32) -> u32 {
            while parent[v as usize] != v {
                parent[v as usize] = parent[parent[v as usize] as usize];
                v = parent[v as usize];
            }
            v
        }
        for f in &self.faces {
            for k in 1..3 {
                let (a, b) = (root(&mut parent, f[0]), root(&mut parent, f[k]));
                parent[a as usize] = b;
            }
        }
        let mut volume = std::collections::HashMap::<u32, f64>::new();
        for (i, f) in self.faces.iter().enumerate() {
            let [a, b, c] = self.triangle(i).map(|v| v.coords);
            *volume.entry(root(&mut parent, f[0])).or_default() += a.dot(&b.cross(&c)) / 6.0;
        }
        volume.values().all(|&v| v > 0.0)
    }

    /// This mesh and `other` as one mesh (two bodies; a closed pair stays closed).
    pub fn merged(&self, other: &TriMesh) -> Self {
        let offset = self.vertices.len() as u32;
        Self {
            vertices: self.vertices.iter().chain(&other.vertices).copied().collect(),
            faces: self
                .faces
                .iter()
                .copied()
                .chain(other.faces.iter().map(|f| f.map(|v| v + offset)))
                .collect(),
        }
    }

    /// The same mesh with every vertex mapped by `f` (which must keep it finite and non-degenerate,
    /// as rigid motions and non-zero uniform scalings do).
    pub fn map_vertices(&self, f: impl Fn(&Point3<f64>) -> Point3<f64>) -> Self {
        Self {
            vertices: self.vertices.iter().map(f).collect(),
            faces: self.faces.clone(),
        }
    }
}

fn triangle_of(vertices: &[Point3<f64>], f: &[u32; 3]) -> [Point3<f64>; 3] {
    [
        vertices[f[0] as usize],
        vertices[f[1] as usize],
        vertices[f[2] as usize],
    ]
}

fn triangle_area([a, b, c]: &[Point3<f64>; 3]) -> f64 {
    0.5 * (b - a).cross(&(c - a)).norm()
}

/// Axis-aligned bounds `(min, max)` of a point set (infinite, inverted bounds when it is empty).
pub fn point_bounds(points: &[Point3<f64>]) -> (Point3<f64>, Point3<f64>) {
    let inf = f64::INFINITY;
    points.iter().fold(
        (Point3::new(inf, inf, inf), Point3::new(-inf, -inf, -inf)),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square() -> TriMesh {
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        TriMesh::new(v, vec![[0, 1, 2], [0, 2, 3]]).unwrap()
    }

    #[test]
    fn square_has_unit_area_and_up_normals() {
        let m = unit_square();
        assert!((m.total_area() - 1.0).abs() < 1e-12);
        for n in m.face_normals() {
            assert!((n.z - 1.0).abs() < 1e-12);
        }
        let c = m.face_centroids();
        assert!((c[0] - Point3::new(2.0 / 3.0, 1.0 / 3.0, 0.0)).norm() < 1e-12);
        assert_eq!(m.vertex_mean(), Point3::new(0.5, 0.5, 0.0));
    }

    #[test]
    fn rejects_bad_meshes() {
        let v = || {
            vec![
                Point3::origin(),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
            ]
        };
        assert_eq!(TriMesh::new(v(), vec![]), Err(MeshError::Empty));
        let mut nan = v();
        nan[1].y = f64::NAN;
        assert!(matches!(
            TriMesh::new(nan, vec![[0, 1, 2]]),
            Err(MeshError::NonFiniteVertex { vertex: 1, .. })
        ));
        assert!(matches!(
            TriMesh::new(v(), vec![[0, 1, 3]]),
            Err(MeshError::IndexOutOfRange {
                face: 0,
                vertex: 3,
                vertex_count: 3
            })
        ));
        let mut collinear = v();
        collinear[2] = Point3::new(2.0, 0.0, 0.0);
        collinear.push(Point3::new(0.0, 1.0, 0.0));
        assert_eq!(
            TriMesh::new(collinear.clone(), vec![[0, 1, 3], [0, 1, 2], [1, 1, 3]]),
            Err(MeshError::Degenerate { count: 2, first: 1 })
        );
        let dropped = TriMesh::with_degenerate_faces(
            collinear,
            vec![[0, 1, 3], [0, 1, 2]],
            DegenerateFaces::Drop,
        )
        .unwrap();
        assert_eq!(dropped.num_faces(), 1);
    }

    #[test]
    fn a_closed_box_is_closed_and_a_plane_or_a_flipped_box_is_not() {
        let (lo, hi) = (Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.5, 0.25));
        let closed = crate::dataset::CellGrid::from_boxes(&[(lo, hi)], &[]).to_mesh(0.2);
        assert!(closed.is_closed_outward());
        let flipped = TriMesh::new(closed.vertices().to_vec(), closed.faces().iter().map(|[a, b, c]| [*a, *c, *b]).collect()).unwrap();
        assert!(!flipped.is_closed_outward(), "inward normals");
        let open = TriMesh::new(closed.vertices().to_vec(), closed.faces()[1..].to_vec()).unwrap();
        assert!(!open.is_closed_outward(), "a face missing");
        assert!(!crate::geometry::primitives::grid_plane(1.0, 1.0, 4, 4).is_closed_outward());
        let small = crate::dataset::CellGrid::from_boxes(&[(Point3::new(0.4, 0.2, 0.1), Point3::new(0.6, 0.3, 0.15))], &[]).to_mesh(0.2);
        let small_flipped = TriMesh::new(small.vertices().to_vec(), small.faces().iter().map(|[a, b, c]| [*a, *c, *b]).collect()).unwrap();
        assert!(closed.merged(&small).is_closed_outward(), "two outward bodies");
        assert!(!closed.merged(&small_flipped).is_closed_outward(), "a flipped body inside an outward one");
    }
}
