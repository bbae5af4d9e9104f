//! Residuals: how well the calibrated rig explains the recorded data. Unlike the errors of `verify`, they need
//! no ground truth, so they are all a real recording can be checked with (docs/real-rig.md).
//!
//! Rows, each a [`ResidualGroup`] (count, RMS, max |·|, unit):
//! * from `calibration.json` when it is rigcal's full format: step 1's target-1 residuals per lidar, step 2's
//!   ψ about its mean and V-face fits, step 3's board centres and corners, and every group of the joint
//!   refinement (`joint.residuals`) when present;
//! * recomputed here from the images: each board placement of step 3 (the centre the lidar measured, the
//!   fitted board heading) is projected with the calibrated camera — the calibration's intrinsics, or the
//!   camera model's where it has none — and compared with the corners detected again in that frame's PNG. For
//!   a joint calibration this is a lidar-to-camera cross-check independent of the joint's own board poses.

use std::collections::BTreeMap;
use std::path::Path;

use glam::DVec3;

use super::{intrinsics_with, CalibrationFile};
use crate::dataset::{self, RigDescription};
use crate::geometry::RigidTransform;
use crate::rig::SensorKind;
use crate::solve::{camera, chessboard, Calibration, ResidualGroup, SensorUncertainty};

pub const UNIT_M: &str = "m";
pub const UNIT_PX: &str = "px";
pub const UNIT_DEG: &str = "deg";

