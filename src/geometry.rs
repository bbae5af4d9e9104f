//! Frames, rotations and rigid transforms — the conventions of `docs/conventions.md` in code.
//!
//! * Vehicle frame (DIN 70000): x forward, y left, z up, origin at the rear-axle centre on the ground.
//! * Sensor (body) frames: x forward, y left, z up.
//! * Camera optical frame: x right, y down, z forward (see [`BODY_FROM_OPTICAL`]).
//! * Euler angles: `R = Rz(yaw) · Ry(pitch) · Rx(roll)` (the paper's eq. 4), angles in radians in code,
//!   degrees in files. A rotation named `vehicle_from_lidar` maps a point expressed in the lidar frame into
//!   the vehicle frame: `point_in_vehicle = vehicle_from_lidar * point_in_lidar`.
//! * Positive pitch turns the sensor's x axis *down* (right-hand rule about +y), positive yaw turns it *left*.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// `Rx(roll)` of the paper's eq. 5.
pub fn rot_x(roll: f64) -> DMat3 {
    DMat3::from_rotation_x(roll)
}

/// `Ry(pitch)` of the paper's eq. 6.
pub fn rot_y(pitch: f64) -> DMat3 {
    DMat3::from_rotation_y(pitch)
}

/// `Rz(yaw)` of the paper's eq. 7.
pub fn rot_z(yaw: f64) -> DMat3 {
    DMat3::from_rotation_z(yaw)
}

/// `R = Rz(yaw) · Ry(pitch) · Rx(roll)` (eq. 4), radians.
pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> DMat3 {
    rot_z(yaw) * rot_y(pitch) * rot_x(roll)
}

/// `dRx/dα`.
pub fn d_rot_x(a: f64) -> DMat3 {
    let (s, c) = a.sin_cos();
    DMat3::from_cols(DVec3::ZERO, DVec3::new(0.0, -s, c), DVec3::new(0.0, -c, -s))
}

/// `dRy/dα`.
pub fn d_rot_y(a: f64) -> DMat3 {
    let (s, c) = a.sin_cos();
    DMat3::from_cols(DVec3::new(-s, 0.0, -c), DVec3::ZERO, DVec3::new(c, 0.0, -s))
}

/// `dRz/dα`.
pub fn d_rot_z(a: f64) -> DMat3 {
    let (s, c) = a.sin_cos();
    DMat3::from_cols(DVec3::new(-s, c, 0.0), DVec3::new(-c, -s, 0.0), DVec3::ZERO)
}

/// `R = Rz·Ry·Rx` (eq. 4) and its derivatives by roll, pitch and yaw.
pub fn rotation_and_derivatives(rpy: [f64; 3]) -> (DMat3, [DMat3; 3]) {
    let (rx, ry, rz) = (rot_x(rpy[0]), rot_y(rpy[1]), rot_z(rpy[2]));
    (
        rz * ry * rx,
        [
            rz * ry * d_rot_x(rpy[0]),
            rz * d_rot_y(rpy[1]) * rx,
            d_rot_z(rpy[2]) * ry * rx,
        ],
    )
}

/// Inverse of [`rotation_from_rpy`]: `(roll, pitch, yaw)` in radians, pitch in `[-π/2, π/2]`.
pub fn rpy_from_rotation(r: &DMat3) -> (f64, f64, f64) {
    // Column-major glam: r.col(j).x is r[0][j]. R = Rz Ry Rx gives
    // r20 = -sin(pitch), r21 = cos(pitch) sin(roll), r22 = cos(pitch) cos(roll),
    // r10 = sin(yaw) cos(pitch), r00 = cos(yaw) cos(pitch).
    let r00 = r.x_axis.x;
    let r10 = r.x_axis.y;
    let r20 = r.x_axis.z;
    let r21 = r.y_axis.z;
    let r22 = r.z_axis.z;
    let pitch = (-r20).clamp(-1.0, 1.0).asin();
    let roll = r21.atan2(r22);
    let yaw = r10.atan2(r00);
    (roll, pitch, yaw)
}

