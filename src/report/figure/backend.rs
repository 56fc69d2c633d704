//! plotters on a [`Figure`]: pixels go to the canvas, text is set in the embedded typeface (so
//! plotters needs no font back end of its own).

use plotters_backend::{BackendColor, BackendCoord, BackendTextStyle, DrawingBackend, DrawingErrorKind};

use super::{Figure, font};

/// A plotters drawing backend over a [`Figure`].
pub struct FigureBackend<'a> {
    figure: &'a mut Figure,
}

impl<'a> FigureBackend<'a> {
    /// Draws on `figure`.
    pub fn new(figure: &'a mut Figure) -> Self {
        Self { figure }
    }
}

fn rgb(colour: BackendColor) -> [u8; 3] {
    [colour.rgb.0, colour.rgb.1, colour.rgb.2]
}

impl DrawingBackend for FigureBackend<'_> {
    type ErrorType = std::convert::Infallible;

    fn get_size(&self) -> (u32, u32) {
        self.figure.size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        Ok(())
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        Ok(())
    }

    fn draw_pixel(&mut self, (x, y): BackendCoord, colour: BackendColor) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.figure.blend(i64::from(x), i64::from(y), rgb(colour), colour.alpha);
        Ok(())
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let colour = style.color();
        if colour.alpha == 0.0 {
            return Ok(());
        }
        let anchor = style.anchor();
        let (dx, dy) = font::anchor_offset(text, style.size(), anchor.h_pos, anchor.v_pos);
        let transform = style.transform();
        font::rasterize(text, style.size(), |x, y, coverage| {
            let (x, y) = transform.transform(x + dx, y + dy);
            self.figure.blend(
                i64::from(pos.0 + x),
                i64::from(pos.1 + y),
                rgb(colour),
                colour.alpha * f64::from(coverage),
            );
        });
        Ok(())
    }

    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        Ok(font::text_size(text, style.size()))
    }
}
