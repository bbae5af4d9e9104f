//! Lidar preprocessing (the paper's §3.1.1 and §3.2, fig. 9–10, 13–16): pick each logged target's returns near
//! its approximate position, segment them by range discontinuities along each scan line, fit lines robustly
//! (RANSAC + least squares, so mixed edge echoes and stray returns fall out) and extract
//! * target 1: per layer the regression points p_a (near) and p_b (far) — the fitted line at the first and
//!   last beam on the target (the paper's "回归点") — and the sub-step chord ends from the echo energy of the
//!   beams near each end ([`edge_from_coverage`]: a uniform footprint of the datasheet's divergences across the
//!   slanted edge; the middle of the gap between the last filled and the first empty footprint when no beam
//!   is partly filled; halfway to the first missing beam without intensities to measure against);
//! * target 2: the two face lines in the levelled frame and their intersection p_c* (eq. 16's input).

use std::collections::BTreeMap;

use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};

use super::input::{LidarScan, ScanPoint};
use super::lines::{closest_on_line_to_ray, fit_line2, fit_line3, intersect, ransac_line2, Ransac};
use super::v_template::{fit_v_template, heading_from_lines, VTemplateFit};
use crate::geometry::{beam_direction, rot_z, RigidTransform};
use crate::rig::{LidarDatasheet, TriangleTarget, VCornerTarget};
use crate::stats::upper_median;

/// Returns farther than this from the logged position (beyond the target's own extent) are not the target:
/// the log is good to ±0.5 m and the nominal yaw to ±2.5° (5° rounding) — at 20 m that is 0.9 m.
pub const SEARCH_MARGIN_M: f64 = 1.5;
/// A found target's reference point (triangle: its chords' middle; V: its apex) must lie within
/// `ASSOCIATION_MARGIN_M + ASSOCIATION_MARGIN_PER_M · range` of its logged position (the log's ±0.5 m, the
/// nominal pose's few degrees): otherwise the returns are another target's, and are not fitted.
pub const ASSOCIATION_MARGIN_M: f64 = 0.6;
pub const ASSOCIATION_MARGIN_PER_M: f64 = 0.05;
/// Adjacent returns of one scan line whose ranges differ by more than this are different objects.
pub const RANGE_JUMP_M: f64 = 0.35;
/// Beams this far apart (in azimuth steps) still belong to one run: a single dropped return (a dropout, a
/// too-weak echo) must not split a target's chord in two and shorten it.
pub const MAX_BEAM_GAP: i64 = 2;
/// A scan line needs this many returns on a target to count.
pub const MIN_POINTS_PER_LAYER: usize = 4;
/// Target 1 needs this many scan lines across it.
pub const MIN_CHORDS: usize = 2;
/// A chord may exceed the base by this factor (sub-step ends reach half a step beyond the last return).
pub const CHORD_MAX_FACTOR: f64 = 1.15;
/// Inlier band of the line fits: this many range-noise σ (noise and quantisation combined), plus a floor.
pub const INLIER_SIGMAS: f64 = 3.0;
pub const INLIER_FLOOR_M: f64 = 0.005;
/// RANSAC iterations (exhaustive over pairs when fewer pairs exist).
pub const RANSAC_ITERATIONS: usize = 400;
/// Beams this close to a chord's end are left out of the filled-beam intensity fit (they may be partly filled).
pub const EDGE_CLEARANCE_BEAMS: i64 = 2;
/// Rounds of reassigning target 2's returns to the nearer face before the final fits.
pub const REASSIGN_ROUNDS: usize = 3;
/// Target 2's two faces must meet at the nominal opening to within this.
pub const V_OPENING_TOLERANCE_DEG: f64 = 20.0;
/// Returns below this height are ground: with the nominal tilt (first pass over target 1) and in the levelled
/// frame (second pass over target 1, and target 2), where the targets are crossed around the lidar's own height.
pub const GROUND_CLEARANCE_NOMINAL_M: f64 = 0.05;
pub const GROUND_CLEARANCE_LEVELLED_M: f64 = 0.1;
/// Inlier band of target 1's plane across all layers (the plane is not vertical in the tilted lidar frame).
pub const PLANE_BAND_M: f64 = 0.03;

/// Why a logged target gave no observation in a scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum NotFound {
    NoReturnsNearLoggedPosition,
    /// The returns found near the logged position belong to something this far from it (another target).
    FarFromLoggedPosition {
        distance_m: f64,
    },
    TooFewScanLines {
        found: usize,
    },
    NoTwoFaces,
    FacesNotAtOpening {
        angle_deg: f64,
    },
}

