//! Step 1: a lidar's roll and pitch from target 1 (the paper's §3.1, eq. 8–15).
//!
//! The levelled ("virtual", eq. 8) frame shares the lidar's origin and has its x–y plane parallel to the
//! vehicle's: `p* = L(roll, pitch)·p` with `L = Ry(pitch)·Rx(roll)` — ERRATA: the printed eq. 14 maps the
//! other way; with our `R = Rz·Ry·Rx` the levelled frame is `Rz(yaw)ᵀ·vehicle_from_lidar`.
//!
//! * [`Method::Paper`](super::Method): eq. 9 turns the range difference `‖p_b‖ − ‖p_a‖` of one scan line into
//!   its depression angle α (the chord is taken to lie along the line of sight), eq. 10 gives `z_a* = −‖p_a‖·sin α`,
//!   and eq. 13/15 fit `(roll, pitch, x_a,i*, y_a,i*)` to the regression points p_a of N ≥ 2 placements by L-M.
//!   Each placement's pair (p_a, p_b) is also solved alone as the paper's Table 2 does and reported with its
//!   Jacobian's condition number (both points share a bearing: the pair cannot fix rotation about it).
//! * [`Method::Exact`](super::Method): the true geometry. Each placement is a vertical triangle of base w_c on
//!   the ground (`z* = −t_z`) and apex h_c; unknowns are roll, pitch and per placement the base midpoint
//!   `(x0, y0)` and heading β in the levelled frame. Every chord end (sub-step, see `preprocess`), taken as its
//!   ray met with the placement's plane, must lie on its slanted edge — at height z above the ground the edges
//!   are `∓(w/2)(1 − z/h)` along the base — its row weighed by the range σ over the end's own along-chord σ;
//!   every return on the target must lie in the plane, measured as a range error along its ray (the noise is in
//!   range; an offset across the plane, weighed by `n·r`, would let the fit turn an oblique plane towards the
//!   line of sight, a bias that grows with the range variance). All layers, all frames.

use glam::{DMat3, DVec3};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::lm::{self, LmSummary, Model};
use super::{
    above_ground, is_for, item_seed, preprocess, v3, LidarScan, Method, NominalSensor,
    PaperPlacement, SolveError, SolveInput, TargetsOnly, TiltPlacement, TiltReport, Warning,
};
use crate::geometry::RigidTransform;
use crate::geometry::{d_rot_x, d_rot_y, rot_x, rot_y};
use crate::rig::TargetKind;
use crate::rig::TriangleTarget;
use crate::stats::upper_median;

/// Fig. 9(a) shows the paper working on "layer 4", our top layer (index 3).
pub(crate) const PAPER_LAYER: u32 = 3;
/// `--method paper` uses a target-1 placement only when its chord lies within this angle of the line of sight:
/// eq. 9 takes the range difference `|p_b| − |p_a|` for the chord (the `paper` preset's shallow placements are at
/// ≈ 15°; its steep ones, at 60°, are for exact and joint).
pub(crate) const PAPER_MAX_CHORD_SIGHT_ANGLE_DEG: f64 = 30.0;
/// Roll/pitch are unobservable about an axis when the marginal information's eigenvalues differ by more than
/// this factor in standard deviation (`sqrt(λmax/λmin)`).
pub const TILT_OBSERVABILITY_RATIO: f64 = 30.0;
/// Rays closer than this (cosine to the plane's normal) to running along a target's plane give no row.
pub(crate) const MIN_RAY_INCIDENCE: f64 = 0.02;
/// Target-1 placements whose bearings span less than this leave the rotation about that bearing unobservable.
pub(crate) const MIN_BEARING_SPREAD_DEG: f64 = 5.0;

/// `levelled_from_lidar = Ry(pitch)·Rx(roll)` (eq. 8, ERRATA's direction).
pub fn levelled_from_lidar(roll: f64, pitch: f64) -> DMat3 {
    rot_y(pitch) * rot_x(roll)
}

/// Eq. 9: the depression α of the scan line whose range difference across target 1 is `‖p_b‖ − ‖p_a‖`, solving
/// `cos α + b·sin α = c`, `b = −w(‖p_a‖+‖p_b‖) / (2h(‖p_b‖−‖p_a‖))`, `c = w(h − t_z) / (h(‖p_b‖−‖p_a‖))`.
/// `None` when the equation has no real root (`1 − c² + b² < 0`) or the ranges are equal.
pub fn eq9_alpha(range_a: f64, range_b: f64, w: f64, h: f64, t_z: f64) -> Option<f64> {
    let dr = range_b - range_a;
    if dr.abs() < 1e-9 {
        return None;
    }
    let b = -w * (range_a + range_b) / (2.0 * h * dr);
    let c = w * (h - t_z) / (h * dr);
    let disc = 1.0 - c * c + b * b;
    if disc < 0.0 {
        return None;
    }
    let sin_a = (b * c + disc.sqrt()) / (1.0 + b * b);
    let cos_a = -b * sin_a + c;
    Some(sin_a.atan2(cos_a))
}

