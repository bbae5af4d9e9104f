//! The CCD sensor model: linear irradiance → electrons → 8-bit digital numbers, in EMVA 1288 terms.
//!
//! Stages, in order (docs/camera.md gives each with its units):
//! 1. optics: Gaussian PSF blur (σ in pixels) and cos⁴ vignetting of the irradiance;
//! 2. photons: mean photons per pixel `μp = E · photon_flux_per_irradiance · exposure_time_s`;
//! 3. photo-electrons `η · μp · (1 + PRNU_ij)`, Poisson shot noise (drawn together with 4: the sum of two
//!    independent Poisson counts is one Poisson count of the summed mean);
//! 4. dark signal `dark_current · t_exp + DSNU_ij` electrons, Poisson;
//! 5. vertical smear (column mean × `smear_ratio`) and blooming (charge over full well spills along the column);
//! 6. read (temporal dark) noise, Gaussian σ_d electrons, clipped to [0, full well];
//! 7. system gain K (DN/e⁻) plus black level, clipped to [0, 255] DN, gamma, 8-bit ADC quantisation.
//!
//! DSNU and PRNU are fixed patterns drawn from `pattern_seed` (per camera), identical in every frame. Every
//! random draw is made from a per-row ChaCha stream seeded by a hash of (seed, row, stage), so the output is
//! byte-identical whatever the thread count.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{CameraError, RenderedFrame};
use crate::scenario::CameraModel;

/// Largest 8-bit digital number.
pub const DN_MAX: f64 = 255.0;
/// Above this mean the Poisson draw is replaced by its Gaussian limit (indistinguishable, much faster).
const POISSON_GAUSSIAN_LIMIT: f64 = 1000.0;
/// The PSF kernel extends to ±this many σ.
const PSF_KERNEL_SIGMAS: f64 = 3.5;

/// Every stage of the CCD, configurable from the scenario (`[sensors.camera.ccd]`). Defaults: a 1/3-inch
/// interline PAL CCD in daylight with a 4 ms shutter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CcdModel {
    /// Exposure time t_exp, seconds.
    pub exposure_time_s: f64,
    /// Mean photons reaching one pixel per second per unit of rendered irradiance (the scenario's
    /// `Lighting` units), photons / (pixel · s · unit).
    pub photon_flux_per_irradiance: f64,
    /// Quantum efficiency η, electrons per photon (0–1).
    pub quantum_efficiency: f64,
    /// Full-well (saturation) capacity μe.sat, electrons.
    pub full_well_e: f64,
    /// Dark current, electrons per pixel per second (mean).
    pub dark_current_e_per_s: f64,
    /// Dark signal non-uniformity: spatial σ of the dark signal, electrons (fixed pattern).
    pub dsnu_e: f64,
    /// Photo-response non-uniformity: spatial σ of the per-pixel gain, as a fraction (0.01 = 1 %).
    pub prnu: f64,
    /// Photon shot noise (Poisson statistics of the photo- and dark electrons).
    pub shot_noise: bool,
    /// Temporal dark (read) noise σ_d, electrons.
    pub read_noise_e: f64,
    /// System gain K, digital numbers per electron (on the linear 8-bit scale before gamma).
    pub system_gain_dn_per_e: f64,
    /// Black level (offset) added before quantisation, DN.
    pub black_level_dn: f64,
    /// Output gamma: `DN = 255 · (linear / 255)^gamma`; 1 = linear (EMVA measurements need 1).
    pub gamma: f64,
    /// cos⁴ law of illumination fall-off off the optical axis.
    pub cos4_vignetting: bool,
    /// σ of the Gaussian optics point-spread function, pixels (0 = none).
    pub psf_sigma_px: f64,
    /// Vertical smear: each pixel gains this fraction of its column's mean photo-charge (interline transfer
    /// leakage), dimensionless.
    pub smear_ratio: f64,
    /// Charge above the full well spills into the pixels above and below in the column.
    pub blooming: bool,
    /// Seed of the DSNU/PRNU fixed patterns (combined with the camera's name).
    pub pattern_seed: u64,
}

