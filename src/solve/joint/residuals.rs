//! The joint problem's residual model: one or two rows per observation with its sparse gradient, the
//! scaled rows, the cost and the normal equations.

use super::*;

/// A return `p` (lidar at `o`, seen along `ray = q − T`, `dq = ∂q/∂(roll, pitch, yaw)`) against a plane of
/// normal `n` through a point of placement `pj` (heading at `pj + 2`, `dn = ∂n/∂ψ`): its signed offset across
/// the plane (`across`, `∂across/∂ψ = d_across_dpsi`) as a range error along the ray ([`along_ray`]).
#[allow(clippy::too_many_arguments)]
pub(super) fn face_row(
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
pub(super) fn incidence(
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
pub(super) fn along_ray(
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

pub(super) fn v3(x: &DVector<f64>, o: usize) -> DVec3 {
    DVec3::new(x[o], x[o + 1], x[o + 2])
}

impl JointProblem {
    pub(super) fn entry_rows(e: &Entry) -> usize {
        match e.obs {
            Obs::Corner { .. } => 2,
            _ => 1,
        }
    }

    /// The camera's intrinsics at `x`: `fx, fy, cx, cy` and the distortion, estimated or (every term of σ 0,
    /// a lens calibrated beforehand) held at the rig description's.
    pub(super) fn intrinsics(&self, x: &DVector<f64>) -> Option<Intrinsics> {
        let c = self.camera.as_ref()?;
        let o = c.offset + 6;
        let mut k = [x[o], x[o + 1], x[o + 2], x[o + 3], 0.0, 0.0, 0.0, 0.0, 0.0];
        if c.distortion {
            k[4..9].copy_from_slice(&[x[o + 4], x[o + 5], x[o + 6], x[o + 7], x[o + 8]]);
        } else {
            k[4..9].copy_from_slice(&c.model.distortion);
        }
        Some(Intrinsics::from_array(k))
    }

    /// Raw (unscaled) rows of one observation: `f(value, gradient)`.
    // Long: one match arm per kind of observation, each its residual and analytic gradient side by side.
    pub(super) fn eval(
        &self,
        x: &DVector<f64>,
        obs: &Obs,
        f: &mut impl FnMut(f64, &[(usize, f64)]),
    ) {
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
    pub(super) fn visit(
        &self,
        x: &DVector<f64>,
        mut f: impl FnMut(usize, usize, f64, f64, &[(usize, f64)]),
    ) {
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
    pub(super) fn raw_residuals(&self, x: &DVector<f64>) -> Vec<(usize, f64)> {
        let mut out = Vec::with_capacity(self.rows);
        self.visit(x, |_, g, v, _, _| out.push((g, v)));
        out
    }

    /// `½‖r‖²` of the scaled rows.
    pub(super) fn cost(&self, x: &DVector<f64>) -> f64 {
        let mut c = 0.0;
        self.visit(x, |_, _, v, s, _| c += 0.5 * (v * s).powi(2));
        c
    }

    /// The clusters of evidence at `x`, for the cluster-robust covariance ([`ClusterScores`]). A cluster is
    /// everything one lidar saw of one placement (faces, V points, chord ends: they share its footprint and
    /// geometry), or every corner of one board view; a ground return is a cluster of its own; the prior rows
    /// enter with their expected information (a prior's σ is stated, not measured).
    pub(super) fn cluster_scores(&self, x: &DVector<f64>) -> ClusterScores {
        /// What a row's error is shared with.
        #[derive(Clone, Copy)]
        enum Cluster {
            /// (placement, lidar index or `usize::MAX` for the camera's corners).
            Of(usize, usize),
            Alone,
            Prior,
        }
        let clusters: Vec<Cluster> = self
            .entries
            .iter()
            .flat_map(|e| {
                let c = match e.obs {
                    Obs::Face {
                        lidar, placement, ..
                    }
                    | Obs::VPoint {
                        lidar, placement, ..
                    }
                    | Obs::Edge {
                        lidar, placement, ..
                    } => Cluster::Of(placement, lidar),
                    Obs::Corner { placement, .. } => Cluster::Of(placement, usize::MAX),
                    Obs::Ground { .. } => Cluster::Alone,
                    Obs::Prior { .. } | Obs::ApexLine { .. } => Cluster::Prior,
                };
                std::iter::repeat_n(c, Self::entry_rows(e))
            })
            .collect();
        let n = self.n;
        let mut out = ClusterScores {
            clusters: Vec::new(),
            singles: Vec::new(),
            prior: DMatrix::zeros(n, n),
        };
        let mut index: BTreeMap<(usize, usize), usize> = BTreeMap::new();
        // Every term is a scaled row's: `J_i = s·∂v`, `r_i = s·v`.
        let outer = |m: &mut DMatrix<f64>, grad: &[(usize, f64)], w: f64| {
            for &(i, di) in grad {
                for &(k, dk) in grad {
                    m[(i, k)] += di * dk * w;
                }
            }
        };
        self.visit(x, |row, _, v, s, grad| match clusters[row] {
            Cluster::Prior => outer(&mut out.prior, grad, s * s),
            Cluster::Alone => out
                .singles
                .push((grad.iter().map(|&(i, d)| (i, d * s)).collect(), v * s)),
            Cluster::Of(placement, sensor) => {
                let k = *index.entry((placement, sensor)).or_insert_with(|| {
                    out.clusters.push((DVector::zeros(n), DMatrix::zeros(n, n)));
                    out.clusters.len() - 1
                });
                let (g, h) = &mut out.clusters[k];
                for &(i, di) in grad {
                    g[i] += di * s * s * v;
                }
                outer(h, grad, s * s);
            }
        });
        out
    }

    /// `JᵀJ`, `Jᵀr` and `½‖r‖²` of the scaled rows, accumulated sparsely.
    pub(super) fn normal_equations(&self, x: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>, f64) {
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
