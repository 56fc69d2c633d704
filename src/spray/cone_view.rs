//! What the nozzle sees of the part during one spray sample: the faces in the spray cone and
//! within range, projected onto the gun's image plane and binned, so that a face's occlusion
//! ray and the cone's quadrature rays are tested against the few faces that project near them
//! instead of the whole mesh's hierarchy.
//!
//! It is exact, not a depth-buffer approximation: the bins only select candidates, and every
//! candidate is tested in 3-D in `f64` (a plane-side test, then Möller–Trumbore). On a closed,
//! outward-oriented mesh with the nozzle outside it, only the faces turned towards the nozzle
//! can block a ray (a segment between two points outside that crosses the surface leaves the
//! solid through such a face, and a ray from outside first enters through one), so the faces
//! turned away are culled whole by the [`FaceTree`]; otherwise every face in the cone is a
//! candidate.

use nalgebra::{Matrix3, Point3, Unit, UnitQuaternion, Vector3};

use super::deposition::{ConeQuadrature, FaceRecord, PaintSurface, RAY_OFFSET_M, quadrature_rotation};
use super::{ConeFlux, SprayGun};
use crate::geometry::face_tree::RangeCone;

/// Vertices closer than this to the nozzle's image plane (or behind it) are not projected; their
/// faces are candidates for every ray, m.
const MIN_DEPTH_M: f64 = 1e-6;

/// A face as a ray target: a corner, two edges, its plane and the nozzle's side of it.
#[derive(Debug, Clone, Copy)]
struct Target {
    a: Point3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    normal: Vector3<f64>,
    plane_offset: f64,
    /// Signed distance of the nozzle from the plane, m.
    nozzle_side: f64,
    /// Depth of its nearest corner along the spray axis, m.
    nearest_z: f64,
    /// Its image's bounds `[u0, u1, v0, v1]` (unbounded when it is not projected).
    image: [f64; 4],
}

/// Whether a segment whose ends lie at signed distances `a` and `b` from a plane stays on one
/// side of it.
#[inline(always)]
fn one_side(a: f64, b: f64) -> bool {
    (a > 0.0 && b > 0.0) || (a < 0.0 && b < 0.0)
}

impl Target {
    /// Whether the segment from `origin` along the unit `dir`, `t` in `[0, t_max]`, crosses the
    /// face, given that its ends are not on one side of the face's plane (Möller–Trumbore).
    #[inline(never)]
    fn crossed_by(&self, origin: &Point3<f64>, dir: &Vector3<f64>, t_max: f64) -> bool {
        let p = dir.cross(&self.e2);
        let det = self.e1.dot(&p);
        if det == 0.0 {
            return false;
        }
        let inv = 1.0 / det;
        let s = origin - self.a;
        let u = s.dot(&p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return false;
        }
        let q = s.cross(&self.e1);
        let v = dir.dot(&q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return false;
        }
        let t = self.e2.dot(&q) * inv;
        (0.0..=t_max).contains(&t)
    }

    fn side(&self, x: &Point3<f64>) -> f64 {
        self.normal.dot(&x.coords) - self.plane_offset
    }
}

/// A target in one image bin: its depth and image bounds beside its index, so that most
/// candidates are turned down without touching the target itself.
#[derive(Debug, Clone, Copy, Default)]
struct BinEntry {
    nearest_z: f64,
    image: [f64; 4],
    target: u32,
}

/// A face that receives paint unless something blocks its occlusion ray, which starts at
/// `origin` (off the centroid along the normal by the ray offset).
#[derive(Debug, Clone, Copy)]
struct Receiver {
    face: usize,
    rate: f64,
    origin: Point3<f64>,
}

/// Square bins over the image plane `z = 1` of the gun's frame, `[-half, half]²`.
#[derive(Debug, Clone, Copy)]
struct ImageBins {
    per_side: usize,
    half: f64,
    /// Bins per unit of the image plane.
    per_unit: f64,
}

impl ImageBins {
    fn new(per_side: usize, half: f64) -> Self {
        Self {
            per_side,
            half,
            per_unit: per_side as f64 / (2.0 * half),
        }
    }

