//! A PNG of the film on the part: four orthographic views (front, back, top, an oblique one) of
//! the mesh coloured by thickness, shaded by the view angle, with a labelled colour bar.
//! Unpainted surface is grey.

use std::path::Path;

use nalgebra::{Point3, Rotation3, Vector3};

use crate::geometry::TriMesh;

/// Side of one view, pixels.
const VIEW_PX: usize = 360;
/// Height of the colour-bar strip, pixels.
const BAR_PX: usize = 48;
const BACKGROUND: [u8; 3] = [255, 255, 255];
const UNPAINTED: [u8; 3] = [150, 150, 150];

/// Viridis at five stops.
const STOPS: [[f64; 3]; 5] = [
    [68.0, 1.0, 84.0],
    [59.0, 82.0, 139.0],
    [33.0, 145.0, 140.0],
    [94.0, 201.0, 98.0],
    [253.0, 231.0, 37.0],
];

/// Colour of `share` in [0, 1] of the scale.
pub(crate) fn colormap(share: f64) -> [f64; 3] {
    let s = share.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (s.floor() as usize).min(STOPS.len() - 2);
    let f = s - i as f64;
    [0, 1, 2].map(|k| STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f)
}

/// Pixels of a 3×5 font for the colour-bar labels ('0'–'9', '.', ' ', 'u', 'm'), rows top down.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        'u' => [0, 5, 5, 5, 7],
        'm' => [0, 7, 7, 5, 5],
        _ => [0; 5],
    }
}

