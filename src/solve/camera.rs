//! Steps 3 and 4: the camera's roll, pitch and yaw (the paper's §4.2.1, eq. 19–26) and its focal length
//! (§4.2.2, eq. 27–28).
//!
//! The board centre (target 3, an inner corner) stands directly above target 2's apex at a known height, so the
//! calibrated lidar gives its vehicle-frame position: the apex `p_c*` of the levelled frame through
//! `vehicle = Rz(yaw)·p* + t` (eq. 19/21, translations known), with z replaced by the known height. Its pixel
//! follows from the pinhole model of eq. 22–24 — in our optical frame (x right, y down, z forward; eq. 17 is
//! [`BODY_FROM_OPTICAL`]) `u = u0 + (f/dy)·x/z`, `v = v0 + (f/dz)·y/z` — and eq. 26 stacks N ≥ 3 placements for
//! L-M over `(roll, pitch, yaw)` with the translation known.
//!
//! * [`Method::Paper`](super::Method): board centres only, nominal focal length, solved on every 3-placement
//!   subset (Tables 5–6) and averaged; then eq. 27 once, `f = d·n·(h_CCD/H_CCD)/h`, with `n` the pixel height of
//!   the board's corner grid, `h` its physical height, `d` its distance along the optical axis and
//!   `h_CCD/H_CCD` our vertical pixel pitch (the paper's c = 0.0063 mm/px is 3.6 mm / 576 rounded).
//! * [`Method::Exact`](super::Method): all corners of every placement, jointly over roll, pitch, yaw, the focal
//!   length and each board's heading (the board is vertical and centred above the apex, its heading is not
//!   measured), which also solves eq. 27's focal length simultaneously with the orientation.

use glam::DVec3;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::lm::{self, Model};
use super::{
    above_ground, item_seed, preprocess, v3, v_fit, CameraPlacement, CameraReport, Method,
    NominalSensor, SolveError, SolveInput, Warning,
};
use crate::geometry::rot_z;
use crate::pinhole::{d_optical_from_vehicle_rpy, optical_from_vehicle_rpy, Intrinsics};
use crate::rig::TargetKind;
use crate::rig::{CameraDatasheet, ChessboardTarget};

/// Steps 3–4's camera: the datasheet's pinhole (its principal point, no distortion) with the focal length
/// solved in millimetres and turned into pixels by the pixel pitch, `fx = f/dy`, `fy = f/dz` (eq. 22–24).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FocalPinhole {
    /// The datasheet's intrinsics: [`Self::at`] keeps their principal point.
    pub nominal: Intrinsics,
    /// Pixel pitch `[dy, dz]`, millimetres.
    pub pitch_mm: [f64; 2],
}

impl FocalPinhole {
    /// The datasheet's pixel pitch and nominal principal point.
    pub(crate) fn from_datasheet(m: &CameraDatasheet) -> Self {
        Self {
            nominal: Intrinsics::from_datasheet(m),
            pitch_mm: [m.pixel_pitch_um[0] / 1000.0, m.pixel_pitch_um[1] / 1000.0],
        }
    }

    /// The pinhole intrinsics at focal length `focal_mm`.
    pub fn at(&self, focal_mm: f64) -> Intrinsics {
        Intrinsics {
            fx: focal_mm / self.pitch_mm[0],
            fy: focal_mm / self.pitch_mm[1],
            distortion: [0.0; 5],
            ..self.nominal
        }
    }

    /// Eq. 22–24: pixel of a camera-optical-frame point at focal length `focal_mm`.
    pub fn project(&self, focal_mm: f64, o: DVec3) -> [f64; 2] {
        self.at(focal_mm).project_pinhole_with_jacobian(o).0
    }

