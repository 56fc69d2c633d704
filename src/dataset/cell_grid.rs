//! Rectilinear solids: a box split by breakpoints along x, y and z into cells, each filled or
//! empty. Every procedural part is one, which makes its mesh watertight and consistently
//! oriented by construction, and makes "is this point inside the part" exact.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};

use crate::geometry::TriMesh;

/// Points this close to a breakpoint count as on it (rounding of computed coordinates), m.
const ON_BREAK_M: f64 = 1e-9;

/// A solid made of the filled cells of a rectilinear grid (metres, part frame).
#[derive(Debug, Clone, PartialEq)]
pub struct CellGrid {
    /// Breakpoints along each axis, strictly increasing, at least two per axis.
    breaks: [Vec<f64>; 3],
    filled: Vec<bool>,
}

/// A boundary face group: the connected faces of the solid that lie in one plane and face the
/// same way. The expert planner paints each as one stroke.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarRegion {
    /// Axis of the outward normal (0 = x, 1 = y, 2 = z).
    pub axis: usize,
    /// +1 or −1: the normal is `sign · e_axis`.
    pub sign: i8,
    /// The plane's coordinate along `axis`.
    pub offset: f64,
    /// Bounding rectangle of the faces in the two other axes (in increasing axis order):
    /// `[(min, max) of the first, (min, max) of the second]`.
    pub bounds: [(f64, f64); 2],
    /// Area of the faces (not of the bounding rectangle), m².
    pub area: f64,
}

impl PlanarRegion {
    /// The outward unit normal.
    pub fn normal(&self) -> Vector3<f64> {
        let mut n = Vector3::zeros();
        n[self.axis] = f64::from(self.sign);
        n
    }

    /// The two in-plane axes, in increasing order.
    pub fn plane_axes(&self) -> [usize; 2] {
        match self.axis {
            0 => [1, 2],
            1 => [0, 2],
            _ => [0, 1],
        }
    }

    /// The point of the plane at in-plane coordinates `(a, b)` (along [`Self::plane_axes`]).
    pub fn point(&self, a: f64, b: f64) -> Point3<f64> {
        let [i, j] = self.plane_axes();
        let mut p = Point3::origin();
        p[self.axis] = self.offset;
        p[i] = a;
        p[j] = b;
        p
    }
}

impl CellGrid {
    /// An all-empty grid on the given breakpoints (each strictly increasing, at least two).
    pub fn new(breaks: [Vec<f64>; 3]) -> Self {
        for b in &breaks {
            assert!(
                b.len() >= 2 && b.windows(2).all(|w| w[0] < w[1]),
                "breakpoints must increase: {b:?}"
            );
        }
        let n = (breaks[0].len() - 1) * (breaks[1].len() - 1) * (breaks[2].len() - 1);
        Self {
            breaks,
            filled: vec![false; n],
        }
    }

    /// A grid whose breakpoints are the sorted, de-duplicated union of the boxes' corners, with
    /// every cell inside one of `solid` filled and then every cell inside one of `holes` emptied.
    /// Boxes are `(min, max)` corners.
    pub fn from_boxes(
        solid: &[(Point3<f64>, Point3<f64>)],
        holes: &[(Point3<f64>, Point3<f64>)],
    ) -> Self {
        let breaks = [0, 1, 2].map(|k| {
            let mut v: Vec<f64> = solid
                .iter()
                .chain(holes)
                .flat_map(|(lo, hi)| [lo[k], hi[k]])
                .collect();
            v.sort_by(f64::total_cmp);
            v.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
            v
        });
        let mut grid = Self::new(breaks);
        for (boxes, value) in [(solid, true), (holes, false)] {
            for (lo, hi) in boxes {
                grid.set_box(lo, hi, value);
            }
        }
        grid
    }

    fn dims(&self) -> [usize; 3] {
        [0, 1, 2].map(|k| self.breaks[k].len() - 1)
    }

    fn index(&self, [i, j, k]: [usize; 3]) -> usize {
        let d = self.dims();
        (k * d[1] + j) * d[0] + i
    }

    /// Whether cell `c` is filled; cells outside the grid are empty.
    fn is_filled(&self, c: [isize; 3]) -> bool {
        let d = self.dims();
        if (0..3).any(|k| c[k] < 0 || c[k] as usize >= d[k]) {
            return false;
        }
        self.filled[self.index(c.map(|v| v as usize))]
    }

