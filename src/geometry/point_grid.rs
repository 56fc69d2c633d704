//! A uniform grid over a fixed point set: all points near a segment (coverage) and nearest
//! neighbours (Chamfer distance) without comparing every pair.

use nalgebra::{Point3, Vector3};

use super::point_bounds;

/// Points bucketed into cubic cells, stored cell by cell (compressed rows).
pub struct PointGrid {
    points: Vec<Point3<f64>>,
    origin: Point3<f64>,
    cell: f64,
    dims: [usize; 3],
    /// `cell_start[c]..cell_start[c + 1]` indexes `order` for cell `c`.
    cell_start: Vec<u32>,
    /// Point indices sorted by cell.
    order: Vec<u32>,
}

/// At most this many cells per point, so sparse sets spread over a large box stay small.
const MAX_CELLS_PER_POINT: f64 = 4.0;

impl PointGrid {
    /// Buckets `points` into cells of edge at least `min_cell` (enlarged when the box would need
    /// more than a few cells per point). `min_cell` must be positive; `points` may be empty.
    pub fn new(points: Vec<Point3<f64>>, min_cell: f64) -> Self {
        assert!(min_cell > 0.0, "grid cell must be positive, got {min_cell}");
        let (lo, hi) = point_bounds(&points);
        let (origin, extent) = if points.is_empty() {
            (Point3::origin(), Vector3::zeros())
        } else {
            (lo, hi - lo)
        };
        let max_cells = (points.len() as f64 * MAX_CELLS_PER_POINT).max(1.0);
        let mut cell = min_cell;
        let count = |cell: f64| {
            extent
                .iter()
                .map(|e| (e / cell).floor() + 1.0)
                .product::<f64>()
        };
        while count(cell) > max_cells {
            cell *= 1.25;
        }
        let dims = [0, 1, 2].map(|k| (extent[k] / cell).floor() as usize + 1);
        let mut grid = Self {
            points,
            origin,
            cell,
            dims,
            cell_start: Vec::new(),
            order: Vec::new(),
        };
        let n_cells = dims.iter().product::<usize>();
        let mut counts = vec![0u32; n_cells + 1];
        let cells: Vec<usize> = grid
            .points
            .iter()
            .map(|p| grid.flat(grid.cell_of(p)))
            .collect();
        for &c in &cells {
            counts[c + 1] += 1;
        }
        for c in 0..n_cells {
            counts[c + 1] += counts[c];
        }
        let mut next = counts.clone();
        let mut order = vec![0u32; grid.points.len()];
        for (i, &c) in cells.iter().enumerate() {
            order[next[c] as usize] = i as u32;
            next[c] += 1;
        }
        grid.cell_start = counts;
        grid.order = order;
        grid
    }

    /// The points, in their original order.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// Edge length of a cell.
    pub fn cell_size(&self) -> f64 {
        self.cell
    }

    fn cell_of(&self, p: &Point3<f64>) -> [usize; 3] {
        [0, 1, 2].map(|k| {
            let c = ((p[k] - self.origin[k]) / self.cell).floor();
            c.clamp(0.0, (self.dims[k] - 1) as f64) as usize
        })
    }

    fn flat(&self, [i, j, k]: [usize; 3]) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    /// Number of cells.
    pub fn num_cells(&self) -> usize {
        self.cell_start.len() - 1
    }

    /// The indices of the points in cell `cell` (a flat index below [`Self::num_cells`]).
    pub fn points_in_cell(&self, cell: usize) -> &[u32] {
        &self.order[self.cell_start[cell] as usize..self.cell_start[cell + 1] as usize]
    }

