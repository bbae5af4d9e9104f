//! Test support: an exact, area-integrated render of a planar chessboard seen by a pinhole camera, with the
//! ground-truth pixel of every inner corner.
//!
//! Self-contained (only `glam`, `image`, `rand*`) so that `benches/corners.rs` can include it with `#[path]`;
//! it is not part of the library's API (`solve` never imports a simulator).
//!
//! Board frame: origin at the board centre, x along the columns (right), y along the rows (down), z into the
//! board (its face normal is −z). Inner corner `(i, j)` sits at
//! `((i − (cols − 1)/2)·s, (j − (rows − 1)/2)·s)`. Square `(a, b)`, `a ∈ 0..=cols`, `b ∈ 0..=rows`, is black
//! when `a + b` is even, so the four outer corner squares are black and a white margin surrounds the grid.
//! Pixels: u right, v down, (0, 0) is the centre of the top-left pixel.

#![allow(dead_code)]

use glam::{DMat3, DVec3};
use image::GrayImage;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// The printed board.
#[derive(Debug, Clone, Copy)]
pub struct SynthBoard {
    /// `[columns, rows]` of inner corners.
    pub inner_corners: [u32; 2],
    pub square_m: f64,
    pub margin_m: f64,
}

impl SynthBoard {
    /// The `paper` preset's board: 7 × 5 inner corners, 0.1 m squares, 5 cm margin.
    pub fn paper() -> Self {
        Self {
            inner_corners: [7, 5],
            square_m: 0.1,
            margin_m: 0.05,
        }
    }

    /// Board-frame position of inner corner `(i, j)`.
    pub(crate) fn corner_in_board(&self, i: u32, j: u32) -> [f64; 2] {
        let s = self.square_m;
        [
            (i as f64 - (self.inner_corners[0] as f64 - 1.0) / 2.0) * s,
            (j as f64 - (self.inner_corners[1] as f64 - 1.0) / 2.0) * s,
        ]
    }
}

/// Pinhole intrinsics in pixels (no distortion).
#[derive(Debug, Clone, Copy)]
pub struct SynthCamera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl SynthCamera {
    /// The `paper` preset's camera: 720 × 576, f = 6.08 mm, pitch 6.667 × 6.25 µm.
    pub fn paper() -> Self {
        Self {
            width: 720,
            height: 576,
            fx: 912.0,
            fy: 972.8,
            cx: 359.5,
            cy: 287.5,
        }
    }
}

/// The board's pose in the camera optical frame (x right, y down, z forward).
#[derive(Debug, Clone, Copy)]
pub struct SynthPose {
    pub camera_from_board_rotation: DMat3,
    pub board_centre_in_camera: DVec3,
}

impl SynthPose {
    /// A board whose centre is `distance_m` ahead, offset by `offset_m` (x right, y down), turned by
    /// `slant_deg` about its vertical axis (the camera's y) and by `roll_deg` about its normal.
    pub fn slanted(distance_m: f64, offset_m: [f64; 2], slant_deg: f64, roll_deg: f64) -> Self {
        Self {
            camera_from_board_rotation: DMat3::from_rotation_y(slant_deg.to_radians())
                * DMat3::from_rotation_z(roll_deg.to_radians()),
            board_centre_in_camera: DVec3::new(offset_m[0], offset_m[1], distance_m),
        }
    }
}

/// Sensor effects applied to the linear irradiance, in this order: PSF blur, photon shot + read noise,
/// gamma, 8-bit quantisation.
#[derive(Debug, Clone, Copy)]
pub struct SynthOptions {
    /// Supersampling of pixels an edge crosses: at least `supersample²` samples ([`fibonacci_lattice`]).
    pub supersample: u32,
    /// Linear reflectances.
    pub black: f64,
    pub white: f64,
    pub background: f64,
    /// Gaussian PSF σ in pixels (0 = none).
    pub blur_sigma_px: f64,
    /// Full-well capacity in electrons at linear value 1.0, and read noise σ in electrons; `None` = no noise.
    pub noise: Option<(f64, f64)>,
    pub seed: u64,
    /// Random grey rectangles in the background (T- and L-junctions, edges, look-alike blobs).
    pub clutter: u32,
    /// Encoding gamma: stored value = linear^(1/gamma) (1 = linear).
    pub gamma: f64,
}

