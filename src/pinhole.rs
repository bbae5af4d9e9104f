//! The camera's projection: pinhole with the paper's intrinsics (eq. 22–24) plus optional Brown–Conrady
//! distortion. Pure math shared by the simulator (labels), the solver and the verifier.
//!
//! `u = fx·x'' + u0`, `v = fy·y'' + v0` with `fx = f/dy`, `fy = f/dz`, `(x', y') = (X/Z, Y/Z)` of the point in the
//! optical frame (x right, y down, z forward) and `(x'', y'')` the distorted coordinates
//! (`k1 k2 p1 p2 k3`, OpenCV's order). Pixel (0, 0) is the centre of the top-left pixel.

use glam::{DMat3, DVec3};

use crate::geometry::{
    rotation_and_derivatives, rotation_from_rpy, RigidTransform, BODY_FROM_OPTICAL,
};
use crate::rig::CameraDatasheet;
use crate::scenario::CameraModel;

/// Points nearer than this in front of the optical centre (metres along the optical axis) do not project.
pub const MIN_PROJECTION_DEPTH_M: f64 = 1e-3;

/// Newton iterations used to invert the distortion (converges to < 1e-12 for realistic lenses).
const UNDISTORT_ITERATIONS: usize = 20;

/// `optical_from_vehicle` for a camera whose body pose is `vehicle_from_camera`: the inverse of
/// `vehicle_from_camera · body_from_optical`.
pub fn optical_from_vehicle(vehicle_from_camera: &RigidTransform) -> RigidTransform {
    let rotation = optical_from_vehicle_rotation(vehicle_from_camera.rotation);
    RigidTransform::new(rotation, -(rotation * vehicle_from_camera.translation))
}

/// The rotation of [`optical_from_vehicle`] for a camera body of rotation `vehicle_from_camera`:
/// `(R·B)ᵀ` with `B` = [`BODY_FROM_OPTICAL`] (eq. 17).
pub fn optical_from_vehicle_rotation(vehicle_from_camera: DMat3) -> DMat3 {
    (vehicle_from_camera * BODY_FROM_OPTICAL).transpose()
}

/// [`optical_from_vehicle_rotation`] of a camera body at `(roll, pitch, yaw)` (radians, eq. 4).
pub fn optical_from_vehicle_rpy(rpy: [f64; 3]) -> DMat3 {
    optical_from_vehicle_rotation(rotation_from_rpy(rpy[0], rpy[1], rpy[2]))
}

/// `∂(optical_from_vehicle_rpy)/∂(roll, pitch, yaw)`.
pub fn d_optical_from_vehicle_rpy(rpy: [f64; 3]) -> [DMat3; 3] {
    let (_, d) = rotation_and_derivatives(rpy);
    d.map(|dm| (dm * BODY_FROM_OPTICAL).transpose())
}

