//! Sub-pixel refinement: a least-squares fit of a blurred, pixel-integrated X-corner model to the pixels of
//! a small window around each corner.
//!
//! Model. Near a corner the board shows four sectors bounded by two straight lines through the corner `c`
//! (a homography maps the board's grid lines to straight lines, so this holds at any slant). With the
//! signed distances `d_k = n_k·(x − c)` to the lines (normals `n_k = (cos φ_k, sin φ_k)`),
//!
//! ```text
//! I(x) = μ + A · s₁(x) · s₂(x),    s_k = 2·E(d_k; φ_k, σ) − 1,
//! ```
//!
//! where `E` is the exact value of a CCD pixel centred at `x` seeing a unit step edge blurred by a Gaussian
//! PSF of σ: the pixel's square aperture projects onto the edge normal as a trapezoid (two boxes of widths
//! `|cos φ|` and `|sin φ|`), so with `Φ₂` the second antiderivative of the normal CDF
//! (`Φ₂(t) = ((t² + 1)Φ(t) + tφ(t))/2`), `α = |cos φ|/(2σ)`, `β = |sin φ|/(2σ)`, `t = d/σ`:
//!
//! ```text
//! E = [Φ₂(t+α+β) − Φ₂(t−α+β) − Φ₂(t+α−β) + Φ₂(t−α−β)] / (4αβ).
//! ```
//!
//! The product of the two edge terms is exact wherever one edge is far, and point-symmetric about `c`
//! everywhere (as the true pattern is, for any symmetric PSF and any point-wise gamma), so what it misses
//! near the centre does not bias `c`. The image is modelled as `255·(μ + A·s₁·s₂)^e` (`e = 1/γ`,
//! the encoding gamma, fitted or given) so the profile matches a gamma-encoded camera. Parameters
//! `[c_u, c_v, φ₁, φ₂, μ, A, σ, e]` are fitted by
//! Levenberg–Marquardt with analytic derivatives; the window is kept inside half the distance to the
//! nearest neighbouring corner, with a smooth taper.

use nalgebra::{SMatrix, SVector};

use super::plane::Plane;

const N_PARAMS: usize = 8;
/// Index of the encoding exponent `e = 1/γ` in the parameter vector.
const EXPONENT: usize = 7;
/// Full scale of an 8-bit image.
const FULL_SCALE: f64 = 255.0;
/// Smallest linear level the model evaluates (keeps `q^e` differentiable).
const MIN_LINEAR: f64 = 1e-6;
/// Bounds of the encoding exponent.
const MIN_EXPONENT: f64 = 0.2;
const MAX_EXPONENT: f64 = 2.0;
type Mat = SMatrix<f64, N_PARAMS, N_PARAMS>;
type Vector = SVector<f64, N_PARAMS>;

/// Window radius as a fraction of the distance to the nearest neighbouring corner.
const WINDOW_FRACTION: f64 = 0.6;
/// Window radius bounds, px.
const MIN_WINDOW_PX: f64 = 2.0;
const MAX_WINDOW_PX: f64 = 6.0;
/// Blur bounds of the model, px (the lower one keeps `E` well conditioned on perfectly sharp renders).
const MIN_SIGMA_PX: f64 = 0.05;
const MAX_SIGMA_PX: f64 = 3.0;
const INITIAL_SIGMA_PX: f64 = 0.6;
const MAX_ITERATIONS: usize = 30;
const MAX_DAMPING_TRIES: usize = 10;
/// Convergence: corner step below this, px.
const STEP_TOL_PX: f64 = 1e-5;
/// A fit whose corner moves further than this from its start has failed, px.
const MAX_SHIFT_PX: f64 = 2.0;
/// Below this, `β` is treated as 0 (single-box aperture), dimensionless.
const DEGENERATE_BETA: f64 = 1e-4;

/// One refined corner.
#[derive(Debug, Clone, Copy)]
pub(super) struct CornerFit {
    pub pos: [f64; 2],
    /// RMS of the (unweighted) residuals in the window, grey levels.
    pub residual_rms: f64,
    /// 1-σ position uncertainty from the fit covariance, px.
    pub sigma_px: f64,
    pub blur_sigma_px: f64,
    /// White − black, grey levels.
    pub contrast: f64,
    /// Encoding exponent `1/γ` used (fitted or given).
    pub exponent: f64,
}

const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

#[inline]
fn pdf(t: f64) -> f64 {
    INV_SQRT_2PI * (-0.5 * t * t).exp()
}

