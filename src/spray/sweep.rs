//! Consecutive spray samples of a stroke painted as one sweep. What the nozzle sees changes
//! little over a few centimetres of travel, so each face's occlusion is decided exactly at the
//! sweep's two ends only (a [`ConeView`] of the faces within reach of the whole sweep) and
//! carried to the samples between wherever the two ends agree; a face seen from one end and
//! shadowed from the other is tested at every sample between (a ray on the whole mesh). Each
//! sample's growth rate (cone, range, distance, angle) is its own and exact, and the ends are
//! painted exactly as on their own. What can differ from painting every sample on its own: a
//! face seen from both ends but shadowed between (or the reverse), which needs an edge of the
//! part to pass across its sight line and back within the sweep; and the missed paint, which is
//! interpolated linearly between the ends. `covsim bench eval` measures both against the
//! samples painted one by one.
//!
//! A face's rates are computed only as far as needed: up to the first sample that reaches it
//! (to know it is a receiver), and the rest only where an end sees it. A face shadowed from
//! both ends is taken as shadowed from every sample between, since the ends agree, so it gets
//! no paint and needs no further rates; a face whose plane has every nozzle of the sweep behind
//! it is not tested sample by sample at all.

use nalgebra::{Point3, Unit, Vector3};

use super::cone_view::ConeView;
use super::deposition::{ChunkFilm, ConeQuadrature, FaceRecord, PaintSurface, RAY_OFFSET_M, SpraySample, quadrature_rotation};
use super::{ConeFlux, SprayGun};
use crate::geometry::face_tree::RangeCone;

/// How consecutive spray samples are grouped into sweeps ([`super::deposit`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepOptions {
    /// Most samples per sweep; 2 or fewer paints every sample on its own (the reference).
    pub max_samples: usize,
    /// Largest nozzle travel from a sweep's first sample, m: the faces within reach of the whole
    /// sweep grow with it.
    pub max_travel_m: f64,
    /// Largest change of the spray axis from a sweep's first sample, degrees.
    pub max_axis_change_deg: f64,
}

impl Default for SweepOptions {
    /// 16 samples (64 mm at 400 mm/s and 10 ms per sample), 80 mm, 3°: measured by
    /// `covsim bench eval` (docs/ARCHITECTURE.md).
    fn default() -> Self {
        Self {
            max_samples: 16,
            max_travel_m: 0.08,
            max_axis_change_deg: 3.0,
        }
    }
}

impl SweepOptions {
    /// Every sample painted on its own: the reference the sweeps are measured against.
    pub fn per_sample() -> Self {
        Self {
            max_samples: 1,
            ..Self::default()
        }
    }
}

/// Samples `start..=end` of `samples` form a sweep: contiguous in time, and within the travel and
/// axis change of `options` from the first.
fn sweep_end(samples: &[SpraySample], start: usize, options: &SweepOptions, cos_axis: f64) -> usize {
    let first = &samples[start];
    let mut end = start;
    while end + 1 < samples.len() && end + 1 - start < options.max_samples {
        let (previous, next) = (&samples[end], &samples[end + 1]);
        // Samples are one per deposition interval while a stroke is painted: a longer gap is
        // a transition between strokes.
        let contiguous = next.time_s - previous.time_s <= 1.5 * previous.duration_s;
        if !contiguous
            || (next.nozzle - first.nozzle).norm() > options.max_travel_m
            || next.axis.dot(&first.axis) < cos_axis
        {
            break;
        }
        end += 1;
    }
    end
}

/// The mean spray axis of a sweep's ends and the largest angle of any sample's axis from it.
fn axis_spread(sweep: &[SpraySample]) -> (Unit<Vector3<f64>>, f64) {
    let (first, last) = (&sweep[0], &sweep[sweep.len() - 1]);
    let axis = Unit::new_normalize(first.axis.into_inner() + last.axis.into_inner());
    let cos_spread = sweep.iter().map(|s| s.axis.dot(&axis)).fold(1.0f64, f64::min);
    (axis, cos_spread.clamp(-1.0, 1.0).acos())
}