impl Default for CcdModel {
    fn default() -> Self {
        Self {
            exposure_time_s: 0.004,
            // Irradiance 1.0 fills the 20 000 e⁻ well: a white (0.8) board facing the sun reads ≈ 200 DN.
            photon_flux_per_irradiance: 1.0e7,
            quantum_efficiency: 0.5,
            full_well_e: 20_000.0,
            dark_current_e_per_s: 200.0,
            dsnu_e: 8.0,
            prnu: 0.01,
            shot_noise: true,
            read_noise_e: 20.0,
            system_gain_dn_per_e: (DN_MAX - 8.0) / 20_000.0,
            black_level_dn: 8.0,
            gamma: 1.0,
            cos4_vignetting: true,
            psf_sigma_px: 0.4,
            smear_ratio: 0.002,
            blooming: true,
            pattern_seed: 0x5eed_cafe,
        }
    }
}

impl CcdModel {
    /// The same sensor without temporal noise, fixed patterns, dark signal, smear and PSF blur (`--ideal`:
    /// what corner detectors are checked against). Vignetting, blooming, gamma and quantisation stay.
    pub fn idealised(&self) -> Self {
        Self {
            dark_current_e_per_s: 0.0,
            dsnu_e: 0.0,
            prnu: 0.0,
            shot_noise: false,
            read_noise_e: 0.0,
            smear_ratio: 0.0,
            psf_sigma_px: 0.0,
            ..self.clone()
        }
    }

    /// Every field out of range, as `(field, message)` (empty when the model is valid).
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let positive = [
            ("exposure_time_s", self.exposure_time_s),
            (
                "photon_flux_per_irradiance",
                self.photon_flux_per_irradiance,
            ),
            ("full_well_e", self.full_well_e),
            ("system_gain_dn_per_e", self.system_gain_dn_per_e),
            ("gamma", self.gamma),
        ];
        for (name, v) in positive {
            if !v.is_finite() || v <= 0.0 {
                out.push((name.into(), format!("must be a positive number (got {v})")));
            }
        }
        let non_negative = [
            ("dark_current_e_per_s", self.dark_current_e_per_s),
            ("dsnu_e", self.dsnu_e),
            ("read_noise_e", self.read_noise_e),
            ("black_level_dn", self.black_level_dn),
            ("smear_ratio", self.smear_ratio),
        ];
        for (name, v) in non_negative {
            if !v.is_finite() || v < 0.0 {
                out.push((
                    name.into(),
                    format!("must be a non-negative number (got {v})"),
                ));
            }
        }
        if !self.psf_sigma_px.is_finite() || !(0.0..=20.0).contains(&self.psf_sigma_px) {
            out.push((
                "psf_sigma_px".into(),
                format!("must lie in [0, 20] px (got {})", self.psf_sigma_px),
            ));
        }
        let unit = [
            ("quantum_efficiency", self.quantum_efficiency),
            ("prnu", self.prnu),
        ];
        for (name, v) in unit {
            if !v.is_finite() || !(0.0..=1.0).contains(&v) {
                out.push((name.into(), format!("must lie in [0, 1] (got {v})")));
            }
        }
        out
    }
}

/// What the camera delivers: 8-bit mono, row-major, top row first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraImage {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

pub use crate::seeds::mix64;

/// Hash of a sequence of words (order-sensitive).
pub fn hash_words(words: &[u64]) -> u64 {
    words
        .iter()
        .fold(0x243F_6A88_85A3_08D3, |h, &w| mix64(h ^ w))
}

