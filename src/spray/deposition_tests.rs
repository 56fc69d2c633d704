//! Deposition against closed-form results.

use nalgebra::{Point3, Unit, Vector3};

use super::*;
use crate::geometry::primitives::grid_plane;
use crate::spray::{ConeView, FluxProfile};

/// A β = 2 gun (the profile with a closed-form pass integral).
fn gun() -> SprayGun {
    SprayGun {
        profile: FluxProfile::Beta { beta: 2.0 },
        ..Default::default()
    }
}

/// A straight pass along x over `-length/2 .. length/2` at `speed_m_s`, the nozzle at the
/// standoff above the z = 0 plane spraying straight down, one sample every `step_m`.
fn pass(gun: &SprayGun, length_m: f64, speed_m_s: f64, step_m: f64) -> Vec<SpraySample> {
    let n = (length_m / step_m).round() as usize;
    let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
    (0..=n)
        .map(|i| {
            let x = -0.5 * length_m + i as f64 * step_m;
            SpraySample {
                time_s: x / speed_m_s,
                nozzle: Point3::new(x, 0.0, gun.standoff_m),
                axis: down,
                duration_s: step_m / speed_m_s,
                flow_scale: 1.0,
            }
        })
        .collect()
}

/// Film across a β = 2 pass: T(y) = 8·Q·L³ / (3π·v·R⁴), L = √(R² − y²), from integrating
/// q(r) = 2Q/(πR²)·(1 − r²/R²) along the pass.
fn analytic_cross_profile(gun: &SprayGun, speed_m_s: f64, y: f64) -> f64 {
    let r = gun.footprint_radius_m();
    if y.abs() >= r {
        return 0.0;
    }
    let l = (r * r - y * y).sqrt();
    8.0 * gun.solids_rate_m3_s() * l.powi(3) / (3.0 * std::f64::consts::PI * speed_m_s * r.powi(4))
}

fn plate() -> PaintSurface {
    PaintSurface::new(grid_plane(0.6, 0.3, 200, 100))
}

#[test]
fn one_pass_over_a_plane_gives_the_analytic_cross_profile() {
    let gun = gun();
    let surface = plate();
    let samples = pass(&gun, 0.5, 0.4, 0.001);
    let film = deposit(&surface, &gun, &samples, 4, &ConeQuadrature::new(&gun, 16, 32), &SweepOptions::per_sample());
    let big_r = gun.footprint_radius_m();
    let centroids = surface.mesh().face_centroids();
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for (c, t) in centroids.iter().zip(&film.thickness_m) {
        if c.x.abs() < 0.1 && c.y.abs() < 0.8 * big_r {
            let expected = analytic_cross_profile(&gun, 0.4, c.y);
            worst = worst.max((t - expected).abs() / expected);
            checked += 1;
        }
    }
    assert!(checked > 1000, "{checked} faces checked");
    assert!(worst < 0.01, "largest relative error {worst}");
    // By hand: Q = 300 cm³/min × 0.4 × 0.7 = 1.4 cm³/s, R = 0.25 m × tan 15° = 66.99 mm,
    // T(0) = 8Q / (3π v R) = 44.3 µm at 400 mm/s.
    let centre = analytic_cross_profile(&gun, 0.4, 0.0) * 1e6;
    assert!((centre - 44.3).abs() < 0.1, "centre {centre} µm");
}

/// Thickness of the faces near the middle of the pass, along its centre line.
fn centre_thickness(gun: &SprayGun, speed_m_s: f64, step_m: f64) -> f64 {
    let surface = plate();
    let film = deposit(&surface, gun, &pass(gun, 0.5, speed_m_s, step_m), 1, &ConeQuadrature::new(gun, 8, 16), &SweepOptions::per_sample());
    let centroids = surface.mesh().face_centroids();
    let (sum, n) = centroids
        .iter()
        .zip(&film.thickness_m)
        .filter(|(c, _)| c.x.abs() < 0.05 && c.y.abs() < 0.01)
        .fold((0.0, 0), |(s, n), (_, t)| (s + t, n + 1));
    sum / n as f64
}

#[test]
fn thickness_is_linear_in_flow_and_inverse_in_speed() {
    let base = gun();
    let t = centre_thickness(&base, 0.4, 0.002);
    let double_flow = SprayGun {
        flow_cc_min: 2.0 * base.flow_cc_min,
        ..base
    };
    let t_flow = centre_thickness(&double_flow, 0.4, 0.002);
    assert!((t_flow / t - 2.0).abs() < 1e-9, "flow ×2 → {}", t_flow / t);
    // Half the speed, samples at the same time interval (half the spacing).
    let t_slow = centre_thickness(&base, 0.2, 0.001);
    assert!((t_slow / t - 2.0).abs() < 0.01, "speed ÷2 → {}", t_slow / t);
}

