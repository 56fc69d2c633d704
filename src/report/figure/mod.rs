//! covsim's pictures: an RGB canvas ([`Figure`]) that plots draw on through plotters (its
//! [`DrawingBackend`](plotters_backend::DrawingBackend), with text from the embedded typeface),
//! written as PNG; the thickness views, a suite's summary and the validation curve are drawn on
//! it.

mod backend;
pub mod font;

use std::path::Path;

pub use backend::FigureBackend;
pub use plotters_backend::text_anchor::{HPos, VPos};

use crate::atomic_write::write_atomically;

/// Errors writing a picture.
#[derive(Debug, thiserror::Error)]
pub enum PngError {
    /// The file could not be written (or encoded).
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Plotting failed.
    #[error("{path}: drawing: {message}", path = path.display())]
    Draw {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        message: String,
    },
}

/// An RGB picture, white to start with.
#[derive(Debug, Clone)]
pub struct Figure {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

/// Black, for text and axes.
pub const INK: [u8; 3] = [20, 20, 20];

impl Figure {
    /// A white picture of `width` × `height` pixels.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            rgb: vec![255; 3 * width as usize * height as usize],
        }
    }

    /// Width and height, pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The raw RGB bytes, row by row.
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    fn index(&self, x: i64, y: i64) -> Option<usize> {
        (x >= 0 && y >= 0 && x < i64::from(self.width) && y < i64::from(self.height))
            .then(|| 3 * (y as usize * self.width as usize + x as usize))
    }

    /// The colour at (x, y); `None` outside.
    pub fn pixel(&self, x: i64, y: i64) -> Option<[u8; 3]> {
        self.index(x, y).map(|i| [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]])
    }

    /// Sets (x, y) to `colour`; outside the picture nothing happens.
    pub fn set(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        self.blend(x, y, colour, 1.0);
    }

    /// Mixes `colour` into (x, y) with weight `alpha` in [0, 1].
    pub fn blend(&mut self, x: i64, y: i64, colour: [u8; 3], alpha: f64) {
        if let Some(i) = self.index(x, y) {
            let a = alpha.clamp(0.0, 1.0);
            for k in 0..3 {
                let old = f64::from(self.rgb[i + k]);
                self.rgb[i + k] = (old + (f64::from(colour[k]) - old) * a).round() as u8;
            }
        }
    }

    /// Fills the rectangle [x0, x1) × [y0, y1).
    pub fn fill_rect(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), colour: [u8; 3]) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.set(x, y, colour);
            }
        }
    }

    /// Draws `text` at `size_px` with its anchor point (`h`, `v` of its line box) at (x, y).
    pub fn text(&mut self, (x, y): (i64, i64), text: &str, size_px: f64, (h, v): (HPos, VPos), colour: [u8; 3]) {
        let (dx, dy) = font::anchor_offset(text, size_px, h, v);
        let (dx, dy) = (i64::from(dx), i64::from(dy));
        font::rasterize(text, size_px, |px, py, coverage| {
            self.blend(x + dx + i64::from(px), y + dy + i64::from(py), colour, f64::from(coverage));
        });
    }

    /// The plotters backend drawing on this picture.
    pub fn backend(&mut self) -> FigureBackend<'_> {
        FigureBackend::new(self)
    }

    /// Writes the picture to `path` as an 8-bit RGB PNG (whole or not at all).
    pub fn write_png(&self, path: &Path) -> Result<(), PngError> {
        write_atomically(path, |w| {
            let mut encoder = png::Encoder::new(w, self.width, self.height);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
            writer.write_image_data(&self.rgb).map_err(std::io::Error::other)?;
            writer.finish().map_err(std::io::Error::other)
        })
        .map_err(|source| PngError::Io {
            path: path.into(),
            source,
        })
    }
}

/// The error of a plotting call on `path`.
pub fn draw_error(path: &Path, e: impl std::fmt::Display) -> PngError {
    PngError::Draw {
        path: path.into(),
        message: e.to_string(),
    }
}

/// A decoded PNG: (width, height, RGB bytes); for tests of the pictures.
pub fn read_png(path: &Path) -> std::io::Result<(u32, u32, Vec<u8>)> {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path)?));
    let mut reader = decoder.read_info().map_err(std::io::Error::other)?;
    let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let info = reader.next_frame(&mut buf).map_err(std::io::Error::other)?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(std::io::Error::other(format!("{}: not 8-bit RGB", path.display())));
    }
    buf.truncate(info.buffer_size());
    Ok((info.width, info.height, buf))
}

/// Distinct colours in `rgb` (bytes of an RGB picture); a blank picture has one.
pub fn distinct_colours(rgb: &[u8]) -> usize {
    let mut seen: Vec<[u8; 3]> = rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    seen.sort_unstable();
    seen.dedup();
    seen.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_figure_round_trips_through_png() {
        let dir = tempfile::tempdir().unwrap();
        let mut figure = Figure::new(40, 30);
        figure.fill_rect((5, 5), (15, 10), [200, 10, 10]);
        figure.text((20, 15), "µm", 12.0, (HPos::Center, VPos::Center), INK);
        let file = dir.path().join("f.png");
        figure.write_png(&file).unwrap();
        let (w, h, rgb) = read_png(&file).unwrap();
        assert_eq!((w, h), (40, 30));
        assert_eq!(rgb, figure.rgb());
        assert_eq!(figure.pixel(6, 6), Some([200, 10, 10]));
        assert!(distinct_colours(&rgb) > 3, "white, red and antialiased text");
    }

    #[test]
    fn blending_mixes_linearly_and_clips_outside() {
        let mut figure = Figure::new(2, 2);
        figure.blend(0, 0, [55, 55, 55], 0.5);
        assert_eq!(figure.pixel(0, 0), Some([155, 155, 155]));
        figure.set(-1, 5, INK);
        assert_eq!(figure.pixel(-1, 5), None);
    }
}
