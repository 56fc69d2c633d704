//! The deployment verdict of a program: PASS, or FAIL with every reason, for a CI to gate on
//! (`covsim execute --strict`, `covsim eval --strict`).

use serde::Serialize;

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
