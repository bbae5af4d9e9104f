//! What every figure rigcal draws with plotters shares: the bundled font, the drawing error as text, and the
//! PNG encoding of a bitmap-backend buffer (`rigcal stress` plots, `rigcal verify` pictures).

use std::sync::OnceLock;

use image::RgbImage;
use plotters::style::FontStyle;
use thiserror::Error;

/// The font every figure's text is set in (DejaVu Sans, Bitstream Vera licence: assets/fonts/).
pub const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
/// The family the font is registered under; an SVG names it, and a browser sets it in its own sans-serif.
pub const FONT_FAMILY: &str = "sans-serif";

#[derive(Debug, Error)]
pub enum PlotError {
    #[error("the bundled font assets/fonts/DejaVuSans.ttf does not parse")]
    Font,
    #[error("plot: {0}")]
    Draw(String),
    #[error("PNG encoding: {0}")]
    Png(#[from] image::ImageError),
}

/// Registers [`FONT`] with plotters (once per process): the bitmap backend draws no text without it.
pub fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// A plotters drawing error as a [`PlotError`].
pub fn draw_error<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

/// `img` as PNG bytes, compressed hard (`best`: committed or embedded figures) or fast.
pub fn png_bytes(img: &RgbImage, best: bool) -> Result<Vec<u8>, PlotError> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut png = Vec::new();
    let encoder = PngEncoder::new_with_quality(
        &mut png,
        if best {
            CompressionType::Best
        } else {
            CompressionType::Default
        },
        FilterType::Adaptive,
    );
    img.write_with_encoder(encoder)?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_font_registers_and_a_png_decodes_to_its_image() {
        register_font().unwrap();
        let mut img = RgbImage::new(3, 2);
        img.put_pixel(2, 1, image::Rgb([10, 200, 30]));
        let back = image::load_from_memory(&png_bytes(&img, false).unwrap())
            .unwrap()
            .to_rgb8();
        assert_eq!(back, img);
    }
}
