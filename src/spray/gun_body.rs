//! The gun and the wrist behind the nozzle, as the planners and the pose metrics see them: a few
//! capsules along the spray axis, tested exactly against the part's mesh as the execution's
//! collision check tests the robot's shapes.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::shape::Capsule;

use crate::geometry::MeshBvh;

/// The gun and the wrist behind the nozzle along the spray axis, as cylinders of a radius
/// between two distances behind the nozzle (m).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GunBody {
    /// (from, to, radius) behind the nozzle, m.
    pub sections: [(f64, f64, f64); 3],
    /// The body must also be free this far back along the spray axis: the robot program
    /// approaches and retreats over it (a scene's `motion.clearance_mm`, 150 by default), m.
    pub approach_m: f64,
}

impl Default for GunBody {
    /// The shipped robots' shapes (robots/irb6700_205_280*.urdf): the gun, a 50 mm-radius
    /// cylinder from the nozzle to 0.33 m behind it; the flange, 100 mm radius at 0.33–0.36 m; the
    /// wrist, a 120 mm sphere 0.55 m behind (as a cylinder 0.43–0.67 m).
    fn default() -> Self {
        Self {
            sections: [(0.0, 0.33, 0.05), (0.33, 0.36, 0.10), (0.43, 0.67, 0.12)],
            approach_m: 0.15,
        }
    }
}

fn capsule(a: &Point3<f64>, b: &Point3<f64>, radius: f64) -> Capsule {
    let f = |p: &Point3<f64>| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32);
    Capsule::new(f(a), f(b), radius as f32)
}

impl GunBody {
    /// The same body with every length multiplied by `factor` (e.g. 1 / scale for a part in
    /// normalised units).
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            sections: self.sections.map(|(a, b, r)| (a * factor, b * factor, r * factor)),
            approach_m: self.approach_m * factor,
        }
    }

    /// Whether the body of a gun whose nozzle is at `nozzle`, spraying along `spray` (unit),
    /// stays out of the part (its surface `part`): each section as a capsule, stretched back
    /// by the approach, tested exactly against the mesh as the execution's collision check does.
    pub fn is_free(&self, part: &MeshBvh, nozzle: &Point3<f64>, spray: &Vector3<f64>) -> bool {
        let back = -spray;
        self.sections.iter().all(|&(from, to, radius)| {
            let (a, b) = (nozzle + back * from, nozzle + back * (to + self.approach_m));
            !part.intersects(&capsule(&a, &b, radius), &Isometry3::identity()) && !part.contains(&nalgebra::center(&a, &b))
        })
    }

    /// Whether the body ([`Self::is_free`]) stays out of the part and, while it sprays, at
    /// least `margin_m` clear of it ([`Self::clearance`]), the part's coordinates being
    /// `scale_m` metres per unit (1 for a part in metres).
    pub fn keeps_margin(&self, part: &MeshBvh, nozzle: &Point3<f64>, spray: &Vector3<f64>, scale_m: f64, margin_m: f64) -> bool {
        self.is_free(part, nozzle, spray) && self.clearance(part, nozzle, spray) * scale_m >= margin_m
    }

    /// The gun body's distance from the part while it sprays (the sections, without the
    /// approach), in the part's units; 0 where a section touches the surface or lies inside.
    pub fn clearance(&self, part: &MeshBvh, nozzle: &Point3<f64>, spray: &Vector3<f64>) -> f64 {
        let back = -spray;
        self.sections
            .iter()
            .map(|&(from, to, radius)| {
                let (a, b) = (nozzle + back * from, nozzle + back * to);
                if part.contains(&nalgebra::center(&a, &b)) {
                    0.0
                } else {
                    part.distance_to(&capsule(&a, &b, radius), &Isometry3::identity())
                }
            })
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::CellGrid;

    /// A gun above a unit cube's top face spraying straight down: its nearest section, the
    /// gun's 50 mm capsule starting at the nozzle, is the nozzle's height above the face less
    /// its radius away; the body is free, and sunk into the cube it is not.
    #[test]
    fn clearance_above_a_cube_is_the_height_less_the_radius() {
        let cube = CellGrid::from_boxes(&[(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 1.0, 1.0))], &[]).to_mesh(1.0);
        let bvh = MeshBvh::new(&cube);
        let body = GunBody::default();
        let down = -Vector3::z();
        let nozzle = Point3::new(0.5, 0.5, 1.25);
        let c = body.clearance(&bvh, &nozzle, &down);
        assert!((c - 0.20).abs() < 1e-5, "clearance {c}");
        assert!(body.is_free(&bvh, &nozzle, &down));
        let sunk = Point3::new(0.5, 0.5, 1.02);
        assert_eq!(body.clearance(&bvh, &sunk, &down), 0.0);
        assert!(!body.is_free(&bvh, &sunk, &down));
        // Scaling the body and the distances together scales the clearance.
        let half = body.scaled(0.5);
        let c_half = half.clearance(&bvh, &Point3::new(0.5, 0.5, 1.125), &down);
        assert!((c_half - 0.10).abs() < 1e-5, "clearance {c_half}");
    }
}
