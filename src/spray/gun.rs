//! The spray gun: how much paint it sprays and in which directions.
//!
//! The gun is a point source at the nozzle. Its flux profile is stated the way painters measure
//! it: the footprint `q(r)` it leaves on a plane at the nominal standoff `h`, sprayed at normal
//! incidence, within the cone radius `R = h·tan α` (beta: `q ∝ (1 − r²/R²)^(β−1)`; Gaussian:
//! `q ∝ exp(−r²/2σ²)`, cut at `R`), normalised so that the footprint holds all the paint. The flux
//! per solid angle follows from it, `F(θ) = q(h·tan θ)·h²/cos³θ`, and any surface element at
//! distance `d` whose normal makes the angle `ψ` with the incoming spray grows at
//! `dT/dt = F(θ)·cos ψ / d²`: the 1/d² spreading and the incidence cosine, and exactly `q(r)` on
//! the reference plane.

use serde::{Deserialize, Serialize};

/// The radial shape of the footprint on the reference plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum FluxProfile {
    /// `q(r) ∝ (1 − r²/R²)^(β−1)`: β = 1 is flat, β = 2 a paraboloid, larger β more peaked.
    Beta {
        /// The exponent β (≥ 1).
        beta: f64,
    },
    /// `q(r) ∝ exp(−r²/2σ²)` for r ≤ R, with σ a share of R.
    Gaussian {
        /// σ / R.
        sigma_share: f64,
    },
}

/// A spray gun: geometry of the cone, flux profile and paint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SprayGun {
    /// Nominal nozzle-to-surface distance along the spray axis, m; the footprint is defined at it.
    pub standoff_m: f64,
    /// Half-angle α of the spray cone, degrees.
    pub cone_half_angle_deg: f64,
    /// The footprint's radial profile.
    pub profile: FluxProfile,
    /// Liquid paint flow, cm³/min.
    pub flow_cc_min: f64,
    /// Volume share of solids in the paint (what remains as dry film).
    pub solids_share: f64,
    /// Share of the sprayed solids that stays on a surface filling the whole cone (the rest is
    /// lost to the air and bounce-back). Paint missing the part is computed, not part of this.
    pub transfer_efficiency: f64,
    /// Paint travelling farther than this from the nozzle is lost (it has dispersed), m.
    pub max_range_m: f64,
}

impl Default for SprayGun {
    /// A conventional air-spray gun at 0.25 m: 15° half-angle, β = 2, 300 cm³/min of paint with
    /// 40 % volume solids, 70 % transfer efficiency.
    fn default() -> Self {
        Self {
            standoff_m: 0.25,
            cone_half_angle_deg: 15.0,
            profile: FluxProfile::Beta { beta: 2.0 },
            flow_cc_min: 300.0,
            solids_share: 0.4,
            transfer_efficiency: 0.7,
            max_range_m: 1.0,
        }
    }
}

impl SprayGun {
    /// Radius of the footprint on the reference plane, m.
    pub fn footprint_radius_m(&self) -> f64 {
        self.standoff_m * self.cone_half_angle_deg.to_radians().tan()
    }

    /// Cosine of the cone's half-angle.
    pub fn cos_half_angle(&self) -> f64 {
        self.cone_half_angle_deg.to_radians().cos()
    }

    /// Dry-film volume that would land on a surface filling the cone, m³/s.
    pub fn solids_rate_m3_s(&self) -> f64 {
        self.flow_cc_min * 1e-6 / 60.0 * self.solids_share * self.transfer_efficiency
    }

    /// Dry-film volume leaving the gun, m³/s (before the transfer efficiency).
    pub fn sprayed_solids_m3_s(&self) -> f64 {
        self.flow_cc_min * 1e-6 / 60.0 * self.solids_share
    }

    /// The footprint on the reference plane as a share of the paint per unit area, 1/m²
    /// (integrates to 1 over the disc of radius R; zero outside it).
    pub fn footprint_density(&self, r_m: f64) -> f64 {
        self.flux().footprint_density(r_m)
    }

    /// Flux per solid angle at angle θ from the spray axis, as a share of the paint, 1/sr;
    /// zero outside the cone.
    pub fn angular_density(&self, cos_theta: f64) -> f64 {
        self.flux().angular_density(cos_theta)
    }

