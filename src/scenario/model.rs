//! The scenario schema (serde). Units are in the field names; angles are degrees in files.

use serde::{Deserialize, Serialize};

use crate::geometry::{PoseDeg, RigidTransform};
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    Lidar,
    Camera,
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
    /// What the operator knows before calibrating (design drawings, the lens marking). This, never the
    /// true pose above, is what the solver is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<NominalSpec>,
}

/// Nominal (design) values of a sensor. Omitted fields default to: translation = the true translation (the
/// paper assumes translations are measured), rotation = `[0, 0, yaw rounded to 5°]`, focal length = the
/// true focal length rounded to 0.5 mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct NominalSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_m: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_deg: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_mm: Option<f64>,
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

    /// The nominal pose handed to the solver (see [`NominalSpec`]).
    pub fn nominal_pose(&self) -> PoseDeg {
        let n = self.nominal.clone().unwrap_or_default();
        PoseDeg {
            translation_m: n.translation_m.unwrap_or(self.translation_m),
            rotation_deg: n.rotation_deg.unwrap_or([
                0.0,
                0.0,
                (self.rotation_deg[2] / 5.0).round() * 5.0,
            ]),
        }
    }

    /// The nominal focal length (the lens marking), for cameras.
    pub fn nominal_focal_mm(&self) -> Option<f64> {
        let cam = self.camera.as_ref()?;
        Some(
            self.nominal
                .as_ref()
                .and_then(|n| n.focal_mm)
                .unwrap_or((cam.focal_mm * 2.0).round() / 2.0),
        )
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetDimensions {
    pub triangle: TriangleTarget,
    pub v_corner: VCornerTarget,
    pub chessboard: ChessboardTarget,
}

/// Target 1: a vertical triangle, base `base_m` (w_c) on the ground, apex `height_m` (h_c) above its midpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriangleTarget {
    pub base_m: f64,
    pub height_m: f64,
    pub nir_reflectivity: f64,
    pub base_color: [f32; 3],
}

/// Target 2: two flat vertical faces of width `face_width_m` meeting at a vertical edge with `opening_deg`
/// between them; the edge (the apex) points towards the sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VCornerTarget {
    pub face_width_m: f64,
    pub height_m: f64,
    pub opening_deg: f64,
    pub nir_reflectivity: f64,
    pub base_color: [f32; 3],
}

/// Target 3: a chessboard with `inner_corners = [columns, rows]` inner corners, squares of `square_m`,
/// a white margin, mounted above target 2's apex with its centre `centre_height_m` above the ground.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChessboardTarget {
    pub inner_corners: [u32; 2],
    pub square_m: f64,
    pub margin_m: f64,
    pub centre_height_m: f64,
    pub nir_reflectivity_white: f64,
    pub nir_reflectivity_black: f64,
}

impl ChessboardTarget {
    /// Board width and height in metres, margin included.
    pub fn size_m(&self) -> [f64; 2] {
        [
            (self.inner_corners[0] + 1) as f64 * self.square_m + 2.0 * self.margin_m,
            (self.inner_corners[1] + 1) as f64 * self.square_m + 2.0 * self.margin_m,
        ]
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetKind {
    Triangle,
    VCorner,
    Chessboard,
}

impl TargetKind {
    pub fn as_str(self) -> &'static str {
        match self {
            TargetKind::Triangle => "triangle",
            TargetKind::VCorner => "v_corner",
            TargetKind::Chessboard => "chessboard",
        }
    }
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
