//! Several scans of a static frame averaged beam by beam into one (the paper's "多次测量求平均", taken down
//! to the single return).
//!
//! The targets stand still while a lidar records `scans_per_frame` consecutive scans; each return is the
//! same beam on the same surface with fresh range noise. Per layer and beam (the beam from the azimuth, so
//! recordings without a `beam` field work too), the returns of all scans are sorted by range and split into
//! echoes wherever two neighbours differ by more than half the datasheet's echo separation. An echo seen in at
//! least half the scans becomes one return with the mean of every float field (position, intensity, angles,
//! range); rarer ones (dropouts' neighbours, flicker at an edge) are dropped. A file with one scan passes
//! through untouched.
//!
//! The averaged range noise is the single-scan noise over √S; the steps measure it on the averaged scan
//! ([`super::noise`]).

use std::collections::BTreeMap;

use crate::dataset::pcd::PcdPoint;
use crate::rig::LidarDatasheet;

/// An echo must appear in at least this fraction of the scans to be kept.
pub(crate) const MIN_SCAN_FRACTION: f64 = 0.5;
/// Returns of one beam closer in range than this fraction of `echo_separation_m` are the same echo.
pub(crate) const SAME_ECHO_FRACTION: f64 = 0.5;

/// Number of distinct scans in `points`.
pub(crate) fn scan_count(points: &[PcdPoint]) -> usize {
    let mut ids: Vec<u16> = points.iter().map(|p| p.scan).collect();
    ids.sort_unstable();
    ids.dedup();
    ids.len()
}

/// One averaged scan from the returns of every scan of a frame (ordered by layer, beam, echo).
pub fn average_scans(points: &[PcdPoint], sheet: &LidarDatasheet) -> Vec<PcdPoint> {
    let scans = scan_count(points);
    if scans <= 1 {
        return points.to_vec();
    }
    let beam_of = |p: &PcdPoint| sheet.beam_index(p.azimuth_deg);
    let mut by_beam: BTreeMap<(u8, i64), Vec<&PcdPoint>> = BTreeMap::new();
    for p in points {
        by_beam.entry((p.layer, beam_of(p))).or_default().push(p);
    }
    let gap = SAME_ECHO_FRACTION * sheet.echo_separation_m;
    let min_count = (MIN_SCAN_FRACTION * scans as f64).ceil() as usize;
    let mut out = Vec::new();
    for mut returns in by_beam.into_values() {
        returns.sort_by(|a, b| a.range_m.total_cmp(&b.range_m));
        let mut echo = 0u8;
        let mut start = 0;
        while start < returns.len() {
            let mut end = start + 1;
            while end < returns.len() && returns[end].range_m - returns[end - 1].range_m <= gap {
                end += 1;
            }
            let group = &returns[start..end];
            start = end;
            if group.len() < min_count {
                continue;
            }
            let n = group.len() as f64;
            let mean = |f: fn(&PcdPoint) -> f64| group.iter().map(|p| f(p)).sum::<f64>() / n;
            let first = group[0];
            out.push(PcdPoint {
                x: mean(|p| p.x),
                y: mean(|p| p.y),
                z: mean(|p| p.z),
                intensity: mean(|p| p.intensity),
                echo,
                scan: 0,
                azimuth_deg: mean(|p| p.azimuth_deg),
                elevation_deg: mean(|p| p.elevation_deg),
                range_m: mean(|p| p.range_m),
                ..*first
            });
            echo = echo.saturating_add(1);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(scan: u16, layer: u8, azimuth_deg: f64, range_m: f64, intensity: f64) -> PcdPoint {
        let a = azimuth_deg.to_radians();
        PcdPoint {
            x: range_m * a.cos(),
            y: range_m * a.sin(),
            z: 0.0,
            intensity,
            layer,
            echo: 0,
            beam: 0,
            scan,
            azimuth_deg,
            elevation_deg: 0.0,
            range_m,
            target: 0,
        }
    }

    #[test]
    fn one_scan_passes_through_untouched() {
        let pts = vec![point(0, 0, 1.0, 5.0, 0.5), point(0, 0, 1.0, 5.7, 0.2)];
        assert_eq!(average_scans(&pts, &crate::rig::tests::lidar()), pts);
    }

    #[test]
    fn each_echo_is_averaged_over_the_scans_that_saw_it() {
        let model = crate::rig::tests::lidar();
        let mut pts = Vec::new();
        // Beam at 0°: a near echo in all four scans, a far echo in one (dropped).
        for (s, r) in [5.00, 5.04, 4.96, 5.08].iter().enumerate() {
            pts.push(point(s as u16, 1, 0.0, *r, 0.8 + 0.01 * s as f64));
        }
        pts.push(point(2, 1, 0.0, 9.0, 0.3));
        // Beam at 0.25°, layer 1: two echoes 1 m apart, each in three of four scans.
        for s in 0..3u16 {
            pts.push(point(s, 1, 0.25, 6.0, 0.4));
            pts.push(point(s + 1, 1, 0.25, 7.0 + 0.01 * f64::from(s), 0.4));
        }
        let avg = average_scans(&pts, &model);
        assert_eq!(avg.len(), 3, "{avg:?}");
        assert!((avg[0].range_m - 5.02).abs() < 1e-12);
        assert!((avg[0].x - 5.02).abs() < 1e-12);
        assert!((avg[0].intensity - 0.815).abs() < 1e-12);
        assert_eq!((avg[1].echo, avg[2].echo), (0, 1));
        assert!((avg[1].range_m - 6.0).abs() < 1e-12);
        assert!((avg[2].range_m - 7.01).abs() < 1e-12);
        assert!(avg.iter().all(|p| p.layer == 1 && p.scan == 0));
    }
}
