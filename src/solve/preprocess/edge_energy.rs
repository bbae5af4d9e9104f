//! Target 1's chord ends from the echo energy of the beams near each end: a uniform footprint of the
//! datasheet's divergences across the slanted edge ([`edge_from_coverage`]), and the weight of a chord end
//! by its σ.

use super::*;

/// A beam's footprint against a straight target edge, in angle: a uniform box `horizontal_deg` wide (azimuth)
/// and `vertical_deg` tall (elevation), and the edge's sideways shift per unit of elevation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    pub horizontal_deg: f64,
    pub vertical_deg: f64,
    pub edge_slope: f64,
}

/// Which end of a chord: the target lies above (`Low`) or below (`High`) the edge's azimuth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeSide {
    Low,
    High,
}

/// A chord end's azimuth and its 1σ, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeEstimate {
    pub azimuth_deg: f64,
    pub sigma_deg: f64,
}

/// 1σ of an edge pinned by a partly filled beam, degrees: the continuous footprint sheet against a real
/// (or sub-ray-sampled) beam.
pub const EDGE_MODEL_SIGMA_DEG: f64 = 0.005;
/// Lines of sight more oblique than this to the chord are clamped (the along-chord σ grows as 1/sin).
pub(super) const MIN_SIN_SIGHT: f64 = 0.05;

/// A filled beam's intensity along a chord with its incidence `cos θ` divided out (the reflectivity and any trend
/// a real target has), `a + b·azimuth`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct FilledIntensity {
    a: f64,
    b: f64,
}

impl FilledIntensity {
    pub(super) fn at(&self, azimuth_deg: f64) -> f64 {
        self.a + self.b * azimuth_deg
    }
}

