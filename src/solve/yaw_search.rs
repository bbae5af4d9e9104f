//! Finding a lidar's targets without trusting its nominal yaw (a drawing degrees off: docs/stress.md's basin).
//!
//! Steps 1 and 2 look for each logged target's returns near its logged position, carried into the lidar
//! frame by the nominal pose: a nominal yaw δ off moves a target at range r by ≈ r·δ sideways, and past
//! [`super::preprocess::SEARCH_MARGIN_M`] (1.5 m: ≈ 10° at 8.6 m) the steps find nothing. Before them, this
//! search scores every yaw offset in ±[`YAW_SEARCH_RANGE_DEG`] by how well the frames' scans put returns
//! where the capture log puts the targets:
//!
//! * for each offset δ (step [`YAW_SEARCH_STEP_DEG`]), every scan point is carried into the vehicle frame with
//!   the nominal pose turned by δ about the lidar's z axis;
//! * each logged target (every frame, every kind) gets a window around its logged position (half the
//!   target's extent + [`WINDOW_MARGIN_M`]); its score is the number of distinct scan layers with at least
//!   [`MIN_POINTS_PER_LAYER`] returns in the window, capped at 4. A standing target is hit by every layer that
//!   reaches it; the ground, whose ring crosses a window at one range, by one at a time — so the ground and
//!   clutter add a floor, the targets the peaks;
//! * the offset's score is the sum over targets. Each peak is a plateau as wide as the windows' slack; the
//!   centres of the best [`CANDIDATES`] plateaus are the candidates.
//!
//! Each candidate is then refined by the bearings: in every window hit by ≥ 2 layers, the median bearing of
//! its returns seen from the lidar against the logged bearing; the median of those differences turns the yaw
//! further, until it changes by under 0.1°. The refined candidates are scored again with tight windows
//! ([`TIGHT_MARGIN_M`]); the best is the estimate. It is trusted only when it is unambiguous: its refinement
//! converged inside the searched range (else the targets may stand beyond it), at least
//! [`MIN_MATCHED_TARGETS`] targets matched (≥ 2 layers each), and every other candidate more than
//! ±[`SECOND_PEAK_EXCLUSION_DEG`] from it scores at least [`MIN_PEAK_MARGIN`] lower. Within
//! ±[`APPLY_ABOVE_DEG`] of the nominal, or where the nominal itself scores within [`MIN_PEAK_MARGIN`] of the
//! best, the nominal is kept (the steps' window covers it); beyond, the steps start from the found yaw and a
//! `nominal_contradicted` warning says by how much the nominal was off. An ambiguous or empty search changes
//! nothing: the steps then find what they find, and a lidar they cannot calibrate is marked so
//! (`calibrated: false`).
//!
//! Limits: offsets beyond ±30° are not searched (a rig that far from its drawing is refused, loudly); the
//! roll and pitch are the nominal's during the search (a 5° tilt error moves a target at 9 m by 0.8 m in
//! height, which the search ignores: it scores by layers, not heights); a capture log whose targets all
//! stand at one bearing cannot tell a yaw offset from a misplaced log.

use glam::{DVec2, DVec3};

use super::input::{NominalSensor, SolveInput};
use crate::geometry::{rot_z, RigidTransform};
use crate::rig::TargetKind;
use crate::stats::upper_median;

/// Offsets searched: ±this, degrees.
pub(crate) const YAW_SEARCH_RANGE_DEG: f64 = 30.0;
/// Search step, degrees (0.04 m at 9 m: well inside a window).
pub(crate) const YAW_SEARCH_STEP_DEG: f64 = 0.25;
/// A window's margin beyond half the target's extent, metres: the capture log's ±0.3–0.5 m.
pub(crate) const WINDOW_MARGIN_M: f64 = 0.5;
/// Returns of one layer in a window that count it as hitting the target.
pub(crate) const MIN_POINTS_PER_LAYER: usize = 2;
/// Targets matched (≥ 2 layers) for the search to be trusted.
pub(crate) const MIN_MATCHED_TARGETS: usize = 2;
/// The runner-up peak is looked for this far from the best, degrees.
pub(crate) const SECOND_PEAK_EXCLUSION_DEG: f64 = 4.0;
/// The best score must beat the runner-up by this many layer hits.
pub(crate) const MIN_PEAK_MARGIN: usize = 3;
/// A found offset within this of the nominal is not applied, degrees.
pub(crate) const APPLY_ABOVE_DEG: f64 = 4.0;

