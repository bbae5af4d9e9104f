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
//!   (eq. 19–26) and its focal length (eq. 27–28).
//!
//! [`Method::Paper`] follows the printed equations (with ERRATA's corrections); [`Method::Exact`] uses the true
//! target geometry. [`solve`] runs all steps on a [`SolveInput`]; degeneracies, non-convergence and missing
//! targets end up in [`Calibration::warnings`], and the solve goes on without what is missing.

pub mod camera;
pub mod chessboard;
pub mod input;
pub mod joint;
pub mod lidar_tilt;
pub mod lidar_yaw;
pub mod lines;
pub mod lm;
pub mod noise;
pub mod preprocess;
pub mod recorded;
pub mod scan_average;
pub mod v_template;
pub mod yaw_search;

use glam::DVec3;
use serde::{Deserialize, Serialize};

pub use input::{FrameInput, LidarScan, LoggedTarget, NominalSensor, ScanPoint, SolveInput};
pub use recorded::{solve_dataset, solve_dataset_with, BoardDetector, SubPixelDetector};

use crate::geometry::{rot_z, RigidTransform};
use crate::pinhole::optical_from_vehicle_rpy;
use crate::rig::{SensorKind, TargetKind};
use crate::stats::upper_median;
use camera::{BoardView, CameraSubsetRow, CentreModel, FocalPinhole, JointModel};
use lidar_tilt::{
    ExactChord, ExactTiltModel, PairSolve, PaperTiltModel, TiltObservability, PAPER_LAYER,
};
use lidar_yaw::YawPlacement;
use lm::LmSummary;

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

#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    #[error("sensor {sensor}: a {kind} without its model parameters")]
    MissingModel { sensor: String, kind: &'static str },
    #[error("the rig has no {0}")]
    NoSensor(&'static str),
    #[error("dataset: {0}")]
    Dataset(String),
}

/// Something the solve could not do or could not trust, by name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "warning", rename_all = "snake_case")]
pub enum Warning {
    /// A logged target gave no usable returns in a scan; the solve went on without it.
    TargetNotFound {
        frame: usize,
        target_id: u32,
        kind: TargetKind,
        sensor: String,
        reason: String,
    },
    /// No chessboard corners for a logged board.
    BoardNotDetected { frame: usize, target_id: u32 },
    /// Roll/pitch are (nearly) unobservable about a horizontal axis — e.g. a single target-1 placement, whose
    /// points share one bearing, cannot fix the rotation about its line of sight.
    TiltUnobservableAboutLineOfSight {
        sensor: String,
        about_bearing_deg: f64,
        ratio: f64,
        bearing_spread_deg: f64,
    },
    /// Levenberg–Marquardt stopped without success (its `TerminationReason`).
    NotConverged {
        sensor: String,
        step: String,
        termination: String,
    },
    /// Fewer placements than a step needs.
    TooFewPlacements {
        sensor: String,
        step: String,
        found: usize,
        needed: usize,
    },
    /// The joint refinement's 1σ of a parameter is above its threshold, or the parameter dominates a near-null
    /// direction of the information matrix: the data does not fix it.
    Unobservable {
        sensor: String,
        parameter: String,
        sigma: f64,
        unit: String,
        hint: String,
    },
    /// A nominal value (a prior of the joint refinement) the data contradict: its standardised residual is
    /// over 3σ, or its group fails a χ² test (then `sensor` is empty and `quantity` names the group).
    NominalContradicted {
        sensor: String,
        quantity: String,
        nominal: f64,
        estimate: f64,
        sigma: f64,
        normalised: f64,
        unit: String,
        detail: String,
    },
    /// A lidar's scan files held points without a return (NaN or infinite coordinates: PCL's mark for
    /// "no return"), left out of the solve.
    NoReturnPoints {
        sensor: String,
        points: usize,
        frames: usize,
    },
    /// The step did not run; the sensor keeps its nominal value for what it would have solved.
    StepSkipped {
        sensor: String,
        step: String,
        reason: String,
    },
}

/// A sensor's solved pose (vehicle_from_sensor) and, for the camera, focal length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorCalibration {
    pub name: String,
    pub kind: SensorKind,
    pub translation_m: [f64; 3],
    /// `[roll, pitch, yaw]`, degrees, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`.
    pub rotation_deg: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focal_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fx_px: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fy_px: Option<f64>,
    /// Camera principal point `[cx, cy]`, pixels (when the method estimates it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub principal_point_px: Option<[f64; 2]>,
    /// Camera Brown–Conrady `[k1, k2, p1, p2, k3]` (when the method estimates it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<[f64; 5]>,
    /// 1σ of every estimated parameter (when the method estimates it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<SensorUncertainty>,
    /// Whether the data determined this sensor. `false`: a step could not run, did not converge, or the result
    /// rests on its prior, and [`SensorCalibration::not_calibrated`] says why; the pose fields then hold what the
    /// solve was left with (the nominal for what it could not solve), **not a result** — `export` refuses such
    /// a calibration unless told otherwise, `verify` reports the sensor as not calibrated, and `solve` exits
    /// with [`EXIT_NOT_CALIBRATED`]. Absent (a hand-written file) reads as `true`.
    #[serde(default = "calibrated_by_default")]
    pub calibrated: bool,
    /// Why the sensor is not calibrated, one reason per failed step (empty when it is).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub not_calibrated: Vec<String>,
}

