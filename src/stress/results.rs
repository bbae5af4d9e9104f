//! One row per (grid point, seed, method): what verify measured, whether the solve converged, its warnings;
//! and `results.csv`, the rows of a run in a fixed order.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::params::Param;
use crate::scenario::{Scenario, SensorKind};
use crate::solve::{Calibration, Method, Warning};
use crate::verify::VerifyReport;

/// How far a point got.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Solved and verified.
    Ok,
    /// The dataset could not be generated (the message says why).
    GenerateFailed,
    /// The solver returned an error (not a warning).
    SolveFailed,
    /// Verify could not run.
    VerifyFailed,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::GenerateFailed => "generate_failed",
            Status::SolveFailed => "solve_failed",
            Status::VerifyFailed => "verify_failed",
        }
    }
}

/// The method's name as in `calibration.json` (`paper`, `exact`, …).
pub fn method_name(m: Method) -> String {
    m.name().to_string()
}

/// One result row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub param: Param,
    pub value: f64,
    pub seed: u64,
    pub method: Method,
    pub status: Status,
    /// Every Levenberg–Marquardt solve reported success and no `not_converged` warning was raised.
    pub converged: bool,
    /// Verify found no violation of the tolerances.
    pub passed: bool,
    pub violations: usize,
    /// Warning name → count.
    pub warnings: BTreeMap<String, usize>,
    /// Error column → value (columns of [`columns`]; absent = not measured).
    pub errors: BTreeMap<String, f64>,
    pub message: String,
}

/// Worst relative rotation over every sensor pair (total angle of `parent_from_child`, estimated vs true),
/// degrees (plot and summary metric).
pub const REL_ROT_MAX: &str = "rel_rot_err_max_deg";
/// Worst relative translation over every sensor pair (vector norm), metres.
pub const REL_TRANS_MAX: &str = "rel_trans_err_max_m";
/// Worst |height (z) error| over the sensors, metres.
pub const HEIGHT_MAX: &str = "height_err_max_m";
/// Worst RMS over the lidars of their target returns in the camera image, estimated vs true calibration, px.
pub const OVERLAY_MAX: &str = "overlay_rms_max_px";
/// RMS reprojection of the ground-truth corners with the gauge removed, estimated vs true camera, pixels.
pub const REPROJECTION_RMS: &str = "reprojection_rms_px";
/// |focal error| of the camera, percent.
pub const FOCAL_ABS: &str = "focal_err_abs_pct";
/// Worst |absolute error / stated σ| over every sensor's `[x, y, z, roll, pitch, yaw]` and the gauge's
/// `[x, y, heading]` (only for methods that state σ).
pub const ABS_SIGMA_MAX: &str = "abs_sigma_max";

/// The rig-wide metrics [`Row::derive_metrics`] recomputes from the per-pair and per-sensor columns.
pub const DERIVED: &[&str] = &[
    REL_ROT_MAX,
    REL_TRANS_MAX,
    HEIGHT_MAX,
    OVERLAY_MAX,
    FOCAL_ABS,
    ABS_SIGMA_MAX,
];

/// Metrics of earlier versions, dropped from rows read back.
const RETIRED: &[&str] = &[
    "lidar_rot_err_max_deg",
    "lidar_tilt_err_max_deg",
    "lidar_yaw_err_max_deg",
    "camera_rot_err_max_deg",
];

/// A value the JSON point files can hold: a non-finite one (a σ of 0, an error that did not come out) is
/// stored as `f64::MAX`, which counts as outside every tolerance.
fn storable(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        f64::MAX
    }
}

/// The name of the pair `a`, `b` in column names (`lidar_left~camera`).
fn pair_name(a: &str, b: &str) -> String {
    format!("{a}~{b}")
}

/// Every sensor pair `(i, j)`, `i < j`, of the rig in scenario order (as `verify` lists them).
fn pairs(scenario: &Scenario) -> Vec<(&str, &str)> {
    let names: Vec<&str> = scenario.sensors.iter().map(|s| s.name.as_str()).collect();
    let mut out = Vec::new();
    for (i, a) in names.iter().enumerate() {
        for b in &names[i + 1..] {
            out.push((*a, *b));
        }
    }
    out
}