/// Hash of a string (FNV-1a), for seeding per-camera patterns from the camera's name.
pub fn hash_str(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

const STAGE_PRNU: u64 = 1;
const STAGE_DSNU: u64 = 2;
const STAGE_SHOT: u64 = 3;
const STAGE_READ: u64 = 4;

fn row_rng(seed: u64, stage: u64, row: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(hash_words(&[seed, stage, row as u64]))
}

fn poisson(rng: &mut ChaCha8Rng, mean: f64) -> f64 {
    if mean <= 0.0 {
        0.0
    } else if mean > POISSON_GAUSSIAN_LIMIT {
        let z: f64 = rng.sample(rand_distr::StandardNormal);
        (mean + mean.sqrt() * z).max(0.0).round()
    } else {
        // Poisson::new fails only for non-positive or non-finite means, excluded above.
        Poisson::new(mean).map(|d| d.sample(rng)).unwrap_or(mean)
    }
}

/// The per-pixel PRNU gain factors `1 + prnu · N(0, 1)` of the camera (fixed pattern).
pub fn prnu_pattern(ccd: &CcdModel, camera_name: &str, width: usize, height: usize) -> Vec<f64> {
    fixed_pattern(ccd, camera_name, STAGE_PRNU, width, height, ccd.prnu)
        .into_iter()
        .map(|g| (1.0 + g).max(0.0))
        .collect()
}

/// The per-pixel DSNU offsets in electrons (fixed pattern, zero mean).
pub fn dsnu_pattern(ccd: &CcdModel, camera_name: &str, width: usize, height: usize) -> Vec<f64> {
    fixed_pattern(ccd, camera_name, STAGE_DSNU, width, height, ccd.dsnu_e)
}

fn fixed_pattern(
    ccd: &CcdModel,
    camera_name: &str,
    stage: u64,
    width: usize,
    height: usize,
    sigma: f64,
) -> Vec<f64> {
    let mut out = vec![0.0; width * height];
    if sigma == 0.0 {
        return out;
    }
    let seed = hash_words(&[ccd.pattern_seed, hash_str(camera_name)]);
    out.par_chunks_mut(width)
        .enumerate()
        .for_each(|(row, line)| {
            let mut rng = row_rng(seed, stage, row);
            for v in line {
                let z: f64 = rng.sample(rand_distr::StandardNormal);
                *v = sigma * z;
            }
        });
    out
}

/// Separable Gaussian blur with clamped borders.
fn gaussian_blur(data: &mut [f64], width: usize, height: usize, sigma: f64) {
    if sigma <= 0.0 {
        return;
    }
    let radius = (sigma * PSF_KERNEL_SIGMAS).ceil() as isize;
    let mut kernel: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let mut tmp = vec![0.0; data.len()];
    tmp.par_chunks_mut(width).enumerate().for_each(|(y, line)| {
        let src = &data[y * width..(y + 1) * width];
        for (x, out) in line.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (k, w) in kernel.iter().enumerate() {
                let xi = (x as isize + k as isize - radius).clamp(0, width as isize - 1) as usize;
                acc += w * src[xi];
            }
            *out = acc;
        }
    });
    data.par_chunks_mut(width)
        .enumerate()
        .for_each(|(y, line)| {
            for (x, out) in line.iter_mut().enumerate() {
                let mut acc = 0.0;
                for (k, w) in kernel.iter().enumerate() {
                    let yi =
                        (y as isize + k as isize - radius).clamp(0, height as isize - 1) as usize;
                    acc += w * tmp[yi * width + x];
                }
                *out = acc;
            }
        });
}

/// Spills charge above `full_well` up and down each column, half each way, until it is absorbed by
/// unsaturated pixels or leaves the array.
fn bloom_columns(electrons: &mut [f64], width: usize, height: usize, full_well: f64) {
    let mut columns: Vec<Vec<f64>> = (0..width)
        .map(|x| (0..height).map(|y| electrons[y * width + x]).collect())
        .collect();
    columns.par_iter_mut().for_each(|col| {
        // Downward sweep carries half the excess of each pixel to the one below, upward sweep the other half.
        let excess: Vec<f64> = col.iter().map(|&e| (e - full_well).max(0.0)).collect();
        if excess.iter().all(|&e| e == 0.0) {
            return;
        }
        for (e, x) in col.iter_mut().zip(&excess) {
            *e -= x;
        }
        let mut carry = 0.0;
        for y in 0..col.len() {
            carry += excess[y] * 0.5;
            let room = (full_well - col[y]).max(0.0);
            let take = carry.min(room);
            col[y] += take;
            carry -= take;
        }
        carry = 0.0;
        for y in (0..col.len()).rev() {
            carry += excess[y] * 0.5;
            let room = (full_well - col[y]).max(0.0);
            let take = carry.min(room);
            col[y] += take;
            carry -= take;
        }
    });
    for (x, col) in columns.iter().enumerate() {
        for (y, &e) in col.iter().enumerate() {
            electrons[y * width + x] = e;
        }
    }
}

