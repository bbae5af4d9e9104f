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
    serde_json::to_value(m)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_else(|| format!("{m:?}").to_lowercase())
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

/// Worst |roll| or |pitch| error over the lidars (step 1), degrees (plot and summary metric).
pub const LIDAR_TILT_MAX: &str = "lidar_tilt_err_max_deg";
/// Worst |yaw| error over the lidars (step 2), degrees.
pub const LIDAR_YAW_MAX: &str = "lidar_yaw_err_max_deg";
/// Worst per-axis rotation error over the cameras, degrees.
pub const CAMERA_ROT_MAX: &str = "camera_rot_err_max_deg";
/// |focal error| of the camera, percent.
pub const FOCAL_ABS: &str = "focal_err_abs_pct";
/// RMS reprojection of the ground-truth corners, estimated vs true camera, pixels.
pub const REPROJECTION_RMS: &str = "reprojection_rms_px";

/// The error columns for `scenario`'s rig, in CSV order.
pub fn error_columns(scenario: &Scenario) -> Vec<String> {
    let mut c = Vec::new();
    for s in &scenario.sensors {
        for what in [
            "roll_err_deg",
            "pitch_err_deg",
            "yaw_err_deg",
            "rot_err_total_deg",
            "translation_err_m",
        ] {
            c.push(format!("{}_{what}", s.name));
        }
        if s.kind == SensorKind::Camera {
            c.push(format!("{}_focal_err_pct", s.name));
        }
    }
    for name in [
        LIDAR_TILT_MAX,
        LIDAR_YAW_MAX,
        CAMERA_ROT_MAX,
        FOCAL_ABS,
        REPROJECTION_RMS,
        "reprojection_max_px",
        "boards_labelled",
        "boards_detected",
        "detector_rms_px",
    ] {
        c.push(name.to_string());
    }
    for (s, _) in scenario.lidars() {
        c.push(format!("{}_on_camera_rms_px", s.name));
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
pub fn warning_name(w: &Warning) -> String {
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
        let mut errors = BTreeMap::new();
        for s in &report.sensors {
            for (axis, e) in ["roll", "pitch", "yaw"].iter().zip(s.rotation_error_deg) {
                errors.insert(format!("{}_{axis}_err_deg", s.name), e);
            }
            errors.insert(
                format!("{}_rot_err_total_deg", s.name),
                s.rotation_error_total_deg,
            );
            errors.insert(
                format!("{}_translation_err_m", s.name),
                s.translation_error_m,
            );
            if let Some(f) = s.focal_error_pct {
                errors.insert(format!("{}_focal_err_pct", s.name), f);
            }
        }
        if let Some(p) = &report.reprojection {
            errors.insert(REPROJECTION_RMS.into(), p.rms_px);
            errors.insert("reprojection_max_px".into(), p.max_px);
        }
        if let Some(d) = &report.detector {
            errors.insert("boards_labelled".into(), d.boards_labelled as f64);
            errors.insert("boards_detected".into(), d.boards_detected as f64);
            if d.boards_detected > 0 {
                errors.insert("detector_rms_px".into(), d.rms_px);
            }
        }
        for (name, p) in &report.lidar_to_camera {
            errors.insert(format!("{name}_on_camera_rms_px"), p.rms_px);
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

    /// Recomputes the rig-wide metrics (worst lidar tilt and yaw, worst camera axis, |focal error|) from the
    /// per-sensor columns, so rows written by an earlier run get the metrics of this code.
    pub fn derive_metrics(&mut self, scenario: &Scenario) {
        let mut worst: BTreeMap<&str, f64> = BTreeMap::new();
        let mut take = |key: &'static str, column: String, errors: &BTreeMap<String, f64>| {
            if let Some(v) = errors.get(&column) {
                let w = worst.entry(key).or_insert(0.0);
                *w = w.max(v.abs());
            }
        };
        for s in &scenario.sensors {
            let axes: &[(&'static str, &str)] = match s.kind {
                SensorKind::Lidar => &[
                    (LIDAR_TILT_MAX, "roll"),
                    (LIDAR_TILT_MAX, "pitch"),
                    (LIDAR_YAW_MAX, "yaw"),
                ],
                SensorKind::Camera => &[
                    (CAMERA_ROT_MAX, "roll"),
                    (CAMERA_ROT_MAX, "pitch"),
                    (CAMERA_ROT_MAX, "yaw"),
                ],
            };
            for (key, axis) in axes {
                take(key, format!("{}_{axis}_err_deg", s.name), &self.errors);
            }
            if s.kind == SensorKind::Camera {
                take(FOCAL_ABS, format!("{}_focal_err_pct", s.name), &self.errors);
            }
        }
        for key in [LIDAR_TILT_MAX, LIDAR_YAW_MAX, CAMERA_ROT_MAX, FOCAL_ABS] {
            match worst.get(key) {
                Some(v) => self.errors.insert(key.to_string(), *v),
                None => self.errors.remove(key),
            };
        }
        self.errors.remove("lidar_rot_err_max_deg");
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
        assert_eq!(c.last().map(String::as_str), Some("message"));
    }
}
