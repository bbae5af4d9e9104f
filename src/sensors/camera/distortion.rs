//! Brown–Conrady distortion in a raster pipeline: render an undistorted pinhole image `OVERSAMPLE`× finer
//! over the (larger) field the distorted image sees, then resample every output pixel through the
//! distortion map — a box filter over the pixel's area, `RESAMPLE_TAPS` bilinear taps at the lattice
//! offsets. Depth and target id come from the nearest fine pixel to each output pixel centre.

use rayon::prelude::*;

use super::coverage::sample_offsets;
use super::projection::{normalised_from_pixel, undistort};
use super::render::{RasterCamera, Renderer, SceneGeometry};
use super::{CameraError, RenderedFrame};
use crate::geometry::RigidTransform;
use crate::pinhole::Intrinsics;
use crate::scenario::{CameraModel, Lighting};
use crate::scene::Scene;

/// Fine pixels per output pixel along each axis.
pub const OVERSAMPLE: f64 = 2.0;
/// Bilinear taps per output pixel.
pub const RESAMPLE_TAPS: u32 = 16;
/// Border of the fine image beyond the undistorted field, fine pixels.
const MARGIN_PX: f64 = 3.0;
/// Points sampled along each image edge to bound the undistorted field.
const BORDER_SAMPLES: usize = 64;

pub(crate) fn render_distorted(
    renderer: &Renderer,
    scene: &Scene,
    geometry: &SceneGeometry,
    model: &CameraModel,
    lighting: &Lighting,
    optical_from_vehicle: &RigidTransform,
) -> Result<RenderedFrame, CameraError> {
    let (w, h) = (model.width_px as f64, model.height_px as f64);
    // Bound the undistorted field of the whole sensor (edges and a coarse interior grid).
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for i in 0..=BORDER_SAMPLES {
        for j in 0..=BORDER_SAMPLES {
            let u = -0.5 + w * i as f64 / BORDER_SAMPLES as f64;
            let v = -0.5 + h * j as f64 / BORDER_SAMPLES as f64;
            let xn = undistort(model, normalised_from_pixel(model, [u, v]));
            if !xn.is_finite() {
                return Err(CameraError::InvalidModel(format!(
                    "distortion {:?} cannot be inverted at pixel ({u}, {v})",
                    model.distortion
                )));
            }
            xmin = xmin.min(xn.x);
            xmax = xmax.max(xn.x);
            ymin = ymin.min(xn.y);
            ymax = ymax.max(xn.y);
        }
    }
    let fx = model.fx_px() * OVERSAMPLE;
    let fy = model.fy_px() * OVERSAMPLE;
    let fine = RasterCamera {
        intrinsics: Intrinsics {
            fx,
            fy,
            cx: -xmin * fx + MARGIN_PX,
            cy: -ymin * fy + MARGIN_PX,
            distortion: [0.0; 5],
        },
        width: ((xmax - xmin) * fx + 2.0 * MARGIN_PX).ceil() as u32,
        height: ((ymax - ymin) * fy + 2.0 * MARGIN_PX).ceil() as u32,
    };
    let fine_samples = ((model.samples_per_pixel as f64) / (OVERSAMPLE * OVERSAMPLE))
        .ceil()
        .max(1.0) as u32;
    let src = renderer.render_pinhole(
        scene,
        geometry,
        lighting,
        optical_from_vehicle,
        fine,
        fine_samples,
    )?;
    let (fw, fh) = (src.width as usize, src.height as usize);
    let bilinear = |x: f64, y: f64| -> f32 {
        let x = x.clamp(0.0, (fw - 1) as f64);
        let y = y.clamp(0.0, (fh - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(fw - 1), (y0 + 1).min(fh - 1));
        let (ax, ay) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let p = |xx: usize, yy: usize| src.irradiance[yy * fw + xx];
        (p(x0, y0) * (1.0 - ax) + p(x1, y0) * ax) * (1.0 - ay)
            + (p(x0, y1) * (1.0 - ax) + p(x1, y1) * ax) * ay
    };
    let to_fine = |u: f64, v: f64| {
        let xn = undistort(model, normalised_from_pixel(model, [u, v]));
        let k = &fine.intrinsics;
        (k.fx * xn.x + k.cx, k.fy * xn.y + k.cy)
    };
    let taps = sample_offsets(RESAMPLE_TAPS);
    let (ow, oh) = (model.width_px as usize, model.height_px as usize);
    let mut irradiance = vec![0.0f32; ow * oh];
    let mut depth_m = vec![f32::INFINITY; ow * oh];
    let mut target_id = vec![0u32; ow * oh];
    irradiance
        .par_chunks_mut(ow)
        .zip(depth_m.par_chunks_mut(ow))
        .zip(target_id.par_chunks_mut(ow))
        .enumerate()
        .for_each(|(v, ((irr, dep), ids))| {
            for u in 0..ow {
                let mut acc = 0.0f32;
                for t in &taps {
                    let (x, y) = to_fine(u as f64 + t[0], v as f64 + t[1]);
                    acc += bilinear(x, y);
                }
                irr[u] = acc / taps.len() as f32;
                let (x, y) = to_fine(u as f64, v as f64);
                let (xi, yi) = (
                    x.round().clamp(0.0, (fw - 1) as f64) as usize,
                    y.round().clamp(0.0, (fh - 1) as f64) as usize,
                );
                dep[u] = src.depth_m[yi * fw + xi];
                ids[u] = src.target_id[yi * fw + xi];
            }
        });
    Ok(RenderedFrame {
        width: model.width_px,
        height: model.height_px,
        irradiance,
        depth_m,
        target_id,
    })
}
