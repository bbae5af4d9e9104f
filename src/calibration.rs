//! `calibration.json` as `verify` and `export` read it: one reader, [`read`], that checks the file against
//! the rig of the dataset it claims to calibrate before either command uses a number of it.
//!
//! Only `sensors[].{name, translation_m, rotation_deg}` are required (`kind`, `fx_px`, `fy_px`, `focal_mm`,
//! `principal_point_px`, `distortion`, `uncertainty`, `calibrated`, `not_calibrated`, `from_nominal` optional), plus the
//! optional `relative`, `gauge` and `warnings` of rigcal's joint method — so a calibration made by any tool in
//! that shape can be verified and exported. Every problem is gathered ([`crate::validate`]):
//! - `sensors` non-empty; every name in the character set, none twice, each a sensor of the dataset's rig;
//! - a `kind`, when given, the rig's kind of that sensor; a lidar carries no camera intrinsics;
//! - every value finite and bounded: translation ±1000 m, rotation ±360°, `fx_px`/`fy_px` in (0, 10⁶],
//!   `focal_mm` in (0, 1000], the principal point inside the image of the camera's datasheet, distortion ±10,
//!   every 1σ finite and ≥ 0; `relative` poses between sensors of the rig, the gauge bounded.

use std::path::Path;

use serde::Deserialize;

use crate::dataset::{self, DatasetError, RigDescription};
use crate::geometry::RigidTransform;
use crate::rig::SensorKind;
use crate::solve::{Gauge, RelativePose, SensorUncertainty};
use crate::validate::{Collector, Problem, MAX_ROTATION_DEG, MAX_TRANSLATION_M};

/// Largest focal length in pixels accepted.
pub const MAX_FOCAL_PX: f64 = 1e6;

/// The part of a `calibration.json` that verify and export read.
#[derive(Debug, Clone, Deserialize)]
pub struct CalibrationFile {
    pub sensors: Vec<CalibratedSensor>,
    /// Relative poses with their 1σ, and the gauge as the calibration fixed it (rigcal's joint method).
    #[serde(default)]
    pub relative: Vec<RelativePose>,
    #[serde(default)]
    pub gauge: Option<Gauge>,
    #[serde(default)]
    pub warnings: Vec<serde_json::Value>,
}

#[derive(Debug, Clone, Default, Deserialize)]
pub struct CalibratedSensor {
    pub name: String,
    /// `lidar` or `camera` (rigcal writes it; optional for another tool's file): must be the rig's.
    #[serde(default)]
    pub kind: Option<SensorKind>,
    pub translation_m: [f64; 3],
    pub rotation_deg: [f64; 3],
    #[serde(default)]
    pub focal_mm: Option<f64>,
    #[serde(default)]
    pub fx_px: Option<f64>,
    #[serde(default)]
    pub fy_px: Option<f64>,
    #[serde(default)]
    pub principal_point_px: Option<[f64; 2]>,
    #[serde(default)]
    pub distortion: Option<[f64; 5]>,
    #[serde(default)]
    pub uncertainty: Option<SensorUncertainty>,
    /// `false` when the solve could not determine the sensor (`crate::solve::SensorCalibration::calibrated`;
    /// absent reads as `true`): verify lists it as not calibrated and measures nothing of it.
    #[serde(default = "crate::solve::calibrated_by_default")]
    pub calibrated: bool,
    #[serde(default)]
    pub not_calibrated: Vec<String>,
    /// The fields the method took from the nominal instead of estimating them
    /// (`crate::solve::SensorCalibration::from_nominal`, each one of [`crate::solve::FROM_NOMINAL_FIELDS`]):
    /// verify labels the errors they carry, export refuses them unless allowed.
    #[serde(default)]
    pub from_nominal: Vec<String>,
}

impl CalibratedSensor {
    pub fn vehicle_from_sensor(&self) -> RigidTransform {
        crate::geometry::PoseDeg {
            translation_m: self.translation_m,
            rotation_deg: self.rotation_deg,
        }
        .to_transform()
    }

    /// The camera intrinsics the entry carries, by field name.
    fn intrinsics_given(&self) -> Vec<&'static str> {
        [
            ("fx_px", self.fx_px.is_some()),
            ("fy_px", self.fy_px.is_some()),
            ("focal_mm", self.focal_mm.is_some()),
            ("principal_point_px", self.principal_point_px.is_some()),
            ("distortion", self.distortion.is_some()),
        ]
        .into_iter()
        .filter_map(|(n, given)| given.then_some(n))
        .collect()
    }
}

/// Every 1σ finite and ≥ 0.
fn sigmas(v: &mut Collector, field: &str, values: &[f64]) {
    v.non_negative(field, values);
}

