//! The lidar's range noise, measured from the data — never taken from a simulator setting.
//!
//! Along one scan line a smooth surface's range is locally linear in the beam index, so the second difference
//! `r[k−1] − 2·r[k] + r[k+1]` of three adjacent beams' ranges is noise alone (the curvature of a plane seen
//! over two 0.25° steps is a fraction of a millimetre) with standard deviation `σ·√6` for independent
//! noise. Its robust scale (1.4826·MAD, so edges, range jumps and mixed echoes fall out) over every triple of
//! one scan is that scan's `σ`. Applied to a frame's averaged scan it measures the averaged noise, `σ/√S` for
//! `S` scans, directly.

use std::collections::BTreeMap;

use super::input::ScanPoint;
use crate::rig::LidarDatasheet;
use crate::stats::upper_median;

/// Fewer triples than this and a scan's noise is not estimated.
pub(crate) const MIN_TRIPLES: usize = 30;
/// Triples whose second difference exceeds this are not the same smooth surface (before the robust scale; a
/// bound well above any lidar's noise, so it does not clip the distribution the scale is read from).
pub(crate) const MAX_SECOND_DIFFERENCE_M: f64 = 2.0;

/// 1σ of one return's range in `points` (the first echo of every beam), or `None` with too few triples.
pub fn range_sigma(points: &[ScanPoint], sheet: &LidarDatasheet) -> Option<f64> {
    let mut by_line: BTreeMap<(u32, i64), f64> = BTreeMap::new();
    for p in points.iter().filter(|p| p.echo == 0) {
        by_line.insert((p.layer, sheet.beam_index(p.azimuth_deg)), p.range_m);
    }
    let mut d2 = Vec::new();
    for (&(layer, k), &r) in &by_line {
        let (Some(&a), Some(&b)) = (by_line.get(&(layer, k - 1)), by_line.get(&(layer, k + 1)))
        else {
            continue;
        };
        let d = a - 2.0 * r + b;
        if d.abs() < MAX_SECOND_DIFFERENCE_M {
            d2.push(d.abs());
        }
    }
    if d2.len() < MIN_TRIPLES {
        return None;
    }
    upper_median(d2).map(|m| 1.4826 * m / 6f64.sqrt())
}

/// The datasheet's range σ: its accuracy and its resolution (uniform, step²/12) combined.
pub(crate) fn datasheet_sigma(sheet: &LidarDatasheet) -> f64 {
    let q = sheet.range_resolution_m;
    (sheet.range_accuracy_m.powi(2) + q * q / 12.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    fn sheet() -> LidarDatasheet {
        LidarDatasheet::default()
    }

    /// A wall 10 m ahead and a box 3 m in front of part of it, ranges with noise `sigma`.
    fn scan(sigma: f64, seed: u64) -> Vec<ScanPoint> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        for layer in 0..4u32 {
            for k in 0..200 {
                let az = -25.0 + 0.25 * f64::from(k);
                let wall = 10.0 / az.to_radians().cos();
                let r = if (40..60).contains(&k) { 7.0 } else { wall };
                let noise: f64 = rng.sample(StandardNormal);
                let range_m = r + sigma * noise;
                out.push(ScanPoint {
                    xyz: [
                        range_m * az.to_radians().cos(),
                        range_m * az.to_radians().sin(),
                        0.0,
                    ],
                    intensity: 0.5,
                    layer,
                    echo: 0,
                    azimuth_deg: az,
                    elevation_deg: 0.0,
                    range_m,
                });
            }
        }
        out
    }

    #[test]
    fn the_noise_of_a_scan_is_measured_within_ten_percent_through_range_jumps() {
        for (sigma, seed) in [(0.03, 1), (0.006, 2), (0.1, 3)] {
            let s = range_sigma(&scan(sigma, seed), &sheet()).unwrap_or(f64::NAN);
            assert!((s / sigma - 1.0).abs() < 0.1, "σ {sigma}: measured {s}");
        }
    }

    #[test]
    fn a_noise_free_plane_measures_next_to_nothing_and_a_short_scan_nothing() {
        // A plane's own curvature over two 0.25° steps: a fraction of a millimetre.
        let s = range_sigma(&scan(0.0, 0), &sheet()).unwrap_or(f64::NAN);
        assert!(s < 5e-4, "{s}");
        assert_eq!(range_sigma(&scan(0.03, 0)[..20], &sheet()), None);
        assert!((datasheet_sigma(&sheet()) - (0.01f64 + 0.0016 / 12.0).sqrt()).abs() < 1e-12);
    }
}
