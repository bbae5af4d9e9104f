//! `--method joint`: one nonlinear least-squares problem over the whole rig, started from the exact pipeline.
//!
//! Unknowns: every lidar's and the camera's 6-DoF `vehicle_from_sensor` (`[tx, ty, tz, roll, pitch, yaw]`), the
//! camera intrinsics `fx, fy, cx, cy` (+ Brown–Conrady `k1 k2 p1 p2 k3` when switched on), and each target
//! placement's pose on the ground `[x, y, yaw]` (a board-carrying V also has the board's own yaw). The facts that
//! tie it together: every target stands on the ground plane `z = ground_height_m`; the chessboard's centre is
//! directly above its V's apex at `targets.chessboard.centre_height_m` (scene::build), which ties the camera to
//! the lidars.
//!
//! Evidence, each residual divided by its group's noise σ (metres for lidar, pixels for corners):
//! * every detected chessboard corner of every frame, reprojected (px);
//! * lidar returns on target 1 against its plane (inside the face, away from its edges), all layers and echoes,
//!   associated by position with the exact pipeline's result — as a range error along the return's ray (the
//!   offset across the plane over `n·r̂`: range noise lies along the ray, and the offset across an oblique plane
//!   would reward turning the plane towards the line of sight);
//! * lidar returns on a V (target 2), point-to-segment against the rigid V as the exact pipeline's template
//!   ([`super::v_template`]) models it, in 3-D through the lidar's full pose: per return the signed
//!   horizontal distance to the nearer face's plane (along the ray, as on target 1), or in front of the apex the
//!   distance to the apex edge;
//!   the apex zone included (the outer ends and the top are left out: mixed footprints, ends quantised by
//!   the azimuth step). The apex zone matters: with plane distances alone (the two planes' intersection,
//!   apex zone dropped) the apex of a V 10–14 m away came out 8–12 mm sideways on noisy data and the
//!   lidars' yaw up to 0.05° off with it;
//! * target 1's chord ends (the preprocessing's sub-step edges), each end's ray met with the triangle's plane,
//!   against the slanted edges, weighed by [`EDGE_SIGMA_REF_M`] over the end's own σ;
//! * ground returns the preprocessing selects (pencil beams only) against `z = ground`.
//!
//! Priors: every quantity the rig description states, at the operator's σ — each sensor's nominal translation
//! and rotation, the camera's fx, fy (lens marking and pixel pitch), principal point and (when any of its σ is
//! above 0) distortion; a σ of 0 holds the quantity ([`EXACT_PRIOR_SIGMA`]). They are weak where the data speak
//! (heights, relative poses, intrinsics) and decide only the gauge — what no target can fix (docs/conventions.md):
//! the rig's mean x, y (the taped translations, σ/√n) and its heading, for which the apex of every
//! straight-ahead V aimed at a lidar lies on the line through that lidar parallel to the vehicle x axis (fig. 14),
//! σ [`APEX_LINE_PRIOR_SIGMA_M`]. The result carries the gauge ([`super::Gauge`]) and every sensor pair's
//! relative pose ([`super::RelativePose`]), each with its 1σ. A prior the data contradict (standardised
//! residual over [`PRIOR_CONTRADICTED_SIGMAS`], or its group failing a χ² test at 0.3 %) is a
//! [`Warning::NominalContradicted`] naming the sensor, the quantity, the nominal and the data's estimate; a
//! single contradicted prior is then set aside (σ × [`CONTRADICTED_PRIOR_RELEASE`]) and the problem solved
//! again, so that a slipped tape does not pull its quantity by σ_data²/σ_prior² of the slip.
//! Nothing is taken from ground truth or from the simulator's settings: the range σ of each lidar is measured
//! from its scans ([`super::noise`]).
//!
//! Robust loss: Huber by iteratively reweighted least squares — a first solve at the groups' starting σ, then
//! [`IRLS_ROUNDS`] rounds; before each round
//! every evidence group's σ is re-estimated as 1.4826·median|r| (floored, [`SIGMA_FLOORS`]) and a row with
//! `|r| > 1.345·σ` gets the weight `1.345·σ/|r|`.
//!
//! Solver: Levenberg–Marquardt on the normal equations built from sparse rows (each row touches at most 19 of
//! ~80–100 unknowns), a dense Cholesky of the small `n × n` system ([`LinearSolver::Sparse`]); the dense
//! alternative feeds the full Jacobian to the `levenberg-marquardt` crate ([`LinearSolver::Dense`]).
//! `cargo bench --bench joint -- DATASET` times both on the same problem.
//!
//! Uncertainty: `C = s²·(JᵀWJ)⁻¹` with `s² = max(1, SSR/(m − n))` (the groups' σ are already re-estimated
//! from their residuals; the factor only inflates, so noise-free data cannot shrink what the priors alone fix
//! below the operator's σ); its diagonal gives every parameter's 1σ, and the relative poses' and the gauge's
//! follow by propagation. A parameter whose 1σ is above its threshold (a pose's x, y and yaw excepted: the
//! gauge; the relative poses are checked instead), or a near-null direction of the normalised information
//! matrix, gives [`Warning::Unobservable`].

use std::collections::BTreeMap;

use glam::DVec3;
use nalgebra::{DMatrix, DVector};

use super::camera::{board_right, canonical_corners, corner_offset};
use super::lidar_tilt::{levelled_from_lidar, MIN_RAY_INCIDENCE};
use super::lm::{self, LmSummary, Model};
use super::preprocess::chord_end_weight;
use super::{
    above_ground, item_seed, preprocess, Calibration, JointReport, ResidualGroup,
    SensorUncertainty, SolveInput, Warning,
};
use crate::geometry::{
    d_rot_z, rot_z, rotation_and_derivatives, RigidTransform, BODY_FROM_OPTICAL,
};
use crate::pinhole::Intrinsics;
use crate::rig::{CameraDatasheet, LidarDatasheet, SensorKind, TargetDimensions, TargetKind};
use crate::stats::upper_median;

/// A chord end whose along-chord σ is this has weight 1 in its group (the group's σ is re-estimated).
pub const EDGE_SIGMA_REF_M: f64 = 0.005;
/// A quantity the rig description states with σ = 0 ("known exactly") is held by a prior this tight (in its
/// unit: metres, radians, pixels).
pub const EXACT_PRIOR_SIGMA: f64 = 1e-6;
/// 1σ of a straight-ahead V apex's lateral offset from its lidar's x-parallel line (a taped placement), metres.
pub const APEX_LINE_PRIOR_SIGMA_M: f64 = 0.005;
/// Huber threshold in units of the group's σ.
pub const HUBER_K: f64 = 1.345;
/// Robust rounds (σ re-estimation + Huber weights, then a full LM solve).
pub const IRLS_ROUNDS: usize = 4;
/// σ floors per kind of evidence `[faces m, edges m, ground m, corners px]`: noise-free data has σ → 0.
pub const SIGMA_FLOORS: [f64; 4] = [0.001, 0.001, 0.001, 0.005];
/// Starting σ of the corners before the first re-estimation, pixels.
pub const CORNER_SIGMA_START_PX: f64 = 0.1;
/// A return belongs to a face when it is within this many range σ of its plane (and at least the minimum).
pub const FACE_BAND_SIGMAS: f64 = 3.0;
pub const FACE_BAND_MIN_M: f64 = 0.03;
/// Returns this close to target 1's edges, a V's top or its faces' outer ends are left out (mixed footprints).
pub const FACE_EDGE_MARGIN_M: f64 = 0.05;
/// At most this many ground returns per lidar (every k-th of those selected).
pub const MAX_GROUND_POINTS: usize = 1500;
/// LM on the normal equations: iterations and the relative cost change that ends them.
pub const LM_MAX_ITERATIONS: usize = 200;
pub const LM_RELATIVE_COST_TOLERANCE: f64 = 1e-13;
/// A prior whose standardised residual exceeds this is contradicted by the data.
pub const PRIOR_CONTRADICTED_SIGMAS: f64 = 3.0;
/// One-sided normal quantile of the χ² test's tail (0.3 %).
pub const PRIOR_TAIL_Z: f64 = 2.748;
/// A prior the data contradict is set aside for the final solve: its σ is multiplied by this (the data then
/// decide the quantity; the warning still names it).
pub const CONTRADICTED_PRIOR_RELEASE: f64 = 30.0;
/// Warning thresholds on 1σ.
pub const WARN_ROTATION_SIGMA_DEG: f64 = 0.05;
pub const WARN_TRANSLATION_SIGMA_M: f64 = 0.02;
pub const WARN_FOCAL_SIGMA_REL: f64 = 1e-3;
pub const WARN_PRINCIPAL_POINT_SIGMA_PX: f64 = 2.0;
/// Eigenvalues of the unit-diagonal information matrix below this are near-null directions.
pub const NEAR_SINGULAR_EIGENVALUE: f64 = 1e-9;

/// How the normal equations are solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinearSolver {
    /// Rows kept sparse, `JᵀWJ` accumulated row by row, LM on the `n × n` system.
    #[default]
    Sparse,
    /// The full dense Jacobian handed to the `levenberg-marquardt` crate (QR per iteration).
    Dense,
}

/// Options of the joint refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointOptions {
    /// Estimate Brown–Conrady distortion: `None` = when the rig description leaves a term to estimate (a σ > 0).
    pub distortion: Option<bool>,
    pub apex_line_prior_sigma_m: f64,
    pub solver: LinearSolver,
}

impl Default for JointOptions {
    fn default() -> Self {
        Self {
            distortion: None,
            apex_line_prior_sigma_m: APEX_LINE_PRIOR_SIGMA_M,
            solver: LinearSolver::Sparse,
        }
    }
}

/// Kinds of evidence (index into [`SIGMA_FLOORS`] for the re-estimated ones).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Faces,
    Edges,
    Ground,
    Corners,
    Prior,
}

#[derive(Debug, Clone)]
struct Group {
    name: String,
    unit: &'static str,
    kind: Kind,
    sigma: f64,
}