/// What the search found for one lidar.
#[derive(Debug, Clone, PartialEq)]
pub struct YawSearch {
    /// The yaw offset from the nominal at the centre of the best plateau, degrees.
    pub offset_deg: f64,
    /// The best score (layer hits) and the runner-up's outside the exclusion.
    pub score: usize,
    pub runner_up: usize,
    /// Score at the nominal (offset 0).
    pub score_at_nominal: usize,
    /// Targets with ≥ 2 layers at the best offset, of those logged.
    pub matched_targets: usize,
    pub logged_targets: usize,
    /// The bearing refinement converged inside the searched range. When it did not, the targets may stand
    /// beyond the range: `offset_deg` is then the best plateau's centre, and not trusted.
    pub converged: bool,
}

impl YawSearch {
    /// Unambiguous enough to act on.
    pub(crate) fn trusted(&self) -> bool {
        self.converged
            && self.matched_targets >= MIN_MATCHED_TARGETS
            && self.score >= self.runner_up + MIN_PEAK_MARGIN
    }

    /// The offset to apply to the nominal yaw, if any: trusted, more than [`APPLY_ABOVE_DEG`] away, and the
    /// nominal itself finding clearly fewer targets (by [`MIN_PEAK_MARGIN`] layer hits) — where the nominal
    /// already finds them, the steps' own association is the finer one.
    pub(crate) fn correction_deg(&self) -> Option<f64> {
        (self.trusted()
            && self.offset_deg.abs() > APPLY_ABOVE_DEG
            && self.score >= self.score_at_nominal + MIN_PEAK_MARGIN)
            .then_some(self.offset_deg)
    }
}

/// A tight window's margin beyond half the target's extent, metres (candidates are judged with it, once
/// refined: what is left is the target's own extent and the log's error along the line of sight).
pub(crate) const TIGHT_MARGIN_M: f64 = 0.2;
/// Coarse peaks refined and judged.
const CANDIDATES: usize = 6;
/// `nominal` turned by `delta_deg` about the lidar's z axis.
fn turned(nominal: RigidTransform, delta_deg: f64) -> RigidTransform {
    RigidTransform::new(
        nominal.rotation * rot_z(delta_deg.to_radians()),
        nominal.translation,
    )
}

/// Rounds of the bearing refinement.
const REFINE_ROUNDS: usize = 5;
/// A bearing correction under this ends the refinement, degrees.
const REFINE_CONVERGED_DEG: f64 = 0.1;

type Frames = Vec<(Vec<(DVec3, u32)>, Vec<(DVec2, f64)>)>;

