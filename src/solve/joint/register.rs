//! The joint refinement's camera start after a contradicted tape: the camera registered to the lidar-placed
//! boards, its pose and focal length from the data, not from the taped camera position.
//!
//! The exact steps fit the camera's rotation and focal length at its *nominal* position, with every board placed
//! through its lidar's *nominal* translation (the paper's method: translations known). A tape centimetres off
//! bends that fit: on `bumper` with every nominal 10 cm off (seed 1) the boards placed by the two lidars disagree
//! by 23 cm sideways, the exact focal length comes out 11 % long, and the refinement from there settles in the
//! zoom-against-distance valley (focal 9 % long, the camera 20 cm back, the lidars' relative yaw 1.3° off); its
//! second start, from that wrong minimum, settled there again.
//!
//! Here each board gives its centre in the camera's optical frame from its image alone: the depth along the
//! optical axis from the pixel height of its centre column of corners, `d = f_y·L/Δv` (eq. 27 solved for `d`;
//! `L` the column's physical height), and the lateral position from the centre pixel. Those points meet the
//! board centres the lidars place (above each V's apex at the known height) in one small least-squares problem:
//! * the camera's `vehicle_from_camera` (6 DoF) and a focal scale `k` (the lens marking may be off: a depth is
//!   proportional to the focal length, the lateral offsets are not);
//! * the lens's radial term `k1`, the datasheet's value its prior at the datasheet's σ (an uncalibrated barrel
//!   shrinks the boards towards the image edge and pulls them inwards, so boards at different radii disagree
//!   without it: on `wide`, k1 −0.2 stated as 0, the fit was 3.7–4.2 cm RMS with the pinhole alone);
//! * a horizontal shift `δ_L` of every lidar that places a board: a board's position moves with its lidar's
//!   translation, and the tape's error is what this start is about (a lidar's height does not move its boards;
//!   the chords of target 1 decide it in the refinement);
//! * the gauge held: the shifts and the camera's move sum to zero, so the rig's mean position stays the taped one.
//!
//! Started from a Kabsch alignment (no rotation is assumed), solved by Levenberg–Marquardt. The start is used only
//! when at least [`MIN_BOARDS`] boards register with an RMS under [`MAX_RMS_M`] and `k` within
//! [`FOCAL_SCALE_RANGE`]; otherwise the refinement starts from the exact steps as before.
//!
//! Only after a contradicted tape ([`crate::solve`]'s second start), not on every solve: the refinement
//! associates the lidar returns with the targets from its start, and from a nominal within the tape's σ the exact
//! steps are the better one. Used on every solve (then a pinhole without `k1`), it moved `wide` seeds 2–3 at the
//! default operator from 0.015–0.017° relative to 0.026–0.031°.

use glam::{DMat3, DVec3};
use nalgebra::{DMatrix, DVector, Matrix3};

use super::super::camera::{board_views, centre_pixel};
use super::super::lm::{self, Model};
use super::super::{Calibration, CameraStart, Method, NominalSensor, SolveInput};
use crate::geometry::{rotation_from_rpy, rpy_from_rotation, BODY_FROM_OPTICAL};
use crate::pinhole::Intrinsics;
use crate::rig::{ChessboardTarget, SensorKind};

/// Fewest registered boards for a start (three non-collinear points fix a rigid pose).
pub(crate) const MIN_BOARDS: usize = 3;
/// The registration's RMS misfit above which its start is not used, metres. The fits of the presets with every
/// nominal 10 cm off (seeds 0–4): 1 mm (`paper`, `bumper`), 5 mm (`roof`), 1–6 mm on `wide` with `k1` estimated
/// (37–42 mm without, and a start that far off settled 0.039° relative on `wide` seed 1).
pub(crate) const MAX_RMS_M: f64 = 0.02;
/// The focal scale the registration may find (the lens marking is within a few per cent).
pub(crate) const FOCAL_SCALE_RANGE: (f64, f64) = (0.8, 1.25);
/// σ of the gauge row (the shifts sum to zero), metres: a hard constraint in effect.
const GAUGE_SIGMA_M: f64 = 1e-4;
/// The board residuals' scale for the k1 prior (metres per σ of the datasheet's k1).
const BOARD_SIGMA_M: f64 = 0.01;
/// σ of the weak prior that keeps a shift finite, metres.
const SHIFT_PRIOR_SIGMA_M: f64 = 1.0;

/// One board: what its image says of its centre ([`Board::at`]), its lidar-placed centre in the vehicle frame
/// and that lidar's index.
#[derive(Debug, Clone, PartialEq)]
struct Board {
    /// The centre pixel and each centre column's end corners, normalised at the nominal intrinsics
    /// (`(u − cx)/fx`, `(v − cy)/fy`), and the column's physical height: [`Board::at`] undistorts them.
    centre_n: [f64; 2],
    columns_n: Vec<([f64; 2], [f64; 2])>,
    height_m: f64,
    vehicle: DVec3,
    lidar: usize,
}