impl std::fmt::Display for NotFound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NotFound::NoReturnsNearLoggedPosition => {
                write!(f, "no returns near the logged position")
            }
            NotFound::FarFromLoggedPosition { distance_m } => write!(
                f,
                "the returns found are {distance_m:.2} m from the logged position: another target's, not this one's"
            ),
            NotFound::TooFewScanLines { found } => {
                write!(f, "only {found} scan line(s) cross the target")
            }
            NotFound::NoTwoFaces => write!(f, "two face lines could not be fitted"),
            NotFound::FacesNotAtOpening { angle_deg } => {
                write!(f, "fitted faces meet at {angle_deg:.1}°")
            }
        }
    }
}

/// One scan line across target 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chord {
    pub layer: u32,
    /// Regression points (lidar frame): the fitted line at the first / last beam on the target, near first.
    pub p_a: [f64; 3],
    pub p_b: [f64; 3],
    /// Sub-step chord ends (lidar frame), same order.
    pub edge_a: [f64; 3],
    pub edge_b: [f64; 3],
    /// 1σ of each chord end along the chord, metres: a few millimetres where a partly filled beam pins the
    /// edge, the width of the gap between two footprints over √12 where none does.
    #[serde(default)]
    pub edge_sigma_m: [f64; 2],
    /// Inlier returns on the target, lidar frame.
    #[serde(skip)]
    pub interior: Vec<[f64; 3]>,
    pub beams: usize,
}

/// Target 1 in one scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TriangleObservation {
    pub chords: Vec<Chord>,
}

/// Target 2 in one scan, in the levelled frame (eq. 16's p_c*).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VObservation {
    /// The apex used: the template's with [`VFit::Template`], else the two lines' intersection.
    pub apex_levelled: [f64; 2],
    /// The two face lines' intersection (the paper's p_c*).
    pub two_line_apex_levelled: [f64; 2],
    pub template: Option<VTemplateFit>,
    pub face_rms_m: [f64; 2],
    pub face_points: [usize; 2],
    pub opening_deg: f64,
}

fn inlier_band(scan: &LidarScan, sheet: &LidarDatasheet) -> f64 {
    INLIER_SIGMAS * scan.range_sigma(sheet) + INLIER_FLOOR_M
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

fn to_vec(p: &ScanPoint) -> DVec3 {
    DVec3::from_array(p.xyz)
}

/// Returns within `radius` of the logged `[x, y]` (nominal vehicle frame), above the ground.
fn near(
    scan: &LidarScan,
    vehicle_from_lidar: &RigidTransform,
    xy: [f64; 2],
    radius: f64,
    bottom: f64,
    top: f64,
) -> Vec<ScanPoint> {
    let c = DVec2::from_array(xy);
    scan.points
        .iter()
        .filter(|p| {
            let v = vehicle_from_lidar.transform_point(to_vec(p));
            v.truncate().distance(c) <= radius && v.z > bottom && v.z < top
        })
        .copied()
        .collect()
}

/// The nominal pose with its roll/pitch replaced by a levelled-frame estimate: `Rz(nominal yaw)·L`.
pub fn levelled_vehicle_pose(
    vehicle_from_lidar: &RigidTransform,
    levelled_from_lidar: &DMat3,
) -> RigidTransform {
    RigidTransform::new(
        rot_z(vehicle_from_lidar.rpy()[2]) * *levelled_from_lidar,
        vehicle_from_lidar.translation,
    )
}

fn beam_index(sheet: &LidarDatasheet, azimuth_deg: f64) -> i64 {
    sheet.beam_index(azimuth_deg)
}

/// Split one scan line's returns into runs of adjacent beams without range jumps; every echo is a node, two
/// nodes join when their beams are at most [`MAX_BEAM_GAP`] steps apart (one missing return bridged) and their
/// ranges within [`RANGE_JUMP_M`].
fn segments(sheet: &LidarDatasheet, pts: &[ScanPoint]) -> Vec<Vec<ScanPoint>> {
    let n = pts.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        let mut j = i;
        while p[j] != r {
            let next = p[j];
            p[j] = r;
            j = next;
        }
        r
    }
    let beams: Vec<i64> = pts
        .iter()
        .map(|p| beam_index(sheet, p.azimuth_deg))
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| beams[i]);
    for (oi, &i) in order.iter().enumerate() {
        for &j in &order[oi + 1..] {
            if beams[j] - beams[i] > MAX_BEAM_GAP {
                break;
            }
            if beams[j] != beams[i] && (pts[i].range_m - pts[j].range_m).abs() < RANGE_JUMP_M {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                parent[a] = b;
            }
        }
    }
    let mut groups: BTreeMap<usize, Vec<ScanPoint>> = BTreeMap::new();
    for (i, p) in pts.iter().enumerate() {
        let r = find(&mut parent, i);
        groups.entry(r).or_default().push(*p);
    }
    groups.into_values().collect()
}

