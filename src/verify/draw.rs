//! Minimal raster drawing for the verifier's pictures (dots, lines, frames) on RGB images.

use image::{Rgb, RgbImage};

pub fn blend(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3], alpha: f32) {
    if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
        return;
    }
    let p = img.get_pixel_mut(x as u32, y as u32);
    for (ch, target) in p.0.iter_mut().zip(c) {
        *ch = (*ch as f32 * (1.0 - alpha) + target as f32 * alpha).round() as u8;
    }
}

/// A filled disc of radius `r` pixels centred at (x, y) (pixel-centre coordinates).
pub fn disc(img: &mut RgbImage, x: f64, y: f64, r: f64, c: [u8; 3]) {
    let (x0, x1) = ((x - r).floor() as i64, (x + r).ceil() as i64);
    let (y0, y1) = ((y - r).floor() as i64, (y + r).ceil() as i64);
    for yy in y0..=y1 {
        for xx in x0..=x1 {
            let d = ((xx as f64 - x).powi(2) + (yy as f64 - y).powi(2)).sqrt();
            let a = (r + 0.5 - d).clamp(0.0, 1.0) as f32;
            if a > 0.0 {
                blend(img, xx, yy, c, a);
            }
        }
    }
}

/// An anti-aliased line of width ≈ 1 px.
pub fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
    let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
    let steps = (len * 2.0).ceil().max(1.0) as usize;
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
        let (fx, fy) = (x.floor(), y.floor());
        let (ax, ay) = ((x - fx) as f32, (y - fy) as f32);
        for (dx, dy, w) in [
            (0, 0, (1.0 - ax) * (1.0 - ay)),
            (1, 0, ax * (1.0 - ay)),
            (0, 1, (1.0 - ax) * ay),
            (1, 1, ax * ay),
        ] {
            blend(img, fx as i64 + dx, fy as i64 + dy, c, w.min(1.0));
        }
    }
}

/// A small cross marking a point.
pub fn cross(img: &mut RgbImage, x: f64, y: f64, r: f64, c: [u8; 3]) {
    line(img, (x - r, y), (x + r, y), c);
    line(img, (x, y - r), (x, y + r), c);
}

pub fn fill(img: &mut RgbImage, c: [u8; 3]) {
    for p in img.pixels_mut() {
        *p = Rgb(c);
    }
}

/// A colour ramp from blue (t = 0) through green to red (t = 1).
pub fn ramp(t: f64) -> [u8; 3] {
    // Jet, trimmed so that both ends are saturated: t = 0 pure blue, t = 1 pure red.
    let t = 0.125 + 0.75 * t.clamp(0.0, 1.0);
    let r = (255.0 * (1.5 - (4.0 * t - 3.0).abs()).clamp(0.0, 1.0)) as u8;
    let g = (255.0 * (1.5 - (4.0 * t - 2.0).abs()).clamp(0.0, 1.0)) as u8;
    let b = (255.0 * (1.5 - (4.0 * t - 1.0).abs()).clamp(0.0, 1.0)) as u8;
    [r, g, b]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disc_and_line_touch_the_expected_pixels() {
        let mut img = RgbImage::new(20, 20);
        disc(&mut img, 10.0, 10.0, 2.0, [255, 0, 0]);
        assert_eq!(img.get_pixel(10, 10).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0]);
        line(&mut img, (0.0, 19.0), (19.0, 19.0), [0, 255, 0]);
        assert!(img.get_pixel(5, 19).0[1] > 200);
        // Off-image drawing is clipped, not a panic.
        disc(&mut img, -5.0, 30.0, 3.0, [1, 1, 1]);
        assert_eq!(ramp(0.0)[2], 255);
        assert_eq!(ramp(1.0)[0], 255);
    }
}
