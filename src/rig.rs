//! The rig description: what an operator knows before calibrating, and how well.
//!
//! This is the solver's whole view of the rig — each sensor's nominal pose (a drawing, a tape measure), its
//! datasheet (a lidar's layer elevations, beam divergences and range accuracy; a camera's lens marking, pixel
//! pitch, principal point and distortion) and the stated 1σ of every quantity, plus the target dimensions.
//! It holds nothing of the simulator: no sub-rays, no true noise, no CCD, no samples per pixel. `solve` reads
//! only this (through `dataset::RecordedDataset`), so a real recording described the same way calibrates the
//! same way; `generate` draws it from the truth with an operator's errors (`scenario::OperatorModel`).
//!
//! Units are in the field names; angles are degrees in files. A σ of 0 means "known exactly" (the solver then
//! holds that quantity fixed); every σ is a 1σ, per axis where the quantity has axes.

use serde::{Deserialize, Serialize};

use crate::geometry::{PoseDeg, RigidTransform};
use crate::validate::{Collector, Problem, Problems, MAX_TRANSLATION_M};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    Lidar,
    Camera,
}

impl SensorKind {
    pub fn as_str(self) -> &'static str {
        match self {
            SensorKind::Lidar => "lidar",
            SensorKind::Camera => "camera",
        }
    }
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

/// A multi-layer lidar as its datasheet describes it. Azimuth is measured in the sensor frame from +x,
/// positive to the left; elevation positive up. A field left out of a file is the IBEO LUX datasheet's
/// ([`LidarDatasheet::default`]; the scan field is the left-hand mount's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarDatasheet {
    /// Centre elevation of each layer, degrees, bottom first (the PCD `layer` indexes this list).
    pub layers_elevation_deg: Vec<f64>,
    /// 1σ of each layer's elevation about its datasheet value, degrees.
    pub layers_elevation_sigma_deg: f64,
    /// Full beam divergence across (vertical) and along (horizontal) the scan, degrees.
    pub vertical_divergence_deg: f64,
    pub horizontal_divergence_deg: f64,
    /// Scan field and angular step between beams, degrees.
    pub azimuth_min_deg: f64,
    pub azimuth_max_deg: f64,
    pub azimuth_step_deg: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Range accuracy as the datasheet states it (1σ of one return), metres. The solver measures the noise
    /// from the data; this bounds its first guess.
    pub range_accuracy_m: f64,
    /// Range resolution (the reported step), metres; 0 = continuous.
    pub range_resolution_m: f64,
    /// Two echoes of one beam closer in range than this are reported as one, metres.
    pub echo_separation_m: f64,
}

impl Default for LidarDatasheet {
    /// The IBEO LUX datasheet: four layers 0.8° apart, 0.8° × 0.08° beams, 0.25° steps over −50° … +35°
    /// (the left-hand mount), 0.3–200 m, accuracy 10 cm, resolution 4 cm, echoes 0.4 m apart.
    fn default() -> Self {
        Self {
            layers_elevation_deg: vec![-1.2, -0.4, 0.4, 1.2],
            layers_elevation_sigma_deg: 0.0,
            vertical_divergence_deg: 0.8,
            horizontal_divergence_deg: 0.08,
            azimuth_min_deg: -50.0,
            azimuth_max_deg: 35.0,
            azimuth_step_deg: 0.25,
            min_range_m: 0.3,
            max_range_m: 200.0,
            range_accuracy_m: 0.1,
            range_resolution_m: 0.04,
            echo_separation_m: 0.4,
        }
    }
}

impl LidarDatasheet {
    /// Beam index of an azimuth on the datasheet's grid.
    pub fn beam_index(&self, azimuth_deg: f64) -> i64 {
        ((azimuth_deg - self.azimuth_min_deg) / self.azimuth_step_deg).round() as i64
    }

    /// Azimuth of beam `k`, degrees.
    pub fn beam_azimuth_deg(&self, k: i64) -> f64 {
        self.azimuth_min_deg + k as f64 * self.azimuth_step_deg
    }

    /// Number of beams per layer: `azimuth_min_deg + k·azimuth_step_deg` for k in 0..n, up to `azimuth_max_deg`.
    pub fn beams_per_layer(&self) -> usize {
        ((self.azimuth_max_deg - self.azimuth_min_deg) / self.azimuth_step_deg + 1e-9).floor()
            as usize
            + 1
    }
}

