//! Lidar preprocessing (the paper's §3.1.1 and §3.2, fig. 9–10, 13–16): pick each logged target's returns near
//! its approximate position, segment them by range discontinuities along each scan line, fit lines robustly
//! (RANSAC + least squares, so mixed edge echoes and stray returns fall out) and extract
//! * target 1: per layer the regression points p_a (near) and p_b (far) — the fitted line at the first and
//!   last beam on the target (the paper's "回归点") — and the sub-step chord ends from the echo energy of the
//!   beams near each end ([`edge_from_coverage`]: a uniform footprint of the datasheet's divergences across the
//!   slanted edge; the middle of the gap between the last filled and the first empty footprint when no beam
//!   is partly filled; halfway to the first missing beam without intensities to measure against);
//! * target 2: the two face lines in the levelled frame and their intersection p_c* (eq. 16's input).

mod edge_energy;
mod ground;
mod segment;
#[cfg(test)]
mod tests;
mod triangle;
mod v_corner;

use std::collections::BTreeMap;

use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};

use super::input::{LidarScan, ScanPoint};
use super::lines::{closest_on_line_to_ray, fit_line2, fit_line3, intersect, ransac_line2, Ransac};
use super::v_template::{fit_v_template, heading_from_lines, VTemplateFit};
use crate::geometry::{beam_direction, rot_z, RigidTransform};
use crate::rig::{LidarDatasheet, TriangleTarget, VCornerTarget};
use crate::stats::upper_median;

pub use edge_energy::{
    chord_end_weight, edge_from_coverage, EdgeEstimate, EdgeSide, Footprint,
    CHORD_END_WEIGHT_RANGE, EDGE_MODEL_SIGMA_DEG, FILLED_FRACTION_TOLERANCE,
};
use edge_energy::{filled_intensity, snap_fraction, MIN_SIN_SIGHT};
pub use ground::{
    effective_vertical_divergence, ground_footprint_range_factor, select_ground, GroundTolerance,
    GROUND_MAX_RANGE_M, GROUND_MIN_DEPRESSION_PER_DIVERGENCE, GROUND_SELECT_TIGHT,
    GROUND_SELECT_WIDE, MIN_GROUND_POINTS,
};
use segment::{beam_index, check_association, chord_is_cut, nearest_segment, segments};
pub use triangle::find_triangle;
pub use v_corner::{find_v, VFit};

/// Returns farther than this from the logged position (beyond the target's own extent) are not the target:
/// the log is good to ±0.5 m and the nominal yaw to ±2.5° (5° rounding) — at 20 m that is 0.9 m.
pub(crate) const SEARCH_MARGIN_M: f64 = 1.5;
/// A found target's reference point (triangle: its chords' middle; V: its apex) must lie within
/// `ASSOCIATION_MARGIN_M + ASSOCIATION_MARGIN_PER_M · range` of its logged position (the log's ±0.5 m, the
/// nominal pose's few degrees): otherwise the returns are another target's, and are not fitted.
pub(crate) const ASSOCIATION_MARGIN_M: f64 = 0.6;
pub(crate) const ASSOCIATION_MARGIN_PER_M: f64 = 0.05;
/// Adjacent returns of one scan line whose ranges differ by more than this are different objects.
pub(crate) const RANGE_JUMP_M: f64 = 0.35;
/// Beams this far apart (in azimuth steps) still belong to one run: a single dropped return (a dropout, a
/// too-weak echo) must not split a target's chord in two and shorten it.
pub(crate) const MAX_BEAM_GAP: i64 = 2;
/// A scan line needs this many returns on a target to count.
pub(crate) const MIN_POINTS_PER_LAYER: usize = 4;
/// Target 1 needs this many scan lines across it.
pub(crate) const MIN_CHORDS: usize = 2;
/// A chord may exceed the base by this factor (sub-step ends reach half a step beyond the last return).
pub(crate) const CHORD_MAX_FACTOR: f64 = 1.15;
/// Inlier band of the line fits: this many range-noise σ (noise and quantisation combined), plus a floor.
pub(crate) const INLIER_SIGMAS: f64 = 3.0;
pub(crate) const INLIER_FLOOR_M: f64 = 0.005;
/// RANSAC iterations (exhaustive over pairs when fewer pairs exist).
pub(crate) const RANSAC_ITERATIONS: usize = 400;
/// Beams this close to a chord's end are left out of the filled-beam intensity fit (they may be partly filled).
pub(crate) const EDGE_CLEARANCE_BEAMS: i64 = 2;
/// Rounds of reassigning target 2's returns to the nearer face before the final fits.
pub(crate) const REASSIGN_ROUNDS: usize = 3;
/// Target 2's two faces must meet at the nominal opening to within this.
pub(crate) const V_OPENING_TOLERANCE_DEG: f64 = 20.0;
/// Returns below this height are ground: with the nominal tilt (first pass over target 1) and in the levelled
/// frame (second pass over target 1, and target 2), where the targets are crossed around the lidar's own height.
pub const GROUND_CLEARANCE_NOMINAL_M: f64 = 0.05;
pub(crate) const GROUND_CLEARANCE_LEVELLED_M: f64 = 0.1;
/// Inlier band of target 1's plane across all layers (the plane is not vertical in the tilted lidar frame).
pub(crate) const PLANE_BAND_M: f64 = 0.03;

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
pub(crate) fn levelled_vehicle_pose(
    vehicle_from_lidar: &RigidTransform,
    levelled_from_lidar: &DMat3,
) -> RigidTransform {
    RigidTransform::new(
        rot_z(vehicle_from_lidar.rpy()[2]) * *levelled_from_lidar,
        vehicle_from_lidar.translation,
    )
}

/// The upper median ([`upper_median`]), 0 for no values.
fn median(v: Vec<f64>) -> f64 {
    upper_median(v).unwrap_or(0.0)
}