    fn set_box(&mut self, lo: &Point3<f64>, hi: &Point3<f64>, value: bool) {
        let d = self.dims();
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    let centre = self.cell_centre([i, j, k]);
                    if (0..3).all(|a| lo[a] < centre[a] && centre[a] < hi[a]) {
                        let idx = self.index([i, j, k]);
                        self.filled[idx] = value;
                    }
                }
            }
        }
    }

    fn cell_centre(&self, c: [usize; 3]) -> Point3<f64> {
        Point3::from([0, 1, 2].map(|k| 0.5 * (self.breaks[k][c[k]] + self.breaks[k][c[k] + 1])))
    }

    /// Whether `p` lies strictly inside the solid: every cell whose closure holds `p` is filled
    /// (so a point on the surface, to within rounding, is outside).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        // Per axis, the one or two cell indices whose closed interval holds p[k].
        let mut candidates: [Vec<isize>; 3] = Default::default();
        for k in 0..3 {
            let b = &self.breaks[k];
            if p[k] <= b[0] + ON_BREAK_M || p[k] >= b[b.len() - 1] - ON_BREAK_M {
                return false;
            }
            let i = b.partition_point(|&x| x <= p[k]) - 1;
            candidates[k].push(i as isize);
            if p[k] - b[i] < ON_BREAK_M {
                candidates[k].push(i as isize - 1);
            }
            if b[i + 1] - p[k] < ON_BREAK_M {
                candidates[k].push(i as isize + 1);
            }
        }
        candidates[0].iter().all(|&i| {
            candidates[1]
                .iter()
                .all(|&j| candidates[2].iter().all(|&k| self.is_filled([i, j, k])))
        })
    }

    /// Filled volume, m³.
    pub fn volume(&self) -> f64 {
        let d = self.dims();
        let mut v = 0.0;
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    if self.filled[self.index([i, j, k])] {
                        v += (0..3)
                            .map(|a| {
                                self.breaks[a][[i, j, k][a] + 1] - self.breaks[a][[i, j, k][a]]
                            })
                            .product::<f64>();
                    }
                }
            }
        }
        v
    }

    /// Axis-aligned bounds of the filled cells.
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let d = self.dims();
        let inf = f64::INFINITY;
        let (mut lo, mut hi) = (Point3::new(inf, inf, inf), Point3::new(-inf, -inf, -inf));
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    if self.filled[self.index([i, j, k])] {
                        let c = [i, j, k];
                        for a in 0..3 {
                            lo[a] = lo[a].min(self.breaks[a][c[a]]);
                            hi[a] = hi[a].max(self.breaks[a][c[a] + 1]);
                        }
                    }
                }
            }
        }
        (lo, hi)
    }

    /// Visits every boundary face of the unrefined grid: `(cell, axis, sign)`, where the filled
    /// `cell` has an empty neighbour on its `sign` side along `axis`.
    fn for_each_boundary_face(&self, mut f: impl FnMut([usize; 3], usize, i8)) {
        let d = self.dims();
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    let c = [i, j, k];
                    if !self.filled[self.index(c)] {
                        continue;
                    }
                    for axis in 0..3 {
                        for sign in [-1i8, 1] {
                            let mut n = c.map(|v| v as isize);
                            n[axis] += isize::from(sign);
                            if !self.is_filled(n) {
                                f(c, axis, sign);
                            }
                        }
                    }
                }
            }
        }
    }

    /// The surface as a triangle mesh with no edge longer than about `max_edge_m` (every grid
    /// interval is split evenly), outward normals, and vertices shared at grid nodes, so the mesh
    /// is watertight.
    pub fn to_mesh(&self, max_edge_m: f64) -> TriMesh {
        assert!(max_edge_m > 0.0);
        // Refined coordinates of every original interval along every axis.
        let refined: [Vec<Vec<f64>>; 3] = [0, 1, 2].map(|a| {
            self.breaks[a]
                .windows(2)
                .map(|w| {
                    let n = ((w[1] - w[0]) / max_edge_m).ceil().max(1.0) as usize;
                    (0..=n)
                        .map(|s| w[0] + (w[1] - w[0]) * s as f64 / n as f64)
                        .collect()
                })
                .collect()
        });
        // Vertices are keyed by (original interval, sub-index) per axis, normalised so that the
        // end of one interval and the start of the next are the same key.
        let key = |a: usize, interval: usize, sub: usize| -> (usize, usize) {
            if sub == refined[a][interval].len() - 1 {
                (interval + 1, 0)
            } else {
                (interval, sub)
            }
        };
        let mut vertex_ids: HashMap<[(usize, usize); 3], u32> = HashMap::new();
        let mut vertices = Vec::new();
        let mut faces = Vec::new();
        let mut vertex = |k: [(usize, usize); 3]| -> u32 {
            *vertex_ids.entry(k).or_insert_with(|| {
                let p = Point3::from([0, 1, 2].map(|a| {
                    let (iv, sub) = k[a];
                    if iv == refined[a].len() {
                        self.breaks[a][iv]
                    } else {
                        refined[a][iv][sub]
                    }
                }));
                vertices.push(p);
                (vertices.len() - 1) as u32
            })
        };
        self.for_each_boundary_face(|c, axis, sign| {
            let [u, v] = match axis {
                0 => [1, 2],
                1 => [2, 0],
                _ => [0, 1],
            };
            // (u, v, axis) is right-handed, so u × v = +e_axis.
            let plane = if sign > 0 {
                (c[axis] + 1, 0)
            } else {
                (c[axis], 0)
            };
            let nu = refined[u][c[u]].len() - 1;
            let nv = refined[v][c[v]].len() - 1;
            for su in 0..nu {
                for sv in 0..nv {
                    let at = |du: usize, dv: usize| {
                        let mut k = [(0, 0); 3];
                        k[axis] = plane;
                        k[u] = key(u, c[u], su + du);
                        k[v] = key(v, c[v], sv + dv);
                        k
                    };
                    let (a, b, cc, d) = (
                        vertex(at(0, 0)),
                        vertex(at(1, 0)),
                        vertex(at(1, 1)),
                        vertex(at(0, 1)),
                    );
                    if sign > 0 {
                        faces.push([a, b, cc]);
                        faces.push([a, cc, d]);
                    } else {
                        faces.push([a, cc, b]);
                        faces.push([a, d, cc]);
                    }
                }
            }
        });
        TriMesh::new(vertices, faces).expect("a non-empty cell grid meshes to a valid mesh")
    }

    /// The boundary split into planar regions: connected faces in one plane with one normal.
    pub fn planar_regions(&self) -> Vec<PlanarRegion> {
        // Group faces by (axis, sign, plane index), then flood-fill connected components over
        // edge-adjacent faces in the plane.
        let mut groups: HashMap<(usize, i8, usize), Vec<[usize; 2]>> = HashMap::new();
        self.for_each_boundary_face(|c, axis, sign| {
            let plane = if sign > 0 { c[axis] + 1 } else { c[axis] };
            let [i, j] = match axis {
                0 => [1, 2],
                1 => [0, 2],
                _ => [0, 1],
            };
            groups
                .entry((axis, sign, plane))
                .or_default()
                .push([c[i], c[j]]);
        });
        let mut keys: Vec<_> = groups.keys().copied().collect();
        keys.sort();
        let mut regions = Vec::new();
        for key @ (axis, sign, plane) in keys {
            let cells = &groups[&key];
            let set: std::collections::HashSet<[usize; 2]> = cells.iter().copied().collect();
            let mut seen = std::collections::HashSet::new();
            let [ia, ib] = match axis {
                0 => [1, 2],
                1 => [0, 2],
                _ => [0, 1],
            };
            let mut sorted = cells.clone();
            sorted.sort();
            for &start in &sorted {
                if !seen.insert(start) {
                    continue;
                }
                let mut stack = vec![start];
                let mut lo = [usize::MAX; 2];
                let mut hi = [0usize; 2];
                let mut area = 0.0;
                while let Some(c) = stack.pop() {
                    for a in 0..2 {
                        lo[a] = lo[a].min(c[a]);
                        hi[a] = hi[a].max(c[a] + 1);
                    }
                    let (ba, bb) = (&self.breaks[ia], &self.breaks[ib]);
                    area += (ba[c[0] + 1] - ba[c[0]]) * (bb[c[1] + 1] - bb[c[1]]);
                    let neighbours = [
                        [c[0].wrapping_sub(1), c[1]],
                        [c[0] + 1, c[1]],
                        [c[0], c[1].wrapping_sub(1)],
                        [c[0], c[1] + 1],
                    ];
                    for n in neighbours {
                        if set.contains(&n) && seen.insert(n) {
                            stack.push(n);
                        }
                    }
                }
                regions.push(PlanarRegion {
                    axis,
                    sign,
                    offset: self.breaks[axis][plane],
                    bounds: [
                        (self.breaks[ia][lo[0]], self.breaks[ia][hi[0]]),
                        (self.breaks[ib][lo[1]], self.breaks[ib][hi[1]]),
                    ],
                    area,
                });
            }
        }
        regions
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn bx(lo: [f64; 3], hi: [f64; 3]) -> (Point3<f64>, Point3<f64>) {
        (Point3::from(lo), Point3::from(hi))
    }

    /// Every edge is used exactly twice, once in each direction: closed and consistently oriented.
    pub(crate) fn assert_watertight(m: &TriMesh) {
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for f in m.faces() {
            for k in 0..3 {
                *edges.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(n, 1, "edge {a}-{b} used {n} times in one direction");
            assert_eq!(edges.get(&(b, a)), Some(&1), "edge {a}-{b} has no twin");
        }
    }

    #[test]
    fn open_box_is_watertight_with_the_right_volume_and_area() {
        // A 1 × 0.8 × 0.6 tub, walls 0.05 thick, open at +z.
        let g = CellGrid::from_boxes(
            &[bx([0.0, 0.0, 0.0], [1.0, 0.8, 0.6])],
            &[bx([0.05, 0.05, 0.05], [0.95, 0.75, 0.7])],
        );
        let m = g.to_mesh(0.04);
        assert_watertight(&m);
        let expected_volume = 1.0 * 0.8 * 0.6 - 0.9 * 0.7 * 0.55;
        assert!((g.volume() - expected_volume).abs() < 1e-12);
        assert!((m.signed_volume() - expected_volume).abs() < 1e-9);
        let outer = 2.0 * (1.0 * 0.8 + 1.0 * 0.6 + 0.8 * 0.6) - 0.9 * 0.7;
        let inner = 0.9 * 0.7 + 2.0 * 0.55 * (0.9 + 0.7);
        assert!((m.total_area() - outer - inner).abs() < 1e-9);
        let longest = m.faces().iter().flat_map(|f| {
            let v = f.map(|i| m.vertices()[i as usize]);
            [
                (v[0] - v[1]).norm(),
                (v[1] - v[2]).norm(),
                (v[2] - v[0]).norm(),
            ]
        });
        // Quads are at most 0.04 on a side, so the diagonals are at most 0.04·√2.
        assert!(longest.fold(0.0, f64::max) <= 0.04 * 2f64.sqrt() + 1e-12);
    }

    #[test]
    fn contains_is_exact() {
        let g = CellGrid::from_boxes(
            &[bx([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])],
            &[bx([0.2, 0.2, 0.5], [0.8, 0.8, 1.5])],
        );
        assert!(g.contains(&Point3::new(0.1, 0.5, 0.5)));
        assert!(g.contains(&Point3::new(0.5, 0.5, 0.25)));
        assert!(!g.contains(&Point3::new(0.5, 0.5, 0.75)), "in the cavity");
        assert!(
            !g.contains(&Point3::new(0.5, 0.5, 0.5)),
            "on the cavity floor"
        );
        assert!(
            !g.contains(&Point3::new(1.0, 0.5, 0.5)),
            "on the outer wall"
        );
        assert!(!g.contains(&Point3::new(2.0, 0.5, 0.5)));
        assert!(
            g.contains(&Point3::new(0.2, 0.5, 0.25)),
            "on an internal breakpoint, filled both sides"
        );
    }

    #[test]
    fn planar_regions_of_an_open_box() {
        let g = CellGrid::from_boxes(
            &[bx([0.0, 0.0, 0.0], [1.0, 0.8, 0.6])],
            &[bx([0.05, 0.05, 0.05], [0.95, 0.75, 0.7])],
        );
        let r = g.planar_regions();
        // 5 outer faces, 5 inner faces, and the rim at z = 0.6 (one ring).
        assert_eq!(r.len(), 11);
        let total: f64 = r.iter().map(|x| x.area).sum();
        assert!((total - g.to_mesh(1.0).total_area()).abs() < 1e-9);
        let rim: Vec<_> = r
            .iter()
            .filter(|x| x.axis == 2 && x.sign > 0 && x.offset == 0.6)
            .collect();
        assert_eq!(rim.len(), 1);
        assert_eq!(rim[0].bounds, [(0.0, 1.0), (0.0, 0.8)]);
        assert!((rim[0].area - (0.8 - 0.63)).abs() < 1e-12);
    }
}