/// A camera as its datasheet and lens marking describe it, each quantity with its 1σ. The pixel pitch's σ and
/// the distortion (with its σ) may be left out of a file: 0 (known exactly, no distortion).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDatasheet {
    pub width_px: u32,
    pub height_px: u32,
    /// The lens marking, millimetres, and its 1σ.
    pub focal_mm: f64,
    pub focal_sigma_mm: f64,
    /// `[dy, dz]`: horizontal and vertical pixel pitch, micrometres, and their 1σ (a PAL frame grabber's
    /// sampling clock sets the effective horizontal pitch).
    pub pixel_pitch_um: [f64; 2],
    #[serde(default)]
    pub pixel_pitch_sigma_um: [f64; 2],
    /// Principal point `[cx, cy]`, pixels ((0, 0) = centre of the top-left pixel), and its 1σ per axis.
    pub principal_point_px: [f64; 2],
    pub principal_point_sigma_px: [f64; 2],
    /// Brown–Conrady `[k1, k2, p1, p2, k3]` and their 1σ; a σ of 0 holds that term at its value.
    #[serde(default)]
    pub distortion: [f64; 5],
    #[serde(default)]
    pub distortion_sigma: [f64; 5],
}

impl CameraDatasheet {
    /// Nominal focal length in horizontal pixels, `f / dy`.
    pub fn fx_px(&self) -> f64 {
        self.focal_mm * 1000.0 / self.pixel_pitch_um[0]
    }

    /// Nominal focal length in vertical pixels, `f / dz`.
    pub fn fy_px(&self) -> f64 {
        self.focal_mm * 1000.0 / self.pixel_pitch_um[1]
    }

    /// 1σ of `[fx, fy]` in pixels: the focal length's and the pitch's relative errors combined.
    pub fn focal_sigma_px(&self) -> [f64; 2] {
        let rel_f = self.focal_sigma_mm / self.focal_mm;
        [0, 1].map(|k| {
            let rel_p = self.pixel_pitch_sigma_um[k] / self.pixel_pitch_um[k];
            let f = if k == 0 { self.fx_px() } else { self.fy_px() };
            f * rel_f.hypot(rel_p)
        })
    }

    /// Whether the operator leaves any distortion term to be estimated.
    pub fn estimates_distortion(&self) -> bool {
        self.distortion_sigma.iter().any(|s| *s > 0.0)
    }

    /// The sensor's centre in pixels: where a centred principal point lies.
    pub fn sensor_centre_px(&self) -> [f64; 2] {
        [
            (f64::from(self.width_px) - 1.0) / 2.0,
            (f64::from(self.height_px) - 1.0) / 2.0,
        ]
    }
}

/// One sensor as the operator knows it: nominal `vehicle_from_sensor` with its 1σ, and its datasheet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorDescription {
    pub name: String,
    pub kind: SensorKind,
    pub translation_m: [f64; 3],
    pub translation_sigma_m: [f64; 3],
    /// `[roll, pitch, yaw]`, degrees, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`, and their 1σ.
    pub rotation_deg: [f64; 3],
    pub rotation_sigma_deg: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lidar: Option<LidarDatasheet>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraDatasheet>,
}

impl SensorDescription {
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

/// What the operator knows before calibrating: every sensor, the target dimensions and the ground.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigDescription {
    pub sensors: Vec<SensorDescription>,
    pub targets: TargetDimensions,
    /// Height of the ground plane in the vehicle frame (z), metres: the targets stand on it.
    pub ground_height_m: f64,
}

/// A field of a rig description that is out of range, by its path (`sensors[1].camera.focal_mm`).
pub type RigError = Problem;

/// Most beams per layer a datasheet may describe (the scan field over the azimuth step).
pub const MAX_BEAMS_PER_LAYER: f64 = 100_000.0;

impl RigDescription {
    pub fn sensor(&self, name: &str) -> Option<&SensorDescription> {
        self.sensors.iter().find(|s| s.name == name)
    }

