//! What the solver is given — only what a real rig records: the nominal rig, the target dimensions, the
//! operator's capture log and, per frame, each lidar's scan and the camera's detected chessboard corners.
//! The dataset reader (`crate::dataset`) fills these; tests build them analytically.

use std::collections::BTreeMap;

use crate::geometry::{PoseDeg, RigidTransform};
use crate::scenario::{CameraModel, LidarModel, SensorKind, TargetDimensions, TargetKind};

/// One lidar return in the lidar frame (a PCD row without the simulator's `target` label).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanPoint {
    pub xyz: [f64; 3],
    pub intensity: f64,
    pub layer: u32,
    pub echo: u32,
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub range_m: f64,
}

/// One lidar's scan of one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LidarScan {
    pub points: Vec<ScanPoint>,
}

/// A capture-log entry: which target stands roughly where (±0.5 m), as an operator notes it.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedTarget {
    pub id: u32,
    pub kind: TargetKind,
    /// Approximate `[x, y]` of the reference point (triangle: base midpoint; V: apex) in the vehicle frame.
    pub approx_position_m: [f64; 2],
    pub aimed_at: Option<String>,
    /// A chessboard is carried above this V target.
    pub carries_chessboard: bool,
}

/// One frame: its log entries, each lidar's scan (by sensor name) and the detected board corners.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameInput {
    pub index: usize,
    pub targets: Vec<LoggedTarget>,
    pub scans: BTreeMap<String, LidarScan>,
    /// Inner corners of the chessboard in the camera image, row-major, `None` when not detected.
    pub board_corners_px: Option<Vec<[f64; 2]>>,
}

/// A sensor as the solver knows it before calibrating: nominal pose and model (camera: nominal focal).
#[derive(Debug, Clone, PartialEq)]
pub struct NominalSensor {
    pub name: String,
    pub kind: SensorKind,
    pub pose: PoseDeg,
    pub lidar: Option<LidarModel>,
    pub camera: Option<CameraModel>,
}

impl NominalSensor {
    pub fn vehicle_from_sensor(&self) -> RigidTransform {
        self.pose.to_transform()
    }
}

/// Everything one solve reads.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveInput {
    pub sensors: Vec<NominalSensor>,
    pub targets: TargetDimensions,
    /// Height of the ground plane in the vehicle frame (z), metres: the targets stand on it.
    pub ground_height_m: f64,
    pub frames: Vec<FrameInput>,
}
