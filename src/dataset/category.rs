//! The benchmark's part categories (those of PaintNet/MaskPlanner) and their normalisation scales.

use serde::{Deserialize, Serialize};

/// A part category of the PaintNet/MaskPlanner benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Category {
    /// Window frames with mullions and transoms.
    Windows,
    /// Boxes.
    Cuboids,
    /// Open-front cabinets.
    Shelves,
    /// Open-top boxes and tubs.
    Containers,
}

impl Category {
    /// All categories, in the benchmark's order.
    pub const ALL: [Category; 4] = [
        Category::Windows,
        Category::Cuboids,
        Category::Shelves,
        Category::Containers,
    ];

    /// The category scale of the authors' release: the mean over training meshes of the largest
    /// vertex distance from the centroid, in millimetres.
    pub fn scale_mm(self) -> f64 {
        match self {
            Category::Windows => 1014.656,
            Category::Cuboids => 889.656,
            Category::Shelves => 424.205,
            Category::Containers => 884.142,
        }
    }

    /// The category scale in metres.
    pub fn scale_m(self) -> f64 {
        self.scale_mm() * 1e-3
    }

    /// The category a (folder) name stands for, if any.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// Lower-case name, as used in folder names.
    pub fn name(self) -> &'static str {
        match self {
            Category::Windows => "windows",
            Category::Cuboids => "cuboids",
            Category::Shelves => "shelves",
            Category::Containers => "containers",
        }
    }
}