/// What a sweep's faces are tested against beside its samples: the tests that skip a sample
/// without the cone test, and the cone view's cull of faces turned away.
struct SweepFrame {
    /// The start of the apex segment (across the mean axis, at the ends' mean depth).
    start: Point3<f64>,
    /// The sweep's mean spray axis.
    axis: Unit<Vector3<f64>>,
    /// The direction of the nozzles' travel (none under 1 µm of travel).
    travel: Option<Unit<Vector3<f64>>>,
    /// The nozzles' largest distance from `start` along the axis, m.
    depth_slack_m: f64,
    /// tan(α + spread), with 1 µrad of margin.
    tan_cone: f64,
    /// Whether faces turned away from a nozzle are culled (the cone view's `front_only`).
    front_only: bool,
    /// A sphere around every nozzle of the sweep: centre and radius, m.
    nozzle_ball: (Point3<f64>, f64),
}

/// A face's offset along a sweep's travel from the sweep's start, and the half-width of the
/// window around it that holds every nozzle whose cone may reach the face, m.
#[derive(Debug, Clone, Copy)]
struct TravelWindow {
    along_travel_m: f64,
    half_width_m: f64,
}

impl SweepFrame {
    /// The [`TravelWindow`] of the face of `record`.
    fn travel_window(&self, record: &FaceRecord) -> TravelWindow {
        // A face in a sample's cone lies within α + spread of the mean axis from its nozzle, so
        // its offset along the travel from that nozzle is at most tan(α + spread) times its
        // depth below the nozzle, which is at most its depth below `start` plus the nozzles'
        // spread in depth. Margin: 1 µm on the offset.
        let from_start = record.centroid - self.start;
        let along_travel = self.travel.map_or(0.0, |u| from_start.dot(&u));
        TravelWindow {
            along_travel_m: along_travel,
            half_width_m: self.tan_cone * (from_start.dot(&self.axis) + self.depth_slack_m) + 1e-6,
        }
    }

    /// Whether the face's plane has the ball around every nozzle of the sweep on its back, so
    /// that the cone view's cull ([`Sweeper::sample_rate`]'s plane test) turns it away at every
    /// sample: a conservative pre-test, with 1 nm for the rounding of both tests.
    fn turned_away_from_all(&self, record: &FaceRecord) -> bool {
        let (centre, radius) = &self.nozzle_ball;
        self.front_only && record.normal.dot(&centre.coords) - record.plane_offset + radius + 1e-9 <= 0.0
    }
}

/// A face that some sample of the sweep reaches.
#[derive(Debug, Clone, Copy)]
struct SweepReceiver {
    /// Its slot in the surface's tree order.
    slot: usize,
    /// The first sample that reaches it.
    first_sample: usize,
    /// Its travel window.
    window: TravelWindow,
    /// The origin of its sight line (off the centroid along the normal by the ray offset).
    origin: Point3<f64>,
}

/// Paints runs of samples, sweep by sweep, reusing its scratch space.
pub(super) struct Sweeper {
    view: ConeView,
    flux: ConeFlux,
    /// The sweep's receivers, in the query's order.
    receivers: Vec<SweepReceiver>,
    /// Whether each receiver is seen from the sweep's first and last nozzle.
    seen: [Vec<bool>; 2],
    /// Each sample's growth rate integrated over the faces it paints, m³/s.
    landed_rates: Vec<f64>,
    /// Each sample's nozzle along the sweep's travel (across the mean axis) from its start, m.
    travel_m: Vec<f64>,
}

impl Sweeper {
    /// Scratch space for `surface` and `gun`, with `quadrature`'s rays for the missed paint.
    pub(super) fn new(surface: &PaintSurface, gun: &SprayGun, quadrature: &ConeQuadrature) -> Self {
        Self {
            view: ConeView::new(surface, gun, quadrature),
            flux: gun.flux(),
            receivers: Vec::new(),
            seen: [Vec::new(), Vec::new()],
            landed_rates: Vec::new(),
            travel_m: Vec::new(),
        }
    }