/// The median, over windows hit by ≥ 2 layers at `delta_deg`, of (logged bearing − median bearing of the
/// window's returns) seen from the lidar, degrees: how much further to turn.
fn bearing_offset_deg(frames: &Frames, nominal: RigidTransform, delta_deg: f64) -> Option<f64> {
    let pose = turned(nominal, delta_deg);
    let o = pose.translation.truncate();
    let bearing = |v: DVec2| (v.y - o.y).atan2(v.x - o.x);
    let mut offsets = Vec::new();
    for (points, windows) in frames {
        for (c, r) in windows {
            let mut layers = std::collections::BTreeSet::new();
            let mut b: Vec<f64> = Vec::new();
            for (p, layer) in points {
                let v = pose.transform_point(*p).truncate();
                if v.distance_squared(*c) <= (r + WINDOW_MARGIN_M).powi(2) {
                    layers.insert(*layer);
                    b.push(bearing(v));
                }
            }
            if layers.len() < 2 {
                continue;
            }
            let Some(seen) = upper_median(b) else {
                continue;
            };
            let d = bearing(*c) - seen;
            // Wrapped to (−π, π].
            offsets.push(
                (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI,
            );
        }
    }
    upper_median(offsets).map(f64::to_degrees)
}

/// Half the horizontal extent of a target about its logged reference point, metres.
fn half_extent(input: &SolveInput, kind: TargetKind) -> f64 {
    match kind {
        TargetKind::Triangle => 0.5 * input.targets.triangle.base_m,
        // The apex is the reference; the faces reach back a face width.
        _ => input.targets.v_corner.face_width_m,
    }
}

/// Scores every offset for `sensor` ([module docs](self)); `None` when it has no scans or no logged targets.
pub fn search(input: &SolveInput, sensor: &NominalSensor) -> Option<YawSearch> {
    let mut nominal = sensor.vehicle_from_sensor();
    nominal.translation.z -= input.ground_height_m;
    // Per frame: points in the lidar frame with their layer, and the windows (centre, radius) of its targets.
    let mut frames = Vec::new();
    let mut logged = 0;
    for f in &input.frames {
        let Some(scan) = f.scans.get(&sensor.name) else {
            continue;
        };
        if f.targets.is_empty() || scan.points.is_empty() {
            continue;
        }
        let points: Vec<(DVec3, u32)> = scan
            .points
            .iter()
            .map(|p| (DVec3::from_array(p.xyz), p.layer))
            .collect();
        let windows: Vec<(DVec2, f64)> = f
            .targets
            .iter()
            .map(|t| {
                (
                    DVec2::from_array(t.approx_position_m),
                    half_extent(input, t.kind),
                )
            })
            .collect();
        logged += windows.len();
        frames.push((points, windows));
    }
    let frames: Frames = frames;
    if logged == 0 {
        return None;
    }
    let layers_max = sensor
        .lidar
        .as_ref()
        .map_or(4, |m| m.layers_elevation_deg.len().clamp(1, 32));
    let steps = (YAW_SEARCH_RANGE_DEG / YAW_SEARCH_STEP_DEG).round() as i64;
    // (layer hits, targets matched) at an offset, windows widened by `margin` beyond the target's half extent.
    let score_at = |delta_deg: f64, margin: f64| -> (usize, usize) {
        let pose = turned(nominal, delta_deg);
        let (mut score, mut matched) = (0, 0);
        for (points, windows) in &frames {
            // Per window, returns per layer.
            let mut counts = vec![vec![0usize; layers_max]; windows.len()];
            for (p, layer) in points {
                let v = pose.transform_point(*p).truncate();
                for (k, (c, half)) in windows.iter().enumerate() {
                    let r = half + margin;
                    if v.distance_squared(*c) <= r * r {
                        if let Some(n) = counts[k].get_mut(*layer as usize) {
                            *n += 1;
                        }
                    }
                }
            }
            for c in &counts {
                let hit = c.iter().filter(|&&n| n >= MIN_POINTS_PER_LAYER).count();
                score += hit.min(4);
                if hit >= 2 {
                    matched += 1;
                }
            }
        }
        (score, matched)
    };
    let scores: Vec<(f64, usize)> = (-steps..=steps)
        .map(|i| {
            let d = i as f64 * YAW_SEARCH_STEP_DEG;
            (d, score_at(d, WINDOW_MARGIN_M).0)
        })
        .collect();
    if scores.iter().all(|s| s.1 == 0) {
        return None;
    }
    // Candidates: the centres of the coarse score's plateaus, best first, each refined by the bearings and
    // judged again with tight windows (the capture log's error left out).
    let mut plateaus: Vec<(usize, f64)> = Vec::new();
    let mut k = 0;
    while k < scores.len() {
        let mut e = k;
        while e + 1 < scores.len() && scores[e + 1].1 == scores[k].1 {
            e += 1;
        }
        let left_lower = k == 0 || scores[k - 1].1 < scores[k].1;
        let right_lower = e + 1 == scores.len() || scores[e + 1].1 < scores[k].1;
        if left_lower && right_lower && scores[k].1 > 0 {
            plateaus.push((scores[k].1, 0.5 * (scores[k].0 + scores[e].0)));
        }
        k = e + 1;
    }
    plateaus.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.abs().total_cmp(&b.1.abs())));
    plateaus.truncate(CANDIDATES);
    // (tight score, matched, refined offset, converged inside the range)
    let mut judged: Vec<(usize, usize, f64, bool)> = plateaus
        .iter()
        .map(|&(_, centre)| {
            let mut offset = centre;
            let mut converged = false;
            for _ in 0..REFINE_ROUNDS {
                let Some(d) = bearing_offset_deg(&frames, nominal, offset) else {
                    break;
                };
                offset += d;
                if d.abs() <= REFINE_CONVERGED_DEG {
                    converged = true;
                    break;
                }
            }
            let inside = offset.abs() <= YAW_SEARCH_RANGE_DEG - REFINE_CONVERGED_DEG;
            if !(converged && inside) {
                offset = centre;
            }
            let (score, matched) = score_at(offset, TIGHT_MARGIN_M);
            (score, matched, offset, converged && inside)
        })
        .collect();
    judged.sort_by(|a, b| b.0.cmp(&a.0).then(a.2.abs().total_cmp(&b.2.abs())));
    let &(score, matched, offset_deg, converged) = judged.first()?;
    let runner_up = judged
        .iter()
        .filter(|j| (j.2 - offset_deg).abs() > SECOND_PEAK_EXCLUSION_DEG)
        .map(|j| j.0)
        .max()
        .unwrap_or(0);
    let at_nominal = score_at(0.0, TIGHT_MARGIN_M).0;
    Some(YawSearch {
        offset_deg,
        score,
        runner_up,
        score_at_nominal: at_nominal,
        matched_targets: matched,
        logged_targets: logged,
        converged,
    })
}
