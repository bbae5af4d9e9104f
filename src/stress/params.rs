//! The swept parameters: each a name, a unit, and how a value changes the scenario (docs/stress.md).

use serde::{Deserialize, Serialize};

use super::StressError;
use crate::scenario::{Scenario, SensorKind, TargetKind};

/// A condition `rigcal stress` can sweep. Every other parameter keeps the scenario's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Param {
    /// 1σ of every lidar's Gaussian range noise, metres.
    RangeNoiseM,
    /// Every lidar's range resolution, metres.
    RangeQuantizationM,
    /// Scans every lidar records per frame (the solver averages them).
    ScansPerFrame,
    /// NIR reflectivity of targets 1 and 2 (0.02 = black rubber: returns drop out).
    TargetReflectivity,
    /// Every lidar's vertical (across-scan) full beam divergence, degrees.
    BeamDivergenceDeg,
    /// The camera's read (temporal dark) noise σ_d, electrons.
    ReadNoiseE,
    /// The camera's exposure time, milliseconds (the default 4 ms fills the well on a sunlit white board).
    ExposureMs,
    /// σ of the camera's Gaussian optics PSF, pixels.
    PsfSigmaPx,
    /// Every chessboard turned this far from facing the camera (alternating sign board by board), degrees.
    BoardSlantDeg,
    /// The first N placements of each kind (target-1 frames, target-2 yaw frames, board frames) are kept.
    Placements,
    /// Every yaw-step V target (target 2 without a board) moved this far to the left (vehicle +y) off the line
    /// through its lidar parallel to the vehicle axis, where the paper places it by hand and the solver assumes
    /// it is, metres.
    VApexOffsetM,
    /// Radial distortion k1 of the true lens; the nominal camera the solver gets has none (dimensionless, on normalised image coordinates).
    LensK1,
}

/// Every parameter, in the order of docs/stress.md.
pub const ALL_PARAMS: &[Param] = &[
    Param::RangeNoiseM,
    Param::RangeQuantizationM,
    Param::ScansPerFrame,
    Param::TargetReflectivity,
    Param::BeamDivergenceDeg,
    Param::ReadNoiseE,
    Param::ExposureMs,
    Param::PsfSigmaPx,
    Param::BoardSlantDeg,
    Param::Placements,
    Param::VApexOffsetM,
    Param::LensK1,
];