#[test]
fn a_sample_flow_scale_scales_its_film_and_the_paint_sprayed() {
    let gun = gun();
    let surface = plate();
    let quadrature = ConeQuadrature::new(&gun, 8, 16);
    let full = pass(&gun, 0.5, 0.4, 0.002);
    // The sample's flow scale stands for the gun's flow: at 0.6 of it, in sweeps or each sample
    // on its own, the film and every volume of the balance are 0.6 of the full flow's.
    for sweep in [SweepOptions::default(), SweepOptions::per_sample()] {
        let thinned: Vec<SpraySample> = full.iter().map(|s| SpraySample { flow_scale: 0.6, ..*s }).collect();
        let (a, b) = (deposit(&surface, &gun, &full, 1, &quadrature, &sweep), deposit(&surface, &gun, &thinned, 1, &quadrature, &sweep));
        for (x, y) in a.thickness_m.iter().zip(&b.thickness_m) {
            assert!((y - 0.6 * x).abs() <= 1e-12 * x.max(1e-9), "{y} against 0.6 × {x}");
        }
        for (x, y) in [(a.sprayed_m3, b.sprayed_m3), (a.landed_m3, b.landed_m3), (a.missed_m3, b.missed_m3)] {
            assert!((y - 0.6 * x).abs() <= 1e-9 * x.max(1e-18), "{y} against 0.6 × {x}");
        }
    }
}

#[test]
fn an_occluded_face_gets_nothing() {
    // A 30 mm blocker between the nozzle and a plate, both facing the nozzle.
    let target = grid_plane(0.4, 0.4, 80, 80);
    let blocker = grid_plane(0.03, 0.03, 4, 4).map_vertices(|p| p + Vector3::new(0.0, 0.0, 0.12));
    let mut vertices = target.vertices().to_vec();
    let offset = vertices.len() as u32;
    vertices.extend_from_slice(blocker.vertices());
    let mut faces = target.faces().to_vec();
    faces.extend(blocker.faces().iter().map(|f| f.map(|i| i + offset)));
    let surface = PaintSurface::new(TriMesh::new(vertices, faces).unwrap());
    let gun = gun();
    let sample = SpraySample {
        time_s: 0.0,
        nozzle: Point3::new(0.0, 0.0, gun.standoff_m),
        axis: Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)),
        duration_s: 1.0,
        flow_scale: 1.0,
    };
    let film = deposit(&surface, &gun, &[sample], 1, &ConeQuadrature::new(&gun, 8, 16), &SweepOptions::per_sample());
    let centroids = surface.mesh().face_centroids();
    let target_faces = target.num_faces();
    let (mut shadowed, mut lit) = (0, 0);
    for (i, (c, t)) in centroids.iter().zip(&film.thickness_m).enumerate().take(target_faces) {
        // The shadow of the blocker's ±15 mm edge, projected from 0.25 m through 0.12 m.
        let shadow = 0.015 * 0.25 / (0.25 - 0.12);
        if c.x.abs().max(c.y.abs()) < 0.9 * shadow {
            assert_eq!(*t, 0.0, "face {i} at {c:?} is in the shadow");
            shadowed += 1;
        } else if c.x.abs().max(c.y.abs()) > 1.1 * shadow && c.coords.xy().norm() < 0.95 * gun.footprint_radius_m() {
            assert!(*t > 0.0, "face {i} at {c:?} is lit");
            lit += 1;
        }
    }
    assert!(shadowed > 100 && lit > 100, "{shadowed} shadowed, {lit} lit");
    // The blocker's top faces got paint.
    assert!(film.thickness_m[target_faces..].iter().all(|t| *t > 0.0));
}

#[test]
fn paint_on_the_part_plus_paint_that_missed_is_paint_sprayed() {
    let gun = gun();
    let quadrature = ConeQuadrature::new(&gun, 24, 48);
    // A plate under the whole cone, and one whose edge runs under the nozzle (half misses).
    for (x_offset, missed_share) in [(0.0, 0.0), (0.2, 0.5)] {
        let surface = PaintSurface::new(
            grid_plane(0.4, 0.4, 160, 160).map_vertices(|p| p + Vector3::new(x_offset, 0.0, 0.0)),
        );
        let sample = SpraySample {
            time_s: 0.0,
            nozzle: Point3::new(0.0, 0.0, gun.standoff_m),
            axis: Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)),
            duration_s: 2.0,
            flow_scale: 1.0,
        };
        let film = deposit(&surface, &gun, &[sample], 1, &quadrature, &SweepOptions::per_sample());
        let in_cone = film.sprayed_m3 * gun.transfer_efficiency;
        assert!(
            (film.missed_m3 / in_cone - missed_share).abs() < 0.01,
            "offset {x_offset}: missed {}",
            film.missed_m3 / in_cone
        );
        assert!(
            film.balance_error().abs() < 0.01,
            "offset {x_offset}: balance error {}",
            film.balance_error()
        );
    }
}

