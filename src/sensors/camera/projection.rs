//! The pinhole camera of the paper (eq. 22–24) with optional Brown–Conrady distortion, on a [`CameraModel`].
//!
//! Thin wrappers over [`crate::pinhole`], the one implementation the simulator's labels, the solver and the
//! verifier share: a point in the optical frame `(x, y, z)` has normalised coordinates `(x/z, y/z)`, distortion
//! maps them to `(x_d, y_d)`, and `u = f/dy · x_d + u0`, `v = f/dz · y_d + v0`.

use glam::{DVec2, DVec3};

use crate::geometry::RigidTransform;
use crate::pinhole::Intrinsics;
use crate::scenario::CameraModel;

pub use crate::pinhole::{optical_from_vehicle, MIN_PROJECTION_DEPTH_M};

/// Whether any distortion coefficient is non-zero.
pub fn has_distortion(model: &CameraModel) -> bool {
    model.distortion.iter().any(|&k| k != 0.0)
}

/// Brown–Conrady `[k1, k2, p1, p2, k3]` applied to normalised coordinates (OpenCV's convention).
pub fn distort(model: &CameraModel, xn: DVec2) -> DVec2 {
    let (x, y) = Intrinsics::from_model(model).distort(xn.x, xn.y);
    DVec2::new(x, y)
}

/// Inverse of [`distort`].
pub fn undistort(model: &CameraModel, xd: DVec2) -> DVec2 {
    let (x, y) = Intrinsics::from_model(model).undistort(xd.x, xd.y);
    DVec2::new(x, y)
}

/// Pixel of normalised (distorted) coordinates.
pub fn pixel_from_normalised(model: &CameraModel, xd: DVec2) -> [f64; 2] {
    Intrinsics::from_model(model).pixel_from_normalised(xd.x, xd.y)
}

/// Distorted normalised coordinates of a pixel.
pub fn normalised_from_pixel(model: &CameraModel, uv: [f64; 2]) -> DVec2 {
    let (x, y) = Intrinsics::from_model(model).normalised_from_pixel(uv);
    DVec2::new(x, y)
}

/// Projects a point of the camera optical frame; `None` behind (or within 1 mm of) the optical centre.
pub fn project_optical(model: &CameraModel, point_in_optical: DVec3) -> Option<[f64; 2]> {
    Intrinsics::from_model(model).project_optical(point_in_optical)
}

/// The pixel `[u, v]` (distortion applied) at which the camera mounted at `vehicle_from_camera` (body frame
/// x forward, y left, z up) sees `point_in_vehicle`, or `None` if the point is behind the camera. The pixel
/// may lie outside the image: see [`in_image`].
pub fn project(
    model: &CameraModel,
    vehicle_from_camera: &RigidTransform,
    point_in_vehicle: DVec3,
) -> Option<[f64; 2]> {
    Intrinsics::from_model(model).project_vehicle(vehicle_from_camera, point_in_vehicle)
}

