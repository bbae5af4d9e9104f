//! `solve`: calibrate the rig from what a real rig records (Luo et al. 2012, §3–4), never from ground truth.
//!
//! Steps, each a module with its equations:
//! * [`scan_average`] (in [`recorded`]) — a frame's several scans averaged beam by beam;
//! * [`preprocess`] — pick and segment each logged target's returns, robust line fits, target 1's regression
//!   points and chord ends (sub-step, from the edge beams' echo energy, each with its σ), target 2's face lines
//!   and apex;
//! * [`lidar_tilt`] — step 1, each lidar's roll and pitch from target 1 (eq. 8–15);
//! * [`lidar_yaw`] — step 2, each lidar's yaw from target 2 (eq. 16);
//! * [`camera`] — steps 3–4, the camera's roll/pitch/yaw from lidar-measured board centres and their pixels
//!   (eq. 19–26) and its focal length (eq. 27–28);
//! * [`joint`] — `--method joint`: the exact pipeline's result refined as one problem over the whole rig.
//!
//! Each step's driver (which returns it takes, what it warns about) sits beside its equations; this module
//! runs them in order ([`solve`]). [`report`] is `calibration.json`'s schema.
//!
//! [`Method::Paper`] follows the printed equations (with ERRATA's corrections); [`Method::Exact`] uses the true
//! target geometry. [`solve`] runs all steps on a [`SolveInput`]; degeneracies, non-convergence and missing
//! targets end up in [`Calibration::warnings`], and the solve goes on without what is missing.

pub mod camera;
pub mod chessboard;
pub mod input;
pub mod joint;
pub use joint::{PrecisionGoal, PRECISION_GOAL};
pub mod lidar_tilt;
pub mod lidar_yaw;
pub mod lines;
pub mod lm;
pub mod noise;
pub mod preprocess;
pub mod recorded;
pub mod report;
pub mod scan_average;
pub mod v_template;
pub mod yaw_search;

use glam::DVec3;
use serde::{Deserialize, Serialize};

pub use input::{FrameInput, LidarScan, LoggedTarget, NominalSensor, ScanPoint, SolveInput};
pub use recorded::{
    solve_dataset, solve_dataset_with, BoardDetectionError, BoardDetector, SubPixelDetector,
};
pub use report::{
    calibrated_by_default, gauge_of, Calibration, CameraPlacement, CameraReport, CameraStart,
    Gauge, JointReport, PaperPlacement, RelativePose, ResidualGroup, SensorCalibration,
    SensorUncertainty, TargetsOnly, TiltPlacement, TiltReport, Warning, YawReport,
    EXIT_NOMINAL_STANDS_IN, EXIT_NOT_CALIBRATED, FROM_NOMINAL_FIELDS,
};

use crate::geometry::RigidTransform;
use crate::rig::SensorKind;
use camera::solve_camera;
use lidar_tilt::solve_tilt;
use lidar_yaw::solve_yaw;

/// Which equations to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The paper's equations as printed (ERRATA's corrections applied).
    Paper,
    /// The true target geometry.
    #[default]
    Exact,
    /// The exact pipeline, then one robust least-squares problem over every sensor's 6-DoF pose, the camera
    /// intrinsics and every placement ([`joint`]), with 1σ of every parameter.
    Joint,
}

impl Method {
    /// The method's name on the command line and in files (`paper`, `exact`, `joint`: its serde name).
    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Exact => "exact",
            Method::Joint => "joint",
        }
    }
}

/// `sensor`'s lidar datasheet, or [`SolveError::MissingModel`] naming it.
pub(crate) fn lidar_datasheet(
    sensor: &NominalSensor,
) -> Result<&crate::rig::LidarDatasheet, SolveError> {
    sensor
        .lidar
        .as_ref()
        .ok_or_else(|| SolveError::MissingModel {
            sensor: sensor.name.clone(),
            kind: "lidar",
        })
}

