//! The guided planner's settings ([`GuidedOptions`]), their defaults and the ranges a user may
//! give them.

use crate::spray::{FluxProfile, GunBody, SprayGun};

/// Settings of the guided planner (serialised into a suite folder's stamp, so that rows planned
/// with other settings, a changed default included, are not resumed).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GuidedOptions {
    /// Candidates denoised per chunk (1: the plain policy's noise, scored for nothing).
    pub candidates: usize,
    /// Spray radius of the coverage score, normalised (the paper's 0.1).
    pub spray_radius: f64,
    /// Weight of the candidate's mean distance off the surface before repair (normalised
    /// units) against the share of the area newly covered.
    pub surface_weight: f64,
    /// Weight of the share of the candidate's points inside the part before repair.
    pub inside_weight: f64,
    /// Weight of the share of the candidate's poses rejected by the repair.
    pub reject_weight: f64,
    /// Weight of the mean of 1 − cos(angle of incidence where the spray axis meets the part) of
    /// kept poses.
    pub angle_weight: f64,
    /// Weight of the film score: the area brought towards the target dose less the area pushed
    /// past 1.5 × the target (see [`super::score::film_dose_change`]).
    pub film_weight: f64,
    /// Half-angle of the spray cone, degrees (the expert's): with the standoff it sets the
    /// footprint of the film score.
    pub cone_half_angle_deg: f64,
    /// The gun's footprint profile, which weighs the film score's doses across the footprint
    /// (`eval --planner guided` and suites set the scene's gun profile).
    pub profile: FluxProfile,
    /// The path ends after this many chunks in a row that cover less than `min_gain` more and
    /// bring less than `min_gain` of the area's film towards the target.
    pub stall_chunks: usize,
    /// Smallest share of the area a chunk must add to count as growth.
    pub min_gain: f64,
    /// Pull the clean estimate's positions onto the surface in every DDIM step but the last.
    pub surface_guidance: bool,
    /// Positions farther than this from the surface are not pulled (normalised units): a point
    /// that far off is not near any surface it could belong to.
    pub guidance_reach: f64,
    /// Largest move of a pose onto the surface in the repair, metres; a pose farther off is
    /// rejected unless it is in the air past an edge.
    pub max_repair_m: f64,
    /// Nozzle distance behind the deposit point along the spray axis, metres (the expert's;
    /// planners with a scene set the scene's gun standoff).
    pub standoff_m: f64,
    /// The gun body checked at every kept pose (none: not checked).
    pub gun_body: Option<GunBody>,
    /// Clearance the gun body keeps from the part at a kept pose while it sprays, metres: room
    /// for the servo's tracking error and the motion between poses (a window's guided path
    /// grazed the part for 8 checked steps while painting without it; 10 mm, as the robot check
    /// of expert paths keeps).
    pub gun_margin_m: f64,
    /// Largest turn of a pose's spray axis about its deposit point that the repair may make to
    /// clear the gun body, degrees (5 by default since stop 51; 0: none; a pose it does not
    /// clear is rejected). The nozzle moves by the standoff × the turn: 22 mm per 5° at 0.25 m.
    /// With the speed plan and flow, 5° paints a container's inner ceiling, whose grazing
    /// strokes the margin had rejected (docs/guided.md, "Re-aiming by default").
    pub max_reaim_deg: f64,
    /// Restarts of the policy on thin film after the path ends (24 by default; 0: none, the
    /// path as the policy ends it; docs/guided.md gives what restarts gain and cost).
    pub fill_restarts: usize,
    /// Chunks a restart may run.
    pub fill_chunks: usize,
    /// Film counts as thin below this share of the target dose.
    pub fill_below: f64,
    /// A restart is tried only where the thin area within the spray radius is at least this
    /// share of the part's, and its chunk is kept only if it adds as much (coverage or film).
    pub fill_min_gain: f64,
    /// A restart's chunk is kept only if the repair rejects at most this share of its poses
    /// (0.8 by default since stop 52, 0.5 before): rejections split its strokes, and every
    /// stroke that starts or ends on the part leaves a thick spot where the gun slows down,
    /// which the speed plan and flow now thin (docs/guided.md, "Restarts that keep more").
    pub fill_max_rejected: f64,
    /// A restart ends at its last pose that lays at least this share of its dose on thin film
    /// (brought towards the target), where a pose after it lays paint and does not; the
    /// network's poses after it are left out (0: none): past its thin patch a restart repaints
    /// the film laid.
    pub fill_min_useful: f64,
    /// A kept pose that would lay less than this share of its paint on film under the target
    /// (brought towards it, against the path so far and the chunk's poses before it) is left
    /// out and its stroke cut there, the gun off, where 3 or more such poses run in a row (a
    /// shorter run would be bridged by its stroke; 0.3 by default; 0: none). The network paints
    /// some faces twice over (a window's front, docs/guided.md), which puts the film there past
    /// the spec.
    pub repaint_min_useful: f64,
    /// Passes of the stroke smoothing after planning (0: none; [`super::smooth`]): the repair leaves
    /// the network's scatter along the surface, and the robot slows at every kink of it.
    pub smooth_passes: usize,
    /// The smoothing also moves each stroke's poses across it towards the raster's pass spacing
    /// (the footprint radius: the expert's 50 % overlap, `ExpertOptions::pass_spacing_m`) from
    /// the passes placed before, its own after a turnaround included, and a face's outermost
    /// pass towards half of it from the face's edge ([`super::spacing`]), within the same bound.
    pub stroke_spacing: bool,
    /// The path's strokes are reordered to shorten the nozzle's travel between them
    /// ([`crate::trajectory::sequence_strokes`]): the restarts on thin film, planned after
    /// the path, are painted beside the strokes they lie near, not at the end.
    pub sequence_strokes: bool,
    /// Strokes whose ends, or turns back, lie on the part at an edge are carried past it, as
    /// the expert's turnarounds are, the turns cut with the gun off ([`super::edges`]): the
    /// robot slows there, and the paint it lays then passes the part. Off by default: on the
    /// validation parts it gains half a point of film for 6 % more cycle time, and none on the
    /// test parts (docs/guided.md, "Stroke ends past the edges").
    pub edge_leads: bool,
}