/// Eq. 13/15 (ERRATA's direction): residuals `Lᵀ·(x_i*, y_i*, z_i*) − p_i` in the lidar frame, unknowns
/// `[roll, pitch, x_1*, y_1*, …]`, `z_i*` from eq. 10/11.
pub struct PaperTiltModel {
    pub points: Vec<DVec3>,
    pub z_star: Vec<f64>,
}

impl PaperTiltModel {
    pub fn initial(&self, roll: f64, pitch: f64) -> DVector<f64> {
        let mut x = vec![roll, pitch];
        for p in &self.points {
            x.extend([p.x, p.y]);
        }
        DVector::from_vec(x)
    }
}

impl Model for PaperTiltModel {
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let lt = levelled_from_lidar(x[0], x[1]).transpose();
        let mut r = DVector::zeros(3 * self.points.len());
        for (i, p) in self.points.iter().enumerate() {
            let ps = DVec3::new(x[2 + 2 * i], x[3 + 2 * i], self.z_star[i]);
            let e = lt * ps - *p;
            r.fixed_rows_mut::<3>(3 * i).copy_from_slice(&e.to_array());
        }
        r
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let (roll, pitch) = (x[0], x[1]);
        // Lᵀ = Rx(−roll)·Ry(−pitch).
        let rx = rot_x(-roll);
        let ry = rot_y(-pitch);
        let lt = rx * ry;
        let d_roll = -(d_rot_x(-roll) * ry);
        let d_pitch = -(rx * d_rot_y(-pitch));
        let n = self.points.len();
        let mut j = DMatrix::zeros(3 * n, 2 + 2 * n);
        for i in 0..n {
            let ps = DVec3::new(x[2 + 2 * i], x[3 + 2 * i], self.z_star[i]);
            let cols = [d_roll * ps, d_pitch * ps];
            for (c, v) in cols.iter().enumerate() {
                for k in 0..3 {
                    j[(3 * i + k, c)] = v[k];
                }
            }
            for k in 0..3 {
                j[(3 * i + k, 2 + 2 * i)] = lt.x_axis[k];
                j[(3 * i + k, 3 + 2 * i)] = lt.y_axis[k];
            }
        }
        j
    }
}

/// One scan line of target 1 for the exact model: both chord ends and the returns in between (lidar frame).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ExactChord {
    pub edge_a: DVec3,
    pub edge_b: DVec3,
    /// Weights of the two ends' along-the-base rows relative to the in-plane rows: the range σ over the end's
    /// along-chord σ (an end pinned by a partly filled beam counts more than one only known to a gap).
    pub along_weight: [f64; 2],
    pub interior: Vec<DVec3>,
}

/// The exact target-1 model (see the module docs). Unknowns `[roll, pitch, (x0, y0, β)_i …]`.
pub(crate) struct ExactTiltModel {
    /// Chords per placement.
    pub placements: Vec<Vec<ExactChord>>,
    pub base_m: f64,
    pub height_m: f64,
    /// Lidar height above the ground (the nominal translation's z).
    pub t_z: f64,
    /// Ground returns (lidar frame): the plane the triangles stand on, `z* = −t_z`.
    pub ground: Vec<DVec3>,
}

impl ExactTiltModel {
    fn rows(&self) -> usize {
        self.placements
            .iter()
            .flatten()
            .map(|c| 4 + c.interior.len())
            .sum::<usize>()
            + self.ground.len()
    }

    /// Start: nominal roll/pitch, each placement's pose from its longest chord.
    pub fn initial(&self, roll: f64, pitch: f64) -> DVector<f64> {
        let l = levelled_from_lidar(roll, pitch);
        let mut x = vec![roll, pitch];
        for chords in &self.placements {
            let best = chords.iter().max_by(|a, b| {
                a.edge_a
                    .distance(a.edge_b)
                    .total_cmp(&b.edge_a.distance(b.edge_b))
            });
            let (qa, qb) = best.map_or((DVec3::ZERO, DVec3::X), |c| (l * c.edge_a, l * c.edge_b));
            let mid = 0.5 * (qa + qb);
            let d = qb - qa;
            x.extend([mid.x, mid.y, d.y.atan2(d.x)]);
        }
        DVector::from_vec(x)
    }

