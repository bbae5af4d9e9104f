//! A float copy of (part of) a grey image, with the few filters the detector needs.

use image::GrayImage;

/// A row-major `f32` image covering the pixels `x0..x0 + width`, `y0..y0 + height` of a larger image, so
/// that a region of interest is processed in place of the whole frame.
#[derive(Debug, Clone)]
pub(super) struct Plane {
    pub x0: i64,
    pub y0: i64,
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Plane {
    /// The pixels of `image` inside `[x0, x1) × [y0, y1)` (clamped to the image).
    pub fn from_image(image: &GrayImage, x0: i64, y0: i64, x1: i64, y1: i64) -> Self {
        let x0 = x0.clamp(0, image.width() as i64);
        let y0 = y0.clamp(0, image.height() as i64);
        let x1 = x1.clamp(x0, image.width() as i64);
        let y1 = y1.clamp(y0, image.height() as i64);
        let (width, height) = ((x1 - x0) as usize, (y1 - y0) as usize);
        let raw = image.as_raw();
        let stride = image.width() as usize;
        let mut data = Vec::with_capacity(width * height);
        for y in y0..y1 {
            let row = y as usize * stride;
            data.extend(
                raw[row + x0 as usize..row + x1 as usize]
                    .iter()
                    .map(|&p| p as f32),
            );
        }
        Self {
            x0,
            y0,
            width,
            height,
            data,
        }
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Value at the *full-image* pixel `(x, y)`, if it is inside this plane.
    #[inline]
    pub fn get(&self, x: i64, y: i64) -> Option<f32> {
        let (lx, ly) = (x - self.x0, y - self.y0);
        (lx >= 0 && ly >= 0 && (lx as usize) < self.width && (ly as usize) < self.height)
            .then(|| self.data[ly as usize * self.width + lx as usize])
    }

    /// Bilinear sample at full-image coordinates; `None` outside.
    pub fn sample(&self, u: f64, v: f64) -> Option<f64> {
        let (lu, lv) = (u - self.x0 as f64, v - self.y0 as f64);
        if !(lu >= 0.0
            && lv >= 0.0
            && lu <= (self.width - 1) as f64
            && lv <= (self.height - 1) as f64)
        {
            return None;
        }
        let (xi, yi) = (
            (lu.floor() as usize).min(self.width - 2),
            (lv.floor() as usize).min(self.height - 2),
        );
        let (fx, fy) = (lu - xi as f64, lv - yi as f64);
        let p = |x: usize, y: usize| self.at(x, y) as f64;
        Some(
            (1.0 - fy) * ((1.0 - fx) * p(xi, yi) + fx * p(xi + 1, yi))
                + fy * ((1.0 - fx) * p(xi, yi + 1) + fx * p(xi + 1, yi + 1)),
        )
    }

    /// Separable Gaussian blur (clamped borders).
    pub(crate) fn blurred(&self, sigma: f64) -> Self {
        let radius = (3.0 * sigma).ceil() as isize;
        let mut kernel: Vec<f32> = (-radius..=radius)
            .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp() as f32)
            .collect();
        let norm: f32 = kernel.iter().sum();
        kernel.iter_mut().for_each(|k| *k /= norm);
        let (w, h) = (self.width, self.height);
        let r = radius as usize;
        let mut tmp = vec![0.0f32; self.data.len()];
        // Horizontal: each row padded by clamping, then a plain convolution.
        let mut padded = vec![0.0f32; w + 2 * r];
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            for (i, p) in padded.iter_mut().enumerate() {
                *p = row[i.saturating_sub(r).min(w - 1)];
            }
            let dst = &mut tmp[y * w..(y + 1) * w];
            for (x, d) in dst.iter_mut().enumerate() {
                *d = kernel
                    .iter()
                    .zip(&padded[x..x + 2 * r + 1])
                    .map(|(k, p)| k * p)
                    .sum();
            }
        }
        // Vertical: whole rows at a time (vectorises).
        let mut out = vec![0.0f32; self.data.len()];
        for y in 0..h {
            let dst = &mut out[y * w..(y + 1) * w];
            for (k, wk) in kernel.iter().enumerate() {
                let yy = (y + k).saturating_sub(r).min(h - 1);
                let src = &tmp[yy * w..(yy + 1) * w];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += wk * s;
                }
            }
        }
        Self { data: out, ..*self }
    }
}
