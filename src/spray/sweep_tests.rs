//! Sweeps against the samples painted one by one.

use nalgebra::{Point3, Unit, Vector3};

use super::*;
use crate::dataset::CellGrid;
use crate::geometry::TriMesh;
use crate::spray::{ConeQuadrature, deposit};

/// A straight pass from `from` to `to` at `speed_m_s`, spraying along `axis`, one sample every
/// `step_m`, starting at `t0_s`.
fn pass(from: Point3<f64>, to: Point3<f64>, axis: Vector3<f64>, speed_m_s: f64, step_m: f64, t0_s: f64) -> Vec<SpraySample> {
    let length = (to - from).norm();
    let n = (length / step_m).round() as usize;
    let axis = Unit::new_normalize(axis);
    (0..=n)
        .map(|i| SpraySample {
            time_s: t0_s + i as f64 * step_m / speed_m_s,
            nozzle: from + (to - from) * (i as f64 / n as f64),
            axis,
            duration_s: step_m / speed_m_s,
            flow_scale: 1.0,
        })
        .collect()
}

/// A bookshelf open at −y: 0.6 × 0.3 × 0.5 m, two bays over a 20 mm board, so that its sides,
/// board and back shadow each other from a nozzle passing in front.
fn shelf() -> TriMesh {
    let solid = (Point3::new(-0.3, 0.0, 0.0), Point3::new(0.3, 0.3, 0.5));
    let bays = [
        (Point3::new(-0.28, 0.0, 0.02), Point3::new(0.28, 0.28, 0.24)),
        (Point3::new(-0.28, 0.0, 0.26), Point3::new(0.28, 0.28, 0.48)),
    ];
    CellGrid::from_boxes(&[solid], &bays).to_mesh(0.02)
}

/// Horizontal strokes 250 mm in front of the shelf at four heights, one slanted 20° down into
/// the bays, one across the top; 400 mm/s, a sample every 4 mm (10 ms), the strokes apart in
/// time.
fn strokes() -> Vec<SpraySample> {
    let into = Vector3::new(0.0, 1.0, 0.0);
    let mut samples = Vec::new();
    let mut t0 = 0.0;
    let mut add = |from: Point3<f64>, to: Point3<f64>, axis: Vector3<f64>, samples: &mut Vec<SpraySample>| {
        let stroke = pass(from, to, axis, 0.4, 0.004, t0);
        t0 = stroke.last().unwrap().time_s + 1.0;
        samples.extend(stroke);
    };
    for z in [0.08, 0.18, 0.32, 0.44] {
        add(Point3::new(-0.45, -0.25, z), Point3::new(0.45, -0.25, z), into, &mut samples);
    }
    let down = Vector3::new(0.0, 1.0, -20f64.to_radians().tan());
    add(Point3::new(0.45, -0.25, 0.45), Point3::new(-0.45, -0.25, 0.45), down, &mut samples);
    add(Point3::new(-0.45, 0.15, 0.75), Point3::new(0.45, 0.15, 0.75), Vector3::new(0.0, 0.0, -1.0), &mut samples);
    samples
}

#[test]
fn sweeps_hold_contiguous_samples_within_travel_and_axis_change() {
    let options = SweepOptions::default();
    let cos_axis = options.max_axis_change_deg.to_radians().cos();
    let down = Vector3::new(0.0, 0.0, -1.0);
    // 4 mm apart: the sample count binds (16 samples, 60 mm); 11 mm apart: the travel (77 mm
    // from the first is within 80 mm, 88 mm is not: 8 samples).
    let fine = pass(Point3::origin(), Point3::new(0.4, 0.0, 0.0), down, 0.4, 0.004, 0.0);
    assert_eq!(sweep_end(&fine, 0, &options, cos_axis), 15);
    let coarse = pass(Point3::origin(), Point3::new(0.44, 0.0, 0.0), down, 1.0, 0.011, 0.0);
    assert_eq!(sweep_end(&coarse, 0, &options, cos_axis), 7);
    // A gap in time ends a sweep.
    let mut gapped = fine.clone();
    for s in &mut gapped[5..] {
        s.time_s += 0.5;
    }
    assert_eq!(sweep_end(&gapped, 0, &options, cos_axis), 4);
    // The axis turning 1° per sample: 3° from the first is allowed, 4° is not.
    let mut turning = fine.clone();
    for (i, s) in turning.iter_mut().enumerate() {
        let a = (i as f64).to_radians();
        s.axis = Unit::new_normalize(Vector3::new(a.sin(), 0.0, -a.cos()));
    }
    assert_eq!(sweep_end(&turning, 0, &options, cos_axis), 3);
    assert_eq!(sweep_end(&fine, 0, &SweepOptions::per_sample(), cos_axis), 0);
}

