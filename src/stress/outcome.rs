//! Whether a sweep's breaks are loud: every row of a sweep classed by what its user would see.
//!
//! A calibration tool may fail; it must not fail quietly. A row (one grid value, seed and method) is
//!
//! * **refused** — the solve returned an error, or marked a sensor `"calibrated": false` (`rigcal solve` exits
//!   2 or 3): loud;
//! * **pass** — verified within every tolerance;
//! * **miss** — calibrated and outside a tolerance, but by less than [`BREAK_FACTOR`]× (an accuracy miss, not
//!   a break);
//! * **flagged** — broken as below, but the solve had said that the nominal stands in for a field it does not
//!   estimate (`from_nominal`, `rigcal solve` exits 4: `paper`'s and `exact`'s taped translations), so the
//!   break is that nominal's and its user was told what it rests on, or that a gauge-free 1σ is above the
//!   accuracy rigcal is verified to (`imprecise`), so its user was told the result is a coarse one: loud;
//! * **silent** — every sensor reported calibrated (exit 0) while a metric is beyond [`BREAK_FACTOR`]× its
//!   tolerance, a metric the same method met within that on the same seed at the sweep's first grid value.
//!   Metrics a method is already beyond at the first value (the paper's method keeps the taped
//!   translations) are not judged for it: the sweep did not break them, and the summary names them.

use std::collections::BTreeMap;

use super::report::{Metric, METRICS};
use super::results::{Row, Status};
use crate::solve::Method;
use crate::verify::Tolerances;

/// A metric beyond this many times its tolerance is broken, not missed.
pub const BREAK_FACTOR: f64 = 5.0;

/// What a row's user would see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Outcome {
    Pass,
    Miss,
    Refused,
    Flagged,
    Silent,
}

/// The warning a row counts when the solve took a field from the nominal ([`crate::solve::Warning::NominalStandsIn`]).
pub const NOMINAL_STANDS_IN: &str = "nominal_stands_in";
/// The warning a row counts when a gauge-free 1σ is above the precision goal ([`crate::solve::Warning::Imprecise`]).
pub const IMPRECISE: &str = "imprecise";

/// The metrics that can break (the absolute error against the stated σ is the gauge's and the σ's honesty,
/// judged elsewhere).
fn judged() -> impl Iterator<Item = &'static Metric> {
    METRICS.iter().filter(|m| !m.optional)
}

/// A row's value of `metric`, `None` where it was not measured.
fn value(row: &Row, metric: &Metric) -> Option<f64> {
    row.errors
        .get(metric.column)
        .copied()
        .filter(|v| v.is_finite() && *v < f64::MAX)
}

fn broken(row: &Row, metric: &Metric, t: &Tolerances) -> bool {
    value(row, metric).is_some_and(|v| v > BREAK_FACTOR * (metric.tolerance)(t))
}

/// Classes `row`; `base` is the same method and seed at the sweep's first grid value.
pub fn classify(row: &Row, base: Option<&Row>, t: &Tolerances) -> Outcome {
    if row.status == Status::SolveFailed || row.warnings.contains_key("not_calibrated") {
        return Outcome::Refused;
    }
    if row.status != Status::Ok {
        // The dataset could not be made or verify could not run: nothing the solve told its user.
        return Outcome::Miss;
    }
    let broke = judged().any(|m| broken(row, m, t) && !base.is_some_and(|b| broken(b, m, t)));
    if broke
        && (row.warnings.contains_key(NOMINAL_STANDS_IN) || row.warnings.contains_key(IMPRECISE))
    {
        Outcome::Flagged
    } else if broke {
        Outcome::Silent
    } else if row.passed {
        Outcome::Pass
    } else {
        Outcome::Miss
    }
}

/// Counts of each outcome for one method over a sweep, and the metrics broken at its first value.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Tally {
    pub counts: BTreeMap<Outcome, usize>,
    /// The grid values (indices) with a silent row.
    pub silent_at: Vec<usize>,
    /// Metrics beyond the break at the first grid value on some seed (not judged).
    pub broken_at_base: Vec<&'static str>,
}

impl Tally {
    pub fn count(&self, o: Outcome) -> usize {
        self.counts.get(&o).copied().unwrap_or(0)
    }
}

