//! Scenario files: the rig, the ground, the target dimensions, clutter, and per frame the target placements.
//!
//! The schema is documented in `docs/scenario.md`; the built-in preset `paper` (`assets/scenarios/paper.toml`,
//! compiled into the binary) reproduces the setup of Luo et al. 2012. Every field a user writes is checked by
//! [`Scenario::validate`], whose errors name the file and the field.

mod model;
pub mod operator;

pub use model::*;

use std::path::{Path, PathBuf};

use thiserror::Error;

/// Upper bound on `lidar.scans_per_frame` (the PCD `scan` field is 16-bit).
pub const MAX_SCANS_PER_FRAME: u32 = 1000;

/// The bundled presets: name and TOML source.
pub const PRESETS: &[(&str, &str)] = &[
    ("paper", include_str!("../../assets/scenarios/paper.toml")),
    ("small", include_str!("../../assets/scenarios/small.toml")),
];

#[derive(Debug, Error)]
pub enum ScenarioError {
    #[error("cannot read scenario file {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("scenario {origin} is not valid TOML for the rigcal schema: {message}")]
    Parse { origin: String, message: String },
    #[error("scenario {origin}: field `{field}` {message}")]
    Invalid {
        origin: String,
        field: String,
        message: String,
    },
    #[error(
        "no scenario file or preset named `{0}` (presets: {presets})",
        presets = PRESETS.iter().map(|p| p.0).collect::<Vec<_>>().join(", ")
    )]
    UnknownPreset(String),
}

/// A scenario together with where it came from (for error messages and for resolving relative model paths).
#[derive(Debug, Clone)]
pub struct LoadedScenario {
    pub scenario: Scenario,
    /// `preset:NAME` or the file path.
    pub origin: String,
    /// Directory that relative clutter-model paths are resolved against (`None` for presets).
    pub base_dir: Option<PathBuf>,
}

impl LoadedScenario {
    /// Loads `name_or_path`: a preset name (see [`PRESETS`]) or a TOML file path.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some((name, src)) = PRESETS.iter().find(|(n, _)| *n == name_or_path) {
            let origin = format!("preset:{name}");
            let scenario = Scenario::from_toml_str(src, &origin)?;
            return Ok(Self {
                scenario,
                origin,
                base_dir: None,
            });
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            if !name_or_path.contains('/') && !name_or_path.ends_with(".toml") {
                return Err(ScenarioError::UnknownPreset(name_or_path.to_string()));
            }
            return Err(ScenarioError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let src = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let origin = path.display().to_string();
        let scenario = Scenario::from_toml_str(&src, &origin)?;
        Ok(Self {
            scenario,
            origin,
            base_dir: path.parent().map(Path::to_path_buf),
        })
    }
}

impl Scenario {
    /// Parses and validates a scenario from TOML text. `origin` names the source in errors.
    pub fn from_toml_str(src: &str, origin: &str) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(src).map_err(|e| ScenarioError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        scenario.validate(origin)?;
        Ok(scenario)
    }

    /// Serialises the scenario back to TOML.
    pub fn to_toml_string(&self) -> String {
        // A scenario is plain data with no maps keyed by non-strings: serialisation cannot fail.
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot serialise: {e}"))
    }

    /// Checks every numeric field for range and finiteness and every reference for existence.
    pub fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let mut v = Validator::new(origin);
        v.check_all(self);
        v.finish()
    }

    pub fn sensor(&self, name: &str) -> Option<&SensorSpec> {
        self.sensors.iter().find(|s| s.name == name)
    }

    pub fn lidars(&self) -> impl Iterator<Item = (&SensorSpec, &LidarModel)> {
        self.sensors
            .iter()
            .filter_map(|s| s.lidar.as_ref().map(|m| (s, m)))
    }

    pub fn cameras(&self) -> impl Iterator<Item = (&SensorSpec, &CameraModel)> {
        self.sensors
            .iter()
            .filter_map(|s| s.camera.as_ref().map(|m| (s, m)))
    }
}