    /// Paints `samples` (in time order) onto `film`, every face a sample reaches, and returns
    /// the dry-film volume landed and missed, m³.
    pub(super) fn paint(
        &mut self,
        surface: &PaintSurface,
        gun: &SprayGun,
        samples: &[SpraySample],
        options: &SweepOptions,
        film: &mut ChunkFilm,
    ) -> (f64, f64) {
        let cos_axis = options.max_axis_change_deg.to_radians().cos();
        let (mut landed, mut missed) = (0.0, 0.0);
        let mut start = 0;
        while start < samples.len() {
            let end = sweep_end(samples, start, options, cos_axis);
            let sweep = &samples[start..=end];
            let (axis, spread) = axis_spread(sweep);
            if sweep.len() > 2 && gun.cone_half_angle_deg.to_radians() + spread < 80f64.to_radians() {
                let (l, m) = self.paint_sweep(surface, gun, sweep, (axis, spread), film);
                landed += l;
                missed += m;
            } else {
                for s in sweep {
                    let (rate, share) = self.view.spray(surface, gun, &s.nozzle, &s.axis, |f, rate| {
                        film.add(f, rate * s.dose_s());
                    });
                    landed += s.dose_s() * rate;
                    missed += s.dose_s() * gun.solids_rate_m3_s() * share;
                }
            }
            start = end + 1;
        }
        (landed, missed)
    }

    /// Paints one sweep of three or more samples, whose mean axis and spread are
    /// `(axis, spread)` ([`axis_spread`]).
    fn paint_sweep(
        &mut self,
        surface: &PaintSurface,
        gun: &SprayGun,
        sweep: &[SpraySample],
        (axis, spread): (Unit<Vector3<f64>>, f64),
        film: &mut ChunkFilm,
    ) -> (f64, f64) {
        let frame = self.gather_receivers(surface, gun, sweep, (axis, spread));
        let (first, last) = (&sweep[0], &sweep[sweep.len() - 1]);
        let mut missed_share = [0.0; 2];
        for (end, s) in [first, last].into_iter().enumerate() {
            let rotation = quadrature_rotation(&s.axis);
            let to_gun = rotation.inverse().to_rotation_matrix().into_inner();
            self.view.bin_targets(surface, frame.front_only, &s.nozzle, &to_gun, |_| {});
            let view = &self.view;
            self.seen[end].clear();
            self.seen[end].extend(self.receivers.iter().map(|r| !view.blocked(&r.origin, &s.nozzle, &to_gun)));
            missed_share[end] = view.missed_share(gun, &s.nozzle, &rotation);
        }
        self.paint_receivers(surface, sweep, &frame, film);
        let (mut landed, mut missed) = (0.0, 0.0);
        let n = sweep.len();
        for (j, (s, landed_rate)) in sweep.iter().zip(&self.landed_rates).enumerate() {
            landed += s.dose_s() * landed_rate;
            let t = j as f64 / (n - 1) as f64;
            let share = missed_share[0] + (missed_share[1] - missed_share[0]) * t;
            missed += s.dose_s() * gun.solids_rate_m3_s() * share;
        }
        (landed, missed)
    }

    /// Queries the faces within reach of the whole sweep and keeps as receivers those that some
    /// sample reaches ([`Self::sample_rate`]), with the first sample that does; faces that
    /// [`SweepFrame::turned_away_from_all`] rules out are not tested sample by sample.
    fn gather_receivers(
        &mut self,
        surface: &PaintSurface,
        gun: &SprayGun,
        sweep: &[SpraySample],
        (axis, spread): (Unit<Vector3<f64>>, f64),
    ) -> SweepFrame {
        let (first, last) = (&sweep[0], &sweep[sweep.len() - 1]);
        // Every sample's cone (with the sight lines' slack) lies within the union of the cones
        // from the segment between the ends (across the axis, at their mean depth), widened by
        // the axes' spread and dilated by the farthest apex's distance from the segment.
        let centre = Point3::from((first.nozzle.coords + last.nozzle.coords) * 0.5);
        let start = first.nozzle - axis.into_inner() * (first.nozzle - centre).dot(&axis);
        let segment = RangeCone::new(start, axis, gun.cone_half_angle_deg.to_radians() + spread, gun.max_range_m)
            .with_apex_segment(last.nozzle);
        let apex_radius = sweep
            .iter()
            .map(|s| (s.nozzle - segment.nearest_apex(&s.nozzle)).norm())
            .fold(0.0, f64::max);
        let cone = segment.with_slack(2.0 * RAY_OFFSET_M).with_apex_radius(apex_radius);
        let front_only = surface.closed_outward() && sweep.iter().all(|s| !surface.encloses_nozzle(&s.nozzle, &s.axis));
        self.view.query(surface, &cone, front_only);
        // No travel direction under 1 µm of travel (its rounding along the axis); the other
        // margins are in the fields' docs.
        let travel = Unit::try_new(segment.apex_span, 1e-6);
        let frame = SweepFrame {
            start,
            axis,
            travel,
            depth_slack_m: sweep.iter().map(|s| (s.nozzle - start).dot(&axis).abs()).fold(0.0, f64::max),
            tan_cone: (gun.cone_half_angle_deg.to_radians() + spread + 1e-6).tan(),
            front_only,
            nozzle_ball: (centre, sweep.iter().map(|s| (s.nozzle - centre).norm()).fold(0.0, f64::max)),
        };
        self.travel_m.clear();
        self.travel_m
            .extend(sweep.iter().map(|s| travel.map_or(0.0, |u| (s.nozzle - start).dot(&u))));
        self.receivers.clear();
        for &slot in self.view.queried() {
            let record = surface.record(slot);
            if frame.turned_away_from_all(record) {
                continue;
            }
            let window = frame.travel_window(record);
            let reaching = (0..sweep.len()).find(|&j| self.sample_rate(&frame, record, sweep, j, window).is_some());
            if let Some(first_sample) = reaching {
                let origin = record.centroid + record.normal * RAY_OFFSET_M;
                self.receivers.push(SweepReceiver { slot, first_sample, window, origin });
            }
        }
        frame
    }