    /// The bin column (or row) of image coordinate `u`: monotonic in `u`, which is all the
    /// targets' bin rectangles and the rays' bins need to agree.
    fn index(&self, u: f64) -> usize {
        let k = (u + self.half) * self.per_unit;
        // Truncation is the floor here (k > 0), without the libm call that `floor` is on the
        // x86-64 baseline.
        if k > 0.0 { (k as usize).min(self.per_side - 1) } else { 0 }
    }

    fn bin(&self, u: f64, v: f64) -> usize {
        self.index(v) * self.per_side + self.index(u)
    }
}

/// Scratch space and the quadrature's image, reused from one spray sample to the next.
pub struct ConeView {
    flux: ConeFlux,
    bins: ImageBins,
    /// Quadrature rays: gun-frame direction, share of the paint, image point.
    rays: Vec<(Vector3<f64>, f64, f64, f64)>,
    stack: Vec<u32>,
    /// Slots (in the tree's order) of the faces in the cone.
    faces: Vec<usize>,
    targets: Vec<Target>,
    /// Per target, its bin rectangle `[i0, i1, j0, j1]`, or `None` when it is not projected.
    rects: Vec<Option<[u16; 4]>>,
    near: Vec<u32>,
    /// The targets by increasing depth.
    by_depth: Vec<(u64, u32)>,
    bin_start: Vec<u32>,
    /// Each bin's next free entry while the bins are filled (kept to save a 64 KB allocation,
    /// and the kernel's page zeroing, per sample).
    bin_next: Vec<u32>,
    /// Every bin's entries, nearest first: what a ray's first tests need, side by side.
    bin_entries: Vec<BinEntry>,
    receivers: Vec<Receiver>,
}

impl ConeView {
    /// A view of `surface` for `gun`, with `quadrature`'s rays for the missed paint.
    pub fn new(surface: &PaintSurface, gun: &SprayGun, quadrature: &ConeQuadrature) -> Self {
        let half = gun.cone_half_angle_deg.to_radians().tan();
        // Bins about as wide as a face seen from the standoff, so a face covers a few.
        let face_width = surface.mean_edge_m() / gun.standoff_m / 2.0;
        let per_side = ((2.0 * half / face_width.max(1e-9)).ceil() as usize).clamp(4, 128);
        let bins = ImageBins::new(per_side, half);
        let rays = quadrature
            .rays()
            .iter()
            .map(|(d, w)| (d.into_inner(), *w, d.x / d.z, d.y / d.z))
            .collect();
        Self {
            flux: gun.flux(),
            bins,
            rays,
            stack: Vec::new(),
            faces: Vec::new(),
            targets: Vec::new(),
            rects: Vec::new(),
            near: Vec::new(),
            by_depth: Vec::new(),
            bin_start: Vec::new(),
            bin_next: Vec::new(),
            bin_entries: Vec::new(),
            receivers: Vec::new(),
        }
    }

    /// The cone of the spray from `nozzle` along `axis`, and whether faces turned away from the
    /// nozzle may be culled (a closed, outward mesh with the nozzle outside it).
    pub(super) fn spray_cone(surface: &PaintSurface, gun: &SprayGun, nozzle: &Point3<f64>, axis: &Unit<Vector3<f64>>) -> (RangeCone, bool) {
        // A receiver's sight line starts off its face by the ray offset, so it may leave the cone
        // (or the range) by that much: occluders that near the cone are gathered too.
        let cone = RangeCone::new(*nozzle, *axis, gun.cone_half_angle_deg.to_radians(), gun.max_range_m)
            .with_slack(2.0 * RAY_OFFSET_M);
        (cone, surface.closed_outward() && !surface.encloses_nozzle(nozzle, axis))
    }

    /// The faces (slots in the tree's order) that may reach into `cone` (their bounding balls
    /// touch it), into `self.faces`; with `front_only`, leaves turned away from every apex of the
    /// cone are skipped.
    pub(super) fn query(&mut self, surface: &PaintSurface, cone: &RangeCone, front_only: bool) {
        self.faces.clear();
        let faces = &mut self.faces;
        surface.face_tree().for_each_face_in_cone(cone, front_only, &mut self.stack, |f, inside| {
            let record = surface.record(f);
            if inside || cone.may_touch_ball(&record.centroid, record.radius) {
                faces.push(f);
            }
        });
    }

    /// The faces of the last [`Self::query`].
    pub(super) fn queried(&self) -> &[usize] {
        &self.faces
    }

