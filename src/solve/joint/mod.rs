//! `--method joint`: one nonlinear least-squares problem over the whole rig, started from the exact pipeline
//! (after a contradicted tape, again with the camera registered to the lidar-placed boards: [`register`]).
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
//!   apex zone dropped) the apex of a V 10–14 m away comes out 8–12 mm sideways on noisy data and the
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
//! Uncertainty: the model's `s²·(JᵀWJ)⁻¹` with `s² = max(1, SSR/(m − n))` (the groups' σ are already
//! re-estimated from their residuals; the factor only inflates, so noise-free data cannot shrink what the priors
//! alone fix below the operator's σ), raised in every direction where the cluster-robust (sandwich) estimate
//! `H⁻¹ M H⁻¹` is larger — `M` sums each cluster's score outer product: what one lidar saw of one placement, the
//! corners of one board view (`covariance::covariance_at`). Errors such a cluster shares (a footprint on a
//! target's edge, a board's blur) do not average out as independent rows would. Its diagonal gives every
//! parameter's 1σ, and the relative poses' and the gauge's follow by propagation. A prior group the data contradict (one tape, one drawing: its nominals are worse than
//! the operator said) has the σ of its remaining priors widened by its Birge ratio `√(Σz²/k)` over every prior
//! of it the data test, before the covariance ([`Warning::PriorsWidened`]); the estimate stays. The gauge rests
//! on those nominals alone, so its 1σ then follows the tape's evidenced error, not its stated one. A parameter
//! whose 1σ is above its threshold (a pose's x, y and yaw excepted: the gauge; the relative poses are checked
//! instead), or a near-null direction of the normalised information matrix not led by the gauge's, gives
//! [`Warning::Unobservable`]; where the data also contradict a taped translation, a relative pose
//! above those thresholds marks both of its sensors not calibrated (it rests on a drawing known to be wrong).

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
pub(crate) const EDGE_SIGMA_REF_M: f64 = 0.005;
/// A quantity the rig description states with σ = 0 ("known exactly") is held by a prior this tight (in its
/// unit: metres, radians, pixels).
pub(crate) const EXACT_PRIOR_SIGMA: f64 = 1e-6;
/// 1σ of a straight-ahead V apex's lateral offset from its lidar's x-parallel line (a taped placement), metres.
pub(crate) const APEX_LINE_PRIOR_SIGMA_M: f64 = 0.005;
/// Huber threshold in units of the group's σ.
pub(crate) const HUBER_K: f64 = 1.345;
/// Robust rounds (σ re-estimation + Huber weights, then a full LM solve).
pub(crate) const IRLS_ROUNDS: usize = 4;
/// σ floors per kind of evidence `[faces m, edges m, ground m, corners px]`: noise-free data has σ → 0.
pub(crate) const SIGMA_FLOORS: [f64; 4] = [0.001, 0.001, 0.001, 0.005];
/// Starting σ of the corners before the first re-estimation, pixels.
pub(crate) const CORNER_SIGMA_START_PX: f64 = 0.1;
/// A return belongs to a face when it is within this many range σ of its plane (and at least the minimum).
pub(crate) const FACE_BAND_SIGMAS: f64 = 3.0;
pub(crate) const FACE_BAND_MIN_M: f64 = 0.03;
/// Returns this close to target 1's edges, a V's top or its faces' outer ends are left out (mixed footprints).
pub(crate) const FACE_EDGE_MARGIN_M: f64 = 0.05;
/// At most this many ground returns per lidar (every k-th of those selected).
pub(crate) const MAX_GROUND_POINTS: usize = 1500;
/// LM on the normal equations: iterations and the relative cost change that ends them. A start far from the
/// solution (every nominal 25°, 5° and 10 cm off: `wide` seed 3 of `bench/basin_corners.sh`) crawls along a
/// narrow valley (condition number ≈ 10⁶) and reached the old limit of 200 short of the minimum, which it
/// finds within 2000; a solve that converges sooner stops sooner.
pub(crate) const LM_MAX_ITERATIONS: usize = 2000;
pub(crate) const LM_RELATIVE_COST_TOLERANCE: f64 = 1e-13;
/// A prior whose standardised residual exceeds this is contradicted by the data.
pub(crate) const PRIOR_CONTRADICTED_SIGMAS: f64 = 3.0;
/// One-sided normal quantile of the χ² test's tail (0.3 %).
pub(crate) const PRIOR_TAIL_Z: f64 = 2.748;
/// A prior the data contradict is set aside for the final solve: its σ is multiplied by this (the data then
/// decide the quantity; the warning still names it).
pub(crate) const CONTRADICTED_PRIOR_RELEASE: f64 = 30.0;
/// Warning thresholds on 1σ.
pub(crate) const WARN_ROTATION_SIGMA_DEG: f64 = 0.05;
pub(crate) const WARN_TRANSLATION_SIGMA_M: f64 = 0.02;
pub(crate) const WARN_FOCAL_SIGMA_REL: f64 = 1e-3;
pub(crate) const WARN_PRINCIPAL_POINT_SIGMA_PX: f64 = 2.0;
/// The accuracy rigcal is verified to (`rigcal verify`'s default tolerances): a gauge-free 1σ above it, though
/// under the thresholds above, is [`Warning::Imprecise`].
pub const PRECISION_GOAL: PrecisionGoal = PrecisionGoal {
    rotation_deg: 0.02,
    translation_m: 0.003,
};

