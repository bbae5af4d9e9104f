//! `rigcal verify`: compares a calibration with the dataset's ground truth, gathering every violation before
//! failing once (like rerun's `rrd verify`), and draws the paper's pictures (fig. 21–23).
//!
//! Reads `calibration.json` through [`crate::calibration::read`] (shared with `export`), which checks it against
//! the dataset's rig — only `sensors[].{name, translation_m, rotation_deg}` are required (intrinsics absent are
//! taken from the camera model) — so a calibration made by any tool in that shape can be verified.

pub mod draw;
pub mod errors;
pub mod figures;
pub mod html;
pub mod residuals;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::DVec3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::dataset::{
    self, pcd, DatasetError, FrameLabels, GroundTruthRig, Manifest, SensorRecord,
};
use crate::geometry::RigidTransform;
use crate::pinhole::Intrinsics;
use crate::rig::SensorDescription;
use crate::rig::{SensorKind, TargetKind};

#[derive(Debug, Error)]
pub enum VerifyError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Pass/fail thresholds (`rigcal verify --help` shows the flags): relative errors, heights and intrinsics
/// against fixed tolerances, absolute errors against the calibration's own stated σ.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Tolerances {
    /// Rotation of every sensor pair's relative pose (total angle), degrees.
    pub relative_rotation_deg: f64,
    /// Translation of every sensor pair's relative pose (vector norm), metres.
    pub relative_translation_m: f64,
    /// Every sensor's height (z), metres.
    pub height_m: f64,
    /// Focal-length error of the camera, percent.
    pub focal_pct: f64,
    /// RMS of every lidar's target returns in the camera image, estimated vs true calibration, pixels.
    pub overlay_rms_px: f64,
    /// RMS reprojection error of the ground-truth corners with the gauge removed, estimated vs true camera,
    /// pixels.
    pub reprojection_rms_px: f64,
    /// Absolute errors (each sensor's pose, the gauge) within this many of the calibration's stated 1σ (only
    /// where it states one).
    pub absolute_sigmas: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            relative_rotation_deg: DEFAULT_RELATIVE_ROTATION_TOLERANCE_DEG,
            relative_translation_m: DEFAULT_RELATIVE_TRANSLATION_TOLERANCE_M,
            height_m: DEFAULT_HEIGHT_TOLERANCE_M,
            focal_pct: DEFAULT_FOCAL_TOLERANCE_PCT,
            overlay_rms_px: DEFAULT_OVERLAY_TOLERANCE_PX,
            reprojection_rms_px: DEFAULT_REPROJECTION_TOLERANCE_PX,
            absolute_sigmas: DEFAULT_ABSOLUTE_SIGMAS,
        }
    }
}

pub const DEFAULT_RELATIVE_ROTATION_TOLERANCE_DEG: f64 = 0.02;
pub const DEFAULT_RELATIVE_TRANSLATION_TOLERANCE_M: f64 = 0.003;
pub const DEFAULT_HEIGHT_TOLERANCE_M: f64 = 0.003;
pub const DEFAULT_FOCAL_TOLERANCE_PCT: f64 = 0.5;
pub const DEFAULT_OVERLAY_TOLERANCE_PX: f64 = 0.2;
pub const DEFAULT_REPROJECTION_TOLERANCE_PX: f64 = 0.1;
pub const DEFAULT_ABSOLUTE_SIGMAS: f64 = 3.0;

/// `calibration.json` as verify reads it: the one reader shared with `export` (`crate::calibration`).
pub use crate::calibration::{CalibratedSensor, CalibrationFile};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SensorErrors {
    pub name: String,
    pub kind: SensorKind,
    /// Estimated minus true `[roll, pitch, yaw]`, degrees.
    pub rotation_error_deg: [f64; 3],
    /// Angle of `R_trueᵀ · R_est`, degrees.
    pub rotation_error_total_deg: f64,
    /// Norm of the translation error, metres.
    pub translation_error_m: f64,
    /// Estimated minus true `[x, y, z]`, metres (z: the height).
    pub translation_error_xyz_m: [f64; 3],
    /// `[x, y, z, roll, pitch, yaw]` errors over the calibration's stated 1σ (when it states them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normalised: Option<[f64; 6]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_error_pct: Option<f64>,
}

/// The components of [`SensorErrors::normalised`] judged against the stated 1σ: `x, y, roll, pitch, yaw`. The
/// height (`z`) has a tolerance of its own ([`Tolerances::height_m`]) and is judged by it alone: its 1σ is
/// often a few hundredths of a millimetre (the boards' known height fixes the camera's), and a second,
/// 3σ-wide test of it would fail a 0.1 mm height on an honest σ, one height in 370 by chance. Its
/// σ's honesty is a statistic over many seeds (`cargo bench --bench joint -- calibration`), not a verdict on one.
pub const SIGMA_JUDGED_AXES: [usize; 5] = [0, 1, 3, 4, 5];
/// Names of the six [`SensorErrors::normalised`] components.
pub const NORMALISED_AXES: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

impl SensorErrors {
    /// The worst `|error / stated 1σ|` over [`SIGMA_JUDGED_AXES`] (infinite where one is NaN); None where the
    /// calibration states no σ.
    pub fn worst_judged_sigma(&self) -> Option<f64> {
        self.normalised
            .map(|z| worst_abs(SIGMA_JUDGED_AXES.iter().map(|&k| z[k])))
    }
}