struct Validator {
    origin: String,
    first: Option<ScenarioError>,
}

impl Validator {
    fn new(origin: &str) -> Self {
        Self {
            origin: origin.to_string(),
            first: None,
        }
    }

    fn fail(&mut self, field: impl Into<String>, message: impl Into<String>) {
        if self.first.is_none() {
            self.first = Some(ScenarioError::Invalid {
                origin: self.origin.clone(),
                field: field.into(),
                message: message.into(),
            });
        }
    }

    fn finite(&mut self, field: &str, values: &[f64]) {
        for (i, v) in values.iter().enumerate() {
            if !v.is_finite() {
                let f = if values.len() == 1 {
                    field.to_string()
                } else {
                    format!("{field}[{i}]")
                };
                self.fail(f, format!("must be a finite number (got {v})"));
            }
        }
    }

    fn range(&mut self, field: &str, v: f64, lo: f64, hi: f64) {
        if !v.is_finite() || v < lo || v > hi {
            self.fail(field, format!("must lie in [{lo}, {hi}] (got {v})"));
        }
    }

    fn positive(&mut self, field: &str, v: f64) {
        if !v.is_finite() || v <= 0.0 {
            self.fail(field, format!("must be a positive number (got {v})"));
        }
    }

    fn count(&mut self, field: &str, v: u32, lo: u32, hi: u32) {
        if v < lo || v > hi {
            self.fail(
                field,
                format!("must be an integer in [{lo}, {hi}] (got {v})"),
            );
        }
    }

    fn check_all(&mut self, s: &Scenario) {
        if s.name.trim().is_empty() {
            self.fail("name", "must not be empty");
        }
        self.finite("ground.height_m", &[s.ground.height_m]);
        self.range(
            "ground.nir_reflectivity",
            s.ground.nir_reflectivity,
            0.0,
            1.0,
        );
        self.positive("ground.extent_m", s.ground.extent_m);
        if s.sensors.is_empty() {
            self.fail("sensors", "must list at least one sensor");
        }
        let mut names = std::collections::BTreeSet::new();
        for (i, sensor) in s.sensors.iter().enumerate() {
            let f = format!("sensors[{i}]");
            if !sensor
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
                || sensor.name.is_empty()
            {
                self.fail(
                    format!("{f}.name"),
                    format!(
                        "must be non-empty ASCII letters, digits, `_` or `-` (got {:?})",
                        sensor.name
                    ),
                );
            }
            if !names.insert(sensor.name.clone()) {
                self.fail(
                    format!("{f}.name"),
                    format!("duplicates sensor name {:?}", sensor.name),
                );
            }
            self.finite(&format!("{f}.translation_m"), &sensor.translation_m);
            self.finite(&format!("{f}.rotation_deg"), &sensor.rotation_deg);
            match sensor.kind {
                SensorKind::Lidar => match &sensor.lidar {
                    Some(m) => self.check_lidar(&format!("{f}.lidar"), m),
                    None => self.fail(
                        format!("{f}.lidar"),
                        "is required for a sensor of kind \"lidar\"",
                    ),
                },
                SensorKind::Camera => match &sensor.camera {
                    Some(m) => self.check_camera(&format!("{f}.camera"), m),
                    None => self.fail(
                        format!("{f}.camera"),
                        "is required for a sensor of kind \"camera\"",
                    ),
                },
            }
            if sensor.kind == SensorKind::Lidar && sensor.camera.is_some() {
                self.fail(
                    format!("{f}.camera"),
                    "is given for a sensor of kind \"lidar\"",
                );
            }
            if sensor.kind == SensorKind::Camera && sensor.lidar.is_some() {
                self.fail(
                    format!("{f}.lidar"),
                    "is given for a sensor of kind \"camera\"",
                );
            }
        }
        self.check_targets(&s.targets);
        for (i, c) in s.clutter.iter().enumerate() {
            let f = format!("clutter[{i}]");
            if c.model.trim().is_empty() {
                self.fail(
                    format!("{f}.model"),
                    "must name a glTF file or a builtin model",
                );
            }
            self.finite(&format!("{f}.translation_m"), &c.translation_m);
            self.finite(&format!("{f}.rotation_deg"), &c.rotation_deg);
            if let Some(r) = c.nir_reflectivity {
                self.range(&format!("{f}.nir_reflectivity"), r, 0.0, 1.0);
            }
        }
        if s.frames.is_empty() {
            self.fail("frames", "must list at least one frame");
        }
        for (i, frame) in s.frames.iter().enumerate() {
            let mut ids = std::collections::BTreeSet::new();
            for (j, t) in frame.targets.iter().enumerate() {
                let f = format!("frames[{i}].targets[{j}]");
                if t.id == 0 {
                    self.fail(format!("{f}.id"), "must be ≥ 1 (0 means background)");
                }
                if !ids.insert(t.id) {
                    self.fail(
                        format!("{f}.id"),
                        format!("duplicates target id {} in this frame", t.id),
                    );
                }
                self.finite(&format!("{f}.position_m"), &t.position_m);
                self.finite(&format!("{f}.yaw_deg"), &[t.yaw_deg]);
                if let Some(aim) = &t.aimed_at {
                    if !s.sensors.iter().any(|x| &x.name == aim) {
                        self.fail(
                            format!("{f}.aimed_at"),
                            format!("names no sensor of the rig ({aim:?})"),
                        );
                    }
                }
                if let Some(board) = &t.chessboard {
                    if t.kind != TargetKind::VCorner {
                        self.fail(
                            format!("{f}.chessboard"),
                            "can only be carried by a v_corner target",
                        );
                    }
                    if board.id == 0 || !ids.insert(board.id) {
                        self.fail(
                            format!("{f}.chessboard.id"),
                            format!("must be ≥ 1 and unique in the frame (got {})", board.id),
                        );
                    }
                    self.finite(&format!("{f}.chessboard.yaw_deg"), &[board.yaw_deg]);
                }
            }
        }
    }

