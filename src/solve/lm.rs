//! Levenberg–Marquardt on top of the `levenberg-marquardt` crate, for problems with a dynamic number of
//! parameters and residuals, plus the diagnostics every step reports: termination, cost, the Jacobian's
//! condition number and the observability of a chosen pair of parameters (a Schur complement).

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra::{storage::Owned, DMatrix, DVector, Dyn, Matrix2, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// A least-squares model: residuals `r(x)` and their analytic Jacobian `∂r/∂x`.
pub trait Model {
    fn residuals(&self, x: &DVector<f64>) -> DVector<f64>;
    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64>;
}

/// Adapter from a [`Model`] to the crate's [`LeastSquaresProblem`].
pub(crate) struct Problem<'a, M: Model> {
    pub model: &'a M,
    pub x: DVector<f64>,
}

impl<M: Model> LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_, M> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let r = self.model.residuals(&self.x);
        r.iter().all(|v| v.is_finite()).then_some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let j = self.model.jacobian(&self.x);
        j.iter().all(|v| v.is_finite()).then_some(j)
    }
}

/// Solver tolerances: tighter than the crate's defaults so sub-millidegree answers are reached.
const LM_TOLERANCE: f64 = 1e-14;
const LM_PATIENCE: usize = 200;

/// Why a Levenberg–Marquardt solve stopped. `calibration.json` holds its text ([`std::fmt::Display`]): the
/// `levenberg-marquardt` crate's `TerminationReason` as Rust debug-prints it (`"ResidualsZero"`,
/// `"Converged { ftol: true, xtol: false }"`), or the joint solver's own phrase.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Termination {
    /// The crate: the residuals are exactly zero.
    ResidualsZero,
    /// The crate: the residuals are (almost) orthogonal to the Jacobian's columns (its `gtol`).
    Orthogonal,
    /// The crate: the `ftol` or `xtol` criterion held.
    Converged { ftol: bool, xtol: bool },
    /// The crate: the evaluation budget ran out.
    LostPatience,
    /// The joint solver: the relative cost change fell below its tolerance.
    CostChangeBelowTolerance,
    /// The joint solver: no step lowers the cost at any damping.
    NoDescentStep,
    /// The joint solver: the iterations ran out.
    IterationLimit,
    /// The joint solver ran no robust round at all.
    NoRounds,
    /// Any other reason (the crate's failures with their message, or a text from a file), as printed.
    Other(String),
}

impl Termination {
    const COST_CHANGE: &'static str = "relative cost change below tolerance";
    const NO_DESCENT: &'static str = "no descent step";
    const ITERATION_LIMIT: &'static str = "iteration limit";
    const NO_ROUNDS: &'static str = "no rounds";

    /// The crate's reason.
    pub(crate) fn from_crate(t: &TerminationReason) -> Self {
        match t {
            TerminationReason::ResidualsZero => Self::ResidualsZero,
            TerminationReason::Orthogonal => Self::Orthogonal,
            TerminationReason::Converged { ftol, xtol } => Self::Converged {
                ftol: *ftol,
                xtol: *xtol,
            },
            TerminationReason::LostPatience => Self::LostPatience,
            other => Self::Other(format!("{other:?}")),
        }
    }

    /// The inverse of [`std::fmt::Display`].
    fn parse(text: &str) -> Self {
        let converged = [(false, false), (false, true), (true, false), (true, true)]
            .into_iter()
            .map(|(ftol, xtol)| Self::Converged { ftol, xtol })
            .find(|c| c.to_string() == text);
        match text {
            "ResidualsZero" => Self::ResidualsZero,
            "Orthogonal" => Self::Orthogonal,
            "LostPatience" => Self::LostPatience,
            Self::COST_CHANGE => Self::CostChangeBelowTolerance,
            Self::NO_DESCENT => Self::NoDescentStep,
            Self::ITERATION_LIMIT => Self::IterationLimit,
            Self::NO_ROUNDS => Self::NoRounds,
            _ => converged.unwrap_or_else(|| Self::Other(text.to_string())),
        }
    }
}