    /// Calls `f(cell, fully_inside)` for every non-empty cell that may hold points within
    /// `radius` of the segment `a`–`b`; `fully_inside` says the whole cell is within `radius`.
    /// A cell may be reported more than once.
    pub fn for_each_cell_near_segment(
        &self,
        a: &Point3<f64>,
        b: &Point3<f64>,
        radius: f64,
        mut f: impl FnMut(usize, bool),
    ) {
        if self.points.is_empty() {
            return;
        }
        let half_diagonal = 0.5 * self.cell * 3f64.sqrt();
        let r = Vector3::repeat(radius);
        let grid_hi = self.origin
            + Vector3::repeat(self.cell).component_mul(&Vector3::from(self.dims.map(|d| d as f64)));
        // Only the part of the segment within `radius` of the grid's box can be near a point:
        // clipped to it, a segment of any length is cut into at most a grid's width of pieces.
        let Some((a, b)) = clip_segment(a, b, &(self.origin - r), &(grid_hi + r)) else {
            return;
        };
        let (a, b) = (&a, &b);
        // Long segments are cut into pieces about a cell long, so the boxes searched stay thin.
        let pieces = ((b - a).norm() / self.cell).ceil().max(1.0) as usize;
        for s in 0..pieces {
            let p = a + (b - a) * (s as f64 / pieces as f64);
            let q = a + (b - a) * ((s + 1) as f64 / pieces as f64);
            let (lo, hi) = (p.inf(&q) - r, p.sup(&q) + r);
            if (0..3).any(|k| hi[k] < self.origin[k] || lo[k] > grid_hi[k]) {
                continue;
            }
            let (ca, cb) = (self.cell_of(&lo), self.cell_of(&hi));
            for k in ca[2]..=cb[2] {
                for j in ca[1]..=cb[1] {
                    for i in ca[0]..=cb[0] {
                        let flat = self.flat([i, j, k]);
                        if self.cell_start[flat] == self.cell_start[flat + 1] {
                            continue;
                        }
                        let centre = self.origin
                            + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5)
                                * self.cell;
                        let d = distance_to_segment(&centre, &p, &q);
                        if d <= radius + half_diagonal {
                            f(flat, d + half_diagonal <= radius);
                        }
                    }
                }
            }
        }
    }

    /// Calls `f(index)` for every point within `radius` of the segment `a`–`b`, possibly more
    /// than once for the same point.
    pub fn for_each_near_segment(
        &self,
        a: &Point3<f64>,
        b: &Point3<f64>,
        radius: f64,
        mut f: impl FnMut(usize),
    ) {
        self.for_each_cell_near_segment(a, b, radius, |cell, inside| {
            for &i in self.points_in_cell(cell) {
                if inside || distance_to_segment(&self.points[i as usize], a, b) <= radius {
                    f(i as usize);
                }
            }
        });
    }

    /// The index of the point nearest to `q` and its squared distance; `None` if the grid is empty.
    pub fn nearest(&self, q: &Point3<f64>) -> Option<(usize, f64)> {
        if self.points.is_empty() {
            return None;
        }
        let c = self.cell_of(q);
        let mut best: Option<(usize, f64)> = None;
        let max_ring = *self.dims.iter().max().unwrap();
        for ring in 0..=max_ring {
            let lo = [0, 1, 2].map(|k| c[k].saturating_sub(ring));
            let hi = [0, 1, 2].map(|k| (c[k] + ring).min(self.dims[k] - 1));
            for k in lo[2]..=hi[2] {
                for j in lo[1]..=hi[1] {
                    for i in lo[0]..=hi[0] {
                        let on_shell = [i, j, k]
                            .iter()
                            .zip(&c)
                            .any(|(&x, &cx)| x.abs_diff(cx) == ring);
                        if !on_shell {
                            continue;
                        }
                        for &p in self.points_in_cell(self.flat([i, j, k])) {
                            let d = (self.points[p as usize] - q).norm_squared();
                            if best.is_none_or(|(_, bd)| d < bd) {
                                best = Some((p as usize, d));
                            }
                        }
                    }
                }
            }
            // Every point in a farther shell is at least `ring · cell` away from q (also when q
            // lies outside the grid and `c` is its clamped cell).
            if best.is_some_and(|(_, bd)| bd.sqrt() <= ring as f64 * self.cell) {
                break;
            }
        }
        best
    }
}

