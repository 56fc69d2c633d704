//! The deployment verdict of a program: PASS, or FAIL with every reason, for a CI to gate on
//! (`covsim execute --strict`, `covsim eval --strict`).

use serde::Serialize;

use super::program::ExecutionReport;

/// Executed nozzle speed allowed above the programmed transition speed before the verdict fails:
/// the servo lags its reference and catches up, and a joint-space move's nozzle runs along arcs
/// between the sampled configurations whose chords were timed.
pub const TRANSITION_SPEED_MARGIN: f64 = 1.10;

/// PASS, or FAIL with the reasons.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Verdict {
    /// Whether the program may be deployed.
    pub pass: bool,
    /// Why not (empty when it passes).
    pub reasons: Vec<String>,
}

impl Default for Verdict {
    /// A pass with no reasons.
    fn default() -> Self {
        Self {
            pass: true,
            reasons: Vec::new(),
        }
    }
}

impl Verdict {
    /// Adds a reason to fail.
    pub fn fail(&mut self, reason: String) {
        self.pass = false;
        self.reasons.push(reason);
    }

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
                "{} checked steps in collision in the inserted moves (approach, retreat, transitions, home)",
                r.collision_steps_program
            ));
        }
        if r.failed_transitions > 0 {
            let which: Vec<String> = r
                .transitions
                .iter()
                .filter(|t| t.route == super::motion::Route::Failed)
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

    /// Adds the film's requirements (a scene's `film.min_coverage` and `film.min_in_spec`) to
    /// this verdict, given the film's coverage and in-spec shares.
    pub fn with_film(mut self, coverage: f64, in_spec: f64, min_coverage: Option<f64>, min_in_spec: Option<f64>) -> Self {
        if let Some(min) = min_coverage
            && coverage < min
        {
            self.fail(format!("film coverage {:.1} % below the scene's minimum {:.1} %", 100.0 * coverage, 100.0 * min));
        }
        if let Some(min) = min_in_spec
            && in_spec < min
        {
            self.fail(format!("film in spec on {:.1} % of the area, below the scene's minimum {:.1} %", 100.0 * in_spec, 100.0 * min));
        }
        self
    }
}