/// Whether a pixel coordinate lies on the sensor, `[-0.5, W - 0.5] × [-0.5, H - 0.5]`.
pub fn in_image(model: &CameraModel, uv: [f64; 2]) -> bool {
    uv[0] >= -0.5
        && uv[1] >= -0.5
        && uv[0] <= model.width_px as f64 - 0.5
        && uv[1] <= model.height_px as f64 - 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_camera() -> CameraModel {
        CameraModel::default()
    }

    const EPS_PX: f64 = 1e-9;

    #[test]
    fn point_straight_ahead_hits_the_principal_point() {
        let m = paper_camera();
        let uv = project(&m, &RigidTransform::IDENTITY, DVec3::new(5.0, 0.0, 0.0)).unwrap();
        assert!(
            (uv[0] - 359.5).abs() < EPS_PX && (uv[1] - 287.5).abs() < EPS_PX,
            "{uv:?}"
        );
    }

    #[test]
    fn hand_computed_pixels_for_each_axis() {
        // f = 6 mm, dy = 6.6667 µm ⇒ fx = 900 px; dz = 6.25 µm ⇒ fy = 960 px.
        let m = paper_camera();
        assert!((m.fx_px() - 900.0).abs() < 1e-9 && (m.fy_px() - 960.0).abs() < 1e-9);
        let id = RigidTransform::IDENTITY;
        // Body +y (left) ⇒ u decreases: point 10 m ahead, 1 m left ⇒ u = 359.5 − 900·0.1 = 269.5.
        let left = project(&m, &id, DVec3::new(10.0, 1.0, 0.0)).unwrap();
        assert!(
            (left[0] - 269.5).abs() < EPS_PX && (left[1] - 287.5).abs() < EPS_PX,
            "{left:?}"
        );
        // Body +z (up) ⇒ v decreases: 10 m ahead, 0.5 m up ⇒ v = 287.5 − 960·0.05 = 239.5.
        let up = project(&m, &id, DVec3::new(10.0, 0.0, 0.5)).unwrap();
        assert!(
            (up[0] - 359.5).abs() < EPS_PX && (up[1] - 239.5).abs() < EPS_PX,
            "{up:?}"
        );
        // Behind the camera: nothing.
        assert!(project(&m, &id, DVec3::new(-1.0, 0.0, 0.0)).is_none());
    }

    #[test]
    fn camera_pose_conventions_move_the_image_the_right_way() {
        let m = paper_camera();
        let p = DVec3::new(11.9, 0.0, 1.55);
        // Camera at (1.9, 0, 1.55): the point is straight ahead.
        let t = RigidTransform::from_rpy(DVec3::new(1.9, 0.0, 1.55), 0.0, 0.0, 0.0);
        let c = project(&m, &t, p).unwrap();
        assert!((c[0] - 359.5).abs() < EPS_PX && (c[1] - 287.5).abs() < EPS_PX);
        // Positive pitch turns the camera down: the point moves up in the image, v = v0 − fy·tan(θ).
        let pitch = 0.02_f64;
        let t = RigidTransform::from_rpy(DVec3::new(1.9, 0.0, 1.55), 0.0, pitch, 0.0);
        let c = project(&m, &t, p).unwrap();
        assert!((c[1] - (287.5 - 960.0 * pitch.tan())).abs() < 1e-6, "{c:?}");
        // Positive yaw turns the camera left: the point moves right, u = u0 + fx·tan(ψ).
        let yaw = 0.03_f64;
        let t = RigidTransform::from_rpy(DVec3::new(1.9, 0.0, 1.55), 0.0, 0.0, yaw);
        let c = project(&m, &t, p).unwrap();
        assert!((c[0] - (359.5 + 900.0 * yaw.tan())).abs() < 1e-6, "{c:?}");
        // Positive roll (y left turns up) rotates the image clockwise about the principal point:
        // a point to the left of the axis moves down (v increases).
        let roll = 0.05_f64;
        let t = RigidTransform::from_rpy(DVec3::new(1.9, 0.0, 1.55), roll, 0.0, 0.0);
        let c = project(&m, &t, DVec3::new(11.9, 1.0, 1.55)).unwrap();
        let expected_v = 287.5 + 960.0 * (1.0 * roll.sin()) / 10.0;
        let expected_u = 359.5 - 900.0 * (1.0 * roll.cos()) / 10.0;
        assert!(
            (c[0] - expected_u).abs() < 1e-6 && (c[1] - expected_v).abs() < 1e-6,
            "{c:?}"
        );
    }

    #[test]
    fn distortion_round_trips_and_moves_off_axis_points() {
        let mut m = paper_camera();
        m.distortion = [-0.28, 0.09, 0.001, -0.0005, -0.01];
        let x = DVec2::new(0.3, -0.2);
        let xd = distort(&m, x);
        assert!((xd - x).length() > 1e-3);
        assert!((undistort(&m, xd) - x).length() < 1e-10);
        // On the axis nothing moves.
        let c = project(&m, &RigidTransform::IDENTITY, DVec3::new(5.0, 0.0, 0.0)).unwrap();
        assert!((c[0] - 359.5).abs() < EPS_PX && (c[1] - 287.5).abs() < EPS_PX);
    }

    #[test]
    fn in_image_spans_half_pixel_borders() {
        let m = paper_camera();
        assert!(in_image(&m, [-0.5, -0.5]) && in_image(&m, [719.5, 575.5]));
        assert!(!in_image(&m, [-0.51, 0.0]) && !in_image(&m, [0.0, 575.6]));
    }
}
