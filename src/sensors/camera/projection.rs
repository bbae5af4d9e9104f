//! The pinhole camera of the paper (eq. 16–18) with optional Brown–Conrady distortion.
//!
//! A point in the camera optical frame `(x, y, z)` (x right, y down, z forward) has normalised image
//! coordinates `(x/z, y/z)`; distortion maps them to `(x_d, y_d)`; the pixel is
//! `u = f/dy · x_d + u0`, `v = f/dz · y_d + v0` (u right, v down, (0, 0) = centre of the top-left pixel).

use glam::{DVec2, DVec3};

use crate::geometry::{RigidTransform, BODY_FROM_OPTICAL};
use crate::scenario::CameraModel;

/// Points nearer than this in front of the optical centre (metres along the optical axis) do not project.
pub const MIN_PROJECTION_DEPTH_M: f64 = 1e-3;

/// Newton iterations used to invert the distortion (converges to < 1e-12 for realistic lenses).
const UNDISTORT_ITERATIONS: usize = 20;

/// `optical_from_vehicle` for a camera whose body pose is `vehicle_from_camera`.
pub fn optical_from_vehicle(vehicle_from_camera: &RigidTransform) -> RigidTransform {
    let vehicle_from_optical =
        vehicle_from_camera.then(&RigidTransform::new(BODY_FROM_OPTICAL, DVec3::ZERO));
    vehicle_from_optical.inverse()
}

/// Whether every distortion coefficient is zero.
pub fn has_distortion(model: &CameraModel) -> bool {
    model.distortion.iter().any(|&k| k != 0.0)
}

/// Brown–Conrady: `[k1, k2, p1, p2, k3]` applied to normalised coordinates (OpenCV's convention).
pub fn distort(model: &CameraModel, xn: DVec2) -> DVec2 {
    let [k1, k2, p1, p2, k3] = model.distortion;
    let (x, y) = (xn.x, xn.y);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    DVec2::new(
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// Inverse of [`distort`] by Newton's method with a numerical Jacobian.
pub fn undistort(model: &CameraModel, xd: DVec2) -> DVec2 {
    if !has_distortion(model) {
        return xd;
    }
    let mut x = xd;
    const H: f64 = 1e-7;
    for _ in 0..UNDISTORT_ITERATIONS {
        let f = distort(model, x) - xd;
        if f.length() < 1e-14 {
            break;
        }
        let jx = (distort(model, x + DVec2::new(H, 0.0)) - distort(model, x)) / H;
        let jy = (distort(model, x + DVec2::new(0.0, H)) - distort(model, x)) / H;
        let det = jx.x * jy.y - jy.x * jx.y;
        if det.abs() < 1e-12 {
            break;
        }
        let dx = (f.x * jy.y - jy.x * f.y) / det;
        let dy = (jx.x * f.y - f.x * jx.y) / det;
        x -= DVec2::new(dx, dy);
    }
    x
}

/// Pixel of normalised (distorted) coordinates.
pub fn pixel_from_normalised(model: &CameraModel, xd: DVec2) -> [f64; 2] {
    [
        model.fx_px() * xd.x + model.principal_point_px[0],
        model.fy_px() * xd.y + model.principal_point_px[1],
    ]
}

/// Distorted normalised coordinates of a pixel.
pub fn normalised_from_pixel(model: &CameraModel, uv: [f64; 2]) -> DVec2 {
    DVec2::new(
        (uv[0] - model.principal_point_px[0]) / model.fx_px(),
        (uv[1] - model.principal_point_px[1]) / model.fy_px(),
    )
}

/// Projects a point of the camera optical frame; `None` behind (or within 1 mm of) the optical centre.
pub fn project_optical(model: &CameraModel, point_in_optical: DVec3) -> Option<[f64; 2]> {
    if point_in_optical.z.is_nan() || point_in_optical.z <= MIN_PROJECTION_DEPTH_M {
        return None;
    }
    let xn = DVec2::new(
        point_in_optical.x / point_in_optical.z,
        point_in_optical.y / point_in_optical.z,
    );
    Some(pixel_from_normalised(model, distort(model, xn)))
}

/// The pixel `[u, v]` (distortion applied) at which the camera mounted at `vehicle_from_camera` (body frame
/// x forward, y left, z up) sees `point_in_vehicle`, or `None` if the point is behind the camera. The pixel
/// may lie outside the image: see [`in_image`].
pub fn project(
    model: &CameraModel,
    vehicle_from_camera: &RigidTransform,
    point_in_vehicle: DVec3,
) -> Option<[f64; 2]> {
    project_optical(
        model,
        optical_from_vehicle(vehicle_from_camera) * point_in_vehicle,
    )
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
    fn labels_agree_with_the_solvers_pinhole() {
        // The simulator's labels and `crate::pinhole` (solver, verifier) must be the same projection.
        let mut m = paper_camera();
        m.distortion = [-0.2, 0.05, 0.001, -0.002, 0.01];
        let intr = crate::pinhole::Intrinsics::from_model(&m);
        let cam = RigidTransform::from_rpy(DVec3::new(1.9, 0.1, 1.55), 0.017, 0.019, 0.0174);
        for i in 0..50 {
            let t = i as f64;
            let p = DVec3::new(4.0 + 0.3 * t, (t * 0.7).sin() * 2.0, 0.5 + (t * 1.3).cos());
            let a = project(&m, &cam, p).unwrap();
            let b = intr.project_vehicle(&cam, p).unwrap();
            assert!(
                (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9,
                "{a:?} vs {b:?}"
            );
        }
    }

    #[test]
    fn in_image_spans_half_pixel_borders() {
        let m = paper_camera();
        assert!(in_image(&m, [-0.5, -0.5]) && in_image(&m, [719.5, 575.5]));
        assert!(!in_image(&m, [-0.51, 0.0]) && !in_image(&m, [0.0, 575.6]));
    }
}