/// Target 1 (eq. 9's inputs) from one scan. `vehicle_from_lidar` is the nominal pose.
pub fn find_triangle(
    scan: &LidarScan,
    sheet: &LidarDatasheet,
    vehicle_from_lidar: &RigidTransform,
    approx_xy: [f64; 2],
    dims: &TriangleTarget,
    ground_clearance_m: f64,
    seed: u64,
) -> Result<TriangleObservation, NotFound> {
    let radius = 0.5 * dims.base_m + SEARCH_MARGIN_M;
    let all = near(
        scan,
        vehicle_from_lidar,
        approx_xy,
        radius,
        f64::NEG_INFINITY,
        dims.height_m + SEARCH_MARGIN_M,
    );
    if all.is_empty() {
        return Err(NotFound::NoReturnsNearLoggedPosition);
    }
    // Drop whole runs that lie on the ground (a cut-off run would move the chord's ends).
    let height = |p: &ScanPoint| vehicle_from_lidar.transform_point(to_vec(p)).z;
    let mut by_layer: BTreeMap<u32, Vec<ScanPoint>> = BTreeMap::new();
    for p in all {
        by_layer.entry(p.layer).or_default().push(p);
    }
    let mut pts = Vec::new();
    for lp in by_layer.values() {
        for seg in segments(sheet, lp) {
            if median(seg.iter().map(height).collect()) > ground_clearance_m {
                pts.extend(seg);
            }
        }
    }
    let band = inlier_band(scan, sheet);
    // The target's plane: a line in x–y shared by every layer (the ground is hit by one layer at a time).
    let xy: Vec<DVec2> = pts.iter().map(|p| to_vec(p).truncate()).collect();
    let groups: Vec<u32> = pts.iter().map(|p| p.layer).collect();
    let cfg = Ransac {
        iterations: RANSAC_ITERATIONS,
        inlier_distance: band,
        min_inliers: MIN_POINTS_PER_LAYER,
        seed,
    };
    // The plane leans by the unknown tilt in the lidar frame: layers 8 cm apart shift by a few millimetres.
    let plane_cfg = Ransac {
        inlier_distance: band.max(PLANE_BAND_M),
        ..cfg
    };
    let Some((_, plane_inliers)) = ransac_line2(&xy, Some(&groups), &plane_cfg) else {
        return Err(NotFound::TooFewScanLines { found: 0 });
    };
    let mut by_layer: BTreeMap<u32, Vec<ScanPoint>> = BTreeMap::new();
    for &k in &plane_inliers {
        by_layer.entry(pts[k].layer).or_default().push(pts[k]);
    }
    let mut chords = Vec::new();
    for (layer, lp) in by_layer {
        // One run of adjacent beams: the target's chord.
        let Some(seg) = nearest_segment(segments(sheet, &lp), vehicle_from_lidar, approx_xy) else {
            continue;
        };
        let xy: Vec<DVec2> = seg.iter().map(|p| to_vec(p).truncate()).collect();
        let cfg = Ransac {
            seed: seed ^ u64::from(layer),
            ..cfg
        };
        let Some((_, inliers)) = ransac_line2(&xy, None, &cfg) else {
            continue;
        };
        let inl: Vec<ScanPoint> = inliers.iter().map(|&k| seg[k]).collect();
        let Some(line) = fit_line3(&inl.iter().map(to_vec).collect::<Vec<_>>()) else {
            continue;
        };
        let elevation =
            (inl.iter().map(|p| p.elevation_deg).sum::<f64>() / inl.len() as f64).to_radians();
        let (Some(first), Some(last)) = (
            inl.iter()
                .min_by(|a, b| a.azimuth_deg.total_cmp(&b.azimuth_deg)),
            inl.iter()
                .max_by(|a, b| a.azimuth_deg.total_cmp(&b.azimuth_deg)),
        ) else {
            continue;
        };
        let beams = (beam_index(sheet, last.azimuth_deg) - beam_index(sheet, first.azimuth_deg) + 1)
            as usize;
        let first_beam = beam_index(sheet, first.azimuth_deg);
        let last_beam = beam_index(sheet, last.azimuth_deg);
        // A run that stops at the edge of the scan field or behind a nearer object is cut, not ended by the
        // triangle: its width is not the chord's (a cut end read as an edge once tilted a lidar by 0.5°).
        if chord_is_cut(
            sheet,
            scan,
            layer,
            (first_beam, first.range_m),
            (last_beam, last.range_m),
        ) {
            continue;
        }
        // A filled beam's intensity, ρ·cos θ, drifts along an oblique chord: fit it as a line in azimuth
        // over the beams clear of both ends, and measure each beam's filled fraction against that.
        let clear = EDGE_CLEARANCE_BEAMS;
        let filled: Vec<(f64, f64)> = inl
            .iter()
            .filter(|p| {
                let b = beam_index(sheet, p.azimuth_deg);
                p.intensity > 0.0 && b >= first_beam + clear && b <= last_beam - clear
            })
            .map(|p| (p.azimuth_deg, p.intensity))
            .collect();
        let reference = filled_intensity(&filled);
        let coverage: BTreeMap<i64, f64> = seg
            .iter()
            .filter_map(|p| {
                let full = reference?.at(p.azimuth_deg);
                (full > 0.0).then(|| {
                    (
                        beam_index(sheet, p.azimuth_deg),
                        snap_fraction(p.intensity / full),
                    )
                })
            })
            .collect();
        // The edge's slope across the beam footprint: at height z the chord is w_c·(1 − z/h_c) wide, so each
        // edge moves w_c/(2h_c) sideways per unit of height, foreshortened by the line of sight.
        let sin_sight = |az_deg: f64| {
            let ray = beam_direction(az_deg.to_radians(), elevation);
            line.direction.normalize().cross(ray).length()
        };
        let slope = 0.5 * dims.base_m / dims.height_m;
        let footprint = |az_deg: f64| Footprint {
            horizontal_deg: sheet.horizontal_divergence_deg,
            vertical_deg: sheet.vertical_divergence_deg,
            edge_slope: slope * sin_sight(az_deg),
        };
        // Without a filled beam's intensity to measure against, or where no beam near an end is partly filled
        // (pencil beams: the data contradict the datasheet's footprint), only the gap between two beams is
        // known.
        let reach = (footprint(first.azimuth_deg).transition_deg() / sheet.azimuth_step_deg).ceil()
            as i64
            + 1;
        let partly_filled = |end: i64| {
            (end - reach..=end + reach)
                .any(|b| coverage.get(&b).is_some_and(|&f| f > 0.0 && f < 1.0))
        };
        let idealised = reference.is_none();
        let azimuth_of = |b: i64| sheet.azimuth_min_deg + b as f64 * sheet.azimuth_step_deg;
        let step = sheet.azimuth_step_deg;
        let halfway = |az_deg: f64| EdgeEstimate {
            azimuth_deg: az_deg,
            sigma_deg: step / 12f64.sqrt(),
        };
        // Edge at the low-azimuth end: target on the high side of the edge.
        let low_edge = if idealised || !partly_filled(first_beam) {
            halfway(first.azimuth_deg - 0.5 * step)
        } else {
            edge_from_coverage(
                &coverage,
                first_beam,
                last_beam,
                EdgeSide::Low,
                &footprint(first.azimuth_deg),
                step,
                azimuth_of,
            )
        };
        let high_edge = if idealised || !partly_filled(last_beam) {
            halfway(last.azimuth_deg + 0.5 * step)
        } else {
            edge_from_coverage(
                &coverage,
                first_beam,
                last_beam,
                EdgeSide::High,
                &footprint(last.azimuth_deg),
                step,
                azimuth_of,
            )
        };
        // 1σ along the chord: the azimuth's, at the edge's range, stretched by the oblique line of sight.
        let along_sigma = |e: &EdgeEstimate, point: DVec3| {
            e.sigma_deg.to_radians() * point.length() / sin_sight(e.azimuth_deg).max(MIN_SIN_SIGHT)
        };
        let at = |az_deg: f64| {
            closest_on_line_to_ray(
                &line,
                DVec3::ZERO,
                beam_direction(az_deg.to_radians(), elevation),
            )
        };
        // A chord end on its ray (exact direction: the edge azimuth, the layer's elevation), at the range
        // where the ray passes the scan line's fit.
        let on_ray = |az_deg: f64| {
            let dir = beam_direction(az_deg.to_radians(), elevation);
            at(az_deg).map(|p| dir * p.dot(dir))
        };
        let (Some(r_first), Some(r_last), Some(e_low), Some(e_high)) = (
            at(first.azimuth_deg),
            at(last.azimuth_deg),
            on_ray(low_edge.azimuth_deg),
            on_ray(high_edge.azimuth_deg),
        ) else {
            continue;
        };
        let (s_low, s_high) = (
            along_sigma(&low_edge, e_low),
            along_sigma(&high_edge, e_high),
        );
        let (p_a, p_b, edge_a, edge_b, sigma_a, sigma_b) = if r_first.length() <= r_last.length() {
            (r_first, r_last, e_low, e_high, s_low, s_high)
        } else {
            (r_last, r_first, e_high, e_low, s_high, s_low)
        };
        chords.push(Chord {
            layer,
            p_a: p_a.to_array(),
            p_b: p_b.to_array(),
            edge_a: edge_a.to_array(),
            edge_b: edge_b.to_array(),
            edge_sigma_m: [sigma_a, sigma_b],
            interior: inl.iter().map(|p| p.xyz).collect(),
            beams,
        });
    }
    // A chord longer than the base is not this target (a ground arc, a wall).
    chords.retain(|c| {
        DVec3::from_array(c.edge_a).distance(DVec3::from_array(c.edge_b))
            <= CHORD_MAX_FACTOR * dims.base_m
    });
    if chords.len() < MIN_CHORDS {
        return Err(NotFound::TooFewScanLines {
            found: chords.len(),
        });
    }
    // The chords' middle is above the base midpoint (an isosceles triangle), the logged reference point.
    let middle = chords
        .iter()
        .map(|c| {
            vehicle_from_lidar
                .transform_point(0.5 * (DVec3::from_array(c.edge_a) + DVec3::from_array(c.edge_b)))
                .truncate()
        })
        .sum::<DVec2>()
        / chords.len() as f64;
    check_association(vehicle_from_lidar, middle, approx_xy)?;
    Ok(TriangleObservation { chords })
}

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
const MIN_SIN_SIGHT: f64 = 0.05;