impl SynthOptions {
    /// Noise-free, linear, unblurred: the "perfect 16×16-supersampled 8-bit render".
    pub fn ideal() -> Self {
        Self {
            supersample: 16,
            black: 0.08,
            white: 0.85,
            background: 0.35,
            blur_sigma_px: 0.0,
            noise: None,
            seed: 0,
            clutter: 0,
            gamma: 1.0,
        }
    }

    /// A CCD-like frame: PSF σ 0.5 px, shot noise (10 000 e⁻ full well), 10 e⁻ read noise, gamma 2.2.
    pub fn noisy(seed: u64) -> Self {
        Self {
            blur_sigma_px: 0.5,
            noise: Some((10_000.0, 10.0)),
            seed,
            gamma: 2.2,
            ..Self::ideal()
        }
    }
}

/// A rendered frame and its truth.
pub(crate) struct SynthFrame {
    pub image: GrayImage,
    /// Inner corners row-major (`[cols × rows]`), `[u, v]` pixels.
    pub corners_px: Vec<[f64; 2]>,
    /// Image of the board centre.
    pub centre_px: [f64; 2],
}

/// `pixel_from_board`: the homography taking board-plane `(x, y, 1)` to homogeneous pixels.
pub(crate) fn homography(camera: &SynthCamera, pose: &SynthPose) -> DMat3 {
    let k = DMat3::from_cols(
        DVec3::new(camera.fx, 0.0, 0.0),
        DVec3::new(0.0, camera.fy, 0.0),
        DVec3::new(camera.cx, camera.cy, 1.0),
    );
    let r = pose.camera_from_board_rotation;
    k * DMat3::from_cols(r.x_axis, r.y_axis, pose.board_centre_in_camera)
}

fn apply(h: &DMat3, p: [f64; 2]) -> [f64; 2] {
    let q = *h * DVec3::new(p[0], p[1], 1.0);
    [q.x / q.z, q.y / q.z]
}

/// Region of the board plane a point falls in: an index into a grid of convex cells whose boundaries are
/// the board edge, the margin's inner edge and every square edge (so a pixel whose four corners share a cell
/// lies wholly inside it).
fn cell_of(board: &SynthBoard, p: [f64; 2]) -> (i32, i32) {
    let axis = |x: f64, n: u32| -> i32 {
        let half_squares = (n as f64 + 1.0) / 2.0 * board.square_m;
        let half_board = half_squares + board.margin_m;
        if x < -half_board {
            -2
        } else if x < -half_squares {
            -1
        } else if x >= half_board {
            n as i32 + 3
        } else if x >= half_squares {
            n as i32 + 2
        } else {
            (((x + half_squares) / board.square_m).floor() as i32).clamp(0, n as i32)
        }
    };
    (
        axis(p[0], board.inner_corners[0]),
        axis(p[1], board.inner_corners[1]),
    )
}

/// Reflectance of a board cell; `None` off the board.
fn reflectance(board: &SynthBoard, opts: &SynthOptions, cell: (i32, i32)) -> Option<f64> {
    let [nc, nr] = board.inner_corners;
    let outside = |c: i32, n: u32| c == -2 || c == n as i32 + 3;
    let margin = |c: i32, n: u32| c == -1 || c == n as i32 + 2;
    Some(if outside(cell.0, nc) || outside(cell.1, nr) {
        return None;
    } else if margin(cell.0, nc) || margin(cell.1, nr) {
        opts.white
    } else if (cell.0 + cell.1) % 2 == 0 {
        opts.black
    } else {
        opts.white
    })
}