/// The error columns for `scenario`'s rig, in CSV order.
fn error_columns(scenario: &Scenario) -> Vec<String> {
    let mut c = Vec::new();
    // Absolute, per sensor (gauge included).
    for s in &scenario.sensors {
        for what in [
            "roll_err_deg",
            "pitch_err_deg",
            "yaw_err_deg",
            "rot_err_total_deg",
            "translation_err_m",
            "x_err_m",
            "y_err_m",
            "height_err_m",
            "abs_sigma_max",
        ] {
            c.push(format!("{}_{what}", s.name));
        }
        if s.kind == SensorKind::Camera {
            c.push(format!("{}_focal_err_pct", s.name));
        }
    }
    // Relative, per pair.
    for (a, b) in pairs(scenario) {
        for what in ["rel_rot_err_deg", "rel_trans_err_m"] {
            c.push(format!("{}_{what}", pair_name(a, b)));
        }
    }
    for name in [
        "gauge_x_err_m",
        "gauge_y_err_m",
        "gauge_heading_err_deg",
        "gauge_abs_sigma_max",
    ] {
        c.push(name.to_string());
    }
    for name in [
        REL_ROT_MAX,
        REL_TRANS_MAX,
        HEIGHT_MAX,
        OVERLAY_MAX,
        REPROJECTION_RMS,
        FOCAL_ABS,
        ABS_SIGMA_MAX,
        "reprojection_max_px",
        "reprojection_absolute_rms_px",
        "boards_labelled",
        "boards_detected",
        "detector_rms_px",
    ] {
        c.push(name.to_string());
    }
    let lidars: Vec<&str> = scenario.lidars().map(|(s, _)| s.name.as_str()).collect();
    for l in &lidars {
        c.push(format!("{l}_on_camera_rms_px"));
    }
    for a in &lidars {
        for b in lidars.iter().filter(|b| *b != a) {
            c.push(format!("{a}_in_{b}_rms_m"));
        }
    }
    c
}

/// Leading and trailing columns around the error columns.
const HEAD: &[&str] = &[
    "param",
    "value",
    "seed",
    "method",
    "status",
    "converged",
    "passed",
    "violations",
    "warnings_count",
    "warnings",
];
const TAIL: &[&str] = &["message"];

/// Every CSV column.
pub fn columns(scenario: &Scenario) -> Vec<String> {
    HEAD.iter()
        .map(|s| s.to_string())
        .chain(error_columns(scenario))
        .chain(TAIL.iter().map(|s| s.to_string()))
        .collect()
}

/// The warning's name (its serde tag).
fn warning_name(w: &Warning) -> String {
    serde_json::to_value(w)
        .ok()
        .and_then(|v| {
            v.get("warning")
                .and_then(|n| n.as_str().map(str::to_string))
        })
        .unwrap_or_else(|| "unknown".into())
}

fn converged(cal: &Calibration) -> bool {
    cal.lidar_tilt.iter().all(|t| t.lm.converged)
        && cal.camera.as_ref().is_none_or(|c| c.lm.converged)
        && cal
            .joint
            .as_ref()
            .and_then(|j| j.lm.as_ref())
            .is_none_or(|l| l.converged)
        && !cal
            .warnings
            .iter()
            .any(|w| matches!(w, Warning::NotConverged { .. }))
}

impl Row {
    /// A row for a point that did not get through (no errors measured).
    pub fn failed(
        param: Param,
        value: f64,
        seed: u64,
        method: Method,
        status: Status,
        message: String,
    ) -> Self {
        Self {
            param,
            value,
            seed,
            method,
            status,
            converged: false,
            passed: false,
            violations: 0,
            warnings: BTreeMap::new(),
            errors: BTreeMap::new(),
            message,
        }
    }

