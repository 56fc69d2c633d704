//! Paint deposition on a part's mesh from a sequence of nozzle poses.
//!
//! Each face gets the film growth `F(θ)·cos ψ / d²` of [`SprayGun`] at its centroid, unless the
//! segment from the centroid to the nozzle is blocked by the part (self-occlusion: inside shelves
//! and containers a wall shadows the faces behind it). Independently, a quadrature of rays over
//! the cone measures the paint that hits nothing within range (overspray); the two together
//! account for the paint sprayed, which a test checks.

use nalgebra::{Point3, Unit, Vector3};
use rayon::prelude::*;

use super::SprayGun;
use crate::geometry::{MeshBvh, PointGrid, TriMesh};

/// A part surface prepared for deposition: its mesh, face data and the spatial indexes.
pub struct PaintSurface {
    mesh: TriMesh,
    bvh: MeshBvh,
    centroids: PointGrid,
    areas: Vec<f64>,
    normals: Vec<Unit<Vector3<f64>>>,
}

/// Occlusion rays start this far off the face along its normal, so that they do not hit the face
/// itself (parry works in f32), m.
const RAY_OFFSET_M: f64 = 1e-4;

impl PaintSurface {
    /// Prepares `mesh` (part frame, metres; refine it first for resolved maps).
    pub fn new(mesh: TriMesh) -> Self {
        let centroids = mesh.face_centroids();
        let areas = mesh.face_areas();
        let normals = mesh.face_normals();
        let mean_edge = (mesh.total_area() / mesh.num_faces() as f64).sqrt();
        Self {
            bvh: MeshBvh::new(&mesh),
            centroids: PointGrid::new(centroids, 4.0 * mean_edge),
            areas,
            normals,
            mesh,
        }
    }

    /// The mesh.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// Face areas, m².
    pub fn areas(&self) -> &[f64] {
        &self.areas
    }

    /// Calls `f(face, rate)` with the film growth rate (m/s of dry film) of every face the spray
    /// from `nozzle` along `axis` reaches; `visited` (one entry per face, any content) keeps a
    /// face from being counted twice. Returns the dry-film volume rate landing, m³/s.
    pub fn for_each_deposit(
        &self,
        gun: &SprayGun,
        nozzle: &Point3<f64>,
        axis: &Unit<Vector3<f64>>,
        visited: &mut Visited,
        mut f: impl FnMut(usize, f64),
    ) -> f64 {
        visited.next_round(self.areas.len());
        let tan_alpha = gun.cone_half_angle_deg.to_radians().tan();
        let range = gun.max_range_m;
        let mut landed = 0.0;
        // The cone is searched as a few capsules along its axis, each as wide as the cone at its
        // far end, so the candidate set stays close to the cone.
        const PIECES: usize = 4;
        for piece in 0..PIECES {
            let t0 = range * piece as f64 / PIECES as f64;
            let t1 = range * (piece + 1) as f64 / PIECES as f64;
            let (a, b) = (nozzle + axis.into_inner() * t0, nozzle + axis.into_inner() * t1);
            self.centroids
                .for_each_near_segment(&a, &b, t1 * tan_alpha, |face| {
                    if !visited.first_visit(face) {
                        return;
                    }
                    let Some(growth) = self.face_growth(gun, nozzle, axis, face) else {
                        return;
                    };
                    landed += growth * self.areas[face];
                    f(face, growth);
                });
        }
        landed
    }

    /// The film growth rate of `face` (m/s) sprayed from `nozzle` along `axis`: `None` outside
    /// the cone or range, facing away, or shadowed by the part.
    pub fn face_growth(
        &self,
        gun: &SprayGun,
        nozzle: &Point3<f64>,
        axis: &Unit<Vector3<f64>>,
        face: usize,
    ) -> Option<f64> {
        let c = self.centroids.points()[face];
        let w = c - nozzle;
        let d = w.norm();
        if d > gun.max_range_m || d <= 0.0 {
            return None;
        }
        let cos_theta = w.dot(axis) / d;
        if cos_theta < gun.cos_half_angle() {
            return None;
        }
        let n = self.normals[face].into_inner();
        let cos_psi = -n.dot(&w) / d;
        if cos_psi <= 0.0 {
            return None;
        }
        let origin = c + n * RAY_OFFSET_M;
        let to_nozzle = nozzle - origin;
        let length = to_nozzle.norm();
        let blocked = self
            .bvh
            .cast_ray(
                &origin,
                &Unit::new_unchecked(to_nozzle / length),
                length - RAY_OFFSET_M,
            )
            .is_some();
        (!blocked).then(|| gun.solids_rate_m3_s() * gun.angular_density(cos_theta) * cos_psi / (d * d))
    }