impl std::fmt::Display for Termination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::ResidualsZero => f.write_str("ResidualsZero"),
            Self::Orthogonal => f.write_str("Orthogonal"),
            Self::Converged { ftol, xtol } => {
                write!(f, "Converged {{ ftol: {ftol}, xtol: {xtol} }}")
            }
            Self::LostPatience => f.write_str("LostPatience"),
            Self::CostChangeBelowTolerance => f.write_str(Self::COST_CHANGE),
            Self::NoDescentStep => f.write_str(Self::NO_DESCENT),
            Self::IterationLimit => f.write_str(Self::ITERATION_LIMIT),
            Self::NoRounds => f.write_str(Self::NO_ROUNDS),
            Self::Other(text) => f.write_str(text),
        }
    }
}

impl Serialize for Termination {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Termination {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d).map(|text| Self::parse(&text))
    }
}

/// What one Levenberg–Marquardt solve reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LmSummary {
    /// Why the solve stopped (in the file: its text).
    pub termination: Termination,
    /// `TerminationReason::was_successful()`.
    pub converged: bool,
    pub evaluations: usize,
    /// `½‖r‖²` at the solution.
    pub cost: f64,
    pub rms_residual: f64,
    pub residual_count: usize,
    pub parameter_count: usize,
    /// Ratio of the largest to the smallest singular value of the Jacobian at the solution (raw units).
    pub condition_number: f64,
}

/// Result of [`solve`]: the parameters, the final residuals and the summary.
pub struct LmOutcome {
    pub x: DVector<f64>,
    pub residuals: DVector<f64>,
    pub jacobian: DMatrix<f64>,
    pub summary: LmSummary,
}

/// Minimise `½‖r(x)‖²` from `x0`.
pub fn solve<M: Model>(model: &M, x0: DVector<f64>) -> LmOutcome {
    let problem = Problem { model, x: x0 };
    let (problem, report) = LevenbergMarquardt::new()
        .with_ftol(LM_TOLERANCE)
        .with_xtol(LM_TOLERANCE)
        .with_gtol(LM_TOLERANCE)
        .with_patience(LM_PATIENCE)
        .minimize(problem);
    let x = problem.x;
    let residuals = model.residuals(&x);
    let jacobian = model.jacobian(&x);
    let m = residuals.len();
    let summary = LmSummary {
        termination: Termination::from_crate(&report.termination),
        converged: report.termination.was_successful(),
        evaluations: report.number_of_evaluations,
        cost: 0.5 * residuals.norm_squared(),
        rms_residual: if m > 0 {
            (residuals.norm_squared() / m as f64).sqrt()
        } else {
            0.0
        },
        residual_count: m,
        parameter_count: x.len(),
        condition_number: condition_number(&jacobian),
    };
    LmOutcome {
        x,
        residuals,
        jacobian,
        summary,
    }
}

/// `σ_max / σ_min` of a matrix (∞ when rank-deficient or when it has more columns than rows).
pub fn condition_number(j: &DMatrix<f64>) -> f64 {
    if j.nrows() < j.ncols() || j.ncols() == 0 {
        return f64::INFINITY;
    }
    let sv = j.clone().svd(false, false).singular_values;
    let max = sv.max();
    let min = sv.min();
    if min <= 0.0 || !min.is_finite() {
        f64::INFINITY
    } else {
        max / min
    }
}