    fn check_lidar(&mut self, f: &str, m: &LidarModel) {
        if m.layers_elevation_deg.is_empty() {
            self.fail(
                format!("{f}.layers_elevation_deg"),
                "must list at least one layer",
            );
        }
        for (i, e) in m.layers_elevation_deg.iter().enumerate() {
            self.range(&format!("{f}.layers_elevation_deg[{i}]"), *e, -45.0, 45.0);
        }
        self.range(
            &format!("{f}.vertical_divergence_deg"),
            m.vertical_divergence_deg,
            0.0,
            10.0,
        );
        self.range(
            &format!("{f}.horizontal_divergence_deg"),
            m.horizontal_divergence_deg,
            0.0,
            10.0,
        );
        self.range(
            &format!("{f}.azimuth_min_deg"),
            m.azimuth_min_deg,
            -180.0,
            180.0,
        );
        self.range(
            &format!("{f}.azimuth_max_deg"),
            m.azimuth_max_deg,
            -180.0,
            180.0,
        );
        if m.azimuth_max_deg <= m.azimuth_min_deg {
            self.fail(
                format!("{f}.azimuth_max_deg"),
                format!(
                    "must be greater than azimuth_min_deg ({} ≤ {})",
                    m.azimuth_max_deg, m.azimuth_min_deg
                ),
            );
        }
        self.range(
            &format!("{f}.azimuth_step_deg"),
            m.azimuth_step_deg,
            0.005,
            10.0,
        );
        self.count(
            &format!("{f}.sub_rays_horizontal"),
            m.sub_rays_horizontal,
            1,
            64,
        );
        self.count(
            &format!("{f}.sub_rays_vertical"),
            m.sub_rays_vertical,
            1,
            64,
        );
        self.count(&format!("{f}.max_echoes"), m.max_echoes, 1, 8);
        self.range(
            &format!("{f}.echo_separation_m"),
            m.echo_separation_m,
            0.0,
            100.0,
        );
        self.range(&format!("{f}.min_range_m"), m.min_range_m, 0.0, 1000.0);
        self.positive(&format!("{f}.max_range_m"), m.max_range_m);
        if m.max_range_m <= m.min_range_m {
            self.fail(
                format!("{f}.max_range_m"),
                "must be greater than min_range_m",
            );
        }
        self.range(
            &format!("{f}.range_noise_sigma_m"),
            m.range_noise_sigma_m,
            0.0,
            10.0,
        );
        self.range(
            &format!("{f}.range_quantization_m"),
            m.range_quantization_m,
            0.0,
            10.0,
        );
        self.range(
            &format!("{f}.detection_reflectivity"),
            m.detection_reflectivity,
            0.0,
            1.0,
        );
        self.positive(&format!("{f}.detection_range_m"), m.detection_range_m);
        self.range(
            &format!("{f}.dropout_probability"),
            m.dropout_probability,
            0.0,
            1.0,
        );
        self.count(
            &format!("{f}.scans_per_frame"),
            m.scans_per_frame,
            1,
            MAX_SCANS_PER_FRAME,
        );
    }