    /// Every problem of the description, each naming its field (empty when it is valid).
    pub fn problems(&self) -> Vec<Problem> {
        let mut v = Collector::new();
        if self.sensors.is_empty() {
            v.fail("sensors", "must list at least one sensor");
        }
        v.bounded(
            "ground_height_m",
            &[self.ground_height_m],
            MAX_TRANSLATION_M,
        );
        v.unique_names(
            self.sensors.iter().map(|s| s.name.as_str()),
            |i| format!("sensors[{i}].name"),
            "sensor name",
        );
        for (i, s) in self.sensors.iter().enumerate() {
            let f = format!("sensors[{i}]");
            v.pose(&f, &s.translation_m, &s.rotation_deg);
            v.ranges(
                &format!("{f}.translation_sigma_m"),
                &s.translation_sigma_m,
                0.0,
                10.0,
            );
            v.ranges(
                &format!("{f}.rotation_sigma_deg"),
                &s.rotation_sigma_deg,
                0.0,
                180.0,
            );
            match (s.kind, &s.lidar, &s.camera) {
                (SensorKind::Lidar, Some(l), None) => check_lidar(&mut v, &format!("{f}.lidar"), l),
                (SensorKind::Camera, None, Some(c)) => {
                    check_camera(&mut v, &format!("{f}.camera"), c)
                }
                (kind, _, _) => v.fail(
                    f.clone(),
                    format!(
                        "is a {} (`kind`) and must carry exactly its `{}` datasheet",
                        kind.as_str(),
                        kind.as_str()
                    ),
                ),
            }
        }
        check_targets(&mut v, &self.targets);
        v.into_problems()
    }

    /// [`RigDescription::problems`] as one error naming `file`, the fields under `prefix` (`nominal`).
    pub fn validate(&self, file: &str, prefix: &str) -> Result<(), Problems> {
        let mut v = Collector::new();
        v.extend(prefix, self.problems());
        v.finish(file)
    }
}

/// The target dimensions: positive sizes, reflectivities and colours in [0, 1].
pub fn check_targets(v: &mut Collector, t: &TargetDimensions) {
    v.range_above("targets.triangle.base_m", t.triangle.base_m, 0.0, 100.0);
    v.range_above("targets.triangle.height_m", t.triangle.height_m, 0.0, 100.0);
    v.range(
        "targets.triangle.nir_reflectivity",
        t.triangle.nir_reflectivity,
        0.0,
        1.0,
    );
    v.ranges(
        "targets.triangle.base_color",
        &t.triangle.base_color.map(f64::from),
        0.0,
        1.0,
    );
    v.range_above(
        "targets.v_corner.face_width_m",
        t.v_corner.face_width_m,
        0.0,
        100.0,
    );
    v.range_above("targets.v_corner.height_m", t.v_corner.height_m, 0.0, 100.0);
    v.range(
        "targets.v_corner.opening_deg",
        t.v_corner.opening_deg,
        10.0,
        170.0,
    );
    v.range(
        "targets.v_corner.nir_reflectivity",
        t.v_corner.nir_reflectivity,
        0.0,
        1.0,
    );
    v.ranges(
        "targets.v_corner.base_color",
        &t.v_corner.base_color.map(f64::from),
        0.0,
        1.0,
    );
    let c = &t.chessboard;
    for (k, n) in c.inner_corners.iter().enumerate() {
        v.count(
            &format!("targets.chessboard.inner_corners[{k}]"),
            u64::from(*n),
            2,
            64,
        );
    }
    v.range_above("targets.chessboard.square_m", c.square_m, 0.0, 10.0);
    v.range("targets.chessboard.margin_m", c.margin_m, 0.0, 10.0);
    v.range_above(
        "targets.chessboard.centre_height_m",
        c.centre_height_m,
        0.0,
        100.0,
    );
    v.range(
        "targets.chessboard.nir_reflectivity_white",
        c.nir_reflectivity_white,
        0.0,
        1.0,
    );
    v.range(
        "targets.chessboard.nir_reflectivity_black",
        c.nir_reflectivity_black,
        0.0,
        1.0,
    );
}

/// A lidar's scan field: `azimuth_min_deg < azimuth_max_deg` within ±180°, a step in (0, 10] that makes at
/// most [`MAX_BEAMS_PER_LAYER`] beams; `layers`: 1–256 elevations within ±45°; ranges `0 ≤ min < max`.
/// Shared by the datasheet (here) and the simulator's model (`scenario`).
pub struct ScanField<'a> {
    pub layers_elevation_deg: &'a [f64],
    pub azimuth_min_deg: f64,
    pub azimuth_max_deg: f64,
    pub azimuth_step_deg: f64,
    pub vertical_divergence_deg: f64,
    pub horizontal_divergence_deg: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    pub echo_separation_m: f64,
}

