//! Ground returns: the levelled ground plane `z* = −t_z` the exact tilt model and the joint refinement use.

use super::*;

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
