//! The turntable's plate as an obstacle: a disc under the part, centred on the turning axis.
//! It is round, so it looks the same at every angle; the part turns on it.

use nalgebra::Point3;

use crate::geometry::TriMesh;

/// Sides of the polygon that stands for the disc.
const SIDES: usize = 32;

/// A closed, outward-oriented prism of `SIDES` sides approximating a disc of `radius_m`
/// around the vertical through `centre` (world frame, z up), from `top_z - thickness_m` to
/// `top_z`. The polygon circumscribes the circle, so the disc lies wholly inside it.
pub fn table_mesh(centre: &Point3<f64>, top_z: f64, radius_m: f64, thickness_m: f64) -> TriMesh {
    let r = radius_m / (std::f64::consts::PI / SIDES as f64).cos();
    let ring = |z: f64| {
        (0..SIDES).map(move |k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / SIDES as f64;
            Point3::new(centre.x + r * a.cos(), centre.y + r * a.sin(), z)
        })
    };
    let bottom_z = top_z - thickness_m;
    let mut vertices: Vec<Point3<f64>> = ring(bottom_z).chain(ring(top_z)).collect();
    vertices.push(Point3::new(centre.x, centre.y, bottom_z));
    vertices.push(Point3::new(centre.x, centre.y, top_z));
    let n = SIDES as u32;
    let (low, high) = (2 * n, 2 * n + 1);
    let mut faces = Vec::with_capacity(4 * SIDES);
    for k in 0..n {
        let next = (k + 1) % n;
        // Side quad (counter-clockwise seen from outside), bottom (seen from below), top.
        faces.push([k, next, n + next]);
        faces.push([k, n + next, n + k]);
        faces.push([low, next, k]);
        faces.push([high, n + k, n + next]);
    }
    TriMesh::new(vertices, faces).expect("a prism of positive size is a valid mesh")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plate_is_a_closed_outward_disc_of_its_size() {
        let mesh = table_mesh(&Point3::new(1.0, 2.0, 0.0), 0.5, 0.4, 0.05);
        // Outward orientation: positive volume, close to the disc's π r² t (the circumscribed
        // 32-gon is 0.32 % larger).
        let disc = std::f64::consts::PI * 0.4f64.powi(2) * 0.05;
        let v = mesh.signed_volume();
        assert!(v > disc && v < disc * 1.004, "{v} vs {disc}");
        let (lo, hi) = mesh.bounds();
        assert!((hi.z - 0.5).abs() < 1e-12 && (lo.z - 0.45).abs() < 1e-12);
        assert!((hi.x - 1.0 - 0.4 / (std::f64::consts::PI / 32.0).cos()).abs() < 1e-12);
    }
}