/// Tallies `method`'s rows of one sweep (`by_value`: grid index → rows).
pub fn tally(by_value: &BTreeMap<usize, Vec<&Row>>, method: Method, t: &Tolerances) -> Tally {
    let mine = |i: usize| -> Vec<&Row> {
        by_value
            .get(&i)
            .map(|rows| {
                rows.iter()
                    .copied()
                    .filter(|r| r.method == method)
                    .collect()
            })
            .unwrap_or_default()
    };
    let first = by_value.keys().next().copied();
    let base: Vec<&Row> = first.map(mine).unwrap_or_default();
    let mut out = Tally::default();
    for m in judged() {
        if base
            .iter()
            .any(|b| b.status == Status::Ok && broken(b, m, t))
        {
            out.broken_at_base.push(m.name);
        }
    }
    for &i in by_value.keys() {
        for row in mine(i) {
            let b = base.iter().copied().find(|b| b.seed == row.seed);
            let o = classify(row, b, t);
            *out.counts.entry(o).or_default() += 1;
            if o == Outcome::Silent && !out.silent_at.contains(&i) {
                out.silent_at.push(i);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stress::results;
    use crate::stress::Param;

    fn row(seed: u64, rel_rot: f64, passed: bool) -> Row {
        let mut r = Row::failed(
            Param::NominalYawErrorDeg,
            0.0,
            seed,
            Method::Joint,
            Status::Ok,
            String::new(),
        );
        r.status = Status::Ok;
        r.passed = passed;
        for m in judged() {
            r.errors.insert(m.column.to_string(), 0.0);
        }
        r.errors.insert(results::REL_ROT_MAX.into(), rel_rot);
        r
    }

    #[test]
    fn rows_are_classed_by_what_their_user_sees() {
        let t = Tolerances::default();
        let tol = t.relative_rotation_deg;
        let base = row(0, 0.5 * tol, true);
        assert_eq!(classify(&base, Some(&base), &t), Outcome::Pass);
        assert_eq!(
            classify(&row(0, 2.0 * tol, false), Some(&base), &t),
            Outcome::Miss
        );
        let far = row(0, 10.0 * tol, false);
        assert_eq!(classify(&far, Some(&base), &t), Outcome::Silent);
        // Broken at the first value already: the sweep did not break it.
        assert_eq!(classify(&far, Some(&far), &t), Outcome::Miss);
        // The same break where the solve said the nominal stands in for a translation: told, not silent.
        let mut told = far.clone();
        told.warnings.insert(NOMINAL_STANDS_IN.into(), 3);
        assert_eq!(classify(&told, Some(&base), &t), Outcome::Flagged);
        // A 1σ the solve said is above the precision goal: told, not silent.
        let mut coarse = far.clone();
        coarse.warnings.insert(IMPRECISE.into(), 2);
        assert_eq!(classify(&coarse, Some(&base), &t), Outcome::Flagged);
        let mut told_base = base.clone();
        told_base.warnings.insert(NOMINAL_STANDS_IN.into(), 3);
        assert_eq!(classify(&told_base, Some(&base), &t), Outcome::Pass);
        // Marked not calibrated: loud, however far off.
        let mut refused = far.clone();
        refused.warnings.insert("not_calibrated".into(), 1);
        assert_eq!(classify(&refused, Some(&base), &t), Outcome::Refused);
        let mut failed = row(0, 0.0, false);
        failed.status = Status::SolveFailed;
        assert_eq!(classify(&failed, Some(&base), &t), Outcome::Refused);
    }

    #[test]
    fn a_tally_names_the_silent_grid_values() {
        let t = Tolerances::default();
        let tol = t.relative_rotation_deg;
        let a = [row(0, 0.5 * tol, true), row(1, 0.5 * tol, true)];
        let b = [row(0, 0.5 * tol, true), row(1, 20.0 * tol, false)];
        let mut by_value: BTreeMap<usize, Vec<&Row>> = BTreeMap::new();
        by_value.insert(0, a.iter().collect());
        by_value.insert(1, b.iter().collect());
        let tally = tally(&by_value, Method::Joint, &t);
        assert_eq!(tally.count(Outcome::Pass), 3);
        assert_eq!(tally.count(Outcome::Silent), 1);
        assert_eq!(tally.silent_at, vec![1]);
        assert!(tally.broken_at_base.is_empty());
        // Another method's rows are not counted.
        assert_eq!(self::tally(&by_value, Method::Exact, &t), Tally::default());
    }
}