impl GuidedOptions {
    /// These options for a scene's `gun`: its standoff, cone and footprint profile set the
    /// nozzle, the footprint and the film score's weights.
    pub fn with_gun(self, gun: &SprayGun) -> Self {
        Self {
            standoff_m: gun.standoff_m,
            cone_half_angle_deg: gun.cone_half_angle_deg,
            profile: gun.profile,
            ..self
        }
    }
}

impl Default for GuidedOptions {
    /// 8 candidates; a chunk's 64 poses newly cover up to ~5–10 % of a part, and 10 mm off the
    /// surface (0.01 normalised) costs as much as 2 % of new area, every rejected pose 1 % per
    /// share point (a rejected pose leaves a gap that no later chunk is drawn to; 0.1 % until
    /// 2026-12-24, docs/guided.md), 20° off the normal (1 − cos = 0.06) 0.6 %; stop after 3
    /// chunks adding under 0.1 %; the film score as much as the new area; guidance within 0.1
    /// normalised (the spray radius); repair up to 15 mm (6 % of the standoff: the film changes
    /// by about 12 %, within a ±30 % spec; on 20 test parts it paints more than 10 mm,
    /// docs/guided.md "Why 15 mm"); the gun body of the shipped robots at the expert's 0.25 m
    /// standoff, a pose it touches (or comes within 10 mm of) turned by up to 5° to clear it,
    /// rejected where no turn does; up to 24 restarts on thin film of up
    /// to 2 chunks each, on film under half the target dose where the thin area is ≥ 0.2 % of
    /// the part's (about a third of a footprint on a shipped part), kept if at most 80 % of a
    /// chunk's poses are rejected, each ending where its poses lay under 30 % of their dose on
    /// thin film; runs of 3 or more poses laying under 30 % of their paint on film below the
    /// target left out (with the restarts: 4 points more film on the validation parts at the
    /// same in spec, for 30 % more cycle time, docs/guided.md "The order of the strokes"); the
    /// strokes reordered to shorten the moves between them.
    fn default() -> Self {
        Self {
            candidates: 8,
            spray_radius: 0.1,
            surface_weight: 2.0,
            inside_weight: 0.05,
            reject_weight: 1.0,
            angle_weight: 0.1,
            film_weight: 1.0,
            cone_half_angle_deg: 15.0,
            profile: SprayGun::default().profile,
            stall_chunks: 3,
            min_gain: 1e-3,
            surface_guidance: true,
            guidance_reach: 0.1,
            max_repair_m: 0.015,
            standoff_m: 0.25,
            gun_body: Some(GunBody::default()),
            gun_margin_m: 0.010,
            max_reaim_deg: 5.0,
            fill_restarts: 24,
            fill_chunks: 2,
            fill_below: 0.5,
            fill_min_gain: 2e-3,
            fill_max_rejected: 0.8,
            fill_min_useful: 0.3,
            repaint_min_useful: 0.3,
            smooth_passes: 4,
            stroke_spacing: true,
            sequence_strokes: true,
            edge_leads: false,
        }
    }
}

