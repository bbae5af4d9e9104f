//! Errors against the ground truth, relative and absolute apart.
//!
//! No target fixes where the rig stands in x and y nor its heading: those three (the gauge) come from the
//! operator's tape and the straight-ahead V lines, and a calibration can only be as right there as its stated
//! σ. Everything else — every sensor pair's relative pose, every sensor's height, the intrinsics — the data
//! determine, and is held to tolerances of its own.
//!
//! * **Gauge** ([`crate::solve::gauge_of`]): the mean `[x, y]` of the sensors' positions and the mean of their
//!   yaws. Its error is the estimate's gauge minus the truth's.
//! * **Gauge removed**: the estimated rig turned about its mean position by minus the heading error and moved
//!   by minus the position error — what is left of each sensor's error is the part the data are responsible
//!   for (it is what the ground-truth corner reprojection is measured on).
//! * **Relative**: `parent_from_child` of every pair, estimated against true, per axis and in total.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use crate::geometry::{rot_z, RigidTransform};
use crate::solve::{gauge_of, Gauge, RelativePose};

fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

/// The angle of a rotation, degrees (from its quaternion: exact for the small angles verify measures, where
/// `acos((trace − 1)/2)` loses half its digits).
pub fn angle_deg(r: &DMat3) -> f64 {
    let q = glam::DQuat::from_mat3(r).normalize();
    (2.0 * q.xyz().length().atan2(q.w.abs())).to_degrees()
}

/// One sensor pair: `parent_from_child` estimated against true.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairErrors {
    pub parent: String,
    pub child: String,
    /// Estimated minus true `[roll, pitch, yaw]` of `parent_from_child`, degrees.
    pub rotation_error_deg: [f64; 3],
    /// Angle of `R_trueᵀ·R_est`, degrees.
    pub rotation_error_total_deg: f64,
    /// Estimated minus true translation of `parent_from_child` (in the parent's frame), metres.
    pub translation_error_m: [f64; 3],
    pub translation_error_norm_m: f64,
    /// Each error over the calibration's reported 1σ (when it reports one): `[x, y, z, roll, pitch, yaw]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normalised: Option<[f64; 6]>,
}

/// Every pair `(i, j)`, `i < j`, of `poses` (name, `vehicle_from_sensor` estimated, true).
pub fn pair_errors(
    poses: &[(String, RigidTransform, RigidTransform)],
    reported: &[RelativePose],
) -> Vec<PairErrors> {
    let mut out = Vec::new();
    for (i, (pa, ea, ta)) in poses.iter().enumerate() {
        for (pb, eb, tb) in &poses[i + 1..] {
            let est = ea.inverse().then(eb);
            let truth = ta.inverse().then(tb);
            let (re, rt) = (est.rpy(), truth.rpy());
            let rotation_error_deg = [0, 1, 2].map(|k| wrap_deg((re[k] - rt[k]).to_degrees()));
            let dt = est.translation - truth.translation;
            let normalised = reported
                .iter()
                .find(|r| &r.parent == pa && &r.child == pb)
                .map(|r| {
                    let mut z = [0.0; 6];
                    for k in 0..3 {
                        z[k] = dt[k] / r.translation_sigma_m[k];
                        z[k + 3] = rotation_error_deg[k] / r.rotation_sigma_deg[k];
                    }
                    z
                });
            out.push(PairErrors {
                parent: pa.clone(),
                child: pb.clone(),
                rotation_error_deg,
                rotation_error_total_deg: angle_deg(&(truth.rotation.transpose() * est.rotation)),
                translation_error_m: dt.to_array(),
                translation_error_norm_m: dt.length(),
                normalised,
            });
        }
    }
    out
}

/// The gauge's error: the estimated rig's gauge against the true rig's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaugeErrors {
    /// Estimated minus true mean `[x, y]`, metres.
    pub position_error_m: [f64; 2],
    /// Estimated minus true mean yaw, degrees.
    pub heading_error_deg: f64,
    /// The calibration's stated gauge (absent for methods that do not state one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stated: Option<Gauge>,
}