/// Why a solve could not run: bad input, never a target the data do not show (that is a [`Warning`]).
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    /// A sensor of the rig description without its datasheet.
    #[error("sensor {sensor}: a {kind} without its model parameters")]
    MissingModel { sensor: String, kind: &'static str },
    /// The rig has no sensor of a kind the steps need.
    #[error("the rig has no {0}")]
    NoSensor(&'static str),
    /// The dataset cannot be read or contradicts itself; the error names the file (and, in a JSON file, the
    /// field).
    #[error("dataset: {0}")]
    Dataset(#[from] crate::dataset::DatasetError),
    /// A camera image contradicts the camera's datasheet (size, bit depth); the error names the file.
    #[error("dataset: {0}")]
    Image(#[from] crate::dataset::png::PngError),
}

/// How each method finds target 2's apex (steps 2 and 3): exact fits the V template of known geometry, the
/// paper intersects the two regression lines.
fn v_fit(method: Method) -> preprocess::VFit {
    match method {
        Method::Paper => preprocess::VFit::TwoLines,
        Method::Exact | Method::Joint => preprocess::VFit::Template,
    }
}

/// Solver seed for RANSAC: a hash of (frame, sensor, target) so results never depend on order or threads.
fn item_seed(frame: usize, sensor: &str, target: u32) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in frame
        .to_le_bytes()
        .iter()
        .chain(sensor.as_bytes())
        .chain(target.to_le_bytes().iter())
    {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The nominal pose with heights measured from the ground plane (what the preprocessing's height filters use).
fn above_ground(sensor: &NominalSensor, ground_height_m: f64) -> RigidTransform {
    let mut t = sensor.vehicle_from_sensor();
    t.translation.z -= ground_height_m;
    t
}

fn is_for(t: &LoggedTarget, sensor: &str) -> bool {
    t.aimed_at.as_deref().is_none_or(|a| a == sensor)
}

fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

/// Run steps 1–4 on `input` (and, for [`Method::Joint`], the joint refinement with default options).
pub fn solve(input: &SolveInput, method: Method) -> Result<Calibration, SolveError> {
    match method {
        Method::Joint => solve_joint(input, &joint::JointOptions::default()),
        m => {
            let mut cal = solve_steps(input, m)?;
            mark_nominal_fields(input, &mut cal);
            Ok(cal)
        }
    }
}

/// Marks what `paper` and `exact` ([`solve`] calls it for them only) take from the nominal instead of
/// estimating it, wherever the operator stated it with a σ (a value stated exactly, σ 0, is known and stands
/// for itself): every sensor's translation, and the camera's principal point and distortion. Each gets a
/// [`Warning::NominalStandsIn`].
fn mark_nominal_fields(input: &SolveInput, cal: &mut Calibration) {
    let method = cal.method.name();
    for s in cal.sensors.iter_mut().filter(|s| s.calibrated) {
        let Some(nominal) = input.sensors.iter().find(|n| n.name == s.name) else {
            continue;
        };
        let mut fields: Vec<(&str, String)> = Vec::new();
        let t = nominal.translation_sigma_m;
        if t.iter().any(|v| *v > 0.0) {
            fields.push((
                "translation_m",
                format!(
                    "`--method {method}` estimates no translation: calibration.json carries the nominal \
                     (1σ {:.0}, {:.0}, {:.0} mm as stated); measure it better, or use `--method joint`",
                    t[0] * 1000.0,
                    t[1] * 1000.0,
                    t[2] * 1000.0
                ),
            ));
        }
        if let Some(c) = &nominal.camera {
            let pp = c.principal_point_sigma_px;
            if pp.iter().any(|v| *v > 0.0) {
                fields.push((
                    "principal_point_px",
                    format!(
                        "`--method {method}` holds the principal point at the nominal ({:.1}, {:.1}) px, 1σ \
                         {:.1}, {:.1} px as stated; `--method joint` estimates it",
                        c.principal_point_px[0], c.principal_point_px[1], pp[0], pp[1]
                    ),
                ));
            }
            if c.estimates_distortion() {
                fields.push((
                    "distortion",
                    format!(
                        "`--method {method}` holds the distortion at the nominal {:?}, stated with a σ; \
                         `--method joint` estimates it",
                        c.distortion
                    ),
                ));
            }
        }
        for (field, reason) in fields {
            s.from_nominal.push(field.to_string());
            cal.warnings.push(Warning::NominalStandsIn {
                sensor: s.name.clone(),
                quantity: field.to_string(),
                reason,
            });
        }
    }
}

/// The exact pipeline, then [`joint::refine`] with `opts`. When the refinement finds a taped translation
/// contradicted, the exact steps had started from it (the camera's rotation and focal length are fitted at
/// the nominal camera position, a 5 cm error there is ≈ 0.5° and several per cent at the boards' range), and
/// the refinement from that start can settle in a wrong minimum. The steps then run again from where the data
/// put every sensor ([`restart_from`]), the camera is registered to the boards the lidars place
/// ([`joint::register`]: its pose and focal length from the boards' images, each lidar's horizontal position from
/// the camera's), and the refinement runs again from there — with the operator's nominal as its priors, as
/// before; the first pass's step tables and warnings are kept (they are the exact method's, from the operator's
/// nominal).
pub(crate) fn solve_joint(
    input: &SolveInput,
    opts: &joint::JointOptions,
) -> Result<Calibration, SolveError> {
    let mut cal = solve_steps(input, Method::Exact)?;
    let steps_warnings = cal.warnings.len();
    joint::refine(input, &mut cal, opts);
    cal.method = Method::Joint;
    let Some(restart) = restart_from(input, &cal) else {
        return Ok(cal);
    };
    let mut again = solve_steps(&restart, Method::Exact)?;
    let restart_warnings = again.warnings.len();
    let start = joint::register::apply(&restart, &mut again);
    joint::refine(input, &mut again, opts);
    if let Some(j) = &mut again.joint {
        j.camera_start = start;
    }
    let calibrated = |c: &Calibration| c.sensors.iter().filter(|s| s.calibrated).count();
    if calibrated(&again) < calibrated(&cal) {
        return Ok(cal);
    }
    let mut warnings = cal.warnings[..steps_warnings].to_vec();
    warnings.extend(again.warnings.drain(restart_warnings..));
    Ok(Calibration {
        method: Method::Joint,
        lidar_tilt: std::mem::take(&mut cal.lidar_tilt),
        lidar_yaw: std::mem::take(&mut cal.lidar_yaw),
        camera: cal.camera.take(),
        warnings,
        ..again
    })
}

/// Whether `warnings` name a taped translation the data contradict: a sensor's x, y or z, or the group's χ².
pub(crate) fn translation_contradicted(warnings: &[Warning]) -> bool {
    warnings.iter().any(|w| {
        matches!(w, Warning::NominalContradicted { quantity, .. }
            if ["x", "y", "z"].contains(&quantity.as_str()) || quantity.contains("translations"))
    })
}

/// `input` with every sensor the joint `cal` estimated moved to its estimate (translation and rotation), when
/// `cal` says a nominal translation is contradicted (a sensor's axis, or the group's χ²); else `None`.
fn restart_from(input: &SolveInput, cal: &Calibration) -> Option<SolveInput> {
    if !translation_contradicted(&cal.warnings) {
        return None;
    }
    let mut restart = input.clone();
    for n in &mut restart.sensors {
        // Every sensor the refinement estimated (it states their 1σ), the ones it then judged not calibrated
        // too: a wrong minimum is what the second start is for.
        if let Some(s) = cal
            .sensors
            .iter()
            .find(|s| s.name == n.name && s.uncertainty.is_some())
        {
            n.translation_m = s.translation_m;
            n.rotation_deg = s.rotation_deg;
        }
    }
    Some(restart)
}

/// `nominal` with its yaw turned to where [`yaw_search`] found the targets, when it found them unambiguously
/// more than [`yaw_search::APPLY_ABOVE_DEG`] away (a `nominal_contradicted` warning says so); else `nominal`.
fn start_yaw(
    input: &SolveInput,
    nominal: &NominalSensor,
    warnings: &mut Vec<Warning>,
) -> NominalSensor {
    let mut s = nominal.clone();
    let Some(found) = yaw_search::search(input, nominal) else {
        return s;
    };
    let Some(offset) = found.correction_deg() else {
        return s;
    };
    let sigma = nominal.rotation_sigma_deg[2];
    s.rotation_deg[2] += offset;
    warnings.push(Warning::NominalContradicted {
        sensor: nominal.name.clone(),
        quantity: "yaw".into(),
        nominal: nominal.rotation_deg[2],
        estimate: s.rotation_deg[2],
        sigma,
        normalised: if sigma > 0.0 {
            offset / sigma
        } else {
            f64::INFINITY
        },
        unit: "°".into(),
        detail: format!(
            "the targets stand {offset:+.2}° from where the nominal yaw {:.2}° puts them ({} of {} logged targets \
             found, {} layer hits against {} at the nominal and {} at the next-best yaw): the steps start from \
             {:.2}°; re-measure the mounting",
            nominal.rotation_deg[2],
            found.matched_targets,
            found.logged_targets,
            found.score,
            found.score_at_nominal,
            found.runner_up,
            s.rotation_deg[2]
        ),
    });
    s
}

/// The reason of the last [`Warning::StepSkipped`] `warnings` holds for `sensor` since index `from`.
fn skip_reason(warnings: &[Warning], from: usize, sensor: &str) -> Option<String> {
    warnings[from.min(warnings.len())..]
        .iter()
        .rev()
        .find_map(|w| match w {
            Warning::StepSkipped {
                sensor: s,
                step,
                reason,
            } if s == sensor => Some(format!("{step}: {reason}")),
            _ => None,
        })
}

fn solve_steps(input: &SolveInput, method: Method) -> Result<Calibration, SolveError> {
    let mut warnings = Vec::new();
    let mut lidar_tilt = Vec::new();
    let mut lidar_yaw = Vec::new();
    let mut sensors = Vec::new();
    let mut calibrated_lidars = Vec::new();
    let mut lidars = 0;
    for nominal in input.sensors.iter().filter(|s| s.kind == SensorKind::Lidar) {
        lidars += 1;
        // Where the targets are found far from the nominal yaw, the steps start from where they are.
        let s = &start_yaw(input, nominal, &mut warnings);
        let [mut roll, mut pitch, mut yaw] = s.rotation_deg.map(f64::to_radians);
        let mut not_calibrated = Vec::new();
        let from = warnings.len();
        match solve_tilt(input, s, method, &mut warnings)? {
            Some(t) => {
                roll = t.roll_deg.to_radians();
                pitch = t.pitch_deg.to_radians();
                if !t.lm.converged {
                    not_calibrated.push(format!(
                        "roll and pitch (step 1): Levenberg–Marquardt did not converge ({})",
                        t.lm.termination
                    ));
                }
                lidar_tilt.push(t);
            }
            None => not_calibrated.push(
                skip_reason(&warnings, from, &s.name)
                    .unwrap_or_else(|| "roll and pitch (step 1) did not run".into()),
            ),
        }
        let from = warnings.len();
        match solve_yaw(input, s, roll, pitch, method, &mut warnings)? {
            Some(y) => {
                yaw = y.yaw_deg.to_radians();
                lidar_yaw.push(y);
            }
            None => not_calibrated.push(
                skip_reason(&warnings, from, &s.name)
                    .unwrap_or_else(|| "yaw (step 2) did not run".into()),
            ),
        }
        let rpy = [roll, pitch, yaw];
        sensors.push(SensorCalibration {
            name: s.name.clone(),
            kind: s.kind,
            translation_m: s.translation_m,
            rotation_deg: rpy.map(f64::to_degrees),
            focal_mm: None,
            fx_px: None,
            fy_px: None,
            principal_point_px: None,
            distortion: None,
            uncertainty: None,
            calibrated: not_calibrated.is_empty(),
            not_calibrated: not_calibrated.clone(),
            from_nominal: Vec::new(),
        });
        // Only a calibrated lidar places the boards for the camera.
        if not_calibrated.is_empty() {
            calibrated_lidars.push((s.clone(), rpy));
        }
    }
    if lidars == 0 {
        return Err(SolveError::NoSensor("lidar"));
    }
    let mut camera = None;
    for s in input
        .sensors
        .iter()
        .filter(|s| s.kind == SensorKind::Camera)
    {
        let from = warnings.len();
        let report = if calibrated_lidars.is_empty() {
            warnings.push(Warning::StepSkipped {
                sensor: s.name.clone(),
                step: "camera (steps 3–4)".into(),
                reason: "no lidar is calibrated, so no board's position is known".into(),
            });
            None
        } else {
            solve_camera(input, s, &calibrated_lidars, method, &mut warnings)?
        };
        let mut not_calibrated = Vec::new();
        match &report {
            Some(r) if !r.lm.converged => not_calibrated.push(format!(
                "orientation and focal length (steps 3–4): Levenberg–Marquardt did not converge ({})",
                r.lm.termination
            )),
            Some(_) => {}
            None => not_calibrated.push(
                skip_reason(&warnings, from, &s.name)
                    .unwrap_or_else(|| "camera (steps 3–4) did not run".into()),
            ),
        }
        let model = s.camera.as_ref();
        let (rot, focal) = match &report {
            Some(r) => (r.rotation_deg, Some(r.focal_mm)),
            None => (s.rotation_deg, model.map(|m| m.focal_mm)),
        };
        sensors.push(SensorCalibration {
            name: s.name.clone(),
            kind: s.kind,
            translation_m: s.translation_m,
            rotation_deg: rot,
            focal_mm: focal,
            fx_px: focal
                .zip(model)
                .map(|(f, m)| f * 1000.0 / m.pixel_pitch_um[0]),
            fy_px: focal
                .zip(model)
                .map(|(f, m)| f * 1000.0 / m.pixel_pitch_um[1]),
            principal_point_px: None,
            distortion: None,
            uncertainty: None,
            calibrated: not_calibrated.is_empty(),
            not_calibrated,
            from_nominal: Vec::new(),
        });
        if camera.is_none() {
            camera = report;
        }
    }
    Ok(Calibration {
        method,
        sensors,
        lidar_tilt,
        lidar_yaw,
        camera,
        joint: None,
        relative: Vec::new(),
        gauge: None,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::Method;

    #[test]
    fn a_methods_name_is_its_serde_name() {
        for m in [Method::Paper, Method::Exact, Method::Joint] {
            assert_eq!(serde_json::to_value(m).unwrap(), m.name());
        }
    }
}