impl Param {
    /// The name on the command line and in `results.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Param::RangeNoiseM => "range_noise_m",
            Param::RangeQuantizationM => "range_quantization_m",
            Param::ScansPerFrame => "scans_per_frame",
            Param::TargetReflectivity => "target_reflectivity",
            Param::BeamDivergenceDeg => "beam_divergence_deg",
            Param::ReadNoiseE => "read_noise_e",
            Param::ExposureMs => "exposure_ms",
            Param::PsfSigmaPx => "psf_sigma_px",
            Param::BoardSlantDeg => "board_slant_deg",
            Param::Placements => "placements",
            Param::VApexOffsetM => "v_apex_offset_m",
            Param::LensK1 => "lens_k1",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Param::RangeNoiseM | Param::RangeQuantizationM | Param::VApexOffsetM => "m",
            Param::TargetReflectivity | Param::LensK1 => "",
            Param::BeamDivergenceDeg | Param::BoardSlantDeg => "°",
            Param::ReadNoiseE => "e⁻",
            Param::ExposureMs => "ms",
            Param::PsfSigmaPx => "px",
            Param::Placements | Param::ScansPerFrame => "",
        }
    }

    /// The symbol used in `summary.md` ("σ = 0.06 m").
    pub fn symbol(self) -> &'static str {
        match self {
            Param::RangeNoiseM => "range σ",
            Param::RangeQuantizationM => "range step",
            Param::ScansPerFrame => "scans per frame",
            Param::TargetReflectivity => "NIR reflectivity",
            Param::BeamDivergenceDeg => "divergence",
            Param::ReadNoiseE => "read noise σ_d",
            Param::ExposureMs => "exposure",
            Param::PsfSigmaPx => "PSF σ",
            Param::BoardSlantDeg => "board slant",
            Param::Placements => "placements per kind",
            Param::VApexOffsetM => "V apex offset",
            Param::LensK1 => "k1",
        }
    }

    /// What it changes, one line (docs/stress.md, `rigcal stress --help`).
    pub fn description(self) -> &'static str {
        match self {
            Param::RangeNoiseM => "1σ of every lidar's Gaussian range noise (`range_noise_sigma_m`)",
            Param::RangeQuantizationM => "every lidar's range resolution (`range_quantization_m`)",
            Param::ScansPerFrame => {
                "scans every lidar records per frame, averaged by the solver (`scans_per_frame`)"
            }
            Param::TargetReflectivity => {
                "NIR reflectivity of targets 1 and 2 (0.02: black rubber, returns drop out)"
            }
            Param::BeamDivergenceDeg => {
                "every lidar's vertical full beam divergence (`vertical_divergence_deg`)"
            }
            Param::ReadNoiseE => "the camera's read noise σ_d (`ccd.read_noise_e`)",
            Param::ExposureMs => "the camera's exposure time (`ccd.exposure_time_s` × 1000)",
            Param::PsfSigmaPx => "σ of the camera's Gaussian PSF blur (`ccd.psf_sigma_px`)",
            Param::BoardSlantDeg => {
                "each chessboard turned this far from facing the camera, sign alternating board by board"
            }
            Param::Placements => {
                "keep the first N frames of each kind (target 1, target 2 for yaw, board), capped at the scenario's"
            }
            Param::VApexOffsetM => {
                "yaw-step V targets moved to the left off the lidar's axis line the solver assumes them on"
            }
            Param::LensK1 => {
                "radial distortion k1 of the true lens; the solver's nominal camera has no distortion"
            }
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        ALL_PARAMS.iter().copied().find(|p| p.name() == name)
    }

    /// Whether values are whole numbers.
    pub fn integer(self) -> bool {
        matches!(self, Param::Placements | Param::ScansPerFrame)
    }

    /// Whether a value changes what the camera sees (and so needs new renders).
    pub fn changes_camera_geometry(self) -> bool {
        matches!(
            self,
            Param::BoardSlantDeg | Param::VApexOffsetM | Param::LensK1
        )
    }

    /// `scenario` with this parameter at `value`.
    pub fn apply(self, scenario: &Scenario, value: f64) -> Result<Scenario, StressError> {
        let mut s = scenario.clone();
        let lidars = |s: &mut Scenario, f: &dyn Fn(&mut crate::scenario::LidarModel)| {
            for spec in &mut s.sensors {
                if let Some(m) = spec.lidar.as_mut() {
                    f(m);
                }
            }
        };
        let cameras = |s: &mut Scenario, f: &dyn Fn(&mut crate::scenario::CameraModel)| {
            for spec in &mut s.sensors {
                if let Some(m) = spec.camera.as_mut() {
                    f(m);
                }
            }
        };
        match self {
            Param::RangeNoiseM => lidars(&mut s, &|m| m.range_noise_sigma_m = value),
            Param::RangeQuantizationM => lidars(&mut s, &|m| m.range_quantization_m = value),
            Param::ScansPerFrame => {
                let n = value
                    .round()
                    .clamp(1.0, f64::from(crate::scenario::MAX_SCANS_PER_FRAME));
                lidars(&mut s, &|m| m.scans_per_frame = n as u32)
            }
            Param::BeamDivergenceDeg => lidars(&mut s, &|m| m.vertical_divergence_deg = value),
            Param::TargetReflectivity => {
                s.targets.triangle.nir_reflectivity = value;
                s.targets.v_corner.nir_reflectivity = value;
            }
            Param::ReadNoiseE => cameras(&mut s, &|m| m.ccd.read_noise_e = value),
            Param::ExposureMs => cameras(&mut s, &|m| m.ccd.exposure_time_s = value / 1000.0),
            Param::PsfSigmaPx => cameras(&mut s, &|m| m.ccd.psf_sigma_px = value),
            Param::LensK1 => cameras(&mut s, &|m| m.distortion = [value, 0.0, 0.0, 0.0, 0.0]),
            Param::BoardSlantDeg => {
                let camera = s
                    .sensors
                    .iter()
                    .find(|c| c.kind == SensorKind::Camera)
                    .map(|c| c.translation_m)
                    .ok_or_else(|| StressError::Sweep {
                        param: self.name().into(),
                        message: "the scenario has no camera".into(),
                    })?;
                let mut board = 0usize;
                for frame in &mut s.frames {
                    for t in &mut frame.targets {
                        if let Some(mount) = t.chessboard.as_mut() {
                            let facing = (camera[1] - t.position_m[1])
                                .atan2(camera[0] - t.position_m[0])
                                .to_degrees();
                            let sign = if board % 2 == 0 { 1.0 } else { -1.0 };
                            mount.yaw_deg = facing + sign * value;
                            board += 1;
                        }
                    }
                }
            }
            Param::VApexOffsetM => {
                for frame in &mut s.frames {
                    for t in &mut frame.targets {
                        if t.kind == TargetKind::VCorner && t.chessboard.is_none() {
                            t.position_m[1] += value;
                        }
                    }
                }
            }
            Param::Placements => {
                if value < 1.0 || value.fract() != 0.0 {
                    return Err(StressError::Sweep {
                        param: self.name().into(),
                        message: format!("must be a whole number ≥ 1 (got {value})"),
                    });
                }
                let keep = value as usize;
                let mut seen = [0usize; 3];
                s.frames.retain(|f| {
                    let class = if f.targets.iter().any(|t| t.chessboard.is_some()) {
                        2
                    } else if f.targets.iter().any(|t| t.kind == TargetKind::VCorner) {
                        1
                    } else {
                        0
                    };
                    seen[class] += 1;
                    seen[class] <= keep
                });
            }
        }
        s.validate(&format!("{} with {} = {value}", s.name, self.name()))
            .map_err(|e| StressError::Sweep {
                param: self.name().into(),
                message: e.to_string(),
            })?;
        Ok(s)
    }
}

