//! The bounded repair of the network's poses, and what it reports.

use nalgebra::{Point3, Unit, Vector3};
use serde::Serialize;

use crate::policy::tokens::{END_PROGRESS, POSES_PER_TOKEN, PoseFate, Token};
use super::edges::EdgeLeadReport;
use super::{GuideSurface, GuidedOptions};
use crate::metrics::quantile;
use crate::spray::GunBody;

/// What the bounded repair did to a planned path: how far the network's poses were moved onto
/// the surface, and how many were rejected instead.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RepairReport {
    /// Poses the network planned (up to the end rule).
    pub planned_poses: usize,
    /// Poses rejected because they lay farther than the bound off the surface, inside the part
    /// or in front of a face.
    pub rejected_off_surface: usize,
    /// Poses kept where the network put them: in free space, the spray axis missing the part
    /// within the standoff (turnarounds beyond an edge).
    pub kept_in_air: usize,
    /// Poses rejected because the gun body would touch the part there (no re-aim within the
    /// bound clears it).
    pub rejected_gun: usize,
    /// Poses kept by re-aiming: the gun body touched the part or came within the margin, and
    /// the spray axis turned about the deposit point by at most `max_reaim_deg` clears it.
    pub reaimed_poses: usize,
    /// The re-aim's bound, degrees (0: no re-aim).
    pub max_reaim_deg: f64,
    /// Median turn of the re-aimed poses' spray axis, degrees.
    pub reaim_median_deg: f64,
    /// Largest turn, degrees (never more than the bound).
    pub reaim_max_deg: f64,
    /// The bound, mm.
    pub max_repair_mm: f64,
    /// Median distance of the network's planned points from the surface, before repair, mm.
    pub raw_surface_median_mm: f64,
    /// Its 95th percentile, mm.
    pub raw_surface_p95_mm: f64,
    /// Share of the planned points inside the part before repair.
    pub raw_inside_share: f64,
    /// Median move of the kept poses on the surface, mm.
    pub moved_median_mm: f64,
    /// Largest move of a kept pose, mm.
    pub moved_max_mm: f64,
    /// Restarts of the policy where the path had left the film thin (each one or more chunks
    /// from a new history on the thin area; their poses are counted above like the others).
    pub fill_restarts: usize,
    /// Poses the network planned in those restarts.
    pub fill_planned_poses: usize,
    /// Poses the network planned at the end of a restart's kept chunk, past the last that laid
    /// at least `fill_min_useful` of its dose on thin film, and left out (not counted in
    /// `planned_poses`).
    pub fill_trimmed_poses: usize,
    /// Poses the repair kept but left out because they would lay less than
    /// `repaint_min_useful` of their dose on film under the target (not counted as rejected).
    pub repaint_left_out: usize,
    /// Kept poses moved by the stroke smoothing (after the repair).
    pub smoothed_poses: usize,
    /// Median move of those poses, mm.
    pub smooth_moved_median_mm: f64,
    /// Largest move of a pose by the smoothing, mm (never more than the repair's bound).
    pub smooth_moved_max_mm: f64,
    /// Strokes' ends carried past the part's edges and turns cut there, after the smoothing
    /// ([`super::edges`]; all 0 with `edge_leads` off, the default).
    pub edge_leads: EdgeLeadReport,
}

impl RepairReport {
    /// Share of the planned poses rejected.
    pub fn rejected_share(&self) -> f64 {
        (self.rejected_off_surface + self.rejected_gun) as f64 / self.planned_poses.max(1) as f64
    }

    /// Share of the planned poses left out as repaints.
    pub fn repaint_share(&self) -> f64 {
        self.repaint_left_out as f64 / self.planned_poses.max(1) as f64
    }
}

/// A guided path as tokens (normalised space), each pose kept or rejected, with the repair's
/// measurements per pose.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GuidedTokens {
    /// The tokens, kept poses (and those left out as repaints) moved onto the surface, rejected
    /// ones as the network placed them.
    pub tokens: Vec<Token>,
    /// Per token, what becomes of each of its poses: kept, left out (off the surface: the stroke
    /// goes on over a short gap) or cut (the stroke is split: the gun would touch the part, a
    /// repaint's run, or a restart on thin film begins; a restart's separator token has only cut poses).
    pub fates: Vec<[PoseFate; POSES_PER_TOKEN]>,
    /// Per pose up to the end rule: the network's distance off the surface (normalised), and
    /// whether it was inside.
    pub(super) raw: Vec<(f64, bool)>,
    /// Per kept pose: how far it was moved (normalised).
    pub(super) moved: Vec<f64>,
    pub(super) kept_in_air: usize,
    pub(super) rejected_off_surface: usize,
    pub(super) rejected_gun: usize,
    /// Per re-aimed pose: the turn of its spray axis (radians).
    pub(super) reaimed: Vec<f64>,
    pub(super) fill_restarts: usize,
    pub(super) fill_planned_poses: usize,
    pub(super) fill_trimmed_poses: usize,
    pub(super) repaint_left_out: usize,
    /// Per pose moved by the stroke smoothing: how far (normalised).
    pub(super) smoothed: Vec<f64>,
}

