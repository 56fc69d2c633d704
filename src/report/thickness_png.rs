//! A PNG of the film on the part: four named orthographic views (front, back, top, oblique) of
//! the mesh coloured by thickness, shaded by the view angle; a colour bar in µm with the spec
//! band (target ± tolerance) marked; and a caption line with the film's statistics. Unpainted
//! surface is grey.

use std::path::Path;

use nalgebra::{Point3, Rotation3, Vector3};

use super::figure::{Figure, HPos, INK, PngError, VPos};
use crate::eval::PaintMetrics;
use crate::geometry::TriMesh;
use crate::metrics::execution::FilmSpec;

/// Side of one view, pixels.
const VIEW_PX: usize = 360;
/// Height of a view's name above it, pixels.
const LABEL_PX: usize = 26;
/// Height of the colour bar with its ticks and legend, pixels.
const BAR_PX: usize = 84;
/// Height of the caption line, pixels.
const CAPTION_PX: usize = 30;
const UNPAINTED: [u8; 3] = [150, 150, 150];
/// The views' names, in the order of [`views`].
const VIEW_NAMES: [&str; 4] = ["front", "back", "top", "oblique"];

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
    canvas: &mut Figure,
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
                canvas.set((ox + x) as i64, (oy + y) as i64, base.map(|v| (v * shade).round() as u8));
            }
        }
    }
}

/// The caption of a film: its mean and spread, coverage and in-spec share.
pub fn film_caption(paint: &PaintMetrics, spec: &FilmSpec) -> String {
    let t = &paint.thickness;
    format!(
        "film: mean {:.1} µm, 5–95 % {:.1}–{:.1} µm · ≥ {:.0} µm on {:.1} % of the area · in spec ({:.0} ± {:.0} µm) {:.1} %",
        t.mean_um,
        t.p5_um,
        t.p95_um,
        spec.threshold_um,
        100.0 * paint.coverage.absolute,
        spec.target_um,
        spec.tolerance_um,
        100.0 * paint.coverage.in_spec,
    )
}

/// The colour bar: 0 … 2 × target µm, ticks every quarter, the spec band bracketed above it,
/// the coverage threshold marked, and a grey swatch for unpainted surface.
fn draw_colour_bar(figure: &mut Figure, top: i64, width: i64, spec: &FilmSpec) {
    let scale_max_um = 2.0 * spec.target_um;
    let (x0, x1) = (110i64, width - 40);
    let (y0, y1) = (top + 26, top + 44);
    let x_of = |um: f64| x0 + ((um / scale_max_um).clamp(0.0, 1.0) * (x1 - x0 - 1) as f64).round() as i64;
    for x in x0..x1 {
        let c = colormap((x - x0) as f64 / (x1 - x0 - 1) as f64).map(|v| v.round() as u8);
        figure.fill_rect((x, y0), (x + 1, y1), c);
    }
    figure.fill_rect((20, y0), (44, y1), UNPAINTED);
    figure.text((32, y1 + 4), "none", 13.0, (HPos::Center, VPos::Top), INK);
    for k in 0..=4 {
        let um = scale_max_um * f64::from(k) / 4.0;
        let x = x_of(um);
        figure.fill_rect((x, y1), (x + 1, y1 + 5), INK);
        figure.text((x, y1 + 6), &format!("{um:.0}"), 13.0, (HPos::Center, VPos::Top), INK);
    }
    figure.text((x1 + 6, y0 + 9), "µm", 14.0, (HPos::Left, VPos::Center), INK);
    // The spec band: a bracket above the bar from target − tolerance to target + tolerance.
    let (a, b) = (x_of(spec.target_um - spec.tolerance_um), x_of(spec.target_um + spec.tolerance_um));
    figure.fill_rect((a, y0 - 6), (b + 1, y0 - 4), INK);
    figure.fill_rect((a, y0 - 6), (a + 2, y1), INK);
    figure.fill_rect((b - 1, y0 - 6), (b + 1, y1), INK);
    figure.text(
        ((a + b) / 2, y0 - 8),
        &format!("spec {:.0} ± {:.0} µm", spec.target_um, spec.tolerance_um),
        13.0,
        (HPos::Center, VPos::Bottom),
        INK,
    );
    // The coverage threshold: a dashed white tick through the bar.
    let t = x_of(spec.threshold_um);
    for y in (y0..y1).step_by(4) {
        figure.fill_rect((t, y), (t + 1, y + 2), [255, 255, 255]);
    }
    figure.text((t, y0 - 8), &format!("≥ {:.0}", spec.threshold_um), 13.0, (HPos::Center, VPos::Bottom), INK);
    figure.text((x0, y1 + 24), "dry film thickness", 13.0, (HPos::Left, VPos::Top), INK);
}