impl ScanField<'_> {
    pub fn check(&self, v: &mut Collector, f: &str) {
        let layers = self.layers_elevation_deg;
        if layers.is_empty() || layers.len() > 256 {
            v.fail(
                format!("{f}.layers_elevation_deg"),
                format!("must list 1–256 layers (got {})", layers.len()),
            );
        }
        for (i, e) in layers.iter().enumerate() {
            v.range(&format!("{f}.layers_elevation_deg[{i}]"), *e, -45.0, 45.0);
        }
        v.range(
            &format!("{f}.vertical_divergence_deg"),
            self.vertical_divergence_deg,
            0.0,
            10.0,
        );
        v.range(
            &format!("{f}.horizontal_divergence_deg"),
            self.horizontal_divergence_deg,
            0.0,
            10.0,
        );
        let (lo, hi, step) = (
            self.azimuth_min_deg,
            self.azimuth_max_deg,
            self.azimuth_step_deg,
        );
        v.range(&format!("{f}.azimuth_min_deg"), lo, -180.0, 180.0);
        v.range(&format!("{f}.azimuth_max_deg"), hi, -180.0, 180.0);
        if hi <= lo {
            v.fail(
                format!("{f}.azimuth_max_deg"),
                format!("must be greater than azimuth_min_deg ({hi} ≤ {lo})"),
            );
        }
        v.range_above(&format!("{f}.azimuth_step_deg"), step, 0.0, 10.0);
        if step.is_finite() && step > 0.0 && hi > lo && (hi - lo) / step > MAX_BEAMS_PER_LAYER {
            v.fail(
                format!("{f}.azimuth_step_deg"),
                format!(
                    "makes {} beams per layer over {lo} … {hi}°, more than {MAX_BEAMS_PER_LAYER}",
                    crate::validate::num(((hi - lo) / step).floor() + 1.0)
                ),
            );
        }
        v.range(&format!("{f}.min_range_m"), self.min_range_m, 0.0, 1000.0);
        v.range_above(&format!("{f}.max_range_m"), self.max_range_m, 0.0, 10_000.0);
        if self.max_range_m <= self.min_range_m {
            v.fail(
                format!("{f}.max_range_m"),
                format!(
                    "must be greater than min_range_m ({} ≤ {})",
                    self.max_range_m, self.min_range_m
                ),
            );
        }
        v.range(
            &format!("{f}.echo_separation_m"),
            self.echo_separation_m,
            0.0,
            100.0,
        );
    }
}

fn check_lidar(v: &mut Collector, f: &str, l: &LidarDatasheet) {
    ScanField {
        layers_elevation_deg: &l.layers_elevation_deg,
        azimuth_min_deg: l.azimuth_min_deg,
        azimuth_max_deg: l.azimuth_max_deg,
        azimuth_step_deg: l.azimuth_step_deg,
        vertical_divergence_deg: l.vertical_divergence_deg,
        horizontal_divergence_deg: l.horizontal_divergence_deg,
        min_range_m: l.min_range_m,
        max_range_m: l.max_range_m,
        echo_separation_m: l.echo_separation_m,
    }
    .check(v, f);
    v.range(
        &format!("{f}.layers_elevation_sigma_deg"),
        l.layers_elevation_sigma_deg,
        0.0,
        10.0,
    );
    v.range(
        &format!("{f}.range_accuracy_m"),
        l.range_accuracy_m,
        0.0,
        10.0,
    );
    v.range(
        &format!("{f}.range_resolution_m"),
        l.range_resolution_m,
        0.0,
        10.0,
    );
}

/// Image sizes 16–16384 px, the sizes the renderer and the readers accept.
pub const IMAGE_SIZE_PX: [u32; 2] = [16, 16384];