/// What every parameter that is not swept is held at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Base {
    /// The scenario as written (the `paper` preset: σ 3 cm, 4 cm range steps, a noisy CCD).
    #[default]
    Scenario,
    /// The scenario's sensors with their noise off: no lidar range noise, range quantisation or random
    /// dropouts; the CCD without temporal and fixed-pattern noise, dark signal, smear and PSF blur. The beam
    /// footprint (sub-rays, divergence) and the detection threshold stay, so each sweep shows its parameter alone.
    Quiet,
}

impl Base {
    pub fn name(self) -> &'static str {
        match self {
            Base::Scenario => "scenario",
            Base::Quiet => "quiet",
        }
    }

    /// `scenario` held at this base.
    pub fn apply(self, scenario: &Scenario) -> Scenario {
        let mut s = scenario.clone();
        if self == Base::Quiet {
            for spec in &mut s.sensors {
                if let Some(m) = spec.lidar.as_mut() {
                    m.range_noise_sigma_m = 0.0;
                    m.range_quantization_m = 0.0;
                    m.dropout_probability = 0.0;
                }
                if let Some(c) = spec.camera.as_mut() {
                    c.ccd = c.ccd.idealised();
                }
            }
        }
        s
    }
}

/// The values of one sweep: `START:STOP:STEPS`, linearly spaced, or `START:STOP:STEPS:log`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    pub param: Param,
    pub values: Vec<f64>,
    /// Log-spaced (plotted on a log axis).
    pub log: bool,
}

