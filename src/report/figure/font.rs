//! Text for covsim's pictures: one embedded typeface (Ubuntu Light, from egui's font crate), so
//! a picture reads the same on every machine, with or without system fonts.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use plotters_backend::text_anchor::{HPos, VPos};

fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        FontRef::try_from_slice(epaint_default_fonts::UBUNTU_LIGHT).expect("the embedded typeface parses")
    })
}

/// The glyphs of `text` set at `size_px`, each with the x of its origin, and the line's width.
fn layout(text: &str, size_px: f64) -> (Vec<(ab_glyph::GlyphId, f32)>, f32) {
    let scaled = font().as_scaled(PxScale::from(size_px as f32));
    let mut glyphs = Vec::with_capacity(text.len());
    let mut x = 0.0f32;
    let mut previous = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = previous {
            x += scaled.kern(p, id);
        }
        glyphs.push((id, x));
        x += scaled.h_advance(id);
        previous = Some(id);
    }
    (glyphs, x)
}

/// Width and height of `text` set at `size_px` (the line height: ascent + descent), pixels.
pub fn text_size(text: &str, size_px: f64) -> (u32, u32) {
    let scaled = font().as_scaled(PxScale::from(size_px as f32));
    let (_, width) = layout(text, size_px);
    (width.ceil() as u32, (scaled.ascent() - scaled.descent()).ceil() as u32)
}

/// Where the top-left corner of `text`'s line box goes relative to its anchor point, when the
/// anchor is at (`h`, `v`) of the box, pixels.
pub fn anchor_offset(text: &str, size_px: f64, h: HPos, v: VPos) -> (i32, i32) {
    let (w, ht) = text_size(text, size_px);
    let (w, ht) = (w as i32, ht as i32);
    let dx = match h {
        HPos::Left => 0,
        HPos::Center => -w / 2,
        HPos::Right => -w,
    };
    let dy = match v {
        VPos::Top => 0,
        VPos::Center => -ht / 2,
        VPos::Bottom => -ht,
    };
    (dx, dy)
}

/// Calls `plot(x, y, coverage)` for every pixel of `text` set at `size_px` with the top-left
/// corner of its line box at the origin; coverage in (0, 1].
pub fn rasterize(text: &str, size_px: f64, mut plot: impl FnMut(i32, i32, f32)) {
    let font = font();
    let scale = PxScale::from(size_px as f32);
    let ascent = font.as_scaled(scale).ascent();
    for (id, x) in layout(text, size_px).0 {
        if let Some(outline) = font.outline_glyph(id.with_scale_and_position(scale, point(x, ascent))) {
            let bounds = outline.px_bounds();
            outline.draw(|gx, gy, coverage| {
                if coverage > 0.0 {
                    plot(bounds.min.x as i32 + gx as i32, bounds.min.y as i32 + gy as i32, coverage.min(1.0));
                }
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_micro_sign_and_digits_have_glyphs() {
        for c in ['µ', '0', '9', '±', 'm'] {
            let mut pixels = 0;
            rasterize(&c.to_string(), 20.0, |_, _, _| pixels += 1);
            assert!(pixels > 5, "{c:?} drew {pixels} pixels");
        }
    }

    #[test]
    fn text_grows_with_its_length_and_size() {
        let (w1, h1) = text_size("12", 14.0);
        let (w2, _) = text_size("1234", 14.0);
        let (w3, h3) = text_size("12", 28.0);
        assert!(w2 > w1 && w3 > w1 && h3 > h1);
        // Every drawn pixel lies inside the measured box (a pixel of antialiasing aside).
        let (w, h) = text_size("Agjµ", 18.0);
        rasterize("Agjµ", 18.0, |x, y, _| assert!(x >= -1 && x <= w as i32 + 1 && y >= -1 && y <= h as i32 + 1));
    }
}
