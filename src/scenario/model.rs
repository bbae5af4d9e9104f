//! The scenario schema (serde). Units are in the field names; angles are degrees in files.

use serde::{Deserialize, Serialize};

use crate::geometry::{PoseDeg, RigidTransform};
pub use crate::rig::{
    ChessboardTarget, SensorKind, TargetDimensions, TargetKind, TriangleTarget, VCornerTarget,
};
pub use crate::sensors::camera::ccd::CcdModel;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, written into the dataset manifest.
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub ground: Ground,
    #[serde(default)]
    pub lighting: Lighting,
    /// The rig: every sensor's name, kind, pose in the vehicle frame and model parameters.
    pub sensors: Vec<SensorSpec>,
    /// How the nominal rig handed to the solver is drawn from the truth (the operator's errors).
    #[serde(default)]
    pub operator: OperatorModel,
    /// Dimensions and materials of the three calibration targets.
    pub targets: TargetDimensions,
    /// Static background models present in every frame.
    #[serde(default)]
    pub clutter: Vec<Clutter>,
    /// One entry per captured frame: which targets stand where.
    pub frames: Vec<FrameSpec>,
}

/// The ground: the plane `z = height_m` of the vehicle frame, a square of side `extent_m` around the origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ground {
    #[serde(default)]
    pub height_m: f64,
    #[serde(default = "default_ground_extent")]
    pub extent_m: f64,
    /// Near-infrared (905 nm) diffuse reflectivity, 0–1.
    #[serde(default = "default_ground_nir")]
    pub nir_reflectivity: f64,
    /// Visible linear base colour.
    #[serde(default = "default_ground_color")]
    pub base_color: [f32; 3],
}

fn default_ground_extent() -> f64 {
    120.0
}
fn default_ground_nir() -> f64 {
    0.25
}
fn default_ground_color() -> [f32; 3] {
    [0.18, 0.17, 0.16]
}

/// Sun and sky for the camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lighting {
    /// Direction *towards* the sun: azimuth (from +x, positive to the left) and elevation, degrees.
    pub sun_azimuth_deg: f64,
    pub sun_elevation_deg: f64,
    /// Sun irradiance on a surface facing it, in arbitrary linear units (1.0 ≈ bright daylight).
    pub sun_irradiance: f64,
    /// Uniform sky (ambient) irradiance, same units.
    pub sky_irradiance: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            sun_azimuth_deg: 135.0,
            sun_elevation_deg: 40.0,
            sun_irradiance: 1.0,
            sky_irradiance: 0.35,
        }
    }
}

/// One sensor of the rig. `translation_m` / `rotation_deg` are the pose `vehicle_from_sensor`
/// (sensor frame x forward, y left, z up; `R = Rz(yaw)·Ry(pitch)·Rx(roll)`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    pub name: String,
    pub kind: SensorKind,
    pub translation_m: [f64; 3],
    /// `[roll, pitch, yaw]` in degrees.
    pub rotation_deg: [f64; 3],
    /// Model parameters when `kind = "lidar"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lidar: Option<LidarModel>,
    /// Model parameters when `kind = "camera"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraModel>,
    /// What the operator states about this sensor, where it differs from what the scenario's operator-error
    /// model ([`OperatorModel`]) would draw: any quantity the solver is given, each with its σ. This, never
    /// the true values above, is what the solver is told.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<NominalSpec>,
}

/// A sensor's nominal values as the operator states them; every field optional. An absent value is drawn by
/// the scenario's [`OperatorModel`] (docs/scenario.md): translation = truth + tape error, rotation = the
/// design angles `[0, 0, yaw rounded]`, focal length = the lens marking, principal point = the sensor centre,
/// distortion = 0, pixel pitch, layer elevations and range accuracy = the datasheet's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct NominalSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_m: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_sigma_m: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_deg: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_sigma_deg: Option<[f64; 3]>,
    /// Camera: the lens marking and its σ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_sigma_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub principal_point_px: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub principal_point_sigma_px: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<[f64; 5]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion_sigma: Option<[f64; 5]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixel_pitch_um: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixel_pitch_sigma_um: Option<[f64; 2]>,
    /// Lidar: the datasheet's layer elevations, their σ, and its range accuracy (1σ).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layers_elevation_deg: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layers_elevation_sigma_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_accuracy_m: Option<f64>,
}