/// One observation (one or two rows).
#[derive(Debug, Clone)]
enum Obs {
    /// A return (lidar frame) on a vertical face through the placement's reference point with local normal.
    Face {
        lidar: usize,
        placement: usize,
        normal_local: DVec3,
        p: DVec3,
    },
    /// A return (lidar frame) on a V: its point-to-segment distance (the exact pipeline's template, in 3-D) —
    /// the signed horizontal distance to the nearer face's plane, or in front of the apex the distance to
    /// the apex edge.
    VPoint {
        lidar: usize,
        placement: usize,
        p: DVec3,
    },
    /// A chord end (lidar frame) on the triangle's slanted edge on side `sign` (+1: the −x edge), its row
    /// multiplied by `weight` ([`EDGE_SIGMA_REF_M`] over the end's along-chord σ).
    Edge {
        lidar: usize,
        placement: usize,
        p: DVec3,
        sign: f64,
        weight: f64,
    },
    Ground {
        lidar: usize,
        p: DVec3,
    },
    /// A chessboard corner at board offset `(right, up)` seen at `px`: two rows (u, v).
    Corner {
        placement: usize,
        offset: (f64, f64),
        px: [f64; 2],
    },
    /// `x[index] − value`, divided by `sigma`.
    Prior {
        index: usize,
        value: f64,
        sigma: f64,
    },
    /// `y(placement) − ty(lidar)`, divided by `sigma`.
    ApexLine {
        placement: usize,
        lidar: usize,
        sigma: f64,
    },
}

#[derive(Debug, Clone)]
struct Entry {
    obs: Obs,
    group: usize,
}

#[derive(Debug, Clone)]
struct LidarParams {
    name: String,
    offset: usize,
}

#[derive(Debug, Clone)]
struct CameraParams {
    name: String,
    offset: usize,
    distortion: bool,
    model: CameraDatasheet,
}

#[derive(Debug, Clone)]
struct PlacementParams {
    frame: usize,
    target_id: u32,
    kind: TargetKind,
    offset: usize,
    board: bool,
}

/// The assembled problem: parameter layout, observations, groups and per-row robust weights.
/// A sensor pose parameter whose 1σ after the joint solve is over this fraction of its prior's rests on the
/// prior: at 1/√2 the data carry less information about it than the nominal does, and the sensor is then not
/// calibrated. Data that determine a parameter at all shrink it far below: a 5°-rounded nominal angle
/// (σ ≈ 1.4–2.5°) ends at 0.005–0.06°, a taped height (σ 1 cm) at 0.1–1 mm on the presets and 5 mm on the
/// 8-frame `small`.
pub const RESTS_ON_PRIOR_FRACTION: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// A sensor pose parameter the data do not determine ([`JointProblem::resting_on_priors`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RestingOnPrior {
    pub sensor: String,
    pub parameter: String,
    /// 1σ after and before (the prior's) the solve, in `unit`.
    pub posterior_sigma: f64,
    pub prior_sigma: f64,
    pub unit: String,
}

#[derive(Debug, Clone)]
pub struct JointProblem {
    lidars: Vec<LidarParams>,
    camera: Option<CameraParams>,
    placements: Vec<PlacementParams>,
    entries: Vec<Entry>,
    groups: Vec<Group>,
    weights: Vec<f64>,
    rows: usize,
    n: usize,
    ground_z: f64,
    targets: TargetDimensions,
    /// Starting values.
    pub x0: DVector<f64>,
}

/// A return `p` (lidar at `o`, seen along `ray = q − T`, `dq = ∂q/∂(roll, pitch, yaw)`) against a plane of
/// normal `n` through a point of placement `pj` (heading at `pj + 2`, `dn = ∂n/∂ψ`): its signed offset across
/// the plane (`across`, `∂across/∂ψ = d_across_dpsi`) as a range error along the ray ([`along_ray`]).
#[allow(clippy::too_many_arguments)]
fn face_row(
    p: DVec3,
    ray: DVec3,
    dq: &[DVec3; 3],
    n: DVec3,
    dn: DVec3,
    across: f64,
    d_across_dpsi: f64,
    o: usize,
    pj: usize,
) -> (f64, Vec<(usize, f64)>) {
    let grad = [
        (o, n.x),
        (o + 1, n.y),
        (o + 2, n.z),
        (o + 3, n.dot(dq[0])),
        (o + 4, n.dot(dq[1])),
        (o + 5, n.dot(dq[2])),
        (pj, -n.x),
        (pj + 1, -n.y),
        (pj + 2, d_across_dpsi),
    ];
    let (c, dc) = incidence(p, ray, dq, n, dn, o, pj);
    along_ray(across, &grad, c, &dc)
}

/// `n·r̂` and its gradient for a return `p` (lidar frame) seen along `ray = q − T` (vehicle frame, length
/// |p|), against a plane of normal `n` (`dn = ∂n/∂ψ`, the placement's heading at `pj + 2`): the cosine that
/// turns an offset across the plane into one along the ray. `dq` are `∂q/∂(roll, pitch, yaw)` of the lidar at
/// `o`.
fn incidence(
    p: DVec3,
    ray: DVec3,
    dq: &[DVec3; 3],
    n: DVec3,
    dn: DVec3,
    o: usize,
    pj: usize,
) -> (f64, [(usize, f64); 4]) {
    let k = 1.0 / p.length().max(1e-12);
    (
        n.dot(ray) * k,
        [
            (o + 3, n.dot(dq[0]) * k),
            (o + 4, n.dot(dq[1]) * k),
            (o + 5, n.dot(dq[2]) * k),
            (pj + 2, dn.dot(ray) * k),
        ],
    )
}

/// A return's offset across a plane (`across`, gradient `grad`) as a range error along its ray: `across / c`
/// with `c = n·r̂` (gradient `dc`). Range noise lies along the ray; weighing the offset across the plane
/// instead would let the fit shrink `c` by turning an oblique plane towards the line of sight, a bias that
/// grows with the range variance. A ray within [`MIN_RAY_INCIDENCE`] of running along the plane gives an
/// empty row.
fn along_ray(
    across: f64,
    grad: &[(usize, f64)],
    c: f64,
    dc: &[(usize, f64)],
) -> (f64, Vec<(usize, f64)>) {
    if c.abs() < MIN_RAY_INCIDENCE {
        return (0.0, Vec::new());
    }
    let e = across / c;
    let mut out: Vec<(usize, f64)> = grad.iter().map(|&(i, g)| (i, g / c)).collect();
    for &(i, d) in dc {
        let v = -e * d / c;
        match out.iter_mut().find(|(j, _)| *j == i) {
            Some((_, g)) => *g += v,
            None => out.push((i, v)),
        }
    }
    (e, out)
}

fn v3(x: &DVector<f64>, o: usize) -> DVec3 {
    DVec3::new(x[o], x[o + 1], x[o + 2])
}

impl JointProblem {
    /// Number of unknowns.
    pub fn parameter_count(&self) -> usize {
        self.n
    }

    /// Number of residual rows.
    pub fn residual_count(&self) -> usize {
        self.rows
    }

    fn entry_rows(e: &Entry) -> usize {
        match e.obs {
            Obs::Corner { .. } => 2,
            _ => 1,
        }
    }

    fn intrinsics(&self, x: &DVector<f64>) -> Option<Intrinsics> {
        let c = self.camera.as_ref()?;
        let o = c.offset + 6;
        let mut k = [x[o], x[o + 1], x[o + 2], x[o + 3], 0.0, 0.0, 0.0, 0.0, 0.0];
        if c.distortion {
            k[4..9].copy_from_slice(&[x[o + 4], x[o + 5], x[o + 6], x[o + 7], x[o + 8]]);
        }
        Some(Intrinsics::from_array(k))
    }

