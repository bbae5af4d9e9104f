//! Dataset format v1 (docs/dataset.md): what rigcal writes and what the solver reads.
//!
//! ```text
//! DIR/manifest.json            format, version, seed, the scenario, the nominal rig, the ground-truth rig
//! DIR/capture_log.json         per frame: which target stands where, roughly (the operator's notes)
//! DIR/frames/NNNNNN/<lidar>.pcd   one per lidar, PCD v0.7 (lidar frame)
//! DIR/frames/NNNNNN/camera.png    8-bit image as the camera delivers it (plus camera.exr: linear, depth, ids)
//! DIR/frames/NNNNNN/labels.json   ground truth of the frame
//! DIR/frames/NNNNNN/scene.glb     the frame's whole scene, vehicle frame under a y-up root node
//! ```
//!
//! A frame directory is written under a temporary name and renamed into place when complete; the manifest is
//! written last. A directory without `manifest.json`, or a `frames/.NNNNNN.partial*` directory, is incomplete.
//! [`RecordedDataset`] is the solver's view: it deserialises only what a real rig records (the nominal rig,
//! target dimensions, the capture log and the sensor files) — ground truth is not in its types.

pub mod pcd;
pub mod shard;
pub mod strip;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{de::DeserializeOwned, Deserialize, Serialize};
use thiserror::Error;

use crate::geometry::PoseDeg;
pub use crate::rig::RigDescription;
use crate::rig::{SensorKind, TargetKind};
use crate::scenario::{CameraModel, LidarModel, Scenario};

pub const FORMAT_NAME: &str = "rigcal-dataset";
/// Version 2: `nominal` is a rig description (`crate::rig`) with a σ for every quantity and datasheets in
/// place of the simulator's models.
pub const FORMAT_VERSION: u32 = 2;
pub const MANIFEST_FILE: &str = "manifest.json";
pub const CAPTURE_LOG_FILE: &str = "capture_log.json";
pub const LABELS_FILE: &str = "labels.json";
pub const SCENE_FILE: &str = "scene.glb";
pub const FRAMES_DIR: &str = "frames";

#[derive(Debug, Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: field `{field}`: {message}")]
    Json {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error(transparent)]
    Pcd(#[from] pcd::PcdError),
    #[error(transparent)]
    Output(#[from] crate::outputs::OutputError),
}

/// The name of frame `index`'s directory.
pub fn frame_dir_name(index: usize) -> String {
    format!("{index:06}")
}

/// One sensor of the ground truth as the manifest records it: its true pose and simulated model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorRecord {
    pub name: String,
    pub kind: SensorKind,
    pub translation_m: [f64; 3],
    /// `[roll, pitch, yaw]`, degrees, `vehicle_from_sensor`.
    pub rotation_deg: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lidar: Option<LidarModel>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraModel>,
}

