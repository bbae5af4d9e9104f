//! After the solve: the covariance, what each parameter is, contradicted priors, parameters resting on their
//! priors, the relative poses and the gauge with their 1σ, and the observability warnings.

use super::residuals::v3;
use super::*;

/// What one parameter is, for reports and warnings.
pub(super) struct ParamInfo {
    pub(super) sensor: String,
    pub(super) parameter: &'static str,
    /// Multiply the internal value (and σ) by this for the reported unit.
    pub(super) to_unit: f64,
    pub(super) unit: &'static str,
    pub(super) threshold: Option<f64>,
}

impl JointProblem {
    pub(super) fn param_info(&self, i: usize, x: &DVector<f64>) -> ParamInfo {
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

    pub(super) fn hint(&self, info: &ParamInfo, bearings: &BTreeMap<String, Vec<f64>>) -> String {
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

/// The covariance at `x`, two ways: `(JᵀWJ, model, reported)`.
///
/// * `model = s²·(JᵀWJ)⁻¹`, `s² = max(1, SSR/dof)`. The groups' σ are re-estimated from their residuals
///   (floored), so `(JᵀWJ)⁻¹` is the covariance if every row's error is independent; the variance factor only
///   ever inflates it (residuals above the model's σ), never shrinks it: on noise-free data s² ≪ 1 would shrink
///   the σ of what the priors alone fix (the gauge) below the operator's σ. The prior test
///   ([`JointProblem::contradicted_priors`]) uses this one: its `σ² − C` is the variance of a prior's residual
///   under that model.
/// * `reported`: never below `model`, and the cluster-robust (sandwich) estimate `H⁻¹ M H⁻¹` where that is
///   larger ([`JointProblem::cluster_scores`], `M` from [`cr2_meat`]). Errors shared by the returns of one
///   lidar on one placement (its footprint on the target's edges) or the corners of one board view do not
///   average out as independent rows would; the clusters' scores show them. Both bounds at once: with
///   `H = L Lᵀ` and `T = L⁻¹ M L⁻ᵀ = V Λ Vᵀ`, `reported = L⁻ᵀ V max(Λ, s²) Vᵀ L⁻¹` — every direction's variance
///   is the larger of the two estimates' (in that basis), so every derived quantity's 1σ (the relative poses,
///   the gauge) is at least the model's.
pub(super) fn covariance_at(
    problem: &JointProblem,
    x: &DVector<f64>,
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let (h, _, cost) = problem.normal_equations(x);
    let dof = problem.rows.saturating_sub(problem.n).max(1);
    let s2 = (2.0 * cost / dof as f64).max(1.0);
    let n = problem.n;
    let Some(chol) = h.clone().cholesky() else {
        let inv = h
            .clone()
            .pseudo_inverse(1e-300)
            .unwrap_or_else(|_| DMatrix::from_element(n, n, f64::INFINITY));
        let model = inv * s2;
        return (h, model.clone(), model);
    };
    let model = chol.inverse() * s2;
    let reported = cr2_meat(&chol, &problem.cluster_scores(x))
        .and_then(|meat| robust_covariance(&chol, &meat, s2));
    match reported {
        Some(reported) => (h, model, reported),
        None => (h, model.clone(), model),
    }
}

/// The evidence at a solution, cluster by cluster ([`JointProblem::cluster_scores`]), scaled rows throughout
/// (`J_i`, `r_i`).
pub(super) struct ClusterScores {
    /// Per cluster of rows that share their error: its score `g_c = Σ J_iᵀ r_i` and information
    /// `H_c = Σ J_iᵀ J_i`.
    pub(super) clusters: Vec<(DVector<f64>, DMatrix<f64>)>,
    /// Rows whose error is their own: `J_i` (sparse) and `r_i`.
    pub(super) singles: Vec<(Vec<(usize, f64)>, f64)>,
    /// `P = Σ J_pᵀ J_p` over the prior rows: their stated information.
    pub(super) prior: DMatrix<f64>,
}

/// Leverage above this is a direction one cluster alone determines: its residual there is zero by
/// construction, so it carries no evidence of the cluster's error (the model's floor covers it).
const FULL_LEVERAGE: f64 = 1.0 - 1e-9;

/// The cluster-robust "meat" `M = P + Σ_c g̃_c g̃_cᵀ` with each cluster's score corrected for its leverage
/// (Bell & McCaffrey's CR2; Pustejovsky & Tipton 2018).
///
/// A cluster's residuals are smaller than its errors by the part of them the fit absorbs: with `r = (I − P)e`,
/// `E[r_c r_cᵀ] = (I − H_cc) Σ_c (I − H_cc)` for independent errors, `H_cc = J_c H⁻¹ J_cᵀ` its block of the hat
/// matrix. The plain sandwich (`g_c = J_cᵀ r_c`) therefore underestimates most where few clusters carry a
/// parameter (lidar ↔ lidar: only the placements both lidars see). CR2 uses
/// `g̃_c = J_cᵀ (I − H_cc)^{-1/2} r_c`, unbiased when the errors are independent of the model's size. It needs no
/// row-space matrix: in the basis `H = L Lᵀ`, `L⁻¹ H_c L⁻ᵀ = U diag(a) Uᵀ` holds `H_cc`'s non-zero eigenvalues `a`,
/// and `g̃_c = L U diag((1 − a)^{-1/2}) Uᵀ L⁻¹ g_c`. A lone row's is `g_i / √(1 − J_i H⁻¹ J_iᵀ)`.
pub(super) fn cr2_meat(
    chol: &nalgebra::Cholesky<f64, nalgebra::Dyn>,
    scores: &ClusterScores,
) -> Option<DMatrix<f64>> {
    let l = chol.l();
    let n = l.nrows();
    let mut meat = scores.prior.clone();
    for (g, h) in &scores.clusters {
        let a = l.solve_lower_triangular(h)?;
        let a = l.solve_lower_triangular(&a.transpose())?;
        let eig = ((&a + a.transpose()) * 0.5).symmetric_eigen();
        let mut c = eig.eigenvectors.tr_mul(&l.solve_lower_triangular(g)?);
        for (ck, &ak) in c.iter_mut().zip(eig.eigenvalues.iter()) {
            *ck = if ak < FULL_LEVERAGE {
                *ck / (1.0 - ak.max(0.0)).sqrt()
            } else {
                0.0
            };
        }
        let adjusted = &l * (&eig.eigenvectors * c);
        meat.ger(1.0, &adjusted, &adjusted, 1.0);
    }
    for (grad, r) in &scores.singles {
        let mut j = DVector::zeros(n);
        for &(i, d) in grad {
            j[i] += d;
        }
        let leverage = l.solve_lower_triangular(&j)?.norm_squared();
        if leverage < FULL_LEVERAGE {
            meat.ger(r * r / (1.0 - leverage), &j, &j, 1.0);
        }
    }
    meat.iter().all(|v| v.is_finite()).then_some(meat)
}

/// `L⁻ᵀ V max(Λ, s²) Vᵀ L⁻¹` for `H = L Lᵀ` (`chol`) and `L⁻¹ M L⁻ᵀ = V Λ Vᵀ`: the sandwich `H⁻¹ M H⁻¹`, with
/// every eigen-direction's variance raised to at least the model's `s²·H⁻¹`. None when not finite.
pub(super) fn robust_covariance(
    chol: &nalgebra::Cholesky<f64, nalgebra::Dyn>,
    meat: &DMatrix<f64>,
    s2: f64,
) -> Option<DMatrix<f64>> {
    let l = chol.l();
    let a = l.solve_lower_triangular(meat)?;
    let t = l.solve_lower_triangular(&a.transpose())?;
    let eig = ((&t + t.transpose()) * 0.5).symmetric_eigen();
    let lambda = eig.eigenvalues.map(|v| v.max(s2));
    let core = &eig.eigenvectors * DMatrix::from_diagonal(&lambda) * eig.eigenvectors.transpose();
    // L⁻ᵀ core L⁻¹ = L⁻ᵀ (L⁻ᵀ core)ᵀ, core symmetric.
    let b = l.tr_solve_lower_triangular(&core)?;
    let c = l.tr_solve_lower_triangular(&b.transpose())?;
    let c = (&c + c.transpose()) * 0.5;
    c.iter().all(|v| v.is_finite()).then_some(c)
}

/// One contradiction [`JointProblem::contradicted_priors`] found: a single prior (`entry`, its standardised
/// residual) or a prior group's χ² (`entry` None).
pub(super) struct Contradiction {
    pub(super) entry: Option<usize>,
    /// The prior group it belongs to (or is).
    pub(super) group: usize,
    pub(super) normalised: f64,
    pub(super) warning: Warning,
}

/// What [`JointProblem::contradicted_priors`] found: the contradictions, and every tested prior group's Σz²
/// over its tested priors (the contradicted ones included), by group index.
pub(super) struct PriorTest {
    pub(super) contradictions: Vec<Contradiction>,
    pub(super) groups: BTreeMap<usize, (f64, usize)>,
}

impl PriorTest {
    /// Whether group `g` holds a contradiction: a prior of it named alone, or its χ².
    pub(super) fn contradicts_group(&self, g: usize) -> bool {
        self.contradictions.iter().any(|c| c.group == g)
    }

    /// The factor the data put on group `g`'s stated σ, `√(Σz²/k)` over all of its tested priors (a Birge
    /// ratio), when the group is contradicted and the factor is over 1; else `None`.
    pub(super) fn widening(&self, g: usize) -> Option<(f64, usize)> {
        let &(chi2, k) = self.groups.get(&g)?;
        let factor = (chi2 / k.max(1) as f64).sqrt();
        (k > 0 && factor > 1.0 && self.contradicts_group(g)).then_some((factor, k))
    }
}

/// The upper 0.3 % point of the χ² distribution with `k` degrees of freedom (Wilson–Hilferty).
pub fn chi2_upper(k: usize) -> f64 {
    let k = k.max(1) as f64;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + PRIOR_TAIL_Z * a.sqrt()).powi(3)
}

impl JointProblem {
    /// The priors the data contradict ([`Warning::NominalContradicted`]): a prior whose standardised residual
    /// `z = (x̂ − nominal)/√(σ² − C_ii)` exceeds [`PRIOR_CONTRADICTED_SIGMAS`] (tested only where the data carry
    /// at least half of the information: `C_ii < σ²/2`), and a prior group whose Σz² over the rest fails the χ²
    /// test at 0.3 %.
    pub(super) fn contradicted_priors(&self, x: &DVector<f64>, cov: &DMatrix<f64>) -> PriorTest {
        let mut out = Vec::new();
        // Σz² and count per group: of the priors not named alone (the χ² test), and of all tested.
        let mut rest: BTreeMap<usize, (f64, usize)> = BTreeMap::new();
        let mut all: BTreeMap<usize, (f64, usize)> = BTreeMap::new();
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
            let left = sigma * sigma - c;
            if c.is_nan() || c >= 0.5 * sigma * sigma || left <= 0.0 {
                continue;
            }
            let z = (x[index] - value) / left.sqrt();
            let a = all.entry(e.group).or_insert((0.0, 0));
            a.0 += z * z;
            a.1 += 1;
            if z.abs() > PRIOR_CONTRADICTED_SIGMAS {
                // Named on its own (and left out of its group's χ², which tests the rest).
                out.push(Contradiction {
                    entry: Some(entry),
                    group: e.group,
                    normalised: z,
                    warning: self.prior_warning(x, index, value, sigma, z),
                });
            } else {
                let g = rest.entry(e.group).or_insert((0.0, 0));
                g.0 += z * z;
                g.1 += 1;
            }
        }
        for (g, (chi2, k)) in rest {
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
                    group: g,
                    normalised: (chi2 / k as f64).sqrt(),
                    warning,
                });
            }
        }
        PriorTest {
            contradictions: out,
            groups: all,
        }
    }

    /// Every sensor's height, roll, pitch and yaw whose 1σ after the solve (`sigma`, internal units) is over
    /// [`RESTS_ON_PRIOR_FRACTION`] of its prior's: the data hardly moved it from the nominal. (A pose's x and y
    /// rest on the taped nominal by design: the gauge.) A quantity the rig description states with σ 0 is held
    /// ([`EXACT_PRIOR_SIGMA`]): it is the operator's, stated as known, not a nominal the data failed to move.
    pub(crate) fn resting_on_priors(
        &self,
        x: &DVector<f64>,
        sigma: &DVector<f64>,
    ) -> Vec<RestingOnPrior> {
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
            // z, roll, pitch, yaw of a sensor pose, not held.
            if prior <= EXACT_PRIOR_SIGMA || !poses.iter().any(|&o| (o + 2..o + 6).contains(&index))
            {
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
    pub(super) fn prior_warning(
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
    pub(super) fn released_prior_warning(&self, entry: usize, x: &DVector<f64>, z: f64) -> Warning {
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
    pub(super) fn is_pose_gauge_direction(&self, i: usize) -> bool {
        self.lidars
            .iter()
            .map(|l| l.offset)
            .chain(self.camera.iter().map(|c| c.offset))
            .any(|o| [o, o + 1, o + 5].contains(&i))
    }

    /// Bearing (lidar frame, degrees) of every triangle placement each lidar has edges on.
    pub(super) fn triangle_bearings(&self, x: &DVector<f64>) -> BTreeMap<String, Vec<f64>> {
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

    pub(super) fn residual_groups(&self, x: &DVector<f64>) -> Vec<ResidualGroup> {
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
pub(super) fn pose_at(x: &[f64]) -> RigidTransform {
    RigidTransform::from_rpy(DVec3::new(x[0], x[1], x[2]), x[3], x[4], x[5])
}

/// `f(x)` of a function of some parameters `idx`, and its 1σ per output through `cov` (central differences).
pub(super) fn propagate<const M: usize>(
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
pub(super) fn relative_poses(
    posed: &[(String, usize)],
    x: &DVector<f64>,
    cov: &DMatrix<f64>,
) -> Vec<crate::solve::RelativePose> {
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
            out.push(crate::solve::RelativePose {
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

/// Every axis of a relative pose: `(axis, 1σ, unit, unobservable threshold, precision goal)` in the pose's units
/// (metres, degrees).
fn relative_axes(
    r: &crate::solve::RelativePose,
    goal: PrecisionGoal,
) -> impl Iterator<Item = (&'static str, f64, &'static str, f64, f64)> + '_ {
    const AXES: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
    AXES.iter().enumerate().map(move |(k, &axis)| {
        if k < 3 {
            let sigma = r.translation_sigma_m[k];
            (
                axis,
                sigma,
                "m",
                WARN_TRANSLATION_SIGMA_M,
                goal.translation_m,
            )
        } else {
            let sigma = r.rotation_sigma_deg[k - 3];
            (axis, sigma, "°", WARN_ROTATION_SIGMA_DEG, goal.rotation_deg)
        }
    })
}

/// The axes of a relative pose whose 1σ is above [`WARN_TRANSLATION_SIGMA_M`] or [`WARN_ROTATION_SIGMA_DEG`]:
/// `(axis, 1σ, unit)` in the pose's units (metres, degrees). The data do not tie the two sensors together there
/// (no target both see well enough).
pub(super) fn relative_weak_axes(
    r: &crate::solve::RelativePose,
) -> Vec<(&'static str, f64, &'static str)> {
    relative_axes(r, PRECISION_GOAL)
        .filter(|&(_, sigma, _, weak, _)| sigma > weak || sigma.is_nan())
        .map(|(axis, sigma, unit, _, _)| (axis, sigma, unit))
        .collect()
}

/// An [`Warning::Unobservable`] for every weak axis ([`relative_weak_axes`]) of every relative pose.
pub(super) fn relative_unobservable(relative: &[crate::solve::RelativePose]) -> Vec<Warning> {
    let mut out = Vec::new();
    for r in relative {
        for (axis, sigma, unit) in relative_weak_axes(r) {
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
    out
}

/// A [`Warning::Imprecise`] for every gauge-free 1σ above `goal` but not above the `unobservable` thresholds:
/// each axis of every relative pose, and every sensor's height.
pub(super) fn imprecise(
    relative: &[crate::solve::RelativePose],
    sensors: &[crate::solve::SensorCalibration],
    goal: PrecisionGoal,
) -> Vec<Warning> {
    let mut out = Vec::new();
    for r in relative {
        for (axis, sigma, unit, weak, goal) in relative_axes(r, goal) {
            if sigma > goal && sigma <= weak {
                let shown = match unit {
                    "°" => format!("{sigma:.4}°"),
                    _ => format!("{sigma:.4} {unit}"),
                };
                out.push(Warning::Imprecise {
                    sensor: format!("{} → {}", r.parent, r.child),
                    parameter: format!("relative {axis}"),
                    sigma,
                    goal,
                    unit: unit.into(),
                    hint: format!(
                        "{} relative to {} is known to 1σ {shown} only: more placements both see, more \
                         scans per frame or a finer range resolution narrow it",
                        r.child, r.parent
                    ),
                });
            }
        }
    }
    for s in sensors {
        let Some(sigma) = s.uncertainty.as_ref().map(|u| u.translation_m[2]) else {
            continue;
        };
        if sigma > goal.translation_m && sigma <= WARN_TRANSLATION_SIGMA_M {
            out.push(Warning::Imprecise {
                sensor: s.name.clone(),
                parameter: "height".into(),
                sigma,
                goal: goal.translation_m,
                unit: "m".into(),
                hint: format!(
                    "the height of {} is known to 1σ {sigma:.4} m only: near and far target-1 placements \
                     (chords at 3.5 m and at 5–9 m) part it from the pitch",
                    s.name
                ),
            });
        }
    }
    out
}

/// The gauge ([`crate::solve::Gauge`]): mean position and mean yaw of the posed sensors, with their 1σ.
pub(super) fn gauge(
    posed: &[(String, usize)],
    x: &DVector<f64>,
    cov: &DMatrix<f64>,
    opts: &JointOptions,
) -> Option<crate::solve::Gauge> {
    if posed.is_empty() {
        return None;
    }
    let idx: Vec<usize> = posed.iter().flat_map(|(_, o)| *o..o + 6).collect();
    let (y, s) = propagate(x, &idx, cov, |v| {
        let poses: Vec<RigidTransform> = v.chunks(6).map(pose_at).collect();
        crate::solve::gauge_of(&poses).map_or([0.0; 3], |(xy, yaw)| [xy[0], xy[1], yaw])
    });
    Some(crate::solve::Gauge {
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
