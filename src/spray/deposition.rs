//! Paint deposition on a part's mesh from a sequence of nozzle poses.
//!
//! Each face gets the film growth `F(θ)·cos ψ / d²` of [`SprayGun`] at its centroid, unless the
//! segment from the centroid to the nozzle is blocked by the part (self-occlusion: inside shelves
//! and containers a wall shadows the faces behind it). Independently, a quadrature of rays over
//! the cone measures the paint that hits nothing within range (overspray); the two together
//! account for the paint sprayed, which a test checks. [`super::ConeView`] answers both for one
//! spray sample from the faces in the cone, and the sweeps of [`SweepOptions`] for runs of
//! consecutive samples; [`PaintSurface::face_growth`] and [`PaintSurface::missed_share`] are the
//! same definitions on the whole mesh's hierarchy, the reference the tests and
//! `covsim bench eval` hold them to.

use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};
use rayon::prelude::*;

use super::{ConeFlux, SprayGun};
use super::sweep::{SweepOptions, Sweeper};
use crate::geometry::face_tree::FaceTree;
use crate::geometry::{MeshBvh, TriMesh};

/// A face as the cone query reads it, stored in the [`FaceTree`]'s order so that the faces of
/// a leaf are read side by side.
#[derive(Debug, Clone, Copy)]
pub(super) struct FaceRecord {
    /// The face's index in the mesh.
    pub face: usize,
    /// Its corners.
    pub corners: [Point3<f64>; 3],
    /// Its unit normal.
    pub normal: Vector3<f64>,
    /// `normal · corner`: the plane is `normal · x = plane_offset`.
    pub plane_offset: f64,
    /// Its centroid.
    pub centroid: Point3<f64>,
    /// Distance from the centroid to the farthest corner, m.
    pub radius: f64,
}

/// A part surface prepared for deposition: its mesh, face data and the spatial indexes.
pub struct PaintSurface {
    mesh: TriMesh,
    bvh: MeshBvh,
    tree: FaceTree,
    /// The faces in the tree's order.
    records: Vec<FaceRecord>,
    centroids: Vec<Point3<f64>>,
    areas: Vec<f64>,
    normals: Vec<Unit<Vector3<f64>>>,
    closed_outward: bool,
    mean_edge_m: f64,
}

/// Occlusion rays start this far off the face along its normal, so that they do not hit the face
/// itself (parry works in f32), m.
pub(super) const RAY_OFFSET_M: f64 = 1e-4;

/// The rotation taking the quadrature's frame (z = spray axis) to `axis`.
pub(super) fn quadrature_rotation(axis: &Unit<Vector3<f64>>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), axis).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