/// A pixel with its analytic derivatives ([`Intrinsics::project_with_jacobian`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectionJacobian {
    /// `(u, v)`.
    pub pixel: [f64; 2],
    /// `∂(u, v)/∂o`, `o` the point in the optical frame.
    pub d_point: [DVec3; 2],
    /// `∂(u, v)/∂[fx, fy, cx, cy, k1, k2, p1, p2, k3]` (the order of [`Intrinsics::to_array`]).
    pub d_intrinsics: [[f64; 9]; 2],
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

    /// `[fx, fy, cx, cy, k1, k2, p1, p2, k3]`: the parameter vector of [`ProjectionJacobian::d_intrinsics`].
    pub fn to_array(&self) -> [f64; 9] {
        let [k1, k2, p1, p2, k3] = self.distortion;
        [self.fx, self.fy, self.cx, self.cy, k1, k2, p1, p2, k3]
    }

    /// Inverse of [`Self::to_array`].
    pub fn from_array(k: [f64; 9]) -> Self {
        Self {
            fx: k[0],
            fy: k[1],
            cx: k[2],
            cy: k[3],
            distortion: [k[4], k[5], k[6], k[7], k[8]],
        }
    }

    /// The pixel of an optical-frame point `o` (Brown–Conrady, evaluated in full even without distortion) and
    /// its analytic derivatives by `o` and by the intrinsics. No depth check: the caller keeps `o.z > 0`.
    pub fn project_with_jacobian(&self, o: DVec3) -> ProjectionJacobian {
        let (fx, fy) = (self.fx, self.fy);
        let [k1, k2, p1, p2, k3] = self.distortion;
        let iz = 1.0 / o.z;
        let (x, y) = (o.x * iz, o.y * iz);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let d_radial = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r2 * r2;
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let dxd_dx = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x;
        let dxd_dy = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y;
        let dyd_dx = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y;
        let dyd_dy = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x;
        let dx_do = DVec3::new(iz, 0.0, -x * iz);
        let dy_do = DVec3::new(0.0, iz, -y * iz);
        let du_do = fx * (dxd_dx * dx_do + dxd_dy * dy_do);
        let dv_do = fy * (dyd_dx * dx_do + dyd_dy * dy_do);
        let du_dk = [
            xd,
            0.0,
            1.0,
            0.0,
            fx * x * r2,
            fx * x * r2 * r2,
            fx * 2.0 * x * y,
            fx * (r2 + 2.0 * x * x),
            fx * x * r2 * r2 * r2,
        ];
        let dv_dk = [
            0.0,
            yd,
            0.0,
            1.0,
            fy * y * r2,
            fy * y * r2 * r2,
            fy * (r2 + 2.0 * y * y),
            fy * 2.0 * x * y,
            fy * y * r2 * r2 * r2,
        ];
        ProjectionJacobian {
            pixel: [fx * xd + self.cx, fy * yd + self.cy],
            d_point: [du_do, dv_do],
            d_intrinsics: [du_dk, dv_dk],
        }
    }

    /// The distortion-free pinhole of eq. 22–24 written as the paper's steps 3–4 state it,
    /// `u = u0 + fx·X/Z`, `v = v0 + fy·Y/Z` (distortion ignored), with `∂(u, v)/∂o` and `∂(u, v)/∂(fx, fy)`:
    /// `(pixel, d_point, [∂u/∂fx, ∂v/∂fy])`. Its rounding is that of those equations, which the camera steps'
    /// results depend on bit for bit; [`Self::project_with_jacobian`] is the general model.
    pub fn project_pinhole_with_jacobian(&self, o: DVec3) -> ([f64; 2], [DVec3; 2], [f64; 2]) {
        let (fx, fy) = (self.fx, self.fy);
        let iz = 1.0 / o.z;
        (
            [self.cx + fx * o.x / o.z, self.cy + fy * o.y / o.z],
            [
                DVec3::new(fx * iz, 0.0, -fx * o.x * iz * iz),
                DVec3::new(0.0, fy * iz, -fy * o.y * iz * iz),
            ],
            [o.x * iz, o.y * iz],
        )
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
    /// [`MIN_PROJECTION_DEPTH_M`] of) the optical centre, or beyond the lens's field ([`Self::within_field`]).
    pub fn project_optical(&self, p: DVec3) -> Option<[f64; 2]> {
        // Written so that NaN depths do not project either.
        if p.z.partial_cmp(&MIN_PROJECTION_DEPTH_M) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let (x, y) = (p.x / p.z, p.y / p.z);
        if !self.within_field(x * x + y * y) {
            return None;
        }
        let (x, y) = self.distort(x, y);
        Some(self.pixel_from_normalised(x, y))
    }

    /// Whether the radial distortion still grows with the radius out to the undistorted radius² `r2`:
    /// `d/dr [r·(1 + k1 r² + k2 r⁴ + k3 r⁶)] = 1 + 3k1 r² + 5k2 r⁴ + 7k3 r⁶ > 0` on `[0, r]`. Beyond the first
    /// radius where it stops (k1 −0.4: 0.91, 42° off the axis) the polynomial folds back, and a point far off
    /// the axis would land inside the image, where no lens images it. Checked at 16 radii² up to `r2`.
    pub fn within_field(&self, r2: f64) -> bool {
        let [k1, k2, _, _, k3] = self.distortion;
        if k1 >= 0.0 && k2 >= 0.0 && k3 >= 0.0 {
            return true;
        }
        (1..=16).all(|i| {
            let s = r2 * f64::from(i) / 16.0;
            1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * 7.0 * k3)) > 0.0
        })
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
    fn projection_jacobian_matches_finite_differences() {
        let k = Intrinsics {
            fx: 900.0,
            fy: 960.0,
            cx: 359.5,
            cy: 287.5,
            distortion: [-0.2, 0.05, 0.001, -0.002, 0.01],
        };
        let o = DVec3::new(1.5, -1.0, 4.0);
        let j = k.project_with_jacobian(o);
        let want = k.project_optical(o).unwrap();
        assert!((j.pixel[0] - want[0]).abs() < 1e-9 && (j.pixel[1] - want[1]).abs() < 1e-9);
        // Central differences by the point.
        let h = 1e-6;
        for axis in 0..3 {
            let mut step = DVec3::ZERO;
            step[axis] = h;
            let a = k.project_with_jacobian(o + step).pixel;
            let b = k.project_with_jacobian(o - step).pixel;
            for uv in 0..2 {
                let num = (a[uv] - b[uv]) / (2.0 * h);
                let ana = j.d_point[uv][axis];
                assert!(
                    (num - ana).abs() < 1e-5 * ana.abs().max(1.0),
                    "d{uv}/do{axis}: {num} vs {ana}"
                );
            }
        }
        // Central differences by the intrinsics, each step relative to the parameter's scale.
        let base = k.to_array();
        for m in 0..9 {
            let h = if m < 4 { 1e-4 } else { 1e-7 };
            let (mut up, mut down) = (base, base);
            up[m] += h;
            down[m] -= h;
            let a = Intrinsics::from_array(up).project_with_jacobian(o).pixel;
            let b = Intrinsics::from_array(down).project_with_jacobian(o).pixel;
            for uv in 0..2 {
                let num = (a[uv] - b[uv]) / (2.0 * h);
                let ana = j.d_intrinsics[uv][m];
                assert!(
                    (num - ana).abs() < 1e-5 * ana.abs().max(1.0),
                    "d{uv}/dk{m}: {num} vs {ana}"
                );
            }
        }
        assert_eq!(Intrinsics::from_array(base), k);
    }

    #[test]
    fn the_pinhole_is_the_general_model_without_distortion() {
        let k = intr();
        let o = DVec3::new(0.5, -0.2, 5.0);
        let (uv, d_point, d_f) = k.project_pinhole_with_jacobian(o);
        let j = k.project_with_jacobian(o);
        for a in 0..2 {
            assert!((uv[a] - j.pixel[a]).abs() < 1e-9);
            assert!((d_point[a] - j.d_point[a]).abs().max_element() < 1e-12);
            assert!((d_f[a] - j.d_intrinsics[a][a]).abs() < 1e-15);
        }
    }

    #[test]
    fn a_point_beyond_the_fold_of_the_distortion_does_not_project() {
        // k1 −0.4 folds at r = 1/√1.2 ≈ 0.913: a point at r = 1.25 (51° off the axis) would map back to
        // r_d = 0.47, inside a 6 mm PAL image, where no lens images it.
        let k = Intrinsics {
            distortion: [-0.4, 0.0, 0.0, 0.0, 0.0],
            ..intr()
        };
        assert!(k.project_optical(DVec3::new(1.25, 0.0, 1.0)).is_none());
        assert!(k.project_optical(DVec3::new(0.9, 0.0, 1.0)).is_some());
        assert!(k.project_optical(DVec3::new(0.3, 0.2, 1.0)).is_some());
        assert!(k.within_field(0.8) && !k.within_field(0.84));
        // Without distortion, or with a growing one, everything in front projects.
        assert!(intr().project_optical(DVec3::new(5.0, 0.0, 1.0)).is_some());
        let barrel = Intrinsics {
            distortion: [-0.2, 0.05, 0.0, 0.0, 0.0],
            ..intr()
        };
        assert!(barrel.within_field(100.0));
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