impl SensorRecord {
    pub fn pose(&self) -> PoseDeg {
        PoseDeg {
            translation_m: self.translation_m,
            rotation_deg: self.rotation_deg,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruthRig {
    pub sensors: Vec<SensorRecord>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    pub rigcal_version: String,
    /// `None` for real recordings.
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub ideal: bool,
    pub frame_count: usize,
    /// The scenario the dataset was generated from (absent for real recordings).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<Scenario>,
    /// What the solver is told: the operator's rig description.
    pub nominal: RigDescription,
    /// The true rig (absent for real recordings).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth: Option<GroundTruthRig>,
}

/// The operator's note of one target: what it is and roughly where (vehicle frame, ±0.5 m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureTarget {
    pub id: u32,
    pub kind: TargetKind,
    pub approx_position_m: [f64; 2],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aimed_at: Option<String>,
    /// For a V target carrying a chessboard: the board's id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chessboard_id: Option<u32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureFrame {
    pub frame: usize,
    pub targets: Vec<CaptureTarget>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureLog {
    /// Stated accuracy of `approx_position_m`, metres.
    pub position_tolerance_m: f64,
    pub frames: Vec<CaptureFrame>,
}

/// Ground truth of one target in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetLabel {
    pub id: u32,
    pub kind: TargetKind,
    pub vehicle_from_target: PoseDeg,
    /// Triangle: its three vertices (base corners, apex); V: the apex edge bottom and top and the two face
    /// ends at the bottom; chessboard: the inner corners, row-major.
    pub key_points_in_vehicle: Vec<[f64; 3]>,
    /// V corner: the apex edge at each lidar's mounting height, in that lidar's frame (eq. 16's p_c).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub v_apex_in_sensor: BTreeMap<String, [f64; 3]>,
    /// Per lidar: how many returns of one scan (the frame's first) hit this target.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub lidar_returns: BTreeMap<String, usize>,
    /// Chessboard: per camera, the ground-truth image of the board.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub cameras: BTreeMap<String, serde_json::Value>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameLabels {
    pub frame: usize,
    pub seed: u64,
    pub targets: Vec<TargetLabel>,
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let io = |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Serialises `value` as pretty JSON with a trailing newline.
pub fn to_json_bytes<T: Serialize>(value: &T) -> Vec<u8> {
    // Plain data with string keys: serialisation cannot fail.
    let mut v = serde_json::to_vec_pretty(value).unwrap_or_default();
    v.push(b'\n');
    v
}

/// Reads JSON into `T`, naming the file and the field path on error.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, DatasetError> {
    let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let de = &mut serde_json::Deserializer::from_slice(&bytes);
    serde_path_to_error::deserialize(de).map_err(|e| DatasetError::Json {
        path: path.to_path_buf(),
        field: e.path().to_string(),
        message: e.inner().to_string(),
    })
}

/// The solver's view of a dataset: only what a real rig records.
#[derive(Debug, Clone)]
pub struct RecordedDataset {
    pub dir: PathBuf,
    pub nominal: RigDescription,
    pub capture_log: CaptureLog,
    /// Complete frame directories, by frame index.
    pub frames: Vec<(usize, PathBuf)>,
    /// Whether the manifest carries a ground truth (the solver never reads it).
    pub has_ground_truth: bool,
}

/// The parts of the manifest the solver may read.
#[derive(Deserialize)]
struct RecordedManifest {
    format: String,
    format_version: u32,
    nominal: serde_json::Value,
    #[serde(default)]
    ground_truth: Option<serde::de::IgnoredAny>,
}

impl RecordedDataset {
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        let manifest_path = require_dataset(dir)?;
        let m: RecordedManifest = read_json(&manifest_path)?;
        if m.format != FORMAT_NAME {
            return Err(DatasetError::Json {
                path: manifest_path,
                field: "format".into(),
                message: format!("is {:?}, expected {FORMAT_NAME:?}", m.format),
            });
        }
        if m.format_version != FORMAT_VERSION {
            return Err(DatasetError::Json {
                path: manifest_path,
                field: "format_version".into(),
                message: format!(
                    "is {}, this rigcal reads version {FORMAT_VERSION}{}",
                    m.format_version,
                    if m.format_version == 1 {
                        " (version 2 states every nominal quantity with its σ and a datasheet per sensor: \
                         docs/dataset.md, docs/real-rig.md)"
                    } else {
                        ""
                    }
                ),
            });
        }
        let nominal = rig_description(&manifest_path, m.nominal)?;
        let capture_log: CaptureLog = read_json(&dir.join(CAPTURE_LOG_FILE))?;
        let frames = list_frames(dir)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            nominal,
            capture_log,
            frames,
            has_ground_truth: m.ground_truth.is_some(),
        })
    }

    /// The lidar scan of `sensor` in frame directory `frame_dir`.
    pub fn read_scan(
        &self,
        frame_dir: &Path,
        sensor: &str,
    ) -> Result<Vec<pcd::PcdPoint>, DatasetError> {
        Ok(pcd::read(&frame_dir.join(format!("{sensor}.pcd")))?)
    }

    /// The lidar scan of `sensor` in frame directory `frame_dir`, with the number of "no return" points (NaN
    /// or infinite coordinates) the reader left out, for a caller that reports them.
    pub fn read_scan_cloud(
        &self,
        frame_dir: &Path,
        sensor: &str,
    ) -> Result<pcd::PcdCloud, DatasetError> {
        Ok(pcd::read_cloud(&frame_dir.join(format!("{sensor}.pcd")))?)
    }
}