    /// The pixel, `∂(u, v)/∂o` and `∂(u, v)/∂f` (`∂u/∂fx · 1/dy`, `∂v/∂fy · 1/dz`).
    fn project_with_derivatives(
        &self,
        focal_mm: f64,
        o: DVec3,
    ) -> ([f64; 2], [DVec3; 2], [f64; 2]) {
        let (uv, d_point, d_fxy) = self.at(focal_mm).project_pinhole_with_jacobian(o);
        (
            uv,
            d_point,
            [d_fxy[0] / self.pitch_mm[0], d_fxy[1] / self.pitch_mm[1]],
        )
    }
}

/// Eq. 26: board centres (vehicle frame) and their pixels; unknowns `[roll, pitch, yaw]`, focal fixed.
pub(crate) struct CentreModel {
    pub intr: FocalPinhole,
    pub focal_mm: f64,
    pub camera_position: DVec3,
    pub centres: Vec<DVec3>,
    pub pixels: Vec<[f64; 2]>,
}

impl Model for CentreModel {
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let r = optical_from_vehicle_rpy([x[0], x[1], x[2]]);
        let mut out = DVector::zeros(2 * self.centres.len());
        for (i, (c, px)) in self.centres.iter().zip(&self.pixels).enumerate() {
            let uv = self
                .intr
                .project(self.focal_mm, r * (*c - self.camera_position));
            out[2 * i] = uv[0] - px[0];
            out[2 * i + 1] = uv[1] - px[1];
        }
        out
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let rpy = [x[0], x[1], x[2]];
        let r = optical_from_vehicle_rpy(rpy);
        let dr = d_optical_from_vehicle_rpy(rpy);
        let mut j = DMatrix::zeros(2 * self.centres.len(), 3);
        for (i, c) in self.centres.iter().enumerate() {
            let p = *c - self.camera_position;
            let (_, duv, _) = self.intr.project_with_derivatives(self.focal_mm, r * p);
            for (k, d) in dr.iter().enumerate() {
                let dop = *d * p;
                j[(2 * i, k)] = duv[0].dot(dop);
                j[(2 * i + 1, k)] = duv[1].dot(dop);
            }
        }
        j
    }
}

/// One placement for the joint model: board centre (vehicle frame) and all its corners' pixels in canonical
/// order (row 0 at the top of the image, column 0 at its left).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BoardView {
    pub centre: DVec3,
    pub corners_px: Vec<[f64; 2]>,
}

/// The board's horizontal "right as seen by the camera" axis for a board facing heading `gamma` (its normal
/// `(cos γ, sin γ, 0)` points towards the camera): `ẑ × n`.
pub fn board_right(gamma: f64) -> DVec3 {
    DVec3::new(-gamma.sin(), gamma.cos(), 0.0)
}

/// Board-plane offsets `(right, up)` of corner `(col, row)` from the centre, metres.
pub fn corner_offset(board: &ChessboardTarget, col: u32, row: u32) -> (f64, f64) {
    let cx = (board.inner_corners[0] as f64 - 1.0) / 2.0;
    let cy = (board.inner_corners[1] as f64 - 1.0) / 2.0;
    (
        (col as f64 - cx) * board.square_m,
        (cy - row as f64) * board.square_m,
    )
}

/// Exact camera model: unknowns `[roll, pitch, yaw, focal_mm, γ_1 … γ_N]`.
pub(crate) struct JointModel {
    pub intr: FocalPinhole,
    pub board: ChessboardTarget,
    pub camera_position: DVec3,
    pub views: Vec<BoardView>,
}