/// `Φ(t)` given `φ(t)`: Abramowitz & Stegun 26.2.17 (absolute error < 7.5e-8, i.e. < 2e-5 grey levels), which
/// reuses the density's exponential.
#[inline]
fn cdf_from_pdf(t: f64, pdf: f64) -> f64 {
    const P: f64 = 0.231_641_9;
    const B: [f64; 5] = [
        0.319_381_530,
        -0.356_563_782,
        1.781_477_937,
        -1.821_255_978,
        1.330_274_429,
    ];
    let k = 1.0 / (1.0 + P * t.abs());
    let tail = pdf * k * (B[0] + k * (B[1] + k * (B[2] + k * (B[3] + k * B[4]))));
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// `(Φ₁, Φ₂)` — first and second antiderivatives of the normal CDF — and `Φ` at `t`.
#[inline]
fn antiderivatives(t: f64) -> (f64, f64, f64) {
    let p = pdf(t);
    let c = cdf_from_pdf(t, p);
    let phi1 = t * c + p;
    let phi2 = 0.5 * ((t * t + 1.0) * c + t * p);
    (c, phi1, phi2)
}

/// Pixel-integrated blurred step: value and derivatives `(E, ∂E/∂d, ∂E/∂a, ∂E/∂b, ∂E/∂σ)` for half-widths
/// `a, b` of the aperture along the normal.
fn edge(d: f64, a: f64, b: f64, sigma: f64) -> [f64; 5] {
    let (swap, a, b) = if a >= b { (false, a, b) } else { (true, b, a) };
    let (t, alpha, beta) = (d / sigma, a / sigma, b / sigma);
    let (e, e_d, e_a, e_b);
    if beta < DEGENERATE_BETA {
        let (c_p, p1_p, _) = antiderivatives(t + alpha);
        let (c_m, p1_m, _) = antiderivatives(t - alpha);
        e = (p1_p - p1_m) / (2.0 * alpha);
        e_d = (c_p - c_m) / (2.0 * a);
        e_a = (c_p + c_m) / (2.0 * a) - e / a;
        e_b = 0.0;
    } else {
        let (_, p1_pp, p2_pp) = antiderivatives(t + alpha + beta);
        let (_, p1_mp, p2_mp) = antiderivatives(t - alpha + beta);
        let (_, p1_pm, p2_pm) = antiderivatives(t + alpha - beta);
        let (_, p1_mm, p2_mm) = antiderivatives(t - alpha - beta);
        let k = 1.0 / (4.0 * alpha * beta);
        e = k * (p2_pp - p2_mp - p2_pm + p2_mm);
        e_d = k * (p1_pp - p1_mp - p1_pm + p1_mm) / sigma;
        e_a = k * (p1_pp + p1_mp - p1_pm - p1_mm) / sigma - e / a;
        e_b = k * (p1_pp - p1_mp + p1_pm - p1_mm) / sigma - e / b;
    }
    // E is unchanged when d, a, b and σ all scale together.
    let e_sigma = -(d * e_d + a * e_a + b * e_b) / sigma;
    if swap {
        [e, e_d, e_b, e_a, e_sigma]
    } else {
        [e, e_d, e_a, e_b, e_sigma]
    }
}

struct Pixel {
    x: f64,
    y: f64,
    value: f64,
    weight: f64,
}

/// Model value and gradient at one pixel: `255 · (μ + A·s₁·s₂)^e` with linear levels `μ, A` and the
/// encoding exponent `e = 1/γ`.
fn model(p: &Vector, x: f64, y: f64) -> (f64, Vector) {
    let (cu, cv, mu, amp, sigma, exponent) = (p[0], p[1], p[4], p[5], p[6], p[EXPONENT]);
    let (dx, dy) = (x - cu, y - cv);
    let mut s = [0.0; 2];
    let mut ds_dc = [[0.0; 2]; 2];
    let mut ds_dphi = [0.0; 2];
    let mut ds_dsigma = [0.0; 2];
    for k in 0..2 {
        let (sin, cos) = p[2 + k].sin_cos();
        let d = cos * dx + sin * dy;
        let (a, b) = (0.5 * cos.abs(), 0.5 * sin.abs());
        let [e, e_d, e_a, e_b, e_s] = edge(d, a, b, sigma);
        s[k] = 2.0 * e - 1.0;
        ds_dc[k] = [-2.0 * e_d * cos, -2.0 * e_d * sin];
        let dd_dphi = -sin * dx + cos * dy;
        let da_dphi = -0.5 * cos.signum() * sin;
        let db_dphi = 0.5 * sin.signum() * cos;
        ds_dphi[k] = 2.0 * (e_d * dd_dphi + e_a * da_dphi + e_b * db_dphi);
        ds_dsigma[k] = 2.0 * e_s;
    }
    let q_raw = mu + amp * s[0] * s[1];
    let q = q_raw.max(MIN_LINEAR);
    let encoded = q.powf(exponent);
    let value = FULL_SCALE * encoded;
    // ∂value/∂q (0 where the level is clamped).
    let k = if q_raw > MIN_LINEAR {
        FULL_SCALE * exponent * encoded / q
    } else {
        0.0
    };
    let grad = Vector::from([
        k * amp * (ds_dc[0][0] * s[1] + s[0] * ds_dc[1][0]),
        k * amp * (ds_dc[0][1] * s[1] + s[0] * ds_dc[1][1]),
        k * amp * ds_dphi[0] * s[1],
        k * amp * s[0] * ds_dphi[1],
        k,
        k * s[0] * s[1],
        k * amp * (ds_dsigma[0] * s[1] + s[0] * ds_dsigma[1]),
        value * q.ln(),
    ]);
    (value, grad)
}

/// `s₁·s₂` of the model (the sector pattern, in [−1, 1]).
fn pattern(p: &Vector, x: f64, y: f64) -> f64 {
    let mut prod = 1.0;
    for k in 0..2 {
        let (sin, cos) = p[2 + k].sin_cos();
        let d = cos * (x - p[0]) + sin * (y - p[1]);
        prod *= 2.0 * edge(d, 0.5 * cos.abs(), 0.5 * sin.abs(), p[6])[0] - 1.0;
    }
    prod
}

/// Refines the corner starting at `start`, whose two grid lines run along `line_dirs` (unit vectors), with
/// the nearest neighbouring corner `spacing_px` away. `exponent` is the image's encoding exponent `1/γ`
/// when known (`None`: fitted too). `None` when the fit fails.
pub(super) fn refine_corner(
    image: &Plane,
    start: [f64; 2],
    line_dirs: [[f64; 2]; 2],
    spacing_px: f64,
    exponent: Option<f64>,
) -> Option<CornerFit> {
    let radius = (WINDOW_FRACTION * spacing_px).clamp(MIN_WINDOW_PX, MAX_WINDOW_PX);
    let mut pixels = Vec::new();
    let reach = radius.ceil() as i64 + 1;
    let (cx, cy) = (start[0].round() as i64, start[1].round() as i64);
    for y in cy - reach..=cy + reach {
        for x in cx - reach..=cx + reach {
            let rho = (x as f64 - start[0]).hypot(y as f64 - start[1]);
            if rho >= radius {
                continue;
            }
            let value = image.get(x, y)? as f64;
            let q = rho / radius;
            pixels.push(Pixel {
                x: x as f64,
                y: y as f64,
                value,
                weight: (1.0 - q * q).powi(2),
            });
        }
    }
    if pixels.len() <= 2 * N_PARAMS {
        return None;
    }
    // Normals of the two lines.
    let phi = |d: [f64; 2]| d[0].atan2(-d[1]);
    let e0 = exponent.unwrap_or(1.0);
    let mut p = Vector::from([
        start[0],
        start[1],
        phi(line_dirs[0]),
        phi(line_dirs[1]),
        0.0,
        0.0,
        INITIAL_SIGMA_PX,
        e0,
    ]);
    // Linear levels by least squares on the initial geometry and linearised pixels.
    let (mut sw, mut ss, mut sss, mut sv, mut ssv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for px in &pixels {
        let s = pattern(&p, px.x, px.y);
        let v = (px.value.max(0.5) / FULL_SCALE).powf(1.0 / e0);
        sw += px.weight;
        ss += px.weight * s;
        sss += px.weight * s * s;
        sv += px.weight * v;
        ssv += px.weight * s * v;
    }
    let det = sw * sss - ss * ss;
    if det.abs() < 1e-12 {
        return None;
    }
    p[5] = (sw * ssv - ss * sv) / det;
    p[4] = (sv - p[5] * ss) / sw;
    let fixed_exponent = exponent.is_some();
    let normal_equations = |p: &Vector| {
        let mut jtj = Mat::zeros();
        let mut jtr = Vector::zeros();
        let (mut weighted, mut sum_sq) = (0.0, 0.0);
        for px in &pixels {
            let (m, g) = model(p, px.x, px.y);
            let r = px.value - m;
            jtj += px.weight * g * g.transpose();
            jtr += px.weight * r * g;
            weighted += px.weight * r * r;
            sum_sq += r * r;
        }
        if fixed_exponent {
            for k in 0..N_PARAMS {
                jtj[(EXPONENT, k)] = 0.0;
                jtj[(k, EXPONENT)] = 0.0;
            }
            jtj[(EXPONENT, EXPONENT)] = 1.0;
            jtr[EXPONENT] = 0.0;
        }
        (jtj, jtr, weighted, sum_sq)
    };
    // Each evaluation gives the cost and the normal equations together; an accepted trial's are reused.
    let mut state = normal_equations(&p);
    let mut lambda = 1e-3;
    for _ in 0..MAX_ITERATIONS {
        let (jtj, jtr, current, _) = state;
        let mut accepted = false;
        let mut step_len = 0.0;
        for _ in 0..MAX_DAMPING_TRIES {
            let mut damped = jtj;
            for k in 0..N_PARAMS {
                damped[(k, k)] += lambda * jtj[(k, k)].max(1e-9);
            }
            let Some(chol) = damped.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = chol.solve(&jtr);
            let mut trial = p + delta;
            trial[6] = trial[6].clamp(MIN_SIGMA_PX, MAX_SIGMA_PX);
            trial[EXPONENT] = trial[EXPONENT].clamp(MIN_EXPONENT, MAX_EXPONENT);
            let trial_state = normal_equations(&trial);
            if trial_state.2 <= current {
                step_len = delta[0].hypot(delta[1]);
                p = trial;
                state = trial_state;
                lambda = (lambda * 0.3).max(1e-9);
                accepted = true;
                break;
            }
            lambda *= 10.0;
        }
        if !accepted || step_len < STEP_TOL_PX {
            break;
        }
    }
    let (jtj, _, current, sum_sq) = state;
    let shift = (p[0] - start[0]).hypot(p[1] - start[1]);
    if shift.is_nan() || shift > MAX_SHIFT_PX || !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    // Covariance of the corner from the weighted fit.
    let dof = (pixels.len() - N_PARAMS) as f64;
    let noise_var =
        current / pixels.iter().map(|px| px.weight).sum::<f64>() * pixels.len() as f64 / dof;
    let sigma_px = jtj
        .try_inverse()
        .map(|inv| {
            (0.5 * noise_var * (inv[(0, 0)] + inv[(1, 1)]))
                .max(0.0)
                .sqrt()
        })
        .unwrap_or(f64::INFINITY);
    Some(CornerFit {
        pos: [p[0], p[1]],
        residual_rms: (sum_sq / pixels.len() as f64).sqrt(),
        sigma_px,
        blur_sigma_px: p[6],
        contrast: FULL_SCALE
            * ((p[4] + p[5].abs()).max(MIN_LINEAR).powf(p[EXPONENT])
                - (p[4] - p[5].abs()).max(MIN_LINEAR).powf(p[EXPONENT])),
        exponent: p[EXPONENT],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_gradient_matches_finite_differences() {
        let p = Vector::from([10.3, 7.8, 0.4, 2.1, 0.3, 0.25, 0.55, 0.6]);
        for (x, y) in [
            (10.0, 8.0),
            (11.0, 7.0),
            (8.0, 9.0),
            (12.0, 10.0),
            (9.0, 6.0),
        ] {
            let (_, g) = model(&p, x, y);
            for k in 0..N_PARAMS {
                let h = 1e-6;
                let (mut a, mut b) = (p, p);
                a[k] += h;
                b[k] -= h;
                let numeric = (model(&a, x, y).0 - model(&b, x, y).0) / (2.0 * h);
                // Φ is a 7.5e-8 approximation whose slope is not exactly φ: allow 2e-3 relative (a
                // wrong term would be off by O(1)).
                assert!(
                    (numeric - g[k]).abs() < 2e-3 * (1.0 + numeric.abs()),
                    "param {k} at ({x}, {y}): {numeric} vs {}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn normal_cdf_is_accurate() {
        // Simpson integration of the density from −12.
        for t in [-6.0, -3.1, -1.0, -0.2, 0.0, 0.4, 1.7, 4.0] {
            let n = 20_000;
            let h = (t + 12.0) / n as f64;
            let mut sum = pdf(-12.0) + pdf(t);
            for i in 1..n {
                sum += pdf(-12.0 + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
            }
            let reference = sum * h / 3.0;
            assert!((cdf_from_pdf(t, pdf(t)) - reference).abs() < 1e-7, "Φ({t})");
        }
    }

    #[test]
    fn edge_is_the_pixel_average_of_a_blurred_step() {
        // Brute-force average of Φ(n·x/σ) over the pixel square vs the closed form.
        for (phi, d, sigma) in [
            (0.0, 0.2, 0.5),
            (0.7, -0.3, 0.3),
            (1.2, 0.05, 0.1),
            (2.5, 0.6, 1.0),
        ] {
            let (s, c) = f64::sin_cos(phi);
            let n = 400;
            let mut sum = 0.0;
            for i in 0..n {
                for j in 0..n {
                    let (x, y) = (
                        (i as f64 + 0.5) / n as f64 - 0.5,
                        (j as f64 + 0.5) / n as f64 - 0.5,
                    );
                    let t = (d + c * x + s * y) / sigma;
                    sum += cdf_from_pdf(t, pdf(t));
                }
            }
            let brute = sum / (n * n) as f64;
            let exact = edge(d, 0.5 * c.abs(), 0.5 * s.abs(), sigma)[0];
            assert!((brute - exact).abs() < 1e-4, "φ {phi}: {brute} vs {exact}");
        }
    }
}
