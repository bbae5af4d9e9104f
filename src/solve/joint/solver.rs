//! Solving the joint problem: Levenberg–Marquardt on the sparse normal equations (or dense, through the
//! `levenberg-marquardt` crate) inside the Huber IRLS rounds.

use super::*;
use crate::solve::lm::Termination;

impl JointProblem {
    /// Levenberg–Marquardt on the normal equations (see the module docs).
    pub(super) fn solve_sparse(&self, x0: DVector<f64>) -> (DVector<f64>, LmSummary) {
        let mut x = x0;
        let (mut h, mut g, mut c) = self.normal_equations(&x);
        let mut lambda = 1e-4;
        let mut evaluations = 1;
        let mut termination = Termination::IterationLimit;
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
                    termination = Termination::CostChangeBelowTolerance;
                    converged = true;
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e16 {
                    termination = Termination::NoDescentStep;
                    converged = g.norm() < 1e-8 * (1.0 + c);
                    break;
                }
            }
        }
        let summary = self.summary(&x, termination, converged, evaluations);
        (x, summary)
    }

    pub(super) fn summary(
        &self,
        x: &DVector<f64>,
        termination: Termination,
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
    pub(super) fn solve_dense(&self, x0: DVector<f64>) -> (DVector<f64>, LmSummary) {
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
    pub(crate) fn solve_with(
        &self,
        x0: DVector<f64>,
        solver: LinearSolver,
    ) -> (DVector<f64>, LmSummary) {
        match solver {
            LinearSolver::Sparse => self.solve_sparse(x0),
            LinearSolver::Dense => self.solve_dense(x0),
        }
    }

    /// Re-estimate each evidence group's σ (1.4826·median|r|, floored) and set the Huber weights.
    pub(super) fn reweight(&mut self, x: &DVector<f64>) {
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
    let mut summary =
        summary.unwrap_or_else(|| problem.summary(&x, Termination::NoRounds, false, 0));
    // A prior the data contradict (a slipped tape) would still pull its quantity by σ_data²/σ_prior² of the
    // offset: name it, set it aside, and solve again so that the data decide it.
    let (mut h, model, mut covariance) = covariance_at(problem, &x);
    let test = problem.contradicted_priors(&x, &model);
    let released: Vec<usize> = test.contradictions.iter().filter_map(|c| c.entry).collect();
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
        (h, _, covariance) = covariance_at(problem, &x);
    }
    // A contradicted group's nominal values are evidently worse than the operator said (one tape, one
    // drawing): what rests on the rest of them (the gauge) gets their evidenced scale, not the stated one.
    let mut warnings = Vec::new();
    let widened = widen_contradicted_groups(problem, &test, &released);
    if !widened.is_empty() {
        (h, _, covariance) = covariance_at(problem, &x);
        warnings.extend(widened);
    }
    let n = problem.n;
    let sd_of = |i: usize| covariance[(i, i)].max(0.0).sqrt();
    let sigma = DVector::from_iterator(n, (0..n).map(sd_of));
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
        // A direction led by a pose's x, y or yaw is the gauge's (every such prior set aside or widened): the
        // gauge states its own 1σ, and a sensor the data do not tie to the others is caught by its relative pose.
        if problem.is_pose_gauge_direction(i) {
            continue;
        }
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
    warnings.extend(test.contradictions.into_iter().map(|c| match c.entry {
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

/// Widen the σ of every prior group `test` found contradicted by its Birge ratio
/// ([`super::covariance::PriorTest::widening`]), the priors `released` already set aside excepted; one
/// [`Warning::PriorsWidened`] per group. The estimate is left as it is: the priors' relative weights within a
/// group do not change, and the data, not the priors, decide everything but the gauge.
fn widen_contradicted_groups(
    problem: &mut JointProblem,
    test: &super::covariance::PriorTest,
    released: &[usize],
) -> Vec<Warning> {
    let mut out = Vec::new();
    for g in 0..problem.groups.len() {
        let Some((factor, k)) = test.widening(g) else {
            continue;
        };
        for (i, e) in problem.entries.iter_mut().enumerate() {
            if e.group != g || released.contains(&i) {
                continue;
            }
            if let Obs::Prior { sigma, .. } = &mut e.obs {
                if *sigma > EXACT_PRIOR_SIGMA {
                    *sigma *= factor;
                }
            }
        }
        let name = problem.groups[g].name.clone();
        out.push(Warning::PriorsWidened {
            group: name.clone(),
            factor,
            detail: format!(
                "the data contradict the {name}: their standardised residuals are {factor:.1}× the stated σ in RMS \
                 over {k} priors, so the stated σ are widened by {factor:.1} for the uncertainty of what rests on \
                 them alone (the gauge, where they carry it: the rig's mean x, y and heading) — re-measure the rig \
                 and correct the nominal"
            ),
        });
    }
    out
}
