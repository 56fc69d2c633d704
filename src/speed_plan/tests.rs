//! Speed plans on a plate, where the film of a pass is known.

use nalgebra::{Point3, Vector3};

use super::*;
use crate::geometry::primitives::grid_plane;

/// Poses every 20 mm along x from `x0` to `x1` at `y`, deposit points on the z = 0 plate,
/// spraying straight down.
fn pass(x0: f64, x1: f64, y: f64, stroke: u32) -> Vec<(Point3<f64>, u32)> {
    let n = ((x1 - x0) / 0.02).round() as usize;
    (0..=n).map(|i| (Point3::new(x0 + (x1 - x0) * i as f64 / n as f64, y, 0.0), stroke)).collect()
}

fn path(passes: &[Vec<(Point3<f64>, u32)>]) -> Trajectory {
    let poses: Vec<_> = passes.concat();
    Trajectory::new(
        poses.iter().map(|p| p.0).collect(),
        Some(vec![-Vector3::z(); poses.len()]),
        poses.iter().map(|p| p.1).collect(),
    )
    .unwrap()
}

/// A plate, the default gun, and the stroke speed at which one pass lays the target at its
/// centre line.
struct Plate {
    surface: PaintSurface,
    gun: SprayGun,
    quadrature: ConeQuadrature,
    speed_m_s: f64,
}

impl Plate {
    fn new() -> Self {
        let surface = PaintSurface::new(grid_plane(0.8, 0.4, 160, 80));
        let gun = SprayGun::default();
        let quadrature = plan_quadrature(&gun);
        let one = path(&[pass(-0.3, 0.3, 0.0, 0)]);
        let (mut segments, strokes) = stroke_segments(&one, 1.0);
        let (samples, groups) = planned_samples(&one, one.directions().unwrap(), &segments, &gun, 0.015);
        let nominal = Timing::nominal(segments.len(), strokes.len());
        set_films(&mut segments, &samples, &groups, &nominal, (&surface, &gun, &quadrature));
        let peak = film_um(&segments, &nominal, surface.areas().len()).into_iter().fold(0.0, f64::max);
        // Film is inversely proportional to speed.
        let speed_m_s = peak / FilmSpec::default().target_um;
        Self { surface, gun, quadrature, speed_m_s }
    }

    fn process(&self) -> SprayProcess<'_> {
        SprayProcess {
            surface: &self.surface,
            gun: &self.gun,
            quadrature: &self.quadrature,
            stroke_speed_m_s: self.speed_m_s,
            spec: FilmSpec::default(),
        }
    }
}

#[test]
fn a_doubled_stretch_is_run_faster_than_a_single_one() {
    let plate = Plate::new();
    // The second pass repeats the first one's left half: twice the target there.
    let doubled = path(&[pass(-0.3, 0.3, 0.0, 0), pass(-0.3, 0.0, 0.0, 1)]);
    // The gun's flow throughout: the speeds alone thin the film.
    let options = SpeedPlanOptions { max_scale: 2.5, min_flow_scale: 1.0, ..Default::default() };
    let (planned, report) = plan_speeds(&plate.process(), &doubled, &options).unwrap();
    assert_eq!(planned.flow_scales(), None, "no stroke below the gun's flow");
    let scales = planned.speed_scales().unwrap();
    // The mean inverse speed (dwell per length) of stroke `k`'s poses over x in `range`.
    let dwell = |k: usize, range: std::ops::Range<f64>| {
        let poses = doubled.strokes()[k].clone();
        let picked: Vec<f64> = poses.filter(|&i| range.contains(&doubled.points()[i].x)).map(|i| 1.0 / scales[i]).collect();
        picked.iter().sum::<f64>() / picked.len() as f64
    };
    // Away from the ends and from the step at x = 0, where the plan is a compromise: the two
    // passes over the left half together dwell as long as the single one on the right (the
    // films' profiles across the passes are the same, so is the best dwell).
    let (left, right) = (-0.22..-0.12, 0.12..0.22);
    let doubled_dwell = dwell(0, left.clone()) + dwell(1, left.clone());
    let single_dwell = dwell(0, right);
    assert!(
        (doubled_dwell / single_dwell - 1.0).abs() < 0.15,
        "dwell {doubled_dwell:.2} over the doubled stretch, {single_dwell:.2} over the single one"
    );
    assert!(1.0 / dwell(0, left) > 1.0 / single_dwell, "the first pass runs faster where the second repeats it");
    assert!(
        report.in_spec_after > report.in_spec_before + 0.02,
        "{}",
        report.summary()
    );
    assert!(report.loss_after < report.loss_before);
    assert!(scales.iter().all(|s| (options.min_scale - 1e-12..=options.max_scale + 1e-12).contains(s)));
    assert!(report.stroke_time_after_s < report.stroke_time_before_s, "the doubled stretch is run faster");
}