#[test]
fn one_sample_per_sweep_paints_as_the_cone_view_does() {
    let surface = PaintSurface::new(shelf());
    let gun = SprayGun::default();
    let quadrature = ConeQuadrature::new(&gun, 8, 16);
    let samples = strokes();
    let film = deposit(&surface, &gun, &samples, 1, &quadrature, &SweepOptions::per_sample());
    let mut view = ConeView::new(&surface, &gun, &quadrature);
    let mut expected = vec![0.0; surface.areas().len()];
    for s in &samples {
        view.spray(&surface, &gun, &s.nozzle, &s.axis, |f, rate| expected[f] += rate * s.duration_s);
    }
    assert!(film.thickness_m == expected, "per-sample sweeps differ from the cone view");
}

/// Sweeps of 16 samples against every sample on its own, on the shelf: the strokes cross its
/// sides and board, so faces pass into and out of shadow within sweeps. The film of every face
/// agrees within 1e-3 of the thickest face's and the landed and missed paint within 1e-3 and
/// 1e-2 (what `covsim bench eval` measures on the shipped parts: at most 7.6e-4 and 2.8e-3).
#[test]
fn sweeps_paint_a_shelf_as_its_samples_painted_one_by_one() {
    let surface = PaintSurface::new(shelf());
    let gun = SprayGun::default();
    let quadrature = ConeQuadrature::new(&gun, 8, 16);
    let samples = strokes();
    let each = deposit(&surface, &gun, &samples, 4, &quadrature, &SweepOptions::per_sample());
    let swept = deposit(&surface, &gun, &samples, 4, &quadrature, &SweepOptions::default());
    let thickest = each.thickness_m.iter().copied().fold(0.0, f64::max);
    let worst = each
        .thickness_m
        .iter()
        .zip(&swept.thickness_m)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-3 * thickest, "largest face difference {:.2e} of the thickest", worst / thickest);
    let relative = |a: f64, b: f64| (a - b).abs() / a;
    assert!(relative(each.landed_m3, swept.landed_m3) <= 1e-3, "landed {} / {}", swept.landed_m3, each.landed_m3);
    assert!(relative(each.missed_m3, swept.missed_m3) <= 1e-2, "missed {} / {}", swept.missed_m3, each.missed_m3);
    // The strokes do shadow: faces within a sample's cone and range, turned to it, that the
    // part hides from it, and some of them painted from other samples.
    let flux = gun.flux();
    let (centroids, normals) = (surface.mesh().face_centroids(), surface.mesh().face_normals());
    let hidden: Vec<usize> = (0..centroids.len())
        .filter(|&f| {
            samples.iter().any(|s| {
                PaintSurface::unshadowed_growth(&flux, &s.nozzle, &s.axis, &centroids[f], &normals[f].into_inner()).is_some()
                    && surface.shadowed(f, &s.nozzle)
            })
        })
        .collect();
    let painted_hidden = hidden.iter().filter(|&&f| each.thickness_m[f] > 0.0).count();
    assert!(hidden.len() > 100 && painted_hidden > 50, "{} faces hidden from a sample, {painted_hidden} of them painted", hidden.len());
}