/// A filled beam's intensity along a chord, `a + b·azimuth`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FilledIntensity {
    a: f64,
    b: f64,
}

impl FilledIntensity {
    fn at(&self, azimuth_deg: f64) -> f64 {
        self.a + self.b * azimuth_deg
    }
}

/// Least-squares line through `(azimuth, intensity)` of filled beams; a constant (the median) from fewer than
/// three; `None` from none.
fn filled_intensity(filled: &[(f64, f64)]) -> Option<FilledIntensity> {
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
fn snap_fraction(ratio: f64) -> f64 {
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
    pub fn transition_deg(&self) -> f64 {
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

/// Whether a run of beams of `layer`, from `(beam, range)` `first` to `last`, is cut rather than ended by its
/// target: it reaches the first or last beam of the scan field, or the beam just outside an end returns an echo
/// more than [`RANGE_JUMP_M`] nearer than that end (something stands in front of it).
fn chord_is_cut(
    sheet: &LidarDatasheet,
    scan: &LidarScan,
    layer: u32,
    first: (i64, f64),
    last: (i64, f64),
) -> bool {
    let last_of_field = sheet.beams_per_layer() as i64 - 1;
    if first.0 <= 0 || last.0 >= last_of_field {
        return true;
    }
    scan.points.iter().filter(|p| p.layer == layer).any(|p| {
        let b = beam_index(sheet, p.azimuth_deg);
        (b == first.0 - 1 && p.range_m < first.1 - RANGE_JUMP_M)
            || (b == last.0 + 1 && p.range_m < last.1 - RANGE_JUMP_M)
    })
}

/// A target found at `found` (vehicle frame) is the logged one at `logged` only within the association margin.
fn check_association(
    vehicle_from_lidar: &RigidTransform,
    found: DVec2,
    logged: [f64; 2],
) -> Result<(), NotFound> {
    let logged = DVec2::from_array(logged);
    let range = logged.distance(vehicle_from_lidar.translation.truncate());
    let distance_m = found.distance(logged);
    if distance_m > ASSOCIATION_MARGIN_M + ASSOCIATION_MARGIN_PER_M * range {
        return Err(NotFound::FarFromLoggedPosition { distance_m });
    }
    Ok(())
}

/// Of the runs with at least [`MIN_POINTS_PER_LAYER`] returns, the one whose centroid (vehicle frame) is
/// nearest the logged position — another target or clutter may share the search disc.
fn nearest_segment(
    segs: Vec<Vec<ScanPoint>>,
    vehicle_from_lidar: &RigidTransform,
    xy: [f64; 2],
) -> Option<Vec<ScanPoint>> {
    let c = DVec2::from_array(xy);
    let dist = |s: &Vec<ScanPoint>| {
        let m = s
            .iter()
            .map(|p| vehicle_from_lidar.transform_point(to_vec(p)).truncate())
            .sum::<DVec2>()
            / s.len() as f64;
        m.distance(c)
    };
    segs.into_iter()
        .filter(|s| s.len() >= MIN_POINTS_PER_LAYER)
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))
}

/// The upper median ([`upper_median`]), 0 for no values.
fn median(v: Vec<f64>) -> f64 {
    upper_median(v).unwrap_or(0.0)
}

/// How target 2's apex is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VFit {
    /// The two face lines' intersection (the paper's eq. 16 input).
    TwoLines,
    /// The rigid template of known opening and face width, started from the two lines (see `v_template`).
    Template,
}