    /// Raw (unscaled) rows of one observation: `f(value, gradient)`.
    fn eval(&self, x: &DVector<f64>, obs: &Obs, f: &mut impl FnMut(f64, &[(usize, f64)])) {
        let g = self.ground_z;
        let lidar_q = |l: usize, p: DVec3| {
            let o = self.lidars[l].offset;
            let (r, dr) = rotation_and_derivatives([x[o + 3], x[o + 4], x[o + 5]]);
            (o, r * p + v3(x, o), dr.map(|d| d * p))
        };
        match *obs {
            Obs::Face {
                lidar,
                placement,
                normal_local,
                p,
            } => {
                let (o, q, dq) = lidar_q(lidar, p);
                let pj = self.placements[placement].offset;
                let psi = x[pj + 2];
                let n = rot_z(psi) * normal_local;
                let dn = d_rot_z(psi) * normal_local;
                let u = q - DVec3::new(x[pj], x[pj + 1], g);
                let (v, grad) = face_row(p, q - v3(x, o), &dq, n, dn, n.dot(u), dn.dot(u), o, pj);
                f(v, &grad);
            }
            Obs::VPoint {
                lidar,
                placement,
                p,
            } => {
                let (o, q, dq) = lidar_q(lidar, p);
                let pj = self.placements[placement].offset;
                let psi = x[pj + 2];
                let (rz, drz) = (rot_z(psi), d_rot_z(psi));
                let u = q - DVec3::new(x[pj], x[pj + 1], g);
                let faces = v_face_normals(&self.targets).map(|(dir, nrm)| {
                    let n = rz * nrm;
                    (u.dot(rz * dir), u.dot(n), n, u.dot(drz * nrm), drz * nrm)
                });
                // In front of the apex (along neither face): the horizontal distance to the apex edge.
                if faces.iter().all(|fc| fc.0 < 0.0) {
                    let w = DVec3::new(u.x, u.y, 0.0);
                    let dist = w.length();
                    let a = w / dist.max(f64::MIN_POSITIVE);
                    f(
                        dist,
                        &[
                            (o, a.x),
                            (o + 1, a.y),
                            (o + 3, a.dot(dq[0])),
                            (o + 4, a.dot(dq[1])),
                            (o + 5, a.dot(dq[2])),
                            (pj, -a.x),
                            (pj + 1, -a.y),
                        ],
                    );
                    return;
                }
                // Else the signed distance to the nearer face's plane among those it lies along.
                let Some(&(_, perp, n, dpsi, dn)) = faces
                    .iter()
                    .filter(|fc| fc.0 >= 0.0)
                    .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                else {
                    return;
                };
                let (v, grad) = face_row(p, q - v3(x, o), &dq, n, dn, perp, dpsi, o, pj);
                f(v, &grad);
            }
            Obs::Edge {
                lidar,
                placement,
                p,
                sign,
                weight: w,
            } => {
                // Where the end's ray meets the triangle's plane (only its direction is used: the range noise
                // reaches it through the plane, fitted to every return), against the slanted edge.
                let (o, q, dq) = lidar_q(lidar, p);
                let pj = self.placements[placement].offset;
                let psi = x[pj + 2];
                let (rz, drz) = (rot_z(psi), d_rot_z(psi));
                let (d, dd) = (rz * DVec3::X, drz * DVec3::X);
                let (n, dn) = (rz * DVec3::Y, drz * DVec3::Y);
                let tri = &self.targets.triangle;
                let (half, slope) = (0.5 * tri.base_m, 0.5 * tri.base_m / tri.height_m);
                let origin = v3(x, o);
                let c = DVec3::new(x[pj], x[pj + 1], g);
                let r = q - origin;
                let nr = n.dot(r);
                if nr.abs() < MIN_RAY_INCIDENCE * r.length() {
                    f(0.0, &[]);
                    return;
                }
                let t = n.dot(c - origin) / nr;
                let hit = origin + r * t;
                let u = hit - c;
                let a = d - DVec3::Z * (sign * slope);
                // ∂hit: translation e_k − r·n_k/(n·r); rotation t·dr − r·t(n·dr)/(n·r); the plane's point
                // r·n_k/(n·r) (and u loses e_k); its heading r·dn·(c − hit)/(n·r) (and d turns: u·dd).
                let d_rot = |dr: DVec3| w * a.dot(dr * t - r * (t * n.dot(dr) / nr));
                let d_plane = |k: usize| w * a.dot(r * (n[k] / nr) - DVec3::AXES[k]);
                let d_trans = |k: usize| w * a.dot(DVec3::AXES[k] - r * (n[k] / nr));
                f(
                    w * (u.dot(d) + sign * (half - slope * u.z)),
                    &[
                        (o, d_trans(0)),
                        (o + 1, d_trans(1)),
                        (o + 2, d_trans(2)),
                        (o + 3, d_rot(dq[0])),
                        (o + 4, d_rot(dq[1])),
                        (o + 5, d_rot(dq[2])),
                        (pj, d_plane(0)),
                        (pj + 1, d_plane(1)),
                        (pj + 2, w * (a.dot(r * (dn.dot(c - hit) / nr)) + u.dot(dd))),
                    ],
                );
            }
            Obs::Ground { lidar, p } => {
                let (o, q, dq) = lidar_q(lidar, p);
                f(
                    q.z - g,
                    &[
                        (o + 2, 1.0),
                        (o + 3, dq[0].z),
                        (o + 4, dq[1].z),
                        (o + 5, dq[2].z),
                    ],
                );
            }
            Obs::Corner {
                placement,
                offset: (a, b),
                px,
            } => {
                let (Some(cam), Some(k)) = (self.camera.as_ref(), self.intrinsics(x)) else {
                    return;
                };
                let pj = self.placements[placement].offset;
                let gamma = x[pj + 3];
                let right = board_right(gamma);
                let d_right = DVec3::new(-gamma.cos(), -gamma.sin(), 0.0);
                let q = DVec3::new(
                    x[pj],
                    x[pj + 1],
                    g + self.targets.chessboard.centre_height_m,
                ) + right * a
                    + DVec3::Z * b;
                let co = cam.offset;
                let tc = v3(x, co);
                let (rc, drc) = rotation_and_derivatives([x[co + 3], x[co + 4], x[co + 5]]);
                let bt = BODY_FROM_OPTICAL.transpose();
                let w = q - tc;
                let o = bt * rc.transpose() * w;
                let projected = k.project_with_jacobian(o);
                let (uv, duv_do, duv_dk) =
                    (projected.pixel, projected.d_point, projected.d_intrinsics);
                let nk = if cam.distortion { 9 } else { 4 };
                for axis in 0..2 {
                    // ∂/∂q = Rc·B·∂/∂o.
                    let dq = rc * (BODY_FROM_OPTICAL * duv_do[axis]);
                    let mut grad = Vec::with_capacity(19);
                    grad.extend([(co, -dq.x), (co + 1, -dq.y), (co + 2, -dq.z)]);
                    for (m, dr) in drc.iter().enumerate() {
                        grad.push((co + 3 + m, duv_do[axis].dot(bt * dr.transpose() * w)));
                    }
                    for (m, dk) in duv_dk[axis].iter().take(nk).enumerate() {
                        grad.push((co + 6 + m, *dk));
                    }
                    grad.extend([(pj, dq.x), (pj + 1, dq.y), (pj + 3, dq.dot(d_right * a))]);
                    f(uv[axis] - px[axis], &grad);
                }
            }
            Obs::Prior {
                index,
                value,
                sigma,
            } => f((x[index] - value) / sigma, &[(index, 1.0 / sigma)]),
            Obs::ApexLine {
                placement,
                lidar,
                sigma,
            } => {
                let pj = self.placements[placement].offset;
                let o = self.lidars[lidar].offset;
                f(
                    (x[pj + 1] - x[o + 1]) / sigma,
                    &[(pj + 1, 1.0 / sigma), (o + 1, -1.0 / sigma)],
                );
            }
        }
    }

    /// Every scaled row: `f(row, group, raw value, scale, gradient)` with `scale = √w/σ`.
    fn visit(&self, x: &DVector<f64>, mut f: impl FnMut(usize, usize, f64, f64, &[(usize, f64)])) {
        let mut row = 0;
        for e in &self.entries {
            let sigma = self.groups[e.group].sigma;
            self.eval(x, &e.obs, &mut |v, grad| {
                let scale = self.weights[row].sqrt() / sigma;
                f(row, e.group, v, scale, grad);
                row += 1;
            });
        }
    }

    /// Raw residuals (group units), row by row.
    fn raw_residuals(&self, x: &DVector<f64>) -> Vec<(usize, f64)> {
        let mut out = Vec::with_capacity(self.rows);
        self.visit(x, |_, g, v, _, _| out.push((g, v)));
        out
    }

    /// `½‖r‖²` of the scaled rows.
    fn cost(&self, x: &DVector<f64>) -> f64 {
        let mut c = 0.0;
        self.visit(x, |_, _, v, s, _| c += 0.5 * (v * s).powi(2));
        c
    }

    /// `JᵀJ`, `Jᵀr` and `½‖r‖²` of the scaled rows, accumulated sparsely.
    fn normal_equations(&self, x: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>, f64) {
        let n = self.n;
        let mut h = DMatrix::zeros(n, n);
        let mut g = DVector::zeros(n);
        let mut c = 0.0;
        self.visit(x, |_, _, v, s, grad| {
            let r = v * s;
            c += 0.5 * r * r;
            for &(i, di) in grad {
                let di = di * s;
                g[i] += di * r;
                for &(k, dk) in grad {
                    h[(i, k)] += di * dk * s;
                }
            }
        });
        (h, g, c)
    }

    /// Levenberg–Marquardt on the normal equations (see the module docs).
    fn solve_sparse(&self, x0: DVector<f64>) -> (DVector<f64>, LmSummary) {
        let mut x = x0;
        let (mut h, mut g, mut c) = self.normal_equations(&x);
        let mut lambda = 1e-4;
        let mut evaluations = 1;
        let mut termination = "iteration limit".to_string();
        let mut converged = false;
        for _ in 0..LM_MAX_ITERATIONS {
            let mut a = h.clone();
            for i in 0..self.n {
                a[(i, i)] += lambda * h[(i, i)].max(1e-12);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let dx = chol.solve(&(-&g));
            let xn = &x + &dx;
            let cn = self.cost(&xn);
            evaluations += 1;
            if cn.is_finite() && cn <= c {
                let rel = (c - cn) / c.max(f64::MIN_POSITIVE);
                x = xn;
                (h, g, c) = self.normal_equations(&x);
                evaluations += 1;
                lambda = (lambda * 0.3).max(1e-15);
                if rel < LM_RELATIVE_COST_TOLERANCE {
                    termination = "relative cost change below tolerance".into();
                    converged = true;
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e16 {
                    termination = "no descent step".into();
                    converged = g.norm() < 1e-8 * (1.0 + c);
                    break;
                }
            }
        }
        let summary = self.summary(&x, termination, converged, evaluations);
        (x, summary)
    }

    fn summary(
        &self,
        x: &DVector<f64>,
        termination: String,
        converged: bool,
        evaluations: usize,
    ) -> LmSummary {
        let cost = self.cost(x);
        let m = self.rows;
        LmSummary {
            termination,
            converged,
            evaluations,
            cost,
            rms_residual: if m > 0 {
                (2.0 * cost / m as f64).sqrt()
            } else {
                0.0
            },
            residual_count: m,
            parameter_count: self.n,
            condition_number: lm::condition_number(&Model::jacobian(self, x)),
        }
    }

    /// The same problem through the `levenberg-marquardt` crate with a dense Jacobian.
    fn solve_dense(&self, x0: DVector<f64>) -> (DVector<f64>, LmSummary) {
        let out = lm::solve(self, x0);
        let s = self.summary(
            &out.x,
            out.summary.termination.clone(),
            out.summary.converged,
            out.summary.evaluations,
        );
        (out.x, s)
    }

    /// Solve from `x0` with `solver`, the weights and σ as they stand.
    pub fn solve_with(&self, x0: DVector<f64>, solver: LinearSolver) -> (DVector<f64>, LmSummary) {
        match solver {
            LinearSolver::Sparse => self.solve_sparse(x0),
            LinearSolver::Dense => self.solve_dense(x0),
        }
    }

    /// Re-estimate each evidence group's σ (1.4826·median|r|, floored) and set the Huber weights.
    fn reweight(&mut self, x: &DVector<f64>) {
        let raw = self.raw_residuals(x);
        let mut by_group: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
        for &(g, v) in &raw {
            by_group.entry(g).or_default().push(v.abs());
        }
        for (g, v) in by_group {
            let grp = &mut self.groups[g];
            let floor = match grp.kind {
                Kind::Faces => SIGMA_FLOORS[0],
                Kind::Edges => SIGMA_FLOORS[1],
                Kind::Ground => SIGMA_FLOORS[2],
                Kind::Corners => SIGMA_FLOORS[3],
                Kind::Prior => continue,
            };
            let Some(m) = upper_median(v) else {
                continue;
            };
            grp.sigma = (1.4826 * m).max(floor);
        }
        for (row, &(g, v)) in raw.iter().enumerate() {
            let grp = &self.groups[g];
            let z = (v / grp.sigma).abs();
            self.weights[row] = if grp.kind == Kind::Prior || z <= HUBER_K {
                1.0
            } else {
                HUBER_K / z
            };
        }
    }
}

impl Model for JointProblem {
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut r = DVector::zeros(self.rows);
        self.visit(x, |row, _, v, s, _| r[row] = v * s);
        r
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(self.rows, self.n);
        self.visit(x, |row, _, _, s, grad| {
            for &(i, d) in grad {
                j[(row, i)] += d * s;
            }
        });
        j
    }
}

/// Normal of each V face in the target's local frame (faces run from the apex along local −x ± half opening).
fn v_face_normals(dims: &TargetDimensions) -> [(DVec3, DVec3); 2] {
    let half = (0.5 * dims.v_corner.opening_deg).to_radians();
    let (s, c) = half.sin_cos();
    [
        (DVec3::new(-c, s, 0.0), DVec3::new(s, c, 0.0)),
        (DVec3::new(-c, -s, 0.0), DVec3::new(s, -c, 0.0)),
    ]
}

struct Builder {
    x: Vec<f64>,
    entries: Vec<Entry>,
    groups: Vec<Group>,
    group_ids: BTreeMap<String, usize>,
}

impl Builder {
    fn group(&mut self, name: String, unit: &'static str, kind: Kind, sigma: f64) -> usize {
        if let Some(&g) = self.group_ids.get(&name) {
            return g;
        }
        self.groups.push(Group {
            name: name.clone(),
            unit,
            kind,
            sigma,
        });
        self.group_ids.insert(name, self.groups.len() - 1);
        self.groups.len() - 1
    }