/// The fixed rotation from the camera optical frame (x right, y down, z forward) to the camera body frame
/// (x forward, y left, z up). It is the matrix of the paper's eq. 17.
pub const BODY_FROM_OPTICAL: DMat3 = DMat3::from_cols(
    DVec3::new(0.0, -1.0, 0.0), // optical x (right) = body −y
    DVec3::new(0.0, 0.0, -1.0), // optical y (down)  = body −z
    DVec3::new(1.0, 0.0, 0.0),  // optical z (fwd)   = body +x
);

/// A rigid transform `target_from_source`: `p_target = rotation * p_source + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransform {
    pub rotation: DMat3,
    pub translation: DVec3,
}

impl RigidTransform {
    pub const IDENTITY: Self = Self {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    pub fn new(rotation: DMat3, translation: DVec3) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// From a translation in metres and `[roll, pitch, yaw]` in radians.
    pub fn from_rpy(translation: DVec3, roll: f64, pitch: f64, yaw: f64) -> Self {
        Self::new(rotation_from_rpy(roll, pitch, yaw), translation)
    }

    pub fn transform_point(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    pub fn transform_vector(&self, v: DVec3) -> DVec3 {
        self.rotation * v
    }

    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self::new(rt, -(rt * self.translation))
    }

    /// Composition: `(a_from_b * b_from_c) = a_from_c`.
    pub fn then(&self, b_from_c: &Self) -> Self {
        Self::new(
            self.rotation * b_from_c.rotation,
            self.rotation * b_from_c.translation + self.translation,
        )
    }

    /// `[roll, pitch, yaw]` in radians.
    pub fn rpy(&self) -> [f64; 3] {
        let (r, p, y) = rpy_from_rotation(&self.rotation);
        [r, p, y]
    }

    /// Column-major 4×4 matrix (glTF node matrix layout), as f64.
    pub fn to_cols_array_4x4(&self) -> [f64; 16] {
        let r = self.rotation;
        let t = self.translation;
        [
            r.x_axis.x, r.x_axis.y, r.x_axis.z, 0.0, //
            r.y_axis.x, r.y_axis.y, r.y_axis.z, 0.0, //
            r.z_axis.x, r.z_axis.y, r.z_axis.z, 0.0, //
            t.x, t.y, t.z, 1.0,
        ]
    }
}

impl std::ops::Mul<DVec3> for RigidTransform {
    type Output = DVec3;
    fn mul(self, rhs: DVec3) -> DVec3 {
        self.transform_point(rhs)
    }
}

impl std::ops::Mul for RigidTransform {
    type Output = RigidTransform;
    fn mul(self, rhs: RigidTransform) -> RigidTransform {
        self.then(&rhs)
    }
}

/// A sensor or target pose as stored in files: translation in metres, `[roll, pitch, yaw]` in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseDeg {
    pub translation_m: [f64; 3],
    pub rotation_deg: [f64; 3],
}

impl PoseDeg {
    pub fn to_transform(&self) -> RigidTransform {
        let [r, p, y] = self.rotation_deg.map(f64::to_radians);
        RigidTransform::from_rpy(DVec3::from_array(self.translation_m), r, p, y)
    }

    pub fn from_transform(t: &RigidTransform) -> Self {
        Self {
            // `+ 0.0` turns −0.0 into 0.0 so files do not show "-0.0".
            translation_m: t.translation.to_array().map(|v| v + 0.0),
            rotation_deg: t.rpy().map(|a| a.to_degrees() + 0.0),
        }
    }

    pub fn is_finite(&self) -> bool {
        self.translation_m
            .iter()
            .chain(&self.rotation_deg)
            .all(|v| v.is_finite())
    }
}

/// The direction of a lidar beam in the sensor frame: azimuth positive to the left (about +z, from +x),
/// elevation positive up.
pub fn beam_direction(azimuth: f64, elevation: f64) -> DVec3 {
    let (sa, ca) = azimuth.sin_cos();
    let (se, ce) = elevation.sin_cos();
    DVec3::new(ce * ca, ce * sa, se)
}

