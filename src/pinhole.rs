//! The camera's projection: pinhole with the paper's intrinsics (eq. 22–24) plus optional Brown–Conrady
//! distortion. Pure math shared by the simulator (labels), the solver and the verifier.
//!
//! `u = fx·x'' + u0`, `v = fy·y'' + v0` with `fx = f/dy`, `fy = f/dz`, `(x', y') = (X/Z, Y/Z)` of the point in the
//! optical frame (x right, y down, z forward) and `(x'', y'')` the distorted coordinates
//! (`k1 k2 p1 p2 k3`, OpenCV's order). Pixel (0, 0) is the centre of the top-left pixel.

use glam::DVec3;

use crate::geometry::{RigidTransform, BODY_FROM_OPTICAL};
use crate::rig::CameraDatasheet;
use crate::scenario::CameraModel;

/// Points nearer than this in front of the optical centre (metres along the optical axis) do not project.
pub const MIN_PROJECTION_DEPTH_M: f64 = 1e-3;

/// Newton iterations used to invert the distortion (converges to < 1e-12 for realistic lenses).
const UNDISTORT_ITERATIONS: usize = 20;

/// `optical_from_vehicle` for a camera whose body pose is `vehicle_from_camera`.
pub fn optical_from_vehicle(vehicle_from_camera: &RigidTransform) -> RigidTransform {
    vehicle_from_camera
        .then(&RigidTransform::new(BODY_FROM_OPTICAL, DVec3::ZERO))
        .inverse()
}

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

    /// The nominal intrinsics of a datasheet: the lens marking over the pixel pitch, the stated principal point
    /// and distortion.
    pub fn from_datasheet(d: &CameraDatasheet) -> Self {
        Self {
            fx: d.fx_px(),
            fy: d.fy_px(),
            cx: d.principal_point_px[0],
            cy: d.principal_point_px[1],
            distortion: d.distortion,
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

    /// Inverse of [`Self::distort`] by Newton's method with a numerical Jacobian.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.distortion == [0.0; 5] {
            return (xd, yd);
        }
        const H: f64 = 1e-7;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..UNDISTORT_ITERATIONS {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.hypot(ey) < 1e-14 {
                break;
            }
            let (ax, ay) = self.distort(x + H, y);
            let (bx, by) = self.distort(x, y + H);
            let (j00, j10, j01, j11) = ((ax - fx) / H, (ay - fy) / H, (bx - fx) / H, (by - fy) / H);
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (ex * j11 - j01 * ey) / det;
            y -= (j00 * ey - ex * j10) / det;
        }
        (x, y)
    }

    /// Pixel of normalised (distorted) coordinates.
    pub fn pixel_from_normalised(&self, xd: f64, yd: f64) -> [f64; 2] {
        [self.fx * xd + self.cx, self.fy * yd + self.cy]
    }

    /// Distorted normalised coordinates of a pixel.
    pub fn normalised_from_pixel(&self, uv: [f64; 2]) -> (f64, f64) {
        ((uv[0] - self.cx) / self.fx, (uv[1] - self.cy) / self.fy)
    }

    /// Projects a point given in the camera *optical* frame; `None` behind (or within
    /// [`MIN_PROJECTION_DEPTH_M`] of) the optical centre.
    pub fn project_optical(&self, p: DVec3) -> Option<[f64; 2]> {
        // Written so that NaN depths do not project either.
        if p.z.partial_cmp(&MIN_PROJECTION_DEPTH_M) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let (x, y) = self.distort(p.x / p.z, p.y / p.z);
        Some(self.pixel_from_normalised(x, y))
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