    fn push(&mut self, obs: Obs, group: usize) {
        self.entries.push(Entry { obs, group });
    }

    fn alloc(&mut self, values: &[f64]) -> usize {
        let o = self.x.len();
        self.x.extend_from_slice(values);
        o
    }
}

/// A lidar as the joint problem starts it.
struct LidarStart {
    index: usize,
    name: String,
    model: LidarDatasheet,
    /// 1σ of a return's range in the averaged scans, measured from the data.
    range_sigma: f64,
    /// Full vehicle frame (ground at `ground_height_m`).
    vehicle_from_lidar: RigidTransform,
}

/// Build the joint problem from the exact pipeline's result `cal`. `None` when there is nothing to refine.
pub fn build(
    input: &SolveInput,
    cal: &Calibration,
    opts: &JointOptions,
) -> Option<(JointProblem, Vec<Warning>)> {
    let warnings = Vec::new();
    let mut b = Builder {
        x: Vec::new(),
        entries: Vec::new(),
        groups: Vec::new(),
        group_ids: BTreeMap::new(),
    };
    let g = input.ground_height_m;
    let mut lidars = Vec::new();
    let mut starts = Vec::new();
    for s in input.sensors.iter().filter(|s| s.kind == SensorKind::Lidar) {
        // A lidar the steps could not calibrate stays out: its nominal pose would associate the wrong returns.
        let (Some(model), Some(c)) = (
            s.lidar.as_ref(),
            cal.sensor(&s.name).filter(|c| c.calibrated),
        ) else {
            continue;
        };
        let rpy = c.rotation_deg.map(f64::to_radians);
        let t = c.translation_m;
        let offset = b.alloc(&[t[0], t[1], t[2], rpy[0], rpy[1], rpy[2]]);
        starts.push(LidarStart {
            index: lidars.len(),
            name: s.name.clone(),
            model: model.clone(),
            range_sigma: input.range_sigma_m(s),
            vehicle_from_lidar: RigidTransform::from_rpy(
                DVec3::from_array(t),
                rpy[0],
                rpy[1],
                rpy[2],
            ),
        });
        lidars.push(LidarParams {
            name: s.name.clone(),
            offset,
        });
    }
    if lidars.is_empty() {
        return None;
    }
    // The camera, when its step ran.
    let mut camera = None;
    if let Some(report) = cal.camera.as_ref() {
        let nominal = input.sensors.iter().find(|s| s.name == report.sensor);
        if let (Some(ns), Some(c)) = (nominal, cal.sensor(&report.sensor).filter(|c| c.calibrated))
        {
            if let (Some(model), Some(fx), Some(fy)) = (ns.camera.as_ref(), c.fx_px, c.fy_px) {
                let distortion = opts.distortion.unwrap_or(model.estimates_distortion());
                let rpy = c.rotation_deg.map(f64::to_radians);
                let t = c.translation_m;
                let pp = model.principal_point_px;
                let mut v = vec![
                    t[0], t[1], t[2], rpy[0], rpy[1], rpy[2], fx, fy, pp[0], pp[1],
                ];
                if distortion {
                    v.extend_from_slice(&model.distortion);
                }
                let offset = b.alloc(&v);
                camera = Some(CameraParams {
                    name: report.sensor.clone(),
                    offset,
                    distortion,
                    model: model.clone(),
                });
            }
        }
    }
    let dims = input.targets.clone();
    let face_normals = v_face_normals(&dims);
    let mut placements: Vec<PlacementParams> = Vec::new();
    for frame in &input.frames {
        for t in &frame.targets {
            // Lidars that see it, the one it is aimed at first.
            let mut order: Vec<&LidarStart> = starts.iter().collect();
            order.sort_by_key(|s| t.aimed_at.as_deref() != Some(s.name.as_str()));
            let mut start: Option<[f64; 3]> = None;
            let mut edges: Vec<(usize, DVec3, f64)> = Vec::new();
            for s in &order {
                let Some(scan) = frame.scans.get(&s.name) else {
                    continue;
                };
                let Some(ns) = input.sensors.iter().find(|n| n.name == s.name) else {
                    continue;
                };
                let mut above = above_ground(ns, g);
                above.rotation = s.vehicle_from_lidar.rotation;
                let seed = item_seed(frame.index, &s.name, t.id);
                match t.kind {
                    TargetKind::Triangle => {
                        let Ok(obs) = preprocess::find_triangle(
                            scan,
                            &s.model,
                            &above,
                            t.approx_position_m,
                            &dims.triangle,
                            preprocess::GROUND_CLEARANCE_LEVELLED_M,
                            seed,
                        ) else {
                            continue;
                        };
                        if start.is_none() {
                            let best = obs.chords.iter().max_by(|a, c| {
                                DVec3::from_array(a.edge_a)
                                    .distance(DVec3::from_array(a.edge_b))
                                    .total_cmp(
                                        &DVec3::from_array(c.edge_a)
                                            .distance(DVec3::from_array(c.edge_b)),
                                    )
                            });
                            if let Some(c) = best {
                                let qa = s
                                    .vehicle_from_lidar
                                    .transform_point(DVec3::from_array(c.edge_a));
                                let qb = s
                                    .vehicle_from_lidar
                                    .transform_point(DVec3::from_array(c.edge_b));
                                let m = 0.5 * (qa + qb);
                                let d = qb - qa;
                                start = Some([m.x, m.y, d.y.atan2(d.x)]);
                            }
                        }
                        for c in &obs.chords {
                            edges.push((s.index, DVec3::from_array(c.edge_a), c.edge_sigma_m[0]));
                            edges.push((s.index, DVec3::from_array(c.edge_b), c.edge_sigma_m[1]));
                        }
                    }
                    TargetKind::VCorner => {
                        let levelled = {
                            let [r, p, _] = s.vehicle_from_lidar.rpy();
                            levelled_from_lidar(r, p)
                        };
                        let Ok(v) = preprocess::find_v(
                            scan,
                            &s.model,
                            &above,
                            &levelled,
                            t.approx_position_m,
                            &dims.v_corner,
                            seed,
                            preprocess::VFit::Template,
                        ) else {
                            continue;
                        };
                        if start.is_none() {
                            let yaw = s.vehicle_from_lidar.rpy()[2];
                            let p = rot_z(yaw)
                                * DVec3::new(v.apex_levelled[0], v.apex_levelled[1], 0.0)
                                + s.vehicle_from_lidar.translation;
                            let heading = v.template.as_ref().map_or_else(
                                || (s.vehicle_from_lidar.translation - p).truncate().to_angle(),
                                |tf| tf.heading_deg.to_radians() + yaw,
                            );
                            start = Some([p.x, p.y, heading]);
                        }
                    }
                    TargetKind::Chessboard => {}
                }
            }
            let Some(pose) = start else {
                continue;
            };
            let index = placements.len();
            let corners = match (&camera, &frame.board_corners_px) {
                (Some(_), Some(c)) if t.carries_chessboard && t.kind == TargetKind::VCorner => {
                    canonical_corners(&dims.chessboard, c)
                }
                _ => None,
            };
            let board = corners.is_some();
            let mut v = pose.to_vec();
            if board {
                let heading = cal
                    .camera
                    .as_ref()
                    .and_then(|r| {
                        r.placements
                            .iter()
                            .find(|p| p.frame == frame.index && p.target_id == t.id)
                    })
                    .and_then(|p| p.board_heading_deg)
                    .map(f64::to_radians);
                let cam_xy = camera
                    .as_ref()
                    .and_then(|c| input.sensors.iter().find(|s| s.name == c.name))
                    .map_or([0.0, 0.0], |s| [s.translation_m[0], s.translation_m[1]]);
                v.push(heading.unwrap_or((cam_xy[1] - pose[1]).atan2(cam_xy[0] - pose[0])));
            }
            let offset = b.alloc(&v);
            placements.push(PlacementParams {
                frame: frame.index,
                target_id: t.id,
                kind: t.kind,
                offset,
                board,
            });
            // Face returns of every lidar, by position against the started pose.
            let (c0, s0) = (DVec3::new(pose[0], pose[1], g), pose[2]);
            let to_local = rot_z(-s0);
            for s in &starts {
                let Some(scan) = frame.scans.get(&s.name) else {
                    continue;
                };
                let band = (FACE_BAND_SIGMAS * s.range_sigma).max(FACE_BAND_MIN_M);
                let group = b.group(
                    format!("{} target faces", s.name),
                    "m",
                    Kind::Faces,
                    s.range_sigma.max(SIGMA_FLOORS[0]),
                );
                let reach = dims.triangle.base_m.max(dims.v_corner.face_width_m) + 0.5;
                for p in &scan.points {
                    let pl = DVec3::from_array(p.xyz);
                    let q = s.vehicle_from_lidar.transform_point(pl);
                    if (q - c0).truncate().length() > reach {
                        continue;
                    }
                    let l = to_local * (q - c0);
                    let m = FACE_EDGE_MARGIN_M;
                    let face = match t.kind {
                        TargetKind::Triangle => {
                            let tri = &dims.triangle;
                            let inside = l.z > preprocess::GROUND_CLEARANCE_LEVELLED_M
                                && l.x.abs() < 0.5 * tri.base_m * (1.0 - l.z / tri.height_m) - m;
                            (inside && l.y.abs() < band).then_some(DVec3::Y)
                        }
                        TargetKind::VCorner => {
                            let vd = &dims.v_corner;
                            if l.z < preprocess::GROUND_CLEARANCE_LEVELLED_M
                                || l.z > vd.height_m - m
                            {
                                continue;
                            }
                            let dist = face_normals
                                .iter()
                                .map(|(dir, nrm)| l.dot(*nrm).hypot((-l.dot(*dir)).max(0.0)))
                                .fold(f64::INFINITY, f64::min);
                            // Returns near a face's outer end (mixed footprints, the end quantised by
                            // the azimuth step) are left out.
                            let near_end = face_normals.iter().any(|(dir, nrm)| {
                                l.dot(*nrm).abs() < band && l.dot(*dir) > vd.face_width_m - m
                            });
                            if dist < band && !near_end {
                                b.push(
                                    Obs::VPoint {
                                        lidar: s.index,
                                        placement: index,
                                        p: pl,
                                    },
                                    group,
                                );
                            }
                            None
                        }
                        TargetKind::Chessboard => None,
                    };
                    if let Some(normal_local) = face {
                        b.push(
                            Obs::Face {
                                lidar: s.index,
                                placement: index,
                                normal_local,
                                p: pl,
                            },
                            group,
                        );
                    }
                }
            }
            for (l, p, sigma) in edges {
                let s = &starts[l];
                let q = s.vehicle_from_lidar.transform_point(p);
                let along = (to_local * (q - c0)).x;
                let step = s.model.azimuth_step_deg.to_radians() * p.length();
                let group = b.group(
                    format!("{} triangle edges", s.name),
                    "m",
                    Kind::Edges,
                    (0.5 * step).max(SIGMA_FLOORS[1]),
                );
                b.push(
                    Obs::Edge {
                        lidar: l,
                        placement: index,
                        p,
                        sign: if along < 0.0 { 1.0 } else { -1.0 },
                        weight: chord_end_weight(EDGE_SIGMA_REF_M, sigma),
                    },
                    group,
                );
            }
            if let Some(c) = corners {
                let group = b.group(
                    "chessboard corners".into(),
                    "px",
                    Kind::Corners,
                    CORNER_SIGMA_START_PX,
                );
                let cols = dims.chessboard.inner_corners[0];
                for (k, px) in c.iter().enumerate() {
                    let off = corner_offset(&dims.chessboard, k as u32 % cols, k as u32 / cols);
                    b.push(
                        Obs::Corner {
                            placement: index,
                            offset: off,
                            px: *px,
                        },
                        group,
                    );
                }
            }
            // The straight-ahead V of fig. 14: its apex on the lidar's x-parallel line.
            if t.kind == TargetKind::VCorner && !t.carries_chessboard {
                if let Some(l) = starts
                    .iter()
                    .find(|s| t.aimed_at.as_deref() == Some(s.name.as_str()))
                {
                    let group = b.group(
                        "apex on the lidar's x-parallel line (prior)".into(),
                        "σ",
                        Kind::Prior,
                        1.0,
                    );
                    b.push(
                        Obs::ApexLine {
                            placement: index,
                            lidar: l.index,
                            sigma: opts.apex_line_prior_sigma_m,
                        },
                        group,
                    );
                }
            }
        }
    }
    // Ground returns.
    for s in &starts {
        let scans: Vec<&super::LidarScan> = input
            .frames
            .iter()
            .filter_map(|f| f.scans.get(&s.name))
            .collect();
        let [r, p, _] = s.vehicle_from_lidar.rpy();
        let t_z = s.vehicle_from_lidar.translation.z - g;
        let ground = preprocess::select_ground(
            &scans,
            &s.model,
            &levelled_from_lidar(r, p),
            t_z,
            preprocess::GROUND_SELECT_TIGHT,
        );
        if ground.len() < preprocess::MIN_GROUND_POINTS {
            continue;
        }
        let stride = ground.len().div_ceil(MAX_GROUND_POINTS);
        let group = b.group(
            format!("{} ground", s.name),
            "m",
            Kind::Ground,
            s.range_sigma.max(SIGMA_FLOORS[2]),
        );
        for q in ground.into_iter().step_by(stride) {
            b.push(
                Obs::Ground {
                    lidar: s.index,
                    p: q,
                },
                group,
            );
        }
    }
    // Priors: every sensor's nominal pose and the camera's datasheet, each at the operator's σ.
    let tgroup = b.group("nominal translations (prior)".into(), "σ", Kind::Prior, 1.0);
    let rgroup = b.group("nominal rotations (prior)".into(), "σ", Kind::Prior, 1.0);
    let posed = lidars
        .iter()
        .map(|l| (l.name.as_str(), l.offset))
        .chain(camera.iter().map(|c| (c.name.as_str(), c.offset)));
    let mut pose_priors = Vec::new();
    for (name, o) in posed {
        let Some(ns) = input.sensors.iter().find(|s| s.name == name) else {
            continue;
        };
        for k in 0..3 {
            pose_priors.push((
                o + k,
                ns.translation_m[k],
                ns.translation_sigma_m[k],
                tgroup,
            ));
            pose_priors.push((
                o + 3 + k,
                ns.rotation_deg[k].to_radians(),
                ns.rotation_sigma_deg[k].to_radians(),
                rgroup,
            ));
        }
    }
    for (index, value, sigma, group) in pose_priors {
        b.push(
            Obs::Prior {
                index,
                value,
                sigma: sigma.max(EXACT_PRIOR_SIGMA),
            },
            group,
        );
    }
    if let Some(c) = &camera {
        let ig = b.group("nominal intrinsics (prior)".into(), "σ", Kind::Prior, 1.0);
        let m = &c.model;
        let mut priors = Vec::new();
        let [sfx, sfy] = m.focal_sigma_px();
        priors.push((c.offset + 6, m.fx_px(), sfx));
        priors.push((c.offset + 7, m.fy_px(), sfy));
        for k in 0..2 {
            priors.push((
                c.offset + 8 + k,
                m.principal_point_px[k],
                m.principal_point_sigma_px[k],
            ));
        }
        if c.distortion {
            for k in 0..5 {
                priors.push((c.offset + 10 + k, m.distortion[k], m.distortion_sigma[k]));
            }
        }
        for (index, value, sigma) in priors {
            b.push(
                Obs::Prior {
                    index,
                    value,
                    sigma: sigma.max(EXACT_PRIOR_SIGMA),
                },
                ig,
            );
        }
    }
    let rows: usize = b.entries.iter().map(JointProblem::entry_rows).sum();
    let n = b.x.len();
    Some((
        JointProblem {
            lidars,
            camera,
            placements,
            entries: b.entries,
            groups: b.groups,
            weights: vec![1.0; rows],
            rows,
            n,
            ground_z: g,
            targets: dims,
            x0: DVector::from_vec(b.x),
        },
        warnings,
    ))
}

/// What one parameter is, for reports and warnings.
struct ParamInfo {
    sensor: String,
    parameter: &'static str,
    /// Multiply the internal value (and σ) by this for the reported unit.
    to_unit: f64,
    unit: &'static str,
    threshold: Option<f64>,
}

impl JointProblem {
    fn param_info(&self, i: usize, x: &DVector<f64>) -> ParamInfo {
        const POSE: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
        let pose_info = |sensor: &str, k: usize| ParamInfo {
            sensor: sensor.to_string(),
            parameter: POSE[k],
            to_unit: if k < 3 { 1.0 } else { 1f64.to_degrees() },
            unit: if k < 3 { "m" } else { "°" },
            threshold: Some(if k < 3 {
                WARN_TRANSLATION_SIGMA_M
            } else {
                WARN_ROTATION_SIGMA_DEG
            }),
        };
        for l in &self.lidars {
            if (l.offset..l.offset + 6).contains(&i) {
                return pose_info(&l.name, i - l.offset);
            }
        }
        if let Some(c) = &self.camera {
            let k = i.wrapping_sub(c.offset);
            if k < 6 {
                return pose_info(&c.name, k);
            }
            const INTR: [&str; 9] = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"];
            if k < 15 {
                let threshold = match k {
                    6 | 7 => Some(WARN_FOCAL_SIGMA_REL * x[i].abs()),
                    8 | 9 => Some(WARN_PRINCIPAL_POINT_SIGMA_PX),
                    _ => None,
                };
                return ParamInfo {
                    sensor: c.name.clone(),
                    parameter: INTR[k - 6],
                    to_unit: 1.0,
                    unit: if k < 10 { "px" } else { "" },
                    threshold,
                };
            }
        }
        let p = self
            .placements
            .iter()
            .find(|p| (p.offset..p.offset + 3 + usize::from(p.board)).contains(&i));
        const PL: [&str; 4] = ["x", "y", "yaw", "board yaw"];
        ParamInfo {
            sensor: p.map_or_else(String::new, |p| {
                format!("frame {} target {} ({:?})", p.frame, p.target_id, p.kind)
            }),
            parameter: p.map_or("?", |p| PL[i - p.offset]),
            to_unit: p.map_or(1.0, |p| {
                if i - p.offset >= 2 {
                    1f64.to_degrees()
                } else {
                    1.0
                }
            }),
            unit: p.map_or("", |p| if i - p.offset >= 2 { "°" } else { "m" }),
            threshold: None,
        }
    }

