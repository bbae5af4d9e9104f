//! Step 3's chessboard detector: finds a board of known inner-corner count in an 8-bit grey image and
//! locates every inner corner to a few hundredths of a pixel.
//!
//! Pipeline:
//! 1. [`candidates`]: saddle points of the smoothed image (negated Hessian determinant), each confirmed by a
//!    ring that crosses its mean four times in two opposite pairs — the corner's two edges.
//! 2. [`grid`]: a lattice grown from a seed along the corners' edge directions with perspective
//!    extrapolation; accepted when it holds exactly one full `cols × rows` window whose squares alternate.
//! 3. [`refine`]: per corner, a Levenberg–Marquardt fit of a two-line, Gaussian-blurred, pixel-integrated
//!    corner model to a window inside half the distance to the nearest neighbour.
//!
//! Conventions: pixels u right, v down, (0, 0) is the centre of the top-left pixel. Corners are returned
//! row-major `[cols × rows]`, the first one top-left *as seen in the image*, rows going down. A board with
//! an even number of squares along both sides (the 7 × 5-inner-corner board: 8 × 6 squares) is symmetric
//! under a 180° turn, so which physical corner is first cannot be known from the image; the detector picks
//! the reading whose rows run rightwards and columns downwards (see [`grid`]). Callers that need the
//! physical labelling resolve it from geometry (e.g. the board is mounted upright).
//!
//! `Ok(None)` means "no complete board here" (absent, partly outside the image or the region of interest,
//! too small, or occluded) and is not an error.

mod candidates;
mod grid;
mod plane;
mod refine;
#[cfg(test)]
mod synth;
#[cfg(test)]
mod tests;

use crate::stats::median;
use image::GrayImage;
use plane::Plane;

/// Corners closer than this to the image border are not trusted (their refinement window is cut), px.
const BORDER_MARGIN_PX: f64 = 2.0;
/// Extra pixels around the region of interest so that corners on its edge keep their whole window.
const ROI_PADDING_PX: f64 = 8.0;
/// A search window (after clipping to the image) narrower than this cannot hold a board, px.
const MIN_SEARCH_PX: usize = 16;
/// Corners fitted with a free gamma to estimate the image's gamma.
const GAMMA_PROBE_CORNERS: usize = 12;

/// Errors from bad arguments (never from what the image shows).
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum ChessboardError {
    #[error("a chessboard needs at least 2 × 2 inner corners, got {0} × {1}")]
    GridTooSmall(u32, u32),
    #[error("image is {0} × {1} px, too small to search")]
    ImageTooSmall(u32, u32),
    #[error("region-of-interest hint is not finite or has a non-positive size: {0:?}")]
    BadHint(RoiHint),
    #[error("gamma must be finite and positive, got {0}")]
    BadGamma(f64),
}

/// Where the board is expected: its approximate centre pixel and extent. The search covers
/// `centre ± size/2` (clamped to the image) plus [`ROI_PADDING_PX`]; size the hint to include its
/// uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoiHint {
    pub centre_px: [f64; 2],
    /// Width and height of the window, px.
    pub size_px: [f64; 2],
}

/// A detected board.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectedBoard {
    /// `[columns, rows]` of inner corners, as asked.
    pub inner_corners: [u32; 2],
    /// Every inner corner `[u, v]`, row-major `[cols × rows]`: first corner top-left in the image, rows go
    /// down (see the module docs for the 180° ambiguity).
    pub corners_px: Vec<[f64; 2]>,
    /// Per corner: 1-σ position uncertainty from its fit (covariance of the model fit), px.
    pub corner_sigma_px: Vec<f64>,
    /// Per corner: RMS model residual in its window, grey levels.
    pub corner_residual: Vec<f64>,
    /// Median fitted blur σ (PSF and defocus, beyond the pixel aperture), px.
    pub blur_sigma_px: f64,
    /// Median white − black contrast, grey levels.
    pub contrast: f64,
    /// Median distance between neighbouring corners, px.
    pub square_px: f64,
    /// RMS distance of the corners from the best homography of the ideal grid (0 for a perfect pinhole
    /// image; grows with noise, lens distortion or a bent board), px.
    pub homography_rms_px: f64,
    /// Encoding gamma used by the corner model (given, or estimated from the board).
    pub gamma: f64,
    /// The board centre: the image of the grid's centre under that homography, px.
    pub centre_px: [f64; 2],
}

