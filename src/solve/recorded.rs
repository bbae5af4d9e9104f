//! The thin layer from a recorded dataset (`crate::dataset::RecordedDataset`: nominal rig, capture log, PCD
//! scans, camera PNGs) to the solver's [`SolveInput`]. It reads nothing the solver may not see: the PCD
//! `target` field (simulator ground truth) is dropped here, and the manifest's ground truth is never read.
//! A frame's several scans are averaged into one here ([`super::scan_average`]).

use std::collections::BTreeMap;
use std::path::Path;

use super::input::{FrameInput, LidarScan, LoggedTarget, ScanPoint, SolveInput};
use super::{noise, scan_average, Calibration, Method, SolveError, Warning};
use crate::dataset::{pcd::PcdPoint, png, RecordedDataset};
use crate::rig::{SensorKind, TargetKind};

/// Finds a chessboard's inner corners (row-major) in a camera image — `solve::chessboard::detect` wrapped.
pub trait BoardDetector {
    /// The corners, `None` where the image shows no board of `inner_corners`.
    fn detect(
        &self,
        image: &image::GrayImage,
        inner_corners: [u32; 2],
    ) -> Result<Option<Vec<[f64; 2]>>, BoardDetectionError>;
}

/// Why a [`BoardDetector`] could not look for a board (a board it does not find is `Ok(None)`); the solve
/// records it as a warning and goes on without that frame's corners.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoardDetectionError {
    /// The sub-pixel detector refused its arguments (grid, image size).
    #[error(transparent)]
    Chessboard(#[from] super::chessboard::ChessboardError),
}

fn scan_point(p: &PcdPoint) -> ScanPoint {
    ScanPoint {
        xyz: [p.x, p.y, p.z],
        intensity: p.intensity,
        layer: u32::from(p.layer),
        echo: u32::from(p.echo),
        azimuth_deg: p.azimuth_deg,
        elevation_deg: p.elevation_deg,
        range_m: p.range_m,
    }
}

/// Read `dir` into a [`SolveInput`]. Frames whose board is not detected get no corners (and a warning later);
/// a missing or unreadable image or scan is a warning, not an error, so the solve goes on without it; an image
/// that contradicts the camera's datasheet (size, not 8-bit) is an error.
pub fn load(
    dir: &Path,
    detector: Option<&dyn BoardDetector>,
) -> Result<(SolveInput, Vec<Warning>), SolveError> {
    load_scans(dir, detector, usize::MAX)
}