/// `SensorCalibration::calibrated` of a file without it (hand-written: taken as calibrated).
pub fn calibrated_by_default() -> bool {
    true
}

/// `rigcal solve`'s exit code when it wrote `calibration.json` but some sensor in it is not calibrated
/// ([`SensorCalibration::calibrated`]); bad input is 2, as for every command.
pub const EXIT_NOT_CALIBRATED: u8 = 3;

impl SensorCalibration {
    /// Marks the sensor not calibrated, for `reason`.
    pub fn mark_not_calibrated(&mut self, reason: impl Into<String>) {
        self.calibrated = false;
        let reason = reason.into();
        if !self.not_calibrated.contains(&reason) {
            self.not_calibrated.push(reason);
        }
    }
}

/// 1σ of a sensor's estimated parameters, in the units of the estimate (metres, degrees, pixels). A parameter the
/// method held fixed is `None` (or 0 inside an array).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct SensorUncertainty {
    pub translation_m: [f64; 3],
    pub rotation_deg: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fx_px: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fy_px: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub principal_point_px: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<[f64; 5]>,
}

/// One target-1 placement in step 1 (Tables 1–2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TiltPlacement {
    pub frame: usize,
    pub target_id: u32,
    /// Bearing of p_a in the lidar frame, degrees.
    pub bearing_deg: f64,
    pub layers: Vec<u32>,
    /// Paper: the layer used, its regression points, eq. 9's α and eq. 10's z_a*.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper: Option<PaperPlacement>,
    /// Exact: the fitted base midpoint and heading in the levelled frame `[x0, y0, β°]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levelled_pose: Option<[f64; 3]>,
    /// This placement's residuals in the joint solve (paper: f1–f3 of Table 1; exact: RMS of its rows), metres.
    pub residuals_m: Vec<f64>,
    /// Exact: layers whose chord ends disagreed with the others beyond [`CHORD_OUTLIER_SIGMAS`] and were left
    /// out of the final solve (a shortened or widened chord: dropped edge returns, a mixed echo).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rejected_layers: Vec<u32>,
}

/// A chord whose ends' along-base residual, in units of each end's own σ (`Chord::edge_sigma_m`), exceeds this
/// many robust σ (1.4826·MAD over all chords of the lidar) is an outlier.
pub const CHORD_OUTLIER_SIGMAS: f64 = 3.5;
/// Floor of that robust σ (in the ends' σ): agreement better than the ends' own σ is luck.
pub const CHORD_OUTLIER_FLOOR: f64 = 1.0;
/// Rounds of reject-and-refit.
pub const CHORD_OUTLIER_ROUNDS: usize = 3;
/// Floor of the in-plane σ the exact tilt model weighs chord ends against (noise-free data), metres.
pub const PLANE_SIGMA_FLOOR_M: f64 = 0.002;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperPlacement {
    pub layer: u32,
    pub p_a: [f64; 3],
    pub p_b: [f64; 3],
    pub alpha_deg: f64,
    pub z_star_a_m: f64,
    /// The paper's Table 2 row: (p_a, p_b) of this placement solved alone.
    pub pair: Option<PairSolve>,
}

/// How each method finds target 2's apex (steps 2 and 3): exact fits the V template of known geometry, the
/// paper intersects the two regression lines.
fn v_fit(method: Method) -> preprocess::VFit {
    match method {
        Method::Paper => preprocess::VFit::TwoLines,
        Method::Exact | Method::Joint => preprocess::VFit::Template,
    }
}

/// Step 1 for one lidar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TiltReport {
    pub sensor: String,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub lm: LmSummary,
    /// Of target 1 alone (exact: before the ground plane joins; paper: the solve itself).
    pub observability: TiltObservability,
    pub placements: Vec<TiltPlacement>,
    /// Exact: the solution from target 1 alone, before the ground returns join.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub targets_only: Option<TargetsOnly>,
    /// Exact: ground returns in the final solve.
    pub ground_points: usize,
}

/// Step 1 from target 1 alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetsOnly {
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub lm: LmSummary,
}

/// Step 2 for one lidar (Table 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct YawReport {
    pub sensor: String,
    /// Mean ψ of eq. 16 (the paper's sign), degrees.
    pub psi_mean_deg: f64,
    pub psi_std_deg: f64,
    /// Our yaw, `−ψ`, degrees.
    pub yaw_deg: f64,
    pub placements: Vec<YawPlacement>,
    pub assumption: String,
}

/// One board placement in step 3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraPlacement {
    pub frame: usize,
    pub target_id: u32,
    pub lidar: String,
    /// Board centre from the lidar (vehicle frame), metres.
    pub centre_vehicle_m: [f64; 3],
    pub centre_px: [f64; 2],
    /// Residual of the centre `[u, v]` with the final camera, pixels.
    pub centre_residual_px: [f64; 2],
    /// RMS of all corners with the final camera (exact: with its fitted board heading), pixels.
    pub corners_rms_px: Option<f64>,
    /// Eq. 27 for this view, millimetres.
    pub focal_eq27_mm: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_heading_deg: Option<f64>,
}

/// Steps 3–4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraReport {
    pub sensor: String,
    pub rotation_deg: [f64; 3],
    pub focal_mm: f64,
    pub nominal_focal_mm: f64,
    /// The solve giving `rotation_deg` (paper: the all-placement centre solve used for reporting; exact: joint).
    pub lm: LmSummary,
    /// Paper: every 3-placement subset (Tables 5–6), the final angles their mean.
    pub subsets: Vec<CameraSubsetRow>,
    pub placements: Vec<CameraPlacement>,
}