/// Draws the four views of `mesh` coloured by per-vertex `thickness_um` (scale 0 … 2 × the
/// spec's target), the colour bar and `caption`.
pub fn draw_thickness(mesh: &TriMesh, thickness_um: &[f64], spec: &FilmSpec, caption: &str) -> Figure {
    let tile = VIEW_PX + LABEL_PX;
    let (w, h) = (2 * VIEW_PX, 2 * tile + BAR_PX + CAPTION_PX);
    let mut figure = Figure::new(w as u32, h as u32);
    let scale_max_um = 2.0 * spec.target_um;
    for (i, (view, name)) in views().iter().zip(VIEW_NAMES).enumerate() {
        let (ox, oy) = ((i % 2) * VIEW_PX, (i / 2) * tile);
        figure.text(((ox + VIEW_PX / 2) as i64, (oy + 4) as i64), name, 17.0, (HPos::Center, VPos::Top), INK);
        draw_view(&mut figure, (ox, oy + LABEL_PX), mesh, thickness_um, scale_max_um, view);
    }
    figure.fill_rect((VIEW_PX as i64, 0), (VIEW_PX as i64 + 1, (2 * tile) as i64), [220, 220, 220]);
    figure.fill_rect((0, tile as i64), (w as i64, tile as i64 + 1), [220, 220, 220]);
    draw_colour_bar(&mut figure, (2 * tile) as i64, w as i64, spec);
    figure.text((w as i64 / 2, (2 * tile + BAR_PX + 4) as i64), caption, 14.0, (HPos::Center, VPos::Top), INK);
    figure
}

/// Writes [`draw_thickness`] to `path`.
pub fn write_thickness_png(
    path: &Path,
    mesh: &TriMesh,
    thickness_um: &[f64],
    spec: &FilmSpec,
    caption: &str,
) -> Result<(), PngError> {
    draw_thickness(mesh, thickness_um, spec, caption).write_png(path)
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
        let spec = FilmSpec::default();
        let painted = vec![spec.target_um; mesh.vertices().len()];
        write_thickness_png(&file, &mesh, &painted, &spec, "caption").unwrap();
        let (w, h, rgb) = crate::report::figure::read_png(&file).unwrap();
        let tile = VIEW_PX + LABEL_PX;
        assert_eq!((w as usize, h as usize), (2 * VIEW_PX, 2 * tile + BAR_PX + CAPTION_PX));
        // The front view's centre pixel shows the middle of the scale (the target) at full shade.
        let centre = 3 * ((LABEL_PX + VIEW_PX / 2) * w as usize + VIEW_PX / 2);
        let expected = colormap(0.5).map(|v| v.round() as u8);
        assert_eq!(&rgb[centre..centre + 3], &expected);
        // An unpainted plate is grey where the painted one was coloured.
        let bare = draw_thickness(&mesh, &vec![0.0; mesh.vertices().len()], &spec, "");
        assert_eq!(bare.pixel((VIEW_PX / 2) as i64, (LABEL_PX + VIEW_PX / 2) as i64), Some(UNPAINTED));
    }

    #[test]
    fn the_names_and_the_caption_are_drawn() {
        let mesh = crate::geometry::primitives::grid_plane(1.0, 1.0, 4, 4);
        let spec = FilmSpec::default();
        let values = vec![40.0; mesh.vertices().len()];
        let dark = |f: &Figure, (x0, y0): (usize, usize), (x1, y1): (usize, usize)| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| f.pixel(x as i64, y as i64).is_some_and(|p| p.iter().all(|&c| c < 100)))
                .count()
        };
        let with = draw_thickness(&mesh, &values, &spec, "film: mean 40 µm");
        let without = draw_thickness(&mesh, &values, &spec, "");
        let (w, h) = (with.size().0 as usize, with.size().1 as usize);
        for i in 0..4 {
            let (ox, oy) = ((i % 2) * VIEW_PX, (i / 2) * (VIEW_PX + LABEL_PX));
            assert!(dark(&with, (ox, oy), (ox + VIEW_PX, oy + LABEL_PX)) > 20, "view {i} unnamed");
        }
        assert!(dark(&with, (0, h - CAPTION_PX), (w, h)) > 50);
        assert_eq!(dark(&without, (0, h - CAPTION_PX), (w, h)), 0);
    }
}