    fn check_camera(&mut self, f: &str, m: &CameraModel) {
        self.count(&format!("{f}.width_px"), m.width_px, 16, 16384);
        self.count(&format!("{f}.height_px"), m.height_px, 16, 16384);
        self.positive(&format!("{f}.focal_mm"), m.focal_mm);
        self.positive(&format!("{f}.pixel_pitch_um[0]"), m.pixel_pitch_um[0]);
        self.positive(&format!("{f}.pixel_pitch_um[1]"), m.pixel_pitch_um[1]);
        self.finite(&format!("{f}.principal_point_px"), &m.principal_point_px);
        self.finite(&format!("{f}.distortion"), &m.distortion);
        self.count(
            &format!("{f}.samples_per_pixel"),
            m.samples_per_pixel,
            1,
            4096,
        );
        if let Err((field, message)) = m.ccd.check() {
            self.fail(format!("{f}.ccd.{field}"), message);
        }
    }

    fn check_targets(&mut self, t: &TargetDimensions) {
        self.positive("targets.triangle.base_m", t.triangle.base_m);
        self.positive("targets.triangle.height_m", t.triangle.height_m);
        self.range(
            "targets.triangle.nir_reflectivity",
            t.triangle.nir_reflectivity,
            0.0,
            1.0,
        );
        self.positive("targets.v_corner.face_width_m", t.v_corner.face_width_m);
        self.positive("targets.v_corner.height_m", t.v_corner.height_m);
        self.range(
            "targets.v_corner.opening_deg",
            t.v_corner.opening_deg,
            10.0,
            170.0,
        );
        self.range(
            "targets.v_corner.nir_reflectivity",
            t.v_corner.nir_reflectivity,
            0.0,
            1.0,
        );
        let c = &t.chessboard;
        self.count(
            "targets.chessboard.inner_corners[0]",
            c.inner_corners[0],
            2,
            64,
        );
        self.count(
            "targets.chessboard.inner_corners[1]",
            c.inner_corners[1],
            2,
            64,
        );
        self.positive("targets.chessboard.square_m", c.square_m);
        self.range("targets.chessboard.margin_m", c.margin_m, 0.0, 10.0);
        self.positive("targets.chessboard.centre_height_m", c.centre_height_m);
        self.range(
            "targets.chessboard.nir_reflectivity_white",
            c.nir_reflectivity_white,
            0.0,
            1.0,
        );
        self.range(
            "targets.chessboard.nir_reflectivity_black",
            c.nir_reflectivity_black,
            0.0,
            1.0,
        );
    }