/// Least-squares line through `(azimuth, intensity / cos θ)` of filled beams; a constant (the median) from
/// fewer than three; `None` from none.
pub(super) fn filled_intensity(filled: &[(f64, f64)]) -> Option<FilledIntensity> {
    if filled.is_empty() {
        return None;
    }
    if filled.len() < 3 {
        return Some(FilledIntensity {
            a: median(filled.iter().map(|p| p.1).collect()),
            b: 0.0,
        });
    }
    let n = filled.len() as f64;
    let (ma, mi) = (
        filled.iter().map(|p| p.0).sum::<f64>() / n,
        filled.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = filled.iter().map(|p| (p.0 - ma).powi(2)).sum();
    let sxy: f64 = filled.iter().map(|p| (p.0 - ma) * (p.1 - mi)).sum();
    let b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    Some(FilledIntensity { a: mi - b * ma, b })
}

/// A beam within this of filled (or of empty) counts as filled (empty): a filled beam's intensity is known to
/// about a percent from the chord's trend.
pub const FILLED_FRACTION_TOLERANCE: f64 = 0.02;
/// Summed filled fractions within this of each other count as equal.
const COVERAGE_TOLERANCE: f64 = 0.01;

/// A beam's filled fraction from its intensity ratio, clamped to [0, 1] and snapped to 0 or 1 within
/// [`FILLED_FRACTION_TOLERANCE`].
pub(super) fn snap_fraction(ratio: f64) -> f64 {
    let f = ratio.clamp(0.0, 1.0);
    if f >= 1.0 - FILLED_FRACTION_TOLERANCE {
        1.0
    } else if f <= FILLED_FRACTION_TOLERANCE {
        0.0
    } else {
        f
    }
}

/// Vertical integration steps of [`Footprint::covered`].
const FOOTPRINT_ROWS: usize = 64;

impl Footprint {
    /// Width, degrees of azimuth, over which a beam passes from empty to filled as it crosses the edge.
    pub(crate) fn transition_deg(&self) -> f64 {
        self.horizontal_deg + self.edge_slope.abs() * self.vertical_deg
    }

    /// Fraction of the footprint of the beam at `beam_az_deg` that falls on the target, whose edge crosses the
    /// beam's centre row at `edge_az_deg`.
    pub fn covered(&self, side: EdgeSide, beam_az_deg: f64, edge_az_deg: f64) -> f64 {
        let h = self.horizontal_deg.max(1e-9);
        let rows = if self.vertical_deg > 0.0 {
            FOOTPRINT_ROWS
        } else {
            1
        };
        let mut sum = 0.0;
        for j in 0..rows {
            let b = ((j as f64 + 0.5) / rows as f64 - 0.5) * self.vertical_deg;
            let inside = match side {
                EdgeSide::High => edge_az_deg + self.edge_slope * b - beam_az_deg,
                EdgeSide::Low => beam_az_deg - edge_az_deg - self.edge_slope * b,
            };
            sum += (inside / h + 0.5).clamp(0.0, 1.0);
        }
        sum / rows as f64
    }
}

/// Sub-step chord end from the echo energy of every beam near it: the edge azimuth at which the footprint
/// sheet's covered fractions sum to the measured ones (`coverage`: beam index → intensity over the chord's
/// median). Matching the sum, not one partial beam, keeps the estimate unbiased when the footprint is wider
/// than the azimuth step (a tall beam across a slanted edge). Beams missing inside the chord (dropouts) are left
/// out of both sums; beams past the end without a return count as empty.
pub fn edge_from_coverage(
    coverage: &BTreeMap<i64, f64>,
    first_beam: i64,
    last_beam: i64,
    side: EdgeSide,
    footprint: &Footprint,
    step_deg: f64,
    azimuth_of: impl Fn(i64) -> f64,
) -> EdgeEstimate {
    let reach = (footprint.transition_deg() / step_deg).ceil() as i64 + 1;
    let half = (last_beam - first_beam) / 2;
    let (from, to) = match side {
        EdgeSide::High => (
            (last_beam - reach - 1).max(last_beam - half),
            last_beam + reach,
        ),
        EdgeSide::Low => (
            first_beam - reach,
            (first_beam + reach + 1).min(first_beam + half),
        ),
    };
    let beams: Vec<(f64, f64)> = (from..=to)
        .filter_map(|b| match coverage.get(&b) {
            Some(&f) => Some((azimuth_of(b), f)),
            None if b > last_beam || b < first_beam => Some((azimuth_of(b), 0.0)),
            None => None,
        })
        .collect();
    let measured: f64 = beams.iter().map(|(_, f)| f).sum();
    let predicted = |e: f64| -> f64 {
        beams
            .iter()
            .map(|&(az, _)| footprint.covered(side, az, e))
            .sum()
    };
    let margin = footprint.transition_deg() + step_deg;
    let (lo, hi) = (azimuth_of(from) - margin, azimuth_of(to) + margin);
    // `predicted` rises with e at the high end and falls at the low end. When no beam is partly filled the
    // sums match over a whole interval (the edge lies somewhere in the gap between two footprints): take its
    // middle, found as the two ends of the set where |predicted − measured| ≤ tolerance.
    let below = |e: f64| {
        let p = predicted(e);
        if side == EdgeSide::High {
            p < measured - COVERAGE_TOLERANCE
        } else {
            p > measured + COVERAGE_TOLERANCE
        }
    };
    let above = |e: f64| {
        let p = predicted(e);
        if side == EdgeSide::High {
            p > measured + COVERAGE_TOLERANCE
        } else {
            p < measured - COVERAGE_TOLERANCE
        }
    };
    let bisect = |pred: &dyn Fn(f64) -> bool| {
        // The first e at which `pred` turns false (`pred` true at lo, false at hi).
        let (mut a, mut b) = (lo, hi);
        for _ in 0..60 {
            let mid = 0.5 * (a + b);
            if pred(mid) {
                a = mid;
            } else {
                b = mid;
            }
        }
        0.5 * (a + b)
    };
    let start = bisect(&below);
    let end = bisect(&|e| !above(e));
    EdgeEstimate {
        azimuth_deg: 0.5 * (start + end),
        sigma_deg: ((end - start).powi(2) / 12.0 + EDGE_MODEL_SIGMA_DEG.powi(2)).sqrt(),
    }
}

/// Bounds of a chord end's weight ([`chord_end_weight`]).
pub const CHORD_END_WEIGHT_RANGE: [f64; 2] = [0.05, 20.0];

/// Weight of a chord end's row against rows of σ `reference_sigma_m`: `reference / σ_end` within
/// [`CHORD_END_WEIGHT_RANGE`], 1 for an end without a σ (`Chord::edge_sigma_m` of 0). Step 1's exact tilt
/// model weighs the ends' along-the-base rows against its in-plane rows with it, the joint model its edge rows.
pub fn chord_end_weight(reference_sigma_m: f64, end_sigma_m: f64) -> f64 {
    if end_sigma_m > 0.0 {
        (reference_sigma_m / end_sigma_m)
            .clamp(CHORD_END_WEIGHT_RANGE[0], CHORD_END_WEIGHT_RANGE[1])
    } else {
        1.0
    }
}