/// Target 2 from one scan: both faces' lines in the levelled frame `levelled_from_lidar` (eq. 8 with the
/// step-1 roll and pitch) and their intersection, the apex p_c* of eq. 16; with [`VFit::Template`] the apex
/// of the V template fitted to every layer's returns, started from there.
#[allow(clippy::too_many_arguments)]
pub fn find_v(
    scan: &LidarScan,
    sheet: &LidarDatasheet,
    vehicle_from_lidar: &RigidTransform,
    levelled_from_lidar: &DMat3,
    approx_xy: [f64; 2],
    dims: &VCornerTarget,
    seed: u64,
    fit: VFit,
) -> Result<VObservation, NotFound> {
    let radius = dims.face_width_m + SEARCH_MARGIN_M;
    // Heights from the levelled frame (step 1 done): ground returns beyond ~10 m would otherwise pass as faces.
    let levelled_pose = levelled_vehicle_pose(vehicle_from_lidar, levelled_from_lidar);
    let pts = near(
        scan,
        &levelled_pose,
        approx_xy,
        radius,
        f64::NEG_INFINITY,
        dims.height_m + SEARCH_MARGIN_M,
    );
    if pts.is_empty() {
        return Err(NotFound::NoReturnsNearLoggedPosition);
    }
    // Keep the segments of each scan line that are long enough to be a face.
    let mut by_layer: BTreeMap<u32, Vec<ScanPoint>> = BTreeMap::new();
    for p in pts {
        by_layer.entry(p.layer).or_default().push(p);
    }
    let mut xy = Vec::new();
    let mut groups = Vec::new();
    let mut layers = 0;
    let height = |p: &ScanPoint| levelled_pose.transform_point(to_vec(p)).z;
    for (layer, lp) in &by_layer {
        // Whole runs on the ground go; of the rest, the run nearest the logged apex.
        let above: Vec<Vec<ScanPoint>> = segments(sheet, lp)
            .into_iter()
            .filter(|s| median(s.iter().map(height).collect()) > GROUND_CLEARANCE_LEVELLED_M)
            .collect();
        if let Some(seg) = nearest_segment(above, &levelled_pose, approx_xy) {
            layers += 1;
            xy.extend(
                seg.iter()
                    .map(|p| (*levelled_from_lidar * to_vec(p)).truncate()),
            );
            groups.extend(seg.iter().map(|_| *layer));
        }
    }
    if layers == 0 {
        return Err(NotFound::TooFewScanLines { found: 0 });
    }
    let band = inlier_band(scan, sheet);
    let cfg = Ransac {
        iterations: RANSAC_ITERATIONS,
        inlier_distance: band,
        min_inliers: MIN_POINTS_PER_LAYER,
        seed,
    };
    let grouped = (layers > 1).then_some(groups.as_slice());
    let (first, inl1) = ransac_line2(&xy, grouped, &cfg).ok_or(NotFound::NoTwoFaces)?;
    let rest_idx: Vec<usize> = (0..xy.len()).filter(|k| !inl1.contains(k)).collect();
    let rest: Vec<DVec2> = rest_idx.iter().map(|&k| xy[k]).collect();
    let rest_groups: Vec<u32> = rest_idx.iter().map(|&k| groups[k]).collect();
    let grouped = (layers > 1).then_some(rest_groups.as_slice());
    let second_cfg = Ransac {
        seed: seed.wrapping_add(1),
        ..cfg
    };
    let (second, _) = ransac_line2(&rest, grouped, &second_cfg).ok_or(NotFound::NoTwoFaces)?;
    // Reassign every return to its nearer face, leave out the apex zone (near both lines) and strays, refit.
    let (mut first, mut second) = (first, second);
    for _ in 0..REASSIGN_ROUNDS {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for p in &xy {
            let (d1, d2) = (first.distance(*p).abs(), second.distance(*p).abs());
            if d1.min(d2) > band || d1.max(d2) <= band {
                continue;
            }
            if d1 < d2 {
                a.push(*p);
            } else {
                b.push(*p);
            }
        }
        first = fit_line2(&a).ok_or(NotFound::NoTwoFaces)?;
        second = fit_line2(&b).ok_or(NotFound::NoTwoFaces)?;
    }
    let angle_deg = first
        .direction
        .dot(second.direction)
        .abs()
        .clamp(0.0, 1.0)
        .acos()
        .to_degrees();
    // Lines are undirected: the angle between faces is the angle or its supplement; both equal at 90°.
    let opening_err = (angle_deg - dims.opening_deg)
        .abs()
        .min((180.0 - angle_deg - dims.opening_deg).abs());
    if opening_err > V_OPENING_TOLERANCE_DEG {
        return Err(NotFound::FacesNotAtOpening { angle_deg });
    }
    let apex = intersect(&first, &second).ok_or(NotFound::NoTwoFaces)?;
    let template = match fit {
        VFit::TwoLines => None,
        VFit::Template => {
            let heading = heading_from_lines(&first, &second, apex).ok_or(NotFound::NoTwoFaces)?;
            Some(
                fit_v_template(&xy, dims, apex, heading, band, scan.range_sigma(sheet))
                    .ok_or(NotFound::NoTwoFaces)?,
            )
        }
    };
    let apex_used = template
        .as_ref()
        .map_or(apex, |t| DVec2::from_array(t.apex_levelled));
    let apex_vehicle = (rot_z(vehicle_from_lidar.rpy()[2]) * apex_used.extend(0.0)
        + vehicle_from_lidar.translation)
        .truncate();
    check_association(vehicle_from_lidar, apex_vehicle, approx_xy)?;
    Ok(VObservation {
        apex_levelled: template
            .as_ref()
            .map_or(apex.to_array(), |t| t.apex_levelled),
        two_line_apex_levelled: apex.to_array(),
        template,
        face_rms_m: [first.rms, second.rms],
        face_points: [first.count, second.count],
        opening_deg: angle_deg,
    })
}