/// `calibration.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub method: Method,
    pub sensors: Vec<SensorCalibration>,
    pub lidar_tilt: Vec<TiltReport>,
    pub lidar_yaw: Vec<YawReport>,
    pub camera: Option<CameraReport>,
    /// The joint refinement (`--method joint`): its residuals by kind of evidence.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<JointReport>,
    /// Every sensor pair's relative pose with its 1σ — what the data determine, free of the gauge (joint).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub relative: Vec<RelativePose>,
    /// What no target can fix — the rig's position in x, y and its heading — as the priors fixed it, with its
    /// 1σ (joint).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gauge: Option<Gauge>,
    pub warnings: Vec<Warning>,
}

/// `parent_from_child` of two calibrated sensors and its 1σ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelativePose {
    pub parent: String,
    pub child: String,
    pub translation_m: [f64; 3],
    /// `[roll, pitch, yaw]` of `parent_from_child`, degrees.
    pub rotation_deg: [f64; 3],
    pub translation_sigma_m: [f64; 3],
    pub rotation_sigma_deg: [f64; 3],
}

/// The gauge: the mean `[x, y]` of every calibrated sensor's position and the mean of their yaws (the rig's
/// heading), with their 1σ. The data fix the rig only up to these three; `definition` says what fixed them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gauge {
    pub definition: String,
    pub position_m: [f64; 2],
    pub heading_deg: f64,
    pub position_sigma_m: [f64; 2],
    pub heading_sigma_deg: f64,
}

/// The gauge quantities of a set of poses (`[x, y]`, yaw in radians): mean position and mean yaw (the
/// yaws unwrapped about the first), as [`Gauge`] defines them.
pub fn gauge_of(poses: &[RigidTransform]) -> Option<([f64; 2], f64)> {
    let first = poses.first()?;
    let y0 = first.rpy()[2];
    let n = poses.len() as f64;
    let mut xy = [0.0; 2];
    let mut yaw = 0.0;
    for p in poses {
        xy[0] += p.translation.x / n;
        xy[1] += p.translation.y / n;
        let d = p.rpy()[2] - y0;
        yaw += (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    }
    Some((xy, y0 + yaw / n))
}

/// The joint refinement's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct JointReport {
    pub lm: Option<LmSummary>,
    /// Residuals after the refinement, one row per kind of evidence (e.g. "chessboard corners", px).
    pub residuals: Vec<ResidualGroup>,
}

/// RMS of one kind of residual.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResidualGroup {
    /// What the residuals measure, e.g. `"chessboard corners"`, `"lidar_left target faces"`.
    pub group: String,
    pub count: usize,
    pub rms: f64,
    pub max_abs: f64,
    /// `"px"` or `"m"`.
    pub unit: String,
}

impl Calibration {
    pub fn sensor(&self, name: &str) -> Option<&SensorCalibration> {
        self.sensors.iter().find(|s| s.name == name)
    }