    /// Visit every residual: `f(row, value, ∂/∂roll, ∂/∂pitch, placement, ∂/∂(x0, y0, β))` (no placement for
    /// ground rows).
    fn visit(
        &self,
        x: &DVector<f64>,
        mut f: impl FnMut(usize, f64, f64, f64, Option<usize>, [f64; 3]),
    ) {
        let (roll, pitch) = (x[0], x[1]);
        let l = levelled_from_lidar(roll, pitch);
        let dl_roll = rot_y(pitch) * d_rot_x(roll);
        let dl_pitch = d_rot_y(pitch) * rot_x(roll);
        let half = 0.5 * self.base_m;
        let slope = half / self.height_m;
        let mut row = 0;
        for (i, chords) in self.placements.iter().enumerate() {
            let (x0, y0, beta) = (x[2 + 3 * i], x[3 + 3 * i], x[4 + 3 * i]);
            let (sb, cb) = beta.sin_cos();
            let d = DVec3::new(cb, sb, 0.0);
            let nrm = DVec3::new(-sb, cb, 0.0);
            let m = DVec3::new(x0, y0, -self.t_z);
            for c in chords {
                // A return on the face: its range against where its ray meets the plane, `|p| − t`. The noise
                // is in range, along a ray up to ~70° off the plane's normal here; measuring the offset across the
                // plane instead (n·u) would weigh each return by n·r, which the fit can shrink by turning the
                // plane towards the line of sight — a bias growing with the range variance.
                let plane_row = |p: DVec3| {
                    let range = p.length();
                    let dir = p / range.max(1e-12);
                    let r = l * dir;
                    let nr = nrm.dot(r);
                    if nr.abs() < MIN_RAY_INCIDENCE {
                        return (0.0, 0.0, 0.0, [0.0; 3]);
                    }
                    let t = nrm.dot(m) / nr;
                    let u = r * t - m;
                    let dt = |dr: DVec3| -t * nrm.dot(dr) / nr;
                    (
                        range - t,
                        -dt(dl_roll * dir),
                        -dt(dl_pitch * dir),
                        [-nrm.x / nr, -nrm.y / nr, -d.dot(u) / nr],
                    )
                };
                // A chord end: where its ray meets the plane, along the base against the slanted edge,
                // s ± (w/2)(1 − z/h), z = u_z above the ground. Only the end's direction is used, so the
                // range noise reaches it through the plane (all layers), not through its own scan line.
                // The end keeps its two rows (a zero in-plane row, then the edge row) so the layout stays put.
                let end_row = |p: DVec3, sg: f64, w: f64| {
                    let dir = p.normalize_or_zero();
                    let r = l * dir;
                    let nr = nrm.dot(r);
                    if nr.abs() < MIN_RAY_INCIDENCE {
                        return (0.0, 0.0, 0.0, [0.0; 3]);
                    }
                    let t = nrm.dot(m) / nr;
                    let q = r * t;
                    let u = q - m;
                    let g = d - DVec3::Z * (sg * slope);
                    let v = u.dot(d) + sg * (half - slope * u.z);
                    // dq/dθ = t·dr + (dt/dθ)·r, dt/dθ = −t·(n·dr)/(n·r).
                    let dq = |dr: DVec3| dr * t - r * (t * nrm.dot(dr) / nr);
                    let (dq_r, dq_p) = (dq(dl_roll * dir), dq(dl_pitch * dir));
                    // x0, y0 move the plane (and m): dq = r·n_k/(n·r); β turns it: dq = r·(d·u)/(n·r).
                    let dq_x0 = r * (nrm.x / nr);
                    let dq_y0 = r * (nrm.y / nr);
                    let dq_b = r * (d.dot(u) / nr);
                    (
                        w * v,
                        w * g.dot(dq_r),
                        w * g.dot(dq_p),
                        [
                            w * g.dot(dq_x0 - DVec3::X),
                            w * g.dot(dq_y0 - DVec3::Y),
                            w * (g.dot(dq_b) + u.dot(nrm)),
                        ],
                    )
                };
                for (p, sg, w) in [
                    (c.edge_a, 1.0, c.along_weight[0]),
                    (c.edge_b, -1.0, c.along_weight[1]),
                ] {
                    f(row, 0.0, 0.0, 0.0, Some(i), [0.0; 3]);
                    let (v, dr, dp, dl) = end_row(p, sg, w);
                    f(row + 1, v, dr, dp, Some(i), dl);
                    row += 2;
                }
                for p in &c.interior {
                    let (v, dr, dp, dl) = plane_row(*p);
                    f(row, v, dr, dp, Some(i), dl);
                    row += 1;
                }
            }
        }
        for p in &self.ground {
            let v = (l * *p).z + self.t_z;
            f(row, v, (dl_roll * *p).z, (dl_pitch * *p).z, None, [0.0; 3]);
            row += 1;
        }
    }
}