impl Board {
    /// The centre in the optical frame at focal scale `k` and radial term `k1` (first-order inverse of
    /// `x_d = x·(1 + k1·r²)`, `r` the true normalised radius): the depth `k·L/Δ` from the columns' normalised
    /// height `Δ` (eq. 27 solved for the distance), the lateral offsets from the centre pixel, which do not
    /// scale with `k`.
    fn at(&self, k: f64, k1: f64) -> DVec3 {
        let undistort = |p: [f64; 2]| {
            let r2 = (p[0] * p[0] + p[1] * p[1]) / (k * k);
            let f = 1.0 / (1.0 + k1 * r2);
            [p[0] * f, p[1] * f]
        };
        let mut z0 = 0.0;
        for &(top, bottom) in &self.columns_n {
            let (t, b) = (undistort(top), undistort(bottom));
            z0 += self.height_m / (b[0] - t[0]).hypot(b[1] - t[1]) / self.columns_n.len() as f64;
        }
        let c = undistort(self.centre_n);
        DVec3::new(c[0] * z0, c[1] * z0, k * z0)
    }
}

/// From a board's canonical corners: the centre pixel, the centre column(s)' end corners (normalised at the
/// nominal intrinsics) and the columns' physical height, metres; `None` for a malformed grid or a column under a
/// pixel high.
#[allow(clippy::type_complexity)]
fn normalised(
    board: &ChessboardTarget,
    intr: &Intrinsics,
    corners: &[[f64; 2]],
) -> Option<([f64; 2], Vec<([f64; 2], [f64; 2])>, f64)> {
    let (cols, rows) = (
        board.inner_corners[0] as usize,
        board.inner_corners[1] as usize,
    );
    if cols < 2 || rows < 2 || corners.len() != cols * rows {
        return None;
    }
    let n = |p: [f64; 2]| [(p[0] - intr.cx) / intr.fx, (p[1] - intr.cy) / intr.fy];
    let columns: Vec<usize> = if cols % 2 == 1 {
        vec![cols / 2]
    } else {
        vec![cols / 2 - 1, cols / 2]
    };
    let ends: Vec<([f64; 2], [f64; 2])> = columns
        .iter()
        .map(|&c| (n(corners[c]), n(corners[(rows - 1) * cols + c])))
        .collect();
    // A column under a pixel high tells no depth.
    if ends
        .iter()
        .any(|(t, b)| (b[0] - t[0]).hypot(b[1] - t[1]) * intr.fy < 1.0)
    {
        return None;
    }
    Some((
        n(centre_pixel(board, corners)),
        ends,
        (rows - 1) as f64 * board.square_m,
    ))
}

/// `vehicle_from_optical` minimising `Σ‖R·o + t − c‖²` (Kabsch).
fn kabsch(pairs: &[(DVec3, DVec3)]) -> Option<(DMat3, DVec3)> {
    let n = pairs.len() as f64;
    let (mo, mc) = pairs
        .iter()
        .fold((DVec3::ZERO, DVec3::ZERO), |(a, b), (o, c)| {
            (a + *o / n, b + *c / n)
        });
    let mut h = Matrix3::<f64>::zeros();
    for (o, c) in pairs {
        let (p, q) = (*o - mo, *c - mc);
        for i in 0..3 {
            for j in 0..3 {
                h[(i, j)] += p[i] * q[j];
            }
        }
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let v = vt.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rot = DMat3::from_cols(
        DVec3::new(r[(0, 0)], r[(1, 0)], r[(2, 0)]),
        DVec3::new(r[(0, 1)], r[(1, 1)], r[(2, 1)]),
        DVec3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]),
    );
    Some((rot, mc - rot * mo))
}

/// The least-squares problem: `x = [roll, pitch, yaw, tx, ty, tz, k, k1, δ_1x, δ_1y, …]`.
struct RegistrationModel {
    boards: Vec<Board>,
    lidars: usize,
    nominal_camera_xy: [f64; 2],
    /// The datasheet's k1 and its σ (0: held).
    k1_prior: (f64, f64),
}

/// Index of the first lidar shift in the parameter vector.
const SHIFTS: usize = 8;

impl RegistrationModel {
    fn params(&self) -> usize {
        SHIFTS + 2 * self.lidars
    }
}

