//! What the solver is given — only what a real rig records: the operator's rig description
//! ([`crate::rig`]: nominal poses and datasheets, each quantity with its σ), the target dimensions, the
//! operator's capture log and, per frame, each lidar's scan and the camera's detected chessboard corners.
//! The dataset reader (`crate::dataset`) fills these; tests build them analytically.

use std::collections::BTreeMap;

pub use crate::rig::SensorDescription as NominalSensor;
use crate::rig::{LidarDatasheet, TargetDimensions, TargetKind};
use crate::stats::upper_median;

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

/// One lidar's scan of one frame (a frame's several scans averaged into one).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LidarScan {
    pub points: Vec<ScanPoint>,
    /// 1σ of a return's range in this scan, measured from the data ([`super::noise`]); `None` where the scan
    /// has too few smooth runs to tell (the steps then fall back to the datasheet's accuracy).
    pub range_sigma_m: Option<f64>,
}

impl LidarScan {
    /// 1σ of one return's range in this scan: measured from the data ([`Self::range_sigma_m`]), else the
    /// datasheet's range accuracy and resolution ([`super::noise::datasheet_sigma`]).
    pub fn range_sigma(&self, sheet: &LidarDatasheet) -> f64 {
        self.range_sigma_m
            .unwrap_or_else(|| super::noise::datasheet_sigma(sheet))
    }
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

/// Everything one solve reads.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveInput {
    pub sensors: Vec<NominalSensor>,
    pub targets: TargetDimensions,
    /// Height of the ground plane in the vehicle frame (z), metres: the targets stand on it.
    pub ground_height_m: f64,
    pub frames: Vec<FrameInput>,
}

impl SolveInput {
    /// 1σ of one return's range in `lidar`'s (averaged) scans, measured from the data: the median of the
    /// frames' estimates ([`super::noise::range_sigma`]), or the datasheet's range accuracy and resolution
    /// where no frame could tell.
    pub fn range_sigma_m(&self, lidar: &NominalSensor) -> f64 {
        let s: Vec<f64> = self
            .frames
            .iter()
            .filter_map(|f| f.scans.get(&lidar.name)?.range_sigma_m)
            .collect();
        if s.is_empty() {
            return lidar
                .lidar
                .as_ref()
                .map_or(0.0, super::noise::datasheet_sigma);
        }
        upper_median(s).unwrap_or(0.0)
    }
}