impl Model for ExactTiltModel {
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut r = DVector::zeros(self.rows());
        self.visit(x, |row, v, _, _, _, _| r[row] = v);
        r
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(self.rows(), 2 + 3 * self.placements.len());
        self.visit(x, |row, _, dr, dp, i, dl| {
            j[(row, 0)] = dr;
            j[(row, 1)] = dp;
            if let Some(i) = i {
                for k in 0..3 {
                    j[(row, 2 + 3 * i + k)] = dl[k];
                }
            }
        });
        j
    }
}

/// Observability of roll/pitch from a solved Jacobian (columns 0, 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TiltObservability {
    /// `sqrt(λmax/λmin)` of the marginal information of (roll, pitch).
    pub ratio: f64,
    /// Bearing (levelled frame, degrees) of the horizontal axis the weakest rotation turns about.
    pub weak_axis_bearing_deg: f64,
    /// 1σ-per-unit-residual of the weakest and strongest combination, degrees per metre of residual.
    pub weak_sigma_deg_per_m: f64,
    pub strong_sigma_deg_per_m: f64,
}

pub fn tilt_observability(j: &DMatrix<f64>) -> TiltObservability {
    match lm::marginal_information(j, 0, 1) {
        Some((_, l, v)) if l[1] > 0.0 => {
            let weak = v.column(0);
            let ratio = if l[0] > 0.0 {
                (l[1] / l[0]).sqrt()
            } else {
                f64::INFINITY
            };
            TiltObservability {
                ratio,
                weak_axis_bearing_deg: weak[1].atan2(weak[0]).to_degrees(),
                weak_sigma_deg_per_m: if l[0] > 0.0 {
                    l[0].sqrt().recip().to_degrees()
                } else {
                    f64::INFINITY
                },
                strong_sigma_deg_per_m: l[1].sqrt().recip().to_degrees(),
            }
        }
        _ => TiltObservability {
            ratio: f64::INFINITY,
            weak_axis_bearing_deg: f64::NAN,
            weak_sigma_deg_per_m: f64::INFINITY,
            strong_sigma_deg_per_m: f64::INFINITY,
        },
    }
}

/// A single-placement pair solve (the paper's Table 2 rows).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairSolve {
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub lm: LmSummary,
    /// Residuals `[f1 … f6]` (Table 1 column), metres.
    pub residuals_m: Vec<f64>,
}

/// Solve eq. 15 for the two regression points of one placement (6 equations, 6 unknowns).
pub(crate) fn solve_pair(
    p_a: DVec3,
    p_b: DVec3,
    dims: &TriangleTarget,
    t_z: f64,
) -> Option<PairSolve> {
    let alpha = eq9_alpha(p_a.length(), p_b.length(), dims.base_m, dims.height_m, t_z)?;
    let model = PaperTiltModel {
        points: vec![p_a, p_b],
        z_star: vec![-p_a.length() * alpha.sin(), -p_b.length() * alpha.sin()],
    };
    let out = lm::solve(&model, model.initial(0.0, 0.0));
    Some(PairSolve {
        roll_deg: out.x[0].to_degrees(),
        pitch_deg: out.x[1].to_degrees(),
        lm: out.summary,
        residuals_m: out.residuals.iter().copied().collect(),
    })
}

// Step 1's driver: select target 1's returns for a lidar, solve eq. 8–15 (paper) or the exact model.

/// A chord whose ends' along-base residual, in units of each end's own σ (`Chord::edge_sigma_m`), exceeds this
/// many robust σ (1.4826·MAD over all chords of the lidar) is an outlier.
pub(crate) const CHORD_OUTLIER_SIGMAS: f64 = 3.5;
/// Floor of that robust σ (in the ends' σ): agreement better than the ends' own σ is luck.
pub(crate) const CHORD_OUTLIER_FLOOR: f64 = 1.0;
/// Rounds of reject-and-refit.
pub(crate) const CHORD_OUTLIER_ROUNDS: usize = 3;
/// Floor of the in-plane σ the exact tilt model weighs chord ends against (noise-free data), metres.
pub(crate) const PLANE_SIGMA_FLOOR_M: f64 = 0.002;

struct Found {
    frame: usize,
    target_id: u32,
    obs: preprocess::TriangleObservation,
}