/// [`load`] keeping only each frame's first `max_scans` lidar scans (how the errors fall with the capture time).
pub fn load_scans(
    dir: &Path,
    detector: Option<&dyn BoardDetector>,
    max_scans: usize,
) -> Result<(SolveInput, Vec<Warning>), SolveError> {
    let ds = RecordedDataset::open(dir)?;
    let mut warnings = Vec::new();
    let ground = ds.nominal.ground_height_m;
    let sensors = ds.nominal.sensors.clone();
    let frame_dirs: BTreeMap<usize, &Path> =
        ds.frames.iter().map(|(i, p)| (*i, p.as_path())).collect();
    let board = ds.nominal.targets.chessboard.inner_corners;
    let mut frames = Vec::new();
    // Per lidar: points without a return, and in how many frames.
    let mut no_return: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for logged in &ds.capture_log.frames {
        let Some(frame_dir) = frame_dirs.get(&logged.frame) else {
            warnings.push(Warning::StepSkipped {
                sensor: String::new(),
                step: format!("frame {}", logged.frame),
                reason: "logged but not recorded (no complete frame directory)".into(),
            });
            continue;
        };
        let mut scans = BTreeMap::new();
        for s in sensors.iter().filter(|s| s.kind == SensorKind::Lidar) {
            match ds.read_scan_cloud(frame_dir, &s.name) {
                Ok(cloud) => {
                    if cloud.no_return > 0 {
                        let n = no_return.entry(s.name.clone()).or_default();
                        n.0 += cloud.no_return;
                        n.1 += 1;
                    }
                    let mut points = cloud.points;
                    points.retain(|p| usize::from(p.scan) < max_scans);
                    let (points, range_sigma_m) = match &s.lidar {
                        Some(sheet) => {
                            let points: Vec<ScanPoint> =
                                scan_average::average_scans(&points, sheet)
                                    .iter()
                                    .map(scan_point)
                                    .collect();
                            let sigma = noise::range_sigma(&points, sheet);
                            (points, sigma)
                        }
                        None => (points.iter().map(scan_point).collect(), None),
                    };
                    scans.insert(
                        s.name.clone(),
                        LidarScan {
                            points,
                            range_sigma_m,
                        },
                    );
                }
                Err(e) => warnings.push(Warning::StepSkipped {
                    sensor: s.name.clone(),
                    step: format!("frame {} scan", logged.frame),
                    reason: e.to_string(),
                }),
            }
        }
        let has_board = logged.targets.iter().any(|t| t.chessboard_id.is_some());
        let mut board_corners_px = None;
        if has_board {
            if let (Some(det), Some(cam)) = (
                detector,
                sensors.iter().find(|s| s.kind == SensorKind::Camera),
            ) {
                let path = frame_dir.join(format!("{}.png", cam.name));
                let read = match &cam.camera {
                    Some(sheet) => png::read_camera_image(&path, &cam.name, sheet),
                    // `RecordedDataset::open` checked that every camera carries its datasheet.
                    None => Err(png::PngError::Mismatch {
                        path: path.clone(),
                        message: format!("camera {:?} has no datasheet", cam.name),
                    }),
                };
                match read {
                    // An image that contradicts the datasheet (size, bit depth) is bad input, not a
                    // frame to skip: every frame of that camera would be measured against the wrong sensor.
                    Err(e) if e.is_mismatch() => return Err(SolveError::Image(e)),
                    Ok(img) => match det.detect(&img.to_luma8(), board) {
                        Ok(c) => board_corners_px = c,
                        Err(e) => warnings.push(Warning::StepSkipped {
                            sensor: cam.name.clone(),
                            step: format!("frame {} chessboard detection", logged.frame),
                            reason: e.to_string(),
                        }),
                    },
                    Err(e) => warnings.push(Warning::StepSkipped {
                        sensor: cam.name.clone(),
                        step: format!("frame {} image", logged.frame),
                        reason: e.to_string(),
                    }),
                }
            }
        }
        frames.push(FrameInput {
            index: logged.frame,
            targets: logged
                .targets
                .iter()
                .filter(|t| t.kind != TargetKind::Chessboard)
                .map(|t| LoggedTarget {
                    id: t.id,
                    kind: t.kind,
                    approx_position_m: t.approx_position_m,
                    aimed_at: t.aimed_at.clone(),
                    carries_chessboard: t.chessboard_id.is_some(),
                })
                .collect(),
            scans,
            board_corners_px,
        });
    }
    for (sensor, (points, frames)) in no_return {
        warnings.push(Warning::NoReturnPoints {
            sensor,
            points,
            frames,
        });
    }
    Ok((
        SolveInput {
            sensors,
            targets: ds.nominal.targets.clone(),
            ground_height_m: ground,
            frames,
        },
        warnings,
    ))
}

/// Solve a recorded dataset with `detector` finding the chessboards (without one the camera step is skipped,
/// with a warning per board).
pub fn solve_dataset_with(
    dir: &Path,
    method: Method,
    detector: Option<&dyn BoardDetector>,
) -> Result<Calibration, SolveError> {
    let (input, mut warnings) = load(dir, detector)?;
    let mut cal = super::solve(&input, method)?;
    warnings.append(&mut cal.warnings);
    cal.warnings = warnings;
    Ok(cal)
}

/// The sub-pixel chessboard detector of [`super::chessboard`].
pub struct SubPixelDetector;

impl BoardDetector for SubPixelDetector {
    fn detect(
        &self,
        image: &image::GrayImage,
        inner_corners: [u32; 2],
    ) -> Result<Option<Vec<[f64; 2]>>, BoardDetectionError> {
        Ok(super::chessboard::detect(image, inner_corners)?.map(|b| b.corners_px))
    }
}

/// Calibrate the rig from the recorded dataset in `dir` (boards found by [`SubPixelDetector`]).
pub fn solve_dataset(dir: &Path, method: Method) -> Result<Calibration, SolveError> {
    solve_dataset_with(dir, method, Some(&SubPixelDetector))
}