/// The largest `|z|` of `values`, infinite where one is NaN (an error over a stated σ of 0); 0 for none.
pub fn worst_abs(values: impl IntoIterator<Item = f64>) -> f64 {
    values
        .into_iter()
        .map(|v| if v.is_nan() { f64::INFINITY } else { v.abs() })
        .fold(0.0, f64::max)
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PixelStats {
    pub count: usize,
    pub rms_px: f64,
    pub max_px: f64,
}

impl PixelStats {
    fn from_errors(e: &[f64]) -> Self {
        if e.is_empty() {
            return Self::default();
        }
        Self {
            count: e.len(),
            rms_px: (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt(),
            max_px: e.iter().cloned().fold(0.0, f64::max),
        }
    }
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct DetectorStats {
    pub boards_labelled: usize,
    pub boards_detected: usize,
    pub mean_px: f64,
    pub rms_px: f64,
    pub max_px: f64,
}

/// The detector's error on every labelled board of `camera` (image `<camera>.png` beside the labels). An
/// image that cannot be read is named in `unreadable` (and its boards measured nowhere).
fn detector_stats(
    frames: &[FrameData],
    camera: &str,
    unreadable: &mut Vec<String>,
) -> Option<DetectorStats> {
    let mut stats = DetectorStats::default();
    let mut errors = Vec::new();
    for f in frames {
        let png = f.dir.join(format!("{camera}.png"));
        let img = match image::open(&png) {
            Ok(img) => img,
            Err(e) => {
                unreadable.push(format!("{}: {e}", png.display()));
                continue;
            }
        };
        let img = img.to_luma8();
        for t in f
            .labels
            .targets
            .iter()
            .filter(|t| t.kind == TargetKind::Chessboard)
        {
            let Some(label) = t.cameras.get(camera) else {
                continue;
            };
            let Ok(label) =
                serde_json::from_value::<crate::sensors::camera::ChessboardLabel>(label.clone())
            else {
                continue;
            };
            if !label.visible.iter().all(|&v| v) {
                continue;
            }
            let truth: Vec<[f64; 2]> = label.corners_px.iter().flatten().copied().collect();
            let (lo, hi) = truth
                .iter()
                .fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), p| {
                    (
                        [lo[0].min(p[0]), lo[1].min(p[1])],
                        [hi[0].max(p[0]), hi[1].max(p[1])],
                    )
                });
            stats.boards_labelled += 1;
            let hint = crate::solve::chessboard::RoiHint {
                centre_px: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0],
                size_px: [(hi[0] - lo[0]) * 1.6 + 20.0, (hi[1] - lo[1]) * 1.6 + 20.0],
            };
            let Ok(Some(found)) =
                crate::solve::chessboard::detect_with_hint(&img, label.grid, hint)
            else {
                continue;
            };
            if found.corners_px.len() != truth.len() {
                continue;
            }
            stats.boards_detected += 1;
            // The board is symmetric under a half turn: compare in whichever order matches.
            let dist =
                |a: &[f64; 2], b: &[f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            let direct: Vec<f64> = found
                .corners_px
                .iter()
                .zip(&truth)
                .map(|(a, b)| dist(a, b))
                .collect();
            let flipped: Vec<f64> = found
                .corners_px
                .iter()
                .rev()
                .zip(&truth)
                .map(|(a, b)| dist(a, b))
                .collect();
            errors.extend(
                if direct.iter().sum::<f64>() <= flipped.iter().sum::<f64>() {
                    direct
                } else {
                    flipped
                },
            );
        }
    }
    if stats.boards_labelled == 0 {
        return None;
    }
    if !errors.is_empty() {
        let p = PixelStats::from_errors(&errors);
        stats.mean_px = errors.iter().sum::<f64>() / errors.len() as f64;
        stats.rms_px = p.rms_px;
        stats.max_px = p.max_px;
    }
    Some(stats)
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct VerifyReport {
    pub dataset: PathBuf,
    pub calibration: PathBuf,
    pub has_ground_truth: bool,
    pub tolerances: Tolerances,
    /// Absolute errors of each sensor (gauge included).
    pub sensors: Vec<SensorErrors>,
    /// Relative errors of every sensor pair.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pairs: Vec<errors::PairErrors>,
    /// The gauge's error (the rig's x, y and heading), against the calibration's stated σ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gauge: Option<errors::GaugeErrors>,
    /// Ground-truth chessboard corners projected with the estimated camera, the gauge removed, vs the true one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reprojection: Option<PixelStats>,
    /// The same with the gauge left in (absolute).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reprojection_absolute: Option<PixelStats>,
    /// The solver's chessboard detector on each `camera.png` against the labels' `corners_px` (visible corners).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector: Option<DetectorStats>,
    /// Every lidar's target returns projected into the camera with the estimated vs the true calibration.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub lidar_to_camera: BTreeMap<String, PixelStats>,
    /// Every lidar's target returns carried into each other lidar's frame with the estimated vs the true
    /// calibration (`"a → b"`), metres.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub lidar_to_lidar: BTreeMap<String, PixelStats>,
    /// How well the calibrated rig explains the data (no ground truth needed; [`residuals`]).
    #[serde(default)]
    pub residuals: Vec<crate::solve::ResidualGroup>,
    /// The 1σ the calibration reports per sensor (when its method estimates them).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub uncertainty: BTreeMap<String, crate::solve::SensorUncertainty>,
    /// What of the residuals could not be computed, and why.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub residual_notes: Vec<String>,
    /// Warnings the calibration carried.
    pub calibration_warnings: Vec<serde_json::Value>,
    /// Of those, the nominal values the data contradict (`nominal_contradicted`): what to re-measure.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub nominal_contradicted: Vec<serde_json::Value>,
    /// Sensors the calibration marks not calibrated, with its reasons: no error is measured for them (their
    /// pose is not a result), and each is a violation.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub not_calibrated: BTreeMap<String, Vec<String>>,
    /// Calibrated sensors with fields the method took from the nominal (`from_nominal`: `paper`'s and
    /// `exact`'s translations). They are measured like any other; a violation they carry says it is the
    /// nominal's error, not the method's.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub from_nominal: BTreeMap<String, Vec<String>>,
    pub violations: Vec<String>,
    /// The raster pictures (PNG): every lidar-on-camera overlay, then every lidar's before/after top view.
    pub pictures: Vec<PathBuf>,
    /// The top views again as SVG (`<lidar>_before_after.svg` beside its PNG): what `index.html` shows.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub vector_pictures: Vec<PathBuf>,
}

impl VerifyReport {
    pub fn passed(&self) -> bool {
        self.violations.is_empty()
    }
}

fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

/// The nominal camera's intrinsics (its datasheet, never the truth) with whatever the calibration estimated in
/// their place.
pub fn intrinsics_with(nominal: &SensorDescription, est: &CalibratedSensor) -> Option<Intrinsics> {
    let cam = nominal.camera.as_ref()?;
    let mut k = Intrinsics::from_datasheet(cam);
    if let (Some(fx), Some(fy)) = (est.fx_px, est.fy_px) {
        k.fx = fx;
        k.fy = fy;
    }
    if let Some([cx, cy]) = est.principal_point_px {
        k.cx = cx;
        k.cy = cy;
    }
    if let Some(d) = est.distortion {
        k.distortion = d;
    }
    Some(k)
}

struct FrameData {
    dir: PathBuf,
    labels: FrameLabels,
    /// Each lidar's scan, read once (a lidar without a readable scan in this frame is absent).
    scans: BTreeMap<String, Vec<pcd::PcdPoint>>,
}

/// Each lidar's scan in the frame directory `dir` (a lidar whose scan cannot be read is left out).
/// The frame's scans by lidar. A lidar without a scan file in the frame (not simulated, not recorded) is
/// left out and named in `missing`; a scan file that cannot be read is an error naming it.
fn read_scans<'a>(
    dir: &Path,
    lidars: impl Iterator<Item = &'a str>,
    missing: &mut Vec<String>,
) -> Result<BTreeMap<String, Vec<pcd::PcdPoint>>, DatasetError> {
    let mut scans = BTreeMap::new();
    for name in lidars {
        let path = dir.join(format!("{name}.pcd"));
        if !path.exists() {
            missing.push(format!("{}/{name}.pcd", dir.display()));
            continue;
        }
        scans.insert(name.to_string(), pcd::read(&path)?);
    }
    Ok(scans)
}

fn lidar_names(sensors: &[SensorRecord]) -> impl Iterator<Item = &str> {
    sensors
        .iter()
        .filter(|s| s.kind == SensorKind::Lidar)
        .map(|s| s.name.as_str())
}

/// Verifies `calibration` against the ground truth of `dataset_dir`, writing pictures into `out_dir`.
pub fn verify(
    dataset_dir: &Path,
    calibration_path: &Path,
    tolerances: &Tolerances,
    out_dir: &Path,
) -> Result<VerifyReport, VerifyError> {
    let manifest: Manifest = dataset::read_manifest(dataset_dir)?;
    // Checked against the dataset's rig: no duplicated or unknown sensor, kinds as the rig's, values bounded.
    let calibration = crate::calibration::read(calibration_path, &manifest.nominal)?;
    // A sensor the solve could not determine is reported as such, and measured nowhere below.
    let not_calibrated: BTreeMap<String, Vec<String>> =
        calibration.not_calibrated().into_iter().collect();
    let calibration = CalibrationFile {
        sensors: calibration
            .sensors
            .into_iter()
            .filter(|s| s.calibrated)
            .collect(),
        ..calibration
    };
    std::fs::create_dir_all(out_dir).map_err(|source| VerifyError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let mut report = new_report(
        dataset_dir,
        calibration_path,
        &manifest,
        &calibration,
        tolerances,
        not_calibrated,
    );
    let (rows, notes) = residuals::residuals(
        dataset_dir,
        calibration_path,
        &calibration,
        &manifest.nominal,
    );
    report.residuals = rows;
    report.residual_notes = notes;
    let Some(truth) = manifest.ground_truth.clone() else {
        report.pictures = overlays_without_truth(dataset_dir, &manifest, &calibration, out_dir)?;
        return Ok(report);
    };
    let mut missing = Vec::new();
    let frames: Vec<FrameData> = dataset::list_frames(dataset_dir)?
        .into_iter()
        .map(|(_, dir)| {
            let labels = dataset::read_json(&dir.join(dataset::LABELS_FILE))?;
            let scans = read_scans(&dir, lidar_names(&truth.sensors), &mut missing)?;
            Ok(FrameData { dir, labels, scans })
        })
        .collect::<Result<_, DatasetError>>()?;
    if !missing.is_empty() {
        report.residual_notes.push(format!(
            "{} scan file(s) missing, measured without them: {}",
            missing.len(),
            missing.join(", ")
        ));
    }
    let posed = sensor_errors(&mut report, &truth, &calibration, tolerances);
    let without_gauge = pair_and_gauge_errors(&mut report, &posed, &calibration, tolerances);
    report.lidar_to_lidar = lidar_to_lidar(&frames, &posed);
    let views = CameraViews {
        frames: &frames,
        truth: &truth,
        manifest: &manifest,
        calibration: &calibration,
        without_gauge: &without_gauge,
        tolerances,
        out_dir,
    };
    for cam_truth in truth
        .sensors
        .iter()
        .filter(|s| s.kind == SensorKind::Camera)
    {
        camera_errors(&mut report, &views, cam_truth)?;
    }
    for (png, svg) in pictures::lidar_before_after(&frames, &manifest, &calibration, out_dir)? {
        report.pictures.push(png);
        report.vector_pictures.push(svg);
    }
    Ok(report)
}

/// The report before anything is measured: what the calibration says of itself, and the sensors it could
/// not calibrate as violations.
fn new_report(
    dataset_dir: &Path,
    calibration_path: &Path,
    manifest: &Manifest,
    calibration: &CalibrationFile,
    tolerances: &Tolerances,
    not_calibrated: BTreeMap<String, Vec<String>>,
) -> VerifyReport {
    VerifyReport {
        dataset: dataset_dir.to_path_buf(),
        calibration: calibration_path.to_path_buf(),
        has_ground_truth: manifest.ground_truth.is_some(),
        tolerances: tolerances.clone(),
        sensors: Vec::new(),
        pairs: Vec::new(),
        gauge: None,
        reprojection: None,
        reprojection_absolute: None,
        detector: None,
        lidar_to_camera: BTreeMap::new(),
        lidar_to_lidar: BTreeMap::new(),
        residuals: Vec::new(),
        uncertainty: residuals::uncertainties(calibration_path),
        residual_notes: Vec::new(),
        calibration_warnings: calibration.warnings.clone(),
        nominal_contradicted: calibration
            .warnings
            .iter()
            .filter(|w| w.get("warning").and_then(|v| v.as_str()) == Some(NOMINAL_CONTRADICTED))
            .cloned()
            .collect(),
        violations: not_calibrated
            .iter()
            .map(|(name, why)| {
                if why.is_empty() {
                    format!("{name}: not calibrated")
                } else {
                    format!("{name}: not calibrated ({})", why.join("; "))
                }
            })
            .collect(),
        not_calibrated,
        from_nominal: calibration.from_nominal().into_iter().collect(),
        pictures: Vec::new(),
        vector_pictures: Vec::new(),
    }
}

impl VerifyReport {
    /// `" (… the nominal …)"` naming those of `sensors` whose `field` is the nominal standing in for an
    /// estimate, else `""`: appended to a violation that value carries.
    fn nominal_note(&self, sensors: &[&str], field: &str) -> String {
        let named: Vec<&str> = sensors
            .iter()
            .copied()
            .filter(|n| {
                self.from_nominal
                    .get(*n)
                    .is_some_and(|f| f.iter().any(|f| f == field))
            })
            .collect();
        if named.is_empty() {
            String::new()
        } else {
            format!(
                " ({} {field}: the nominal, which the method does not estimate)",
                named.join(" and ")
            )
        }
    }
}

/// Absolute per-sensor errors (gauge included), against the stated σ where there is one; the
/// `(name, estimated, true)` poses of the sensors the calibration holds.
fn sensor_errors(
    report: &mut VerifyReport,
    truth: &GroundTruthRig,
    calibration: &CalibrationFile,
    tolerances: &Tolerances,
) -> Vec<(String, RigidTransform, RigidTransform)> {
    let mut posed = Vec::new();
    for t in &truth.sensors {
        let Some(est) = calibration.sensors.iter().find(|s| s.name == t.name) else {
            if !report.not_calibrated.contains_key(&t.name) {
                report
                    .violations
                    .push(format!("{}: not in the calibration", t.name));
            }
            continue;
        };
        let true_pose = t.pose().to_transform();
        let est_pose = est.vehicle_from_sensor();
        posed.push((t.name.clone(), est_pose, true_pose));
        let rotation_error_deg =
            [0, 1, 2].map(|i| wrap_deg(est.rotation_deg[i] - t.rotation_deg[i]));
        let dt = est_pose.translation - true_pose.translation;
        let focal_error_pct = match (t.camera.as_ref(), est.fx_px) {
            (Some(cam), Some(fx)) => Some((fx / cam.fx_px() - 1.0) * 100.0),
            _ => None,
        };
        if dt.z.abs() > tolerances.height_m {
            let note = report.nominal_note(&[&t.name], "translation_m");
            report.violations.push(format!(
                "{}: height error {:+.4} m exceeds {} m{note}",
                t.name, dt.z, tolerances.height_m
            ));
        }
        if let Some(f) = focal_error_pct {
            if f.abs() > tolerances.focal_pct {
                report.violations.push(format!(
                    "{}: focal error {f:+.3} % exceeds {} %",
                    t.name, tolerances.focal_pct
                ));
            }
        }
        let normalised = est.uncertainty.as_ref().map(|u| {
            let e = [dt.x, dt.y, dt.z];
            let mut z = [0.0; 6];
            for k in 0..3 {
                z[k] = e[k] / u.translation_m[k];
                z[k + 3] = rotation_error_deg[k] / u.rotation_deg[k];
            }
            z
        });
        if let Some(z) = &normalised {
            report
                .violations
                .extend(sigma_violations(&t.name, z, tolerances.absolute_sigmas));
        }
        report.sensors.push(SensorErrors {
            name: t.name.clone(),
            kind: t.kind,
            rotation_error_deg,
            rotation_error_total_deg: errors::angle_deg(
                &(true_pose.rotation.transpose() * est_pose.rotation),
            ),
            translation_error_m: dt.length(),
            translation_error_xyz_m: dt.to_array(),
            normalised,
            focal_error_pct,
        });
    }
    posed
}

/// The violations of one sensor's absolute errors `z` (over its stated 1σ, [`SensorErrors::normalised`]):
/// every one of [`SIGMA_JUDGED_AXES`] beyond `sigmas`, or NaN.
fn sigma_violations(name: &str, z: &[f64; 6], sigmas: f64) -> Vec<String> {
    SIGMA_JUDGED_AXES
        .iter()
        .filter(|&&k| z[k].is_nan() || z[k].abs() > sigmas)
        .map(|&k| {
            format!(
                "{name}: absolute {} error is {:+.2}σ of its stated uncertainty, beyond {sigmas}σ",
                NORMALISED_AXES[k], z[k]
            )
        })
        .collect()
}

/// Relative errors of every pair and the gauge's; each sensor's estimated pose with the gauge removed.
fn pair_and_gauge_errors(
    report: &mut VerifyReport,
    posed: &[(String, RigidTransform, RigidTransform)],
    calibration: &CalibrationFile,
    tolerances: &Tolerances,
) -> BTreeMap<String, RigidTransform> {
    report.pairs = errors::pair_errors(posed, &calibration.relative);
    for p in &report.pairs {
        if p.rotation_error_total_deg > tolerances.relative_rotation_deg {
            report.violations.push(format!(
                "{} ↔ {}: relative rotation error {:.4}° exceeds {}°",
                p.parent, p.child, p.rotation_error_total_deg, tolerances.relative_rotation_deg
            ));
        }
        if p.translation_error_norm_m > tolerances.relative_translation_m {
            let note = report.nominal_note(&[&p.parent, &p.child], "translation_m");
            report.violations.push(format!(
                "{} ↔ {}: relative translation error {:.4} m exceeds {} m{note}",
                p.parent, p.child, p.translation_error_norm_m, tolerances.relative_translation_m
            ));
        }
    }
    let est_poses: Vec<RigidTransform> = posed.iter().map(|p| p.1).collect();
    let true_poses: Vec<RigidTransform> = posed.iter().map(|p| p.2).collect();
    report.gauge = errors::gauge_errors(&est_poses, &true_poses, calibration.gauge.clone());
    if let Some(z) = report
        .gauge
        .as_ref()
        .and_then(errors::GaugeErrors::normalised)
    {
        for (k, v) in z.iter().enumerate() {
            if v.is_nan() || v.abs() > tolerances.absolute_sigmas {
                report.violations.push(format!(
                    "gauge: {} error is {v:+.2}σ of its stated uncertainty, beyond {}σ",
                    ["x", "y", "heading"][k],
                    tolerances.absolute_sigmas
                ));
            }
        }
    }
    posed
        .iter()
        .map(|p| p.0.clone())
        .zip(errors::remove_gauge(&est_poses, &true_poses))
        .collect()
}

/// What [`camera_errors`] measures each camera against.
struct CameraViews<'a> {
    frames: &'a [FrameData],
    truth: &'a GroundTruthRig,
    manifest: &'a Manifest,
    calibration: &'a CalibrationFile,
    without_gauge: &'a BTreeMap<String, RigidTransform>,
    tolerances: &'a Tolerances,
    out_dir: &'a Path,
}

/// One camera: ground-truth corners under the estimated vs the true camera, the detector against the
/// labels, every lidar's returns in the image; its overlay pictures.
fn camera_errors(
    report: &mut VerifyReport,
    v: &CameraViews<'_>,
    cam_truth: &SensorRecord,
) -> Result<(), VerifyError> {
    let CameraViews {
        frames,
        truth,
        manifest,
        calibration,
        without_gauge,
        tolerances,
        out_dir,
    } = *v;
    let Some(est) = calibration
        .sensors
        .iter()
        .find(|s| s.name == cam_truth.name)
    else {
        return Ok(());
    };
    let Some(cam_nominal) = manifest.nominal.sensor(&cam_truth.name) else {
        report.violations.push(format!(
            "{}: not in the dataset's nominal rig",
            cam_truth.name
        ));
        return Ok(());
    };
    let (Some(k_true), Some(k_est)) = (
        cam_truth.camera.as_ref().map(Intrinsics::from_model),
        intrinsics_with(cam_nominal, est),
    ) else {
        return Ok(());
    };
    let (pose_true, pose_est) = (cam_truth.pose().to_transform(), est.vehicle_from_sensor());
    let image_size = cam_truth.camera.as_ref().map_or([0.0; 2], |m| {
        [f64::from(m.width_px), f64::from(m.height_px)]
    });
    let pose_relative = without_gauge
        .get(&cam_truth.name)
        .copied()
        .unwrap_or(pose_est);
    let corners_of = |pose_est: &RigidTransform| {
        let mut errors = Vec::new();
        for f in frames {
            for t in f
                .labels
                .targets
                .iter()
                .filter(|t| t.kind == TargetKind::Chessboard)
            {
                for p in &t.key_points_in_vehicle {
                    let p = DVec3::from_array(*p);
                    if let (Some(a), Some(b)) = (
                        k_true.project_vehicle(&pose_true, p),
                        k_est.project_vehicle(pose_est, p),
                    ) {
                        errors.push((a[0] - b[0]).hypot(a[1] - b[1]));
                    }
                }
            }
        }
        (!errors.is_empty()).then(|| PixelStats::from_errors(&errors))
    };
    if let Some(stats) = corners_of(&pose_relative) {
        if stats.rms_px > tolerances.reprojection_rms_px {
            report.violations.push(format!(
                "{}: ground-truth corners reproject with {:.3} px RMS (gauge removed), above {} px",
                cam_truth.name, stats.rms_px, tolerances.reprojection_rms_px
            ));
        }
        report.reprojection = Some(stats);
    }
    report.reprojection_absolute = corners_of(&pose_est);
    let mut unreadable = Vec::new();
    report.detector = detector_stats(frames, &cam_truth.name, &mut unreadable);
    if !unreadable.is_empty() {
        report.residual_notes.push(format!(
            "{} camera image(s) could not be read, their boards measured nowhere: {}",
            unreadable.len(),
            unreadable.join("; ")
        ));
    }
    for lidar_truth in truth.sensors.iter().filter(|s| s.kind == SensorKind::Lidar) {
        let Some(lidar_est) = calibration
            .sensors
            .iter()
            .find(|s| s.name == lidar_truth.name)
        else {
            continue;
        };
        let (l_true, l_est) = (
            lidar_truth.pose().to_transform(),
            lidar_est.vehicle_from_sensor(),
        );
        let mut errs = Vec::new();
        for f in frames {
            let Some(points) = f.scans.get(&lidar_truth.name) else {
                continue;
            };
            for p in points.iter().filter(|p| p.target != 0) {
                let q = DVec3::new(p.x, p.y, p.z);
                // Only where the true camera sees the return: outside the image (or beyond the true lens's
                // field, where its polynomial folds back into the image) a distortion is extrapolated, not
                // calibrated.
                if let (Some(a), Some(b)) = (
                    k_true.project_vehicle(&pose_true, l_true.transform_point(q)),
                    k_est.project_vehicle(&pose_est, l_est.transform_point(q)),
                ) {
                    if in_image(a, image_size) {
                        errs.push((a[0] - b[0]).hypot(a[1] - b[1]));
                    }
                }
            }
        }
        if !errs.is_empty() {
            let stats = PixelStats::from_errors(&errs);
            if stats.rms_px > tolerances.overlay_rms_px {
                report.violations.push(format!(
                    "{} returns in {}: {:.3} px RMS off where the true calibration puts them, above {} px",
                    lidar_truth.name, cam_truth.name, stats.rms_px, tolerances.overlay_rms_px
                ));
            }
            report
                .lidar_to_camera
                .insert(lidar_truth.name.clone(), stats);
        } else {
            // A tolerance that could not be measured is not met: a verdict of PASS says every one was.
            report.violations.push(format!(
                "{} returns in {}: the overlay was not measured — no target return of {} falls in the true \
                 image (its scans are missing, or see no target the camera sees)",
                lidar_truth.name, cam_truth.name, lidar_truth.name
            ));
        }
    }
    let with_board: Vec<&FrameData> = frames
        .iter()
        .filter(|f| {
            f.labels
                .targets
                .iter()
                .any(|t| t.kind == TargetKind::Chessboard)
        })
        .collect();
    let lidars: Vec<&str> = lidar_names(&truth.sensors).collect();
    report.pictures.extend(pictures::camera_overlays(
        &with_board,
        &lidars,
        calibration,
        &manifest.nominal,
        cam_nominal,
        &k_est,
        out_dir,
    )?);
    Ok(())
}

/// Whether pixel `uv` lies in an image of `size` = `[width, height]` (pixel centres at integers).
fn in_image(uv: [f64; 2], size: [f64; 2]) -> bool {
    (-0.5..size[0] - 0.5).contains(&uv[0]) && (-0.5..size[1] - 0.5).contains(&uv[1])
}

/// The warning a contradicted prior gives (`solve::Warning::NominalContradicted`).
pub const NOMINAL_CONTRADICTED: &str = "nominal_contradicted";

/// Every lidar's target returns of every frame carried into each other lidar's frame with the estimated and
/// with the true calibration (`posed`: name, estimated, true `vehicle_from_lidar`): how far apart, metres.
fn lidar_to_lidar(
    frames: &[FrameData],
    posed: &[(String, RigidTransform, RigidTransform)],
) -> BTreeMap<String, PixelStats> {
    let mut out = BTreeMap::new();
    for (a, ea, ta) in posed {
        for (b, eb, tb) in posed.iter().filter(|p| &p.0 != a) {
            let (est, truth) = (eb.inverse().then(ea), tb.inverse().then(ta));
            let mut d = Vec::new();
            for f in frames {
                let Some(points) = f.scans.get(a) else {
                    continue;
                };
                if !f.scans.contains_key(b) {
                    continue;
                }
                for p in points.iter().filter(|p| p.target != 0) {
                    let q = DVec3::new(p.x, p.y, p.z);
                    d.push((est.transform_point(q) - truth.transform_point(q)).length());
                }
            }
            if !d.is_empty() {
                out.insert(format!("{a} → {b}"), PixelStats::from_errors(&d));
            }
        }
    }
    out
}

/// Without ground truth: every lidar's returns on each camera's image of every frame whose capture log has a
/// board (fig. 23), with the calibration — the picture to judge a real rig's calibration by eye.
fn overlays_without_truth(
    dataset_dir: &Path,
    manifest: &Manifest,
    calibration: &CalibrationFile,
    out_dir: &Path,
) -> Result<Vec<PathBuf>, VerifyError> {
    let log: dataset::CaptureLog = dataset::read_capture_log(
        &dataset_dir.join(dataset::CAPTURE_LOG_FILE),
        &manifest.nominal,
    )?;
    let board_frames: std::collections::BTreeSet<usize> = log
        .frames
        .iter()
        .filter(|f| f.targets.iter().any(|t| t.chessboard_id.is_some()))
        .map(|f| f.frame)
        .collect();
    let sensors = &manifest.nominal.sensors;
    let frames: Vec<FrameData> = dataset::list_frames(dataset_dir)?
        .into_iter()
        .filter(|(i, _)| board_frames.contains(i))
        .map(|(frame, dir)| {
            // Pictures only: a frame without one lidar's scan shows the others'.
            let scans = read_scans(
                &dir,
                sensors
                    .iter()
                    .filter(|s| s.kind == SensorKind::Lidar)
                    .map(|s| s.name.as_str()),
                &mut Vec::new(),
            )?;
            Ok(FrameData {
                dir,
                labels: FrameLabels {
                    frame,
                    seed: 0,
                    targets: Vec::new(),
                },
                scans,
            })
        })
        .collect::<Result<_, DatasetError>>()?;
    let refs: Vec<&FrameData> = frames.iter().collect();
    let mut out = Vec::new();
    for cam in sensors.iter().filter(|s| s.kind == SensorKind::Camera) {
        let Some(est) = calibration.sensors.iter().find(|s| s.name == cam.name) else {
            continue;
        };
        let Some(k) = intrinsics_with(cam, est) else {
            continue;
        };
        let lidars: Vec<&str> = sensors
            .iter()
            .filter(|s| s.kind == SensorKind::Lidar)
            .map(|s| s.name.as_str())
            .collect();
        out.extend(pictures::camera_overlays(
            &refs,
            &lidars,
            calibration,
            &manifest.nominal,
            cam,
            &k,
            out_dir,
        )?);
    }
    Ok(out)
}

mod pictures {
    use super::*;
    use crate::rig::RigDescription;
    use image::RgbImage;
    use std::collections::HashSet;

    fn figure_error(path: &Path) -> impl Fn(crate::plot::PlotError) -> VerifyError + '_ {
        move |e| VerifyError::Input {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }

    /// The paper's fig. 21–22: each lidar's target returns of every frame in the vehicle frame, top view, with
    /// the nominal pose (before calibration) and the calibrated pose (after), the ground-truth target outlines
    /// drawn over them (`figures::TopView`). Writes `<lidar>_before_after.png` and `.svg`; returns both paths.
    pub fn lidar_before_after(
        frames: &[FrameData],
        manifest: &Manifest,
        calibration: &CalibrationFile,
        out_dir: &Path,
    ) -> Result<Vec<(PathBuf, PathBuf)>, VerifyError> {
        let mut out = Vec::new();
        for nominal in manifest
            .nominal
            .sensors
            .iter()
            .filter(|s| s.kind == SensorKind::Lidar)
        {
            let Some(est) = calibration.sensors.iter().find(|s| s.name == nominal.name) else {
                continue;
            };
            let before = nominal.pose().to_transform();
            let after = est.vehicle_from_sensor();
            // The view: every target this lidar hit, plus a margin.
            let mut lo = DVec3::splat(f64::INFINITY);
            let mut hi = DVec3::splat(f64::NEG_INFINITY);
            let mut outlines = Vec::new();
            let mut shown = Vec::new();
            for f in frames {
                let mut hit = false;
                for t in f
                    .labels
                    .targets
                    .iter()
                    .filter(|t| t.lidar_returns.contains_key(&nominal.name))
                {
                    hit = true;
                    for p in &t.key_points_in_vehicle {
                        lo = lo.min(DVec3::from_array(*p));
                        hi = hi.max(DVec3::from_array(*p));
                    }
                    let k = &t.key_points_in_vehicle;
                    let xy = |i: usize| k.get(i).map(|p| [p[0], p[1]]);
                    let segs = match t.kind {
                        TargetKind::Triangle => vec![(xy(0), xy(1))],
                        TargetKind::VCorner => vec![(xy(0), xy(2)), (xy(0), xy(3))],
                        TargetKind::Chessboard => vec![],
                    };
                    outlines.extend(segs.into_iter().filter_map(|(a, b)| Some([a?, b?])));
                }
                if hit && f.scans.contains_key(&nominal.name) {
                    shown.push(f.labels.frame);
                }
            }
            if !lo.is_finite() {
                continue;
            }
            // A metre of margin around the targets, and room at the top for the legend.
            let (x0, x1) = (lo.x - 1.0, hi.x + 1.0);
            let (y0, y1) = (lo.y - 1.0, hi.y + 1.0);
            let span = (x1 - x0).max(y1 - y0);
            // Every return once per cell of about a quarter of a pixel: a recording's 100 scans of a standing
            // target repeat each other, and the figure needs each place once.
            let cell = span / 3000.0;
            let key = |p: DVec3| ((p.x / cell).round() as i64, (p.y / cell).round() as i64);
            let (mut seen_nominal, mut seen_calibrated) = (HashSet::new(), HashSet::new());
            let mut nominal_xy = Vec::new();
            let mut calibrated_xy = Vec::new();
            // The returns on the targets (the ground and the clutter would hide them); all returns where
            // the scans name no target.
            let on_target = frames
                .iter()
                .filter_map(|f| f.scans.get(&nominal.name))
                .any(|points| points.iter().any(|p| p.target != 0));
            for f in frames {
                let Some(points) = f.scans.get(&nominal.name) else {
                    continue;
                };
                for p in points.iter().filter(|p| !on_target || p.target != 0) {
                    let q = DVec3::new(p.x, p.y, p.z);
                    let (b, a) = (before.transform_point(q), after.transform_point(q));
                    if seen_nominal.insert(key(b)) {
                        nominal_xy.push([b.x, b.y]);
                    }
                    if seen_calibrated.insert(key(a)) {
                        calibrated_xy.push([a.x, a.y]);
                    }
                }
            }
            let view = figures::TopView {
                title: format!(
                    "{}: {}returns in the vehicle frame, top view — frame{} {}",
                    nominal.name,
                    if on_target { "target " } else { "" },
                    if shown.len() == 1 { "" } else { "s" },
                    figures::frame_list(&shown)
                ),
                nominal: nominal_xy,
                calibrated: calibrated_xy,
                outlines,
                x_range: [x0, x1 + 0.22 * span],
                y_range: [y0, y1],
            };
            let png = out_dir.join(format!("{}_before_after.png", nominal.name));
            let svg = out_dir.join(format!("{}_before_after.svg", nominal.name));
            let (svg_text, png_bytes) = view.render_svg_png().map_err(figure_error(&png))?;
            dataset::write_atomic(&png, &png_bytes)?;
            dataset::write_atomic(&svg, svg_text.as_bytes())?;
            out.push((png, svg));
        }
        Ok(out)
    }

    /// The paper's fig. 23: every lidar's returns projected into the camera image, for each frame with a
    /// chessboard: with the calibration (discs coloured by range) and with the nominal rig (magenta
    /// crosses, under them), titled, with the range colour bar and a legend (`figures::decorate_overlay`).
    /// The image keeps the camera's size.
    pub fn camera_overlays(
        frames: &[&FrameData],
        lidars: &[&str],
        calibration: &CalibrationFile,
        nominal: &RigDescription,
        camera: &SensorDescription,
        k_est: &Intrinsics,
        out_dir: &Path,
    ) -> Result<Vec<PathBuf>, VerifyError> {
        let Some(est_cam) = calibration.sensors.iter().find(|s| s.name == camera.name) else {
            return Ok(Vec::new());
        };
        let Some(model) = camera.camera.as_ref() else {
            return Ok(Vec::new());
        };
        let pose = est_cam.vehicle_from_sensor();
        let (nominal_pose, k_nominal) = (
            camera.pose().to_transform(),
            Intrinsics::from_datasheet(model),
        );
        let drawn: Vec<&str> = lidars
            .iter()
            .copied()
            .filter(|l| calibration.sensors.iter().any(|s| s.name == *l))
            .collect();
        let mut out = Vec::new();
        for f in frames {
            let png = f.dir.join(format!("{}.png", camera.name));
            let mut img = match image::open(&png) {
                Ok(i) => i.to_rgb8(),
                Err(_) => {
                    let mut i = RgbImage::new(model.width_px, model.height_px);
                    draw::fill(&mut i, [40, 40, 40]);
                    i
                }
            };
            // The nominal rig first, the calibrated one over it.
            for lidar in &drawn {
                let (Some(points), Some(lidar_nominal)) =
                    (f.scans.get(*lidar), nominal.sensor(lidar))
                else {
                    continue;
                };
                let vehicle_from_lidar = lidar_nominal.pose().to_transform();
                for p in points {
                    let q = vehicle_from_lidar.transform_point(DVec3::new(p.x, p.y, p.z));
                    if let Some([u, v]) = k_nominal.project_vehicle(&nominal_pose, q) {
                        draw::cross(&mut img, u, v, 2.0, figures::OVERLAY_NOMINAL_COLOUR);
                    }
                }
            }
            for lidar in &drawn {
                let Some(est) = calibration.sensors.iter().find(|s| s.name == *lidar) else {
                    continue;
                };
                let vehicle_from_lidar = est.vehicle_from_sensor();
                let Some(points) = f.scans.get(*lidar) else {
                    continue;
                };
                for p in points {
                    let q = vehicle_from_lidar.transform_point(DVec3::new(p.x, p.y, p.z));
                    if let Some([u, v]) = k_est.project_vehicle(&pose, q) {
                        draw::disc(&mut img, u, v, 1.5, draw::ramp(figures::range_t(p.range_m)));
                    }
                }
            }
            let name = f
                .dir
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("frame")
                .to_string();
            let path = out_dir.join(format!("lidar_on_camera_{name}.png"));
            let title = format!(
                "{} on {}, frame {name}: nominal vs calibrated rig",
                drawn.join(" + "),
                camera.name
            );
            figures::decorate_overlay(&mut img, &title).map_err(figure_error(&path))?;
            let bytes = crate::plot::png_bytes(&img, false).map_err(figure_error(&path))?;
            dataset::write_atomic(&path, &bytes)?;
            out.push(path);
        }
        Ok(out)
    }
}

/// The sensors the calibration marks not calibrated, with its reasons, and the fields the nominal stands in
/// for.
fn not_calibrated_markdown(s: &mut String, r: &VerifyReport) {
    if !r.from_nominal.is_empty() {
        s.push_str(
            "## The nominal stands in\nThe calibration's method did not estimate these fields and carries the \
             operator's nominal for them: the errors below that they enter are the nominal's, not the method's \
             (`--method joint` estimates them).\n\n| sensor | fields |\n|---|---|\n",
        );
        for (name, fields) in &r.from_nominal {
            s.push_str(&format!("| {name} | {} |\n", fields.join(", ")));
        }
        s.push('\n');
    }
    if r.not_calibrated.is_empty() {
        return;
    }
    s.push_str(
        "## Not calibrated\nThe solve could not determine these sensors; their poses in the calibration are not \
         results, and nothing below measures them.\n\n| sensor | why |\n|---|---|\n",
    );
    for (name, why) in &r.not_calibrated {
        let why = if why.is_empty() {
            "(no reason given)".to_string()
        } else {
            why.join("; ")
        };
        s.push_str(&format!("| {name} | {} |\n", why.replace('|', "\\|")));
    }
    s.push('\n');
}

/// `report.md`: the title with the dataset and calibration, [`summary_markdown`], and the pictures.
pub fn to_markdown(r: &VerifyReport) -> String {
    let mut s = format!(
        "# rigcal verify\n\ndataset `{}`, calibration `{}`\n\n",
        r.dataset.display(),
        r.calibration.display()
    );
    s.push_str(&summary_markdown(r));
    if !r.pictures.is_empty() {
        s.push_str(if r.has_ground_truth {
            "\n## Pictures\nTop views (`<lidar>_before_after`, SVG beside each PNG): red, returns with the nominal pose (before); blue, with the calibration (after); green, the ground-truth target outlines, drawn over the returns. Camera overlays: returns with the calibration coloured by range (blue near, red far; the colour bar), with the nominal rig as magenta crosses.\n\n"
        } else {
            "\n## Pictures\nEvery lidar's returns projected into the camera image with the calibration, coloured by range (blue near, red far; the colour bar), and with the nominal rig as magenta crosses: the calibrated ones should lie on the targets.\n\n"
        });
        for p in &r.pictures {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            s.push_str(&format!("![{name}]({name})\n"));
        }
    }
    s
}

/// The report's text without its title and pictures: the verdict (or the note that there is no ground
/// truth), the tables, the violations, the residuals and the warnings — what `rigcal verify` prints.
pub fn summary_markdown(r: &VerifyReport) -> String {
    let mut s = String::new();
    if !r.has_ground_truth {
        s.push_str(&format!("{NO_GROUND_TRUTH}\n"));
        not_calibrated_markdown(&mut s, r);
        residuals_markdown(&mut s, r);
        warnings_markdown(&mut s, r);
        return s;
    }
    s.push_str(&format!(
        "**Verdict: {}**\n\n",
        if r.passed() { "PASS" } else { "FAIL" }
    ));
    not_calibrated_markdown(&mut s, r);
    let t = &r.tolerances;
    s.push_str(&format!(
        "## Relative errors (what the data determine)\nTolerances: {}° and {} mm per sensor pair, heights {} mm, overlay {} px RMS, ground-truth corners {} px RMS with the gauge removed.\n\n",
        t.relative_rotation_deg,
        t.relative_translation_m * 1000.0,
        t.height_m * 1000.0,
        t.overlay_rms_px,
        t.reprojection_rms_px
    ));
    if !r.pairs.is_empty() {
        s.push_str("| parent → child | roll, pitch, yaw err (°) | total (°) | x, y, z err (mm) | norm (mm) | max \\|err/σ\\| |\n|---|---|---|---|---|---|\n");
        for p in &r.pairs {
            let e = p.translation_error_m.map(|v| v * 1000.0);
            s.push_str(&format!(
                "| {} → {} | {:+.4}, {:+.4}, {:+.4} | {:.4} | {:+.2}, {:+.2}, {:+.2} | {:.2} | {} |\n",
                p.parent,
                p.child,
                p.rotation_error_deg[0],
                p.rotation_error_deg[1],
                p.rotation_error_deg[2],
                p.rotation_error_total_deg,
                e[0],
                e[1],
                e[2],
                p.translation_error_norm_m * 1000.0,
                max_abs(p.normalised.as_ref())
            ));
        }
    }
    s.push_str("\n| sensor | height err (mm) | height err/σ (not judged) | focal err (%) |\n|---|---|---|---|\n");
    for e in &r.sensors {
        s.push_str(&format!(
            "| {} | {:+.2} | {} | {} |\n",
            e.name,
            e.translation_error_xyz_m[2] * 1000.0,
            e.normalised
                .map(|z| format!("{:+.2}", z[2]))
                .unwrap_or_else(|| "—".into()),
            e.focal_error_pct
                .map(|f| format!("{f:+.3}"))
                .unwrap_or_else(|| "—".into())
        ));
    }
    if let Some(p) = &r.reprojection {
        s.push_str(&format!(
            "\nGround-truth corners, estimated (gauge removed) vs true camera: **{:.3} px RMS**, {:.3} px max over {} corners.\n",
            p.rms_px, p.max_px, p.count
        ));
    }
    for (name, p) in &r.lidar_to_camera {
        s.push_str(&format!(
            "\n{name} returns in the camera image, estimated vs true calibration: {:.3} px RMS, {:.3} px max ({} points).\n",
            p.rms_px, p.max_px, p.count
        ));
    }
    for (name, p) in &r.lidar_to_lidar {
        s.push_str(&format!(
            "\n{name}: target returns carried across, estimated vs true calibration: {:.2} mm RMS, {:.2} mm max ({} points).\n",
            p.rms_px * 1000.0,
            p.max_px * 1000.0,
            p.count
        ));
    }
    if let Some(d) = &r.detector {
        s.push_str(&format!(
            "\nChessboard detector vs `corners_px`: {} of {} boards found, {:.4} px mean, {:.4} px RMS, {:.4} px max.\n",
            d.boards_detected, d.boards_labelled, d.mean_px, d.rms_px, d.max_px
        ));
    }
    s.push_str(&format!(
        "\n## Absolute errors (the gauge included)\nNo target fixes the rig's x, y and heading (the gauge): they are as good as the tape and the straight-ahead V lines, and are judged against the calibration's stated 1σ (within {}σ), as is each sensor's x, y, roll, pitch and yaw; its height is judged by the height tolerance above.\n\n",
        t.absolute_sigmas
    ));
    s.push_str("| sensor | roll err (°) | pitch err (°) | yaw err (°) | total (°) | x, y, z err (mm) | max \\|err/σ\\| (all but z) |\n|---|---|---|---|---|---|---|\n");
    for e in &r.sensors {
        let d = e.translation_error_xyz_m.map(|v| v * 1000.0);
        s.push_str(&format!(
            "| {} | {:+.4} | {:+.4} | {:+.4} | {:.4} | {:+.2}, {:+.2}, {:+.2} | {} |\n",
            e.name,
            e.rotation_error_deg[0],
            e.rotation_error_deg[1],
            e.rotation_error_deg[2],
            e.rotation_error_total_deg,
            d[0],
            d[1],
            d[2],
            e.worst_judged_sigma()
                .map(|m| format!("{m:.2}"))
                .unwrap_or_else(|| "—".into())
        ));
    }
    if let Some(g) = &r.gauge {
        s.push_str(&format!(
            "\nGauge error: position {:+.2}, {:+.2} mm, heading {:+.4}°",
            g.position_error_m[0] * 1000.0,
            g.position_error_m[1] * 1000.0,
            g.heading_error_deg
        ));
        match &g.stated {
            Some(st) => s.push_str(&format!(
                " against a stated 1σ of {:.2}, {:.2} mm and {:.4}° ({}).\n",
                st.position_sigma_m[0] * 1000.0,
                st.position_sigma_m[1] * 1000.0,
                st.heading_sigma_deg,
                st.definition
            )),
            None => s.push_str(" (the calibration states no gauge σ).\n"),
        }
    }
    if let Some(p) = &r.reprojection_absolute {
        s.push_str(&format!(
            "\nGround-truth corners with the gauge left in: {:.3} px RMS, {:.3} px max.\n",
            p.rms_px, p.max_px
        ));
    }
    if !r.violations.is_empty() {
        s.push_str("\n## Violations\n");
        for v in &r.violations {
            s.push_str(&format!("- {v}\n"));
        }
    }
    residuals_markdown(&mut s, r);
    warnings_markdown(&mut s, r);
    s
}

/// What verify says, first, of a dataset without ground truth.
pub const NO_GROUND_TRUTH: &str = "**No ground truth: this dataset is a real recording (its manifest has no \
`ground_truth`), so the calibration's errors cannot be measured and there is no PASS/FAIL verdict.** \
Below are its residuals only: how well the calibrated rig explains the recorded scans and images.";

fn max_abs<const N: usize>(z: Option<&[f64; N]>) -> String {
    z.map(|z| format!("{:.2}", z.iter().fold(0.0f64, |m, v| m.max(v.abs()))))
        .unwrap_or_else(|| "—".into())
}

fn residuals_markdown(s: &mut String, r: &VerifyReport) {
    if r.residuals.is_empty() && r.residual_notes.is_empty() && r.uncertainty.is_empty() {
        return;
    }
    s.push_str("\n## Residuals\n");
    if !r.residuals.is_empty() {
        s.push_str("| what | count | RMS | max \\|·\\| | unit |\n|---|---|---|---|---|\n");
        for g in &r.residuals {
            s.push_str(&format!(
                "| {} | {} | {:.4} | {:.4} | {} |\n",
                g.group, g.count, g.rms, g.max_abs, g.unit
            ));
        }
    }
    for n in &r.residual_notes {
        s.push_str(&format!("\nNote: {n}\n"));
    }
    if !r.uncertainty.is_empty() {
        s.push_str("\n## Reported 1σ (the calibration's own estimate)\n| sensor | x, y, z (mm) | roll, pitch, yaw (°) | fx, fy (px) | cx, cy (px) |\n|---|---|---|---|---|\n");
        let opt = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "—".into());
        for (name, u) in &r.uncertainty {
            let t = u.translation_m.map(|v| v * 1000.0);
            s.push_str(&format!(
                "| {name} | {:.2}, {:.2}, {:.2} | {:.4}, {:.4}, {:.4} | {}, {} | {} |\n",
                t[0],
                t[1],
                t[2],
                u.rotation_deg[0],
                u.rotation_deg[1],
                u.rotation_deg[2],
                opt(u.fx_px),
                opt(u.fy_px),
                u.principal_point_px
                    .map(|p| format!("{:.3}, {:.3}", p[0], p[1]))
                    .unwrap_or_else(|| "—".into())
            ));
        }
    }
}