    /// The sensors the data did not determine ([`SensorCalibration::calibrated`]).
    pub fn uncalibrated(&self) -> impl Iterator<Item = &SensorCalibration> {
        self.sensors.iter().filter(|s| !s.calibrated)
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

struct Found {
    frame: usize,
    target_id: u32,
    obs: preprocess::TriangleObservation,
}

/// Step 1 for one lidar. Returns `None` (with warnings) when it cannot run.
fn solve_tilt(
    input: &SolveInput,
    sensor: &NominalSensor,
    method: Method,
    warnings: &mut Vec<Warning>,
) -> Result<Option<TiltReport>, SolveError> {
    let model = sensor
        .lidar
        .as_ref()
        .ok_or_else(|| SolveError::MissingModel {
            sensor: sensor.name.clone(),
            kind: "lidar",
        })?;
    let vehicle_from_lidar = above_ground(sensor, input.ground_height_m);
    let range_sigma = input.range_sigma_m(sensor);
    // Eq. 9's t_z: the lidar's height above the ground the targets stand on.
    let t_z = vehicle_from_lidar.translation.z;
    let dims = &input.targets.triangle;
    let [roll0, pitch0, _] = sensor.rotation_deg.map(f64::to_radians);
    let step = "lidar roll/pitch (target 1)".to_string();
    // Pass 1 with the nominal tilt; pass 2 re-selects the returns in the levelled frame of pass 1, where the
    // ground can be told from the target by height.
    let pass = |pose: &RigidTransform, clearance: f64, warnings: &mut Vec<Warning>| {
        let mut found = Vec::new();
        for frame in &input.frames {
            let Some(scan) = frame.scans.get(&sensor.name) else {
                continue;
            };
            for t in frame
                .targets
                .iter()
                .filter(|t| t.kind == TargetKind::Triangle)
            {
                let aimed = is_for(t, &sensor.name);
                // The paper uses the placements meant for this lidar; exact also tries every other triangle it sees.
                if !aimed && method == Method::Paper {
                    continue;
                }
                let seed = item_seed(frame.index, &sensor.name, t.id);
                match preprocess::find_triangle(
                    scan,
                    model,
                    pose,
                    t.approx_position_m,
                    dims,
                    clearance,
                    seed,
                ) {
                    Ok(obs) => found.push(Found {
                        frame: frame.index,
                        target_id: t.id,
                        obs,
                    }),
                    Err(e) if aimed => warnings.push(Warning::TargetNotFound {
                        frame: frame.index,
                        target_id: t.id,
                        kind: t.kind,
                        sensor: sensor.name.clone(),
                        reason: e.to_string(),
                    }),
                    Err(_) => {}
                }
            }
        }
        found
    };
    let mut scratch = Vec::new();
    let first = pass(
        &vehicle_from_lidar,
        preprocess::GROUND_CLEARANCE_NOMINAL_M,
        &mut scratch,
    );
    let solve_once = |found: &[Found], ground: Vec<DVec3>, warnings: &mut Vec<Warning>| match method
    {
        Method::Paper => tilt_paper(sensor, found, dims, t_z, warnings),
        Method::Exact | Method::Joint => {
            tilt_exact(sensor, range_sigma, found, dims, t_z, roll0, pitch0, ground)
        }
    };
    let mut first_report = solve_once(&first, Vec::new(), &mut Vec::new());
    // A nominal tilt degrees off (a wrong drawing) puts the targets' returns below the nominal ground, where
    // pass 1 drops them: then pass 1 again without the height test (the shared-plane fit still tells a target,
    // hit by every layer, from the ground, hit by one at a time), kept where it finds more.
    let logged = input
        .frames
        .iter()
        .filter(|f| f.scans.contains_key(&sensor.name))
        .flat_map(|f| &f.targets)
        .filter(|t| t.kind == TargetKind::Triangle && is_for(t, &sensor.name))
        .count();
    let mut first = first;
    if first.len() < logged || first_report.is_none() {
        let loose = pass(&vehicle_from_lidar, f64::NEG_INFINITY, &mut Vec::new());
        if loose.len() > first.len() {
            if let Some(r) = solve_once(&loose, Vec::new(), &mut Vec::new()) {
                first_report = Some(r);
                first = loose;
            }
        }
    }
    let found = match &first_report {
        Some(r) => {
            let levelled =
                lidar_tilt::levelled_from_lidar(r.roll_deg.to_radians(), r.pitch_deg.to_radians());
            let pose = preprocess::levelled_vehicle_pose(&vehicle_from_lidar, &levelled);
            pass(&pose, preprocess::GROUND_CLEARANCE_LEVELLED_M, warnings)
        }
        None => {
            warnings.append(&mut scratch);
            first
        }
    };
    if found.is_empty() {
        warnings.push(Warning::StepSkipped {
            sensor: sensor.name.clone(),
            step,
            reason: "no target-1 placement found".into(),
        });
        return Ok(None);
    }
    if found.len() < 2 {
        warnings.push(Warning::TooFewPlacements {
            sensor: sensor.name.clone(),
            step: step.clone(),
            found: found.len(),
            needed: 2,
        });
    }
    let Some(mut report) = solve_once(&found, Vec::new(), warnings) else {
        warnings.push(Warning::StepSkipped {
            sensor: sensor.name.clone(),
            step,
            reason: "eq. 9 has no real root for any placement".into(),
        });
        return Ok(None);
    };
    let observability = report.observability.clone();
    let bearings: Vec<f64> = report.placements.iter().map(|p| p.bearing_deg).collect();
    let spread = bearings.iter().copied().fold(f64::MIN, f64::max)
        - bearings.iter().copied().fold(f64::MAX, f64::min);
    if method != Method::Paper {
        // The model stands the triangles on the ground plane z = 0; the ground returns around the rig must lie on
        // the same plane. Selected with the target-only tilt, then again, tighter, with the joint one — only
        // where the beam is narrow enough for its echo to mark the ground under its centre ray (pencil beams;
        // a real 0.8° beam at 2–3° depression does not qualify, and step 1 then rests on target 1 alone).
        let scans: Vec<&LidarScan> = input
            .frames
            .iter()
            .filter_map(|f| f.scans.get(&sensor.name))
            .collect();
        let targets_only = TargetsOnly {
            roll_deg: report.roll_deg,
            pitch_deg: report.pitch_deg,
            lm: report.lm.clone(),
        };
        for tolerance in [
            preprocess::GROUND_SELECT_WIDE,
            preprocess::GROUND_SELECT_TIGHT,
        ] {
            let levelled = lidar_tilt::levelled_from_lidar(
                report.roll_deg.to_radians(),
                report.pitch_deg.to_radians(),
            );
            let ground = preprocess::select_ground(&scans, model, &levelled, t_z, tolerance);
            if ground.len() < preprocess::MIN_GROUND_POINTS {
                break;
            }
            if let Some(r) = solve_once(&found, ground, warnings) {
                report = r;
            }
        }
        report.observability = observability.clone();
        report.targets_only = Some(targets_only);
    }
    if !report.lm.converged {
        warnings.push(Warning::NotConverged {
            sensor: sensor.name.clone(),
            step: step.clone(),
            termination: report.lm.termination.clone(),
        });
    }
    // Target 1 alone: flagged when its information is lopsided or its placements share one bearing.
    if observability.ratio > lidar_tilt::TILT_OBSERVABILITY_RATIO
        || spread < lidar_tilt::MIN_BEARING_SPREAD_DEG
    {
        let about = if spread < lidar_tilt::MIN_BEARING_SPREAD_DEG {
            bearings.iter().sum::<f64>() / bearings.len().max(1) as f64
        } else {
            observability.weak_axis_bearing_deg
        };
        warnings.push(Warning::TiltUnobservableAboutLineOfSight {
            sensor: sensor.name.clone(),
            about_bearing_deg: about,
            ratio: observability.ratio,
            bearing_spread_deg: spread,
        });
    }
    Ok(Some(report))
}

fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

fn tilt_paper(
    sensor: &NominalSensor,
    found: &[Found],
    dims: &crate::rig::TriangleTarget,
    t_z: f64,
    warnings: &mut Vec<Warning>,
) -> Option<TiltReport> {
    let mut rows = Vec::new();
    let mut points = Vec::new();
    let mut z_star = Vec::new();
    for f in found {
        // The paper's layer, else the layer crossing the target with the most beams.
        let chord = f
            .obs
            .chords
            .iter()
            .find(|c| c.layer == PAPER_LAYER)
            .or_else(|| f.obs.chords.iter().max_by_key(|c| c.beams))?;
        let (pa, pb) = (v3(chord.p_a), v3(chord.p_b));
        // Eq. 9 reads the chord off the range difference |p_b| − |p_a|: only a chord close to the line of sight
        // (a shallow placement, fig. 10) has one. A steep placement (for exact and joint) is not eq. 9's.
        let sight_angle_deg = (pb - pa)
            .normalize_or_zero()
            .dot((pa + pb).normalize_or_zero())
            .abs()
            .min(1.0)
            .acos()
            .to_degrees();
        if sight_angle_deg > lidar_tilt::PAPER_MAX_CHORD_SIGHT_ANGLE_DEG {
            warnings.push(Warning::TargetNotFound {
                frame: f.frame,
                target_id: f.target_id,
                kind: TargetKind::Triangle,
                sensor: sensor.name.clone(),
                reason: format!(
                    "eq. 9 needs the chord within {}° of the line of sight; this one is at {sight_angle_deg:.0}° \
                     (a steep placement, for exact and joint)",
                    lidar_tilt::PAPER_MAX_CHORD_SIGHT_ANGLE_DEG
                ),
            });
            continue;
        }
        let Some(alpha) =
            lidar_tilt::eq9_alpha(pa.length(), pb.length(), dims.base_m, dims.height_m, t_z)
        else {
            warnings.push(Warning::TargetNotFound {
                frame: f.frame,
                target_id: f.target_id,
                kind: TargetKind::Triangle,
                sensor: sensor.name.clone(),
                reason: "eq. 9 has no real root for its range difference".into(),
            });
            continue;
        };
        let zs = -pa.length() * alpha.sin();
        points.push(pa);
        z_star.push(zs);
        rows.push(TiltPlacement {
            frame: f.frame,
            target_id: f.target_id,
            bearing_deg: pa.y.atan2(pa.x).to_degrees(),
            layers: vec![chord.layer],
            paper: Some(PaperPlacement {
                layer: chord.layer,
                p_a: chord.p_a,
                p_b: chord.p_b,
                alpha_deg: alpha.to_degrees(),
                z_star_a_m: zs,
                pair: lidar_tilt::solve_pair(pa, pb, dims, t_z),
            }),
            levelled_pose: None,
            residuals_m: Vec::new(),
            rejected_layers: Vec::new(),
        });
    }
    if points.is_empty() {
        return None;
    }
    let model = PaperTiltModel { points, z_star };
    // §3.1.2: L-M from roll = pitch = 0 and p* = p.
    let out = lm::solve(&model, model.initial(0.0, 0.0));
    for (i, row) in rows.iter_mut().enumerate() {
        row.residuals_m = out.residuals.rows(3 * i, 3).iter().copied().collect();
    }
    Some(TiltReport {
        sensor: sensor.name.clone(),
        roll_deg: out.x[0].to_degrees(),
        pitch_deg: out.x[1].to_degrees(),
        observability: lidar_tilt::tilt_observability(&out.jacobian),
        lm: out.summary,
        placements: rows,
        targets_only: None,
        ground_points: 0,
    })
}

#[allow(clippy::too_many_arguments)]
fn tilt_exact(
    sensor: &NominalSensor,
    range_sigma_m: f64,
    found: &[Found],
    dims: &crate::rig::TriangleTarget,
    t_z: f64,
    roll0: f64,
    pitch0: f64,
    ground: Vec<DVec3>,
) -> Option<TiltReport> {
    // keep[i][k]: chord k of placement i takes part.
    let mut keep: Vec<Vec<bool>> = found
        .iter()
        .map(|f| vec![true; f.obs.chords.len()])
        .collect();
    let plane_sigma = range_sigma_m.max(PLANE_SIGMA_FLOOR_M);
    let build = |keep: &[Vec<bool>], ground: Vec<DVec3>| ExactTiltModel {
        placements: found
            .iter()
            .zip(keep)
            .map(|(f, k)| {
                f.obs
                    .chords
                    .iter()
                    .zip(k)
                    .filter(|(_, &k)| k)
                    .map(|(c, _)| ExactChord {
                        edge_a: v3(c.edge_a),
                        edge_b: v3(c.edge_b),
                        along_weight: c
                            .edge_sigma_m
                            .map(|s| preprocess::chord_end_weight(plane_sigma, s)),
                        interior: c.interior.iter().map(|p| v3(*p)).collect(),
                    })
                    .collect()
            })
            .collect(),
        base_m: dims.base_m,
        height_m: dims.height_m,
        t_z,
        ground,
    };
    let mut model = build(&keep, ground.clone());
    let mut out = lm::solve(&model, model.initial(roll0, pitch0));
    // Reject chords whose ends disagree with the rest (robust σ from the median), refit, repeat.
    for _ in 0..CHORD_OUTLIER_ROUNDS {
        let mut along = Vec::new(); // (placement, chord, |residual|)
        let mut row = 0;
        for (i, k) in keep.iter().enumerate() {
            for (c, chord) in found[i].obs.chords.iter().enumerate() {
                if !k[c] {
                    continue;
                }
                // Rows per chord: edge_a (plane, along), edge_b (plane, along), interior planes.
                let (ra, rb) = (out.residuals[row + 1], out.residuals[row + 3]);
                // In units of the ends' own σ (the rows carry plane_sigma / σ_end).
                along.push((i, c, (0.5 * (ra * ra + rb * rb)).sqrt() / plane_sigma));
                row += 4 + chord.interior.len();
            }
        }
        let mags: Vec<f64> = along.iter().map(|a| a.2).collect();
        let sigma = (1.4826 * upper_median(mags).unwrap_or(0.0)).max(CHORD_OUTLIER_FLOOR);
        let mut changed = false;
        for &(i, c, r) in &along {
            // Every placement keeps at least one chord.
            if r > CHORD_OUTLIER_SIGMAS * sigma && keep[i].iter().filter(|&&k| k).count() > 1 {
                keep[i][c] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        model = build(&keep, ground.clone());
        // Same unknowns (every placement keeps a chord): start from the last solution.
        let x = out.x.clone();
        out = lm::solve(&model, x);
    }
    let ground_points = model.ground.len();
    let mut rows = Vec::new();
    let mut offset = 0;
    for (i, f) in found.iter().enumerate() {
        let used = f.obs.chords.iter().zip(&keep[i]).filter(|(_, &k)| k);
        let n: usize = used.clone().map(|(c, _)| 4 + c.interior.len()).sum();
        let part = out.residuals.rows(offset, n);
        offset += n;
        let pa = f.obs.chords.first().map_or(DVec3::X, |c| v3(c.edge_a));
        rows.push(TiltPlacement {
            frame: f.frame,
            target_id: f.target_id,
            bearing_deg: pa.y.atan2(pa.x).to_degrees(),
            layers: used.map(|(c, _)| c.layer).collect(),
            paper: None,
            levelled_pose: Some([
                out.x[2 + 3 * i],
                out.x[3 + 3 * i],
                out.x[4 + 3 * i].to_degrees(),
            ]),
            residuals_m: vec![(part.norm_squared() / n.max(1) as f64).sqrt()],
            rejected_layers: f
                .obs
                .chords
                .iter()
                .zip(&keep[i])
                .filter(|(_, &k)| !k)
                .map(|(c, _)| c.layer)
                .collect(),
        });
    }
    Some(TiltReport {
        sensor: sensor.name.clone(),
        roll_deg: out.x[0].to_degrees(),
        pitch_deg: out.x[1].to_degrees(),
        observability: lidar_tilt::tilt_observability(&out.jacobian),
        lm: out.summary,
        placements: rows,
        targets_only: None,
        ground_points,
    })
}

/// A V apex found by one lidar, in the vehicle frame via the calibrated lidar.
struct Apex {
    frame: usize,
    target_id: u32,
    lidar: String,
    vehicle_xy: [f64; 2],
}

/// Step 2 for one lidar, given its step-1 roll and pitch.
fn solve_yaw(
    input: &SolveInput,
    sensor: &NominalSensor,
    roll: f64,
    pitch: f64,
    method: Method,
    warnings: &mut Vec<Warning>,
) -> Result<Option<YawReport>, SolveError> {
    let model = sensor
        .lidar
        .as_ref()
        .ok_or_else(|| SolveError::MissingModel {
            sensor: sensor.name.clone(),
            kind: "lidar",
        })?;
    let vehicle_from_lidar = above_ground(sensor, input.ground_height_m);
    let levelled = lidar_tilt::levelled_from_lidar(roll, pitch);
    let fit = v_fit(method);
    let mut rows = Vec::new();
    for frame in &input.frames {
        let Some(scan) = frame.scans.get(&sensor.name) else {
            continue;
        };
        for t in frame.targets.iter().filter(|t| {
            t.kind == TargetKind::VCorner
                && !t.carries_chessboard
                && t.aimed_at.as_deref() == Some(&sensor.name)
        }) {
            let seed = item_seed(frame.index, &sensor.name, t.id);
            match preprocess::find_v(
                scan,
                model,
                &vehicle_from_lidar,
                &levelled,
                t.approx_position_m,
                &input.targets.v_corner,
                seed,
                fit,
            ) {
                Ok(v) => rows.push(YawPlacement {
                    frame: frame.index,
                    target_id: t.id,
                    apex_levelled_m: v.apex_levelled,
                    psi_deg: lidar_yaw::eq16_bearing_deg(v.apex_levelled[0], v.apex_levelled[1]),
                    two_line_psi_deg: lidar_yaw::eq16_bearing_deg(
                        v.two_line_apex_levelled[0],
                        v.two_line_apex_levelled[1],
                    ),
                    template: v.template,
                    face_rms_m: v.face_rms_m,
                    opening_deg: v.opening_deg,
                }),
                Err(e) => warnings.push(Warning::TargetNotFound {
                    frame: frame.index,
                    target_id: t.id,
                    kind: t.kind,
                    sensor: sensor.name.clone(),
                    reason: e.to_string(),
                }),
            }
        }
    }
    let Some(psi) = lidar_yaw::mean_psi_deg(&rows) else {
        warnings.push(Warning::StepSkipped {
            sensor: sensor.name.clone(),
            step: "lidar yaw (target 2)".into(),
            reason: "no target-2 placement aimed at this lidar was found".into(),
        });
        return Ok(None);
    };
    Ok(Some(YawReport {
        sensor: sensor.name.clone(),
        psi_mean_deg: psi,
        psi_std_deg: lidar_yaw::spread_psi_deg(&rows),
        yaw_deg: -psi,
        placements: rows,
        assumption: "each target-2 apex marked aimed_at this lidar stands on the line through the lidar parallel to \
                     the vehicle x axis (the paper's fig. 14)"
            .into(),
    }))
}

/// Steps 3–4. `lidars` are the calibrated lidars (name, vehicle_from_lidar-as-(roll, pitch, yaw), model).
fn solve_camera(
    input: &SolveInput,
    camera: &NominalSensor,
    lidars: &[(NominalSensor, [f64; 3])],
    method: Method,
    warnings: &mut Vec<Warning>,
) -> Result<Option<CameraReport>, SolveError> {
    let cam_model = camera
        .camera
        .as_ref()
        .ok_or_else(|| SolveError::MissingModel {
            sensor: camera.name.clone(),
            kind: "camera",
        })?;
    let board = &input.targets.chessboard;
    let intr = FocalPinhole::from_datasheet(cam_model);
    let nominal_focal = cam_model.focal_mm;
    let cam_pos = v3(camera.translation_m);
    let step = "camera orientation (targets 2+3)".to_string();
    let mut apexes = Vec::new();
    let mut views = Vec::new();
    for frame in &input.frames {
        for t in frame
            .targets
            .iter()
            .filter(|t| t.kind == TargetKind::VCorner && t.carries_chessboard)
        {
            let Some(corners) = frame
                .board_corners_px
                .as_ref()
                .and_then(|c| camera::canonical_corners(board, c))
            else {
                warnings.push(Warning::BoardNotDetected {
                    frame: frame.index,
                    target_id: t.id,
                });
                continue;
            };
            // The lidar the log names first, then any other that finds the V.
            let mut order: Vec<&(NominalSensor, [f64; 3])> = lidars.iter().collect();
            order.sort_by_key(|(s, _)| t.aimed_at.as_deref() != Some(s.name.as_str()));
            let mut apex = None;
            let mut reasons = Vec::new();
            for (s, rpy) in order {
                let (Some(model), Some(scan)) = (s.lidar.as_ref(), frame.scans.get(&s.name)) else {
                    continue;
                };
                let levelled = lidar_tilt::levelled_from_lidar(rpy[0], rpy[1]);
                let seed = item_seed(frame.index, &s.name, t.id);
                match preprocess::find_v(
                    scan,
                    model,
                    &above_ground(s, input.ground_height_m),
                    &levelled,
                    t.approx_position_m,
                    &input.targets.v_corner,
                    seed,
                    v_fit(method),
                ) {
                    Ok(v) => {
                        // Eq. 19/21: levelled → vehicle is Rz(yaw) plus the known translation.
                        let p = rot_z(rpy[2])
                            * DVec3::new(v.apex_levelled[0], v.apex_levelled[1], 0.0)
                            + v3(s.translation_m);
                        apex = Some(Apex {
                            frame: frame.index,
                            target_id: t.id,
                            lidar: s.name.clone(),
                            vehicle_xy: [p.x, p.y],
                        });
                        break;
                    }
                    Err(e) => reasons.push(format!("{}: {e}", s.name)),
                }
            }
            match apex {
                Some(a) => {
                    views.push(BoardView {
                        centre: DVec3::new(
                            a.vehicle_xy[0],
                            a.vehicle_xy[1],
                            input.ground_height_m + board.centre_height_m,
                        ),
                        corners_px: corners,
                    });
                    apexes.push(a);
                }
                None => warnings.push(Warning::TargetNotFound {
                    frame: frame.index,
                    target_id: t.id,
                    kind: t.kind,
                    sensor: t.aimed_at.clone().unwrap_or_default(),
                    reason: if reasons.is_empty() {
                        "no lidar scan".into()
                    } else {
                        reasons.join("; ")
                    },
                }),
            }
        }
    }
    if views.is_empty() {
        warnings.push(Warning::StepSkipped {
            sensor: camera.name.clone(),
            step,
            reason: "no board placement with both a lidar apex and detected corners".into(),
        });
        return Ok(None);
    }
    if views.len() < 3 {
        warnings.push(Warning::TooFewPlacements {
            sensor: camera.name.clone(),
            step: step.clone(),
            found: views.len(),
            needed: 3,
        });
    }
    let centre_px: Vec<[f64; 2]> = views
        .iter()
        .map(|v| camera::centre_pixel(board, &v.corners_px))
        .collect();
    let x0 = nalgebra::DVector::from_vec(camera.rotation_deg.map(f64::to_radians).to_vec());
    let centre_model = |focal: f64, idx: &[usize]| CentreModel {
        intr,
        focal_mm: focal,
        camera_position: cam_pos,
        centres: idx.iter().map(|&i| views[i].centre).collect(),
        pixels: idx.iter().map(|&i| centre_px[i]).collect(),
    };
    let all: Vec<usize> = (0..views.len()).collect();
    let mut subsets = Vec::new();
    let (rpy, focal, summary, headings) = match method {
        Method::Paper => {
            // Tables 5–6: every 3-placement subset, the plain mean of their angles.
            let combos = combinations3(views.len());
            let mut sum = [0.0; 3];
            for c in &combos {
                let m = centre_model(nominal_focal, c);
                let out = lm::solve(&m, x0.clone());
                let r = [out.x[0], out.x[1], out.x[2]];
                for k in 0..3 {
                    sum[k] += r[k];
                }
                subsets.push(CameraSubsetRow {
                    placements: c.iter().map(|&i| apexes[i].frame).collect(),
                    rotation_deg: r.map(f64::to_degrees),
                    residuals_px: out.residuals.iter().copied().collect(),
                    converged: out.summary.converged,
                    condition_number: out.summary.condition_number,
                });
                if !out.summary.converged {
                    warnings.push(Warning::NotConverged {
                        sensor: camera.name.clone(),
                        step: format!("{step}, subset {c:?}"),
                        termination: out.summary.termination.clone(),
                    });
                }
            }
            let m = centre_model(nominal_focal, &all);
            let out = lm::solve(&m, x0.clone());
            let rpy = if combos.is_empty() {
                [out.x[0], out.x[1], out.x[2]]
            } else {
                sum.map(|s| s / combos.len() as f64)
            };
            // Step 4, eq. 27 once with the orientation found with the nominal focal length.
            let r = optical_from_vehicle_rpy(rpy);
            let f: f64 = views
                .iter()
                .map(|v| {
                    camera::eq27_focal_mm(board, &intr, &v.corners_px, (r * (v.centre - cam_pos)).z)
                })
                .sum::<f64>()
                / views.len() as f64;
            (rpy, f, out.summary, None)
        }
        Method::Exact | Method::Joint => {
            let jm = JointModel {
                intr,
                board: board.clone(),
                camera_position: cam_pos,
                views: views.clone(),
            };
            let mut x = vec![x0[0], x0[1], x0[2], nominal_focal];
            for v in &views {
                // Start facing the camera.
                let d = cam_pos - v.centre;
                x.push(d.y.atan2(d.x));
            }
            let out = lm::solve(&jm, nalgebra::DVector::from_vec(x));
            let headings: Vec<f64> = (0..views.len()).map(|i| out.x[4 + i]).collect();
            (
                [out.x[0], out.x[1], out.x[2]],
                out.x[3],
                out.summary,
                Some(headings),
            )
        }
    };
    if !summary.converged {
        warnings.push(Warning::NotConverged {
            sensor: camera.name.clone(),
            step: step.clone(),
            termination: summary.termination.clone(),
        });
    }
    let r = optical_from_vehicle_rpy(rpy);
    let placements = apexes
        .iter()
        .zip(&views)
        .enumerate()
        .map(|(i, (a, v))| {
            let uv = intr.project(focal, r * (v.centre - cam_pos));
            let corners_rms_px = headings.as_ref().map(|h| {
                let right = camera::board_right(h[i]);
                let cols = board.inner_corners[0];
                let ss: f64 = v
                    .corners_px
                    .iter()
                    .enumerate()
                    .map(|(k, px)| {
                        let (a, b) = camera::corner_offset(board, k as u32 % cols, k as u32 / cols);
                        let p = v.centre + right * a + DVec3::Z * b;
                        let q = intr.project(focal, r * (p - cam_pos));
                        (q[0] - px[0]).powi(2) + (q[1] - px[1]).powi(2)
                    })
                    .sum();
                (ss / v.corners_px.len() as f64).sqrt()
            });
            CameraPlacement {
                frame: a.frame,
                target_id: a.target_id,
                lidar: a.lidar.clone(),
                centre_vehicle_m: v.centre.to_array(),
                centre_px: centre_px[i],
                centre_residual_px: [uv[0] - centre_px[i][0], uv[1] - centre_px[i][1]],
                corners_rms_px,
                focal_eq27_mm: camera::eq27_focal_mm(
                    board,
                    &intr,
                    &v.corners_px,
                    (r * (v.centre - cam_pos)).z,
                ),
                board_heading_deg: headings.as_ref().map(|h| h[i].to_degrees()),
            }
        })
        .collect();
    Ok(Some(CameraReport {
        sensor: camera.name.clone(),
        rotation_deg: rpy.map(f64::to_degrees),
        focal_mm: focal,
        nominal_focal_mm: nominal_focal,
        lm: summary,
        subsets,
        placements,
    }))
}

fn combinations3(n: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                out.push(vec![a, b, c]);
            }
        }
    }
    out
}

/// Run steps 1–4 on `input` (and, for [`Method::Joint`], the joint refinement with default options).
pub fn solve(input: &SolveInput, method: Method) -> Result<Calibration, SolveError> {
    match method {
        Method::Joint => solve_joint(input, &joint::JointOptions::default()),
        m => solve_steps(input, m),
    }
}

/// The exact pipeline, then [`joint::refine`] with `opts`.
pub fn solve_joint(
    input: &SolveInput,
    opts: &joint::JointOptions,
) -> Result<Calibration, SolveError> {
    let mut cal = solve_steps(input, Method::Exact)?;
    joint::refine(input, &mut cal, opts);
    cal.method = Method::Joint;
    Ok(cal)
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
