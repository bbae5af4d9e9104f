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
use crate::geometry::{d_rot_x, d_rot_y, rot_x, rot_y};
use crate::rig::TriangleTarget;

/// Fig. 9(a) shows the paper working on "layer 4", our top layer (index 3).
pub const PAPER_LAYER: u32 = 3;
/// `--method paper` uses a target-1 placement only when its chord lies within this angle of the line of sight:
/// eq. 9 takes the range difference `|p_b| − |p_a|` for the chord (the `paper` preset's shallow placements are at
/// ≈ 15°; its steep ones, at 60°, are for exact and joint).
pub const PAPER_MAX_CHORD_SIGHT_ANGLE_DEG: f64 = 30.0;
/// Roll/pitch are unobservable about an axis when the marginal information's eigenvalues differ by more than
/// this factor in standard deviation (`sqrt(λmax/λmin)`).
pub const TILT_OBSERVABILITY_RATIO: f64 = 30.0;
/// Rays closer than this (cosine to the plane's normal) to running along a target's plane give no row.
pub const MIN_RAY_INCIDENCE: f64 = 0.02;
/// Target-1 placements whose bearings span less than this leave the rotation about that bearing unobservable.
pub const MIN_BEARING_SPREAD_DEG: f64 = 5.0;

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
pub struct ExactChord {
    pub edge_a: DVec3,
    pub edge_b: DVec3,
    /// Weights of the two ends' along-the-base rows relative to the in-plane rows: the range σ over the end's
    /// along-chord σ (an end pinned by a partly filled beam counts more than one only known to a gap).
    pub along_weight: [f64; 2],
    pub interior: Vec<DVec3>,
}

/// The exact target-1 model (see the module docs). Unknowns `[roll, pitch, (x0, y0, β)_i …]`.
pub struct ExactTiltModel {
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
pub fn solve_pair(p_a: DVec3, p_b: DVec3, dims: &TriangleTarget, t_z: f64) -> Option<PairSolve> {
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