impl PaintSurface {
    /// Prepares `mesh` (part frame, metres; refine it first for resolved maps).
    pub fn new(mesh: TriMesh) -> Self {
        let centroids = mesh.face_centroids();
        let areas = mesh.face_areas();
        let normals = mesh.face_normals();
        let tree = FaceTree::new(&mesh, &normals);
        let records = tree
            .order()
            .iter()
            .map(|&f| {
                let face = f as usize;
                let corners = mesh.triangle(face);
                let (normal, centroid) = (normals[face].into_inner(), centroids[face]);
                FaceRecord {
                    face,
                    corners,
                    normal,
                    plane_offset: normal.dot(&corners[0].coords),
                    centroid,
                    radius: corners.iter().map(|v| (v - centroid).norm()).fold(0.0, f64::max),
                }
            })
            .collect();
        let mean_edge_m = (mesh.total_area() / mesh.num_faces() as f64).sqrt();
        Self {
            bvh: MeshBvh::new(&mesh),
            tree,
            records,
            closed_outward: mesh.is_closed_outward(),
            centroids,
            areas,
            normals,
            mean_edge_m,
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

    pub(super) fn face_tree(&self) -> &FaceTree {
        &self.tree
    }
    /// The face in slot `slot` of the tree's order.
    pub(super) fn record(&self, slot: usize) -> &FaceRecord {
        &self.records[slot]
    }

    /// The side of a square of a face's mean area, m.
    pub(super) fn mean_edge_m(&self) -> f64 {
        self.mean_edge_m
    }

    /// Whether the mesh is closed with its normals outwards (then faces turned away from an
    /// outside nozzle can block nothing).
    pub(super) fn closed_outward(&self) -> bool {
        self.closed_outward
    }

    /// Whether `nozzle` is inside the closed surface: the first face its axis ray meets is
    /// left, not entered.
    pub(super) fn encloses_nozzle(&self, nozzle: &Point3<f64>, axis: &Unit<Vector3<f64>>) -> bool {
        self.bvh
            .cast_ray(nozzle, axis, f64::from(f32::MAX))
            .is_some_and(|hit| self.normals[hit.face].dot(axis) > 0.0)
    }

    /// The film growth rate (m/s) of a face at `centroid` with unit `normal` sprayed from
    /// `nozzle` along `axis` if nothing shadows it: `None` outside the cone or range, or facing
    /// away.
    pub(super) fn unshadowed_growth(
        flux: &ConeFlux,
        nozzle: &Point3<f64>,
        axis: &Unit<Vector3<f64>>,
        centroid: &Point3<f64>,
        normal: &Vector3<f64>,
    ) -> Option<f64> {
        let w = centroid - nozzle;
        let dist2 = w.norm_squared();
        let range = flux.max_range_m();
        if dist2 > range * range || dist2 <= 0.0 {
            return None;
        }
        // In the cone: cos θ = along / d ≥ cos α, squared.
        let along = w.dot(axis);
        let cos_half = flux.cos_half_angle();
        if along <= 0.0 || along * along < cos_half * cos_half * dist2 {
            return None;
        }
        let facing = -normal.dot(&w);
        if facing <= 0.0 {
            return None;
        }
        Some(flux.growth_rate_at(along, dist2, facing))
    }

    /// The film growth rate of `face` (m/s) sprayed from `nozzle` along `axis`: `None` outside
    /// the cone or range, facing away, or shadowed by the part (an occlusion ray on the whole
    /// mesh's hierarchy: the reference for [`super::ConeView`]).
    pub fn face_growth(
        &self,
        flux: &ConeFlux,
        nozzle: &Point3<f64>,
        axis: &Unit<Vector3<f64>>,
        face: usize,
    ) -> Option<f64> {
        let rate = Self::unshadowed_growth(flux, nozzle, axis, &self.centroids[face], &self.normals[face])?;
        (!self.shadowed(face, nozzle)).then_some(rate)
    }

    /// Whether the part blocks the sight line from `face` (its centroid, off the face by the
    /// ray offset) to `nozzle`, by a ray on the whole mesh's hierarchy.
    pub(super) fn shadowed(&self, face: usize, nozzle: &Point3<f64>) -> bool {
        let origin = self.centroids[face] + self.normals[face].into_inner() * RAY_OFFSET_M;
        let to_nozzle = nozzle - origin;
        let length = to_nozzle.norm();
        self.bvh
            .cast_ray(&origin, &Unit::new_unchecked(to_nozzle / length), length - RAY_OFFSET_M)
            .is_some()
    }

    /// Share of the cone's paint that hits nothing within the gun's range, by `quadrature`.
    pub fn missed_share(
        &self,
        gun: &SprayGun,
        nozzle: &Point3<f64>,
        axis: &Unit<Vector3<f64>>,
        quadrature: &ConeQuadrature,
    ) -> f64 {
        let rotation = quadrature_rotation(axis);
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

    /// The rays: direction in the cone's frame (z = spray axis) and share of the paint.
    pub fn rays(&self) -> &[(Unit<Vector3<f64>>, f64)] {
        &self.rays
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
    /// Share of the gun's flow sprayed (the path's flow scale of the stroke; 1: the gun's).
    pub flow_scale: f64,
}

impl SpraySample {
    /// The paint the sample sprays, in seconds at the gun's flow: its duration × its flow scale
    /// (film is linear in both).
    pub fn dose_s(&self) -> f64 {
        self.duration_s * self.flow_scale
    }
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

/// The film one chunk of samples lays: a film of every face, reused from chunk to chunk, and
/// the faces it painted, so that a chunk costs what it paints rather than the whole mesh.
pub(super) struct ChunkFilm {
    thickness_m: Vec<f64>,
    /// The faces whose film became non-zero, each once (paint only adds).
    painted: Vec<u32>,
}

impl ChunkFilm {
    fn new(faces: usize) -> Self {
        Self {
            thickness_m: vec![0.0; faces],
            painted: Vec::new(),
        }
    }

    /// Adds `thickness_m` to the film of `face`.
    #[inline(always)]
    pub(super) fn add(&mut self, face: usize, thickness_m: f64) {
        self.add_with(face, |t| *t += thickness_m);
    }

    /// Lets `add` add to the film of `face`, m (one reference for many additions).
    #[inline(always)]
    pub(super) fn add_with(&mut self, face: usize, add: impl FnOnce(&mut f64)) {
        let thickness = &mut self.thickness_m[face];
        let was_bare = *thickness == 0.0;
        add(thickness);
        if was_bare && *thickness != 0.0 {
            self.painted.push(face as u32);
        }
    }

    /// The painted faces' films, leaving every film at 0 for the next chunk.
    fn take(&mut self) -> Vec<(u32, f64)> {
        let thickness = &mut self.thickness_m;
        self.painted.drain(..).map(|f| (f, std::mem::take(&mut thickness[f as usize]))).collect()
    }
}

/// Deposits the paint of `samples` (in time order) on `surface`, keeping `snapshots` intermediate
/// films (at least one, the final film), consecutive samples grouped into sweeps by `sweep`
/// ([`SweepOptions::per_sample`]: each on its own). Runs in parallel over time.
pub fn deposit(
    surface: &PaintSurface,
    gun: &SprayGun,
    samples: &[SpraySample],
    snapshots: usize,
    quadrature: &ConeQuadrature,
    sweep: &SweepOptions,
) -> Deposition {
    let faces = surface.areas.len();
    let chunks = snapshots.max(1).min(samples.len().max(1));
    let per_chunk = samples.len().div_ceil(chunks).max(1);
    // Each chunk of samples deposits into its own film; snapshots are their running sums. The
    // chunk films (and the sweepers' scratch) are one per thread, not a fresh zeroed film of
    // every face per chunk.
    let partial: Vec<(f64, Vec<(u32, f64)>, f64, f64)> = samples
        .par_chunks(per_chunk)
        .map_init(
            || (ChunkFilm::new(faces), Sweeper::new(surface, gun, quadrature)),
            |(film, sweeper), chunk| {
                let (landed, missed) = sweeper.paint(surface, gun, chunk, sweep, film);
                let end = chunk.last().map_or(0.0, |s| s.time_s + s.duration_s);
                (end, film.take(), landed, missed)
            },
        )
        .collect();
    let mut thickness_m = vec![0.0; faces];
    let mut out_snapshots = Vec::with_capacity(partial.len());
    let (mut landed_sum, mut missed_m3) = (0.0, 0.0);
    for (end, delta, landed, missed) in partial {
        // Adding only the painted faces' films sums the same numbers in the same order as
        // adding every face's (the others add 0).
        for (f, d) in delta {
            thickness_m[f as usize] += d;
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
        .map(|s| s.dose_s() * gun.sprayed_solids_m3_s())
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

/// The film each group of samples lays (`groups`: ranges of `samples`), each sample on its own
/// ([`SweepOptions::per_sample`]): the faces a group paints and their film, m, in the groups'
/// order. Deposition is linear in the samples' durations, so these are the columns of the map
/// from the groups' durations to the film, and their sum is [`deposit`]'s film with
/// `per_sample` (a speed plan predicts the film of re-timed strokes from them).
pub fn deposit_groups(
    surface: &PaintSurface,
    gun: &SprayGun,
    samples: &[SpraySample],
    groups: &[std::ops::Range<usize>],
    quadrature: &ConeQuadrature,
) -> Vec<Vec<(u32, f64)>> {
    let faces = surface.areas.len();
    let sweep = SweepOptions::per_sample();
    groups
        .par_iter()
        .map_init(
            || (ChunkFilm::new(faces), Sweeper::new(surface, gun, quadrature)),
            |(film, sweeper), group| {
                sweeper.paint(surface, gun, &samples[group.clone()], &sweep, film);
                film.take()
            },
        )
        .collect()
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
