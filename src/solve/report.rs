//! `calibration.json`: the solved sensors, every step's report (the paper's Tables 1–6 and the joint
//! refinement), the relative poses, the gauge and the warnings.

use serde::{Deserialize, Serialize};

use super::camera::CameraSubsetRow;
use super::lidar_tilt::{PairSolve, TiltObservability};
use super::lidar_yaw::YawPlacement;
use super::lm::LmSummary;
use super::Method;
use crate::geometry::RigidTransform;
use crate::rig::{SensorKind, TargetKind};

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
    /// The joint refinement's 1σ of a gauge-free quantity — a sensor pair's relative rotation or translation
    /// axis, a sensor's height — is above the accuracy rigcal is verified to ([`crate::solve::PRECISION_GOAL`]:
    /// 0.02°, 3 mm) though below the `unobservable` thresholds: the data determine it, but not to that
    /// accuracy. The calibration is still a result; this says it is a coarse one.
    Imprecise {
        sensor: String,
        parameter: String,
        sigma: f64,
        goal: f64,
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
    /// The data contradict a prior group (a [`Warning::NominalContradicted`] names what): the group's stated σ
    /// were widened by `factor`, the RMS of its standardised residuals, for the 1σ of what rests on them — the
    /// gauge above all, which no data can check. The estimate is unchanged.
    PriorsWidened {
        group: String,
        factor: f64,
        detail: String,
    },
    /// A lidar's scan files held points without a return (NaN or infinite coordinates: PCL's mark for
    /// "no return"), left out of the solve.
    NoReturnPoints {
        sensor: String,
        points: usize,
        frames: usize,
    },
    /// The method does not estimate `quantity` (a field of the sensor's entry): the nominal stands in for it,
    /// and the sensor's [`SensorCalibration::from_nominal`] names it. `paper` and `exact` estimate no
    /// translation and hold the camera's principal point and distortion.
    NominalStandsIn {
        sensor: String,
        quantity: String,
        reason: String,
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
    /// The fields of this entry the method did not estimate and took from the nominal rig
    /// ([`FROM_NOMINAL_FIELDS`]; a [`Warning::NominalStandsIn`] says why): `paper` and `exact` write the
    /// operator's taped translation as `translation_m`. Those values are the operator's, **not a result**:
    /// `solve` exits with [`EXIT_NOMINAL_STANDS_IN`], `export` refuses them unless told otherwise and `verify`
    /// labels the errors they carry. Empty (absent) when the method estimated every field.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub from_nominal: Vec<String>,
}

/// The fields [`SensorCalibration::from_nominal`] may name.
pub const FROM_NOMINAL_FIELDS: &[&str] = &["translation_m", "principal_point_px", "distortion"];

/// `SensorCalibration::calibrated` of a file without it (hand-written: taken as calibrated).
pub fn calibrated_by_default() -> bool {
    true
}

/// `rigcal solve`'s exit code when it wrote `calibration.json` but some sensor in it is not calibrated
/// ([`SensorCalibration::calibrated`]); bad input is 2, as for every command.
pub const EXIT_NOT_CALIBRATED: u8 = 3;

/// `rigcal solve`'s exit code when every sensor is calibrated in what the method estimates, but some field of
/// `calibration.json` is the nominal standing in for what it does not ([`SensorCalibration::from_nominal`]:
/// `paper` and `exact` write the taped translations). [`EXIT_NOT_CALIBRATED`] wins when both hold.
pub const EXIT_NOMINAL_STANDS_IN: u8 = 4;

impl SensorCalibration {
    /// Marks the sensor not calibrated, for `reason`.
    pub(crate) fn mark_not_calibrated(&mut self, reason: impl Into<String>) {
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
    /// Where the second start (after a contradicted taped translation) put the camera: registered to the
    /// lidar-placed boards. Absent on a single pass, and where too few boards registered or the fit was not
    /// trusted (the exact steps' camera then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_start: Option<CameraStart>,
}

/// The joint refinement's camera start (`solve::joint::register`): the camera's pose and focal scale that put
/// each board's centre, seen in the image, on the centre its lidar places, and the lidars' horizontal shifts that
/// make the boards of different lidars agree; the rig's mean position held at the taped one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraStart {
    /// The boards registered.
    pub boards: usize,
    /// RMS distance of the registered board centres from the lidar-placed ones, metres.
    pub rms_m: f64,
    /// The focal length over the lens marking.
    pub focal_scale: f64,
    /// `vehicle_from_camera`: translation, metres, and `[roll, pitch, yaw]`, degrees.
    pub translation_m: [f64; 3],
    pub rotation_deg: [f64; 3],
    /// Per lidar that placed a board, the horizontal shift `[dx, dy]` of its starting translation, metres.
    pub lidar_shift_m: std::collections::BTreeMap<String, [f64; 2]>,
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

    /// The calibrated sensors with a field the nominal stands in for ([`SensorCalibration::from_nominal`]).
    pub fn with_nominal_fields(&self) -> impl Iterator<Item = &SensorCalibration> {
        self.sensors
            .iter()
            .filter(|s| s.calibrated && !s.from_nominal.is_empty())
    }
}