    fn hint(&self, info: &ParamInfo, bearings: &BTreeMap<String, Vec<f64>>) -> String {
        let is_lidar = self.lidars.iter().any(|l| l.name == info.sensor);
        let is_camera = self.camera.as_ref().is_some_and(|c| c.name == info.sensor);
        match info.parameter {
            "roll" | "pitch" if is_lidar => {
                let b = bearings.get(&info.sensor).cloned().unwrap_or_default();
                let mean = b.iter().sum::<f64>() / b.len().max(1) as f64;
                format!(
                    "{} of {} unobservable: its target-1 placements are at bearings {:?}° (lidar frame); add a placement \
                     steep to the line of sight (≈ 60°) at a bearing ≥ 20° away from {mean:.0}°, or record more scans \
                     per frame",
                    info.parameter,
                    info.sensor,
                    b.iter().map(|v| v.round()).collect::<Vec<_>>()
                )
            }
            "yaw" if is_lidar => format!(
                "yaw of {} unobservable: add a target-2 placement straight ahead of it (apex on the line through the \
                 lidar parallel to the vehicle x axis), or a placement seen by it and another lidar",
                info.sensor
            ),
            _ if is_camera => format!(
                "{} of {} unobservable: add chessboard views at other positions across the image and at other \
                 board yaws (and distances)",
                info.parameter, info.sensor
            ),
            _ if is_lidar => format!(
                "{} of {} unobservable from the data: it rests on its prior; measure it",
                info.parameter, info.sensor
            ),
            _ => format!(
                "{} of {} unobservable: check the placement's returns",
                info.parameter, info.sensor
            ),
        }
    }
}

/// Result of [`refine_problem`].
pub struct JointOutcome {
    pub x: DVector<f64>,
    pub summary: LmSummary,
    /// 1σ of every parameter (internal units: metres, radians, pixels).
    pub sigma: DVector<f64>,
    /// `s²·(JᵀWJ)⁻¹` (`s² ≥ 1`), the parameters' covariance (internal units).
    pub covariance: DMatrix<f64>,
    pub residual_groups: Vec<ResidualGroup>,
    pub warnings: Vec<Warning>,
}

/// Run the robust rounds on `problem` and compute the covariance. Leaves `problem` at its final weights and σ:
/// the groups' re-estimated σ, and any contradicted prior loosened by [`CONTRADICTED_PRIOR_RELEASE`] (solve a
/// clone to start again from the same problem).
pub fn refine_problem(problem: &mut JointProblem, solver: LinearSolver) -> JointOutcome {
    // A first solve at the groups' starting σ (the measured range σ, the corners' CORNER_SIGMA_START_PX) with
    // unit weights: re-estimating σ at a start far from the solution (a taped camera 10 cm off) would inflate
    // the corners' σ to the start's residuals and leave them too weak against the priors to pull it home.
    let (mut x, first) = problem.solve_with(problem.x0.clone(), solver);
    let mut summary = Some(first);
    for _ in 0..IRLS_ROUNDS {
        problem.reweight(&x);
        let (xn, s) = problem.solve_with(x, solver);
        x = xn;
        summary = Some(s);
    }
    let mut summary = summary.unwrap_or_else(|| problem.summary(&x, "no rounds".into(), false, 0));
    // A prior the data contradict (a slipped tape) would still pull its quantity by σ_data²/σ_prior² of the
    // offset: name it, set it aside, and solve again so that the data decide it.
    let (mut h, mut covariance) = covariance_at(problem, &x);
    let first = problem.contradicted_priors(&x, &covariance);
    let released: Vec<usize> = first.iter().filter_map(|c| c.entry).collect();
    if !released.is_empty() {
        for &e in &released {
            if let Obs::Prior { sigma, .. } = &mut problem.entries[e].obs {
                *sigma *= CONTRADICTED_PRIOR_RELEASE;
            }
        }
        problem.reweight(&x);
        let (xn, s) = problem.solve_with(x, solver);
        x = xn;
        summary = s;
        (h, covariance) = covariance_at(problem, &x);
    }
    let n = problem.n;
    let sd_of = |i: usize| covariance[(i, i)].max(0.0).sqrt();
    let sigma = DVector::from_iterator(n, (0..n).map(sd_of));
    let mut warnings = Vec::new();
    let bearings = problem.triangle_bearings(&x);
    let mut warned = std::collections::BTreeSet::new();
    for i in 0..n {
        let info = problem.param_info(i, &x);
        let Some(threshold) = info.threshold else {
            continue;
        };
        // A pose's x, y and yaw carry the gauge, which no data fix (their σ is the gauge's; the relative poses
        // are checked in their place, [`relative_unobservable`]).
        if problem.is_pose_gauge_direction(i) {
            continue;
        }
        let sd = sd_of(i) * info.to_unit;
        if sd > threshold || sd.is_nan() {
            warned.insert(i);
            warnings.push(Warning::Unobservable {
                sensor: info.sensor.clone(),
                parameter: info.parameter.to_string(),
                sigma: sd,
                unit: info.unit.to_string(),
                hint: problem.hint(&info, &bearings),
            });
        }
    }
    // Near-null directions of the unit-diagonal information matrix.
    let d: Vec<f64> = (0..n)
        .map(|i| 1.0 / h[(i, i)].max(f64::MIN_POSITIVE).sqrt())
        .collect();
    let hn = DMatrix::from_fn(n, n, |r, c| h[(r, c)] * d[r] * d[c]);
    let eig = hn.symmetric_eigen();
    for (k, &l) in eig.eigenvalues.iter().enumerate() {
        if l >= NEAR_SINGULAR_EIGENVALUE {
            continue;
        }
        let v = eig.eigenvectors.column(k);
        let i = (0..n)
            .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
            .unwrap_or(0);
        if warned.insert(i) {
            let info = problem.param_info(i, &x);
            let sd = sd_of(i) * info.to_unit;
            warnings.push(Warning::Unobservable {
                sensor: info.sensor.clone(),
                parameter: info.parameter.to_string(),
                sigma: sd,
                unit: info.unit.to_string(),
                hint: problem.hint(&info, &bearings),
            });
        }
    }
    // The contradictions found before the release, with the final estimate (now the data's).
    warnings.extend(first.into_iter().map(|c| match c.entry {
        Some(e) => problem.released_prior_warning(e, &x, c.normalised),
        None => c.warning,
    }));
    let residual_groups = problem.residual_groups(&x);
    JointOutcome {
        x,
        summary,
        sigma,
        covariance,
        residual_groups,
        warnings,
    }
}

/// `(JᵀWJ, s²·(JᵀWJ)⁻¹)` at `x`, `s² = max(1, SSR/dof)`. The groups' σ are re-estimated from their residuals
/// (floored), so `(JᵀWJ)⁻¹` is the covariance; the variance factor only ever inflates it (residuals above the
/// model's σ), never shrinks it: on noise-free data s² ≪ 1 would shrink the σ of what the priors alone fix (the
/// gauge) below the operator's σ.
fn covariance_at(problem: &JointProblem, x: &DVector<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let (h, _, cost) = problem.normal_equations(x);
    let dof = problem.rows.saturating_sub(problem.n).max(1);
    let s2 = (2.0 * cost / dof as f64).max(1.0);
    let n = problem.n;
    let inv = h
        .clone()
        .cholesky()
        .map(|c| c.inverse())
        .or_else(|| h.clone().pseudo_inverse(1e-300).ok())
        .unwrap_or_else(|| DMatrix::from_element(n, n, f64::INFINITY));
    (h, inv * s2)
}

/// One contradiction [`JointProblem::contradicted_priors`] found: a single prior (`entry`, its standardised
/// residual) or a prior group's χ² (`entry` None).
struct Contradiction {
    entry: Option<usize>,
    normalised: f64,
    warning: Warning,
}

/// The upper 0.3 % point of the χ² distribution with `k` degrees of freedom (Wilson–Hilferty).
pub fn chi2_upper(k: usize) -> f64 {
    let k = k.max(1) as f64;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + PRIOR_TAIL_Z * a.sqrt()).powi(3)
}