/// How the operator's knowledge is drawn from the truth (seeded by the dataset seed): a tape-measured rig, a
/// datasheet and a lens marking. The defaults are the `paper` preset's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorModel {
    /// 1σ of the tape per axis: the nominal translation is the truth plus N(0, σ²) per axis, stated with σ.
    pub translation_sigma_m: f64,
    /// The design mounting angles are the true roll, pitch and yaw rounded to this step, degrees (a lidar
    /// tilted 1.4° by its bracket is drawn level, one yawed 42.6° at 45°).
    pub rotation_rounding_deg: f64,
    /// Stated 1σ of the design angles `[roll, pitch, yaw]`, degrees.
    pub rotation_sigma_deg: [f64; 3],
    /// The lens marking is the true focal length rounded to this step, mm; stated with `focal_sigma_mm`.
    pub focal_rounding_mm: f64,
    pub focal_sigma_mm: f64,
    /// The true principal point is drawn N(0, σ²) per axis from the camera's `principal_point_px`; the nominal
    /// is the sensor centre, stated with this σ (whatever offset the scenario itself puts the point at: the
    /// operator is not told it).
    pub principal_point_sigma_px: f64,
    /// Stated 1σ of `[k1, k2, p1, p2, k3]` about a nominal of 0 for a lens that has distortion (the datasheet
    /// gives none); a distortion-free lens is stated as 0 with σ 0.
    pub distortion_sigma: [f64; 5],
    /// The lidar datasheet's range accuracy (1σ), metres (the IBEO LUX states 0.1 m).
    pub lidar_range_accuracy_m: f64,
    /// 1σ of each true layer elevation about the datasheet's, degrees (drawn; stated with this σ).
    pub layer_elevation_sigma_deg: f64,
    /// A perfect operator: every nominal translation, principal point, distortion and layer elevation is the
    /// truth (the rotation is still the design's and the focal length the lens marking). For comparisons
    /// only; `rigcal generate --perfect-operator` sets it, and the manifest records it.
    pub perfect: bool,
    /// A drawing that is wrong: gross errors on top of the tape and the design angles, which the operator does
    /// not know of (the σ stated stay the usual ones). Zero by default; the basin sweeps of `rigcal stress`
    /// set it.
    #[serde(skip_serializing_if = "DrawingError::is_none")]
    pub drawing_error: DrawingError,
}

/// Gross errors of the drawing the nominal rig is read from: a bracket mounted the wrong way, a sensor
/// re-fitted after a repair, a drawing never updated. Each sensor's error has these magnitudes, with signs
/// drawn per sensor and axis from the dataset seed (so one seed's rig is off in a mix of directions), on a
/// sensor's stated `nominal` as on a drawn one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DrawingError {
    /// Every sensor's nominal yaw off by ± this, degrees.
    pub yaw_deg: f64,
    /// Every sensor's nominal roll and pitch off by ± this each, degrees.
    pub tilt_deg: f64,
    /// Every sensor's nominal x, y and z off by ± this each, metres.
    pub translation_m: f64,
}

impl DrawingError {
    pub fn is_none(&self) -> bool {
        *self == Self::default()
    }
}

impl Default for OperatorModel {
    fn default() -> Self {
        Self {
            translation_sigma_m: 0.01,
            rotation_rounding_deg: 5.0,
            rotation_sigma_deg: [2.0, 2.0, 2.5],
            focal_rounding_mm: 0.5,
            focal_sigma_mm: 0.25,
            principal_point_sigma_px: 5.0,
            distortion_sigma: [0.3, 0.3, 0.005, 0.005, 0.3],
            lidar_range_accuracy_m: 0.1,
            layer_elevation_sigma_deg: 0.0,
            perfect: false,
            drawing_error: DrawingError::default(),
        }
    }
}

impl OperatorModel {
    /// The perfect operator of [`Self::perfect`], with stated σ of 1 mm and 0.5 px.
    pub fn perfect() -> Self {
        Self {
            translation_sigma_m: 0.001,
            principal_point_sigma_px: 0.5,
            layer_elevation_sigma_deg: 0.0,
            perfect: true,
            ..Self::default()
        }
    }
}