    /// The film growth rate of `record`'s face from sample `j` of `sweep`, m/s, or `None`
    /// where it gets none: the sample's nozzle is outside the face's travel `window`, or (with
    /// the frame's `front_only`) on the face's back (the cone view's own cull, `bin_targets`'
    /// plane test, so that the ends are painted exactly as on their own), or
    /// [`PaintSurface::unshadowed_growth`] gives none.
    #[inline(always)]
    fn sample_rate(
        &self,
        frame: &SweepFrame,
        record: &FaceRecord,
        sweep: &[SpraySample],
        j: usize,
        window: TravelWindow,
    ) -> Option<f64> {
        let s = &sweep[j];
        if (window.along_travel_m - self.travel_m[j]).abs() <= window.half_width_m
            && (!frame.front_only || record.normal.dot(&s.nozzle.coords) - record.plane_offset > 0.0)
        {
            PaintSurface::unshadowed_growth(&self.flux, &s.nozzle, &s.axis, &record.centroid, &record.normal)
        } else {
            None
        }
    }

    /// Paints the receivers, each at every sample that reaches it and sees it: the ends' own
    /// sight, or between them the ends' where they agree and a ray on the whole mesh where they
    /// do not. Every sample's landed rate still sums its receivers in order, so the film and
    /// the landed paint are those of the sample loop.
    fn paint_receivers(&mut self, surface: &PaintSurface, sweep: &[SpraySample], frame: &SweepFrame, film: &mut ChunkFilm) {
        let n = sweep.len();
        let areas = surface.areas();
        let mut landed_rates = std::mem::take(&mut self.landed_rates);
        landed_rates.clear();
        landed_rates.resize(n, 0.0);
        for (r, receiver) in self.receivers.iter().enumerate() {
            let (seen_first, seen_last) = (self.seen[0][r], self.seen[1][r]);
            if !seen_first && !seen_last {
                // Shadowed from both ends: the samples between take the ends' sight, so none
                // paints it and no rate is needed.
                continue;
            }
            let record = surface.record(receiver.slot);
            let face = record.face;
            // Added to sample by sample, as the samples painted one by one would add to it.
            film.add_with(face, |thickness| {
                for (j, s) in sweep.iter().enumerate().skip(receiver.first_sample) {
                    let Some(rate) = self.sample_rate(frame, record, sweep, j, receiver.window) else { continue };
                    if rate == 0.0 {
                        continue;
                    }
                    let seen = if j == 0 {
                        seen_first
                    } else if j == n - 1 || seen_first == seen_last {
                        seen_last
                    } else {
                        !surface.shadowed(face, &s.nozzle)
                    };
                    if seen {
                        landed_rates[j] += rate * areas[face];
                        *thickness += rate * s.dose_s();
                    }
                }
            });
        }
        self.landed_rates = landed_rates;
    }
}

#[cfg(test)]
#[path = "sweep_tests.rs"]
mod tests;