/// The part of the segment `a`–`b` inside the box `lo`–`hi` (slab clipping), if any.
fn clip_segment(
    a: &Point3<f64>,
    b: &Point3<f64>,
    lo: &Point3<f64>,
    hi: &Point3<f64>,
) -> Option<(Point3<f64>, Point3<f64>)> {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..3 {
        if d[k] == 0.0 {
            if a[k] < lo[k] || a[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (u, v) = ((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]);
        t0 = t0.max(u.min(v));
        t1 = t1.min(u.max(v));
    }
    (t0 <= t1).then(|| (a + d * t0, a + d * t1))
}

/// Euclidean distance from `p` to the segment `a`–`b` (to `a` when the segment is a point).
pub fn distance_to_segment(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_points(n: usize, seed: u64, flat: bool) -> Vec<Point3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let z = if flat {
                    0.0
                } else {
                    rng.random_range(-1.0..1.0)
                };
                Point3::new(rng.random_range(-1.0..1.0), rng.random_range(-2.0..2.0), z)
            })
            .collect()
    }

    #[test]
    fn segment_distance() {
        let (a, b) = (Point3::new(0.0, 0.0, 0.0), Point3::new(2.0, 0.0, 0.0));
        assert_eq!(
            distance_to_segment(&Point3::new(1.0, 3.0, 0.0), &a, &b),
            3.0
        );
        assert_eq!(
            distance_to_segment(&Point3::new(-3.0, 4.0, 0.0), &a, &b),
            5.0
        );
        assert_eq!(
            distance_to_segment(&Point3::new(5.0, 4.0, 0.0), &a, &a),
            41f64.sqrt()
        );
    }

    #[test]
    fn nearest_matches_brute_force() {
        for flat in [false, true] {
            let grid = PointGrid::new(random_points(2000, 1, flat), 0.05);
            for q in random_points(300, 2, false)
                .iter()
                .chain(&[Point3::new(10.0, -7.0, 3.0)])
            {
                let (i, d) = grid.nearest(q).unwrap();
                let brute = grid
                    .points()
                    .iter()
                    .map(|p| (p - q).norm_squared())
                    .fold(f64::INFINITY, f64::min);
                assert_eq!(d, brute, "query {q}");
                assert_eq!((grid.points()[i] - q).norm_squared(), d);
            }
        }
        assert!(
            PointGrid::new(vec![], 1.0)
                .nearest(&Point3::origin())
                .is_none()
        );
    }

    #[test]
    fn a_segment_far_longer_than_the_grid_is_clipped_to_it() {
        // 2e12 m long through the grid (a path of 1e15 mm): without clipping, 2e13 pieces (a
        // hang). Distances to it are good to about ulp(1e12) = 1.2e-4 m.
        let grid = PointGrid::new(random_points(2000, 4, false), 0.1);
        let (a, b) = (Point3::new(-1e12, 0.0, 0.0), Point3::new(1e12, 0.0, 0.0));
        let mut cells = 0;
        grid.for_each_cell_near_segment(&a, &b, 0.2, |_, _| cells += 1);
        assert!(cells > 0 && cells < grid.num_cells() * 4, "{cells}");
        let near = |p: &Point3<f64>| p.y.hypot(p.z) <= 0.2 - 1e-3;
        let mut found = vec![false; grid.points().len()];
        grid.for_each_near_segment(&a, &b, 0.2, |i| found[i] = true);
        for (p, f) in grid.points().iter().zip(&found) {
            assert!(!near(p) || *f, "{p} is within the radius");
        }
        // Entirely beyond the grid: nothing.
        let far = Point3::new(1e12, 5.0, 0.0);
        grid.for_each_cell_near_segment(&far, &(far + Vector3::new(1e12, 0.0, 0.0)), 0.2, |_, _| panic!("no cell is near"));
    }

    #[test]
    fn near_segment_matches_brute_force() {
        let grid = PointGrid::new(random_points(5000, 3, false), 0.1);
        let (a, b) = (Point3::new(-0.9, -1.9, -0.8), Point3::new(0.8, 1.7, 0.9));
        let mut found = Vec::new();
        grid.for_each_near_segment(&a, &b, 0.15, |i| found.push(i));
        found.sort();
        found.dedup();
        let brute: Vec<usize> = (0..5000)
            .filter(|&i| distance_to_segment(&grid.points()[i], &a, &b) <= 0.15)
            .collect();
        assert!(!brute.is_empty());
        assert_eq!(found, brute);
    }
}