    /// The flux with its trigonometry evaluated once, for evaluating it face by face.
    pub fn flux(&self) -> ConeFlux {
        ConeFlux {
            standoff_m: self.standoff_m,
            cos_half: self.cos_half_angle(),
            footprint_radius_m: self.footprint_radius_m(),
            profile: self.profile,
            solids_rate_m3_s: self.solids_rate_m3_s(),
            max_range_m: self.max_range_m,
        }
    }

    /// Checks every parameter, naming the first bad one.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let positive = [
            ("standoff_m", self.standoff_m),
            ("flow_cc_min", self.flow_cc_min),
            ("max_range_m", self.max_range_m),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err((key, format!("must be positive, got {v}")));
            }
        }
        if !(self.cone_half_angle_deg > 0.0 && self.cone_half_angle_deg < 60.0) {
            return Err((
                "cone_half_angle_deg",
                format!("must be in (0, 60), got {}", self.cone_half_angle_deg),
            ));
        }
        for (key, v) in [
            ("solids_share", self.solids_share),
            ("transfer_efficiency", self.transfer_efficiency),
        ] {
            if !(v > 0.0 && v <= 1.0) {
                return Err((key, format!("must be in (0, 1], got {v}")));
            }
        }
        match self.profile {
            FluxProfile::Beta { beta } if !(beta >= 1.0 && beta.is_finite()) => {
                Err(("profile.beta", format!("must be at least 1, got {beta}")))
            }
            FluxProfile::Gaussian { sigma_share } if !(sigma_share > 0.0 && sigma_share.is_finite()) => {
                Err((
                    "profile.sigma_share",
                    format!("must be positive, got {sigma_share}"),
                ))
            }
            _ => Ok(()),
        }
    }
}

/// A gun's flux with the cone's trigonometry done once ([`SprayGun::flux`]): the same
/// arithmetic as the gun's own methods, which call it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConeFlux {
    standoff_m: f64,
    cos_half: f64,
    footprint_radius_m: f64,
    profile: FluxProfile,
    solids_rate_m3_s: f64,
    max_range_m: f64,
}

impl ConeFlux {
    /// Cosine of the cone's half-angle.
    pub fn cos_half_angle(&self) -> f64 {
        self.cos_half
    }

    /// Paint travelling farther than this from the nozzle is lost, m.
    pub fn max_range_m(&self) -> f64 {
        self.max_range_m
    }

    /// See [`SprayGun::footprint_density`].
    pub fn footprint_density(&self, r_m: f64) -> f64 {
        self.footprint_density_at_square(r_m * r_m)
    }

    /// [`Self::footprint_density`] at the radius whose square is `r2_m2`: the profiles need only
    /// the square, so the growth rate needs no root.
    fn footprint_density_at_square(&self, r2_m2: f64) -> f64 {
        let big_r = self.footprint_radius_m;
        let big_r2 = big_r * big_r;
        if r2_m2 > big_r2 {
            return 0.0;
        }
        let s = r2_m2 / big_r2;
        match self.profile {
            FluxProfile::Beta { beta } => {
                let base = (1.0 - s).max(0.0);
                // x¹ is x exactly; the common β = 2 skips the libm call.
                let shape = if beta == 2.0 { base } else { base.powf(beta - 1.0) };
                beta / (std::f64::consts::PI * big_r2) * shape
            }
            FluxProfile::Gaussian { sigma_share } => {
                let sigma = sigma_share * big_r;
                let two_var = 2.0 * sigma * sigma;
                let norm = std::f64::consts::PI * two_var * (1.0 - (-big_r2 / two_var).exp());
                (-r2_m2 / two_var).exp() / norm
            }
        }
    }

    /// See [`SprayGun::angular_density`].
    pub fn angular_density(&self, cos_theta: f64) -> f64 {
        if cos_theta < self.cos_half {
            return 0.0;
        }
        let tan = (1.0 - cos_theta * cos_theta).max(0.0).sqrt() / cos_theta;
        let h = self.standoff_m;
        self.footprint_density(h * tan) * h * h / cos_theta.powi(3)
    }

    /// Film growth rate (m/s) of a surface element at distance `d_m` from the nozzle, at angle θ
    /// from the axis, its normal at ψ to the incoming spray: `F(θ)·cos ψ / d²`.
    pub fn growth_rate(&self, cos_theta: f64, cos_psi: f64, d_m: f64) -> f64 {
        self.solids_rate_m3_s * self.angular_density(cos_theta) * cos_psi / (d_m * d_m)
    }