/// Observability of parameters `(i, j)` (same units) once every other parameter is eliminated: the marginal
/// information matrix `A − B·C⁻¹·Bᵀ` of `JᵀJ`. Returns its eigenvalues (ascending) and eigenvectors
/// (columns, matching), or `None` when the rest of the problem is singular.
pub(crate) fn marginal_information(
    j: &DMatrix<f64>,
    i: usize,
    k: usize,
) -> Option<(Matrix2<f64>, [f64; 2], Matrix2<f64>)> {
    let n = j.ncols();
    let jtj = j.transpose() * j;
    let others: Vec<usize> = (0..n).filter(|&c| c != i && c != k).collect();
    let pick = [i, k];
    let mut a = Matrix2::zeros();
    for (r, &pr) in pick.iter().enumerate() {
        for (c, &pc) in pick.iter().enumerate() {
            a[(r, c)] = jtj[(pr, pc)];
        }
    }
    let info = if others.is_empty() {
        a
    } else {
        let no = others.len();
        let mut b = DMatrix::zeros(2, no);
        let mut cm = DMatrix::zeros(no, no);
        for (r, &pr) in pick.iter().enumerate() {
            for (c, &oc) in others.iter().enumerate() {
                b[(r, c)] = jtj[(pr, oc)];
            }
        }
        for (r, &or) in others.iter().enumerate() {
            for (c, &oc) in others.iter().enumerate() {
                cm[(r, c)] = jtj[(or, oc)];
            }
        }
        let cinv = cm.try_inverse()?;
        let s = &b * cinv * b.transpose();
        a - Matrix2::new(s[(0, 0)], s[(0, 1)], s[(1, 0)], s[(1, 1)])
    };
    let eig = SymmetricEigen::new(info);
    let (l0, l1) = (eig.eigenvalues[0], eig.eigenvalues[1]);
    let (v0, v1) = (
        eig.eigenvectors.column(0).into_owned(),
        eig.eigenvectors.column(1).into_owned(),
    );
    if l0 <= l1 {
        Some((info, [l0, l1], Matrix2::from_columns(&[v0, v1])))
    } else {
        Some((info, [l1, l0], Matrix2::from_columns(&[v1, v0])))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `r_i = a·exp(b·t_i) − y_i`.
    struct Exp {
        t: Vec<f64>,
        y: Vec<f64>,
    }

    impl Model for Exp {
        fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
            DVector::from_iterator(
                self.t.len(),
                self.t
                    .iter()
                    .zip(&self.y)
                    .map(|(t, y)| x[0] * (x[1] * t).exp() - y),
            )
        }
        fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
            let mut j = DMatrix::zeros(self.t.len(), 2);
            for (r, t) in self.t.iter().enumerate() {
                j[(r, 0)] = (x[1] * t).exp();
                j[(r, 1)] = x[0] * t * (x[1] * t).exp();
            }
            j
        }
    }

    #[test]
    fn fits_an_exponential_and_reports_convergence() {
        let t: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        let y = t.iter().map(|t| 2.0 * (-0.7 * t).exp()).collect();
        let m = Exp { t, y };
        let out = solve(&m, DVector::from_vec(vec![1.0, 0.0]));
        assert!(out.summary.converged, "{}", out.summary.termination);
        assert!((out.x[0] - 2.0).abs() < 1e-9 && (out.x[1] + 0.7).abs() < 1e-9);
        assert!(out.summary.rms_residual < 1e-10);
        assert!(out.summary.condition_number.is_finite() && out.summary.condition_number > 1.0);
    }

    #[test]
    fn condition_number_of_rank_deficient_matrix_is_infinite() {
        let j = DMatrix::from_row_slice(3, 2, &[1.0, 2.0, 2.0, 4.0, 3.0, 6.0]);
        assert!(condition_number(&j) > 1e12);
        let j = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 1.0]);
        assert!((condition_number(&j) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn marginal_information_finds_the_weak_direction() {
        // r = [p0 + p1 + p2, p0 + p1 - p2, 1e-3·(p0 − p1)]: p0 − p1 is weak.
        let j = DMatrix::from_row_slice(3, 3, &[1.0, 1.0, 1.0, 1.0, 1.0, -1.0, 1e-3, -1e-3, 0.0]);
        let (_, l, v) = marginal_information(&j, 0, 1).unwrap();
        assert!(l[0] < 1e-5 && l[1] > 1.0);
        assert!(
            (v[(0, 0)] + v[(1, 0)]).abs() < 1e-9,
            "weak direction is (1, −1)/√2: {v}"
        );
    }

    #[test]
    fn termination_text_round_trips_as_before() {
        let all = [
            Termination::from_crate(&TerminationReason::ResidualsZero),
            Termination::from_crate(&TerminationReason::Converged {
                ftol: true,
                xtol: false,
            }),
            Termination::from_crate(&TerminationReason::User("residuals")),
            Termination::CostChangeBelowTolerance,
            Termination::NoDescentStep,
            Termination::IterationLimit,
            Termination::NoRounds,
        ];
        let text: Vec<String> = all.iter().map(|t| t.to_string()).collect();
        assert_eq!(text[0], format!("{:?}", TerminationReason::ResidualsZero));
        assert_eq!(text[1], "Converged { ftol: true, xtol: false }");
        assert_eq!(text[2], "User(\"residuals\")");
        assert_eq!(text[3], "relative cost change below tolerance");
        for t in &all {
            let json = serde_json::to_string(t).unwrap();
            assert_eq!(json, format!("{:?}", t.to_string()));
            assert_eq!(&serde_json::from_str::<Termination>(&json).unwrap(), t);
        }
    }
}