/// Detector settings.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct DetectOptions {
    /// Search only here (faster, and immune to look-alikes elsewhere).
    pub roi: Option<RoiHint>,
    /// The image's encoding gamma (stored = linear^(1/γ)) when known; `None`: estimated from the board.
    pub gamma: Option<f64>,
}

/// Finds the board anywhere in the image (gamma estimated).
pub fn detect(
    image: &GrayImage,
    inner_corners: [u32; 2],
) -> Result<Option<DetectedBoard>, ChessboardError> {
    detect_with(image, inner_corners, &DetectOptions::default())
}

/// Finds the board inside the window given by `hint` (gamma estimated).
pub(crate) fn detect_with_hint(
    image: &GrayImage,
    inner_corners: [u32; 2],
    hint: RoiHint,
) -> Result<Option<DetectedBoard>, ChessboardError> {
    detect_with(
        image,
        inner_corners,
        &DetectOptions {
            roi: Some(hint),
            gamma: None,
        },
    )
}

/// Finds the board with explicit options.
pub(crate) fn detect_with(
    image: &GrayImage,
    inner_corners: [u32; 2],
    options: &DetectOptions,
) -> Result<Option<DetectedBoard>, ChessboardError> {
    let [cols, rows] = inner_corners;
    if cols < 2 || rows < 2 {
        return Err(ChessboardError::GridTooSmall(cols, rows));
    }
    let window = match options.roi {
        None => [0.0, 0.0, image.width() as f64, image.height() as f64],
        Some(hint) => {
            let ok = hint
                .centre_px
                .iter()
                .chain(&hint.size_px)
                .all(|v| v.is_finite())
                && hint.size_px.iter().all(|&s| s > 0.0);
            if !ok {
                return Err(ChessboardError::BadHint(hint));
            }
            let half = [0.5 * hint.size_px[0], 0.5 * hint.size_px[1]];
            [
                hint.centre_px[0] - half[0],
                hint.centre_px[1] - half[1],
                hint.centre_px[0] + half[0],
                hint.centre_px[1] + half[1],
            ]
        }
    };
    let exponent = match options.gamma {
        Some(g) if g.is_finite() && g > 0.0 => Some(1.0 / g),
        Some(g) => return Err(ChessboardError::BadGamma(g)),
        None => None,
    };
    if image.width() < 16 || image.height() < 16 {
        return Err(ChessboardError::ImageTooSmall(
            image.width(),
            image.height(),
        ));
    }
    let plane = Plane::from_image(
        image,
        (window[0] - ROI_PADDING_PX).floor() as i64,
        (window[1] - ROI_PADDING_PX).floor() as i64,
        (window[2] + ROI_PADDING_PX).ceil() as i64,
        (window[3] + ROI_PADDING_PX).ceil() as i64,
    );
    let (cols, rows) = (cols as usize, rows as usize);
    if plane.width < MIN_SEARCH_PX || plane.height < MIN_SEARCH_PX {
        return Ok(None);
    }
    let smooth = plane.blurred(candidates::SADDLE_SIGMA_PX);
    let cands = candidates::find(&smooth, &plane.blurred(candidates::RING_SIGMA_PX));
    if cands.len() < cols * rows {
        return Ok(None);
    }
    let Some(initial) = grid::assemble(&cands, cols, rows, &smooth) else {
        return Ok(None);
    };
    let inside = |p: &[f64; 2]| {
        p[0] >= window[0].max(BORDER_MARGIN_PX)
            && p[1] >= window[1].max(BORDER_MARGIN_PX)
            && p[0] <= window[2].min(image.width() as f64 - 1.0 - BORDER_MARGIN_PX)
            && p[1] <= window[3].min(image.height() as f64 - 1.0 - BORDER_MARGIN_PX)
    };
    if !initial.iter().all(inside) {
        return Ok(None);
    }
    let at = |c: usize, r: usize| initial[r * cols + c];
    let setup = |c: usize, r: usize| {
        let p = at(c, r);
        let line = |a: [f64; 2], b: [f64; 2]| {
            let d = [b[0] - a[0], b[1] - a[1]];
            let n = d[0].hypot(d[1]);
            [d[0] / n, d[1] / n]
        };
        let row_dir = line(at(c.saturating_sub(1), r), at((c + 1).min(cols - 1), r));
        let col_dir = line(at(c, r.saturating_sub(1)), at(c, (r + 1).min(rows - 1)));
        let mut spacing = f64::INFINITY;
        for (dc, dr) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
            let (nc, nr) = (c as i64 + dc, r as i64 + dr);
            if nc >= 0 && nr >= 0 && (nc as usize) < cols && (nr as usize) < rows {
                let q = at(nc as usize, nr as usize);
                spacing = spacing.min((q[0] - p[0]).hypot(q[1] - p[1]));
            }
        }
        (p, [row_dir, col_dir], spacing)
    };
    // The encoding exponent is one per camera: estimate it on a spread of corners, then fix it.
    let exponent = match exponent {
        Some(e) => e,
        None => {
            let step = (cols * rows).div_ceil(GAMMA_PROBE_CORNERS).max(1);
            let probes: Vec<f64> = (0..cols * rows)
                .step_by(step)
                .filter_map(|k| {
                    let (p, dirs, spacing) = setup(k % cols, k / cols);
                    refine::refine_corner(&plane, p, dirs, spacing, None).map(|f| f.exponent)
                })
                .collect();
            if probes.is_empty() {
                return Ok(None);
            }
            median(probes)
        }
    };
    let mut fits = Vec::with_capacity(cols * rows);
    for r in 0..rows {
        for c in 0..cols {
            let (p, dirs, spacing) = setup(c, r);
            match refine::refine_corner(&plane, p, dirs, spacing, Some(exponent)) {
                Some(fit) => fits.push(fit),
                None => return Ok(None),
            }
        }
    }
    let corners_px: Vec<[f64; 2]> = fits.iter().map(|f| f.pos).collect();
    let mut spacings = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let p = corners_px[r * cols + c];
            if c + 1 < cols {
                let q = corners_px[r * cols + c + 1];
                spacings.push((q[0] - p[0]).hypot(q[1] - p[1]));
            }
            if r + 1 < rows {
                let q = corners_px[(r + 1) * cols + c];
                spacings.push((q[0] - p[0]).hypot(q[1] - p[1]));
            }
        }
    }
    let (homography_rms_px, centre_px) = grid_homography(&corners_px, cols, rows);
    Ok(Some(DetectedBoard {
        inner_corners,
        corner_sigma_px: fits.iter().map(|f| f.sigma_px).collect(),
        corner_residual: fits.iter().map(|f| f.residual_rms).collect(),
        blur_sigma_px: median(fits.iter().map(|f| f.blur_sigma_px).collect()),
        contrast: median(fits.iter().map(|f| f.contrast).collect()),
        square_px: median(spacings),
        homography_rms_px,
        gamma: 1.0 / exponent,
        centre_px,
        corners_px,
    }))
}