/// Step 1 for one lidar. Returns `None` (with warnings) when it cannot run.
// Long: the two selection passes and the ground refinement share the closures `pass` and `solve_once`.
pub(super) fn solve_tilt(
    input: &SolveInput,
    sensor: &NominalSensor,
    method: Method,
    warnings: &mut Vec<Warning>,
) -> Result<Option<TiltReport>, SolveError> {
    let model = super::lidar_datasheet(sensor)?;
    let vehicle_from_lidar = above_ground(sensor, input.ground_height_m);
    let range_sigma = input.range_sigma_m(sensor);
    // Eq. 9's t_z: the lidar's height above the ground the targets stand on.
    let t_z = vehicle_from_lidar.translation.z;
    let dims = &input.targets.triangle;
    let [roll0, pitch0, _] = sensor.rotation_deg.map(f64::to_radians);
    let step = "lidar roll/pitch (target 1)".to_string();
    // Pass 1 with the nominal tilt; pass 2 re-selects the returns in the levelled frame of pass 1, where the
    // ground can be told from the target by height.
    let pass = |pose: &RigidTransform, clearance: f64, warnings: &mut Vec<Warning>| {
        let mut found = Vec::new();
        for frame in &input.frames {
            let Some(scan) = frame.scans.get(&sensor.name) else {
                continue;
            };
            for t in frame
                .targets
                .iter()
                .filter(|t| t.kind == TargetKind::Triangle)
            {
                let aimed = is_for(t, &sensor.name);
                // The paper uses the placements meant for this lidar; exact also tries every other triangle it sees.
                if !aimed && method == Method::Paper {
                    continue;
                }
                let seed = item_seed(frame.index, &sensor.name, t.id);
                match preprocess::find_triangle(
                    scan,
                    model,
                    pose,
                    t.approx_position_m,
                    dims,
                    clearance,
                    seed,
                ) {
                    Ok(obs) => found.push(Found {
                        frame: frame.index,
                        target_id: t.id,
                        obs,
                    }),
                    Err(e) if aimed => warnings.push(Warning::TargetNotFound {
                        frame: frame.index,
                        target_id: t.id,
                        kind: t.kind,
                        sensor: sensor.name.clone(),
                        reason: e.to_string(),
                    }),
                    Err(_) => {}
                }
            }
        }
        found
    };
    let mut scratch = Vec::new();
    let first = pass(
        &vehicle_from_lidar,
        preprocess::GROUND_CLEARANCE_NOMINAL_M,
        &mut scratch,
    );
    let solve_once = |found: &[Found], ground: Vec<DVec3>, warnings: &mut Vec<Warning>| match method
    {
        Method::Paper => tilt_paper(sensor, found, dims, t_z, warnings),
        Method::Exact | Method::Joint => {
            tilt_exact(sensor, range_sigma, found, dims, t_z, roll0, pitch0, ground)
        }
    };
    let mut first_report = solve_once(&first, Vec::new(), &mut Vec::new());
    // A nominal tilt degrees off (a wrong drawing) puts the targets' returns below the nominal ground, where
    // pass 1 drops them: then pass 1 again without the height test (the shared-plane fit still tells a target,
    // hit by every layer, from the ground, hit by one at a time), kept where it finds more.
    let logged = input
        .frames
        .iter()
        .filter(|f| f.scans.contains_key(&sensor.name))
        .flat_map(|f| &f.targets)
        .filter(|t| t.kind == TargetKind::Triangle && is_for(t, &sensor.name))
        .count();
    let mut first = first;
    if first.len() < logged || first_report.is_none() {
        let loose = pass(&vehicle_from_lidar, f64::NEG_INFINITY, &mut Vec::new());
        if loose.len() > first.len() {
            if let Some(r) = solve_once(&loose, Vec::new(), &mut Vec::new()) {
                first_report = Some(r);
                first = loose;
            }
        }
    }
    let found = match &first_report {
        Some(r) => {
            let levelled = levelled_from_lidar(r.roll_deg.to_radians(), r.pitch_deg.to_radians());
            let pose = preprocess::levelled_vehicle_pose(&vehicle_from_lidar, &levelled);
            pass(&pose, preprocess::GROUND_CLEARANCE_LEVELLED_M, warnings)
        }
        None => {
            warnings.append(&mut scratch);
            first
        }
    };
    if found.is_empty() {
        warnings.push(Warning::StepSkipped {
            sensor: sensor.name.clone(),
            step,
            reason: "no target-1 placement found".into(),
        });
        return Ok(None);
    }
    if found.len() < 2 {
        warnings.push(Warning::TooFewPlacements {
            sensor: sensor.name.clone(),
            step: step.clone(),
            found: found.len(),
            needed: 2,
        });
    }
    let Some(mut report) = solve_once(&found, Vec::new(), warnings) else {
        warnings.push(Warning::StepSkipped {
            sensor: sensor.name.clone(),
            step,
            reason: "eq. 9 has no real root for any placement".into(),
        });
        return Ok(None);
    };
    let observability = report.observability.clone();
    let bearings: Vec<f64> = report.placements.iter().map(|p| p.bearing_deg).collect();
    let spread = bearings.iter().copied().fold(f64::MIN, f64::max)
        - bearings.iter().copied().fold(f64::MAX, f64::min);
    if method != Method::Paper {
        // The model stands the triangles on the ground plane z = 0; the ground returns around the rig must lie on
        // the same plane. Selected with the target-only tilt, then again, tighter, with the joint one — only
        // where the beam is narrow enough for its echo to mark the ground under its centre ray (pencil beams;
        // a real 0.8° beam at 2–3° depression does not qualify, and step 1 then rests on target 1 alone).
        let scans: Vec<&LidarScan> = input
            .frames
            .iter()
            .filter_map(|f| f.scans.get(&sensor.name))
            .collect();
        let targets_only = TargetsOnly {
            roll_deg: report.roll_deg,
            pitch_deg: report.pitch_deg,
            lm: report.lm.clone(),
        };
        for tolerance in [
            preprocess::GROUND_SELECT_WIDE,
            preprocess::GROUND_SELECT_TIGHT,
        ] {
            let levelled =
                levelled_from_lidar(report.roll_deg.to_radians(), report.pitch_deg.to_radians());
            let ground = preprocess::select_ground(&scans, model, &levelled, t_z, tolerance);
            if ground.len() < preprocess::MIN_GROUND_POINTS {
                break;
            }
            if let Some(r) = solve_once(&found, ground, warnings) {
                report = r;
            }
        }
        report.observability = observability.clone();
        report.targets_only = Some(targets_only);
    }
    if !report.lm.converged {
        warnings.push(Warning::NotConverged {
            sensor: sensor.name.clone(),
            step: step.clone(),
            termination: report.lm.termination.to_string(),
        });
    }
    // Target 1 alone: flagged when its information is lopsided or its placements share one bearing.
    if observability.ratio > TILT_OBSERVABILITY_RATIO || spread < MIN_BEARING_SPREAD_DEG {
        let about = if spread < MIN_BEARING_SPREAD_DEG {
            bearings.iter().sum::<f64>() / bearings.len().max(1) as f64
        } else {
            observability.weak_axis_bearing_deg
        };
        warnings.push(Warning::TiltUnobservableAboutLineOfSight {
            sensor: sensor.name.clone(),
            about_bearing_deg: about,
            ratio: observability.ratio,
            bearing_spread_deg: spread,
        });
    }
    Ok(Some(report))
}