    /// Share of the cone's paint that hits nothing within the gun's range, by `quadrature`.
    pub fn missed_share(
        &self,
        gun: &SprayGun,
        nozzle: &Point3<f64>,
        axis: &Unit<Vector3<f64>>,
        quadrature: &ConeQuadrature,
    ) -> f64 {
        let rotation = nalgebra::UnitQuaternion::rotation_between(&Vector3::z(), axis)
            .unwrap_or_else(|| {
                nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            });
        quadrature
            .rays
            .iter()
            .filter(|(local, _)| {
                let dir = Unit::new_unchecked(rotation * local.into_inner());
                self.bvh.cast_ray(nozzle, &dir, gun.max_range_m).is_none()
            })
            .map(|(_, w)| w)
            .sum()
    }
}

/// Per-face visit marks for one cone query after another, without clearing between them.
#[derive(Debug, Default)]
pub struct Visited {
    round: u32,
    marks: Vec<u32>,
}

impl Visited {
    fn next_round(&mut self, faces: usize) {
        if self.marks.len() != faces || self.round == u32::MAX {
            self.marks = vec![0; faces];
            self.round = 0;
        }
        self.round += 1;
    }

    fn first_visit(&mut self, face: usize) -> bool {
        let fresh = self.marks[face] != self.round;
        self.marks[face] = self.round;
        fresh
    }
}

/// Ray directions over the cone (in a frame whose z axis is the spray axis) with the share of
/// the paint each carries: midpoint rings × sectors of the reference footprint, weights summing
/// to 1.
#[derive(Debug, Clone)]
pub struct ConeQuadrature {
    rays: Vec<(Unit<Vector3<f64>>, f64)>,
}

impl ConeQuadrature {
    /// `rings` × `sectors` rays for `gun`.
    pub fn new(gun: &SprayGun, rings: usize, sectors: usize) -> Self {
        let big_r = gun.footprint_radius_m();
        let h = gun.standoff_m;
        let dr = big_r / rings as f64;
        let mut rays = Vec::with_capacity(rings * sectors);
        for i in 0..rings {
            let r = (i as f64 + 0.5) * dr;
            let weight = gun.footprint_density(r) * std::f64::consts::TAU * r * dr / sectors as f64;
            for k in 0..sectors {
                // Offset alternate rings by half a sector so rays do not line up radially.
                let phi = std::f64::consts::TAU * (k as f64 + 0.5 * (i % 2) as f64) / sectors as f64;
                let dir = Unit::new_normalize(Vector3::new(r * phi.cos(), r * phi.sin(), h));
                rays.push((dir, weight));
            }
        }
        let total: f64 = rays.iter().map(|(_, w)| w).sum();
        for (_, w) in &mut rays {
            *w /= total;
        }
        Self { rays }
    }
}

impl Default for ConeQuadrature {
    /// 16 rings × 32 sectors of the default gun.
    fn default() -> Self {
        Self::new(&SprayGun::default(), 16, 32)
    }
}

/// One spraying instant: the nozzle pose (part frame) and how long it stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpraySample {
    /// Time of the sample, s.
    pub time_s: f64,
    /// Nozzle position, m.
    pub nozzle: Point3<f64>,
    /// Spray axis.
    pub axis: Unit<Vector3<f64>>,
    /// Duration the sample represents, s.
    pub duration_s: f64,
}

/// The film on the part after a program, with the paint's balance sheet.
#[derive(Debug, Clone, PartialEq)]
pub struct Deposition {
    /// Dry film thickness of every face, m.
    pub thickness_m: Vec<f64>,
    /// Film thickness of every face at a few times during the program, µm (f32 to keep them
    /// small): `(time_s, thickness)`, in time order; the last one is the final film.
    pub snapshots: Vec<(f64, Vec<f32>)>,
    /// Dry-film volume that left the gun, m³.
    pub sprayed_m3: f64,
    /// Of it, lost to the air and bounce-back (the gun's transfer efficiency), m³.
    pub lost_m3: f64,
    /// Landed on the part, m³ (Σ thickness × area).
    pub landed_m3: f64,
    /// Hit nothing within range, m³ (the ray quadrature).
    pub missed_m3: f64,
}