/// A guided planner's setting out of its range: what `covsim plan` and `eval` report for the
/// flag and a suite for its source's key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} must be {range}, got {value}")]
pub struct InvalidGuidedOption {
    /// The setting's name as a suite key (`max_repair_mm`); the flag is the same with dashes.
    pub key: &'static str,
    /// The value given, in the key's unit.
    pub value: f64,
    /// What it must be.
    pub range: &'static str,
}

impl GuidedOptions {
    /// Checks the settings a user gives (candidates, the repair's and the re-aim's bounds, the
    /// repaint share) against their ranges, in the units of the suite keys.
    pub fn check(&self) -> Result<(), InvalidGuidedOption> {
        let checks = [
            ("candidates", self.candidates as f64, self.candidates >= 1, "at least 1"),
            ("max_repair_mm", self.max_repair_m * 1e3, self.max_repair_m.is_finite() && self.max_repair_m >= 0.0, "a distance ≥ 0"),
            ("max_reaim_deg", self.max_reaim_deg, (0.0..=90.0).contains(&self.max_reaim_deg), "an angle from 0 to 90"),
            ("repaint_min_useful", self.repaint_min_useful, (0.0..=1.0).contains(&self.repaint_min_useful), "a share from 0 to 1"),
            ("fill_max_rejected", self.fill_max_rejected, (0.0..=1.0).contains(&self.fill_max_rejected), "a share from 0 to 1"),
        ];
        match checks.into_iter().find(|c| !c.2) {
            Some((key, value, _, range)) => Err(InvalidGuidedOption { key, value, range }),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_pass_and_each_setting_out_of_range_is_named() {
        assert_eq!(GuidedOptions::default().check(), Ok(()));
        let bad = [
            (GuidedOptions { candidates: 0, ..Default::default() }, "candidates"),
            (GuidedOptions { max_repair_m: -0.005, ..Default::default() }, "max_repair_mm"),
            (GuidedOptions { max_repair_m: f64::NAN, ..Default::default() }, "max_repair_mm"),
            (GuidedOptions { max_reaim_deg: 91.0, ..Default::default() }, "max_reaim_deg"),
            (GuidedOptions { repaint_min_useful: 1.5, ..Default::default() }, "repaint_min_useful"),
            (GuidedOptions { fill_max_rejected: -0.1, ..Default::default() }, "fill_max_rejected"),
        ];
        for (options, key) in bad {
            assert_eq!(options.check().unwrap_err().key, key);
        }
        let e = GuidedOptions { max_repair_m: -0.005, ..Default::default() }.check().unwrap_err();
        assert_eq!(e.to_string(), "max_repair_mm must be a distance ≥ 0, got -5");
    }
}