impl JointProblem {
    /// The priors the data contradict ([`Warning::NominalContradicted`]): a prior whose standardised residual
    /// `(x̂ − nominal)/√(σ² − C_ii)` exceeds [`PRIOR_CONTRADICTED_SIGMAS`] (tested only where the data carry at
    /// least half of the information: `C_ii < σ²/2`), and a prior group whose Σz² fails the χ² test at 0.3 %.
    fn contradicted_priors(&self, x: &DVector<f64>, cov: &DMatrix<f64>) -> Vec<Contradiction> {
        let mut out = Vec::new();
        let mut groups: BTreeMap<usize, (f64, usize)> = BTreeMap::new();
        for (entry, e) in self.entries.iter().enumerate() {
            let Obs::Prior {
                index,
                value,
                sigma,
            } = e.obs
            else {
                continue;
            };
            if sigma <= EXACT_PRIOR_SIGMA {
                continue;
            }
            let c = cov[(index, index)];
            let rest = sigma * sigma - c;
            if c.is_nan() || c >= 0.5 * sigma * sigma || rest <= 0.0 {
                continue;
            }
            let z = (x[index] - value) / rest.sqrt();
            if z.abs() > PRIOR_CONTRADICTED_SIGMAS {
                // Named on its own (and left out of its group's χ², which tests the rest).
                out.push(Contradiction {
                    entry: Some(entry),
                    normalised: z,
                    warning: self.prior_warning(x, index, value, sigma, z),
                });
            } else {
                let g = groups.entry(e.group).or_insert((0.0, 0));
                g.0 += z * z;
                g.1 += 1;
            }
        }
        for (g, (chi2, k)) in groups {
            let limit = chi2_upper(k);
            if chi2 > limit {
                let name = self.groups[g].name.clone();
                let warning = Warning::NominalContradicted {
                    sensor: String::new(),
                    quantity: name.clone(),
                    nominal: 0.0,
                    estimate: chi2,
                    sigma: limit,
                    normalised: (chi2 / k as f64).sqrt(),
                    unit: "χ²".into(),
                    detail: format!(
                        "the {name} together: χ² = {chi2:.1} over {k} priors, above the 0.3 % limit {limit:.1} — \
                         the nominal values are off by more than their stated σ, a little everywhere"
                    ),
                };
                out.push(Contradiction {
                    entry: None,
                    normalised: (chi2 / k as f64).sqrt(),
                    warning,
                });
            }
        }
        out
    }

    /// Every sensor's height, roll, pitch and yaw whose 1σ after the solve (`sigma`, internal units) is over
    /// [`RESTS_ON_PRIOR_FRACTION`] of its prior's: the data hardly moved it from the nominal. (A pose's x and y
    /// rest on the taped nominal by design: the gauge.)
    pub fn resting_on_priors(&self, x: &DVector<f64>, sigma: &DVector<f64>) -> Vec<RestingOnPrior> {
        let poses: Vec<usize> = self
            .lidars
            .iter()
            .map(|l| l.offset)
            .chain(self.camera.iter().map(|c| c.offset))
            .collect();
        let mut out: Vec<RestingOnPrior> = Vec::new();
        for e in &self.entries {
            let Obs::Prior {
                index,
                sigma: prior,
                ..
            } = e.obs
            else {
                continue;
            };
            // z, roll, pitch, yaw of a sensor pose.
            if !poses.iter().any(|&o| (o + 2..o + 6).contains(&index)) {
                continue;
            }
            let post = sigma[index];
            if post.is_nan() || post > RESTS_ON_PRIOR_FRACTION * prior {
                let info = self.param_info(index, x);
                if out
                    .iter()
                    .any(|r| r.sensor == info.sensor && r.parameter == info.parameter)
                {
                    continue;
                }
                out.push(RestingOnPrior {
                    sensor: info.sensor.clone(),
                    parameter: info.parameter.to_string(),
                    posterior_sigma: post * info.to_unit,
                    prior_sigma: prior * info.to_unit,
                    unit: info.unit.to_string(),
                });
            }
        }
        out
    }