impl Model for RegistrationModel {
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let vehicle_from_optical = rotation_from_rpy(x[0], x[1], x[2]) * BODY_FROM_OPTICAL;
        let t = DVec3::new(x[3], x[4], x[5]);
        let (k, k1) = (x[6], x[7]);
        let mut r = DVector::zeros(3 * self.boards.len() + 3 + 2 * self.lidars);
        for (i, b) in self.boards.iter().enumerate() {
            let o = b.at(k, k1);
            let shift = DVec3::new(x[SHIFTS + 2 * b.lidar], x[SHIFTS + 1 + 2 * b.lidar], 0.0);
            let e = vehicle_from_optical * o + t - (b.vehicle + shift);
            r[3 * i] = e.x;
            r[3 * i + 1] = e.y;
            r[3 * i + 2] = e.z;
        }
        let g = 3 * self.boards.len();
        for a in 0..2 {
            let moved: f64 = x[3 + a] - self.nominal_camera_xy[a]
                + (0..self.lidars).map(|l| x[SHIFTS + 2 * l + a]).sum::<f64>();
            r[g + a] = moved / GAUGE_SIGMA_M;
        }
        let (k1_nominal, k1_sigma) = self.k1_prior;
        r[g + 2] = (k1 - k1_nominal) / k1_sigma.max(1e-6) * BOARD_SIGMA_M;
        for l in 0..2 * self.lidars {
            r[g + 3 + l] = x[SHIFTS + l] / SHIFT_PRIOR_SIGMA_M;
        }
        r
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        // Central differences: 8 + 2·lidars parameters, a few dozen rows.
        let r0 = self.residuals(x);
        let mut j = DMatrix::zeros(r0.len(), self.params());
        for p in 0..self.params() {
            let h = 1e-6 * (1.0 + x[p].abs());
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[p] += h;
            xm[p] -= h;
            let d = (self.residuals(&xp) - self.residuals(&xm)) / (2.0 * h);
            j.set_column(p, &d);
        }
        j
    }
}

/// Register the camera to the boards the calibrated lidars of `cal` place (at their translations in `cal`);
/// `None` when too few boards register or the fit is not trustworthy (see the module docs).
pub(crate) fn register(input: &SolveInput, cal: &Calibration) -> Option<CameraStart> {
    let report = cal.camera.as_ref()?;
    let camera = input.sensors.iter().find(|s| s.name == report.sensor)?;
    let model = camera.camera.as_ref()?;
    let cam_cal = cal.sensor(&camera.name)?;
    let lidars: Vec<(NominalSensor, [f64; 3])> = input
        .sensors
        .iter()
        .filter(|s| s.kind == SensorKind::Lidar)
        .filter_map(|s| {
            let c = cal.sensor(&s.name).filter(|c| c.calibrated)?;
            let mut n = s.clone();
            n.translation_m = c.translation_m;
            n.rotation_deg = c.rotation_deg;
            Some((n, c.rotation_deg.map(f64::to_radians)))
        })
        .collect();
    let mut scratch = Vec::new();
    let (apexes, views) = board_views(input, &lidars, Method::Exact, &mut scratch);
    let intr = Intrinsics::from_datasheet(model);
    let board = &input.targets.chessboard;
    let names: Vec<&str> = lidars.iter().map(|(s, _)| s.name.as_str()).collect();
    let boards: Vec<Board> = apexes
        .iter()
        .zip(&views)
        .filter_map(|(a, v)| {
            let (centre_n, columns_n, height_m) = normalised(board, &intr, &v.corners_px)?;
            Some(Board {
                centre_n,
                columns_n,
                height_m,
                vehicle: v.centre,
                lidar: names.iter().position(|n| *n == a.lidar)?,
            })
        })
        .collect();
    if boards.len() < MIN_BOARDS {
        return None;
    }
    // The Kabsch start takes the image as a pinhole at the lens marking.
    let pairs: Vec<(DVec3, DVec3)> = boards.iter().map(|b| (b.at(1.0, 0.0), b.vehicle)).collect();
    let (vehicle_from_optical, t) = kabsch(&pairs)?;
    let (roll, pitch, yaw) =
        rpy_from_rotation(&(vehicle_from_optical * BODY_FROM_OPTICAL.transpose()));
    let m = RegistrationModel {
        boards,
        lidars: lidars.len(),
        nominal_camera_xy: [cam_cal.translation_m[0], cam_cal.translation_m[1]],
        k1_prior: (model.distortion[0], model.distortion_sigma[0]),
    };
    let mut x0 = vec![roll, pitch, yaw, t.x, t.y, t.z, 1.0, model.distortion[0]];
    x0.extend(std::iter::repeat_n(0.0, 2 * m.lidars));
    let out = lm::solve(&m, DVector::from_vec(x0));
    let x = &out.x;
    let fit = 3 * m.boards.len();
    let rms_m = (out.residuals.rows(0, fit).norm_squared() / fit as f64).sqrt();
    let k = x[6];
    let trusted = out.summary.converged
        && rms_m < MAX_RMS_M
        && (FOCAL_SCALE_RANGE.0..=FOCAL_SCALE_RANGE.1).contains(&k);
    if !trusted {
        return None;
    }
    let placed = |l: usize| m.boards.iter().any(|b| b.lidar == l);
    Some(CameraStart {
        boards: m.boards.len(),
        rms_m,
        focal_scale: k,
        translation_m: [x[3], x[4], x[5]],
        rotation_deg: [x[0], x[1], x[2]].map(f64::to_degrees),
        lidar_shift_m: (0..m.lidars)
            .filter(|&l| placed(l))
            .map(|l| {
                (
                    names[l].to_string(),
                    [x[SHIFTS + 2 * l], x[SHIFTS + 1 + 2 * l]],
                )
            })
            .collect(),
    })
}

