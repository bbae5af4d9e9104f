//! X-corner candidates: saddle points of the smoothed image (`R = I_xy² − I_xx·I_yy > 0`, the negated Hessian
//! determinant), kept when a ring around them crosses the local mean exactly four times in two opposite
//! pairs — the two straight edges of a chessboard corner. The ring also gives both edge directions.

use std::f64::consts::{PI, TAU};

use super::plane::Plane;

/// Smoothing of the saddle response, px (squares down to ~4 px wide on a 45° slanted far board).
pub(super) const SADDLE_SIGMA_PX: f64 = 1.0;
/// Smoothing of the image the ring test samples, px.
pub(super) const RING_SIGMA_PX: f64 = 0.7;
/// Ring radius, px: inside the smallest square, outside the corner's blur.
const RING_RADIUS_PX: f64 = 2.0;
const RING_SAMPLES: usize = 32;
/// How far from π the angle between the two crossings of one edge may be, rad.
const RING_OPPOSITE_TOL_RAD: f64 = 0.45;
/// Smallest white − black contrast (grey levels) a corner may have.
pub(super) const MIN_CONTRAST: f64 = 12.0;
/// A candidate's response must reach this fraction of the strongest one.
const RELATIVE_RESPONSE: f64 = 0.01;
/// Non-maximum suppression radius, px.
const NMS_RADIUS: usize = 2;

/// One X-corner candidate, in full-image pixels.
#[derive(Debug, Clone, Copy)]
pub(super) struct Candidate {
    pub pos: [f64; 2],
    /// Unit directions of the two edges through the corner (each up to sign).
    pub dirs: [[f64; 2]; 2],
    pub response: f64,
}

/// Saddle candidates in `smooth` (the image blurred by [`SADDLE_SIGMA_PX`]), confirmed on `ring_image`
/// (blurred by [`RING_SIGMA_PX`]).
pub(super) fn find(smooth: &Plane, ring_image: &Plane) -> Vec<Candidate> {
    let (w, h) = (smooth.width, smooth.height);
    if w < 8 || h < 8 {
        return Vec::new();
    }
    let plane = smooth;
    let mut response = vec![0.0f32; w * h];
    let mut max_response = 0.0f32;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let p = |dx: isize, dy: isize| {
                smooth.at((x as isize + dx) as usize, (y as isize + dy) as usize)
            };
            let ixx = p(1, 0) - 2.0 * p(0, 0) + p(-1, 0);
            let iyy = p(0, 1) - 2.0 * p(0, 0) + p(0, -1);
            let ixy = 0.25 * (p(1, 1) - p(1, -1) - p(-1, 1) + p(-1, -1));
            let r = ixy * ixy - ixx * iyy;
            response[y * w + x] = r;
            max_response = max_response.max(r);
        }
    }
    // An ideal perpendicular X-corner of contrast C smoothed by σ has R = (C / (π σ²))²; the floor keeps
    // a quarter of that for the weakest contrast accepted.
    let sigma2 = (SADDLE_SIGMA_PX * SADDLE_SIGMA_PX) as f32;
    let floor = 0.25 * (MIN_CONTRAST as f32 / (std::f32::consts::PI * sigma2)).powi(2);
    let threshold = floor.max(RELATIVE_RESPONSE as f32 * max_response);
    let mut out = Vec::new();
    let r = NMS_RADIUS;
    for y in r.max(1)..h - r.max(1) {
        for x in r.max(1)..w - r.max(1) {
            let c = response[y * w + x];
            if c <= threshold {
                continue;
            }
            let mut is_max = true;
            'nms: for yy in y - r..=y + r {
                for xx in x - r..=x + r {
                    let o = response[yy * w + xx];
                    let later = (yy, xx) > (y, x);
                    if (yy, xx) != (y, x) && (o > c || (o == c && later)) {
                        is_max = false;
                        break 'nms;
                    }
                }
            }
            if !is_max {
                continue;
            }
            // Sub-pixel peak of the response (quadratic through the 3 × 3 neighbourhood).
            let q = |dx: isize, dy: isize| {
                response[(y as isize + dy) as usize * w + (x as isize + dx) as usize] as f64
            };
            let gx = 0.5 * (q(1, 0) - q(-1, 0));
            let gy = 0.5 * (q(0, 1) - q(0, -1));
            let hxx = q(1, 0) - 2.0 * q(0, 0) + q(-1, 0);
            let hyy = q(0, 1) - 2.0 * q(0, 0) + q(0, -1);
            let hxy = 0.25 * (q(1, 1) - q(1, -1) - q(-1, 1) + q(-1, -1));
            let det = hxx * hyy - hxy * hxy;
            let (mut ox, mut oy) = (0.0, 0.0);
            if det > 0.0 && hxx < 0.0 {
                ox = -(hyy * gx - hxy * gy) / det;
                oy = -(hxx * gy - hxy * gx) / det;
            }
            let pos = [
                plane.x0 as f64 + x as f64 + ox.clamp(-0.5, 0.5),
                plane.y0 as f64 + y as f64 + oy.clamp(-0.5, 0.5),
            ];
            if let Some(dirs) = ring_edges(ring_image, pos) {
                out.push(Candidate {
                    pos,
                    dirs,
                    response: c as f64,
                });
            }
        }
    }
    out
}

/// The two edge directions of an X-corner at `pos`, or `None` when the ring around it does not cross its
/// mean exactly four times in two opposite pairs with enough contrast.
fn ring_edges(image: &Plane, pos: [f64; 2]) -> Option<[[f64; 2]; 2]> {
    let mut samples = [0.0f64; RING_SAMPLES];
    for (k, s) in samples.iter_mut().enumerate() {
        let a = TAU * k as f64 / RING_SAMPLES as f64;
        *s = image.sample(
            pos[0] + RING_RADIUS_PX * a.cos(),
            pos[1] + RING_RADIUS_PX * a.sin(),
        )?;
    }
    let mean = samples.iter().sum::<f64>() / RING_SAMPLES as f64;
    let (lo, hi) = samples
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), &s| (lo.min(s), hi.max(s)));
    if hi - lo < MIN_CONTRAST {
        return None;
    }
    let mut crossings = Vec::with_capacity(4);
    for k in 0..RING_SAMPLES {
        let (a, b) = (samples[k] - mean, samples[(k + 1) % RING_SAMPLES] - mean);
        if (a < 0.0) != (b < 0.0) {
            if crossings.len() == 4 {
                return None;
            }
            let t = a / (a - b);
            crossings.push(TAU * (k as f64 + t) / RING_SAMPLES as f64);
        }
    }
    if crossings.len() != 4 {
        return None;
    }
    let mut dirs = [[0.0; 2]; 2];
    for (e, dir) in dirs.iter_mut().enumerate() {
        let (t0, t1) = (crossings[e], crossings[e + 2]);
        let gap = t1 - t0 - PI;
        if gap.abs() > RING_OPPOSITE_TOL_RAD {
            return None;
        }
        let angle = t0 + 0.5 * gap;
        *dir = [angle.cos(), angle.sin()];
    }
    Some(dirs)
}