fn warnings_markdown(s: &mut String, r: &VerifyReport) {
    if !r.nominal_contradicted.is_empty() {
        s.push_str("\n## Nominal values the data contradict\nRe-measure these (the data's estimate beside the nominal):\n\n");
        for w in &r.nominal_contradicted {
            let f = |k: &str| w.get(k).map(|v| v.to_string()).unwrap_or_default();
            s.push_str(&format!(
                "- {} {}: nominal {}, data {} ({}σ) {}\n",
                f("sensor").trim_matches('"'),
                f("quantity").trim_matches('"'),
                f("nominal"),
                f("estimate"),
                f("normalised"),
                f("detail").trim_matches('"'),
            ));
        }
    }
    if !r.calibration_warnings.is_empty() {
        s.push_str("\n## Calibration warnings\n");
        for w in &r.calibration_warnings {
            s.push_str(&format!("- {w}\n"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_height_is_judged_by_its_tolerance_and_the_other_axes_by_their_sigma() {
        // A height 5σ off (of a 0.02 mm σ: 0.1 mm) is no violation of the σ test; the height tolerance judges it.
        assert!(sigma_violations("camera", &[0.5, -1.0, 5.0, 0.2, 2.9, -2.9], 3.0).is_empty());
        // Every other axis beyond 3σ is named, and a NaN is a violation.
        let v = sigma_violations("camera", &[3.1, 0.0, 9.0, -3.5, 0.0, f64::NAN], 3.0);
        assert_eq!(v.len(), 3, "{v:?}");
        assert!(
            v[0].starts_with("camera: absolute x error is +3.10σ"),
            "{v:?}"
        );
        assert!(v[1].contains("absolute roll error is -3.50σ"), "{v:?}");
        assert!(v[2].contains("absolute yaw error is NaNσ"), "{v:?}");
        // The report's worst judged σ leaves the height out too.
        let e = SensorErrors {
            name: "camera".into(),
            kind: SensorKind::Camera,
            rotation_error_deg: [0.0; 3],
            rotation_error_total_deg: 0.0,
            translation_error_m: 0.0,
            translation_error_xyz_m: [0.0; 3],
            normalised: Some([0.5, -1.0, 5.0, 0.2, 2.9, -2.0]),
            focal_error_pct: None,
        };
        assert_eq!(e.worst_judged_sigma(), Some(2.9));
        let nan = SensorErrors {
            normalised: Some([0.5, f64::NAN, 0.0, 0.0, 0.0, 0.0]),
            ..e
        };
        assert_eq!(nan.worst_judged_sigma(), Some(f64::INFINITY));
    }
}