/// A group from signed residuals (or distances).
pub fn group(name: String, values: &[f64], unit: &str) -> Option<ResidualGroup> {
    if values.is_empty() {
        return None;
    }
    Some(ResidualGroup {
        group: name,
        count: values.len(),
        rms: (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt(),
        max_abs: values.iter().fold(0.0, |m, v| m.max(v.abs())),
        unit: unit.into(),
    })
}

/// The 1σ the calibration reports per sensor (`sensors[].uncertainty`, when the method estimates it); empty
/// for a calibration without them or not in rigcal's full format.
pub fn uncertainties(calibration_path: &Path) -> BTreeMap<String, SensorUncertainty> {
    let Ok(full) = dataset::read_json::<Calibration>(calibration_path) else {
        return BTreeMap::new();
    };
    full.sensors
        .into_iter()
        .filter_map(|s| Some((s.name, s.uncertainty?)))
        .collect()
}

/// The residual rows of `calibration_path` on the dataset at `dataset_dir`, and notes on what could not be
/// computed.
pub fn residuals(
    dataset_dir: &Path,
    calibration_path: &Path,
    calibration: &CalibrationFile,
    nominal: &RigDescription,
) -> (Vec<ResidualGroup>, Vec<String>) {
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let full: Calibration = match dataset::read_json(calibration_path) {
        Ok(c) => c,
        Err(e) => {
            notes.push(format!(
                "the calibration is not rigcal's full calibration.json, so its step tables were not read ({e})"
            ));
            return (rows, notes);
        }
    };
    for t in &full.lidar_tilt {
        let r: Vec<f64> = t
            .placements
            .iter()
            .flat_map(|p| p.residuals_m.iter().copied())
            .collect();
        rows.extend(group(
            format!("{} step 1: target-1 placements", t.sensor),
            &r,
            UNIT_M,
        ));
    }
    for y in &full.lidar_yaw {
        let psi: Vec<f64> = y
            .placements
            .iter()
            .map(|p| p.psi_deg - y.psi_mean_deg)
            .collect();
        rows.extend(group(
            format!("{} step 2: target-2 ψ about its mean", y.sensor),
            &psi,
            UNIT_DEG,
        ));
        let faces: Vec<f64> = y
            .placements
            .iter()
            .flat_map(|p| p.face_rms_m.iter().copied())
            .collect();
        rows.extend(group(
            format!("{} step 2: target-2 face fits (per-face RMS)", y.sensor),
            &faces,
            UNIT_M,
        ));
    }
    if let Some(c) = &full.camera {
        let centres: Vec<f64> = c
            .placements
            .iter()
            .map(|p| p.centre_residual_px[0].hypot(p.centre_residual_px[1]))
            .collect();
        rows.extend(group(
            format!("{} step 3: board centres", c.sensor),
            &centres,
            UNIT_PX,
        ));
        let corners: Vec<f64> = c
            .placements
            .iter()
            .filter_map(|p| p.corners_rms_px)
            .collect();
        rows.extend(group(
            format!("{} step 3: board corners (per-board RMS)", c.sensor),
            &corners,
            UNIT_PX,
        ));
    }
    if let Some(j) = &full.joint {
        rows.extend(j.residuals.iter().map(|g| ResidualGroup {
            group: format!("joint: {}", g.group),
            ..g.clone()
        }));
    }
    match detected_corners(dataset_dir, &full, calibration, nominal) {
        Ok(Some(g)) => rows.push(g),
        Ok(None) => notes.push(
            "detected corners were not reprojected: no board placement with a fitted heading in the calibration \
             (the `paper` method does not fit one)"
                .into(),
        ),
        Err(e) => notes.push(format!("detected corners were not reprojected: {e}")),
    }
    (rows, notes)
}

/// Step 3's board centre and right-hand direction (vehicle frame, through the exact pipeline's pose of `lidar`:
/// the nominal translation, roll and pitch from its tilt step and yaw from its yaw step, each the nominal where
/// the step did not run) re-placed through the calibrated pose of `lidar` (x, y and heading; the height is the
/// V's on the ground plus the board's above it). As given where the lidar is not in the nominal rig or the
/// calibration.
fn through_calibrated_lidar(
    lidar: &str,
    centre: DVec3,
    right: DVec3,
    full: &Calibration,
    calibration: &CalibrationFile,
    nominal: &RigDescription,
) -> (DVec3, DVec3) {
    let taped = nominal.sensors.iter().find(|s| s.name == lidar);
    let est = calibration.sensors.iter().find(|s| s.name == lidar);
    let (Some(taped), Some(est)) = (taped, est) else {
        return (centre, right);
    };
    let [mut roll, mut pitch, mut yaw] = taped.rotation_deg;
    if let Some(t) = full.lidar_tilt.iter().find(|t| t.sensor == lidar) {
        (roll, pitch) = (t.roll_deg, t.pitch_deg);
    }
    if let Some(y) = full.lidar_yaw.iter().find(|y| y.sensor == lidar) {
        yaw = y.yaw_deg;
    }
    let exact = RigidTransform::from_rpy(
        DVec3::from_array(taped.translation_m),
        roll.to_radians(),
        pitch.to_radians(),
        yaw.to_radians(),
    );
    let vehicle_from_exact = est.vehicle_from_sensor().then(&exact.inverse());
    let r = vehicle_from_exact.transform_vector(right);
    // The board hangs vertically: keep its heading, not the tilt difference.
    let r = DVec3::new(r.x, r.y, 0.0).normalize_or(right);
    // The V stands on the ground: only the board's x, y rest on the lidar, its height does not.
    let c = vehicle_from_exact.transform_point(centre);
    (DVec3::new(c.x, c.y, centre.z), r)
}

/// Distances between the corners detected in each placement's image and the board (lidar centre + fitted
/// heading, through the calibrated lidar) projected with the calibrated camera.
fn detected_corners(
    dataset_dir: &Path,
    full: &Calibration,
    calibration: &CalibrationFile,
    nominal: &RigDescription,
) -> Result<Option<ResidualGroup>, String> {
    let Some(report) = &full.camera else {
        return Ok(None);
    };
    let model = nominal
        .sensors
        .iter()
        .find(|s| s.name == report.sensor && s.kind == SensorKind::Camera)
        .ok_or_else(|| format!("camera {:?} is not in the nominal rig", report.sensor))?;
    let est = calibration
        .sensors
        .iter()
        .find(|s| s.name == report.sensor)
        .ok_or_else(|| format!("camera {:?} is not in the calibration", report.sensor))?;
    let k = intrinsics_with(model, est).ok_or("the camera has no model")?;
    let pose = est.vehicle_from_sensor();
    let board = &nominal.targets.chessboard;
    let cols = board.inner_corners[0];
    let mut distances = Vec::new();
    let mut boards = 0;
    for p in &report.placements {
        let Some(heading_deg) = p.board_heading_deg else {
            continue;
        };
        let png = dataset_dir
            .join(dataset::FRAMES_DIR)
            .join(dataset::frame_dir_name(p.frame))
            .join(format!("{}.png", report.sensor));
        let img = image::open(&png)
            .map_err(|e| format!("{}: {e}", png.display()))?
            .to_luma8();
        let Some(found) = chessboard::detect(&img, board.inner_corners)
            .map_err(|e| format!("{}: {e}", png.display()))?
        else {
            continue;
        };
        let Some(corners) = camera::canonical_corners(board, &found.corners_px) else {
            continue;
        };
        // The board as its lidar measured it (step 3 placed it through the exact pipeline's lidar pose: the
        // nominal translation), carried into the vehicle frame by the calibrated lidar.
        let (centre, right) = through_calibrated_lidar(
            &p.lidar,
            DVec3::from_array(p.centre_vehicle_m),
            camera::board_right(heading_deg.to_radians()),
            full,
            calibration,
            nominal,
        );
        for (i, px) in corners.iter().enumerate() {
            let (a, b) = camera::corner_offset(board, i as u32 % cols, i as u32 / cols);
            let corner = centre + right * a + DVec3::Z * b;
            if let Some(q) = k.project_vehicle(&pose, corner) {
                distances.push((q[0] - px[0]).hypot(q[1] - px[1]));
            }
        }
        boards += 1;
    }
    Ok(group(
        format!(
            "{} detected corners vs the boards as the lidars placed them (step 3), through the calibrated camera ({boards} boards)",
            report.sensor
        ),
        &distances,
        UNIT_PX,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nominal() -> crate::rig::RigDescription {
        let loaded = crate::scenario::LoadedScenario::load("small").unwrap();
        crate::generate::manifest_for(&loaded.scenario, &Default::default()).nominal
    }

    #[test]
    fn group_is_rms_and_max_abs() {
        let g = group("g".into(), &[3.0, -4.0], UNIT_M).unwrap();
        assert_eq!((g.count, g.max_abs), (2, 4.0));
        assert!((g.rms - 12.5f64.sqrt()).abs() < 1e-15);
        assert!(group("g".into(), &[], UNIT_M).is_none());
    }

    #[test]
    fn joint_groups_are_reported_and_a_foreign_calibration_gets_a_note() {
        let dir = tempfile::tempdir().unwrap();
        let cal = Calibration {
            method: crate::solve::Method::Exact,
            sensors: Vec::new(),
            lidar_tilt: Vec::new(),
            lidar_yaw: Vec::new(),
            camera: None,
            relative: Vec::new(),
            gauge: None,
            joint: Some(crate::solve::JointReport {
                lm: None,
                residuals: vec![ResidualGroup {
                    group: "chessboard corners".into(),
                    count: 70,
                    rms: 0.12,
                    max_abs: 0.4,
                    unit: UNIT_PX.into(),
                }],
                camera_start: None,
            }),
            warnings: Vec::new(),
        };
        let path = dir.path().join("calibration.json");
        std::fs::write(&path, dataset::to_json_bytes(&cal)).unwrap();
        let file: CalibrationFile = dataset::read_json(&path).unwrap();
        let (rows, notes) = residuals(dir.path(), &path, &file, &nominal());
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].group, "joint: chessboard corners");
        assert_eq!((rows[0].count, rows[0].rms), (70, 0.12));
        // No camera step: nothing to reproject, and the report says so.
        assert!(
            notes.iter().any(|n| n.contains("not reprojected")),
            "{notes:?}"
        );

        assert!(uncertainties(&path).is_empty());
        let mut with_sigma = cal.clone();
        with_sigma.sensors.push(crate::solve::SensorCalibration {
            name: "camera".into(),
            kind: SensorKind::Camera,
            translation_m: [1.9, 0.0, 1.55],
            rotation_deg: [1.0, 1.0, 1.0],
            focal_mm: Some(6.08),
            fx_px: Some(912.0),
            fy_px: Some(972.8),
            principal_point_px: Some([359.5, 287.5]),
            distortion: None,
            uncertainty: Some(SensorUncertainty {
                rotation_deg: [0.001, 0.002, 0.003],
                fx_px: Some(0.5),
                ..Default::default()
            }),
            calibrated: true,
            not_calibrated: Vec::new(),
            from_nominal: Vec::new(),
        });
        std::fs::write(&path, dataset::to_json_bytes(&with_sigma)).unwrap();
        let u = uncertainties(&path);
        assert_eq!(u["camera"].rotation_deg, [0.001, 0.002, 0.003]);
        assert_eq!(u["camera"].fx_px, Some(0.5));

        // A calibration in verify's minimal shape (another tool's) has no step tables.
        std::fs::write(&path, r#"{"sensors": []}"#).unwrap();
        let file: CalibrationFile = dataset::read_json(&path).unwrap();
        let (rows, notes) = residuals(dir.path(), &path, &file, &nominal());
        assert!(rows.is_empty());
        assert!(
            notes[0].contains("not rigcal's full calibration.json"),
            "{notes:?}"
        );
    }
}
