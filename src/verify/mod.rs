//! `rigcal verify`: compares a calibration with the dataset's ground truth, gathering every violation before
//! failing once (like rerun's `rrd verify`), and draws the paper's pictures (fig. 21–23).
//!
//! Reads `calibration.json` through [`CalibrationFile`] — only `sensors[].{name, translation_m, rotation_deg,
//! fx_px, fy_px, principal_point_px, distortion}` (the last four optional: what is absent is taken from the
//! camera model) — so a calibration made by any tool in that shape can be verified.

pub mod draw;
pub mod residuals;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::DVec3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::dataset::{self, pcd, DatasetError, FrameLabels, Manifest, SensorRecord};
use crate::geometry::RigidTransform;
use crate::pinhole::Intrinsics;
use crate::scenario::{SensorKind, TargetKind};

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

/// Pass/fail thresholds (`rigcal verify --help` shows the flags; defaults are issue 4's targets on
/// default-noise data).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Tolerances {
    /// Per-axis rotation error of every sensor, degrees.
    pub rotation_deg: f64,
    /// Translation error of every sensor (vector norm), metres.
    pub translation_m: f64,
    /// Focal-length error of the camera, percent.
    pub focal_pct: f64,
    /// RMS reprojection error of the ground-truth corners, estimated vs true camera, pixels.
    pub reprojection_rms_px: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            rotation_deg: DEFAULT_ROTATION_TOLERANCE_DEG,
            translation_m: DEFAULT_TRANSLATION_TOLERANCE_M,
            focal_pct: DEFAULT_FOCAL_TOLERANCE_PCT,
            reprojection_rms_px: DEFAULT_REPROJECTION_TOLERANCE_PX,
        }
    }
}

pub const DEFAULT_ROTATION_TOLERANCE_DEG: f64 = 0.05;
/// The paper takes translations as measured; rigcal's nominal translations are exact, so 5 mm is generous.
pub const DEFAULT_TRANSLATION_TOLERANCE_M: f64 = 0.005;
pub const DEFAULT_FOCAL_TOLERANCE_PCT: f64 = 0.5;
pub const DEFAULT_REPROJECTION_TOLERANCE_PX: f64 = 0.3;