fn tilt_paper(
    sensor: &NominalSensor,
    found: &[Found],
    dims: &crate::rig::TriangleTarget,
    t_z: f64,
    warnings: &mut Vec<Warning>,
) -> Option<TiltReport> {
    let mut rows = Vec::new();
    let mut points = Vec::new();
    let mut z_star = Vec::new();
    for f in found {
        // The paper's layer, else the layer crossing the target with the most beams.
        let chord = f
            .obs
            .chords
            .iter()
            .find(|c| c.layer == PAPER_LAYER)
            .or_else(|| f.obs.chords.iter().max_by_key(|c| c.beams))?;
        let (pa, pb) = (v3(chord.p_a), v3(chord.p_b));
        // Eq. 9 reads the chord off the range difference |p_b| − |p_a|: only a chord close to the line of sight
        // (a shallow placement, fig. 10) has one. A steep placement (for exact and joint) is not eq. 9's.
        let sight_angle_deg = (pb - pa)
            .normalize_or_zero()
            .dot((pa + pb).normalize_or_zero())
            .abs()
            .min(1.0)
            .acos()
            .to_degrees();
        if sight_angle_deg > PAPER_MAX_CHORD_SIGHT_ANGLE_DEG {
            warnings.push(Warning::TargetNotFound {
                frame: f.frame,
                target_id: f.target_id,
                kind: TargetKind::Triangle,
                sensor: sensor.name.clone(),
                reason: format!(
                    "eq. 9 needs the chord within {}° of the line of sight; this one is at {sight_angle_deg:.0}° \
                     (a steep placement, for exact and joint)",
                    PAPER_MAX_CHORD_SIGHT_ANGLE_DEG
                ),
            });
            continue;
        }
        let Some(alpha) = eq9_alpha(pa.length(), pb.length(), dims.base_m, dims.height_m, t_z)
        else {
            warnings.push(Warning::TargetNotFound {
                frame: f.frame,
                target_id: f.target_id,
                kind: TargetKind::Triangle,
                sensor: sensor.name.clone(),
                reason: "eq. 9 has no real root for its range difference".into(),
            });
            continue;
        };
        let zs = -pa.length() * alpha.sin();
        points.push(pa);
        z_star.push(zs);
        rows.push(TiltPlacement {
            frame: f.frame,
            target_id: f.target_id,
            bearing_deg: pa.y.atan2(pa.x).to_degrees(),
            layers: vec![chord.layer],
            paper: Some(PaperPlacement {
                layer: chord.layer,
                p_a: chord.p_a,
                p_b: chord.p_b,
                alpha_deg: alpha.to_degrees(),
                z_star_a_m: zs,
                pair: solve_pair(pa, pb, dims, t_z),
            }),
            levelled_pose: None,
            residuals_m: Vec::new(),
            rejected_layers: Vec::new(),
        });
    }
    if points.is_empty() {
        return None;
    }
    let model = PaperTiltModel { points, z_star };
    // §3.1.2: L-M from roll = pitch = 0 and p* = p.
    let out = lm::solve(&model, model.initial(0.0, 0.0));
    for (i, row) in rows.iter_mut().enumerate() {
        row.residuals_m = out.residuals.rows(3 * i, 3).iter().copied().collect();
    }
    Some(TiltReport {
        sensor: sensor.name.clone(),
        roll_deg: out.x[0].to_degrees(),
        pitch_deg: out.x[1].to_degrees(),
        observability: tilt_observability(&out.jacobian),
        lm: out.summary,
        placements: rows,
        targets_only: None,
        ground_points: 0,
    })
}

