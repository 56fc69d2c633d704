//! Resource bounds, computed before allocating: a setting or an input that would need more
//! pieces, samples, steps or faces than any real part needs is refused with an error naming it,
//! instead of ending in an allocation abort or running for days.

/// Most poses a resampled path may have (a 10 m stroke at 0.01 mm spacing is 1e6).
pub const MAX_PATH_POSES: f64 = 2e7;
/// Most simulation steps one program may take (a day of program at 2 ms is 4.3e7).
pub const MAX_SIM_STEPS: f64 = 5e7;
/// Most faces the part may be refined into for deposition (the shipped scenes use up to 2e5).
pub const MAX_FILM_FACES: f64 = 2e7;

/// Largest coordinate a mesh vertex may have, m: beyond it (a thousand kilometres) the unit is
/// wrong, and squared lengths of 1e305-scale meshes overflow to infinity.
pub const MAX_COORDINATE_M: f64 = 1e6;

/// A bound that an input or a setting would exceed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{setting}: would need {needed:.3e} {what}, more than the limit of {limit:.0e}{hint}")]
pub struct ResourceLimit {
    /// The setting or input responsible (a scene key, a flag, a file).
    pub setting: String,
    /// What would be allocated (poses, simulation steps, faces).
    pub what: &'static str,
    /// How many it would need.
    pub needed: f64,
    /// The bound.
    pub limit: f64,
    /// What usually causes it, with a leading separator, or empty.
    pub hint: String,
}

impl ResourceLimit {
    /// `Err` when `needed` (or a non-finite estimate) exceeds `limit`.
    pub fn check(setting: &str, what: &'static str, needed: f64, limit: f64, hint: &str) -> Result<(), Self> {
        if needed.is_finite() && needed <= limit {
            return Ok(());
        }
        Err(Self {
            setting: setting.to_string(),
            what,
            needed,
            limit,
            hint: if hint.is_empty() { String::new() } else { format!(" ({hint})") },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_the_limit_passes_and_beyond_or_non_finite_fails() {
        assert!(ResourceLimit::check("x", "poses", 10.0, 10.0, "").is_ok());
        let e = ResourceLimit::check("--resample-mm", "poses", 1e300, 2e7, "is the spacing in mm?").unwrap_err();
        assert_eq!(e.to_string(), "--resample-mm: would need 1.000e300 poses, more than the limit of 2e7 (is the spacing in mm?)");
        assert!(ResourceLimit::check("x", "poses", f64::NAN, 10.0, "").is_err());
        assert!(ResourceLimit::check("x", "poses", f64::INFINITY, 10.0, "").is_err());
    }
}