/// The part of a `calibration.json` that verify reads.
#[derive(Debug, Clone, Deserialize)]
pub struct CalibrationFile {
    pub sensors: Vec<CalibratedSensor>,
    #[serde(default)]
    pub warnings: Vec<serde_json::Value>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct CalibratedSensor {
    pub name: String,
    pub translation_m: [f64; 3],
    pub rotation_deg: [f64; 3],
    #[serde(default)]
    pub fx_px: Option<f64>,
    #[serde(default)]
    pub fy_px: Option<f64>,
    #[serde(default)]
    pub principal_point_px: Option<[f64; 2]>,
    #[serde(default)]
    pub distortion: Option<[f64; 5]>,
}

impl CalibratedSensor {
    pub fn vehicle_from_sensor(&self) -> RigidTransform {
        crate::geometry::PoseDeg {
            translation_m: self.translation_m,
            rotation_deg: self.rotation_deg,
        }
        .to_transform()
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SensorErrors {
    pub name: String,
    pub kind: SensorKind,
    /// Estimated minus true `[roll, pitch, yaw]`, degrees.
    pub rotation_error_deg: [f64; 3],
    /// Angle of `R_trueᵀ · R_est`, degrees.
    pub rotation_error_total_deg: f64,
    pub translation_error_m: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_error_pct: Option<f64>,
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

/// The detector's error on every labelled board of `camera` (image `<camera>.png` beside the labels).
fn detector_stats(frames: &[FrameData], camera: &str) -> Option<DetectorStats> {
    let mut stats = DetectorStats::default();
    let mut errors = Vec::new();
    for f in frames {
        let Ok(img) = image::open(f.dir.join(format!("{camera}.png"))) else {
            continue;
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
    pub sensors: Vec<SensorErrors>,
    /// Ground-truth chessboard corners projected with the estimated vs the true camera.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reprojection: Option<PixelStats>,
    /// The solver's chessboard detector on each `camera.png` against the labels' `corners_px` (visible corners).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector: Option<DetectorStats>,
    /// Every lidar's target returns projected into the camera with the estimated vs the true calibration.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub lidar_to_camera: BTreeMap<String, PixelStats>,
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
    pub violations: Vec<String>,
    pub pictures: Vec<PathBuf>,
}

impl VerifyReport {
    pub fn passed(&self) -> bool {
        self.violations.is_empty()
    }
}

fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

/// The camera model's intrinsics with whatever the calibration estimated in their place.
fn intrinsics_with(model: &SensorRecord, est: &CalibratedSensor) -> Option<Intrinsics> {
    let cam = model.camera.as_ref()?;
    let mut k = Intrinsics::from_model(cam);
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
fn read_scans(dir: &Path, sensors: &[SensorRecord]) -> BTreeMap<String, Vec<pcd::PcdPoint>> {
    sensors
        .iter()
        .filter(|s| s.kind == SensorKind::Lidar)
        .filter_map(|s| {
            Some((
                s.name.clone(),
                pcd::read(&dir.join(format!("{}.pcd", s.name))).ok()?,
            ))
        })
        .collect()
}

/// Verifies `calibration` against the ground truth of `dataset_dir`, writing pictures into `out_dir`.
pub fn verify(
    dataset_dir: &Path,
    calibration_path: &Path,
    tolerances: &Tolerances,
    out_dir: &Path,
) -> Result<VerifyReport, VerifyError> {
    let manifest: Manifest = dataset::read_manifest(dataset_dir)?;
    let calibration: CalibrationFile = dataset::read_json(calibration_path)?;
    std::fs::create_dir_all(out_dir).map_err(|source| VerifyError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let mut report = VerifyReport {
        dataset: dataset_dir.to_path_buf(),
        calibration: calibration_path.to_path_buf(),
        has_ground_truth: manifest.ground_truth.is_some(),
        tolerances: tolerances.clone(),
        sensors: Vec::new(),
        reprojection: None,
        detector: None,
        lidar_to_camera: BTreeMap::new(),
        residuals: Vec::new(),
        uncertainty: residuals::uncertainties(calibration_path),
        residual_notes: Vec::new(),
        calibration_warnings: calibration.warnings.clone(),
        violations: Vec::new(),
        pictures: Vec::new(),
    };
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
    let frames: Vec<FrameData> = dataset::list_frames(dataset_dir)?
        .into_iter()
        .map(|(_, dir)| {
            let labels = dataset::read_json(&dir.join(dataset::LABELS_FILE))?;
            let scans = read_scans(&dir, &truth.sensors);
            Ok(FrameData { dir, labels, scans })
        })
        .collect::<Result<_, DatasetError>>()?;

    // Per-sensor pose and focal errors.
    for t in &truth.sensors {
        let Some(est) = calibration.sensors.iter().find(|s| s.name == t.name) else {
            report
                .violations
                .push(format!("{}: not in the calibration", t.name));
            continue;
        };
        let true_pose = t.pose().to_transform();
        let est_pose = est.vehicle_from_sensor();
        let rotation_error_deg =
            [0, 1, 2].map(|i| wrap_deg(est.rotation_deg[i] - t.rotation_deg[i]));
        let d = true_pose.rotation.transpose() * est_pose.rotation;
        let total = ((d.x_axis.x + d.y_axis.y + d.z_axis.z - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        let translation_error_m = (est_pose.translation - true_pose.translation).length();
        let focal_error_pct = match (t.camera.as_ref(), est.fx_px) {
            (Some(cam), Some(fx)) => Some((fx / cam.fx_px() - 1.0) * 100.0),
            _ => None,
        };
        for (i, axis) in ["roll", "pitch", "yaw"].iter().enumerate() {
            if rotation_error_deg[i].abs() > tolerances.rotation_deg {
                report.violations.push(format!(
                    "{}: {axis} error {:+.4}° exceeds {}°",
                    t.name, rotation_error_deg[i], tolerances.rotation_deg
                ));
            }
        }
        if translation_error_m > tolerances.translation_m {
            report.violations.push(format!(
                "{}: translation error {:.4} m exceeds {} m",
                t.name, translation_error_m, tolerances.translation_m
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
        report.sensors.push(SensorErrors {
            name: t.name.clone(),
            kind: t.kind,
            rotation_error_deg,
            rotation_error_total_deg: total,
            translation_error_m,
            focal_error_pct,
        });
    }

    // Camera: ground-truth corners under the estimated vs the true camera; lidar points in the image.
    for cam_truth in truth
        .sensors
        .iter()
        .filter(|s| s.kind == SensorKind::Camera)
    {
        let Some(est) = calibration
            .sensors
            .iter()
            .find(|s| s.name == cam_truth.name)
        else {
            continue;
        };
        let (Some(k_true), Some(k_est)) = (
            cam_truth.camera.as_ref().map(Intrinsics::from_model),
            intrinsics_with(cam_truth, est),
        ) else {
            continue;
        };
        let (pose_true, pose_est) = (cam_truth.pose().to_transform(), est.vehicle_from_sensor());
        let mut errors = Vec::new();
        for f in &frames {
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
                        k_est.project_vehicle(&pose_est, p),
                    ) {
                        errors.push(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt());
                    }
                }
            }
        }
        if !errors.is_empty() {
            let stats = PixelStats::from_errors(&errors);
            if stats.rms_px > tolerances.reprojection_rms_px {
                report.violations.push(format!(
                    "{}: ground-truth corners reproject with {:.3} px RMS, above {} px",
                    cam_truth.name, stats.rms_px, tolerances.reprojection_rms_px
                ));
            }
            report.reprojection = Some(stats);
        }
        report.detector = detector_stats(&frames, &cam_truth.name);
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
            for f in &frames {
                let Some(points) = f.scans.get(&lidar_truth.name) else {
                    continue;
                };
                for p in points.iter().filter(|p| p.target != 0) {
                    let q = DVec3::new(p.x, p.y, p.z);
                    if let (Some(a), Some(b)) = (
                        k_true.project_vehicle(&pose_true, l_true.transform_point(q)),
                        k_est.project_vehicle(&pose_est, l_est.transform_point(q)),
                    ) {
                        errs.push(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt());
                    }
                }
            }
            if !errs.is_empty() {
                report
                    .lidar_to_camera
                    .insert(lidar_truth.name.clone(), PixelStats::from_errors(&errs));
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
        report.pictures.extend(pictures::camera_overlays(
            &with_board,
            &truth.sensors,
            &calibration,
            cam_truth,
            &k_est,
            out_dir,
        )?);
    }
    report.pictures.extend(pictures::lidar_before_after(
        &frames,
        &manifest,
        &calibration,
        out_dir,
    )?);
    Ok(report)
}

/// Without ground truth: every lidar's returns on each camera's image of every frame whose capture log has a
/// board (fig. 23), with the calibration — the picture to judge a real rig's calibration by eye.
fn overlays_without_truth(
    dataset_dir: &Path,
    manifest: &Manifest,
    calibration: &CalibrationFile,
    out_dir: &Path,
) -> Result<Vec<PathBuf>, VerifyError> {
    let log: dataset::CaptureLog =
        dataset::read_json(&dataset_dir.join(dataset::CAPTURE_LOG_FILE))?;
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
            let scans = read_scans(&dir, sensors);
            FrameData {
                dir,
                labels: FrameLabels {
                    frame,
                    seed: 0,
                    targets: Vec::new(),
                },
                scans,
            }
        })
        .collect();
    let refs: Vec<&FrameData> = frames.iter().collect();
    let mut out = Vec::new();
    for cam in sensors.iter().filter(|s| s.kind == SensorKind::Camera) {
        let Some(est) = calibration.sensors.iter().find(|s| s.name == cam.name) else {
            continue;
        };
        let Some(k) = intrinsics_with(cam, est) else {
            continue;
        };
        out.extend(pictures::camera_overlays(
            &refs,
            sensors,
            calibration,
            cam,
            &k,
            out_dir,
        )?);
    }
    Ok(out)
}

mod pictures {
    use super::*;
    use image::RgbImage;

    fn save(img: &RgbImage, path: PathBuf) -> Result<PathBuf, VerifyError> {
        img.save(&path).map_err(|e| VerifyError::Input {
            path: path.clone(),
            message: e.to_string(),
        })?;
        Ok(path)
    }

    /// The paper's fig. 21–22: each lidar's returns in the vehicle frame, top view, with the nominal pose
    /// (before calibration, red) and the calibrated pose (after, blue); ground-truth target outlines in green.
    pub fn lidar_before_after(
        frames: &[FrameData],
        manifest: &Manifest,
        calibration: &CalibrationFile,
        out_dir: &Path,
    ) -> Result<Vec<PathBuf>, VerifyError> {
        const SIZE: u32 = 800;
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
            for f in frames {
                for t in f
                    .labels
                    .targets
                    .iter()
                    .filter(|t| t.lidar_returns.contains_key(&nominal.name))
                {
                    for p in &t.key_points_in_vehicle {
                        lo = lo.min(DVec3::from_array(*p));
                        hi = hi.max(DVec3::from_array(*p));
                    }
                }
            }
            if !lo.is_finite() {
                continue;
            }
            let centre = (lo + hi) / 2.0;
            let half = ((hi - lo).max_element() / 2.0 + 1.0).max(2.0);
            let scale = SIZE as f64 / (2.0 * half);
            // Image x = −vehicle y (left is left), image y = −vehicle x (forward is up).
            let to_px = |p: DVec3| {
                (
                    (centre.y - p.y) * scale + SIZE as f64 / 2.0,
                    (centre.x - p.x) * scale + SIZE as f64 / 2.0,
                )
            };
            let mut img = RgbImage::new(SIZE, SIZE);
            draw::fill(&mut img, [255, 255, 255]);
            for f in frames {
                for t in f
                    .labels
                    .targets
                    .iter()
                    .filter(|t| t.lidar_returns.contains_key(&nominal.name))
                {
                    let k: Vec<DVec3> = t
                        .key_points_in_vehicle
                        .iter()
                        .map(|p| DVec3::from_array(*p))
                        .collect();
                    let segs: Vec<(DVec3, DVec3)> = match t.kind {
                        TargetKind::Triangle => vec![(k[0], k[1])],
                        TargetKind::VCorner => vec![(k[0], k[2]), (k[0], k[3])],
                        TargetKind::Chessboard => vec![],
                    };
                    for (a, b) in segs {
                        draw::line(&mut img, to_px(a), to_px(b), [0, 160, 0]);
                    }
                }
                let Some(points) = f.scans.get(&nominal.name) else {
                    continue;
                };
                for p in points {
                    let q = DVec3::new(p.x, p.y, p.z);
                    let (bx, by) = to_px(before.transform_point(q));
                    draw::disc(&mut img, bx, by, 1.2, [220, 40, 40]);
                    let (ax, ay) = to_px(after.transform_point(q));
                    draw::disc(&mut img, ax, ay, 1.2, [30, 60, 220]);
                }
            }
            out.push(save(
                &img,
                out_dir.join(format!("{}_before_after.png", nominal.name)),
            )?);
        }
        Ok(out)
    }

    /// The paper's fig. 23: every lidar's returns projected into the camera image with the calibration,
    /// coloured by range, for each frame with a chessboard.
    pub fn camera_overlays(
        frames: &[&FrameData],
        truth: &[SensorRecord],
        calibration: &CalibrationFile,
        camera: &SensorRecord,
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
            for lidar in truth.iter().filter(|s| s.kind == SensorKind::Lidar) {
                let Some(est) = calibration.sensors.iter().find(|s| s.name == lidar.name) else {
                    continue;
                };
                let vehicle_from_lidar = est.vehicle_from_sensor();
                let Some(points) = f.scans.get(&lidar.name) else {
                    continue;
                };
                for p in points {
                    let q = vehicle_from_lidar.transform_point(DVec3::new(p.x, p.y, p.z));
                    if let Some([u, v]) = k_est.project_vehicle(&pose, q) {
                        draw::disc(&mut img, u, v, 1.5, draw::ramp((p.range_m - 3.0) / 20.0));
                    }
                }
            }
            let name = f
                .dir
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("frame")
                .to_string();
            out.push(save(
                &img,
                out_dir.join(format!("lidar_on_camera_{name}.png")),
            )?);
        }
        Ok(out)
    }
}

/// The report as Markdown.
pub fn to_markdown(r: &VerifyReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "# rigcal verify\n\ndataset `{}`, calibration `{}`\n\n",
        r.dataset.display(),
        r.calibration.display()
    ));
    if !r.has_ground_truth {
        s.push_str(&format!("{NO_GROUND_TRUTH}\n"));
        residuals_markdown(&mut s, r);
        warnings_markdown(&mut s, r);
        if !r.pictures.is_empty() {
            s.push_str("\n## Pictures\nEvery lidar's returns projected into the camera image with the calibration, coloured by range (blue near, red far): they should lie on the targets.\n\n");
            for p in &r.pictures {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                s.push_str(&format!("![{name}]({name})\n"));
            }
        }
        return s;
    }
    s.push_str(&format!(
        "**Verdict: {}**\n\n",
        if r.passed() { "PASS" } else { "FAIL" }
    ));
    s.push_str("| sensor | roll err (°) | pitch err (°) | yaw err (°) | total (°) | translation err (m) | focal err (%) |\n|---|---|---|---|---|---|---|\n");
    for e in &r.sensors {
        s.push_str(&format!(
            "| {} | {:+.4} | {:+.4} | {:+.4} | {:.4} | {:.4} | {} |\n",
            e.name,
            e.rotation_error_deg[0],
            e.rotation_error_deg[1],
            e.rotation_error_deg[2],
            e.rotation_error_total_deg,
            e.translation_error_m,
            e.focal_error_pct
                .map(|f| format!("{f:+.3}"))
                .unwrap_or_else(|| "—".into())
        ));
    }
    if let Some(p) = &r.reprojection {
        s.push_str(&format!(
            "\nGround-truth corners, estimated vs true camera: **{:.3} px RMS**, {:.3} px max over {} corners.\n",
            p.rms_px, p.max_px, p.count
        ));
    }
    if let Some(d) = &r.detector {
        s.push_str(&format!(
            "\nChessboard detector vs `corners_px`: {} of {} boards found, {:.4} px mean, {:.4} px RMS, {:.4} px max.\n",
            d.boards_detected, d.boards_labelled, d.mean_px, d.rms_px, d.max_px
        ));
    }
    for (name, p) in &r.lidar_to_camera {
        s.push_str(&format!(
            "\n{name} returns in the camera image, estimated vs true calibration: {:.3} px RMS, {:.3} px max ({} points).\n",
            p.rms_px, p.max_px, p.count
        ));
    }
    s.push_str(&format!(
        "\nTolerances: rotation {}° per axis, translation {} m, focal {} %, reprojection {} px RMS.\n",
        r.tolerances.rotation_deg, r.tolerances.translation_m, r.tolerances.focal_pct, r.tolerances.reprojection_rms_px
    ));
    if !r.violations.is_empty() {
        s.push_str("\n## Violations\n");
        for v in &r.violations {
            s.push_str(&format!("- {v}\n"));
        }
    }
    residuals_markdown(&mut s, r);
    warnings_markdown(&mut s, r);
    if !r.pictures.is_empty() {
        s.push_str("\n## Pictures\nRed: returns with the nominal pose (before); blue: with the calibration (after); green: ground-truth target outlines. Camera overlays: returns coloured by range (blue near, red far).\n\n");
        for p in &r.pictures {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            s.push_str(&format!("![{name}]({name})\n"));
        }
    }
    s
}

/// What verify says, first, of a dataset without ground truth.
pub const NO_GROUND_TRUTH: &str = "**No ground truth: this dataset is a real recording (its manifest has no \
`ground_truth`), so the calibration's errors cannot be measured and there is no PASS/FAIL verdict.** \
Below are its residuals only: how well the calibrated rig explains the recorded scans and images.";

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
    if !r.calibration_warnings.is_empty() {
        s.push_str("\n## Calibration warnings\n");
        for w in &r.calibration_warnings {
            s.push_str(&format!("- {w}\n"));
        }
    }
}