#[allow(clippy::too_many_arguments)]
fn tilt_exact(
    sensor: &NominalSensor,
    range_sigma_m: f64,
    found: &[Found],
    dims: &crate::rig::TriangleTarget,
    t_z: f64,
    roll0: f64,
    pitch0: f64,
    ground: Vec<DVec3>,
) -> Option<TiltReport> {
    // keep[i][k]: chord k of placement i takes part.
    let mut keep: Vec<Vec<bool>> = found
        .iter()
        .map(|f| vec![true; f.obs.chords.len()])
        .collect();
    let plane_sigma = range_sigma_m.max(PLANE_SIGMA_FLOOR_M);
    let build = |keep: &[Vec<bool>], ground: Vec<DVec3>| ExactTiltModel {
        placements: found
            .iter()
            .zip(keep)
            .map(|(f, k)| {
                f.obs
                    .chords
                    .iter()
                    .zip(k)
                    .filter(|(_, &k)| k)
                    .map(|(c, _)| ExactChord {
                        edge_a: v3(c.edge_a),
                        edge_b: v3(c.edge_b),
                        along_weight: c
                            .edge_sigma_m
                            .map(|s| preprocess::chord_end_weight(plane_sigma, s)),
                        interior: c.interior.iter().map(|p| v3(*p)).collect(),
                    })
                    .collect()
            })
            .collect(),
        base_m: dims.base_m,
        height_m: dims.height_m,
        t_z,
        ground,
    };
    let mut model = build(&keep, ground.clone());
    let mut out = lm::solve(&model, model.initial(roll0, pitch0));
    // Reject chords whose ends disagree with the rest (robust σ from the median), refit, repeat.
    for _ in 0..CHORD_OUTLIER_ROUNDS {
        let mut along = Vec::new(); // (placement, chord, |residual|)
        let mut row = 0;
        for (i, k) in keep.iter().enumerate() {
            for (c, chord) in found[i].obs.chords.iter().enumerate() {
                if !k[c] {
                    continue;
                }
                // Rows per chord: edge_a (plane, along), edge_b (plane, along), interior planes.
                let (ra, rb) = (out.residuals[row + 1], out.residuals[row + 3]);
                // In units of the ends' own σ (the rows carry plane_sigma / σ_end).
                along.push((i, c, (0.5 * (ra * ra + rb * rb)).sqrt() / plane_sigma));
                row += 4 + chord.interior.len();
            }
        }
        let mags: Vec<f64> = along.iter().map(|a| a.2).collect();
        let sigma = (1.4826 * upper_median(mags).unwrap_or(0.0)).max(CHORD_OUTLIER_FLOOR);
        let mut changed = false;
        for &(i, c, r) in &along {
            // Every placement keeps at least one chord.
            if r > CHORD_OUTLIER_SIGMAS * sigma && keep[i].iter().filter(|&&k| k).count() > 1 {
                keep[i][c] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        model = build(&keep, ground.clone());
        // Same unknowns (every placement keeps a chord): start from the last solution.
        let x = out.x.clone();
        out = lm::solve(&model, x);
    }
    let ground_points = model.ground.len();
    let mut rows = Vec::new();
    let mut offset = 0;
    for (i, f) in found.iter().enumerate() {
        let used = f.obs.chords.iter().zip(&keep[i]).filter(|(_, &k)| k);
        let n: usize = used.clone().map(|(c, _)| 4 + c.interior.len()).sum();
        let part = out.residuals.rows(offset, n);
        offset += n;
        let pa = f.obs.chords.first().map_or(DVec3::X, |c| v3(c.edge_a));
        rows.push(TiltPlacement {
            frame: f.frame,
            target_id: f.target_id,
            bearing_deg: pa.y.atan2(pa.x).to_degrees(),
            layers: used.map(|(c, _)| c.layer).collect(),
            paper: None,
            levelled_pose: Some([
                out.x[2 + 3 * i],
                out.x[3 + 3 * i],
                out.x[4 + 3 * i].to_degrees(),
            ]),
            residuals_m: vec![(part.norm_squared() / n.max(1) as f64).sqrt()],
            rejected_layers: f
                .obs
                .chords
                .iter()
                .zip(&keep[i])
                .filter(|(_, &k)| !k)
                .map(|(c, _)| c.layer)
                .collect(),
        });
    }
    Some(TiltReport {
        sensor: sensor.name.clone(),
        roll_deg: out.x[0].to_degrees(),
        pitch_deg: out.x[1].to_degrees(),
        observability: tilt_observability(&out.jacobian),
        lm: out.summary,
        placements: rows,
        targets_only: None,
        ground_points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use levenberg_marquardt::differentiate_numerically;

    fn check_jacobian<M: Model>(model: &M, x: DVector<f64>, tol: f64) {
        let mut p = lm::Problem {
            model,
            x: x.clone(),
        };
        let numeric = differentiate_numerically(&mut p).unwrap();
        let analytic = model.jacobian(&x);
        let err = (&numeric - &analytic).abs().max();
        assert!(
            err < tol,
            "Jacobian mismatch {err}\nnumeric {numeric}\nanalytic {analytic}"
        );
    }

    #[test]
    fn paper_model_jacobian_matches_numerical() {
        let model = PaperTiltModel {
            points: vec![
                DVec3::new(5.5, -0.9, 0.08),
                DVec3::new(7.4, 2.7, 0.11),
                DVec3::new(6.0, 1.2, 0.09),
            ],
            z_star: vec![-0.1, -0.12, -0.11],
        };
        let mut x = model.initial(0.02, -0.03);
        x[3] += 0.1;
        check_jacobian(&model, x, 1e-6);
    }

    #[test]
    fn exact_model_jacobian_matches_numerical() {
        let chord = ExactChord {
            edge_a: DVec3::new(6.0, 1.0, 0.05),
            edge_b: DVec3::new(7.4, 1.4, 0.07),
            along_weight: [0.5, 2.0],
            interior: vec![DVec3::new(6.5, 1.15, 0.06), DVec3::new(7.0, 1.28, 0.065)],
        };
        let model = ExactTiltModel {
            placements: vec![vec![chord.clone()], vec![chord]],
            base_m: 2.0,
            height_m: 2.0,
            t_z: 0.5,
            ground: vec![DVec3::new(12.0, 3.0, -0.6), DVec3::new(15.0, -4.0, -0.8)],
        };
        let mut x = model.initial(0.013, 0.024);
        x[6] += 0.05;
        check_jacobian(&model, x, 1e-6);
    }

    #[test]
    fn eq9_inverts_the_chord_condition() {
        // Build ranges satisfying (h/w)(rb − ra)cos α − ((ra + rb)/2) sin α = h − t_z for α = 1.1°.
        let (w, h, tz) = (2.0, 2.0, 0.5);
        let alpha = 1.1f64.to_radians();
        let ra = 6.0;
        let rb = ((h - tz) + 0.5 * ra * alpha.sin() + (h / w) * ra * alpha.cos())
            / ((h / w) * alpha.cos() - 0.5 * alpha.sin());
        let got = eq9_alpha(ra, rb, w, h, tz).unwrap();
        assert!(
            (got - alpha).abs() < 1e-12,
            "{} vs {}",
            got.to_degrees(),
            alpha.to_degrees()
        );
    }
}