    /// The warning for one contradicted prior on parameter `index` (`value ± sigma`, internal units) at `x`.
    fn prior_warning(
        &self,
        x: &DVector<f64>,
        index: usize,
        value: f64,
        sigma: f64,
        z: f64,
    ) -> Warning {
        let info = self.param_info(index, x);
        let estimate = x[index];
        Warning::NominalContradicted {
            sensor: info.sensor.clone(),
            quantity: info.parameter.to_string(),
            nominal: value * info.to_unit,
            estimate: estimate * info.to_unit,
            sigma: sigma * info.to_unit,
            normalised: z,
            unit: info.unit.to_string(),
            detail: format!(
                "the data put {} {} at {:.4} {u}, the nominal says {:.4} ± {:.4} {u}: re-measure it (the solve set \
                 this nominal aside)",
                info.sensor,
                info.parameter,
                estimate * info.to_unit,
                value * info.to_unit,
                sigma * info.to_unit,
                u = info.unit
            ),
        }
    }

    /// [`Self::prior_warning`] for a prior set aside by [`CONTRADICTED_PRIOR_RELEASE`], at the final `x`.
    fn released_prior_warning(&self, entry: usize, x: &DVector<f64>, z: f64) -> Warning {
        match self.entries[entry].obs {
            Obs::Prior {
                index,
                value,
                sigma,
            } => self.prior_warning(x, index, value, sigma / CONTRADICTED_PRIOR_RELEASE, z),
            _ => unreachable!("only priors are released"),
        }
    }
}

impl JointProblem {
    /// Whether parameter `i` is a sensor's x, y or yaw (the directions the gauge moves).
    fn is_pose_gauge_direction(&self, i: usize) -> bool {
        self.lidars
            .iter()
            .map(|l| l.offset)
            .chain(self.camera.iter().map(|c| c.offset))
            .any(|o| [o, o + 1, o + 5].contains(&i))
    }

    /// Bearing (lidar frame, degrees) of every triangle placement each lidar has edges on.
    fn triangle_bearings(&self, x: &DVector<f64>) -> BTreeMap<String, Vec<f64>> {
        let mut out: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        let mut seen = std::collections::BTreeSet::new();
        for e in &self.entries {
            if let Obs::Edge {
                lidar, placement, ..
            } = e.obs
            {
                if !seen.insert((lidar, placement)) {
                    continue;
                }
                let l = &self.lidars[lidar];
                let o = l.offset;
                let r = rotation_and_derivatives([x[o + 3], x[o + 4], x[o + 5]]).0;
                let pj = self.placements[placement].offset;
                let d = r.transpose() * (DVec3::new(x[pj], x[pj + 1], self.ground_z) - v3(x, o));
                out.entry(l.name.clone())
                    .or_default()
                    .push(d.y.atan2(d.x).to_degrees());
            }
        }
        out
    }

    fn residual_groups(&self, x: &DVector<f64>) -> Vec<ResidualGroup> {
        let raw = self.raw_residuals(x);
        self.groups
            .iter()
            .enumerate()
            .filter_map(|(g, grp)| {
                let v: Vec<f64> = raw
                    .iter()
                    .filter(|(k, _)| *k == g)
                    .map(|(_, v)| *v)
                    .collect();
                (!v.is_empty()).then(|| ResidualGroup {
                    group: grp.name.clone(),
                    count: v.len(),
                    rms: (v.iter().map(|r| r * r).sum::<f64>() / v.len() as f64).sqrt(),
                    max_abs: v.iter().fold(0.0, |m: f64, r| m.max(r.abs())),
                    unit: grp.unit.to_string(),
                })
            })
            .collect()
    }
}

/// `vehicle_from_sensor` of six pose parameters `[x, y, z, roll, pitch, yaw]`.
fn pose_at(x: &[f64]) -> RigidTransform {
    RigidTransform::from_rpy(DVec3::new(x[0], x[1], x[2]), x[3], x[4], x[5])
}

/// `f(x)` of a function of some parameters `idx`, and its 1σ per output through `cov` (central differences).
fn propagate<const M: usize>(
    x: &DVector<f64>,
    idx: &[usize],
    cov: &DMatrix<f64>,
    f: impl Fn(&[f64]) -> [f64; M],
) -> ([f64; M], [f64; M]) {
    let x0: Vec<f64> = idx.iter().map(|&i| x[i]).collect();
    let y0 = f(&x0);
    let mut jac = vec![[0.0; M]; idx.len()];
    for (k, row) in jac.iter_mut().enumerate() {
        let h = 1e-7 * (1.0 + x0[k].abs());
        let (mut a, mut b) = (x0.clone(), x0.clone());
        a[k] += h;
        b[k] -= h;
        let (fa, fb) = (f(&a), f(&b));
        for m in 0..M {
            row[m] = (fa[m] - fb[m]) / (2.0 * h);
        }
    }
    let mut sigma = [0.0; M];
    for (m, s) in sigma.iter_mut().enumerate() {
        let mut v = 0.0;
        for (a, ia) in idx.iter().enumerate() {
            for (b, ib) in idx.iter().enumerate() {
                v += jac[a][m] * cov[(*ia, *ib)] * jac[b][m];
            }
        }
        *s = v.max(0.0).sqrt();
    }
    (y0, sigma)
}

/// Every pair's `parent_from_child` with its 1σ (the sensors in `posed` order: lidars, then the camera).
fn relative_poses(
    posed: &[(String, usize)],
    x: &DVector<f64>,
    cov: &DMatrix<f64>,
) -> Vec<super::RelativePose> {
    let mut out = Vec::new();
    for (i, (parent, op)) in posed.iter().enumerate() {
        for (child, oc) in &posed[i + 1..] {
            let idx: Vec<usize> = (*op..op + 6).chain(*oc..oc + 6).collect();
            let (y, s) = propagate(x, &idx, cov, |v| {
                let rel = pose_at(&v[..6]).inverse().then(&pose_at(&v[6..]));
                let [r, p, w] = rel.rpy();
                let t = rel.translation;
                [t.x, t.y, t.z, r, p, w]
            });
            let deg = 1f64.to_degrees();
            out.push(super::RelativePose {
                parent: parent.clone(),
                child: child.clone(),
                translation_m: [y[0], y[1], y[2]],
                rotation_deg: [y[3] * deg, y[4] * deg, y[5] * deg],
                translation_sigma_m: [s[0], s[1], s[2]],
                rotation_sigma_deg: [s[3] * deg, s[4] * deg, s[5] * deg],
            });
        }
    }
    out
}

/// A relative pose whose 1σ is above [`WARN_TRANSLATION_SIGMA_M`] or [`WARN_ROTATION_SIGMA_DEG`] on an axis:
/// the data do not tie the two sensors together (no target both see well enough).
fn relative_unobservable(relative: &[super::RelativePose]) -> Vec<Warning> {
    const AXES: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
    let mut out = Vec::new();
    for r in relative {
        for (k, axis) in AXES.iter().enumerate() {
            let (sigma, threshold, unit) = if k < 3 {
                (r.translation_sigma_m[k], WARN_TRANSLATION_SIGMA_M, "m")
            } else {
                (r.rotation_sigma_deg[k - 3], WARN_ROTATION_SIGMA_DEG, "°")
            };
            if sigma > threshold || sigma.is_nan() {
                out.push(Warning::Unobservable {
                    sensor: format!("{} → {}", r.parent, r.child),
                    parameter: format!("relative {axis}"),
                    sigma,
                    unit: unit.into(),
                    hint: format!(
                        "{} of {} relative to {} rests on the priors: add placements both see (a V or a triangle in \
                         both fields of view; a board above a V for a camera)",
                        axis, r.child, r.parent
                    ),
                });
            }
        }
    }
    out
}

/// The gauge ([`super::Gauge`]): mean position and mean yaw of the posed sensors, with their 1σ.
fn gauge(
    posed: &[(String, usize)],
    x: &DVector<f64>,
    cov: &DMatrix<f64>,
    opts: &JointOptions,
) -> Option<super::Gauge> {
    if posed.is_empty() {
        return None;
    }
    let idx: Vec<usize> = posed.iter().flat_map(|(_, o)| *o..o + 6).collect();
    let (y, s) = propagate(x, &idx, cov, |v| {
        let poses: Vec<RigidTransform> = v.chunks(6).map(pose_at).collect();
        super::gauge_of(&poses).map_or([0.0; 3], |(xy, yaw)| [xy[0], xy[1], yaw])
    });
    Some(super::Gauge {
        definition: format!(
            "no target fixes the rig's x, y and heading: its mean x, y rests on every sensor's nominal (taped) \
             translation prior, its heading on the straight-ahead V apexes lying on their lidar's x-parallel \
             line (σ {:.0} mm each) and the nominal yaws",
            opts.apex_line_prior_sigma_m * 1000.0
        ),
        position_m: [y[0], y[1]],
        heading_deg: y[2].to_degrees(),
        position_sigma_m: [s[0], s[1]],
        heading_sigma_deg: s[2].to_degrees(),
    })
}