/// How far from the levelled ground plane a return may be to count as ground: `abs + range·tan(angle)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTolerance {
    pub abs_m: f64,
    pub angle_deg: f64,
}

/// First selection, with the target-only tilt (good to a few tenths of a degree).
pub const GROUND_SELECT_WIDE: GroundTolerance = GroundTolerance {
    abs_m: 0.05,
    angle_deg: 0.8,
};
/// Second selection, with the joint tilt.
pub const GROUND_SELECT_TIGHT: GroundTolerance = GroundTolerance {
    abs_m: 0.03,
    angle_deg: 0.05,
};
/// Ground returns farther than this are not used (the ground is only assumed flat near the rig).
pub const GROUND_MAX_RANGE_M: f64 = 30.0;
/// Fewer ground returns than this and the ground plane is left out.
pub const MIN_GROUND_POINTS: usize = 20;

/// A ground return is used only when the beam meets the ground at least this many beam divergences steep: at
/// grazing incidence a divergent beam's footprint spans metres of range and its echo range is not the centre
/// ray's (the plane would be biased). The divergence is the datasheet's: the LUX's 0.8° beam at the 2–3° depression
/// of its lower layers does not qualify, so the ground joins only for narrower beams or steeper mounts.
pub const GROUND_MIN_DEPRESSION_PER_DIVERGENCE: f64 = 10.0;

