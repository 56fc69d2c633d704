//! Rigid-body dynamics of the chain from its URDF inertias: inverse dynamics by the recursive
//! Newton–Euler algorithm, τ = M(q)·q̈ + C(q, q̇)·q̇ + g(q). The rapier cell's computed-torque
//! servo uses it (MuJoCo's cell takes M and the bias from MuJoCo).

use nalgebra::{DMatrix, Point3, Vector3};

use super::{JointKind, RobotModel};

impl RobotModel {
    /// The joint torques (N·m; N for prismatic joints) that give accelerations `qdd` at `q`,
    /// `qd` under `gravity` (root frame, m/s²).
    pub fn inverse_dynamics(&self, q: &[f64], qd: &[f64], qdd: &[f64], gravity: &Vector3<f64>) -> Vec<f64> {
        let n = self.dof();
        let frames = self.joint_frames(q);
        let axes: Vec<Vector3<f64>> = frames.iter().zip(&self.joints).map(|(f, j)| f.rotation * j.axis.into_inner()).collect();
        let origins: Vec<Point3<f64>> = frames.iter().map(|f| Point3::from(f.translation.vector)).collect();
        // Forward: angular velocity and acceleration of each body, linear acceleration of its
        // joint's origin; the base accelerates against gravity (so gravity needs no other term).
        let (mut w, mut dw, mut a) = (Vector3::zeros(), Vector3::zeros(), -gravity);
        let mut previous = Point3::origin();
        let mut forces = Vec::with_capacity(n);
        for i in 0..n {
            let r = origins[i] - previous;
            let mut a_i = a + dw.cross(&r) + w.cross(&w.cross(&r));
            let z = axes[i];
            match self.joints[i].kind {
                JointKind::Revolute => {
                    dw += z * qdd[i] + w.cross(&(z * qd[i]));
                    w += z * qd[i];
                }
                JointKind::Prismatic => {
                    a_i += z * qdd[i] + 2.0 * w.cross(&(z * qd[i]));
                }
            }
            let body = &self.inertias[i];
            let c = frames[i] * body.com - origins[i];
            let a_c = a_i + dw.cross(&c) + w.cross(&w.cross(&c));
            let rotation = frames[i].rotation.to_rotation_matrix();
            let inertia = rotation.matrix() * body.inertia_com * rotation.matrix().transpose();
            let force = body.mass_kg * a_c;
            let moment = inertia * dw + w.cross(&(inertia * w));
            forces.push((force, moment, c));
            a = a_i;
            previous = origins[i];
        }
        // Backward: the force and moment (about its joint's origin) each joint transmits.
        let mut tau = vec![0.0; n];
        let (mut f_next, mut n_next) = (Vector3::zeros(), Vector3::zeros());
        for i in (0..n).rev() {
            let (force, moment, c) = forces[i];
            let lever = if i + 1 < n { origins[i + 1] - origins[i] } else { Vector3::zeros() };
            let f = force + f_next;
            let m = moment + c.cross(&force) + n_next + lever.cross(&f_next);
            tau[i] = match self.joints[i].kind {
                JointKind::Revolute => axes[i].dot(&m),
                JointKind::Prismatic => axes[i].dot(&f),
            };
            (f_next, n_next) = (f, m);
        }
        tau
    }

    /// The joint-space mass matrix M(q) (columns: inverse dynamics of unit accelerations at rest
    /// without gravity).
    pub fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64> {
        let n = self.dof();
        let rest = vec![0.0; n];
        let mut m = DMatrix::zeros(n, n);
        for c in 0..n {
            let mut unit = vec![0.0; n];
            unit[c] = 1.0;
            let column = self.inverse_dynamics(q, &rest, &unit, &Vector3::zeros());
            for (r, v) in column.into_iter().enumerate() {
                m[(r, c)] = v;
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::BodyInertia;
    use nalgebra::{Isometry3, Matrix3, Unit};

    fn pendulum(length_m: f64, mass_kg: f64) -> RobotModel {
        RobotModel {
            name: "pendulum".into(),
            root_link: "base".into(),
            tool_link: "tip".into(),
            joints: vec![crate::robot::Joint {
                name: "j".into(),
                kind: JointKind::Revolute,
                origin: Isometry3::identity(),
                axis: Unit::new_normalize(Vector3::y()),
                lower: -3.0,
                upper: 3.0,
                max_velocity: 1.0,
            }],
            tool_offset: Isometry3::translation(length_m, 0.0, 0.0),
            shapes: Vec::new(),
            link_frames: Vec::new(),
            inertias: vec![BodyInertia {
                mass_kg,
                com: Point3::new(length_m, 0.0, 0.0),
                inertia_com: Matrix3::zeros(),
            }],
            unchecked_links: Vec::new(),
            held_joints: Vec::new(),
        }
    }

    /// A point mass on a horizontal arm about y: holding it takes −m·g·l (a positive rotation
    /// about y lowers +x), accelerating it m·l²·q̈, and the centripetal force gives no torque.
    #[test]
    fn a_point_pendulum_needs_the_textbook_torques() {
        let (l, m, g) = (0.8, 3.0, Vector3::new(0.0, 0.0, -9.81));
        let robot = pendulum(l, m);
        let hold = robot.inverse_dynamics(&[0.0], &[0.0], &[0.0], &g)[0];
        assert!((hold + m * 9.81 * l).abs() < 1e-9, "{hold}");
        let accelerate = robot.inverse_dynamics(&[0.0], &[5.0], &[2.0], &Vector3::zeros())[0];
        assert!((accelerate - m * l * l * 2.0).abs() < 1e-9, "{accelerate}");
        // Hanging straight down (q = π/2 turns +x to −z), gravity needs nothing.
        let hanging = robot.inverse_dynamics(&[std::f64::consts::FRAC_PI_2], &[0.0], &[0.0], &g)[0];
        assert!(hanging.abs() < 1e-9, "{hanging}");
    }

    /// On the shipped arm M(q) is symmetric and positive definite, and the torques are linear in
    /// q̈ with M as the slope: τ(q̈) − τ(0) = M·q̈.
    #[test]
    fn the_shipped_arms_mass_matrix_is_symmetric_positive_definite_and_the_slope_of_the_torques() {
        let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/irb6700_205_280.urdf");
        let robot = RobotModel::from_urdf(&urdf, "nozzle").unwrap();
        let q = [0.3, -0.4, 0.5, 0.2, -0.6, 0.1];
        let qd = [0.5, -0.2, 0.3, 0.9, -0.4, 0.7];
        let m = robot.mass_matrix(&q);
        assert!((&m - m.transpose()).amax() < 1e-9 * m.amax());
        assert!(m.clone().cholesky().is_some(), "M is positive definite:\n{m}");
        let g = Vector3::new(0.0, 0.0, -9.81);
        let qdd = [1.0, -2.0, 0.5, 3.0, -1.0, 2.0];
        let base = robot.inverse_dynamics(&q, &qd, &[0.0; 6], &g);
        let with = robot.inverse_dynamics(&q, &qd, &qdd, &g);
        let slope = &m * nalgebra::DVector::from_column_slice(&qdd);
        for i in 0..6 {
            assert!((with[i] - base[i] - slope[i]).abs() < 1e-8 * m.amax(), "joint {i}");
        }
    }
}