#[test]
fn a_thin_film_is_laid_slower_within_the_bound() {
    let plate = Plate::new();
    // At twice the calibrated speed one pass lays half the target: the plan slows it down, no
    // slower than min_scale.
    let mut fast = plate.process();
    fast.stroke_speed_m_s *= 2.0;
    let one = path(&[pass(-0.3, 0.3, 0.0, 0)]);
    let options = SpeedPlanOptions::default();
    let (planned, report) = plan_speeds(&fast, &one, &options).unwrap();
    assert!(report.scale_median < 0.7 && report.scale_min >= options.min_scale - 1e-12, "{}", report.summary());
    assert!(planned.speed_scales().unwrap().iter().all(|&s| s >= options.min_scale - 1e-12));
    assert!(report.in_spec_after > report.in_spec_before);
}

#[test]
fn where_the_speed_cannot_thin_a_repeated_pass_its_stroke_is_sprayed_at_less_flow() {
    let plate = Plate::new();
    // The second pass repeats the first over its whole length, and no segment may run faster
    // than the stroke speed: only the flow can bring the doubled film back towards the target.
    let doubled = path(&[pass(-0.3, 0.3, 0.0, 0), pass(-0.3, 0.3, 0.0, 1)]);
    let options = SpeedPlanOptions { max_scale: 1.0, ..Default::default() };
    let (planned, report) = plan_speeds(&plate.process(), &doubled, &options).unwrap();
    let flows = planned.flow_scales().expect("strokes thinned");
    let strokes = doubled.strokes();
    let flow: Vec<f64> = strokes.iter().map(|r| flows[r.start]).collect();
    assert!(strokes.iter().zip(&flow).all(|(r, &g)| flows[r.clone()].iter().all(|&x| x == g)), "one flow per stroke");
    assert!(flow.iter().all(|&g| g < 0.8 && g >= options.min_flow_scale - 1e-12), "flows {flow:?}");
    // Thinned, the two passes bring as much of the plate into spec as one pass planned alone.
    let single = path(&[pass(-0.3, 0.3, 0.0, 0)]);
    let (_, alone) = plan_speeds(&plate.process(), &single, &options).unwrap();
    assert!(report.in_spec_after > alone.in_spec_after - 0.03, "{}\none pass: {}", report.summary(), alone.summary());
    assert!(report.strokes_thinned == 2 && report.flow_max < 1.0, "{}", report.summary());
    assert!(report.in_spec_after > report.in_spec_before + 0.03, "{}", report.summary());
    // The flow bounds are the plan's: at the gun's flow only, nothing is thinned.
    let fixed = SpeedPlanOptions { min_flow_scale: 1.0, ..options };
    let (unthinned, report) = plan_speeds(&plate.process(), &doubled, &fixed).unwrap();
    assert_eq!((unthinned.flow_scales(), report.strokes_thinned), (None, 0));
}

#[test]
fn bad_input_is_refused() {
    let plate = Plate::new();
    let one = path(&[pass(-0.3, 0.3, 0.0, 0)]);
    let no_directions = Trajectory::new(one.points().to_vec(), None, one.stroke_ids().to_vec()).unwrap();
    assert!(matches!(plan_speeds(&plate.process(), &no_directions, &Default::default()), Err(SpeedPlanError::NoDirections)));
    let inverted = SpeedPlanOptions { min_scale: 2.0, max_scale: 1.0, ..Default::default() };
    let e = plan_speeds(&plate.process(), &one, &inverted).unwrap_err().to_string();
    assert!(e.contains("max_scale"), "{e}");
    let inverted = SpeedPlanOptions { min_flow_scale: 1.2, max_flow_scale: 1.0, ..Default::default() };
    let e = plan_speeds(&plate.process(), &one, &inverted).unwrap_err().to_string();
    assert!(e.contains("max_flow_scale"), "{e}");
    let mut stopped = plate.process();
    stopped.stroke_speed_m_s = 0.0;
    assert!(matches!(plan_speeds(&stopped, &one, &Default::default()), Err(SpeedPlanError::StrokeSpeed { .. })));
}


#[test]
fn executed_samples_go_to_the_segment_whose_poses_they_lie_between() {
    // Two strokes: poses 0–2 reached at 0, 1, 2 s, poses 3–4 at 5, 6 s.
    let two = path(&[pass(-0.02, 0.02, 0.0, 0), pass(0.0, 0.02, 0.1, 1)]);
    assert_eq!(two.len(), 5);
    let (segments, strokes) = stroke_segments(&two, 0.4);
    assert_eq!(strokes, [0..3, 3..5]);
    assert_eq!(segments.iter().map(|s| s.stroke).collect::<Vec<_>>(), [0, 0, 1]);
    let pose_times_s = [0.0, 1.0, 2.0, 5.0, 6.0];
    let sample = |time_s: f64| crate::spray::SpraySample { time_s, nozzle: Point3::origin(), axis: -Vector3::z_axis(), duration_s: 0.5, flow_scale: 1.0 };
    let samples: Vec<_> = [0.0, 0.5, 1.0, 1.5, 2.0, 5.0, 5.5, 6.0].into_iter().map(sample).collect();
    // A sample at a pose's time belongs to the segment ending there, a stroke's first sample to
    // its first segment.
    let groups = executed_groups(&segments, &pose_times_s, &samples);
    assert_eq!(segments.iter().map(|s| s.pose).collect::<Vec<_>>(), [1, 2, 4]);
    assert_eq!(groups, [0..3, 3..5, 5..8]);
}