impl CalibrationFile {
    /// Each sensor the file marks not calibrated, with its reasons (`calibrated: false`).
    pub fn not_calibrated(&self) -> Vec<(String, Vec<String>)> {
        self.sensors
            .iter()
            .filter(|s| !s.calibrated)
            .map(|s| (s.name.clone(), s.not_calibrated.clone()))
            .collect()
    }

    /// Each calibrated sensor with fields the nominal stands in for, and those fields (`from_nominal`).
    pub fn from_nominal(&self) -> Vec<(String, Vec<String>)> {
        self.sensors
            .iter()
            .filter(|s| s.calibrated && !s.from_nominal.is_empty())
            .map(|s| (s.name.clone(), s.from_nominal.clone()))
            .collect()
    }

    /// Every problem of the calibration against `rig`, the dataset's nominal rig (empty when it is valid).
    pub fn problems(&self, rig: &RigDescription) -> Vec<Problem> {
        let mut v = Collector::new();
        if self.sensors.is_empty() {
            v.fail("sensors", "must list at least one sensor");
        }
        v.unique_names(
            self.sensors.iter().map(|s| s.name.as_str()),
            |i| format!("sensors[{i}].name"),
            "sensor name",
        );
        let rig_sensors = || {
            rig.sensors
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        for (i, s) in self.sensors.iter().enumerate() {
            let f = format!("sensors[{i}]");
            v.pose(&f, &s.translation_m, &s.rotation_deg);
            if let Some(u) = &s.uncertainty {
                let uf = format!("{f}.uncertainty");
                sigmas(&mut v, &format!("{uf}.translation_m"), &u.translation_m);
                sigmas(&mut v, &format!("{uf}.rotation_deg"), &u.rotation_deg);
                for (n, x) in [("fx_px", u.fx_px), ("fy_px", u.fy_px)] {
                    if let Some(x) = x {
                        sigmas(&mut v, &format!("{uf}.{n}"), &[x]);
                    }
                }
                if let Some(p) = &u.principal_point_px {
                    sigmas(&mut v, &format!("{uf}.principal_point_px"), p);
                }
                if let Some(d) = &u.distortion {
                    sigmas(&mut v, &format!("{uf}.distortion"), d);
                }
            }
            for (k, field) in s.from_nominal.iter().enumerate() {
                if !crate::solve::FROM_NOMINAL_FIELDS.contains(&field.as_str()) {
                    v.fail(
                        format!("{f}.from_nominal[{k}]"),
                        format!(
                            "{field:?} is not a field the nominal can stand in for (one of {})",
                            crate::solve::FROM_NOMINAL_FIELDS.join(", ")
                        ),
                    );
                }
            }
            // A name outside the character set is already named; matching it against the rig says no more.
            if crate::validate::name_problem(&s.name).is_some() {
                continue;
            }
            let Some(n) = rig.sensor(&s.name) else {
                v.fail(
                    format!("{f}.name"),
                    format!(
                        "{:?} is not a sensor of the dataset's nominal rig (its sensors: {})",
                        s.name,
                        rig_sensors()
                    ),
                );
                continue;
            };
            if let Some(kind) = s.kind {
                if kind != n.kind {
                    v.fail(
                        format!("{f}.kind"),
                        format!(
                            "is {:?}, but {:?} is a {} in the dataset's rig",
                            kind.as_str(),
                            s.name,
                            n.kind.as_str()
                        ),
                    );
                }
            }
            match n.kind {
                SensorKind::Lidar => {
                    for name in s.intrinsics_given() {
                        v.fail(
                            format!("{f}.{name}"),
                            format!(
                                "is a camera intrinsic, but {:?} is a lidar in the dataset's rig",
                                s.name
                            ),
                        );
                    }
                }
                SensorKind::Camera => {
                    for (name, x) in [("fx_px", s.fx_px), ("fy_px", s.fy_px)] {
                        if let Some(x) = x {
                            v.range_above(&format!("{f}.{name}"), x, 0.0, MAX_FOCAL_PX);
                        }
                    }
                    if let Some(x) = s.focal_mm {
                        v.range_above(&format!("{f}.focal_mm"), x, 0.0, 1000.0);
                    }
                    if let Some(d) = &s.distortion {
                        v.bounded(&format!("{f}.distortion"), d, 10.0);
                    }
                    if let (Some(p), Some(sheet)) = (&s.principal_point_px, &n.camera) {
                        let size = [f64::from(sheet.width_px), f64::from(sheet.height_px)];
                        for k in 0..2 {
                            v.range(
                                &format!("{f}.principal_point_px[{k}]"),
                                p[k],
                                -0.5,
                                size[k] - 0.5,
                            );
                        }
                    }
                }
            }
        }
        for (i, r) in self.relative.iter().enumerate() {
            let f = format!("relative[{i}]");
            for (end, name) in [("parent", &r.parent), ("child", &r.child)] {
                if let Some(m) = crate::validate::name_problem(name) {
                    v.fail(format!("{f}.{end}"), m);
                } else if rig.sensor(name).is_none() {
                    v.fail(
                        format!("{f}.{end}"),
                        format!(
                            "{name:?} is not a sensor of the dataset's nominal rig (its sensors: {})",
                            rig_sensors()
                        ),
                    );
                }
            }
            v.bounded(
                &format!("{f}.translation_m"),
                &r.translation_m,
                MAX_TRANSLATION_M,
            );
            v.bounded(
                &format!("{f}.rotation_deg"),
                &r.rotation_deg,
                MAX_ROTATION_DEG,
            );
            sigmas(
                &mut v,
                &format!("{f}.translation_sigma_m"),
                &r.translation_sigma_m,
            );
            sigmas(
                &mut v,
                &format!("{f}.rotation_sigma_deg"),
                &r.rotation_sigma_deg,
            );
        }
        if let Some(g) = &self.gauge {
            v.bounded("gauge.position_m", &g.position_m, MAX_TRANSLATION_M);
            v.bounded("gauge.heading_deg", &[g.heading_deg], MAX_ROTATION_DEG);
            sigmas(&mut v, "gauge.position_sigma_m", &g.position_sigma_m);
            sigmas(&mut v, "gauge.heading_sigma_deg", &[g.heading_sigma_deg]);
        }
        v.into_problems()
    }

    /// [`CalibrationFile::problems`] as one error naming `path`.
    pub fn validate(&self, path: &Path, rig: &RigDescription) -> Result<(), DatasetError> {
        let mut v = Collector::new();
        v.extend("", self.problems(rig));
        v.finish(path.display().to_string())
            .map_err(DatasetError::Invalid)
    }
}

/// Reads `path` and checks it against `rig`, the nominal rig of the dataset it calibrates.
pub fn read(path: &Path, rig: &RigDescription) -> Result<CalibrationFile, DatasetError> {
    let file: CalibrationFile = dataset::read_json(path)?;
    file.validate(path, rig)?;
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> RigDescription {
        let loaded = crate::scenario::LoadedScenario::load("small").unwrap();
        crate::generate::manifest_for(&loaded.scenario, &Default::default()).nominal
    }

    fn sensor(name: &str) -> CalibratedSensor {
        CalibratedSensor {
            name: name.into(),
            translation_m: [3.5, 0.8, 0.5],
            rotation_deg: [0.5, 1.0, 42.0],
            calibrated: true,
            ..Default::default()
        }
    }

    fn file(sensors: Vec<CalibratedSensor>) -> CalibrationFile {
        CalibrationFile {
            sensors,
            relative: Vec::new(),
            gauge: None,
            warnings: Vec::new(),
        }
    }

    fn fields(c: &CalibrationFile) -> Vec<String> {
        c.problems(&rig()).into_iter().map(|p| p.field).collect()
    }

    #[test]
    fn a_calibration_of_the_rig_has_no_problems() {
        let mut cam = sensor("camera");
        cam.kind = Some(SensorKind::Camera);
        cam.fx_px = Some(912.0);
        cam.principal_point_px = Some([360.0, 288.0]);
        let c = file(vec![sensor("lidar_left"), sensor("lidar_right"), cam]);
        assert_eq!(c.problems(&rig()), vec![]);
    }

    #[test]
    fn every_problem_of_a_calibration_is_named() {
        let mut lidar_as_camera = sensor("lidar_left");
        lidar_as_camera.kind = Some(SensorKind::Camera);
        lidar_as_camera.fx_px = Some(900.0);
        let mut huge = sensor("lidar_right");
        huge.rotation_deg[2] = 1e308;
        let mut cam = sensor("camera");
        cam.fx_px = Some(0.0);
        cam.principal_point_px = Some([f64::NAN, 9999.0]);
        cam.from_nominal = vec!["principal_point_px".into(), "rotation_deg".into()];
        let c = file(vec![
            lidar_as_camera,
            huge,
            sensor("lidar_right"),
            sensor("../../x"),
            sensor("radar"),
            cam,
        ]);
        let f = fields(&c);
        for want in [
            "sensors[0].kind",
            "sensors[0].fx_px",
            "sensors[1].rotation_deg[2]",
            "sensors[2].name",
            "sensors[3].name",
            "sensors[4].name",
            "sensors[5].fx_px",
            "sensors[5].principal_point_px[0]",
            "sensors[5].principal_point_px[1]",
            "sensors[5].from_nominal[1]",
        ] {
            assert!(f.iter().any(|g| g == want), "{want} not in {f:?}");
        }
        assert!(
            !f.contains(&"sensors[5].from_nominal[0]".to_string()),
            "{f:?}"
        );
        assert!(fields(&file(Vec::new())).contains(&"sensors".to_string()));
    }
}
