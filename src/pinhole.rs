//! The camera's projection: pinhole with the paper's intrinsics (eq. 22–24) plus optional Brown–Conrady
//! distortion. Pure math shared by the simulator (labels), the solver and the verifier.
//!
//! `u = fx·x'' + u0`, `v = fy·y'' + v0` with `fx = f/dy`, `fy = f/dz`, `(x', y') = (X/Z, Y/Z)` of the point in the
//! optical frame (x right, y down, z forward) and `(x'', y'')` the distorted coordinates
//! (`k1 k2 p1 p2 k3`, OpenCV's order). Pixel (0, 0) is the centre of the top-left pixel.

use glam::DVec3;

use crate::geometry::{RigidTransform, BODY_FROM_OPTICAL};
use crate::scenario::CameraModel;

/// Intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
}

impl Intrinsics {
    pub fn from_model(m: &CameraModel) -> Self {
        Self {
            fx: m.fx_px(),
            fy: m.fy_px(),
            cx: m.principal_point_px[0],
            cy: m.principal_point_px[1],
            distortion: m.distortion,
        }
    }

    /// Brown–Conrady distortion of normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        if self.distortion == [0.0; 5] {
            return (x, y);
        }
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Projects a point given in the camera *optical* frame; `None` behind the camera.
    pub fn project_optical(&self, p: DVec3) -> Option<[f64; 2]> {
        if p.z <= 1e-9 {
            return None;
        }
        let (x, y) = self.distort(p.x / p.z, p.y / p.z);
        Some([self.fx * x + self.cx, self.fy * y + self.cy])
    }

    /// Projects a point given in the camera *body* frame (x fwd, y left, z up).
    pub fn project_body(&self, point_in_camera: DVec3) -> Option<[f64; 2]> {
        self.project_optical(BODY_FROM_OPTICAL.transpose() * point_in_camera)
    }

    /// Projects a point of the vehicle frame seen by a camera at `vehicle_from_camera`.
    pub fn project_vehicle(
        &self,
        vehicle_from_camera: &RigidTransform,
        point_in_vehicle: DVec3,
    ) -> Option<[f64; 2]> {
        self.project_body(
            vehicle_from_camera
                .inverse()
                .transform_point(point_in_vehicle),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intr() -> Intrinsics {
        Intrinsics {
            fx: 900.0,
            fy: 960.0,
            cx: 359.5,
            cy: 287.5,
            distortion: [0.0; 5],
        }
    }

    #[test]
    fn hand_computed_pixels_for_each_axis() {
        let k = intr();
        let cam = RigidTransform::IDENTITY;
        // Straight ahead: the principal point.
        assert_eq!(
            k.project_vehicle(&cam, DVec3::new(10.0, 0.0, 0.0)),
            Some([359.5, 287.5])
        );
        // 1 m to the left at 10 m: u decreases by fx/10 = 90 px (u grows to the right).
        assert_eq!(
            k.project_vehicle(&cam, DVec3::new(10.0, 1.0, 0.0)),
            Some([269.5, 287.5])
        );
        // 1 m up at 10 m: v decreases by fy/10 = 96 px (v grows downwards).
        assert_eq!(
            k.project_vehicle(&cam, DVec3::new(10.0, 0.0, 1.0)),
            Some([359.5, 191.5])
        );
        // Behind the camera: nothing.
        assert_eq!(k.project_vehicle(&cam, DVec3::new(-1.0, 0.0, 0.0)), None);
    }

    #[test]
    fn camera_pose_moves_the_image_the_right_way() {
        let k = intr();
        // A camera yawed 1° left sees a straight-ahead point to the right of centre.
        let cam = RigidTransform::from_rpy(DVec3::ZERO, 0.0, 0.0, 1f64.to_radians());
        let [u, _] = k.project_vehicle(&cam, DVec3::new(10.0, 0.0, 0.0)).unwrap();
        assert!((u - (359.5 + 900.0 * 1f64.to_radians().tan())).abs() < 1e-9);
        // Pitched 1° down: the point appears above centre.
        let cam = RigidTransform::from_rpy(DVec3::ZERO, 0.0, 1f64.to_radians(), 0.0);
        let [_, v] = k.project_vehicle(&cam, DVec3::new(10.0, 0.0, 0.0)).unwrap();
        assert!((v - (287.5 - 960.0 * 1f64.to_radians().tan())).abs() < 1e-9);
    }

    #[test]
    fn distortion_matches_opencv_order() {
        let mut k = intr();
        k.distortion = [0.1, 0.0, 0.0, 0.0, 0.0];
        let (x, y) = k.distort(0.2, 0.1);
        let r2: f64 = 0.05;
        assert!(
            (x - 0.2 * (1.0 + 0.1 * r2)).abs() < 1e-15
                && (y - 0.1 * (1.0 + 0.1 * r2)).abs() < 1e-15
        );
        k.distortion = [0.0, 0.0, 0.01, 0.0, 0.0];
        let (x, y) = k.distort(0.2, 0.1);
        assert!((x - (0.2 + 2.0 * 0.01 * 0.02)).abs() < 1e-15);
        assert!((y - (0.1 + 0.01 * (r2 + 0.02))).abs() < 1e-15);
    }
}