/// The beam's vertical divergence as the datasheet states it, radians.
pub fn effective_vertical_divergence(sheet: &LidarDatasheet) -> f64 {
    sheet.vertical_divergence_deg.to_radians()
}

/// Ground returns of `scans` (lidar frame): within `tol` of `z* = −t_z` in the levelled frame, within
/// [`GROUND_MAX_RANGE_M`] and steep enough for the beam ([`GROUND_MIN_DEPRESSION_PER_DIVERGENCE`]). Only the
/// first echo of a beam counts.
pub fn select_ground(
    scans: &[&LidarScan],
    sheet: &LidarDatasheet,
    levelled_from_lidar: &DMat3,
    t_z: f64,
    tol: GroundTolerance,
) -> Vec<DVec3> {
    let slope = tol.angle_deg.to_radians().tan();
    let min_depression =
        GROUND_MIN_DEPRESSION_PER_DIVERGENCE * effective_vertical_divergence(sheet);
    scans
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.echo == 0 && p.range_m <= GROUND_MAX_RANGE_M)
        .map(to_vec)
        .filter(|p| {
            let q = *levelled_from_lidar * *p;
            let depression = (-q.z / p.length().max(1e-9)).clamp(-1.0, 1.0).asin();
            (q.z + t_z).abs() <= tol.abs_m + p.length() * slope && depression >= min_depression
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(sheet: &LidarDatasheet, beam: i64, range_m: f64) -> ScanPoint {
        let azimuth_deg = sheet.azimuth_min_deg + beam as f64 * sheet.azimuth_step_deg;
        ScanPoint {
            xyz: [range_m, 0.0, 0.0],
            intensity: 0.2,
            layer: 0,
            echo: 0,
            azimuth_deg,
            elevation_deg: 0.0,
            range_m,
        }
    }

    fn runs(sheet: &LidarDatasheet, beams: &[(i64, f64)]) -> Vec<usize> {
        let pts: Vec<ScanPoint> = beams.iter().map(|&(b, r)| point(sheet, b, r)).collect();
        let mut lens: Vec<usize> = segments(sheet, &pts).iter().map(Vec::len).collect();
        lens.sort_unstable();
        lens
    }

    #[test]
    fn a_run_at_the_field_edge_or_behind_a_nearer_echo_is_cut() {
        let sheet = crate::rig::tests::lidar();
        let last = sheet.beams_per_layer() as i64 - 1;
        let scan = |beams: &[(i64, f64)]| LidarScan {
            points: beams.iter().map(|&(b, r)| point(&sheet, b, r)).collect(),
            range_sigma_m: None,
        };
        let run: Vec<(i64, f64)> = (10..20).map(|b| (b, 7.0)).collect();
        // Ended by the target: nothing, or something farther, just outside either end.
        let mut behind = run.clone();
        behind.extend([(9, 20.0), (20, 9.0)]);
        assert!(!chord_is_cut(&sheet, &scan(&run), 0, (10, 7.0), (19, 7.0)));
        assert!(!chord_is_cut(
            &sheet,
            &scan(&behind),
            0,
            (10, 7.0),
            (19, 7.0)
        ));
        // A nearer echo just outside the high end, or the low end: something stands in front.
        let mut front = run.clone();
        front.push((20, 6.0));
        assert!(chord_is_cut(&sheet, &scan(&front), 0, (10, 7.0), (19, 7.0)));
        let mut front_low = run.clone();
        front_low.push((9, 5.0));
        assert!(chord_is_cut(
            &sheet,
            &scan(&front_low),
            0,
            (10, 7.0),
            (19, 7.0)
        ));
        // The same echo on another layer does not count.
        assert!(!chord_is_cut(
            &sheet,
            &scan(&front),
            1,
            (10, 7.0),
            (19, 7.0)
        ));
        // The run reaches the first or the last beam of the field.
        assert!(chord_is_cut(&sheet, &scan(&run), 0, (0, 7.0), (19, 7.0)));
        assert!(chord_is_cut(&sheet, &scan(&run), 0, (10, 7.0), (last, 7.0)));
    }

    #[test]
    fn one_dropped_return_does_not_split_a_run_but_two_or_a_range_jump_do() {
        let sheet = crate::rig::tests::lidar();
        let line = |skip: &[i64]| -> Vec<(i64, f64)> {
            (10..20)
                .filter(|b| !skip.contains(b))
                .map(|b| (b, 7.0 + 0.1 * b as f64))
                .collect()
        };
        assert_eq!(runs(&sheet, &line(&[])), vec![10]);
        assert_eq!(runs(&sheet, &line(&[14])), vec![9]);
        assert_eq!(runs(&sheet, &line(&[14, 15])), vec![4, 4]);
        let mut jump = line(&[]);
        for p in jump.iter_mut().skip(6) {
            p.1 += 1.0;
        }
        assert_eq!(runs(&sheet, &jump), vec![4, 6]);
    }

    /// Filled fraction of a beam at `beam_az` sampled on an `n × m` grid of rays (a finer beam than the
    /// continuous sheet assumes nothing about), edge slope `slope`, target below `edge` (high end).
    fn sampled_coverage(fp: &Footprint, beam_az: f64, edge: f64, n: usize, m: usize) -> f64 {
        let mut hit = 0;
        for i in 0..n {
            for j in 0..m {
                let a = ((i as f64 + 0.5) / n as f64 - 0.5) * fp.horizontal_deg;
                let b = ((j as f64 + 0.5) / m as f64 - 0.5) * fp.vertical_deg;
                if beam_az + a < edge + fp.edge_slope * b {
                    hit += 1;
                }
            }
        }
        f64::from(hit) / (n * m) as f64
    }

    fn edge_error(fp: &Footprint, edge: f64, side: EdgeSide) -> f64 {
        let step = 0.25;
        let az = |b: i64| b as f64 * step;
        // Beams 0..=20 would cover the target; keep those with any energy.
        let mut coverage = BTreeMap::new();
        for b in -10..=30 {
            let f = match side {
                EdgeSide::High => sampled_coverage(fp, az(b), edge, 9, 41),
                EdgeSide::Low => sampled_coverage(fp, -az(b), -edge, 9, 41),
            };
            if f > 0.0 {
                coverage.insert(b, snap_fraction(f));
            }
        }
        let first = *coverage.keys().next().unwrap();
        let last = *coverage.keys().last().unwrap();
        edge_from_coverage(&coverage, first, last, side, fp, step, az).azimuth_deg - edge
    }

    #[test]
    fn chord_ends_from_echo_energy_are_sub_step_for_wide_and_narrow_footprints() {
        // A tall beam across a slanted edge (transition wider than the step) and the LUX's narrow one across
        // a steep edge (transition narrower than the step: the edge is pinned only when a beam is partial).
        let wide = Footprint {
            horizontal_deg: 0.08,
            vertical_deg: 0.8,
            edge_slope: 0.5,
        };
        let narrow = Footprint {
            edge_slope: 0.12,
            ..wide
        };
        for k in 0..40 {
            let edge = 3.0 + 0.25 * f64::from(k) / 40.0;
            let high = edge_error(&wide, edge, EdgeSide::High);
            assert!(high.abs() < 0.01, "wide, high edge at {edge}: error {high}");
            // The low end mirrors the beams: `edge_error` flips azimuths, so the edge sits at -edge.
            let low = edge_error(&wide, -edge + 5.0, EdgeSide::Low);
            assert!(low.abs() < 0.01, "wide, low edge at {edge}: error {low}");
            let n = edge_error(&narrow, edge, EdgeSide::High);
            // Partial beam: within 0.01°; no partial beam: the middle of the gap, within half of it (widened
            // by the footprint tails that snap to filled or empty, ≈ 0.02°).
            let gap = 0.25 - narrow.transition_deg();
            assert!(
                n.abs() < 0.01 || n.abs() <= 0.5 * gap + 0.02,
                "narrow at {edge}: {n}"
            );
        }
        // The middle of the gap exactly, when no beam is partial: beams at 3.0 (full) and 3.25 (empty).
        let fp = Footprint {
            horizontal_deg: 0.05,
            vertical_deg: 0.0,
            edge_slope: 0.0,
        };
        let e = edge_error(&fp, 3.1, EdgeSide::High);
        assert!((e - 0.025).abs() < 1e-6, "{e}");
    }
}
