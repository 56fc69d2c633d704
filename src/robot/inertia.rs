//! The mass of the bodies a joint moves: each link's URDF `<inertial>`, with the links fixed to
//! it merged in, expressed in the joint's frame. The dynamics ([`super::dynamics`]) and the
//! rapier cell are built from it.

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};

/// Mass, centre of mass and rotational inertia of a rigid body, in some frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyInertia {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass.
    pub com: Point3<f64>,
    /// Inertia tensor about the centre of mass, axes of the frame, kg·m².
    pub inertia_com: Matrix3<f64>,
}

impl BodyInertia {
    /// No mass.
    pub fn zero() -> Self {
        Self {
            mass_kg: 0.0,
            com: Point3::origin(),
            inertia_com: Matrix3::zeros(),
        }
    }

    /// A link's `<inertial>` placed by `frame` (the link's frame in the carrying frame).
    pub fn of_urdf(inertial: &urdf_rs::Inertial, frame: &Isometry3<f64>) -> Self {
        let i = &inertial.inertia;
        let local = Matrix3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
        let placed = frame * super::urdf_reader::pose_of(&inertial.origin);
        let rotation = placed.rotation.to_rotation_matrix();
        Self {
            mass_kg: inertial.mass.value,
            com: Point3::from(placed.translation.vector),
            inertia_com: rotation.matrix() * local * rotation.matrix().transpose(),
        }
    }

    /// The two bodies as one (parallel-axis theorem).
    pub fn merged(&self, other: &Self) -> Self {
        let mass = self.mass_kg + other.mass_kg;
        if mass <= 0.0 {
            return Self::zero();
        }
        let com = Point3::from((self.com.coords * self.mass_kg + other.com.coords * other.mass_kg) / mass);
        let shifted = |b: &Self| {
            let d: Vector3<f64> = b.com - com;
            b.inertia_com + b.mass_kg * (Matrix3::identity() * d.norm_squared() - d * d.transpose())
        };
        Self {
            mass_kg: mass,
            com,
            inertia_com: shifted(self) + shifted(other),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_point_masses_merge_at_their_centre_with_the_dumbbell_inertia() {
        let point = |x: f64| BodyInertia {
            mass_kg: 2.0,
            com: Point3::new(x, 0.0, 0.0),
            inertia_com: Matrix3::zeros(),
        };
        let m = point(-1.0).merged(&point(1.0));
        assert_eq!(m.mass_kg, 4.0);
        assert!(m.com.coords.norm() < 1e-15);
        // About y and z: 2 × 2 kg × (1 m)²; about x (the dumbbell's axis): none.
        let expected = Matrix3::from_diagonal(&Vector3::new(0.0, 4.0, 4.0));
        assert!((m.inertia_com - expected).norm() < 1e-12, "{}", m.inertia_com);
    }
}