impl JointModel {
    fn visit(
        &self,
        x: &DVector<f64>,
        mut f: impl FnMut(usize, [f64; 2], [[f64; 2]; 4], usize, [f64; 2]),
    ) {
        let rpy = [x[0], x[1], x[2]];
        let focal = x[3];
        let r = optical_from_vehicle_rpy(rpy);
        let dr = d_optical_from_vehicle_rpy(rpy);
        let cols = self.board.inner_corners[0];
        let mut row_i = 0;
        for (i, view) in self.views.iter().enumerate() {
            let gamma = x[4 + i];
            let right = board_right(gamma);
            let d_right = DVec3::new(-gamma.cos(), -gamma.sin(), 0.0);
            for (k, px) in view.corners_px.iter().enumerate() {
                let (c, rr) = ((k as u32) % cols, (k as u32) / cols);
                let (a, b) = corner_offset(&self.board, c, rr);
                let p = view.centre + right * a + DVec3::Z * b - self.camera_position;
                let o = r * p;
                let (uv, duv, df) = self.intr.project_with_derivatives(focal, o);
                let mut d = [[0.0; 2]; 4];
                for (m, dm) in dr.iter().enumerate() {
                    let dop = *dm * p;
                    d[m] = [duv[0].dot(dop), duv[1].dot(dop)];
                }
                d[3] = df;
                let dog = r * (d_right * a);
                f(
                    row_i,
                    [uv[0] - px[0], uv[1] - px[1]],
                    d,
                    i,
                    [duv[0].dot(dog), duv[1].dot(dog)],
                );
                row_i += 2;
            }
        }
    }

    fn rows(&self) -> usize {
        self.views.iter().map(|v| 2 * v.corners_px.len()).sum()
    }
}

impl Model for JointModel {
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut out = DVector::zeros(self.rows());
        self.visit(x, |row, e, _, _, _| {
            out[row] = e[0];
            out[row + 1] = e[1];
        });
        out
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(self.rows(), 4 + self.views.len());
        self.visit(x, |row, _, d, i, dg| {
            for (m, dm) in d.iter().enumerate() {
                j[(row, m)] = dm[0];
                j[(row + 1, m)] = dm[1];
            }
            j[(row, 4 + i)] = dg[0];
            j[(row + 1, 4 + i)] = dg[1];
        });
        j
    }
}

/// Put detected corners in canonical order (row 0 at the top of the image, column 0 at its left), whatever
/// corner the detector started from. `None` when the count does not match the board.
pub(crate) fn canonical_corners(
    board: &ChessboardTarget,
    corners: &[[f64; 2]],
) -> Option<Vec<[f64; 2]>> {
    let (cols, rows) = (
        board.inner_corners[0] as usize,
        board.inner_corners[1] as usize,
    );
    if corners.len() != cols * rows || cols < 2 || rows < 2 {
        return None;
    }
    let mut c = corners.to_vec();
    if c[0][1] > c[c.len() - 1][1] {
        c.reverse();
    }
    if c[0][0] > c[cols - 1][0] {
        for r in 0..rows {
            c[r * cols..(r + 1) * cols].reverse();
        }
    }
    Some(c)
}

/// The board centre's pixel: the central inner corner (odd × odd grids), else the mean of the central ones.
pub(crate) fn centre_pixel(board: &ChessboardTarget, canonical: &[[f64; 2]]) -> [f64; 2] {
    let (cols, rows) = (
        board.inner_corners[0] as usize,
        board.inner_corners[1] as usize,
    );
    let cs: Vec<usize> = if cols % 2 == 1 {
        vec![cols / 2]
    } else {
        vec![cols / 2 - 1, cols / 2]
    };
    let rs: Vec<usize> = if rows % 2 == 1 {
        vec![rows / 2]
    } else {
        vec![rows / 2 - 1, rows / 2]
    };
    let mut s = [0.0, 0.0];
    let mut n = 0.0;
    for &r in &rs {
        for &c in &cs {
            s[0] += canonical[r * cols + c][0];
            s[1] += canonical[r * cols + c][1];
            n += 1.0;
        }
    }
    [s[0] / n, s[1] / n]
}