/// Fits `pixel ~ H · (c, r, 1)` to the corners (normalised DLT, least squares with `h₃₃ = 1`) and returns
/// the RMS reprojection distance and the image of the grid centre.
fn grid_homography(corners: &[[f64; 2]], cols: usize, rows: usize) -> (f64, [f64; 2]) {
    let n = corners.len() as f64;
    let mean = corners
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let spread = (corners
        .iter()
        .map(|p| (p[0] - mean[0]).powi(2) + (p[1] - mean[1]).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
        .max(1e-9);
    let (gc, gr) = ((cols as f64 - 1.0) / 2.0, (rows as f64 - 1.0) / 2.0);
    let mut ata = nalgebra::SMatrix::<f64, 8, 8>::zeros();
    let mut atb = nalgebra::SVector::<f64, 8>::zeros();
    let mut rows_of = Vec::with_capacity(corners.len());
    for (k, p) in corners.iter().enumerate() {
        let (x, y) = ((k % cols) as f64 - gc, (k / cols) as f64 - gr);
        let (u, v) = ((p[0] - mean[0]) / spread, (p[1] - mean[1]) / spread);
        let ru = nalgebra::SVector::<f64, 8>::from([x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]);
        let rv = nalgebra::SVector::<f64, 8>::from([0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]);
        ata += ru * ru.transpose() + rv * rv.transpose();
        atb += ru * u + rv * v;
        rows_of.push((x, y));
    }
    let Some(h) = ata.cholesky().map(|c| c.solve(&atb)) else {
        return (f64::NAN, mean);
    };
    let map = |x: f64, y: f64| {
        let w = h[6] * x + h[7] * y + 1.0;
        [
            (h[0] * x + h[1] * y + h[2]) / w * spread + mean[0],
            (h[3] * x + h[4] * y + h[5]) / w * spread + mean[1],
        ]
    };
    let sq: f64 = corners
        .iter()
        .zip(&rows_of)
        .map(|(p, &(x, y))| {
            let q = map(x, y);
            (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)
        })
        .sum();
    ((sq / n).sqrt(), map(0.0, 0.0))
}
