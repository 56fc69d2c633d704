//! Trajectory file formats: PaintNet `trajectory.txt` (millimetres, Euler or direction variant),
//! CSV with a header (metres) and NPY (metres). The format follows the extension (`.txt`, `.csv`,
//! `.npy`) unless given.

mod csv;
mod npy;
mod paintnet;

use std::path::{Path, PathBuf};

use super::{Trajectory, TrajectoryError};
use crate::atomic_write::write_atomically;

/// A trajectory file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PathFormat {
    /// PaintNet `trajectory.txt`: `;`-separated, one header row, millimetres.
    #[value(name = "paintnet")]
    PaintNet,
    /// CSV with a header naming the columns `x,y,z[,dx,dy,dz][,stroke][,speed_scale][,flow_scale]`, metres.
    Csv,
    /// NumPy `.npy`, a 2-D float array with 3, 4, 6 or 7 columns (as CSV's, metres).
    Npy,
}

impl PathFormat {
    /// The format a file name's extension implies.
    pub fn from_extension(path: &Path) -> Option<Self> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "txt" => Some(Self::PaintNet),
            "csv" => Some(Self::Csv),
            "npy" => Some(Self::Npy),
            _ => None,
        }
    }
}

/// Which orientation columns a PaintNet file carries.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum PaintNetVariant {
    /// `X;Y;Z;A;B;C;strokeId`: Euler angles in degrees (see [`crate::trajectory::euler`]).
    #[default]
    Euler,
    /// `X;Y;Z;W1;W2;W3;strokeId`: the spray direction vector.
    Direction,
}

/// Options for writing trajectory files.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PathWriteOptions {
    /// The format; `None` follows the extension.
    pub format: Option<PathFormat>,
    /// The PaintNet variant written.
    pub paintnet_variant: PaintNetVariant,
}

/// An error reading or writing a trajectory file, naming the file (and the line, for text).
#[derive(Debug, thiserror::Error)]
pub enum PathFileError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// Neither a format nor a known extension.
    #[error("{path}: unknown path format (use .txt for PaintNet, .csv or .npy, or name the format)",
            path = path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// The content is not valid in its format.
    #[error("{path}{at}: {message}", path = path.display(),
            at = line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// One-based line, for text formats.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// The poses parsed but are unusable.
    #[error("{path}: {source}", path = path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with the poses.
        source: TrajectoryError,
    },
    /// The format needs spray directions the trajectory does not have.
    #[error("{path}: the PaintNet format needs spray directions, and this path has none",
            path = path.display())]
    MissingDirections {
        /// The file.
        path: PathBuf,
    },
    /// The path carries a speed plan (speed or flow scales) that the format has no column for.
    #[error("{path}: the path carries a speed or flow scale per pose, which only CSV can hold (its `speed_scale` and `flow_scale` columns); write a .csv file",
            path = path.display())]
    ScalesNeedCsv {
        /// The file.
        path: PathBuf,
    },
}

/// A parse error from a format module, before the file is attached.
struct ParseError {
    line: Option<usize>,
    message: String,
}

impl ParseError {
    fn at(line: usize, message: impl Into<String>) -> Self {
        Self {
            line: Some(line),
            message: message.into(),
        }
    }

    fn whole(message: impl Into<String>) -> Self {
        Self {
            line: None,
            message: message.into(),
        }
    }
}

/// What a format module reads: points in metres, optional directions, stroke ids.
struct RawPath {
    points: Vec<nalgebra::Point3<f64>>,
    directions: Option<Vec<nalgebra::Vector3<f64>>>,
    strokes: Vec<u32>,
    /// CSV's optional `speed_scale` column.
    speed_scales: Option<Vec<f64>>,
    /// CSV's optional `flow_scale` column.
    flow_scales: Option<Vec<f64>>,
}

/// Parses a stroke id that may be written as a float (`3` or `3.0`).
fn parse_stroke(field: &str) -> Result<u32, String> {
    let v: f64 = field
        .trim()
        .parse()
        .map_err(|_| format!("stroke id '{field}' is not a number"))?;
    if v.fract() != 0.0 || !(0.0..=f64::from(u32::MAX)).contains(&v) {
        return Err(format!("stroke id '{field}' is not a non-negative integer"));
    }
    Ok(v as u32)
}

/// Reads a trajectory; `format` `None` follows the extension.
pub fn read_path(path: &Path, format: Option<PathFormat>) -> Result<Trajectory, PathFileError> {
    let format = format
        .or_else(|| PathFormat::from_extension(path))
        .ok_or_else(|| PathFileError::UnknownFormat { path: path.into() })?;
    let bytes = std::fs::read(path).map_err(|source| PathFileError::Io {
        path: path.into(),
        source,
    })?;
    let parse_error = |e: ParseError| PathFileError::Parse {
        path: path.into(),
        line: e.line,
        message: e.message,
    };
    let raw = match format {
        PathFormat::PaintNet | PathFormat::Csv => {
            let text = std::str::from_utf8(&bytes)
                .map_err(|_| parse_error(ParseError::whole("not UTF-8 text")))?;
            if format == PathFormat::PaintNet {
                paintnet::parse(text)
            } else {
                csv::parse(text)
            }
        }
        PathFormat::Npy => npy::parse(&bytes),
    }
    .map_err(parse_error)?;
    Trajectory::new(raw.points, raw.directions, raw.strokes)
        .and_then(|t| t.with_speed_scales(raw.speed_scales))
        .and_then(|t| t.with_flow_scales(raw.flow_scales))
        .map_err(|source| PathFileError::Invalid {
            path: path.into(),
            source,
        })
}

/// Writes a trajectory atomically.
pub fn write_path(
    trajectory: &Trajectory,
    path: &Path,
    options: &PathWriteOptions,
) -> Result<(), PathFileError> {
    let format = options
        .format
        .or_else(|| PathFormat::from_extension(path))
        .ok_or_else(|| PathFileError::UnknownFormat { path: path.into() })?;
    if format == PathFormat::PaintNet && trajectory.directions().is_none() {
        return Err(PathFileError::MissingDirections { path: path.into() });
    }
    if format != PathFormat::Csv && (trajectory.speed_scales().is_some() || trajectory.flow_scales().is_some()) {
        return Err(PathFileError::ScalesNeedCsv { path: path.into() });
    }
    write_atomically(path, |w| match format {
        PathFormat::PaintNet => paintnet::write(trajectory, options.paintnet_variant, w),
        PathFormat::Csv => csv::write(trajectory, w),
        PathFormat::Npy => npy::write(trajectory, w),
    })
    .map_err(|source| PathFileError::Io {
        path: path.into(),
        source,
    })
}

#[cfg(test)]
mod tests;