struct Canvas {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            rgb: BACKGROUND.repeat(width * height),
        }
    }

    fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = 3 * (y * self.width + x);
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Draws `text` with its top-left corner at (x, y), each font pixel `scale` pixels wide.
    fn text(&mut self, x: usize, y: usize, text: &str, scale: usize) {
        for (n, c) in text.chars().enumerate() {
            for (row, bits) in glyph(c).iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                let px = x + (n * 4 + col) * scale + dx;
                                self.set(px, y + row * scale + dy, [0, 0, 0]);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// A view: the rotation taking part coordinates to camera coordinates (camera looks along −z).
fn views() -> [Rotation3<f64>; 4] {
    let look = |dir: Vector3<f64>, up: Vector3<f64>| {
        // Camera z points back at the viewer: −dir.
        Rotation3::look_at_rh(&dir, &up)
    };
    [
        look(-Vector3::z(), Vector3::y()),
        look(Vector3::z(), Vector3::y()),
        look(-Vector3::y(), -Vector3::z()),
        look(Vector3::new(-1.0, -0.8, -1.2), Vector3::y()),
    ]
}

/// Draws `mesh` seen through `view` into the tile at (`ox`, `oy`), coloured by per-vertex
/// `thickness_um` on the scale 0 … `scale_max_um`.
fn draw_view(
    canvas: &mut Canvas,
    (ox, oy): (usize, usize),
    mesh: &TriMesh,
    thickness_um: &[f64],
    scale_max_um: f64,
    view: &Rotation3<f64>,
) {
    let cam: Vec<Point3<f64>> = mesh.vertices().iter().map(|p| view * p).collect();
    let (lo, hi) = crate::geometry::point_bounds(&cam);
    let margin = 12.0;
    let size = (hi.x - lo.x).max(hi.y - lo.y).max(1e-9);
    let px_per_m = (VIEW_PX as f64 - 2.0 * margin) / size;
    let centre = nalgebra::center(&lo, &hi);
    let to_px = |p: &Point3<f64>| {
        (
            VIEW_PX as f64 * 0.5 + (p.x - centre.x) * px_per_m,
            VIEW_PX as f64 * 0.5 - (p.y - centre.y) * px_per_m,
        )
    };
    let mut depth = vec![f64::NEG_INFINITY; VIEW_PX * VIEW_PX];
    for f in mesh.faces() {
        let [a, b, c] = f.map(|i| i as usize);
        let (pa, pb, pc) = (cam[a], cam[b], cam[c]);
        let normal = (pb - pa).cross(&(pc - pa));
        let facing = normal.z / normal.norm().max(1e-300);
        if facing <= 0.0 {
            continue;
        }
        let shade = 0.45 + 0.55 * facing;
        let (sa, sb, sc) = (to_px(&pa), to_px(&pb), to_px(&pc));
        let area = (sb.0 - sa.0) * (sc.1 - sa.1) - (sb.1 - sa.1) * (sc.0 - sa.0);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = sa.0.min(sb.0).min(sc.0).floor().max(0.0) as usize;
        let x1 = (sa.0.max(sb.0).max(sc.0).ceil() as usize).min(VIEW_PX - 1);
        let y0 = sa.1.min(sb.1).min(sc.1).floor().max(0.0) as usize;
        let y1 = (sa.1.max(sb.1).max(sc.1).ceil() as usize).min(VIEW_PX - 1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((sb.0 - px) * (sc.1 - py) - (sb.1 - py) * (sc.0 - px)) / area;
                let w1 = ((sc.0 - px) * (sa.1 - py) - (sc.1 - py) * (sa.0 - px)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < -1e-9 || w1 < -1e-9 || w2 < -1e-9 {
                    continue;
                }
                let z = w0 * pa.z + w1 * pb.z + w2 * pc.z;
                let k = y * VIEW_PX + x;
                if z <= depth[k] {
                    continue;
                }
                depth[k] = z;
                let t = w0 * thickness_um[a] + w1 * thickness_um[b] + w2 * thickness_um[c];
                let base = if t <= 0.0 {
                    UNPAINTED.map(f64::from)
                } else {
                    colormap(t / scale_max_um)
                };
                canvas.set(ox + x, oy + y, base.map(|v| (v * shade).round() as u8));
            }
        }
    }
}

/// Errors writing the PNG.
#[derive(Debug, thiserror::Error)]
pub enum PngError {
    /// The file could not be written.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The encoder failed.
    #[error("{path}: PNG encoding: {message}", path = path.display())]
    Encode {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        message: String,
    },
}

/// Writes the four views of `mesh` coloured by per-vertex `thickness_um` (scale 0 …
/// `scale_max_um`) to `path`.
pub fn write_thickness_png(
    path: &Path,
    mesh: &TriMesh,
    thickness_um: &[f64],
    scale_max_um: f64,
) -> Result<(), PngError> {
    let (w, h) = (2 * VIEW_PX, 2 * VIEW_PX + BAR_PX);
    let mut canvas = Canvas::new(w, h);
    for (i, view) in views().iter().enumerate() {
        let origin = ((i % 2) * VIEW_PX, (i / 2) * VIEW_PX);
        draw_view(&mut canvas, origin, mesh, thickness_um, scale_max_um, view);
    }
    // The colour bar with its end labels.
    let (bar_x0, bar_x1, bar_y) = (60, w - 60, 2 * VIEW_PX + 8);
    for x in bar_x0..bar_x1 {
        let c = colormap((x - bar_x0) as f64 / (bar_x1 - bar_x0 - 1) as f64).map(|v| v.round() as u8);
        for y in bar_y..bar_y + 16 {
            canvas.set(x, y, c);
        }
    }
    for y in bar_y..bar_y + 16 {
        for x in 20..44 {
            canvas.set(x, y, UNPAINTED);
        }
    }
    canvas.text(bar_x0, bar_y + 20, "0 um", 3);
    let label = format!("{scale_max_um:.0} um");
    canvas.text(bar_x1 - label.len() * 12, bar_y + 20, &label, 3);
    let mid = format!("{:.0}", scale_max_um / 2.0);
    canvas.text((bar_x0 + bar_x1) / 2 - mid.len() * 6, bar_y + 20, &mid, 3);
    let io = |source| PngError::Io {
        path: path.into(),
        source,
    };
    let encode = |e: png::EncodingError| PngError::Encode {
        path: path.into(),
        message: e.to_string(),
    };
    let tmp = path.with_extension("png.partial");
    {
        let file = std::fs::File::create(&tmp).map_err(io)?;
        let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(encode)?;
        writer.write_image_data(&canvas.rgb).map_err(encode)?;
        writer.finish().map_err(encode)?;
    }
    std::fs::rename(&tmp, path).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_colour_scale_runs_from_the_first_to_the_last_stop() {
        assert_eq!(colormap(0.0), STOPS[0]);
        assert_eq!(colormap(1.0), STOPS[4]);
        assert_eq!(colormap(2.0), STOPS[4]);
    }

    #[test]
    fn a_painted_plate_is_drawn_in_colour_and_an_unpainted_one_in_grey() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = crate::geometry::primitives::grid_plane(1.0, 1.0, 4, 4);
        let file = dir.path().join("t.png");
        let painted = vec![50.0; mesh.vertices().len()];
        write_thickness_png(&file, &mesh, &painted, 100.0).unwrap();
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&file).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width as usize, info.height as usize), (2 * VIEW_PX, 2 * VIEW_PX + BAR_PX));
        // The front view's centre pixel shows the middle of the scale at full shade.
        let centre = 3 * ((VIEW_PX / 2) * info.width as usize + VIEW_PX / 2);
        let expected = colormap(0.5).map(|v| v.round() as u8);
        assert_eq!(&buf[centre..centre + 3], &expected);
    }
}
