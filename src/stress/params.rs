//! The swept parameters: each a name, a unit, and how a value changes the scenario (docs/stress.md).

use serde::{Deserialize, Serialize};

use super::StressError;
use crate::scenario::{operator, Scenario, SensorKind, TargetKind};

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
    /// Radial distortion k1 of the true lens, uncalibrated: the operator states distortion 0 with the
    /// operator model's σ (dimensionless, on normalised image coordinates).
    LensK1,
    /// The operator's tape: 1σ per axis of every nominal translation about the truth, and the σ it is stated
    /// with (`operator.translation_sigma_m`), metres.
    TranslationSigmaM,
    /// The true principal point moved this far from the sensor centre (+u and +v by offset/√2 each, before the
    /// operator model's own draw about it); the operator still states the centre with its usual σ, pixels.
    PrincipalPointOffsetPx,
    /// Every lidar placement (target-1 triangles and yaw-step Vs, not the boards) moved this many times
    /// farther from its lidar along the line from the lidar, the clutter and the ground's extent scaled alike
    /// about the vehicle origin so the background stays behind the targets (dimensionless, ≥ 1).
    PlacementRangeFactor,
    /// A wrong drawing: every sensor's nominal yaw off by ± this (signs seeded per sensor), stated with the
    /// usual σ (`operator.drawing_error.yaw_deg`), degrees.
    NominalYawErrorDeg,
    /// Every sensor's nominal roll and pitch off by ± this each (`operator.drawing_error.tilt_deg`), degrees.
    NominalTiltErrorDeg,
    /// Every sensor's nominal x, y and z off by ± this each (`operator.drawing_error.translation_m`), metres.
    NominalTranslationErrorM,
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
    Param::TranslationSigmaM,
    Param::PrincipalPointOffsetPx,
    Param::PlacementRangeFactor,
    Param::NominalYawErrorDeg,
    Param::NominalTiltErrorDeg,
    Param::NominalTranslationErrorM,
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
            Param::TranslationSigmaM => "translation_sigma_m",
            Param::PrincipalPointOffsetPx => "principal_point_offset_px",
            Param::PlacementRangeFactor => "placement_range_factor",
            Param::NominalYawErrorDeg => "nominal_yaw_error_deg",
            Param::NominalTiltErrorDeg => "nominal_tilt_error_deg",
            Param::NominalTranslationErrorM => "nominal_translation_error_m",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Param::RangeNoiseM
            | Param::RangeQuantizationM
            | Param::VApexOffsetM
            | Param::TranslationSigmaM
            | Param::NominalTranslationErrorM => "m",
            Param::TargetReflectivity | Param::LensK1 | Param::PlacementRangeFactor => "",
            Param::BeamDivergenceDeg
            | Param::BoardSlantDeg
            | Param::NominalYawErrorDeg
            | Param::NominalTiltErrorDeg => "°",
            Param::ReadNoiseE => "e⁻",
            Param::ExposureMs => "ms",
            Param::PsfSigmaPx | Param::PrincipalPointOffsetPx => "px",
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
            Param::TranslationSigmaM => "tape σ",
            Param::PrincipalPointOffsetPx => "principal point offset",
            Param::PlacementRangeFactor => "range factor",
            Param::NominalYawErrorDeg => "nominal yaw error",
            Param::NominalTiltErrorDeg => "nominal roll/pitch error",
            Param::NominalTranslationErrorM => "nominal translation error",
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
                "NIR reflectivity of targets 1 and 2 (0.02: black rubber; below, whole targets drop out)"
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
                "radial distortion k1 of the true lens, uncalibrated: the operator states distortion 0 with a σ"
            }
            Param::TranslationSigmaM => {
                "the operator's tape: every nominal translation drawn with this 1σ per axis about the truth and stated with it (`operator.translation_sigma_m`)"
            }
            Param::PrincipalPointOffsetPx => {
                "the true principal point moved this far off the sensor centre (+u, +v by offset/√2); the operator still states the centre ± its σ"
            }
            Param::PlacementRangeFactor => {
                "every triangle and yaw-step V placement moved this many times farther from its lidar (boards stay; clutter and ground scaled alike)"
            }
            Param::NominalYawErrorDeg => {
                "a wrong drawing: every sensor's nominal yaw off by ± this (signs seeded per sensor), stated with the usual σ (`operator.drawing_error.yaw_deg`)"
            }
            Param::NominalTiltErrorDeg => {
                "a wrong drawing: every sensor's nominal roll and pitch off by ± this each, stated with the usual σ (`operator.drawing_error.tilt_deg`)"
            }
            Param::NominalTranslationErrorM => {
                "a wrong drawing: every sensor's nominal x, y and z off by ± this each, stated with the tape's σ (`operator.drawing_error.translation_m`)"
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

    /// Whether a value changes only what the operator states (the nominal rig), not what the sensors record:
    /// such a point's scans and images are those of the sweep's base, and only its manifest differs.
    pub fn nominal_only(self) -> bool {
        matches!(
            self,
            Param::NominalYawErrorDeg
                | Param::NominalTiltErrorDeg
                | Param::NominalTranslationErrorM
        )
    }

    /// Whether a value changes what the camera sees (and so needs new renders).
    pub fn changes_camera_geometry(self) -> bool {
        matches!(
            self,
            Param::BoardSlantDeg
                | Param::VApexOffsetM
                | Param::LensK1
                | Param::PrincipalPointOffsetPx
                | Param::PlacementRangeFactor
        )
    }

    /// `scenario` with this parameter at `value`.
    // Long: one match arm per sweep parameter, each a few lines; together they are the list of what a sweep
    // can change.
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
            Param::LensK1 => {
                if !(-MAX_ABS_K1..=MAX_ABS_K1).contains(&value) {
                    return Err(self.out_of_range(
                        value,
                        &format!("must lie in [-{MAX_ABS_K1}, {MAX_ABS_K1}]"),
                    ));
                }
                cameras(&mut s, &|m| m.distortion = [value, 0.0, 0.0, 0.0, 0.0])
            }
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
            Param::TranslationSigmaM => {
                if !(0.0..=MAX_TAPE_SIGMA_M).contains(&value) {
                    return Err(self.out_of_range(
                        value,
                        &format!("must be a 1σ in [0, {MAX_TAPE_SIGMA_M}] m"),
                    ));
                }
                s.operator.translation_sigma_m = value;
            }
            Param::PrincipalPointOffsetPx => {
                if value.is_nan() || value < 0.0 {
                    return Err(self.out_of_range(value, "must be a distance ≥ 0 px"));
                }
                let d = value / std::f64::consts::SQRT_2;
                for spec in &mut s.sensors {
                    let Some(m) = spec.camera.as_mut() else {
                        continue;
                    };
                    let centre = sensor_centre_px(m);
                    let pp = [centre[0] + d, centre[1] + d];
                    // Inside the image by a margin of the operator model's own 3σ draw about it.
                    let margin = 3.0 * s.operator.principal_point_sigma_px;
                    let (w, h) = (f64::from(m.width_px), f64::from(m.height_px));
                    if pp[0] + margin > w - 1.0 || pp[1] + margin > h - 1.0 {
                        return Err(self.out_of_range(
                            value,
                            &format!(
                                "moves {}'s principal point to ({:.1}, {:.1}) px, within {margin} px \
                                 (3σ of the operator's draw) of the {}×{} image's edge",
                                spec.name, pp[0], pp[1], m.width_px, m.height_px
                            ),
                        ));
                    }
                    m.principal_point_px = pp;
                }
            }
            Param::PlacementRangeFactor => {
                if !(1.0..=MAX_RANGE_FACTOR).contains(&value) {
                    return Err(self.out_of_range(
                        value,
                        &format!("must be a factor in [1, {MAX_RANGE_FACTOR}]"),
                    ));
                }
                let lidars: Vec<(String, [f64; 2])> = s
                    .lidars()
                    .map(|(spec, _)| {
                        (
                            spec.name.clone(),
                            [spec.translation_m[0], spec.translation_m[1]],
                        )
                    })
                    .collect();
                if lidars.is_empty() {
                    return Err(StressError::Sweep {
                        param: self.name().into(),
                        message: "the scenario has no lidar".into(),
                    });
                }
                for frame in &mut s.frames {
                    for t in frame.targets.iter_mut().filter(|t| t.chessboard.is_none()) {
                        let p = t.position_m;
                        let dist2 = |l: &[f64; 2]| (p[0] - l[0]).powi(2) + (p[1] - l[1]).powi(2);
                        // The lidar it is aimed at, else the nearest one.
                        let aimed = t
                            .aimed_at
                            .as_ref()
                            .and_then(|a| lidars.iter().find(|(n, _)| n == a));
                        let nearest = || {
                            lidars
                                .iter()
                                .min_by(|a, b| dist2(&a.1).total_cmp(&dist2(&b.1)))
                        };
                        if let Some((_, l)) = aimed.or_else(nearest) {
                            t.position_m = [0, 1].map(|k| l[k] + value * (p[k] - l[k]));
                        }
                    }
                }
                for c in &mut s.clutter {
                    c.translation_m[0] *= value;
                    c.translation_m[1] *= value;
                }
                s.ground.extent_m *= value;
            }
            Param::NominalYawErrorDeg
            | Param::NominalTiltErrorDeg
            | Param::NominalTranslationErrorM => {
                let max = match self {
                    Param::NominalYawErrorDeg => MAX_YAW_ERROR_DEG,
                    Param::NominalTiltErrorDeg => MAX_TILT_ERROR_DEG,
                    _ => MAX_TRANSLATION_ERROR_M,
                };
                if !(0.0..=max).contains(&value) {
                    return Err(self.out_of_range(
                        value,
                        &format!("must be a magnitude in [0, {max}] {}", self.unit()),
                    ));
                }
                let d = &mut s.operator.drawing_error;
                match self {
                    Param::NominalYawErrorDeg => d.yaw_deg = value,
                    Param::NominalTiltErrorDeg => d.tilt_deg = value,
                    _ => d.translation_m = value,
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
        // What the operator would state about this scenario must be a valid rig description too (the
        // scenario's validation does not reach the operator model).
        let drawn = operator::draw(&s, &s.operator, 0);
        if let Some(p) = drawn.nominal.problems().into_iter().next() {
            return Err(StressError::Sweep {
                param: self.name().into(),
                message: format!("{} = {value}: the operator's nominal rig: {p}", self.name()),
            });
        }
        Ok(s)
    }
}

/// Largest tape σ a `translation_sigma_m` sweep may set, metres.
pub const MAX_TAPE_SIGMA_M: f64 = 1.0;
/// Largest |k1| a `lens_k1` sweep may set.
pub const MAX_ABS_K1: f64 = 1.0;
/// Largest `placement_range_factor`.
pub const MAX_RANGE_FACTOR: f64 = 10.0;
/// Largest drawing errors the basin sweeps may set: yaw and roll/pitch (degrees), translation (metres).
pub const MAX_YAW_ERROR_DEG: f64 = 90.0;
pub const MAX_TILT_ERROR_DEG: f64 = 30.0;
pub const MAX_TRANSLATION_ERROR_M: f64 = 1.0;

/// The centre of a camera's sensor in pixels (the pixel convention of docs/conventions.md): where the operator
/// puts the nominal principal point.
pub fn sensor_centre_px(m: &crate::scenario::CameraModel) -> [f64; 2] {
    [
        (f64::from(m.width_px) - 1.0) / 2.0,
        (f64::from(m.height_px) - 1.0) / 2.0,
    ]
}

impl Param {
    fn out_of_range(self, value: f64, message: &str) -> StressError {
        StressError::Sweep {
            param: self.name().into(),
            message: format!("{message} (got {value})"),
        }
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
    fn basin_sweeps_set_the_drawing_error_within_bounds() {
        let base = LoadedScenario::load("small").unwrap().scenario;
        let s = Param::NominalYawErrorDeg.apply(&base, 25.0).unwrap();
        assert_eq!(s.operator.drawing_error.yaw_deg, 25.0);
        only_changed(&base, &s, |x| x.operator.drawing_error.yaw_deg = 25.0);
        let s = Param::NominalTiltErrorDeg.apply(&base, 5.0).unwrap();
        only_changed(&base, &s, |x| x.operator.drawing_error.tilt_deg = 5.0);
        let s = Param::NominalTranslationErrorM.apply(&base, 0.1).unwrap();
        only_changed(&base, &s, |x| x.operator.drawing_error.translation_m = 0.1);
        for (p, bad) in [
            (Param::NominalYawErrorDeg, 91.0),
            (Param::NominalTiltErrorDeg, -1.0),
            (Param::NominalTranslationErrorM, f64::NAN),
        ] {
            let e = p.apply(&base, bad).unwrap_err().to_string();
            assert!(e.contains(p.name()) && e.contains("magnitude"), "{e}");
        }
    }

    #[test]
    fn every_parameter_changes_the_scenario_and_is_validated() {
        let base = LoadedScenario::load("small").unwrap().scenario;
        for &p in ALL_PARAMS {
            let v = match p {
                Param::Placements => 1.0,
                Param::TargetReflectivity => 0.02,
                Param::LensK1 => -0.1,
                Param::PlacementRangeFactor => 2.0,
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

    /// `a` and `b` equal but for what `edit` does to a copy of `a`.
    fn only_changed(a: &Scenario, b: &Scenario, edit: impl Fn(&mut Scenario)) {
        let mut expected = a.clone();
        edit(&mut expected);
        assert_eq!(&expected, b);
    }

    #[test]
    fn the_operator_params_change_exactly_their_field() {
        let base = LoadedScenario::load("paper").unwrap().scenario;
        let s = Param::TranslationSigmaM.apply(&base, 0.03).unwrap();
        assert_eq!(s.operator.translation_sigma_m, 0.03);
        only_changed(&base, &s, |x| x.operator.translation_sigma_m = 0.03);
        // The tape σ reaches the nominal rig: drawn with it and stated with it.
        let drawn = operator::draw(&s, &s.operator, 0);
        assert!(drawn
            .nominal
            .sensors
            .iter()
            .all(|n| n.translation_sigma_m == [0.03; 3]));

        let s = Param::PrincipalPointOffsetPx.apply(&base, 10.0).unwrap();
        let (_, cam) = s.cameras().next().unwrap();
        let centre = sensor_centre_px(cam);
        let d = [0, 1].map(|k| cam.principal_point_px[k] - centre[k]);
        assert!((d[0].hypot(d[1]) - 10.0).abs() < 1e-12, "{d:?}");
        assert!((d[0] - d[1]).abs() < 1e-12 && d[0] > 0.0, "{d:?}");
        let pp = cam.principal_point_px;
        only_changed(&base, &s, |x| {
            for spec in &mut x.sensors {
                if let Some(c) = spec.camera.as_mut() {
                    c.principal_point_px = pp;
                }
            }
        });
        // The operator is not told: the nominal is still the centre, stated with the default σ.
        let drawn = operator::draw(&s, &s.operator, 0);
        let nominal = drawn
            .nominal
            .sensor("camera")
            .and_then(|c| c.camera.clone())
            .unwrap();
        assert_eq!(nominal.principal_point_px, centre);
        assert_eq!(nominal.principal_point_sigma_px, [5.0; 2]);
        assert_eq!(
            Param::PrincipalPointOffsetPx.apply(&base, 0.0).unwrap(),
            base,
            "paper's principal point is the centre"
        );

        let s = Param::LensK1.apply(&base, 0.25).unwrap();
        let (_, cam) = s.cameras().next().unwrap();
        assert_eq!(cam.distortion, [0.25, 0.0, 0.0, 0.0, 0.0]);
        let drawn = operator::draw(&s, &s.operator, 0);
        let nominal = drawn
            .nominal
            .sensor("camera")
            .and_then(|c| c.camera.clone())
            .unwrap();
        assert_eq!(nominal.distortion, [0.0; 5], "uncalibrated: stated as none");
        assert!(nominal.estimates_distortion(), "… with a σ");

        for p in [
            Param::TranslationSigmaM,
            Param::PrincipalPointOffsetPx,
            Param::PlacementRangeFactor,
            Param::LensK1,
        ] {
            assert!(!p.integer());
            assert_eq!(
                p.changes_camera_geometry(),
                p != Param::TranslationSigmaM,
                "{}",
                p.name()
            );
        }
    }

    #[test]
    fn out_of_range_values_are_rejected() {
        let base = LoadedScenario::load("paper").unwrap().scenario;
        for (p, v) in [
            (Param::TranslationSigmaM, -0.01),
            (Param::TranslationSigmaM, 2.0),
            (Param::TranslationSigmaM, f64::NAN),
            (Param::PrincipalPointOffsetPx, -1.0),
            // (359.5 + 400/√2, 287.5 + 400/√2) is outside the 720 × 576 image.
            (Param::PrincipalPointOffsetPx, 400.0),
            (Param::PlacementRangeFactor, 0.5),
            (Param::PlacementRangeFactor, 11.0),
            (Param::LensK1, 1.5),
            (Param::TargetReflectivity, -0.001),
        ] {
            let e = p.apply(&base, v).err();
            let e = e.unwrap_or_else(|| panic!("{} = {v} was accepted", p.name()));
            assert!(e.to_string().contains(p.name()), "{e}");
        }
        // The edges of the presets' grids are fine.
        for (p, v) in [
            (Param::TranslationSigmaM, 0.0),
            (Param::TranslationSigmaM, 0.05),
            (Param::PrincipalPointOffsetPx, 20.0),
            (Param::PlacementRangeFactor, 3.0),
            (Param::TargetReflectivity, 0.002),
            (Param::LensK1, -0.4),
        ] {
            p.apply(&base, v)
                .unwrap_or_else(|e| panic!("{} = {v}: {e}", p.name()));
        }
    }

    #[test]
    fn the_range_factor_moves_lidar_placements_along_their_line_and_not_the_boards() {
        let base = LoadedScenario::load("paper").unwrap().scenario;
        let s = Param::PlacementRangeFactor.apply(&base, 3.0).unwrap();
        for (fb, fs) in base.frames.iter().zip(&s.frames) {
            for (tb, ts) in fb.targets.iter().zip(&fs.targets) {
                if tb.chessboard.is_some() {
                    assert_eq!(tb, ts, "a board moved");
                    continue;
                }
                let l = base
                    .sensor(tb.aimed_at.as_deref().unwrap())
                    .unwrap()
                    .translation_m;
                let (db, ds) = (
                    [tb.position_m[0] - l[0], tb.position_m[1] - l[1]],
                    [ts.position_m[0] - l[0], ts.position_m[1] - l[1]],
                );
                for k in 0..2 {
                    assert!((ds[k] - 3.0 * db[k]).abs() < 1e-9, "{tb:?} → {ts:?}");
                }
                assert_eq!(tb.yaw_deg, ts.yaw_deg, "still facing its lidar");
            }
        }
        // The nearest triangle is 6 m from its lidar: now 18 m, the farthest V 42 m, still before the wall.
        assert_eq!(
            s.clutter[0].translation_m[0],
            3.0 * base.clutter[0].translation_m[0]
        );
        assert_eq!(s.ground.extent_m, 3.0 * base.ground.extent_m);
        assert_eq!(s.sensors, base.sensors);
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