    fn finish(self) -> Result<(), ScenarioError> {
        match self.first {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_and_validates() {
        for (name, _) in PRESETS {
            let s = LoadedScenario::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(!s.scenario.frames.is_empty());
        }
    }

    #[test]
    fn an_ideal_camera_renders_at_least_256_samples_and_nothing_else_changes() {
        let cam = CameraModel::default();
        assert_eq!(cam.samples_per_pixel, 64);
        let ideal = cam.idealised();
        assert_eq!(ideal.samples_per_pixel, model::IDEAL_MIN_SAMPLES_PER_PIXEL);
        assert_eq!(
            CameraModel {
                samples_per_pixel: cam.samples_per_pixel,
                ..ideal.clone()
            },
            cam
        );
        let fine = CameraModel {
            samples_per_pixel: 1024,
            ..cam
        };
        assert_eq!(fine.idealised().samples_per_pixel, 1024);
    }

    #[test]
    fn paper_preset_has_the_papers_rig() {
        let s = LoadedScenario::load("paper").unwrap().scenario;
        let left = s.sensor("lidar_left").unwrap();
        assert_eq!(left.rotation_deg, [0.7773, 1.3961, 42.5915]);
        let right = s.sensor("lidar_right").unwrap();
        assert_eq!(right.rotation_deg, [-2.0448, 1.6158, -27.6244]);
        let cam = s.sensor("camera").unwrap();
        assert_eq!(cam.rotation_deg, [0.9701, 1.0797, 0.9987]);
        assert_eq!(s.targets.chessboard.centre_height_m, 1.025);
        // The right lidar's field is the left's mirrored.
        let (l, r) = (left.lidar.as_ref().unwrap(), right.lidar.as_ref().unwrap());
        assert_eq!(l.azimuth_min_deg, -r.azimuth_max_deg);
        assert_eq!(l.azimuth_max_deg, -r.azimuth_min_deg);
        assert!(!s.clutter.is_empty());
    }

    #[test]
    fn round_trips_through_toml() {
        let s = LoadedScenario::load("paper").unwrap().scenario;
        let again = Scenario::from_toml_str(&s.to_toml_string(), "round-trip").unwrap();
        assert_eq!(s, again);
    }

    fn paper_with(edit: impl Fn(&mut toml::Value)) -> String {
        let mut v: toml::Value = toml::from_str(PRESETS[0].1).unwrap();
        edit(&mut v);
        toml::to_string(&v).unwrap()
    }

    #[test]
    fn nan_pose_is_named() {
        let src = paper_with(|v| {
            v["sensors"][1]["rotation_deg"][0] = toml::Value::Float(f64::NAN);
        });
        let err = Scenario::from_toml_str(&src, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("sensors[1].rotation_deg[0]"), "{err}");
        assert!(err.contains("x.toml"), "{err}");
    }

    #[test]
    fn negative_beam_count_is_named() {
        let src = paper_with(|v| {
            v["sensors"][0]["lidar"]
                .as_table_mut()
                .unwrap()
                .insert("sub_rays_horizontal".into(), toml::Value::Integer(-3));
        });
        let err = Scenario::from_toml_str(&src, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("sub_rays_horizontal"), "{err}");
    }

    #[test]
    fn zero_beam_count_is_named() {
        let src = paper_with(|v| {
            v["sensors"][0]["lidar"]
                .as_table_mut()
                .unwrap()
                .insert("sub_rays_vertical".into(), toml::Value::Integer(0));
        });
        let err = Scenario::from_toml_str(&src, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("sensors[0].lidar.sub_rays_vertical"), "{err}");
    }

    #[test]
    fn unknown_field_is_rejected() {
        let src = paper_with(|v| {
            v["ground"]
                .as_table_mut()
                .unwrap()
                .insert("heigth_m".into(), toml::Value::Float(0.0));
        });
        let err = Scenario::from_toml_str(&src, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("heigth_m"), "{err}");
    }

    #[test]
    fn malformed_toml_is_an_error() {
        let err = Scenario::from_toml_str("name = \"x\"\n[[sensors]\n", "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("bad.toml"), "{err}");
    }

    #[test]
    fn unknown_preset_lists_presets() {
        let err = LoadedScenario::load("papr").unwrap_err().to_string();
        assert!(err.contains("paper"), "{err}");
    }
}