/// The linear signal in electrons after every stage up to and including read noise (before gain,
/// clipping and quantisation). Exposed for tests and for EMVA-style analysis.
pub fn electrons(
    frame: &RenderedFrame,
    model: &CameraModel,
    ccd: &CcdModel,
    camera_name: &str,
    noise_seed: u64,
) -> Result<Vec<f64>, CameraError> {
    if let Some((field, message)) = ccd.problems().into_iter().next() {
        return Err(CameraError::InvalidModel(format!("ccd.{field} {message}")));
    }
    let (w, h) = (frame.width as usize, frame.height as usize);
    if frame.irradiance.len() != w * h {
        return Err(CameraError::InvalidModel(format!(
            "frame has {} irradiance samples for {w}×{h} pixels",
            frame.irradiance.len()
        )));
    }
    // 1. Optics.
    let mut irradiance: Vec<f64> = frame
        .irradiance
        .iter()
        .map(|&e| e.max(0.0) as f64)
        .collect();
    gaussian_blur(&mut irradiance, w, h, ccd.psf_sigma_px);
    if ccd.cos4_vignetting {
        let (fx, fy) = (model.fx_px(), model.fy_px());
        let [u0, v0] = model.principal_point_px;
        irradiance
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(v, line)| {
                let yn = (v as f64 - v0) / fy;
                for (u, e) in line.iter_mut().enumerate() {
                    let xn = (u as f64 - u0) / fx;
                    // cos θ = 1 / sqrt(1 + tan²θ)
                    let cos2 = 1.0 / (1.0 + xn * xn + yn * yn);
                    *e *= cos2 * cos2;
                }
            });
    }
    // 2–4. Photons, PRNU, shot noise, dark signal with DSNU.
    let prnu = prnu_pattern(ccd, camera_name, w, h);
    let dsnu = dsnu_pattern(ccd, camera_name, w, h);
    let photons_per_unit = ccd.photon_flux_per_irradiance * ccd.exposure_time_s;
    let dark_mean = ccd.dark_current_e_per_s * ccd.exposure_time_s;
    let mut e = vec![0.0; w * h];
    let mut photo_mean = vec![0.0; w * h];
    e.par_chunks_mut(w)
        .zip(photo_mean.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (line, mean_line))| {
            let mut rng = row_rng(noise_seed, STAGE_SHOT, row);
            for (x, (out, mean_out)) in line.iter_mut().zip(mean_line.iter_mut()).enumerate() {
                let i = row * w + x;
                let mean_e = ccd.quantum_efficiency * photons_per_unit * irradiance[i] * prnu[i];
                *mean_out = mean_e;
                let dark = (dark_mean + dsnu[i]).max(0.0);
                // Photo-charge and dark charge are independent Poisson counts, so their sum is one
                // Poisson count of the summed mean (one draw instead of two).
                *out = if ccd.shot_noise {
                    poisson(&mut rng, mean_e + dark)
                } else {
                    mean_e + dark
                };
            }
        });
    // 5. Smear (from the unclipped photo-charge of the column) and blooming.
    if ccd.smear_ratio > 0.0 {
        let mut col_mean = vec![0.0; w];
        for row in photo_mean.chunks_exact(w) {
            for (m, v) in col_mean.iter_mut().zip(row) {
                *m += v;
            }
        }
        col_mean
            .iter_mut()
            .for_each(|m| *m *= ccd.smear_ratio / h as f64);
        e.par_chunks_mut(w).for_each(|line| {
            for (v, m) in line.iter_mut().zip(&col_mean) {
                *v += m;
            }
        });
    }
    if ccd.blooming {
        bloom_columns(&mut e, w, h, ccd.full_well_e);
    }
    // The well holds at most its capacity; read noise is added in the output amplifier, after it.
    e.par_iter_mut()
        .for_each(|v| *v = v.clamp(0.0, ccd.full_well_e));
    // 6. Read noise.
    if ccd.read_noise_e > 0.0 {
        let normal = Normal::new(0.0, ccd.read_noise_e).map_err(CameraError::ReadNoise)?;
        e.par_chunks_mut(w).enumerate().for_each(|(row, line)| {
            let mut rng = row_rng(noise_seed, STAGE_READ, row);
            for v in line {
                *v += normal.sample(&mut rng);
            }
        });
    }
    Ok(e)
}