/// Renders the board; pixels behind the camera see the background.
pub fn render(
    board: &SynthBoard,
    camera: &SynthCamera,
    pose: &SynthPose,
    opts: &SynthOptions,
) -> SynthFrame {
    let h = homography(camera, pose);
    let board_from_pixel = h.inverse();
    let (w, ht) = (camera.width as usize, camera.height as usize);
    let mut linear = vec![0.0f64; w * ht];
    let pattern = fibonacci_lattice(opts.supersample.max(1) as usize);
    // Pixel-aligned clutter rectangles `(x0, y0, x1, y1, reflectance)` behind the board.
    let mut clutter_rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed ^ 0x5eed);
    let clutter: Vec<(usize, usize, usize, usize, f64)> = (0..opts.clutter)
        .map(|_| {
            use rand::Rng;
            let (x0, y0) = (clutter_rng.gen_range(0..w), clutter_rng.gen_range(0..ht));
            let (cw, ch) = (clutter_rng.gen_range(8..160), clutter_rng.gen_range(8..120));
            (x0, y0, x0 + cw, y0 + ch, clutter_rng.gen_range(0.03..0.95))
        })
        .collect();
    let classify = |u: f64, v: f64| -> Option<(i32, i32)> {
        let q = board_from_pixel * DVec3::new(u, v, 1.0);
        // The plane point must lie in front of the camera: w of the forward map has the sign of depth.
        let p = [q.x / q.z, q.y / q.z];
        let depth = (h * DVec3::new(p[0], p[1], 1.0)).z;
        (q.z.is_finite() && q.z != 0.0 && depth > 0.0).then(|| cell_of(board, p))
    };
    for y in 0..ht {
        for x in 0..w {
            let (u, v) = (x as f64, y as f64);
            let corners = [
                classify(u - 0.5, v - 0.5),
                classify(u + 0.5, v - 0.5),
                classify(u - 0.5, v + 0.5),
                classify(u + 0.5, v + 0.5),
            ];
            let bg = clutter
                .iter()
                .rev()
                .find(|r| r.0 <= x && x < r.2 && r.1 <= y && y < r.3)
                .map_or(opts.background, |r| r.4);
            let at =
                |c: Option<(i32, i32)>| c.and_then(|c| reflectance(board, opts, c)).unwrap_or(bg);
            // Cells are convex, and so is the half of the image that sees the plane's front: a pixel whose
            // four corners agree lies wholly in one.
            let value = if corners.iter().all(|c| *c == corners[0]) {
                at(corners[0])
            } else {
                let mut sum = 0.0;
                for &(du, dv) in &pattern {
                    sum += at(classify(u - 0.5 + du, v - 0.5 + dv));
                }
                sum / pattern.len() as f64
            };
            linear[y * w + x] = value;
        }
    }
    if opts.blur_sigma_px > 0.0 {
        linear = gaussian_blur(&linear, w, ht, opts.blur_sigma_px);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let std_normal = Normal::new(0.0, 1.0).expect("unit normal");
    let image = GrayImage::from_fn(camera.width, camera.height, |x, y| {
        let mut value = linear[y as usize * w + x as usize];
        if let Some((full_well, read_noise)) = opts.noise {
            let electrons = value * full_well;
            let sigma = (electrons.max(0.0) + read_noise * read_noise).sqrt();
            value = (electrons + sigma * std_normal.sample(&mut rng)) / full_well;
        }
        let encoded = value.clamp(0.0, 1.0).powf(1.0 / opts.gamma);
        image::Luma([(encoded * 255.0).round() as u8])
    });
    let [nc, nr] = board.inner_corners;
    let corners_px = (0..nr)
        .flat_map(|j| (0..nc).map(move |i| (i, j)))
        .map(|(i, j)| apply(&h, board.corner_in_board(i, j)))
        .collect();
    SynthFrame {
        image,
        corners_px,
        centre_px: apply(&h, [0.0, 0.0]),
    }
}

/// Sample offsets in the unit pixel: the Fibonacci lattice with the smallest Fibonacci number `N ≥ n²`
/// points (`N = 377` for n = 16). All `N` samples have distinct u and distinct v, so an axis-aligned edge is
/// resolved to 1/N px (a plain n × n grid quantises it to 1/n), and edges at any angle are integrated with
/// the lattice's low discrepancy.
pub(crate) fn fibonacci_lattice(n: usize) -> Vec<(f64, f64)> {
    let (mut prev, mut count) = (1usize, 1usize);
    while count < n * n {
        (prev, count) = (count, prev + count);
    }
    (0..count)
        .map(|i| {
            (
                (i as f64 + 0.5) / count as f64,
                (((i * prev) % count) as f64 + 0.5) / count as f64,
            )
        })
        .collect()
}

/// Separable Gaussian blur with clamped borders.
pub(crate) fn gaussian_blur(src: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    let radius = (3.5 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f64 = kernel.iter().sum();
    let mut tmp = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (k, wk) in kernel.iter().enumerate() {
                let xx = (x as isize + k as isize - radius).clamp(0, w as isize - 1) as usize;
                acc += wk * src[y * w + xx];
            }
            tmp[y * w + x] = acc / norm;
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (k, wk) in kernel.iter().enumerate() {
                let yy = (y as isize + k as isize - radius).clamp(0, h as isize - 1) as usize;
                acc += wk * tmp[yy * w + x];
            }
            out[y * w + x] = acc / norm;
        }
    }
    out
}
