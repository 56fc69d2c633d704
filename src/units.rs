//! Length units at file boundaries. Inside covsim every length is in metres; files say otherwise
//! (PaintNet meshes and trajectories are in millimetres) and are converted when read or written.

use serde::{Deserialize, Serialize};

/// The unit a file stores its lengths in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum LengthUnit {
    /// Metres.
    #[value(name = "m")]
    #[serde(rename = "m", alias = "metre")]
    Metre,
    /// Millimetres.
    #[value(name = "mm")]
    #[serde(rename = "mm", alias = "millimetre")]
    Millimetre,
}

impl LengthUnit {
    /// The unit's symbol, as flags and scene files spell it.
    pub fn symbol(self) -> &'static str {
        match self {
            LengthUnit::Metre => "m",
            LengthUnit::Millimetre => "mm",
        }
    }

    /// Metres per file unit: multiply a file value by this to get metres.
    pub fn metres_per_unit(self) -> f64 {
        match self {
            LengthUnit::Metre => 1.0,
            LengthUnit::Millimetre => 1e-3,
        }
    }
}