/// Gain, black level, clipping to the ADC range, gamma and 8-bit quantisation of a signal in electrons.
pub fn digitise(e: &[f64], ccd: &CcdModel) -> Vec<u8> {
    e.par_iter()
        .map(|&v| {
            let linear = (v * ccd.system_gain_dn_per_e + ccd.black_level_dn).clamp(0.0, DN_MAX);
            let out = if ccd.gamma == 1.0 {
                linear
            } else {
                DN_MAX * (linear / DN_MAX).powf(ccd.gamma)
            };
            out.round().clamp(0.0, DN_MAX) as u8
        })
        .collect()
}

/// Runs the whole CCD on a rendered frame. `noise_seed` should be a hash of (dataset seed, frame, sensor);
/// `ideal` applies [`CcdModel::idealised`].
pub fn expose(
    frame: &RenderedFrame,
    model: &CameraModel,
    camera_name: &str,
    noise_seed: u64,
    ideal: bool,
) -> Result<CameraImage, CameraError> {
    let ccd = if ideal {
        model.ccd.idealised()
    } else {
        model.ccd.clone()
    };
    let e = electrons(frame, model, &ccd, camera_name, noise_seed)?;
    Ok(CameraImage {
        width: frame.width,
        height: frame.height,
        pixels: digitise(&e, &ccd),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_out_of_range_field_is_named_not_only_the_first() {
        assert!(CcdModel::default().problems().is_empty());
        let bad = CcdModel {
            gamma: 0.0,
            read_noise_e: -1.0,
            psf_sigma_px: 25.0,
            prnu: 2.0,
            ..CcdModel::default()
        };
        let fields: Vec<String> = bad.problems().into_iter().map(|(f, _)| f).collect();
        assert_eq!(fields, ["gamma", "read_noise_e", "psf_sigma_px", "prnu"]);
    }

    fn flat_frame(w: u32, h: u32, value: f32) -> RenderedFrame {
        RenderedFrame {
            width: w,
            height: h,
            irradiance: vec![value; (w * h) as usize],
            depth_m: vec![f32::INFINITY; (w * h) as usize],
            target_id: vec![0; (w * h) as usize],
        }
    }

    /// A linear sensor for photon-transfer measurements: no optics, no smear, gamma 1, gain 0.05 DN/e⁻ so that
    /// the configured read noise (60 e⁻ = 3 DN) is well above the quantisation noise.
    fn ptc_ccd() -> CcdModel {
        CcdModel {
            cos4_vignetting: false,
            psf_sigma_px: 0.0,
            smear_ratio: 0.0,
            blooming: false,
            gamma: 1.0,
            system_gain_dn_per_e: 0.05,
            full_well_e: 4000.0,
            read_noise_e: 60.0,
            prnu: 0.02,
            dsnu_e: 0.0,
            dark_current_e_per_s: 0.0,
            black_level_dn: 20.0,
            ..CcdModel::default()
        }
    }

    fn mean_var(a: &[f64]) -> (f64, f64) {
        let n = a.len() as f64;
        let m = a.iter().sum::<f64>() / n;
        (
            m,
            a.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0),
        )
    }

    /// EMVA 1288 photon transfer on two frames per level: temporal variance from the difference image,
    /// spatial variance from the mean image minus the temporal part.
    fn emva_pair(model: &CameraModel, irradiance: f32, seed: u64) -> (f64, f64, f64) {
        let frame = flat_frame(model.width_px, model.height_px, irradiance);
        let a = expose(&frame, model, "cam", seed, false).unwrap();
        let b = expose(&frame, model, "cam", seed + 1, false).unwrap();
        let ya: Vec<f64> = a.pixels.iter().map(|&p| p as f64).collect();
        let yb: Vec<f64> = b.pixels.iter().map(|&p| p as f64).collect();
        let mean_img: Vec<f64> = ya.iter().zip(&yb).map(|(x, y)| 0.5 * (x + y)).collect();
        let diff: Vec<f64> = ya.iter().zip(&yb).map(|(x, y)| x - y).collect();
        let (mu, s2_mean) = mean_var(&mean_img);
        let (_, s2_diff) = mean_var(&diff);
        let temporal = 0.5 * s2_diff;
        let spatial = s2_mean - 0.5 * temporal;
        (mu, temporal, spatial)
    }

    #[test]
    fn photon_transfer_recovers_read_noise_and_prnu() {
        let mut model = CameraModel {
            width_px: 256,
            height_px: 256,
            ..CameraModel::default()
        };
        model.ccd = ptc_ccd();
        let ccd = model.ccd.clone();
        // Dark: temporal variance = K²σd² + 1/12 (quantisation).
        let (mu_dark, t_dark, s_dark) = emva_pair(&model, 0.0, 11);
        // Photon transfer: slope of temporal variance vs mean signal = K.
        let photons_per_unit =
            ccd.photon_flux_per_irradiance * ccd.exposure_time_s * ccd.quantum_efficiency;
        let mut pts = Vec::new();
        for level in [0.1, 0.2, 0.35, 0.5, 0.65] {
            let irr = (level * ccd.full_well_e / photons_per_unit) as f32;
            pts.push(emva_pair(&model, irr, 100 + (level * 100.0) as u64));
        }
        let n = pts.len() as f64;
        let xs: Vec<f64> = pts.iter().map(|p| p.0 - mu_dark).collect();
        let ys: Vec<f64> = pts.iter().map(|p| p.1 - t_dark).collect();
        let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
        let k = xs
            .iter()
            .zip(&ys)
            .map(|(x, y)| (x - mx) * (y - my))
            .sum::<f64>()
            / xs.iter().map(|x| (x - mx).powi(2)).sum::<f64>();
        assert!(
            (k - ccd.system_gain_dn_per_e).abs() / ccd.system_gain_dn_per_e < 0.1,
            "K = {k}"
        );
        let read_noise_e = ((t_dark - 1.0 / 12.0).max(0.0)).sqrt() / k;
        let rel = (read_noise_e - ccd.read_noise_e).abs() / ccd.read_noise_e;
        assert!(
            rel < 0.1,
            "read noise {read_noise_e} e⁻ vs {} (rel {rel})",
            ccd.read_noise_e
        );
        // PRNU from the brightest level: sqrt(s²_y − s²_y.dark) / (μy − μy.dark).
        let (mu, _, s_spatial) = pts[pts.len() - 1];
        let prnu = (s_spatial - s_dark).max(0.0).sqrt() / (mu - mu_dark);
        let rel = (prnu - ccd.prnu).abs() / ccd.prnu;
        assert!(rel < 0.1, "PRNU {prnu} vs {} (rel {rel})", ccd.prnu);
    }

    #[test]
    fn fixed_patterns_are_per_camera_and_identical_across_frames() {
        let ccd = CcdModel::default();
        let a = prnu_pattern(&ccd, "camera", 32, 8);
        let b = prnu_pattern(&ccd, "camera", 32, 8);
        let c = prnu_pattern(&ccd, "camera2", 32, 8);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().any(|&g| (g - 1.0).abs() > 1e-4));
    }

    #[test]
    fn output_is_identical_across_thread_counts() {
        let model = CameraModel {
            width_px: 96,
            height_px: 64,
            ..CameraModel::default()
        };
        let mut frame = flat_frame(96, 64, 0.5);
        for (i, v) in frame.irradiance.iter_mut().enumerate() {
            *v = (i % 97) as f32 / 40.0;
        }
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| expose(&frame, &model, "camera", 42, false).unwrap())
        };
        let one = run(1);
        assert_eq!(one, run(3));
        assert_ne!(one, expose(&frame, &model, "camera", 43, false).unwrap());
    }

    #[test]
    fn ideal_is_noise_free_and_saturation_blooms_along_columns() {
        let mut model = CameraModel {
            width_px: 32,
            height_px: 32,
            ..CameraModel::default()
        };
        model.ccd.psf_sigma_px = 0.0;
        model.ccd.cos4_vignetting = false;
        let mut frame = flat_frame(32, 32, 0.05);
        let ideal = expose(&frame, &model, "c", 1, true).unwrap();
        assert!(ideal.pixels.iter().all(|&p| p == ideal.pixels[0]));
        // A 1-pixel source at 20× saturation: the charge runs up and down its column only.
        frame.irradiance[16 * 32 + 10] = 60.0;
        let img = expose(&frame, &model, "c", 1, true).unwrap();
        let bg = ideal.pixels[0];
        assert_eq!(img.pixels[10 * 32 + 10], 255, "bloom reaches 6 rows above");
        assert_eq!(img.pixels[22 * 32 + 10], 255, "bloom reaches 6 rows below");
        assert_eq!(img.pixels[16 * 32 + 12], bg, "no horizontal spill");
    }

    #[test]
    fn smear_brightens_the_whole_column() {
        let mut model = CameraModel {
            width_px: 16,
            height_px: 64,
            ..CameraModel::default()
        };
        model.ccd = CcdModel {
            psf_sigma_px: 0.0,
            cos4_vignetting: false,
            smear_ratio: 0.05,
            read_noise_e: 0.0,
            prnu: 0.0,
            dsnu_e: 0.0,
            dark_current_e_per_s: 0.0,
            ..CcdModel::default()
        };
        let mut frame = flat_frame(16, 64, 0.0);
        for y in 20..40 {
            frame.irradiance[y * 16 + 5] = 50.0;
        }
        let e = electrons(&frame, &model, &model.ccd, "c", 3).unwrap();
        assert!(
            e[2 * 16 + 5] > 100.0,
            "smear above the source: {}",
            e[2 * 16 + 5]
        );
        assert!(
            e[2 * 16 + 6] < 1.0,
            "neighbouring column is dark: {}",
            e[2 * 16 + 6]
        );
    }

    #[test]
    fn vignetting_darkens_corners_by_cos4() {
        let model = CameraModel {
            ccd: CcdModel::default().idealised(),
            ..CameraModel::default()
        };
        let frame = flat_frame(720, 576, 0.3);
        let e = electrons(&frame, &model, &model.ccd, "c", 0).unwrap();
        let centre = e[287 * 720 + 359];
        let corner = e[0];
        let xn = (0.0 - 359.5) / model.fx_px();
        let yn = (0.0 - 287.5) / model.fy_px();
        let expected = (1.0 / (1.0 + xn * xn + yn * yn)).powi(2);
        let ratio = corner / centre;
        assert!((ratio - expected).abs() < 2e-3, "{ratio} vs {expected}");
    }

    #[test]
    fn invalid_ccd_is_an_error() {
        let mut model = CameraModel::default();
        model.ccd.full_well_e = -1.0;
        let frame = flat_frame(16, 16, 0.1);
        let err = expose(&frame, &model, "c", 0, false)
            .unwrap_err()
            .to_string();
        assert!(err.contains("full_well_e"), "{err}");
    }
}