impl GaugeErrors {
    /// `[x, y, heading]` errors over their stated 1σ.
    pub fn normalised(&self) -> Option<[f64; 3]> {
        let g = self.stated.as_ref()?;
        Some([
            self.position_error_m[0] / g.position_sigma_m[0],
            self.position_error_m[1] / g.position_sigma_m[1],
            self.heading_error_deg / g.heading_sigma_deg,
        ])
    }
}

pub fn gauge_errors(
    est: &[RigidTransform],
    truth: &[RigidTransform],
    stated: Option<Gauge>,
) -> Option<GaugeErrors> {
    let (ce, ye) = gauge_of(est)?;
    let (ct, yt) = gauge_of(truth)?;
    Some(GaugeErrors {
        position_error_m: [ce[0] - ct[0], ce[1] - ct[1]],
        heading_error_deg: wrap_deg((ye - yt).to_degrees()),
        stated,
    })
}

/// `est` with the gauge error against `truth` taken out (see the module docs).
pub fn remove_gauge(est: &[RigidTransform], truth: &[RigidTransform]) -> Vec<RigidTransform> {
    let (Some((ce, ye)), Some((ct, yt))) = (gauge_of(est), gauge_of(truth)) else {
        return est.to_vec();
    };
    let turn = rot_z(yt - ye);
    let (ce, ct) = (DVec3::new(ce[0], ce[1], 0.0), DVec3::new(ct[0], ct[1], 0.0));
    est.iter()
        .map(|p| RigidTransform::new(turn * p.rotation, turn * (p.translation - ce) + ct))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> Vec<RigidTransform> {
        vec![
            RigidTransform::from_rpy(DVec3::new(3.55, 0.8, 0.5), 0.01, 0.02, 0.74),
            RigidTransform::from_rpy(DVec3::new(3.55, -0.8, 0.5), -0.03, 0.03, -0.48),
            RigidTransform::from_rpy(DVec3::new(1.9, 0.0, 1.55), 0.017, 0.019, 0.017),
        ]
    }

    #[test]
    fn a_moved_and_turned_rig_has_only_gauge_errors() {
        let truth = rig();
        let g =
            RigidTransform::from_rpy(DVec3::new(0.02, -0.01, 0.0), 0.0, 0.0, 0.3f64.to_radians());
        let est: Vec<RigidTransform> = truth.iter().map(|p| g.then(p)).collect();
        let e = gauge_errors(&est, &truth, None).unwrap_or_else(|| panic!("no gauge"));
        assert!((e.heading_error_deg - 0.3).abs() < 1e-9, "{e:?}");
        let named: Vec<_> = est
            .iter()
            .zip(&truth)
            .enumerate()
            .map(|(i, (a, b))| (format!("s{i}"), *a, *b))
            .collect();
        for p in pair_errors(&named, &[]) {
            assert!(
                p.rotation_error_total_deg < 1e-9 && p.translation_error_norm_m < 1e-12,
                "{p:?}"
            );
        }
        for (a, b) in remove_gauge(&est, &truth).iter().zip(&truth) {
            assert!((a.translation - b.translation).length() < 1e-12);
            assert!(angle_deg(&(a.rotation.transpose() * b.rotation)) < 1e-9);
        }
    }

    #[test]
    fn small_angles_are_measured_to_the_last_digits() {
        for a in [1e-9f64, 1e-6, 0.01, 1.0, 179.0] {
            let r = rot_z(a.to_radians());
            assert!(
                (angle_deg(&r) / a - 1.0).abs() < 1e-6,
                "{a}: {}",
                angle_deg(&r)
            );
        }
    }

    #[test]
    fn one_sensor_off_shows_in_its_pairs_and_not_in_the_others() {
        let truth = rig();
        let mut est = truth.clone();
        est[2].translation.z += 0.004;
        let named: Vec<_> = est
            .iter()
            .zip(&truth)
            .enumerate()
            .map(|(i, (a, b))| (format!("s{i}"), *a, *b))
            .collect();
        let pairs = pair_errors(&named, &[]);
        assert_eq!(pairs.len(), 3);
        assert!(pairs[0].translation_error_norm_m < 1e-12);
        assert!((pairs[1].translation_error_norm_m - 0.004).abs() < 1e-12);
        assert!((pairs[2].translation_error_norm_m - 0.004).abs() < 1e-12);
    }
}