/// Inverse of [`beam_direction`] for any non-zero vector: `(azimuth, elevation)` in radians.
pub fn azimuth_elevation(v: DVec3) -> (f64, f64) {
    (v.y.atan2(v.x), v.z.atan2((v.x * v.x + v.y * v.y).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-12;

    #[test]
    fn derivative_matrices_match_finite_differences() {
        let a = 0.37;
        let h = 1e-6;
        for (d, f) in [
            (d_rot_x(a), rot_x as fn(f64) -> DMat3),
            (d_rot_y(a), rot_y),
            (d_rot_z(a), rot_z),
        ] {
            let num = (f(a + h) - f(a - h)) * (0.5 / h);
            assert!(num.abs_diff_eq(d, 1e-8), "{num} vs {d}");
        }
    }

    #[test]
    fn rotation_derivatives_match_finite_differences() {
        let rpy = [0.1, -0.2, 0.7];
        let (r, d) = rotation_and_derivatives(rpy);
        assert!(r.abs_diff_eq(rotation_from_rpy(rpy[0], rpy[1], rpy[2]), 1e-15));
        let h = 1e-6;
        for (m, dm) in d.iter().enumerate() {
            let (mut up, mut down) = (rpy, rpy);
            up[m] += h;
            down[m] -= h;
            let num =
                (rotation_and_derivatives(up).0 - rotation_and_derivatives(down).0) * (0.5 / h);
            assert!(num.abs_diff_eq(*dm, 1e-8), "{num} vs {dm}");
        }
    }

    #[test]
    fn euler_order_is_z_then_y_then_x() {
        let (r, p, y) = (0.1, -0.2, 0.3);
        let m = rotation_from_rpy(r, p, y);
        let expected = rot_z(y) * rot_y(p) * rot_x(r);
        assert!(m.abs_diff_eq(expected, EPS));
        // Not the other order.
        assert!(!m.abs_diff_eq(rot_x(r) * rot_y(p) * rot_z(y), 1e-3));
    }

    #[test]
    fn paper_matrices_match_eq_5_to_7() {
        let a = 0.3f64;
        let (s, c) = a.sin_cos();
        // eq. 5: row 1 = (0, cos, -sin)
        let rx = rot_x(a);
        assert!((rx.y_axis.y - c).abs() < EPS && (rx.z_axis.y + s).abs() < EPS);
        // eq. 6: row 0 = (cos, 0, sin)
        let ry = rot_y(a);
        assert!((ry.z_axis.x - s).abs() < EPS && (ry.x_axis.z + s).abs() < EPS);
        // eq. 7: row 0 = (cos, -sin, 0)
        let rz = rot_z(a);
        assert!((rz.y_axis.x + s).abs() < EPS && (rz.x_axis.y - s).abs() < EPS);
    }

    #[test]
    fn rpy_round_trip() {
        for &(r, p, y) in &[
            (0.0, 0.0, 0.0),
            (0.0135, 0.0244, 0.743),
            (-0.0357, 0.0282, -0.482),
            (1.0, -1.2, 3.0),
            (-2.5, 0.7, -2.9),
        ] {
            let (r2, p2, y2) = rpy_from_rotation(&rotation_from_rpy(r, p, y));
            assert!((r - r2).abs() < 1e-12, "roll {r} vs {r2}");
            assert!((p - p2).abs() < 1e-12, "pitch {p} vs {p2}");
            assert!((y - y2).abs() < 1e-12, "yaw {y} vs {y2}");
        }
    }

    #[test]
    fn positive_pitch_turns_x_down_and_positive_yaw_turns_x_left() {
        let down = rotation_from_rpy(0.0, 0.1, 0.0) * DVec3::X;
        assert!(down.z < 0.0);
        let left = rotation_from_rpy(0.0, 0.0, 0.1) * DVec3::X;
        assert!(left.y > 0.0);
        // Positive roll turns y (left) up.
        let up = rotation_from_rpy(0.1, 0.0, 0.0) * DVec3::Y;
        assert!(up.z > 0.0);
    }

    #[test]
    fn body_from_optical_is_eq_17() {
        // eq. 17 rows: (0 0 1), (-1 0 0), (0 -1 0)
        let m = BODY_FROM_OPTICAL;
        let forward = m * DVec3::Z;
        let right = m * DVec3::X;
        let down = m * DVec3::Y;
        assert!(forward.abs_diff_eq(DVec3::X, EPS));
        assert!(right.abs_diff_eq(-DVec3::Y, EPS));
        assert!(down.abs_diff_eq(-DVec3::Z, EPS));
        assert!((m.determinant() - 1.0).abs() < EPS);
    }

    #[test]
    fn transform_compose_and_invert() {
        let a_from_b = RigidTransform::from_rpy(DVec3::new(1.0, 2.0, 3.0), 0.1, 0.2, 0.3);
        let b_from_c = RigidTransform::from_rpy(DVec3::new(-0.5, 0.0, 0.25), -0.3, 0.05, 1.0);
        let p_c = DVec3::new(0.3, -0.7, 2.0);
        let via = a_from_b * (b_from_c * p_c);
        let direct = (a_from_b * b_from_c) * p_c;
        assert!(via.abs_diff_eq(direct, 1e-12));
        let back = a_from_b.inverse() * (a_from_b * p_c);
        assert!(back.abs_diff_eq(p_c, 1e-12));
    }

    #[test]
    fn beam_direction_round_trip_and_sign() {
        let d = beam_direction(0.2, -0.03);
        assert!(d.y > 0.0 && d.z < 0.0);
        let (a, e) = azimuth_elevation(d * 7.0);
        assert!((a - 0.2).abs() < EPS && (e + 0.03).abs() < EPS);
    }

    #[test]
    fn papers_yaw_is_the_bearing_of_straight_ahead_so_ours_is_its_negative() {
        // The paper's Table 3 reports ψ = atan(y*/x*) of the V apex, which stands straight ahead of the
        // lidar (on a line parallel to the vehicle x axis). For the left lidar ψ = −42.5915°.
        let psi_paper = -42.5915f64.to_radians();
        let yaw = -psi_paper;
        let lidar_from_vehicle = rotation_from_rpy(0.0, 0.0, yaw).transpose();
        let straight_ahead_in_lidar = lidar_from_vehicle * DVec3::new(10.0, 0.0, 0.0);
        let (bearing, _) = azimuth_elevation(straight_ahead_in_lidar);
        assert!((bearing - psi_paper).abs() < 1e-12);
        // A lidar yawed by +42.6° (outward, to the left) sees straight ahead on its right.
        assert!(straight_ahead_in_lidar.y < 0.0);
    }

    #[test]
    fn levelled_frame_is_ry_rx_of_the_lidar_frame() {
        // p* = Ry(pitch)·Rx(roll)·p (ERRATA: the printed eq. 14 is the wrong way round): a lidar pitched down
        // by 1.4° sees the ground ahead below its own x–y plane less steeply than the levelled frame does.
        let (roll, pitch) = (0.7773f64.to_radians(), 1.3961f64.to_radians());
        let levelled_from_lidar = rot_y(pitch) * rot_x(roll);
        let vehicle_from_lidar = rotation_from_rpy(roll, pitch, 0.3);
        assert!((rot_z(0.3) * levelled_from_lidar).abs_diff_eq(vehicle_from_lidar, 1e-15));
        // The lidar's own x axis points down in the levelled frame.
        assert!((levelled_from_lidar * DVec3::X).z < 0.0);
    }

    #[test]
    fn pose_deg_round_trip() {
        let p = PoseDeg {
            translation_m: [3.5, 0.8, 0.5],
            rotation_deg: [0.7773, 1.3961, 42.5915],
        };
        let q = PoseDeg::from_transform(&p.to_transform());
        for i in 0..3 {
            assert!((p.translation_m[i] - q.translation_m[i]).abs() < 1e-12);
            assert!((p.rotation_deg[i] - q.rotation_deg[i]).abs() < 1e-10);
        }
    }
}