impl SensorSpec {
    pub fn pose(&self) -> PoseDeg {
        PoseDeg {
            translation_m: self.translation_m,
            rotation_deg: self.rotation_deg,
        }
    }

    pub fn vehicle_from_sensor(&self) -> RigidTransform {
        self.pose().to_transform()
    }
}

/// A multi-layer scanning lidar (defaults: IBEO LUX-like). Azimuth is measured in the sensor frame from +x,
/// positive to the left; elevation positive up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarModel {
    /// Centre elevation of each layer, degrees, bottom first. The layer index in the PCD is the position here.
    pub layers_elevation_deg: Vec<f64>,
    /// Full beam divergence across the scan (vertical), degrees.
    pub vertical_divergence_deg: f64,
    /// Full beam divergence along the scan (horizontal), degrees.
    pub horizontal_divergence_deg: f64,
    /// Scan field, degrees (the LUX: −50 … +35 on the left-hand mount, mirrored on the right).
    pub azimuth_min_deg: f64,
    pub azimuth_max_deg: f64,
    /// Angular step between beams, degrees.
    pub azimuth_step_deg: f64,
    /// Sub-rays traced across the beam footprint (horizontal × vertical). `--ideal` traces one.
    pub sub_rays_horizontal: u32,
    pub sub_rays_vertical: u32,
    /// At most this many echoes per beam, nearest first.
    pub max_echoes: u32,
    /// Sub-ray hits closer than this in range merge into one echo, metres.
    pub echo_separation_m: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// 1σ of the Gaussian range noise, metres.
    pub range_noise_sigma_m: f64,
    /// Range resolution, metres (0 = none).
    pub range_quantization_m: f64,
    /// Detection threshold: a Lambertian target of this reflectivity, filling the beam at normal incidence,
    /// is detected out to `detection_range_m`. The threshold on echo power is `detection_reflectivity /
    /// detection_range_m²`, so darker targets drop out nearer.
    pub detection_reflectivity: f64,
    pub detection_range_m: f64,
    /// Probability that an otherwise detected echo is lost.
    pub dropout_probability: f64,
    /// Consecutive scans recorded per frame while the targets stand still (the LUX scans at 12.5 Hz, so 10
    /// is 0.8 s; the `paper` preset records 25). Each scan draws its own noise; the solver averages them beam
    /// by beam.
    pub scans_per_frame: u32,
}

impl Default for LidarModel {
    fn default() -> Self {
        Self {
            layers_elevation_deg: vec![-1.2, -0.4, 0.4, 1.2],
            vertical_divergence_deg: 0.8,
            horizontal_divergence_deg: 0.08,
            azimuth_min_deg: -50.0,
            azimuth_max_deg: 35.0,
            azimuth_step_deg: 0.25,
            sub_rays_horizontal: 3,
            sub_rays_vertical: 7,
            max_echoes: 3,
            echo_separation_m: 0.4,
            min_range_m: 0.3,
            max_range_m: 200.0,
            range_noise_sigma_m: 0.03,
            range_quantization_m: 0.04,
            detection_reflectivity: 0.1,
            detection_range_m: 50.0,
            dropout_probability: 0.001,
            scans_per_frame: 1,
        }
    }
}

impl LidarModel {
    /// Number of beams per layer: `azimuth_min_deg + k·azimuth_step_deg` for k in 0..n, up to `azimuth_max_deg`.
    pub fn beams_per_layer(&self) -> usize {
        ((self.azimuth_max_deg - self.azimuth_min_deg) / self.azimuth_step_deg + 1e-9).floor()
            as usize
            + 1
    }

    /// Azimuth of beam `k` in degrees.
    pub fn beam_azimuth_deg(&self, k: usize) -> f64 {
        self.azimuth_min_deg + k as f64 * self.azimuth_step_deg
    }

    /// The same model with every imperfection switched off (`--ideal`; one scan per frame, as repeats would be
    /// identical).
    pub fn idealised(&self) -> Self {
        Self {
            sub_rays_horizontal: 1,
            sub_rays_vertical: 1,
            range_noise_sigma_m: 0.0,
            range_quantization_m: 0.0,
            dropout_probability: 0.0,
            detection_reflectivity: 0.0,
            scans_per_frame: 1,
            ..self.clone()
        }
    }
}