impl Deposition {
    /// `(landed + missed + lost − sprayed) / sprayed`: how well the face sum and the ray
    /// quadrature agree on where the paint went.
    pub fn balance_error(&self) -> f64 {
        if self.sprayed_m3 <= 0.0 {
            return 0.0;
        }
        (self.landed_m3 + self.missed_m3 + self.lost_m3 - self.sprayed_m3) / self.sprayed_m3
    }
}

/// Deposits the paint of `samples` (in time order) on `surface`, keeping `snapshots` intermediate
/// films (at least one, the final film). Runs in parallel over time.
pub fn deposit(
    surface: &PaintSurface,
    gun: &SprayGun,
    samples: &[SpraySample],
    snapshots: usize,
    quadrature: &ConeQuadrature,
) -> Deposition {
    let faces = surface.areas.len();
    let chunks = snapshots.max(1).min(samples.len().max(1));
    let per_chunk = samples.len().div_ceil(chunks).max(1);
    // Each chunk of samples deposits into its own film; snapshots are their running sums.
    let partial: Vec<(f64, Vec<f64>, f64, f64)> = samples
        .par_chunks(per_chunk)
        .map(|chunk| {
            let mut film = vec![0.0; faces];
            let mut visited = Visited::default();
            let (mut landed, mut missed) = (0.0, 0.0);
            for s in chunk {
                landed += s.duration_s
                    * surface.for_each_deposit(gun, &s.nozzle, &s.axis, &mut visited, |f, rate| {
                        film[f] += rate * s.duration_s;
                    });
                missed += s.duration_s
                    * gun.solids_rate_m3_s()
                    * surface.missed_share(gun, &s.nozzle, &s.axis, quadrature);
            }
            let end = chunk.last().map_or(0.0, |s| s.time_s + s.duration_s);
            (end, film, landed, missed)
        })
        .collect();
    let mut thickness_m = vec![0.0; faces];
    let mut out_snapshots = Vec::with_capacity(partial.len());
    let (mut landed_sum, mut missed_m3) = (0.0, 0.0);
    for (end, film, landed, missed) in partial {
        for (t, d) in thickness_m.iter_mut().zip(&film) {
            *t += d;
        }
        landed_sum += landed;
        missed_m3 += missed;
        out_snapshots.push((end, thickness_m.iter().map(|t| (t * 1e6) as f32).collect()));
    }
    if out_snapshots.is_empty() {
        out_snapshots.push((0.0, vec![0.0; faces]));
    }
    let sprayed_m3: f64 = samples
        .iter()
        .map(|s| s.duration_s * gun.sprayed_solids_m3_s())
        .sum();
    let landed_m3: f64 = thickness_m.iter().zip(&surface.areas).map(|(t, a)| t * a).sum();
    debug_assert!((landed_m3 - landed_sum).abs() <= 1e-9 * landed_m3.max(1e-30) + 1e-18);
    Deposition {
        thickness_m,
        snapshots: out_snapshots,
        lost_m3: sprayed_m3 * (1.0 - gun.transfer_efficiency),
        sprayed_m3,
        landed_m3,
        missed_m3,
    }
}

/// Per-vertex values from per-face ones: the area-weighted mean over the faces around each
/// vertex (for display).
pub fn face_to_vertex(mesh: &TriMesh, areas: &[f64], face_values: &[f64]) -> Vec<f64> {
    let mut sum = vec![0.0; mesh.vertices().len()];
    let mut weight = vec![0.0; mesh.vertices().len()];
    for ((f, a), v) in mesh.faces().iter().zip(areas).zip(face_values) {
        for &i in f {
            sum[i as usize] += a * v;
            weight[i as usize] += a;
        }
    }
    sum.iter()
        .zip(&weight)
        .map(|(s, w)| if *w > 0.0 { s / w } else { 0.0 })
        .collect()
}

#[cfg(test)]
#[path = "deposition_tests.rs"]
mod tests;