    /// The row of a solved and verified point.
    pub fn measured(
        (param, value, seed): (Param, f64, u64),
        cal: &Calibration,
        report: &VerifyReport,
    ) -> Self {
        let mut warnings = BTreeMap::new();
        for w in &cal.warnings {
            *warnings.entry(warning_name(w)).or_insert(0) += 1;
        }
        // A sensor the solve could not determine: loud, and measured nowhere.
        let uncalibrated = cal.uncalibrated().count();
        if uncalibrated > 0 {
            warnings.insert("not_calibrated".into(), uncalibrated);
        }
        let mut errors = BTreeMap::new();
        let mut put = |key: String, v: f64| {
            errors.insert(key, storable(v));
        };
        for s in &report.sensors {
            for (axis, e) in ["roll", "pitch", "yaw"].iter().zip(s.rotation_error_deg) {
                put(format!("{}_{axis}_err_deg", s.name), e);
            }
            put(
                format!("{}_rot_err_total_deg", s.name),
                s.rotation_error_total_deg,
            );
            put(
                format!("{}_translation_err_m", s.name),
                s.translation_error_m,
            );
            for (axis, e) in ["x", "y", "height"].iter().zip(s.translation_error_xyz_m) {
                put(format!("{}_{axis}_err_m", s.name), e);
            }
            if let Some(worst) = s.worst_judged_sigma() {
                put(format!("{}_abs_sigma_max", s.name), worst);
            }
            if let Some(f) = s.focal_error_pct {
                put(format!("{}_focal_err_pct", s.name), f);
            }
        }
        for p in &report.pairs {
            let name = pair_name(&p.parent, &p.child);
            put(
                format!("{name}_rel_rot_err_deg"),
                p.rotation_error_total_deg,
            );
            put(
                format!("{name}_rel_trans_err_m"),
                p.translation_error_norm_m,
            );
        }
        if let Some(g) = &report.gauge {
            put("gauge_x_err_m".into(), g.position_error_m[0]);
            put("gauge_y_err_m".into(), g.position_error_m[1]);
            put("gauge_heading_err_deg".into(), g.heading_error_deg);
            if let Some(z) = g.normalised() {
                put("gauge_abs_sigma_max".into(), crate::verify::worst_abs(z));
            }
        }
        if let Some(p) = &report.reprojection {
            put(REPROJECTION_RMS.into(), p.rms_px);
            put("reprojection_max_px".into(), p.max_px);
        }
        if let Some(p) = &report.reprojection_absolute {
            put("reprojection_absolute_rms_px".into(), p.rms_px);
        }
        if let Some(d) = &report.detector {
            put("boards_labelled".into(), d.boards_labelled as f64);
            put("boards_detected".into(), d.boards_detected as f64);
            if d.boards_detected > 0 {
                put("detector_rms_px".into(), d.rms_px);
            }
        }
        for (name, p) in &report.lidar_to_camera {
            put(format!("{name}_on_camera_rms_px"), p.rms_px);
        }
        for (key, p) in &report.lidar_to_lidar {
            // verify's key is "a → b".
            if let Some((a, b)) = key.split_once(" → ") {
                put(format!("{a}_in_{b}_rms_m"), p.rms_px);
            }
        }
        Self {
            param,
            value,
            seed,
            method: cal.method,
            status: Status::Ok,
            converged: converged(cal),
            passed: report.passed(),
            violations: report.violations.len(),
            warnings,
            errors,
            message: String::new(),
        }
    }

    /// Recomputes the rig-wide metrics ([`DERIVED`]: worst relative rotation and translation over the pairs,
    /// worst |height error|, worst overlay, |focal error|, worst |error/σ|) from the per-pair and per-sensor
    /// columns, so rows written by an earlier run get the metrics of this code.
    pub fn derive_metrics(&mut self, scenario: &Scenario) {
        let mut worst: BTreeMap<&str, f64> = BTreeMap::new();
        let errors = &self.errors;
        let mut take = |key: &'static str, column: &str| {
            if let Some(v) = errors.get(column) {
                let w = worst.entry(key).or_insert(0.0);
                *w = w.max(v.abs());
            }
        };
        for (a, b) in pairs(scenario) {
            for (key, what) in [
                (REL_ROT_MAX, "rel_rot_err_deg"),
                (REL_TRANS_MAX, "rel_trans_err_m"),
            ] {
                // Either order of the pair's names.
                take(key, &format!("{}_{what}", pair_name(a, b)));
                take(key, &format!("{}_{what}", pair_name(b, a)));
            }
        }
        for s in &scenario.sensors {
            take(HEIGHT_MAX, &format!("{}_height_err_m", s.name));
            take(ABS_SIGMA_MAX, &format!("{}_abs_sigma_max", s.name));
            match s.kind {
                SensorKind::Lidar => take(OVERLAY_MAX, &format!("{}_on_camera_rms_px", s.name)),
                SensorKind::Camera => take(FOCAL_ABS, &format!("{}_focal_err_pct", s.name)),
            }
        }
        take(ABS_SIGMA_MAX, "gauge_abs_sigma_max");
        for key in DERIVED {
            match worst.get(key) {
                Some(v) => self.errors.insert(key.to_string(), *v),
                None => self.errors.remove(*key),
            };
        }
        for key in RETIRED {
            self.errors.remove(*key);
        }
    }

    /// The row's CSV fields, in the order of `columns`.
    pub fn fields(&self, columns: &[String]) -> Vec<String> {
        columns
            .iter()
            .map(|c| match c.as_str() {
                "param" => self.param.name().to_string(),
                "value" => format!("{}", self.value),
                "seed" => self.seed.to_string(),
                "method" => method_name(self.method),
                "status" => self.status.as_str().to_string(),
                "converged" => self.converged.to_string(),
                "passed" => self.passed.to_string(),
                "violations" => self.violations.to_string(),
                "warnings_count" => self.warnings.values().sum::<usize>().to_string(),
                "warnings" => self
                    .warnings
                    .iter()
                    .map(|(k, n)| format!("{k}:{n}"))
                    .collect::<Vec<_>>()
                    .join(";"),
                "message" => self.message.clone(),
                other => self
                    .errors
                    .get(other)
                    .map(|v| format!("{v}"))
                    .unwrap_or_default(),
            })
            .collect()
    }
}