    /// Collects the faces in the cone from `nozzle` along `axis`, the receivers among them and
    /// the ray targets binned on the image plane of `to_gun` (part frame to gun frame).
    fn gather(
        &mut self,
        surface: &PaintSurface,
        gun: &SprayGun,
        nozzle: &Point3<f64>,
        axis: &Unit<Vector3<f64>>,
        to_gun: &Matrix3<f64>,
    ) {
        let (cone, front_only) = Self::spray_cone(surface, gun, nozzle, axis);
        self.query(surface, &cone, front_only);
        let mut receivers = std::mem::take(&mut self.receivers);
        receivers.clear();
        let flux = self.flux;
        self.bin_targets(surface, front_only, nozzle, to_gun, |record| {
            if let Some(rate) = PaintSurface::unshadowed_growth(&flux, nozzle, axis, &record.centroid, &record.normal) {
                let origin = record.centroid + record.normal * RAY_OFFSET_M;
                receivers.push(Receiver { face: record.face, rate, origin });
            }
        });
        self.receivers = receivers;
    }

    /// Makes ray targets of the queried faces that may block a sight line to `nozzle` (with
    /// `front_only` those turned towards the nozzle) and bins them on the image plane of
    /// `to_gun` (part frame to gun frame), nearest first; calls `on_face` with each.
    pub(super) fn bin_targets(
        &mut self,
        surface: &PaintSurface,
        front_only: bool,
        nozzle: &Point3<f64>,
        to_gun: &Matrix3<f64>,
        mut on_face: impl FnMut(&FaceRecord),
    ) {
        self.targets.clear();
        self.rects.clear();
        self.near.clear();
        for &slot in &self.faces {
            let record = surface.record(slot);
            let (normal, plane_offset) = (record.normal, record.plane_offset);
            let [a, b, c] = record.corners;
            let nozzle_side = normal.dot(&nozzle.coords) - plane_offset;
            if front_only && nozzle_side <= 0.0 {
                continue;
            }
            on_face(record);
            let local = [a, b, c].map(|v| to_gun * (v - nozzle));
            let (mut lo, mut hi) = ([f64::NEG_INFINITY; 2], [f64::INFINITY; 2]);
            let rect = if local.iter().all(|q| q.z > MIN_DEPTH_M) {
                (lo, hi) = ([f64::MAX; 2], [f64::MIN; 2]);
                for q in &local {
                    let uv = [q.x / q.z, q.y / q.z];
                    for k in 0..2 {
                        lo[k] = lo[k].min(uv[k]);
                        hi[k] = hi[k].max(uv[k]);
                    }
                }
                let [i0, i1, j0, j1] = [
                    self.bins.index(lo[0]),
                    self.bins.index(hi[0]),
                    self.bins.index(lo[1]),
                    self.bins.index(hi[1]),
                ];
                Some([i0 as u16, i1 as u16, j0 as u16, j1 as u16])
            } else {
                self.near.push(self.targets.len() as u32);
                None
            };
            self.targets.push(Target {
                a,
                e1: b - a,
                e2: c - a,
                normal,
                plane_offset,
                nozzle_side,
                nearest_z: local.iter().map(|q| q.z).fold(f64::MAX, f64::min),
                image: [lo[0], hi[0], lo[1], hi[1]],
            });
            self.rects.push(rect);
        }
        // Counting sort of the targets into their bins.
        let n = self.bins.per_side;
        self.bin_start.clear();
        self.bin_start.resize(n * n + 1, 0);
        for [i0, i1, j0, j1] in self.rects.iter().flatten().copied() {
            for j in j0..=j1 {
                for i in i0..=i1 {
                    self.bin_start[j as usize * n + i as usize + 1] += 1;
                }
            }
        }
        for k in 0..n * n {
            self.bin_start[k + 1] += self.bin_start[k];
        }
        self.bin_entries.clear();
        self.bin_entries.resize(self.bin_start[n * n] as usize, BinEntry::default());
        // Each bin's targets nearest first, so a sight line stops at its own depth.
        // Sorted on the depth's bits with the index beside it: for the positive depths of the
        // projected targets the bits order as the numbers do (the unprojected ones, which may
        // be negative, are not binned), and sorting the pairs themselves avoids an indirect
        // comparison.
        self.by_depth.clear();
        self.by_depth
            .extend(self.targets.iter().enumerate().map(|(t, target)| (target.nearest_z.to_bits(), t as u32)));
        self.by_depth.sort_unstable();
        self.bin_next.clone_from(&self.bin_start);
        let next = &mut self.bin_next;
        for &(_, t) in &self.by_depth {
            let Some([i0, i1, j0, j1]) = self.rects[t as usize] else { continue };
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let k = j as usize * n + i as usize;
                    let target = &self.targets[t as usize];
                    self.bin_entries[next[k] as usize] = BinEntry {
                        nearest_z: target.nearest_z,
                        image: target.image,
                        target: t,
                    };
                    next[k] += 1;
                }
            }
        }
    }

    /// Whether any target that may cross the ray through image point `(u, v)` up to depth
    /// `max_z` (those of its bin whose image holds it and that reach that near, and the
    /// unprojected ones) satisfies `hit`.
    #[inline(always)]
    fn any_candidate(&self, u: f64, v: f64, max_z: f64, mut hit: impl FnMut(&Target) -> bool) -> bool {
        let bin = self.bins.bin(u, v);
        let range = self.bin_start[bin] as usize..self.bin_start[bin + 1] as usize;
        for entry in &self.bin_entries[range] {
            if entry.nearest_z > max_z {
                break;
            }
            let [u0, u1, v0, v1] = entry.image;
            if u0 <= u && u <= u1 && v0 <= v && v <= v1 && hit(&self.targets[entry.target as usize]) {
                return true;
            }
        }
        self.near.iter().any(|&t| hit(&self.targets[t as usize]))
    }

    /// Sprays from `nozzle` along `axis` onto `surface`: calls `f(face, rate)` with the film
    /// growth rate (m/s) of every face the spray reaches, each once, and returns the dry-film
    /// volume rate landing (m³/s) and the share of the cone's paint that hits nothing within
    /// range (by the quadrature).
    pub fn spray(
        &mut self,
        surface: &PaintSurface,
        gun: &SprayGun,
        nozzle: &Point3<f64>,
        axis: &Unit<Vector3<f64>>,
        mut f: impl FnMut(usize, f64),
    ) -> (f64, f64) {
        let rotation: UnitQuaternion<f64> = quadrature_rotation(axis);
        let to_gun = rotation.inverse().to_rotation_matrix().into_inner();
        self.gather(surface, gun, nozzle, axis, &to_gun);
        let mut landed = 0.0;
        for r in &self.receivers {
            if !self.blocked(&r.origin, nozzle, &to_gun) {
                landed += r.rate * surface.areas()[r.face];
                f(r.face, r.rate);
            }
        }
        (landed, self.missed_share(gun, nozzle, &rotation))
    }

    /// Whether the binned targets block the sight line from `origin` (a receiver's, off its face
    /// by the ray offset) to `nozzle`, the targets' nozzle.
    pub(super) fn blocked(&self, origin: &Point3<f64>, nozzle: &Point3<f64>, to_gun: &Matrix3<f64>) -> bool {
        let to_nozzle = nozzle - origin;
        let length = to_nozzle.norm();
        let dir = to_nozzle / length;
        let t_max = length - RAY_OFFSET_M;
        let sight = |t: &Target| !one_side(t.side(origin), t.nozzle_side) && t.crossed_by(origin, &dir, t_max);
        let q = to_gun * (origin - nozzle);
        if q.z > MIN_DEPTH_M {
            self.any_candidate(q.x / q.z, q.y / q.z, q.z, sight)
        } else {
            self.targets.iter().any(sight)
        }
    }

    /// The share of the cone's paint from `nozzle` (spray axis `rotation · z`, the binned
    /// targets' nozzle and image plane) that hits no target within the gun's range, by the
    /// quadrature.
    pub(super) fn missed_share(&self, gun: &SprayGun, nozzle: &Point3<f64>, rotation: &UnitQuaternion<f64>) -> f64 {
        let range = gun.max_range_m;
        self.rays
            .iter()
            .filter(|(local, _, u, v)| {
                let dir = rotation * local;
                !self.any_candidate(*u, *v, f64::INFINITY, |t| {
                    !one_side(t.nozzle_side, t.nozzle_side + range * t.normal.dot(&dir))
                        && t.crossed_by(nozzle, &dir, range)
                })
            })
            .map(|(_, w, _, _)| w)
            .sum()
    }
}
