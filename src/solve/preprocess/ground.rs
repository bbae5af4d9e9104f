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

/// How much longer the centre ray's range is than the echo's, for a beam of vertical divergence `divergence`
/// meeting flat ground at `depression` (radians): `(1 + ε²)/(1 + ε²/3)`, `ε = divergence/(2·depression)`.
///
/// The footprint's sub-rays spread uniformly over the divergence; one at depression `a` meets the ground at
/// `h/sin a` with echo power `∝ cos(incidence)/R² ∝ a³` (small angles), so the echo's power-weighted range is
/// `h·∫a²/∫a³`, short of the centre ray's `h/d`: 0.17 % at 10 divergences steep, which lifts the returns of a
/// lidar 0.5 m up by 0.8 mm and tilts it against the ground by more than the ground's σ.
pub fn ground_footprint_range_factor(divergence: f64, depression: f64) -> f64 {
    let e = 0.5 * divergence / depression;
    let e2 = e * e;
    (1.0 + e2) / (1.0 + e2 / 3.0)
}

/// Ground returns of `scans` (lidar frame): within `tol` of `z* = −t_z` in the levelled frame, within
/// [`GROUND_MAX_RANGE_M`] and steep enough for the beam ([`GROUND_MIN_DEPRESSION_PER_DIVERGENCE`]). Only the
/// first echo of a beam counts. Each is moved out along its ray to the centre ray's range
/// ([`ground_footprint_range_factor`]).
pub fn select_ground(
    scans: &[&LidarScan],
    sheet: &LidarDatasheet,
    levelled_from_lidar: &DMat3,
    t_z: f64,
    tol: GroundTolerance,
) -> Vec<DVec3> {
    let slope = tol.angle_deg.to_radians().tan();
    let divergence = effective_vertical_divergence(sheet);
    let min_depression = GROUND_MIN_DEPRESSION_PER_DIVERGENCE * divergence;
    scans
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.echo == 0 && p.range_m <= GROUND_MAX_RANGE_M)
        .map(to_vec)
        .filter_map(|p| {
            let q = *levelled_from_lidar * p;
            let depression = (-q.z / p.length().max(1e-9)).clamp(-1.0, 1.0).asin();
            ((q.z + t_z).abs() <= tol.abs_m + p.length() * slope && depression >= min_depression)
                .then(|| p * ground_footprint_range_factor(divergence, depression))
        })
        .collect()
}