/// One CSV field, quoted when it has to be (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `results.csv`: the header, then `rows` as given (the caller orders them).
pub fn to_csv(columns: &[String], rows: &[Row]) -> String {
    let mut out = String::new();
    let line = |fields: Vec<String>| {
        fields
            .iter()
            .map(|f| csv_field(f))
            .collect::<Vec<_>>()
            .join(",")
            + "\n"
    };
    out.push_str(&line(columns.to_vec()));
    for r in rows {
        out.push_str(&line(r.fields(columns)));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_only_what_needs_it_and_keeps_column_order() {
        let mut r = Row::failed(
            Param::RangeNoiseM,
            0.05,
            1,
            Method::Paper,
            Status::SolveFailed,
            "bad, \"very\"".into(),
        );
        r.errors.insert("lidar_rot_err_max_deg".into(), 0.25);
        r.warnings.insert("board_not_detected".into(), 2);
        let cols: Vec<String> = [
            "param",
            "value",
            "method",
            "lidar_rot_err_max_deg",
            "warnings",
            "message",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let csv = to_csv(&cols, &[r]);
        assert_eq!(
            csv,
            "param,value,method,lidar_rot_err_max_deg,warnings,message\n\
             range_noise_m,0.05,paper,0.25,board_not_detected:2,\"bad, \"\"very\"\"\"\n"
        );
    }

    #[test]
    fn columns_follow_the_rig() {
        let s = crate::scenario::LoadedScenario::load("small")
            .unwrap()
            .scenario;
        let c = columns(&s);
        assert_eq!(c[0], "param");
        assert!(c.contains(&"lidar_left_yaw_err_deg".to_string()));
        assert!(c.contains(&"camera_focal_err_pct".to_string()));
        assert!(!c.contains(&"lidar_left_focal_err_pct".to_string()));
        assert!(c.contains(&"lidar_right_on_camera_rms_px".to_string()));
        assert!(c.contains(&"lidar_left~lidar_right_rel_rot_err_deg".to_string()));
        assert!(c.contains(&"lidar_left~camera_rel_rot_err_deg".to_string()));
        assert!(c.contains(&"lidar_right~camera_rel_trans_err_m".to_string()));
        assert!(!c.contains(&"camera~lidar_left_rel_rot_err_deg".to_string()));
        assert!(c.contains(&"camera_height_err_m".to_string()));
        assert!(c.contains(&"lidar_left_in_lidar_right_rms_m".to_string()));
        for m in DERIVED.iter().chain([&REPROJECTION_RMS]) {
            assert!(c.contains(&m.to_string()), "{m}");
        }
        assert_eq!(c.last().map(String::as_str), Some("message"));
    }

    #[test]
    fn the_rig_wide_metrics_are_the_worst_of_the_pairs_and_sensors() {
        let s = crate::scenario::LoadedScenario::load("small")
            .unwrap()
            .scenario;
        let mut r = Row::failed(
            Param::LensK1,
            0.1,
            0,
            Method::Joint,
            Status::Ok,
            String::new(),
        );
        for (k, v) in [
            ("lidar_left~lidar_right_rel_rot_err_deg", 0.01),
            ("lidar_left~camera_rel_rot_err_deg", 0.03),
            ("lidar_right~camera_rel_rot_err_deg", 0.02),
            ("lidar_left~camera_rel_trans_err_m", 0.004),
            ("lidar_left_height_err_m", -0.002),
            ("camera_height_err_m", -0.005),
            ("lidar_left_on_camera_rms_px", 0.1),
            ("lidar_right_on_camera_rms_px", 0.3),
            ("camera_focal_err_pct", -0.7),
            ("camera_abs_sigma_max", 1.5),
            ("gauge_abs_sigma_max", 2.5),
            // An earlier version's metric goes.
            ("lidar_tilt_err_max_deg", 9.0),
        ] {
            r.errors.insert(k.into(), v);
        }
        r.derive_metrics(&s);
        let get = |k: &str| r.errors.get(k).copied();
        assert_eq!(get(REL_ROT_MAX), Some(0.03));
        assert_eq!(get(REL_TRANS_MAX), Some(0.004));
        assert_eq!(get(HEIGHT_MAX), Some(0.005));
        assert_eq!(get(OVERLAY_MAX), Some(0.3));
        assert_eq!(get(FOCAL_ABS), Some(0.7));
        assert_eq!(get(ABS_SIGMA_MAX), Some(2.5));
        assert_eq!(get("lidar_tilt_err_max_deg"), None);
        // No σ stated (paper, exact): no absolute metric.
        r.errors.remove("camera_abs_sigma_max");
        r.errors.remove("gauge_abs_sigma_max");
        r.derive_metrics(&s);
        assert_eq!(r.errors.get(ABS_SIGMA_MAX), None);
        assert_eq!(storable(f64::NAN), f64::MAX);
        assert_eq!(storable(-0.5), -0.5);
    }
}