/// Refine the exact pipeline's `cal` in place (see the module docs); warnings go into `cal.warnings`.
pub fn refine(input: &SolveInput, cal: &mut Calibration, opts: &JointOptions) {
    let Some((mut problem, mut warnings)) = build(input, cal, opts) else {
        cal.warnings.push(Warning::StepSkipped {
            sensor: String::new(),
            step: "joint refinement".into(),
            reason: "no calibrated lidar".into(),
        });
        return;
    };
    let out = refine_problem(&mut problem, opts.solver);
    let x = &out.x;
    let sig = &out.sigma;
    let deg = 1f64.to_degrees();
    for l in &problem.lidars {
        let Some(s) = cal.sensors.iter_mut().find(|s| s.name == l.name) else {
            continue;
        };
        let o = l.offset;
        s.translation_m = [x[o], x[o + 1], x[o + 2]];
        s.rotation_deg = [x[o + 3] * deg, x[o + 4] * deg, x[o + 5] * deg];
        s.uncertainty = Some(SensorUncertainty {
            translation_m: [sig[o], sig[o + 1], sig[o + 2]],
            rotation_deg: [sig[o + 3] * deg, sig[o + 4] * deg, sig[o + 5] * deg],
            ..Default::default()
        });
    }
    if let Some(c) = &problem.camera {
        if let Some(s) = cal.sensors.iter_mut().find(|s| s.name == c.name) {
            let o = c.offset;
            s.translation_m = [x[o], x[o + 1], x[o + 2]];
            s.rotation_deg = [x[o + 3] * deg, x[o + 4] * deg, x[o + 5] * deg];
            s.fx_px = Some(x[o + 6]);
            s.fy_px = Some(x[o + 7]);
            s.focal_mm = Some(x[o + 6] * c.model.pixel_pitch_um[0] / 1000.0);
            s.principal_point_px = Some([x[o + 8], x[o + 9]]);
            let dist: Option<[f64; 5]> = c
                .distortion
                .then(|| [x[o + 10], x[o + 11], x[o + 12], x[o + 13], x[o + 14]]);
            s.distortion = dist;
            s.uncertainty = Some(SensorUncertainty {
                translation_m: [sig[o], sig[o + 1], sig[o + 2]],
                rotation_deg: [sig[o + 3] * deg, sig[o + 4] * deg, sig[o + 5] * deg],
                fx_px: Some(sig[o + 6]),
                fy_px: Some(sig[o + 7]),
                principal_point_px: Some([sig[o + 8], sig[o + 9]]),
                distortion: c.distortion.then(|| {
                    [
                        sig[o + 10],
                        sig[o + 11],
                        sig[o + 12],
                        sig[o + 13],
                        sig[o + 14],
                    ]
                }),
            });
        }
    }
    let posed: Vec<(String, usize)> = problem
        .lidars
        .iter()
        .map(|l| (l.name.clone(), l.offset))
        .chain(problem.camera.iter().map(|c| (c.name.clone(), c.offset)))
        .collect();
    cal.relative = relative_poses(&posed, x, &out.covariance);
    warnings.extend(relative_unobservable(&cal.relative));
    cal.gauge = gauge(&posed, x, &out.covariance, opts);
    if !out.summary.converged {
        warnings.push(Warning::NotConverged {
            sensor: String::new(),
            step: "joint refinement".into(),
            termination: out.summary.termination.clone(),
        });
        for (name, _) in &posed {
            if let Some(s) = cal.sensors.iter_mut().find(|s| &s.name == name) {
                s.mark_not_calibrated(format!(
                    "joint refinement: did not converge ({})",
                    out.summary.termination
                ));
            }
        }
    }
    // A pose angle or height the data barely move from its prior is the nominal, not a result.
    for r in problem.resting_on_priors(x, sig) {
        if let Some(s) = cal.sensors.iter_mut().find(|s| s.name == r.sensor) {
            s.mark_not_calibrated(format!(
                "joint refinement: {} rests on its prior (1σ {:.4} {u} after the solve, {:.4} {u} before: the data \
                 do not determine it)",
                r.parameter,
                r.posterior_sigma,
                r.prior_sigma,
                u = r.unit
            ));
        }
    }
    warnings.extend(out.warnings);
    cal.warnings.extend(warnings);
    cal.joint = Some(JointReport {
        lm: Some(out.summary),
        residuals: out.residual_groups,
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::lm::Problem;
    use levenberg_marquardt::differentiate_numerically;

    /// A lidar, a camera with distortion, a triangle and a board-carrying V; one observation of every kind.
    fn problem() -> JointProblem {
        let targets = crate::rig::tests::targets();
        let faces = v_face_normals(&targets);
        let lidars = vec![LidarParams {
            name: "lidar".into(),
            offset: 0,
        }];
        let camera = Some(CameraParams {
            name: "camera".into(),
            offset: 6,
            distortion: true,
            model: crate::rig::tests::camera(),
        });
        let placements = vec![
            PlacementParams {
                frame: 0,
                target_id: 1,
                kind: TargetKind::Triangle,
                offset: 21,
                board: false,
            },
            PlacementParams {
                frame: 1,
                target_id: 1,
                kind: TargetKind::VCorner,
                offset: 24,
                board: true,
            },
        ];
        let p = DVec3::new(6.0, 0.3, 0.2);
        let obs = vec![
            Obs::Face {
                lidar: 0,
                placement: 0,
                normal_local: DVec3::Y,
                p,
            },
            Obs::Face {
                lidar: 0,
                placement: 1,
                normal_local: faces[1].1,
                p: DVec3::new(4.0, -1.0, 0.1),
            },
            // On the V: in front of the apex, beside face 1.
            Obs::VPoint {
                lidar: 0,
                placement: 1,
                p: DVec3::new(2.5382, -3.0749, -0.2186),
            },
            Obs::VPoint {
                lidar: 0,
                placement: 1,
                p: DVec3::new(2.9961, -3.1696, -0.0084),
            },
            Obs::Edge {
                lidar: 0,
                placement: 0,
                p,
                sign: -1.0,
                weight: 1.5,
            },
            Obs::Ground {
                lidar: 0,
                p: DVec3::new(12.0, 1.0, -0.6),
            },
            Obs::Corner {
                placement: 1,
                offset: (0.2, -0.1),
                px: [300.0, 250.0],
            },
            Obs::Prior {
                index: 14,
                value: 360.0,
                sigma: 10.0,
            },
            Obs::ApexLine {
                placement: 1,
                lidar: 0,
                sigma: 0.005,
            },
        ];
        let groups = vec![Group {
            name: "all".into(),
            unit: "",
            kind: Kind::Faces,
            sigma: 0.01,
        }];
        let entries: Vec<Entry> = obs.into_iter().map(|obs| Entry { obs, group: 0 }).collect();
        let rows = entries.iter().map(JointProblem::entry_rows).sum();
        #[rustfmt::skip]
        let x0 = DVector::from_vec(vec![
            3.5, 0.8, 0.5, 0.01, 0.02, 0.7,
            1.9, 0.05, 1.55, 0.017, 0.019, 0.017, 912.0, 972.0, 359.5, 287.5, -0.1, 0.05, 0.001, -0.002, 0.01,
            8.7, 3.8, 0.8,
            7.5, 0.1, 3.0, 3.1,
        ]);
        JointProblem {
            lidars,
            camera,
            placements,
            entries,
            groups,
            weights: vec![0.7; rows],
            rows,
            n: x0.len(),
            ground_z: 0.0,
            targets,
            x0,
        }
    }

    #[test]
    fn a_sensor_pose_the_data_do_not_shrink_rests_on_its_prior() {
        let mut pr = problem();
        let deg = 1f64.to_radians();
        // The lidar's height and angles (indices 2–5) and the camera's pitch (10) at their operator σ; a
        // placement's x (21) too, which is not a sensor's.
        for (index, sigma) in [
            (2, 0.01),
            (3, 2.0 * deg),
            (4, 2.0 * deg),
            (5, 2.5 * deg),
            (10, 2.0 * deg),
            (21, 0.3),
        ] {
            pr.entries.push(Entry {
                obs: Obs::Prior {
                    index,
                    value: pr.x0[index],
                    sigma,
                },
                group: 0,
            });
        }
        let x = pr.x0.clone();
        let mut sigma = DVector::from_element(x.len(), 1e-4);
        // The lidar's pitch barely moved from its 2° prior; the camera's pitch at 40 % of it is data;
        // the placement's x and the camera's cx (a prior at index 14) at their priors are not sensor poses.
        sigma[4] = 1.5 * deg;
        sigma[10] = 0.8 * deg;
        sigma[21] = 0.3;
        sigma[14] = 10.0;
        let r = pr.resting_on_priors(&x, &sigma);
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(
            (r[0].sensor.as_str(), r[0].parameter.as_str()),
            ("lidar", "pitch")
        );
        assert!((r[0].posterior_sigma - 1.5).abs() < 1e-9 && (r[0].prior_sigma - 2.0).abs() < 1e-9);
        // A height at 0.6 of its prior's σ is data; at 0.9 of it, the prior.
        sigma[2] = 0.006;
        assert_eq!(pr.resting_on_priors(&x, &sigma).len(), 1);
        sigma[2] = 0.009;
        let r = pr.resting_on_priors(&x, &sigma);
        assert!(r.iter().any(|r| r.parameter == "z"), "{r:?}");
        // NaN (a singular information matrix) rests on the prior.
        sigma[3] = f64::NAN;
        let r = pr.resting_on_priors(&x, &sigma);
        assert!(r.iter().any(|r| r.parameter == "roll"), "{r:?}");
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let pr = problem();
        let x = pr.x0.clone();
        let mut p = Problem {
            model: &pr,
            x: x.clone(),
        };
        let num = differentiate_numerically(&mut p).unwrap();
        let ana = Model::jacobian(&pr, &x);
        assert_eq!(ana.nrows(), 10);
        // The V returns: 8.5 cm from the apex edge in front of it; 3.5 cm behind face 1's plane, which its
        // ray, 46° off the face's normal, crosses 5.1 cm short of the return.
        let raw = pr.raw_residuals(&x);
        assert!((raw[2].1 - 0.0854).abs() < 1e-3, "{raw:?}");
        assert!((raw[3].1 - 0.0514).abs() < 1e-3, "{raw:?}");
        for r in 0..ana.nrows() {
            let scale = ana.row(r).abs().max();
            let err = (num.row(r) - ana.row(r)).abs().max();
            assert!(
                err <= 1e-6 * scale,
                "row {r}: err {err} scale {scale}\n{}\n{}",
                num.row(r),
                ana.row(r)
            );
        }
        // Every parameter block is touched by some row.
        for c in 0..ana.ncols() {
            assert!(ana.column(c).abs().max() > 0.0, "column {c} is empty");
        }
    }

    #[test]
    fn sparse_normal_equations_match_the_dense_jacobian() {
        let pr = problem();
        let x = pr.x0.clone();
        let (h, g, c) = pr.normal_equations(&x);
        let j = Model::jacobian(&pr, &x);
        let r = Model::residuals(&pr, &x);
        let jtj = j.transpose() * &j;
        assert!((&h - &jtj).abs().max() <= 1e-9 * jtj.abs().max());
        assert!((&g - j.transpose() * &r).abs().max() <= 1e-9 * g.abs().max());
        assert!((c - 0.5 * r.norm_squared()).abs() <= 1e-12 * c);
    }

    #[test]
    fn projection_without_distortion_is_the_pinhole() {
        let k = Intrinsics::from_array([900.0, 960.0, 359.5, 287.5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let uv = k.project_with_jacobian(DVec3::new(0.5, -0.2, 5.0)).pixel;
        assert!((uv[0] - (359.5 + 90.0)).abs() < 1e-12 && (uv[1] - (287.5 - 38.4)).abs() < 1e-12);
        let intr = crate::pinhole::Intrinsics {
            fx: 900.0,
            fy: 960.0,
            cx: 359.5,
            cy: 287.5,
            distortion: [-0.2, 0.05, 0.001, -0.002, 0.01],
        };
        let mut kd = k.to_array();
        kd[4..].copy_from_slice(&intr.distortion);
        let o = DVec3::new(1.5, -1.0, 4.0);
        let uv = Intrinsics::from_array(kd).project_with_jacobian(o).pixel;
        let want = intr.project_optical(o).unwrap();
        assert!((uv[0] - want[0]).abs() < 1e-9 && (uv[1] - want[1]).abs() < 1e-9);
    }
}