/// What [`Warning::Imprecise`] measures a gauge-free 1σ against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrecisionGoal {
    /// A relative rotation axis, degrees.
    pub rotation_deg: f64,
    /// A relative translation axis or a sensor's height, metres.
    pub translation_m: f64,
}

/// Eigenvalues of the unit-diagonal information matrix below this are near-null directions.
pub(crate) const NEAR_SINGULAR_EIGENVALUE: f64 = 1e-9;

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

/// A sensor pose parameter whose 1σ after the joint solve is over this fraction of its prior's rests on the
/// prior: at 1/√2 the data carry less information about it than the nominal does, and the sensor is then not
/// calibrated. Data that determine a parameter at all shrink it far below: a 5°-rounded nominal angle
/// (σ ≈ 1.4–2.5°) ends at 0.005–0.06°, a taped height (σ 1 cm) at 0.1–1 mm on the presets and 5 mm on the
/// 8-frame `small`.
pub(crate) const RESTS_ON_PRIOR_FRACTION: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// A sensor pose parameter the data do not determine ([`JointProblem::resting_on_priors`]).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RestingOnPrior {
    pub sensor: String,
    pub parameter: String,
    /// 1σ after and before (the prior's) the solve, in `unit`.
    pub posterior_sigma: f64,
    pub prior_sigma: f64,
    pub unit: String,
}

/// The assembled problem: parameter layout, observations, groups and per-row robust weights.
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

mod build;
mod covariance;
pub(crate) mod register;
mod residuals;
mod solver;
#[cfg(test)]
mod tests;

pub use build::build;
use build::v_face_normals;
pub use covariance::chi2_upper;
use covariance::{
    covariance_at, gauge, imprecise, relative_poses, relative_unobservable, relative_weak_axes,
    ClusterScores,
};
pub use solver::{refine_problem, JointOutcome};

impl JointProblem {
    /// Number of unknowns.
    pub fn parameter_count(&self) -> usize {
        self.n
    }

    /// Number of residual rows.
    pub fn residual_count(&self) -> usize {
        self.rows
    }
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
    // A pair the data do not tie together rests on the priors; once the data contradict a taped translation
    // (a far start, and a drawing known to be wrong), neither sensor's pose relative to the other is a result
    // (a wrong minimum after a far start sits in such a valley: `bumper`, every nominal 10 cm off, 5.7°
    // relative). Without a contradiction it is a warning (`unobservable`).
    let contradicted = super::translation_contradicted(&out.warnings);
    for r in cal.relative.iter().filter(|_| contradicted) {
        let weak: Vec<String> = relative_weak_axes(r)
            .into_iter()
            .map(|(axis, sigma, unit)| format!("relative {axis} 1σ {sigma:.4} {unit}"))
            .collect();
        if weak.is_empty() {
            continue;
        }
        for (me, other) in [(&r.parent, &r.child), (&r.child, &r.parent)] {
            if let Some(s) = cal.sensors.iter_mut().find(|s| &s.name == me) {
                s.mark_not_calibrated(format!(
                    "joint refinement: its pose relative to {other} rests on the priors ({}): the data do not \
                     tie the two together",
                    weak.join(", ")
                ));
            }
        }
    }
    warnings.extend(relative_unobservable(&cal.relative));
    warnings.extend(imprecise(&cal.relative, &cal.sensors, PRECISION_GOAL));
    cal.gauge = gauge(&posed, x, &out.covariance, opts);
    if !out.summary.converged {
        warnings.push(Warning::NotConverged {
            sensor: String::new(),
            step: "joint refinement".into(),
            termination: out.summary.termination.to_string(),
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
        camera_start: None,
    });
}