/// A pinhole CCD camera. Intrinsics as the paper's: focal length `f`, pixel pitch (dy horizontal, dz vertical),
/// principal point (u0, v0) in pixels (pixel convention of docs/conventions.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraModel {
    pub width_px: u32,
    pub height_px: u32,
    pub focal_mm: f64,
    /// `[dy, dz]`: horizontal and vertical pixel pitch in micrometres (non-square on a PAL CCD).
    pub pixel_pitch_um: [f64; 2],
    pub principal_point_px: [f64; 2],
    /// Brown–Conrady `[k1, k2, p1, p2, k3]` (all zero = none).
    pub distortion: [f64; 5],
    /// Supersamples per pixel, area-integrated like a CCD pixel.
    pub samples_per_pixel: u32,
    /// The CCD sensor (noise, fixed patterns, smear, gamma, …); docs/camera.md.
    #[serde(default)]
    pub ccd: CcdModel,
}

impl Default for CameraModel {
    fn default() -> Self {
        Self {
            width_px: 720,
            height_px: 576,
            focal_mm: 6.0,
            // 1/3-inch CCD (4.8 mm × 3.6 mm) read out as 720 × 576 PAL.
            pixel_pitch_um: [4800.0 / 720.0, 3600.0 / 576.0],
            principal_point_px: [359.5, 287.5],
            distortion: [0.0; 5],
            samples_per_pixel: 64,
            ccd: CcdModel::default(),
        }
    }
}

/// Samples per pixel of an `--ideal` render at least: the area integral's sampling error is an imperfection too
/// (at 64 its corner bias, ≈ 0.004 px, moved the joint fit's camera pitch by 0.005° through the principal point's
/// row; at 256, 0.002°).
pub const IDEAL_MIN_SAMPLES_PER_PIXEL: u32 = 256;

impl CameraModel {
    /// The same model for an `--ideal` dataset: at least [`IDEAL_MIN_SAMPLES_PER_PIXEL`] samples per pixel (the
    /// CCD's noise is switched off where the image is exposed).
    pub fn idealised(&self) -> Self {
        Self {
            samples_per_pixel: self.samples_per_pixel.max(IDEAL_MIN_SAMPLES_PER_PIXEL),
            ..self.clone()
        }
    }

    /// Focal length in horizontal pixels, `f / dy`.
    pub fn fx_px(&self) -> f64 {
        self.focal_mm * 1000.0 / self.pixel_pitch_um[0]
    }

    /// Focal length in vertical pixels, `f / dz`.
    pub fn fy_px(&self) -> f64 {
        self.focal_mm * 1000.0 / self.pixel_pitch_um[1]
    }
}

/// A static model: a glTF file (relative to the scenario file) or `builtin:NAME` (see `rigcal assets`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Clutter {
    pub model: String,
    pub translation_m: [f64; 3],
    #[serde(default)]
    pub rotation_deg: [f64; 3],
    /// Overrides the NIR reflectivity the model's materials carry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nir_reflectivity: Option<f64>,
}

impl Clutter {
    pub fn vehicle_from_model(&self) -> RigidTransform {
        PoseDeg {
            translation_m: self.translation_m,
            rotation_deg: self.rotation_deg,
        }
        .to_transform()
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameSpec {
    #[serde(default)]
    pub targets: Vec<TargetPlacement>,
}

/// One target standing on the ground. `position_m` is the `[x, y]` of its reference point in the vehicle
/// frame (triangle: base midpoint; V: the apex edge); `yaw_deg` the heading of its local +x axis
/// (triangle: along the base from one base corner to the other; V: from the apex towards the sensor).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetPlacement {
    /// Ground-truth id of this target in the frame (≥ 1; the PCD `target` field, 0 is background).
    pub id: u32,
    pub kind: TargetKind,
    pub position_m: [f64; 2],
    pub yaw_deg: f64,
    /// The sensor this placement is meant for (what the operator would note in the capture log).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aimed_at: Option<String>,
    /// A chessboard carried above a V target's apex.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chessboard: Option<ChessboardMount>,
}

/// The chessboard's id and the yaw of its face normal (the direction it faces), vehicle frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChessboardMount {
    pub id: u32,
    pub yaw_deg: f64,
}