/// Eq. 27: `f = d · n · pitch_v / h` for one view — `n` the pixel height of the corner grid's central column,
/// `h` its physical height, `d` the board centre's depth along the optical axis.
pub(crate) fn eq27_focal_mm(
    board: &ChessboardTarget,
    intr: &FocalPinhole,
    canonical: &[[f64; 2]],
    depth_m: f64,
) -> f64 {
    let (cols, rows) = (
        board.inner_corners[0] as usize,
        board.inner_corners[1] as usize,
    );
    let c = cols / 2;
    let top = canonical[c];
    let bottom = canonical[(rows - 1) * cols + c];
    let n = ((bottom[0] - top[0]).powi(2) + (bottom[1] - top[1]).powi(2)).sqrt();
    let h = (rows - 1) as f64 * board.square_m;
    depth_m * n * intr.pitch_mm[1] / h
}

/// One row of Tables 5/6: a subset's solution and its residuals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraSubsetRow {
    pub placements: Vec<usize>,
    pub rotation_deg: [f64; 3],
    /// `[u_1 − û_1, v_1 − v̂_1, …]` (Table 5: f_{2i−1} ↔ u_i, f_{2i} ↔ v_i), pixels.
    pub residuals_px: Vec<f64>,
    pub converged: bool,
    pub condition_number: f64,
}

/// A V apex found by one lidar, in the vehicle frame via the calibrated lidar.
pub(super) struct Apex {
    frame: usize,
    target_id: u32,
    pub(super) lidar: String,
    vehicle_xy: [f64; 2],
}