impl GuidedTokens {
    /// The repair's report for a plan made with `guided`, lengths in mm (`scale_m` metres per
    /// normalised unit).
    pub fn report(&self, scale_m: f64, guided: &GuidedOptions) -> RepairReport {
        let sorted = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v
        };
        let at = |v: &[f64], q: f64| if v.is_empty() { 0.0 } else { quantile(v, q) };
        let q = |v: &[f64], q: f64| at(v, q) * scale_m * 1e3;
        let raw = sorted(self.raw.iter().map(|r| r.0).collect());
        let moved = sorted(self.moved.clone());
        let smoothed = sorted(self.smoothed.clone());
        let reaimed_deg = sorted(self.reaimed.iter().map(|a| a.to_degrees()).collect());
        RepairReport {
            planned_poses: self.raw.len(),
            rejected_off_surface: self.rejected_off_surface,
            kept_in_air: self.kept_in_air,
            rejected_gun: self.rejected_gun,
            reaimed_poses: self.reaimed.len(),
            max_reaim_deg: guided.max_reaim_deg,
            reaim_median_deg: at(&reaimed_deg, 0.5),
            reaim_max_deg: reaimed_deg.last().copied().unwrap_or(0.0),
            max_repair_mm: guided.max_repair_m * 1e3,
            raw_surface_median_mm: q(&raw, 0.5),
            raw_surface_p95_mm: q(&raw, 0.95),
            raw_inside_share: self.raw.iter().filter(|r| r.1).count() as f64 / self.raw.len().max(1) as f64,
            moved_median_mm: q(&moved, 0.5),
            moved_max_mm: moved.last().map_or(0.0, |m| m * scale_m * 1e3),
            fill_restarts: self.fill_restarts,
            fill_planned_poses: self.fill_planned_poses,
            fill_trimmed_poses: self.fill_trimmed_poses,
            repaint_left_out: self.repaint_left_out,
            smoothed_poses: smoothed.len(),
            smooth_moved_median_mm: q(&smoothed, 0.5),
            smooth_moved_max_mm: smoothed.last().map_or(0.0, |m| m * scale_m * 1e3),
            edge_leads: EdgeLeadReport::default(),
        }
    }
}