    /// [`Self::growth_rate`] of a surface element at `w` from the nozzle, given
    /// `along_m` = w·axis (> 0), `dist2_m2` = |w|² and `facing_m` = −n·w: with cos θ = along/d
    /// and cos ψ = facing/d it is `Q·h²·f(r)·facing / along³`, r² = h²·(d² − along²)/along²
    /// (the footprint radius at the standoff h on the ray's line). One division, no root: this
    /// is what the deposition evaluates for every face at every spray sample.
    pub fn growth_rate_at(&self, along_m: f64, dist2_m2: f64, facing_m: f64) -> f64 {
        let inv = 1.0 / along_m;
        let inv2 = inv * inv;
        let h2 = self.standoff_m * self.standoff_m;
        let r2 = h2 * (dist2_m2 - along_m * along_m).max(0.0) * inv2;
        self.solids_rate_m3_s * h2 * self.footprint_density_at_square(r2) * facing_m * inv2 * inv
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫ f(r) 2πr dr over [0, R] by the midpoint rule.
    fn disc_integral(gun: &SprayGun, n: usize) -> f64 {
        let big_r = gun.footprint_radius_m();
        let dr = big_r / n as f64;
        (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                gun.footprint_density(r) * std::f64::consts::TAU * r * dr
            })
            .sum()
    }

    /// ∫ F(θ) dΩ over the cone by the midpoint rule in θ.
    fn cone_integral(gun: &SprayGun, n: usize) -> f64 {
        let alpha = gun.cone_half_angle_deg.to_radians();
        let dt = alpha / n as f64;
        (0..n)
            .map(|i| {
                let t = (i as f64 + 0.5) * dt;
                gun.angular_density(t.cos()) * std::f64::consts::TAU * t.sin() * dt
            })
            .sum()
    }

    #[test]
    fn footprint_and_cone_each_hold_all_the_paint() {
        for profile in [
            FluxProfile::Beta { beta: 1.0 },
            FluxProfile::Beta { beta: 2.0 },
            FluxProfile::Beta { beta: 3.5 },
            FluxProfile::Gaussian { sigma_share: 0.4 },
        ] {
            let gun = SprayGun {
                profile,
                ..Default::default()
            };
            let disc = disc_integral(&gun, 20_000);
            let cone = cone_integral(&gun, 20_000);
            assert!((disc - 1.0).abs() < 1e-6, "{profile:?}: disc {disc}");
            assert!((cone - 1.0).abs() < 1e-6, "{profile:?}: cone {cone}");
        }
    }

    /// The one-division form the deposition evaluates is `F(θ)·cos ψ / d²`, for every profile,
    /// over angles across the cone and distances and tilts.
    #[test]
    fn the_growth_rate_from_the_offset_is_the_closed_form() {
        for profile in [
            FluxProfile::Beta { beta: 2.0 },
            FluxProfile::Beta { beta: 3.5 },
            FluxProfile::Gaussian { sigma_share: 0.4 },
        ] {
            let flux = SprayGun {
                profile,
                ..Default::default()
            }
            .flux();
            let alpha = flux.cos_half_angle().acos();
            for i in 0..50 {
                let theta = alpha * i as f64 / 50.0;
                for (d, cos_psi) in [(0.1, 1.0), (0.25, 0.7), (0.4, 0.05)] {
                    let (along, dist2, facing) = (d * theta.cos(), d * d, d * cos_psi);
                    let want = flux.growth_rate(theta.cos(), cos_psi, d);
                    let got = flux.growth_rate_at(along, dist2, facing);
                    assert!((got - want).abs() <= 1e-12 * want, "{profile:?} θ {theta} d {d}: {got} against {want}");
                }
            }
        }
    }

    #[test]
    fn nothing_leaves_outside_the_cone() {
        let gun = SprayGun::default();
        let outside = (gun.cone_half_angle_deg + 0.1).to_radians().cos();
        assert_eq!(gun.angular_density(outside), 0.0);
        assert!(gun.angular_density(1.0) > 0.0);
    }

    #[test]
    fn bad_parameters_are_named() {
        let gun = SprayGun {
            solids_share: 1.5,
            ..Default::default()
        };
        assert_eq!(gun.validate().unwrap_err().0, "solids_share");
        let gun = SprayGun {
            profile: FluxProfile::Beta { beta: 0.5 },
            ..Default::default()
        };
        assert_eq!(gun.validate().unwrap_err().0, "profile.beta");
    }
}
