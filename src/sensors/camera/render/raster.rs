//! The render target as a camera: pinhole intrinsics ([`crate::pinhole::Intrinsics`], distortion not applied:
//! a distorted camera is rendered through an undistorted raster and resampled, see
//! [`super::super::distortion`]) plus the image size, and the clip-space coefficients the shaders use.

use crate::pinhole::Intrinsics;
use crate::scenario::CameraModel;

/// An undistorted pinhole raster of `width × height` pixels.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RasterCamera {
    /// Focal lengths and principal point in pixels of this raster; `distortion` is ignored.
    pub intrinsics: Intrinsics,
    pub width: u32,
    pub height: u32,
}

impl RasterCamera {
    /// The raster of `model` (its distortion, if any, is not applied).
    pub fn of(model: &CameraModel) -> Self {
        Self {
            intrinsics: Intrinsics::from_model(model),
            width: model.width_px,
            height: model.height_px,
        }
    }
}

/// Projection coefficients `(sx, sy, ox, oy)` of the scene shader for a `size` target (`ndc = s · xy/z + o`),
/// for a sample at `offset` pixels from the pixel centre.
pub(super) fn projection_coefficients(
    k: &Intrinsics,
    size: [u32; 2],
    offset: [f64; 2],
) -> [f32; 4] {
    let (w, h) = (size[0] as f64, size[1] as f64);
    [
        (2.0 * k.fx / w) as f32,
        (-2.0 * k.fy / h) as f32,
        (2.0 * (k.cx - offset[0] + 0.5) / w - 1.0) as f32,
        (1.0 - 2.0 * (k.cy - offset[1] + 0.5) / h) as f32,
    ]
}

/// Clip-space x and y of the coverage raster as linear forms of the optical-frame point: the image raster
/// point `r = (u + ½, v + ½)` goes to `a · r + b` texels of a `size` target.
pub(super) fn coverage_clip(
    k: &Intrinsics,
    a: [[f64; 2]; 2],
    b: [f64; 2],
    size: [f64; 2],
) -> ([f32; 4], [f32; 4]) {
    // r = (fx·x/z + cx + ½, fy·y/z + cy + ½); X = a·r + b; ndc = (2X/W − 1, 1 − 2Y/H); clip = ndc·z.
    let (cu, cv) = (k.cx + 0.5, k.cy + 0.5);
    let row = |i: usize| {
        [
            a[i][0] * k.fx,
            a[i][1] * k.fy,
            a[i][0] * cu + a[i][1] * cv + b[i],
        ]
    };
    let (rx, ry) = (row(0), row(1));
    let sx = 2.0 / size[0];
    let sy = 2.0 / size[1];
    (
        [
            (sx * rx[0]) as f32,
            (sx * rx[1]) as f32,
            (sx * rx[2] - 1.0) as f32,
            0.0,
        ],
        [
            (-sy * ry[0]) as f32,
            (-sy * ry[1]) as f32,
            (1.0 - sy * ry[2]) as f32,
            0.0,
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_coefficients_put_the_principal_point_at_its_pixel() {
        let m = CameraModel::default();
        let cam = RasterCamera::of(&m);
        let p = projection_coefficients(&cam.intrinsics, [cam.width, cam.height], [0.0, 0.0]);
        // A point on the optical axis: x_ndc = proj.z, which maps to framebuffer x = (ndc+1)/2·W = u0 + 0.5.
        let fb_x = (p[2] as f64 + 1.0) * 0.5 * 720.0;
        let fb_y = (1.0 - p[3] as f64) * 0.5 * 576.0;
        assert!(
            (fb_x - 360.0).abs() < 1e-3 && (fb_y - 288.0).abs() < 1e-3,
            "{fb_x} {fb_y}"
        );
    }
}