/// Steps 3–4. `lidars` are the calibrated lidars (name, vehicle_from_lidar-as-(roll, pitch, yaw), model).
pub(super) fn solve_camera(
    input: &SolveInput,
    camera: &NominalSensor,
    lidars: &[(NominalSensor, [f64; 3])],
    method: Method,
    warnings: &mut Vec<Warning>,
) -> Result<Option<CameraReport>, SolveError> {
    let cam_model = camera
        .camera
        .as_ref()
        .ok_or_else(|| SolveError::MissingModel {
            sensor: camera.name.clone(),
            kind: "camera",
        })?;
    let board = &input.targets.chessboard;
    let intr = FocalPinhole::from_datasheet(cam_model);
    let nominal_focal = cam_model.focal_mm;
    let cam_pos = v3(camera.translation_m);
    let step = "camera orientation (targets 2+3)".to_string();
    let (apexes, views) = board_views(input, lidars, method, warnings);
    if views.is_empty() {
        warnings.push(Warning::StepSkipped {
            sensor: camera.name.clone(),
            step,
            reason: "no board placement with both a lidar apex and detected corners".into(),
        });
        return Ok(None);
    }
    if views.len() < 3 {
        warnings.push(Warning::TooFewPlacements {
            sensor: camera.name.clone(),
            step: step.clone(),
            found: views.len(),
            needed: 3,
        });
    }
    let centre_px: Vec<[f64; 2]> = views
        .iter()
        .map(|v| centre_pixel(board, &v.corners_px))
        .collect();
    let x0 = nalgebra::DVector::from_vec(camera.rotation_deg.map(f64::to_radians).to_vec());
    let centre_model = |focal: f64, idx: &[usize]| CentreModel {
        intr,
        focal_mm: focal,
        camera_position: cam_pos,
        centres: idx.iter().map(|&i| views[i].centre).collect(),
        pixels: idx.iter().map(|&i| centre_px[i]).collect(),
    };
    let all: Vec<usize> = (0..views.len()).collect();
    let mut subsets = Vec::new();
    let (rpy, focal, summary, headings) = match method {
        Method::Paper => {
            // Tables 5–6: every 3-placement subset, the plain mean of their angles.
            let combos = combinations3(views.len());
            let mut sum = [0.0; 3];
            for c in &combos {
                let m = centre_model(nominal_focal, c);
                let out = lm::solve(&m, x0.clone());
                let r = [out.x[0], out.x[1], out.x[2]];
                for k in 0..3 {
                    sum[k] += r[k];
                }
                subsets.push(CameraSubsetRow {
                    placements: c.iter().map(|&i| apexes[i].frame).collect(),
                    rotation_deg: r.map(f64::to_degrees),
                    residuals_px: out.residuals.iter().copied().collect(),
                    converged: out.summary.converged,
                    condition_number: out.summary.condition_number,
                });
                if !out.summary.converged {
                    warnings.push(Warning::NotConverged {
                        sensor: camera.name.clone(),
                        step: format!("{step}, subset {c:?}"),
                        termination: out.summary.termination.to_string(),
                    });
                }
            }
            let m = centre_model(nominal_focal, &all);
            let out = lm::solve(&m, x0.clone());
            let rpy = if combos.is_empty() {
                [out.x[0], out.x[1], out.x[2]]
            } else {
                sum.map(|s| s / combos.len() as f64)
            };
            // Step 4, eq. 27 once with the orientation found with the nominal focal length.
            let r = optical_from_vehicle_rpy(rpy);
            let f: f64 = views
                .iter()
                .map(|v| eq27_focal_mm(board, &intr, &v.corners_px, (r * (v.centre - cam_pos)).z))
                .sum::<f64>()
                / views.len() as f64;
            (rpy, f, out.summary, None)
        }
        Method::Exact | Method::Joint => {
            let jm = JointModel {
                intr,
                board: board.clone(),
                camera_position: cam_pos,
                views: views.clone(),
            };
            let mut x = vec![x0[0], x0[1], x0[2], nominal_focal];
            for v in &views {
                // Start facing the camera.
                let d = cam_pos - v.centre;
                x.push(d.y.atan2(d.x));
            }
            let out = lm::solve(&jm, nalgebra::DVector::from_vec(x));
            let headings: Vec<f64> = (0..views.len()).map(|i| out.x[4 + i]).collect();
            (
                [out.x[0], out.x[1], out.x[2]],
                out.x[3],
                out.summary,
                Some(headings),
            )
        }
    };
    if !summary.converged {
        warnings.push(Warning::NotConverged {
            sensor: camera.name.clone(),
            step: step.clone(),
            termination: summary.termination.to_string(),
        });
    }
    let placements = camera_placements(
        board,
        &intr,
        cam_pos,
        rpy,
        focal,
        &apexes,
        &views,
        &centre_px,
        headings.as_deref(),
    );
    Ok(Some(CameraReport {
        sensor: camera.name.clone(),
        rotation_deg: rpy.map(f64::to_degrees),
        focal_mm: focal,
        nominal_focal_mm: nominal_focal,
        lm: summary,
        subsets,
        placements,
    }))
}

