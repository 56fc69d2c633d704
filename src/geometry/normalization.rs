//! Normalised part space, where the policy works and the paper's metrics are computed: centred on
//! the mesh-vertex mean and divided by a scale (a category's, one given, or the part's own).

use nalgebra::Point3;
use serde::Serialize;

use super::TriMesh;
use crate::dataset::Category;

/// Where the normalisation scale comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScaleSource {
    /// A category's scale (the authors' setting).
    Category(Category),
    /// A scale given in metres.
    Given {
        /// The scale, metres.
        scale_m: f64,
    },
    /// The part's own: the largest distance of a vertex from the vertex mean.
    PartRadius,
}

/// The map from the part frame (metres) to normalised space, kept so that results map back.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Normalization {
    /// The vertex mean of the part, part frame, metres.
    pub center_m: [f64; 3],
    /// Metres per normalised unit.
    pub scale_m: f64,
}

impl Normalization {
    /// The normalisation of `mesh` with a scale from `source`.
    ///
    /// A given scale must be positive and finite; the CLI checks user input before it gets here.
    pub fn of_mesh(mesh: &TriMesh, source: ScaleSource) -> Self {
        let c = mesh.vertex_mean();
        let scale_m = match source {
            ScaleSource::Category(cat) => cat.scale_m(),
            ScaleSource::Given { scale_m } => scale_m,
            ScaleSource::PartRadius => mesh
                .vertices()
                .iter()
                .map(|v| (v - c).norm())
                .fold(0.0, f64::max),
        };
        Self {
            center_m: c.coords.into(),
            scale_m,
        }
    }

    /// A warning when `mesh` is more than 10× larger or smaller than `category`'s parts (its
    /// largest vertex distance from the vertex mean against the category scale): usually a
    /// mesh in millimetres read as metres, or the reverse.
    pub fn scale_warning(mesh: &TriMesh, category: Category) -> Option<String> {
        let own = Self::of_mesh(mesh, ScaleSource::PartRadius).scale_m;
        let ratio = own / category.scale_m();
        (!(0.1..=10.0).contains(&ratio)).then(|| {
            format!(
                "the part is {ratio:.3}× the size of {} parts ({:.3} m from its centre to its farthest vertex, against {:.3} m): is its unit right?",
                category.name(),
                own,
                category.scale_m()
            )
        })
    }

    /// A part-frame point (metres) in normalised space.
    pub fn to_normalized(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from((p - Point3::from(self.center_m)) / self.scale_m)
    }

    /// A normalised point back in the part frame (metres).
    pub fn to_part_frame(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.center_m) + p.coords * self.scale_m
    }

    /// The mesh in normalised space.
    pub fn normalize_mesh(&self, mesh: &TriMesh) -> TriMesh {
        mesh.map_vertices(|p| self.to_normalized(p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_off_its_category_scale_by_more_than_10x_is_warned_about() {
        let panel = crate::geometry::primitives::grid_plane(1.6, 1.2, 1, 1); // 1 m corner distance
        assert!(Normalization::scale_warning(&panel, Category::Windows).is_none());
        let in_mm_read_as_m = panel.map_vertices(|p| Point3::from(p.coords * 1000.0));
        let w = Normalization::scale_warning(&in_mm_read_as_m, Category::Windows).unwrap();
        assert!(w.contains("985.") && w.contains("windows"), "{w}");
        assert!(Normalization::scale_warning(&panel.map_vertices(|p| Point3::from(p.coords * 1e-3)), Category::Windows).is_some());
    }
    use crate::geometry::primitives::grid_plane;

    #[test]
    fn round_trip_and_part_radius() {
        let plane =
            grid_plane(6.0, 8.0, 1, 1).map_vertices(|p| p + nalgebra::Vector3::new(1.0, 2.0, 3.0));
        let n = Normalization::of_mesh(&plane, ScaleSource::PartRadius);
        assert_eq!(n.center_m, [1.0, 2.0, 3.0]);
        assert!(
            (n.scale_m - 5.0).abs() < 1e-12,
            "half-diagonal of a 6×8 rectangle"
        );
        let p = Point3::new(4.0, -1.0, 3.0);
        assert!((n.to_part_frame(&n.to_normalized(&p)) - p).norm() < 1e-12);
        let m = n.normalize_mesh(&plane);
        let far = m
            .vertices()
            .iter()
            .map(|v| v.coords.norm())
            .fold(0.0, f64::max);
        assert!((far - 1.0).abs() < 1e-12);
        let c = Normalization::of_mesh(&plane, ScaleSource::Category(Category::Shelves));
        assert_eq!(c.scale_m, 0.424205);
    }
}
