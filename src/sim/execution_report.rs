//! What `covsim execute` reports of a program's run, and the verdict it gives.

use serde::Serialize;

use super::EngineKind;
use super::motion::{Route, ShortClearance, TransitionReport};
use super::verdict::{TRANSITION_SPEED_MARGIN, Verdict};

/// A checked simulation step in collision.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CollisionStep {
    /// Program time, s.
    pub time_s: f64,
    /// The kind of segment running ([`super::motion::SegmentKind::name`]).
    pub segment: String,
    /// The stroke its segment belongs to or leads to.
    pub stroke: usize,
    /// The robot links that touch the part.
    pub links: Vec<String>,
}

/// What `covsim execute` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExecutionReport {
    /// The physics engine that ran the program.
    pub engine: EngineKind,
    /// Poses in the path.
    pub poses: usize,
    /// Share of poses with an IK solution.
    pub ik_success_rate: f64,
    /// How many poses had none.
    pub unreachable_poses: usize,
    /// The first unreachable poses (indices), at most 20.
    pub first_unreachable: Vec<usize>,
    /// Unreachable poses in each stroke.
    pub unreachable_per_stroke: Vec<usize>,
    /// Poses where a joint jumped more than the IK's threshold.
    pub ik_jumps: usize,
    /// Programmed duration from home to home, s.
    pub cycle_time_s: f64,
    /// The cycle time by segment kind.
    pub cycle: CycleTime,
    /// Time spent waiting for the turntable, s (also in `cycle`).
    pub turntable_wait_s: f64,
    /// Turntable angle of every stroke, degrees.
    pub turntable_angles_deg: Vec<f64>,
    /// Segments slowed below the programmed speed by joint limits.
    pub slowed_segments: usize,
    /// Lowest speed as a share of the programmed one.
    pub min_speed_share: f64,
    /// Largest nozzle tracking error, m.
    pub max_tracking_error_m: f64,
    /// RMS nozzle tracking error, m.
    pub rms_tracking_error_m: f64,
    /// Simulation steps checked for collisions that had one.
    pub collision_steps: usize,
    /// Of those, the steps while a stroke was painted.
    pub collision_steps_painting: usize,
    /// Of those, the steps of the moves the program inserted (home, approaches, retreats,
    /// turntable waits, transitions, hops).
    pub collision_steps_program: usize,
    /// The first checked steps in collision, at most 20: when, in which segment, and which
    /// links.
    pub first_collisions: Vec<CollisionStep>,
    /// Collision steps by the kind of segment running then.
    pub collision_steps_by_segment: std::collections::BTreeMap<String, usize>,
    /// Simulation steps (every step, not every checked one) where the engine's own collision
    /// detection saw a robot shape touch the part's surface; `None` for MuJoCo (contacts
    /// disabled; covsim's check above is the one that counts).
    pub engine_contact_steps: Option<usize>,
    /// The planned moves between strokes and from and to home.
    pub transitions: Vec<TransitionReport>,
    /// Moves with no collision-free route found.
    pub failed_transitions: usize,
    /// Time spent planning them, s.
    pub transition_planning_s: f64,
    /// Approaches and retreats shorter than the clearance (IK failed further out).
    pub short_clearances: Vec<ShortClearance>,
    /// Programmed nozzle speed of transitions and home moves, mm/s.
    pub transition_speed_mm_s: f64,
    /// The largest nozzle speed of the executed motion in transitions and home moves, mm/s.
    pub max_transition_speed_mm_s: f64,
    /// The largest acceleration of the executed revolute joints (velocities over 10 ms), deg/s².
    pub max_joint_acceleration_deg_s2: f64,
    /// The scene's joint acceleration limit the program is timed to, deg/s².
    pub joint_acceleration_limit_deg_s2: f64,
    /// Links that touched the part.
    pub colliding_links: Vec<String>,
    /// Every link whose collision geometry the check used.
    pub checked_links: Vec<String>,
    /// Links with geometry that the check could not see, and why; each fails the verdict.
    pub unchecked_links: Vec<crate::robot::UncheckedLink>,
    /// Joints off the root → tool chain, held at their zero (their links checked there).
    pub held_joints: Vec<String>,
    /// Steps with a joint outside its range.
    pub joint_limit_events: usize,
    /// The joints that left their range, with the largest excursion beyond it (rad, or m for
    /// prismatic joints).
    pub joint_limit_excursions: Vec<(String, f64)>,
    /// Simulation steps.
    pub sim_steps: usize,
    /// Wall time of the simulation loop, s.
    pub sim_wall_s: f64,
    /// Simulated seconds per wall-clock second.
    pub real_time_factor: f64,
    /// Whether the program is fit to deploy, and why not.
    pub verdict: Verdict,
}

/// The programmed duration by segment kind, s.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CycleTime {
    /// Leaving home and going back.
    pub home_s: f64,
    /// Approaches.
    pub approach_s: f64,
    /// Painting.
    pub stroke_s: f64,
    /// Retreats.
    pub retreat_s: f64,
    /// Transitions between strokes.
    pub transition_s: f64,
    /// Hops between strokes (gun off, no retreat or approach).
    pub hop_s: f64,
    /// Waiting while the turntable turns.
    pub turntable_wait_s: f64,
}

impl Verdict {
    /// The verdict of an executed program.
    pub fn of_execution(r: &ExecutionReport) -> Self {
        let mut v = Self::default();
        if r.unreachable_poses > 0 {
            v.fail(format!("{} of {} poses unreachable (first: {:?})", r.unreachable_poses, r.poses, r.first_unreachable));
        }
        if r.collision_steps_painting > 0 {
            v.fail(format!(
                "{} checked steps in collision while painting ({})",
                r.collision_steps_painting,
                r.colliding_links.join(", ")
            ));
        }
        if r.collision_steps_program > 0 {
            v.fail(format!(
                "{} checked steps in collision in the inserted moves (approach, retreat, transitions, hops, home)",
                r.collision_steps_program
            ));
        }
        if r.failed_transitions > 0 {
            let which: Vec<String> = r
                .transitions
                .iter()
                .filter(|t| t.route == Route::Failed)
                .map(|t| {
                    let end = |s: Option<usize>| s.map_or("home".to_string(), |k| format!("stroke {k}"));
                    let why = if t.end_in_collision { " (an end pose touches the part)" } else { "" };
                    format!("{} → {}{why}", end(t.from_stroke), end(t.to_stroke))
                })
                .collect();
            v.fail(format!("no collision-free move found for {}", which.join(", ")));
        }
        if r.joint_limit_events > 0 {
            let joints: Vec<&str> = r.joint_limit_excursions.iter().map(|(j, _)| j.as_str()).collect();
            v.fail(format!("{} steps with a joint outside its range ({})", r.joint_limit_events, joints.join(", ")));
        }
        // A link the check could not see may have been in the part: never a pass over it.
        for u in &r.unchecked_links {
            v.fail(format!("link '{}' was not checked for collisions: {}", u.link, u.reason));
        }
        if r.max_transition_speed_mm_s > r.transition_speed_mm_s * TRANSITION_SPEED_MARGIN {
            v.fail(format!(
                "executed nozzle speed {:.0} mm/s in a transition, programmed {:.0} mm/s",
                r.max_transition_speed_mm_s, r.transition_speed_mm_s
            ));
        }
        v
    }
}