/// An open-topped box (a container): walls shadow each other and the floor, seen from inside
/// and outside. Closed and outward-oriented, as the generator's parts are.
fn container() -> TriMesh {
    use crate::dataset::CellGrid;
    let solid = (Point3::new(-0.3, -0.25, 0.0), Point3::new(0.3, 0.25, 0.35));
    let cavity = (Point3::new(-0.25, -0.2, 0.05), Point3::new(0.25, 0.2, 0.35));
    CellGrid::from_boxes(&[solid], &[cavity]).to_mesh(0.03)
}

/// The cone view gives exactly what the whole-mesh definitions give, face by face and for the
/// missed share, from nozzles all around a container (inside it, outside it, grazing its
/// walls, and one buried in a wall) and over an open plate.
#[test]
fn the_cone_view_matches_the_whole_mesh_definitions() {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    let gun = gun();
    let flux = gun.flux();
    let quadrature = ConeQuadrature::new(&gun, 8, 16);
    let closed = container();
    assert!(closed.is_closed_outward());
    let open = grid_plane(0.6, 0.4, 30, 20);
    assert!(!open.is_closed_outward());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut compared, mut shadowed) = (0, 0);
    for mesh in [closed, open] {
        let (centroids, normals) = (mesh.face_centroids(), mesh.face_normals());
        let surface = PaintSurface::new(mesh);
        let mut view = ConeView::new(&surface, &gun, &quadrature);
        for k in 0..300 {
            let nozzle = if k == 0 {
                Point3::new(-0.275, 0.0, 0.2) // inside the wall
            } else {
                Point3::new(rng.random_range(-0.6..0.6), rng.random_range(-0.5..0.5), rng.random_range(0.02..0.8))
            };
            let target = Point3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.25..0.25), rng.random_range(0.0..0.3));
            let axis = Unit::new_normalize(target - nozzle);
            let mut got = vec![None; surface.areas().len()];
            let (landed, missed) = view.spray(&surface, &gun, &nozzle, &axis, |f, rate| {
                assert!(got[f].is_none(), "face {f} painted twice");
                got[f] = Some(rate);
            });
            let mut expected_landed = 0.0;
            for (f, g) in got.iter().enumerate() {
                let want = surface.face_growth(&flux, &nozzle, &axis, f);
                assert_eq!(*g, want, "face {f} from {nozzle:?} along {axis:?}");
                if let Some(rate) = want {
                    expected_landed += rate * surface.areas()[f];
                    compared += 1;
                } else if PaintSurface::unshadowed_growth(&flux, &nozzle, &axis, &centroids[f], &normals[f].into_inner()).is_some() {
                    shadowed += 1;
                }
            }
            assert!((landed - expected_landed).abs() <= 1e-12 * expected_landed.max(1e-30));
            assert_eq!(missed, surface.missed_share(&gun, &nozzle, &axis, &quadrature), "missed share from {nozzle:?}");
        }
    }
    assert!(compared > 10_000 && shadowed > 1_000, "the nozzles paint and shadow: {compared} painted, {shadowed} shadowed");
}

#[test]
fn the_films_of_groups_of_samples_sum_to_the_film_of_all() {
    let gun = gun();
    let surface = plate();
    let samples = pass(&gun, 0.3, 0.4, 0.01);
    let quadrature = ConeQuadrature::new(&gun, 8, 16);
    let all = deposit(&surface, &gun, &samples, 1, &quadrature, &SweepOptions::per_sample());
    // Groups of 1 to 4 samples, in order.
    let mut groups = Vec::new();
    while groups.last().map_or(0, |g: &std::ops::Range<usize>| g.end) < samples.len() {
        let start = groups.last().map_or(0, |g: &std::ops::Range<usize>| g.end);
        groups.push(start..(start + 1 + groups.len() % 4).min(samples.len()));
    }
    let each = deposit_groups(&surface, &gun, &samples, &groups, &quadrature);
    assert_eq!(each.len(), groups.len());
    let mut sum = vec![0.0; surface.areas().len()];
    for film in &each {
        assert!(!film.is_empty(), "every group over the plate paints it");
        for &(f, t) in film {
            sum[f as usize] += t;
        }
    }
    let peak = all.thickness_m.iter().copied().fold(0.0, f64::max);
    assert!(peak > 0.0);
    for (a, b) in all.thickness_m.iter().zip(&sum) {
        assert!((a - b).abs() <= 1e-12 * peak, "{a} vs {b}");
    }
}