/// Every board placement with both detected corners (canonical order) and a lidar apex under it: the board
/// centre in the vehicle frame from the lidar that finds the V (the one the log names first).
pub(super) fn board_views(
    input: &SolveInput,
    lidars: &[(NominalSensor, [f64; 3])],
    method: Method,
    warnings: &mut Vec<Warning>,
) -> (Vec<Apex>, Vec<BoardView>) {
    let board = &input.targets.chessboard;
    let mut apexes = Vec::new();
    let mut views = Vec::new();
    for frame in &input.frames {
        for t in frame
            .targets
            .iter()
            .filter(|t| t.kind == TargetKind::VCorner && t.carries_chessboard)
        {
            let Some(corners) = frame
                .board_corners_px
                .as_ref()
                .and_then(|c| canonical_corners(board, c))
            else {
                warnings.push(Warning::BoardNotDetected {
                    frame: frame.index,
                    target_id: t.id,
                });
                continue;
            };
            // The lidar the log names first, then any other that finds the V.
            let mut order: Vec<&(NominalSensor, [f64; 3])> = lidars.iter().collect();
            order.sort_by_key(|(s, _)| t.aimed_at.as_deref() != Some(s.name.as_str()));
            let mut apex = None;
            let mut reasons = Vec::new();
            for (s, rpy) in order {
                let (Some(model), Some(scan)) = (s.lidar.as_ref(), frame.scans.get(&s.name)) else {
                    continue;
                };
                let levelled = super::lidar_tilt::levelled_from_lidar(rpy[0], rpy[1]);
                let seed = item_seed(frame.index, &s.name, t.id);
                match preprocess::find_v(
                    scan,
                    model,
                    &above_ground(s, input.ground_height_m),
                    &levelled,
                    t.approx_position_m,
                    &input.targets.v_corner,
                    seed,
                    v_fit(method),
                ) {
                    Ok(v) => {
                        // Eq. 19/21: levelled → vehicle is Rz(yaw) plus the known translation.
                        let p = rot_z(rpy[2])
                            * DVec3::new(v.apex_levelled[0], v.apex_levelled[1], 0.0)
                            + v3(s.translation_m);
                        apex = Some(Apex {
                            frame: frame.index,
                            target_id: t.id,
                            lidar: s.name.clone(),
                            vehicle_xy: [p.x, p.y],
                        });
                        break;
                    }
                    Err(e) => reasons.push(format!("{}: {e}", s.name)),
                }
            }
            match apex {
                Some(a) => {
                    views.push(BoardView {
                        centre: DVec3::new(
                            a.vehicle_xy[0],
                            a.vehicle_xy[1],
                            input.ground_height_m + board.centre_height_m,
                        ),
                        corners_px: corners,
                    });
                    apexes.push(a);
                }
                None => warnings.push(Warning::TargetNotFound {
                    frame: frame.index,
                    target_id: t.id,
                    kind: t.kind,
                    sensor: t.aimed_at.clone().unwrap_or_default(),
                    reason: if reasons.is_empty() {
                        "no lidar scan".into()
                    } else {
                        reasons.join("; ")
                    },
                }),
            }
        }
    }
    (apexes, views)
}

/// Each placement's residuals with the final camera (`rpy`, `focal`; exact: with its fitted board `headings`).
#[allow(clippy::too_many_arguments)]
fn camera_placements(
    board: &ChessboardTarget,
    intr: &FocalPinhole,
    cam_pos: DVec3,
    rpy: [f64; 3],
    focal: f64,
    apexes: &[Apex],
    views: &[BoardView],
    centre_px: &[[f64; 2]],
    headings: Option<&[f64]>,
) -> Vec<CameraPlacement> {
    let r = optical_from_vehicle_rpy(rpy);
    apexes
        .iter()
        .zip(views)
        .enumerate()
        .map(|(i, (a, v))| {
            let uv = intr.project(focal, r * (v.centre - cam_pos));
            let corners_rms_px = headings.map(|h| {
                let right = board_right(h[i]);
                let cols = board.inner_corners[0];
                let ss: f64 = v
                    .corners_px
                    .iter()
                    .enumerate()
                    .map(|(k, px)| {
                        let (a, b) = corner_offset(board, k as u32 % cols, k as u32 / cols);
                        let p = v.centre + right * a + DVec3::Z * b;
                        let q = intr.project(focal, r * (p - cam_pos));
                        (q[0] - px[0]).powi(2) + (q[1] - px[1]).powi(2)
                    })
                    .sum();
                (ss / v.corners_px.len() as f64).sqrt()
            });
            CameraPlacement {
                frame: a.frame,
                target_id: a.target_id,
                lidar: a.lidar.clone(),
                centre_vehicle_m: v.centre.to_array(),
                centre_px: centre_px[i],
                centre_residual_px: [uv[0] - centre_px[i][0], uv[1] - centre_px[i][1]],
                corners_rms_px,
                focal_eq27_mm: eq27_focal_mm(
                    board,
                    intr,
                    &v.corners_px,
                    (r * (v.centre - cam_pos)).z,
                ),
                board_heading_deg: headings.as_ref().map(|h| h[i].to_degrees()),
            }
        })
        .collect()
}