impl Sweep {
    /// Parses `PARAM=START:STOP:STEPS[:log]`.
    pub fn parse(spec: &str) -> Result<Self, StressError> {
        let bad = |message: String| StressError::Sweep {
            param: spec.to_string(),
            message,
        };
        let (name, range) = spec
            .split_once('=')
            .ok_or_else(|| bad("expected PARAM=START:STOP:STEPS[:log]".into()))?;
        let param = Param::from_name(name.trim()).ok_or_else(|| {
            bad(format!(
                "unknown parameter (parameters: {})",
                ALL_PARAMS
                    .iter()
                    .map(|p| p.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
        let parts: Vec<&str> = range.split(':').collect();
        let log = match parts.len() {
            3 => false,
            4 if parts[3] == "log" => true,
            _ => {
                return Err(bad(
                    "expected START:STOP:STEPS or START:STOP:STEPS:log".into()
                ))
            }
        };
        let num = |s: &str| {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("{s:?} is not a finite number")))
        };
        let (start, stop) = (num(parts[0])?, num(parts[1])?);
        let steps: usize = parts[2]
            .trim()
            .parse()
            .ok()
            .filter(|&n| (1..=MAX_STEPS).contains(&n))
            .ok_or_else(|| bad(format!("STEPS must be a whole number in 1..={MAX_STEPS}")))?;
        if log && (start <= 0.0 || stop <= 0.0) {
            return Err(bad("a :log sweep needs START and STOP > 0".into()));
        }
        Self::new(param, start, stop, steps, log)
    }

    pub fn new(
        param: Param,
        start: f64,
        stop: f64,
        steps: usize,
        log: bool,
    ) -> Result<Self, StressError> {
        let mut values: Vec<f64> = (0..steps)
            .map(|i| {
                let t = if steps == 1 {
                    0.0
                } else {
                    i as f64 / (steps - 1) as f64
                };
                let v = if log {
                    (start.ln() + t * (stop.ln() - start.ln())).exp()
                } else {
                    start + t * (stop - start)
                };
                if param.integer() {
                    v.round()
                } else {
                    round_sig(v)
                }
            })
            .collect();
        values.dedup();
        Ok(Self { param, values, log })
    }
}

/// Most grid points of one sweep.
pub const MAX_STEPS: usize = 200;
/// Significant digits a grid value is rounded to (so `0.1 + 2·0.05` prints as 0.2 in files).
const GRID_SIGNIFICANT_DIGITS: i32 = 10;

fn round_sig(v: f64) -> f64 {
    if v == 0.0 {
        return 0.0;
    }
    let scale = 10f64.powi(GRID_SIGNIFICANT_DIGITS - 1 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::LoadedScenario;

    #[test]
    fn sweeps_parse_linear_log_and_integer_grids() {
        let s = Sweep::parse("range_noise_m=0:0.1:3").unwrap();
        assert_eq!(s.param, Param::RangeNoiseM);
        assert_eq!(s.values, vec![0.0, 0.05, 0.1]);
        let s = Sweep::parse("exposure_ms=1:100:3:log").unwrap();
        assert_eq!(s.values, vec![1.0, 10.0, 100.0]);
        let s = Sweep::parse("placements=1:3:5").unwrap();
        assert_eq!(s.values, vec![1.0, 2.0, 3.0]);
        assert!(Sweep::parse("nonsense=0:1:2").is_err());
        assert!(Sweep::parse("range_noise_m=0:1").is_err());
        assert!(Sweep::parse("range_noise_m=0:1:0").is_err());
        assert!(Sweep::parse("exposure_ms=0:1:3:log").is_err());
    }

    #[test]
    fn every_parameter_changes_the_scenario_and_is_validated() {
        let base = LoadedScenario::load("small").unwrap().scenario;
        for &p in ALL_PARAMS {
            let v = match p {
                Param::Placements => 1.0,
                Param::TargetReflectivity => 0.02,
                Param::LensK1 => -0.1,
                _ => 0.123,
            };
            let changed = p.apply(&base, v).unwrap();
            assert_ne!(changed, base, "{} left the scenario as it was", p.name());
        }
        assert!(Param::TargetReflectivity.apply(&base, 1.5).is_err());
        assert!(Param::Placements.apply(&base, 0.0).is_err());
        let one = Param::Placements.apply(&base, 1.0).unwrap();
        assert_eq!(one.frames.len(), 3, "one frame of each of the three kinds");
    }

    #[test]
    fn board_slant_zero_faces_the_camera() {
        let base = LoadedScenario::load("small").unwrap().scenario;
        let s = Param::BoardSlantDeg.apply(&base, 0.0).unwrap();
        // small.toml's first board: V at (7.5, 0), camera at x = 1.9 on the axis ⇒ facing 180°.
        let yaw = s.frames[3].targets[0].chessboard.as_ref().unwrap().yaw_deg;
        assert!((yaw.abs() - 180.0).abs() < 1e-9, "{yaw}");
    }
}