/// `cal` (the exact steps' result) with the camera and the lidars' horizontal positions moved to where
/// [`register`] puts them, the camera's focal length scaled by its `k`; `cal` unchanged when it does not
/// register.
pub(crate) fn apply(input: &SolveInput, cal: &mut Calibration) -> Option<CameraStart> {
    let reg = register(input, cal)?;
    let camera = cal.camera.as_ref()?.sensor.clone();
    for s in &mut cal.sensors {
        if s.name == camera {
            s.translation_m = reg.translation_m;
            s.rotation_deg = reg.rotation_deg;
            let model = input
                .sensors
                .iter()
                .find(|n| n.name == camera)
                .and_then(|n| n.camera.as_ref());
            if let Some(m) = model {
                s.fx_px = Some(m.fx_px() * reg.focal_scale);
                s.fy_px = Some(m.fy_px() * reg.focal_scale);
                s.focal_mm = Some(m.focal_mm * reg.focal_scale);
            }
        } else if let Some(d) = reg.lidar_shift_m.get(&s.name) {
            s.translation_m[0] += d[0];
            s.translation_m[1] += d[1];
        }
    }
    Some(reg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vertical board turned 17–29° and off-axis: its centre from the image alone, to 0.5 % of its depth. The
    /// column's projected height is exact for a column parallel to the image plane; here the camera pitches 2°
    /// and the boards stand 3–8° off its axis, which changes the height by about their product (0.26 %).
    #[test]
    fn a_boards_centre_comes_from_its_image() {
        let board = ChessboardTarget {
            inner_corners: [7, 5],
            square_m: 0.1,
            margin_m: 0.05,
            centre_height_m: 1.0,
            nir_reflectivity_white: 0.8,
            nir_reflectivity_black: 0.05,
        };
        let intr = Intrinsics {
            fx: 900.0,
            fy: 960.0,
            cx: 360.0,
            cy: 288.0,
            distortion: [0.0; 5],
        };
        let optical_from_vehicle =
            (rotation_from_rpy(0.0, 0.035, 0.0) * BODY_FROM_OPTICAL).transpose();
        for (centre, heading) in [
            (DVec3::new(7.0, 1.2, 0.4), 0.5_f64),
            (DVec3::new(4.0, -1.0, -0.2), -0.3),
        ] {
            // Board right and up in the vehicle frame (x forward, y left, z up).
            let right = DVec3::new(heading.sin(), -heading.cos(), 0.0);
            let mut corners = Vec::new();
            for r in 0..5 {
                for c in 0..7 {
                    let (x, y) = ((c as f64 - 3.0) * 0.1, (2.0 - r as f64) * 0.1);
                    let p = optical_from_vehicle * (centre + right * x + DVec3::Z * y);
                    corners.push(intr.project_pinhole_with_jacobian(p).0);
                }
            }
            let want = optical_from_vehicle * centre;
            let (centre_n, columns_n, height_m) = normalised(&board, &intr, &corners).unwrap();
            let got = Board {
                centre_n,
                columns_n,
                height_m,
                vehicle: DVec3::ZERO,
                lidar: 0,
            }
            .at(1.0, 0.0);
            assert!((got - want).length() < 5e-3 * want.z, "{got} vs {want}");
        }
    }

    #[test]
    fn kabsch_recovers_a_rotation_and_translation() {
        let r = rotation_from_rpy(0.1, -0.2, 0.7);
        let t = DVec3::new(1.0, -2.0, 0.5);
        let pts = [
            DVec3::new(0.0, 0.0, 5.0),
            DVec3::new(1.0, 0.0, 7.0),
            DVec3::new(0.0, 1.0, 9.0),
            DVec3::new(-1.0, 0.5, 4.0),
        ];
        let pairs: Vec<(DVec3, DVec3)> = pts.iter().map(|p| (*p, r * *p + t)).collect();
        let (rr, tt) = kabsch(&pairs).unwrap();
        assert!((rr - r).to_cols_array().iter().all(|v| v.abs() < 1e-12));
        assert!((tt - t).length() < 1e-12);
    }
}
