//! PaintNet's orientation convention: Euler angles A, B, C in degrees with
//! R = scipy `Rotation.from_euler('yzx', [B, C, A])` (lower case: extrinsic axes), so
//! R = Rx(A)·Rz(C)·Ry(B), and the spray direction is R·e_x.

use nalgebra::{Rotation3, Unit, Vector3};

/// The spray direction of PaintNet Euler angles (degrees).
pub fn direction_from_euler_deg(a: f64, b: f64, c: f64) -> Unit<Vector3<f64>> {
    let r = Rotation3::from_axis_angle(&Vector3::x_axis(), a.to_radians())
        * Rotation3::from_axis_angle(&Vector3::z_axis(), c.to_radians())
        * Rotation3::from_axis_angle(&Vector3::y_axis(), b.to_radians());
    Unit::new_normalize(r * Vector3::x())
}

/// Euler angles `(A, B, C)` in degrees whose direction is `d`. The roll about the spray axis is
/// free, so A = 0: then R·e_x = (cos B cos C, cos B sin C, −sin B).
pub fn euler_deg_from_direction(d: &Unit<Vector3<f64>>) -> (f64, f64, f64) {
    let b = (-d.z).clamp(-1.0, 1.0).asin();
    let c = d.y.atan2(d.x);
    // Adding 0.0 turns −0.0 into 0.0, so files never show "-0".
    (0.0, b.to_degrees() + 0.0, c.to_degrees() + 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(d: Unit<Vector3<f64>>, x: f64, y: f64, z: f64) -> bool {
        (d.into_inner() - Vector3::new(x, y, z)).norm() < 1e-12
    }

    #[test]
    fn hand_worked_angles() {
        assert!(close(
            direction_from_euler_deg(0.0, 0.0, 0.0),
            1.0,
            0.0,
            0.0
        ));
        // Ry(90°) turns e_x into −e_z.
        assert!(close(
            direction_from_euler_deg(0.0, 90.0, 0.0),
            0.0,
            0.0,
            -1.0
        ));
        // Rz(90°) turns e_x into e_y.
        assert!(close(
            direction_from_euler_deg(0.0, 0.0, 90.0),
            0.0,
            1.0,
            0.0
        ));
        // A roll alone leaves e_x where it is.
        assert!(close(
            direction_from_euler_deg(90.0, 0.0, 0.0),
            1.0,
            0.0,
            0.0
        ));
        // e_x → (Ry) e_x → (Rz 90°) e_y → (Rx 90°) e_z: the order matters.
        assert!(close(
            direction_from_euler_deg(90.0, 0.0, 90.0),
            0.0,
            0.0,
            1.0
        ));
        // B = 90° first gives −e_z, which Rz leaves alone and Rx(90°) turns into e_y.
        assert!(close(
            direction_from_euler_deg(90.0, 90.0, 45.0),
            0.0,
            1.0,
            0.0
        ));
        let h = 0.5f64.sqrt();
        // B = −45°: (cos 45°, 0, sin 45°).
        assert!(close(direction_from_euler_deg(0.0, -45.0, 0.0), h, 0.0, h));
    }

    #[test]
    fn inverse_reproduces_directions() {
        for (a, b, c) in [
            (10.0, 20.0, 30.0),
            (-170.0, 80.0, -100.0),
            (45.0, -60.0, 179.0),
        ] {
            let d = direction_from_euler_deg(a, b, c);
            let (a2, b2, c2) = euler_deg_from_direction(&d);
            assert_eq!(a2, 0.0);
            assert!(
                (direction_from_euler_deg(a2, b2, c2).into_inner() - d.into_inner()).norm() < 1e-12
            );
        }
    }
}