/// The manifest's `nominal` as a [`RigDescription`], checked: errors name the field (`nominal.sensors[0]…`).
pub fn rig_description(
    manifest_path: &Path,
    value: serde_json::Value,
) -> Result<RigDescription, DatasetError> {
    let rig: RigDescription =
        serde_path_to_error::deserialize(value).map_err(|e| DatasetError::Json {
            path: manifest_path.to_path_buf(),
            field: format!("nominal.{}", e.path()),
            message: e.inner().to_string(),
        })?;
    if let Some(p) = rig.problems().into_iter().next() {
        return Err(DatasetError::Json {
            path: manifest_path.to_path_buf(),
            field: format!("nominal.{}", p.field),
            message: p.message,
        });
    }
    Ok(rig)
}

/// Complete frame directories (six-digit names) of a dataset, sorted.
pub fn list_frames(dir: &Path) -> Result<Vec<(usize, PathBuf)>, DatasetError> {
    let frames_dir = dir.join(FRAMES_DIR);
    let rd = std::fs::read_dir(&frames_dir).map_err(|source| DatasetError::Io {
        path: frames_dir.clone(),
        source,
    })?;
    let mut out = Vec::new();
    for e in rd {
        let e = e.map_err(|source| DatasetError::Io {
            path: frames_dir.clone(),
            source,
        })?;
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        if name.len() == 6 && name.chars().all(|c| c.is_ascii_digit()) {
            if let Ok(i) = name.parse::<usize>() {
                out.push((i, e.path()));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Reads the full manifest (ground truth included) — for `verify`, not for the solver.
pub fn read_manifest(dir: &Path) -> Result<Manifest, DatasetError> {
    read_json(&require_dataset(dir)?)
}

/// `dir`'s manifest path, or an error saying what `dir` is instead: a shard to merge first, or no dataset.
pub fn require_dataset(dir: &Path) -> Result<PathBuf, DatasetError> {
    let manifest_path = dir.join(MANIFEST_FILE);
    if manifest_path.exists() {
        return Ok(manifest_path);
    }
    let message = if !dir.exists() {
        "does not exist".to_string()
    } else if dir.join(shard::SHARD_FILE).exists() {
        format!(
            "is one shard of a dataset (it has {}, no {MANIFEST_FILE}); merge the shards first with \
             `rigcal dataset merge`",
            shard::SHARD_FILE
        )
    } else {
        format!("is not a rigcal dataset (no {MANIFEST_FILE}; an interrupted generate leaves none)")
    };
    Err(DatasetError::Format {
        path: dir.to_path_buf(),
        message,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_errors_name_the_file_and_the_field_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("capture_log.json");
        std::fs::write(
            &p,
            r#"{"position_tolerance_m": 0.5, "frames": [{"frame": 0, "targets": [{"id": 1, "kind": "triangel", "approx_position_m": [1, 2]}]}]}"#,
        )
        .unwrap();
        let e = read_json::<CaptureLog>(&p).unwrap_err().to_string();
        assert!(
            e.contains("capture_log.json") && e.contains("frames[0].targets[0].kind"),
            "{e}"
        );
    }

    #[test]
    fn atomic_write_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        write_atomic(&p, b"{}").unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.json")]);
    }

    #[test]
    fn open_refuses_a_directory_without_manifest() {
        let dir = tempfile::tempdir().unwrap();
        let e = RecordedDataset::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("manifest.json"), "{e}");
    }
}