fn combinations3(n: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                out.push(vec![a, b, c]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::lm::Problem;
    use levenberg_marquardt::differentiate_numerically;

    fn board() -> ChessboardTarget {
        ChessboardTarget {
            inner_corners: [7, 5],
            square_m: 0.1,
            margin_m: 0.05,
            centre_height_m: 1.025,
            nir_reflectivity_white: 0.8,
            nir_reflectivity_black: 0.06,
        }
    }

    fn intr() -> FocalPinhole {
        FocalPinhole::from_datasheet(&crate::rig::tests::camera())
    }

    #[test]
    fn joint_and_centre_jacobians_match_numerical() {
        let cam = DVec3::new(1.9, 0.0, 1.55);
        let views = vec![
            BoardView {
                centre: DVec3::new(7.0, -0.1, 1.025),
                corners_px: vec![[300.0, 200.0]; 35],
            },
            BoardView {
                centre: DVec3::new(5.5, 1.0, 1.025),
                corners_px: vec![[100.0, 250.0]; 35],
            },
        ];
        let model = JointModel {
            intr: intr(),
            board: board(),
            camera_position: cam,
            views: views.clone(),
        };
        let x = DVector::from_vec(vec![0.02, 0.015, -0.01, 6.0, 3.0, 2.9]);
        let mut p = Problem {
            model: &model,
            x: x.clone(),
        };
        let num = differentiate_numerically(&mut p).unwrap();
        let ana = model.jacobian(&x);
        let rel = (&num - &ana).abs().max() / ana.abs().max();
        assert!(rel < 1e-6, "joint jacobian rel err {rel}");

        let cm = CentreModel {
            intr: intr(),
            focal_mm: 6.0,
            camera_position: cam,
            centres: views.iter().map(|v| v.centre).collect(),
            pixels: vec![[300.0, 200.0], [100.0, 250.0]],
        };
        let x = DVector::from_vec(vec![0.02, 0.015, -0.01]);
        let mut p = Problem {
            model: &cm,
            x: x.clone(),
        };
        let num = differentiate_numerically(&mut p).unwrap();
        let ana = cm.jacobian(&x);
        let rel = (&num - &ana).abs().max() / ana.abs().max();
        assert!(rel < 1e-6, "centre jacobian rel err {rel}");
    }

    #[test]
    fn canonical_order_undoes_a_half_turn() {
        let b = board();
        let grid: Vec<[f64; 2]> = (0..35)
            .map(|k| [(k % 7) as f64 * 10.0, (k / 7) as f64 * 10.0])
            .collect();
        let mut rev = grid.clone();
        rev.reverse();
        assert_eq!(canonical_corners(&b, &rev).unwrap(), grid);
        let mut mirrored = grid.clone();
        for r in 0..5 {
            mirrored[r * 7..(r + 1) * 7].reverse();
        }
        assert_eq!(canonical_corners(&b, &mirrored).unwrap(), grid);
        assert_eq!(centre_pixel(&b, &grid), [30.0, 20.0]);
        assert!(canonical_corners(&b, &grid[..34]).is_none());
    }

    #[test]
    fn projection_of_the_optical_axis_is_the_principal_point() {
        let i = intr();
        let principal_px = [i.nominal.cx, i.nominal.cy];
        let uv = i.project(6.0, DVec3::new(0.0, 0.0, 5.0));
        assert_eq!(uv, principal_px);
        // Camera looking along vehicle +x: a point ahead and to the left lands left of centre (smaller u).
        let r = optical_from_vehicle_rpy([0.0, 0.0, 0.0]);
        let o = r * DVec3::new(5.0, 0.5, -0.2);
        let uv = i.project(6.0, o);
        assert!(uv[0] < principal_px[0] && uv[1] > principal_px[1], "{uv:?}");
    }
}