/// One pose of a candidate after the repair.
#[derive(Debug, Clone, Copy)]
pub(super) struct RepairedPose {
    pub(super) point: Point3<f64>,
    pub(super) direction: Unit<Vector3<f64>>,
    /// The network's distance off the surface (normalised) and whether it was inside.
    pub(super) raw_distance: f64,
    pub(super) raw_inside: bool,
    pub(super) moved: f64,
    /// How far the spray axis was turned to clear the gun body (radians; 0: as planned).
    pub(super) reaimed: f64,
    pub(super) verdict: PoseVerdict,
    /// 1 − cos of the angle between the spray and the inward normal.
    pub(super) angle_cost: f64,
    pub(super) ends_path: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum PoseVerdict {
    Kept,
    OffSurface,
    GunTouches,
    /// Kept by the repair, but its paint would land on film already at the target
    /// (`GuidedOptions::repaint_min_useful`): left out and the stroke cut, the gun off there.
    Repaint,
}

impl PoseVerdict {
    /// Whether the repair rejected the pose (off the surface, or the gun touching); a pose
    /// left out as a repaint is not rejected: nothing is missing where it would have painted.
    pub(super) fn rejected(self) -> bool {
        matches!(self, Self::OffSurface | Self::GunTouches)
    }
}

/// Whether a pose at `point` (outside the part) spraying along `direction` from the nozzle
/// `standoff` behind it sprays past the part: its axis meets no part within twice the standoff
/// (a pose past a thin wall's far side has a wall in front of its nozzle, and does not). Off
/// the surface, such a pose is a turnaround beyond an edge, as the expert's are.
pub(super) fn sprays_past_the_part(surface: &GuideSurface, point: &Point3<f64>, direction: &Unit<Vector3<f64>>, standoff: f64) -> bool {
    surface.part.bvh.cast_ray(&(point - direction.into_inner() * standoff), direction, 2.0 * standoff).is_none()
}

/// The position and spray axis of a pose (7 numbers, normalised space) as the guided planner
/// reads them: an axis of (almost) zero length sprays straight down.
pub(super) fn pose_point_and_axis(pose: &[f32]) -> (Point3<f64>, Unit<Vector3<f64>>) {
    let v = |c: usize| f64::from(pose[c]);
    let d = Vector3::new(v(3), v(4), v(5));
    (Point3::new(v(0), v(1), v(2)), Unit::new_normalize(if d.norm() > 1e-6 { d } else { -Vector3::z() }))
}

/// Whether the gun `body` (none: not checked) with its nozzle at `nozzle` spraying along
/// `direction` stays free of the part and `guided.gun_margin_m` clear of it.
pub(super) fn gun_keeps_margin(surface: &GuideSurface, guided: &GuidedOptions, body: Option<&GunBody>, nozzle: &Point3<f64>, direction: &Unit<Vector3<f64>>) -> bool {
    body.is_none_or(|b| b.keeps_margin(&surface.part.bvh, nozzle, direction, surface.scale_m, guided.gun_margin_m))
}

/// Turns of the spray axis tried by the re-aim, in steps of this many degrees, the last one the
/// bound.
const REAIM_STEP_DEG: f64 = 5.0;
/// Directions around the axis in which each turn is tried.
const REAIM_AZIMUTHS: usize = 8;

/// The least turn of the spray axis `direction` about the deposit point `point`, within
/// `guided.max_reaim_deg`, at which the gun body keeps its margin and the axis still meets the
/// part at the point from its front (within the repair's bound of the standoff from the nozzle:
/// nothing of the part in front of it, and not past an edge onto a face beyond; `in_air`: still
/// spraying past the part); of the clear axes at the least turn, the one nearest the face's
/// normal. None where no turn within the bound clears the gun.
fn reaim(surface: &GuideSurface, guided: &GuidedOptions, body: Option<&GunBody>, point: &Point3<f64>, direction: &Unit<Vector3<f64>>, in_air: bool) -> Option<(Unit<Vector3<f64>>, f64)> {
    let standoff = guided.standoff_m / surface.scale_m;
    let steps = (guided.max_reaim_deg / REAIM_STEP_DEG).ceil() as usize;
    // Two unit vectors across the axis.
    let helper = if direction.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = direction.cross(&helper).normalize();
    let v = direction.cross(&u);
    // Where the axis may meet the part: at the point, within the repair's bound.
    let tolerance = guided.max_repair_m / surface.scale_m;
    for step in 1..=steps {
        let turn = (step as f64 * REAIM_STEP_DEG).min(guided.max_reaim_deg).to_radians();
        let best = (0..REAIM_AZIMUTHS)
            .filter_map(|k| {
                let phi = std::f64::consts::TAU * k as f64 / REAIM_AZIMUTHS as f64;
                let d = Unit::new_normalize(direction.into_inner() * turn.cos() + (u * phi.cos() + v * phi.sin()) * turn.sin());
                let nozzle = point - d.into_inner() * standoff;
                let facing = if in_air {
                    sprays_past_the_part(surface, point, &d, standoff).then_some(0.0)?
                } else {
                    let hit = surface.part.bvh.cast_ray(&nozzle, &d, 2.0 * standoff)?;
                    let facing = -d.dot(&surface.part.normals[hit.face]);
                    ((hit.distance - standoff).abs() <= tolerance && facing > 0.0).then_some(facing)?
                };
                gun_keeps_margin(surface, guided, body, &nozzle, &d).then_some((d, facing))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((d, _)) = best {
            return Some((d, turn));
        }
    }
    None
}

/// The repair of pose `pose` (7 numbers, normalised space) on `surface`:
/// - within the bound of the surface: moved onto it;
/// - farther off, in free space, with the spray axis from the nozzle missing the part: kept
///   where it is, as the expert's turnarounds beyond a region's edge are (the spray passes the
///   part's edge; its paint is measured like any other);
/// - otherwise (inside the part, or in front of a face at the wrong standoff): rejected;
///
/// and, kept, where the gun body would touch the part or come within `guided.gun_margin_m` of
/// it while spraying, re-aimed about its deposit point within `guided.max_reaim_deg`
/// ([`reaim`]), or rejected where no such turn clears it.
pub(super) fn repair_pose(pose: &[f32], surface: &GuideSurface, guided: &GuidedOptions, body: Option<&GunBody>) -> RepairedPose {
    let (p, planned_direction) = pose_point_and_axis(pose);
    let near = surface.part.bvh.closest_point(&p);
    let raw_inside = surface.part.bvh.contains(&p);
    let standoff = guided.standoff_m / surface.scale_m;
    let ends_path = f64::from(pose[6]) >= END_PROGRESS;
    let on_surface = near.distance * surface.scale_m <= guided.max_repair_m;
    let point = if on_surface { near.point } else { p };
    let in_air = !on_surface && !raw_inside && sprays_past_the_part(surface, &p, &planned_direction, standoff);
    let (mut direction, mut reaimed) = (planned_direction, 0.0);
    let verdict = if !on_surface && !in_air {
        PoseVerdict::OffSurface
    } else if gun_keeps_margin(surface, guided, body, &(point - planned_direction.into_inner() * standoff), &planned_direction) {
        PoseVerdict::Kept
    } else if let Some((d, turn)) = reaim(surface, guided, body, &point, &planned_direction, in_air) {
        (direction, reaimed) = (d, turn);
        PoseVerdict::Kept
    } else {
        PoseVerdict::GunTouches
    };
    let nozzle = point - direction.into_inner() * standoff;
    // The angle of incidence where the spray axis meets the part (none: it passes by).
    let angle_cost = surface
        .part
        .bvh
        .cast_ray(&nozzle, &direction, 2.0 * standoff)
        .map_or(0.0, |hit| 1.0 - (-direction.dot(&surface.part.normals[hit.face])).clamp(-1.0, 1.0));
    RepairedPose {
        point,
        direction,
        raw_distance: near.distance,
        raw_inside,
        moved: if on_surface { near.distance } else { 0.0 },
        reaimed,
        verdict,
        angle_cost,
        ends_path,
    }
}


#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::grid_plane;

    /// A pose on the plane z = 0 sprayed at a grazing angle, so that the gun's nozzle end passes
    /// 5 mm over the plane (nozzle 0.25 m back along the axis at height 0.055 m, gun radius
    /// 0.05 m): the gun does not touch the part, so it is kept without a margin, and rejected with
    /// the default 10 mm one and no re-aim. Sprayed straight down (200 mm clear) it is kept either
    /// way.
    #[test]
    fn a_gun_passing_within_the_margin_is_rejected() {
        let plane = grid_plane(4.0, 4.0, 8, 8);
        let surface = GuideSurface::new(&plane, 1.0, 0.1);
        let body = GunBody::default();
        let sin = 0.055 / 0.25;
        let grazing = [0.5f32, 0.0, 0.0, (1.0f64 - sin * sin).sqrt() as f32, 0.0, -sin as f32, 0.5];
        let down = [0.5f32, 0.0, 0.0, 0.0, 0.0, -1.0, 0.5];
        let with = GuidedOptions { max_reaim_deg: 0.0, ..Default::default() };
        let without = GuidedOptions { gun_margin_m: 0.0, ..with };
        assert_eq!(repair_pose(&grazing, &surface, &without, Some(&body)).verdict, PoseVerdict::Kept);
        assert_eq!(repair_pose(&grazing, &surface, &with, Some(&body)).verdict, PoseVerdict::GunTouches);
        assert_eq!(repair_pose(&down, &surface, &with, Some(&body)).verdict, PoseVerdict::Kept);
    }

    /// The grazing pose above, 5 mm short of the margin, re-aimed within 5°: one 5° step
    /// steeper lifts the nozzle by 0.25 m × (sin 17.7° − sin 12.7°) = 21 mm, so it is kept,
    /// turned by 5° about its deposit point, which stays, straight towards the plane's normal
    /// (the steepest of the turns). 2 mm over the plane (gun 48 mm into it), two steps lift it
    /// 43 mm, short of the 58 mm it needs, so within 10° it is rejected, and within 20° kept at
    /// a turn of 15° or 20°.
    #[test]
    fn a_gun_within_the_margin_is_turned_clear_within_the_bound() {
        let plane = grid_plane(4.0, 4.0, 8, 8);
        let surface = GuideSurface::new(&plane, 1.0, 0.1);
        let body = GunBody::default();
        let pose = |height: f64| {
            let sin = height / 0.25;
            [0.5f32, 0.0, 0.0, (1.0f64 - sin * sin).sqrt() as f32, 0.0, -sin as f32, 0.5]
        };
        let within = |deg: f64, height: f64| repair_pose(&pose(height), &surface, &GuidedOptions { max_reaim_deg: deg, ..Default::default() }, Some(&body));
        let turned = within(5.0, 0.055);
        assert_eq!(turned.verdict, PoseVerdict::Kept);
        assert!((turned.reaimed - 5f64.to_radians()).abs() < 1e-9, "{}", turned.reaimed.to_degrees());
        assert!((turned.point - Point3::new(0.5, 0.0, 0.0)).norm() < 1e-9);
        let (planned, now) = ((0.055f64 / 0.25).asin(), (-turned.direction.z).asin());
        assert!((now - planned - 5f64.to_radians()).abs() < 1e-6, "{} → {}", planned.to_degrees(), now.to_degrees());
        assert_eq!(within(10.0, 0.002).verdict, PoseVerdict::GunTouches);
        let far = within(20.0, 0.002);
        assert_eq!(far.verdict, PoseVerdict::Kept);
        assert!(far.reaimed >= 15f64.to_radians() - 1e-9 && far.reaimed <= 20f64.to_radians() + 1e-9, "{}", far.reaimed.to_degrees());
    }
}