fn check_camera(v: &mut Collector, f: &str, c: &CameraDatasheet) {
    for (name, n) in [("width_px", c.width_px), ("height_px", c.height_px)] {
        v.count(
            &format!("{f}.{name}"),
            u64::from(n),
            u64::from(IMAGE_SIZE_PX[0]),
            u64::from(IMAGE_SIZE_PX[1]),
        );
    }
    v.range_above(&format!("{f}.focal_mm"), c.focal_mm, 0.0, 1000.0);
    v.range(&format!("{f}.focal_sigma_mm"), c.focal_sigma_mm, 0.0, 100.0);
    for (i, p) in c.pixel_pitch_um.iter().enumerate() {
        v.range_above(&format!("{f}.pixel_pitch_um[{i}]"), *p, 0.0, 1000.0);
    }
    v.ranges(
        &format!("{f}.pixel_pitch_sigma_um"),
        &c.pixel_pitch_sigma_um,
        0.0,
        100.0,
    );
    // Inside the image (checked against a valid image size only: a width of 0 is named above).
    v.principal_point(
        &format!("{f}.principal_point_px"),
        &c.principal_point_px,
        [c.width_px, c.height_px],
        IMAGE_SIZE_PX,
    );
    v.ranges(
        &format!("{f}.principal_point_sigma_px"),
        &c.principal_point_sigma_px,
        0.0,
        1000.0,
    );
    v.bounded(&format!("{f}.distortion"), &c.distortion, 10.0);
    v.ranges(
        &format!("{f}.distortion_sigma"),
        &c.distortion_sigma,
        0.0,
        10.0,
    );
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn lidar() -> LidarDatasheet {
        LidarDatasheet::default()
    }

    #[test]
    fn a_lidar_datasheet_left_out_is_the_lux_and_a_camera_needs_its_lens() {
        let l: LidarDatasheet =
            serde_json::from_str(r#"{"azimuth_min_deg": -35, "azimuth_max_deg": 50}"#)
                .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((l.azimuth_min_deg, l.range_accuracy_m), (-35.0, 0.1));
        let e = serde_json::from_str::<CameraDatasheet>(r#"{"width_px": 720, "height_px": 576}"#)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("focal_mm"), "{e}");
    }

    /// The `paper` preset's targets.
    pub(crate) fn targets() -> TargetDimensions {
        crate::scenario::rigs::paper_targets()
    }

    #[test]
    fn the_test_targets_are_the_paper_presets() {
        let paper = crate::scenario::LoadedScenario::load("paper").map(|l| l.scenario.targets);
        assert_eq!(paper.ok(), Some(targets()));
    }

    pub(crate) fn camera() -> CameraDatasheet {
        CameraDatasheet {
            width_px: 720,
            height_px: 576,
            focal_mm: 6.0,
            focal_sigma_mm: 0.25,
            pixel_pitch_um: [4800.0 / 720.0, 3600.0 / 576.0],
            pixel_pitch_sigma_um: [0.0; 2],
            principal_point_px: [359.5, 287.5],
            principal_point_sigma_px: [5.0; 2],
            distortion: [0.0; 5],
            distortion_sigma: [0.0; 5],
        }
    }

    fn rig() -> RigDescription {
        RigDescription {
            sensors: vec![SensorDescription {
                name: "lidar_left".into(),
                kind: SensorKind::Lidar,
                translation_m: [3.5, 0.8, 0.5],
                translation_sigma_m: [0.01; 3],
                rotation_deg: [0.0, 0.0, 45.0],
                rotation_sigma_deg: [2.0, 2.0, 2.5],
                lidar: Some(lidar()),
                camera: None,
            }],
            targets: targets(),
            ground_height_m: 0.0,
        }
    }

    #[test]
    fn a_valid_rig_has_no_problems() {
        assert_eq!(rig().problems(), vec![]);
    }

    #[test]
    fn every_bad_field_is_named() {
        let mut r = rig();
        r.sensors[0].translation_m[1] = 1e308;
        r.sensors[0].translation_sigma_m[2] = -0.01;
        if let Some(l) = r.sensors[0].lidar.as_mut() {
            l.azimuth_step_deg = 0.0;
        }
        r.sensors.push(r.sensors[0].clone());
        r.sensors[1].kind = SensorKind::Camera;
        let fields: Vec<String> = r.problems().into_iter().map(|p| p.field).collect();
        for f in [
            "sensors[0].translation_m[1]",
            "sensors[0].translation_sigma_m[2]",
            "sensors[0].lidar.azimuth_step_deg",
            "sensors[1].name",
            "sensors[1]",
        ] {
            assert!(fields.iter().any(|g| g == f), "{f} not in {fields:?}");
        }
    }

    #[test]
    fn focal_sigma_in_pixels_combines_lens_and_pitch() {
        let c = CameraDatasheet {
            width_px: 720,
            height_px: 576,
            focal_mm: 6.0,
            focal_sigma_mm: 0.06,
            pixel_pitch_um: [6.0, 6.0],
            pixel_pitch_sigma_um: [0.06, 0.0],
            principal_point_px: [359.5, 287.5],
            principal_point_sigma_px: [5.0; 2],
            distortion: [0.0; 5],
            distortion_sigma: [0.0; 5],
        };
        let [sx, sy] = c.focal_sigma_px();
        assert!((sx - 1000.0 * 0.01 * 2f64.sqrt()).abs() < 1e-9, "{sx}");
        assert!((sy - 10.0).abs() < 1e-9, "{sy}");
        assert_eq!(c.sensor_centre_px(), [359.5, 287.5]);
        assert!(!c.estimates_distortion());
    }
}
