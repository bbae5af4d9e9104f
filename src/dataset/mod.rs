//! Dataset format v1 (docs/dataset.md): what rigcal writes and what the solver reads.
//!
//! ```text
//! DIR/manifest.json            format, version, seed, the scenario, the nominal rig, the ground-truth rig
//! DIR/capture_log.json         per frame: which target stands where, roughly (the operator's notes)
//! DIR/frames/NNNNNN/<lidar>.pcd   one per lidar, PCD v0.7 (lidar frame)
//! DIR/frames/NNNNNN/camera.png    8-bit image as the camera delivers it (plus camera.exr: linear, depth, ids)
//! DIR/frames/NNNNNN/labels.json   ground truth of the frame
//! DIR/scene_static.glb           the static scene of every frame (ground, clutter), vehicle frame under a y-up root
//! DIR/frames/NNNNNN/targets.glb   the frame's targets, the same frames; with scene_static.glb its whole scene
//! ```
//!
//! A frame directory is written under a temporary name and renamed into place when complete; the manifest is
//! written last. A directory without `manifest.json`, or a `frames/.NNNNNN.partial*` directory, is incomplete.
//! [`RecordedDataset`] is the solver's view: it deserialises only what a real rig records (the nominal rig,
//! target dimensions, the capture log and the sensor files) — ground truth is not in its types.

pub mod bag;
pub mod pcd;
pub mod png;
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
use crate::validate::{Collector, Problem, Problems, MAX_FRAMES, MAX_TRANSLATION_M};

pub const FORMAT_NAME: &str = "rigcal-dataset";
/// Version 2: `nominal` is a rig description (`crate::rig`) with a σ for every quantity and datasheets in
/// place of the simulator's models.
pub const FORMAT_VERSION: u32 = 2;
pub const MANIFEST_FILE: &str = "manifest.json";
pub const CAPTURE_LOG_FILE: &str = "capture_log.json";
pub const LABELS_FILE: &str = "labels.json";
/// The static scene (ground and clutter), once per dataset: what every frame's scene holds besides its targets.
pub const STATIC_SCENE_FILE: &str = "scene_static.glb";
/// A frame's targets (chessboards included): [`STATIC_SCENE_FILE`] plus this is the frame's whole scene
/// (`bench/frame_scene.py` writes the two as one GLB).
pub const TARGETS_SCENE_FILE: &str = "targets.glb";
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
    /// Every problem the validation layer found in one file (`crate::validate`), one line each.
    #[error("{0}")]
    Invalid(Problems),
    #[error(transparent)]
    Pcd(#[from] pcd::PcdError),
    #[error(transparent)]
    Output(#[from] crate::outputs::OutputError),
    #[error(transparent)]
    Png(#[from] png::PngError),
}

/// The largest frame index a dataset holds: frame directories are six-digit numbers.
pub const MAX_FRAME_INDEX: usize = 999_999;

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
    /// A recording's span of this standing frame, in the recording's clock (ROS time: nanoseconds since the
    /// epoch, the messages' `header.stamp`), both ends included: `dataset import-bag` takes the lidar scans
    /// stamped inside it and the camera image nearest its middle. Both or neither; absent in a generated
    /// dataset (`dataset export-bag` writes the spans of the timeline it synthesises).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_stamp_ns: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_stamp_ns: Option<u64>,
}

impl CaptureFrame {
    /// `[start, stop]` when the frame logs its span.
    pub fn span_ns(&self) -> Option<[u64; 2]> {
        Some([self.start_stamp_ns?, self.stop_stamp_ns?])
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureLog {
    /// Stated accuracy of `approx_position_m`, metres.
    pub position_tolerance_m: f64,
    pub frames: Vec<CaptureFrame>,
}

impl Manifest {
    /// Every problem of the manifest (empty when it is valid): its format, `frame_count`, the `nominal` rig,
    /// the `ground_truth` (names, kinds, finite and bounded poses, the simulator's models; the same sensors
    /// as the nominal rig) and the recorded `scenario`, each field by its path.
    pub fn problems(&self) -> Vec<Problem> {
        let mut v = Collector::new();
        if self.format != FORMAT_NAME {
            v.fail(
                "format",
                format!("must be {FORMAT_NAME:?} (got {:?})", self.format),
            );
        }
        if self.format_version != FORMAT_VERSION {
            v.fail(
                "format_version",
                format!(
                    "must be {FORMAT_VERSION}, the version this rigcal reads (got {})",
                    self.format_version
                ),
            );
        }
        v.count("frame_count", self.frame_count as u64, 0, MAX_FRAMES as u64);
        v.extend("nominal", self.nominal.problems());
        if let Some(truth) = &self.ground_truth {
            truth.check(&mut v, &self.nominal);
        }
        if let Some(s) = &self.scenario {
            v.extend("scenario", s.problems());
        }
        v.into_problems()
    }
}

impl GroundTruthRig {
    /// Names in the character set and unique, each sensor's pose finite and bounded and its model the one its
    /// kind needs (the scenario's checks), and the same sensors, of the same kinds, as `nominal`.
    fn check(&self, v: &mut Collector, nominal: &RigDescription) {
        if self.sensors.is_empty() {
            v.fail("ground_truth.sensors", "must list at least one sensor");
        }
        v.unique_names(
            self.sensors.iter().map(|s| s.name.as_str()),
            |i| format!("ground_truth.sensors[{i}].name"),
            "sensor name",
        );
        for (i, s) in self.sensors.iter().enumerate() {
            let f = format!("ground_truth.sensors[{i}]");
            crate::scenario::check_sensor(
                v,
                &f,
                s.kind,
                &s.translation_m,
                &s.rotation_deg,
                s.lidar.as_ref(),
                s.camera.as_ref(),
            );
            if crate::validate::name_problem(&s.name).is_some() {
                continue;
            }
            match nominal.sensor(&s.name) {
                None => v.fail(
                    format!("{f}.name"),
                    format!("{:?} is no sensor of the nominal rig", s.name),
                ),
                Some(n) if n.kind != s.kind => v.fail(
                    format!("{f}.kind"),
                    format!(
                        "is {:?}, but the nominal rig has {:?} as a {}",
                        s.kind.as_str(),
                        s.name,
                        n.kind.as_str()
                    ),
                ),
                Some(_) => {}
            }
        }
        for n in &nominal.sensors {
            if !self.sensors.iter().any(|s| s.name == n.name) {
                v.fail(
                    "ground_truth.sensors",
                    format!("has no entry for the nominal rig's sensor {:?}", n.name),
                );
            }
        }
    }
}

impl CaptureLog {
    /// Every problem of the log against the rig it was recorded with: a positive, finite tolerance; frame
    /// numbers of six digits and each logged once; per target an id ≥ 1 unique in its frame (board ids
    /// included), a triangle or V, a finite and bounded position, `aimed_at` naming a sensor of `rig`, and a
    /// `chessboard_id` only on a V.
    pub fn problems(&self, rig: &RigDescription) -> Vec<Problem> {
        let mut v = Collector::new();
        v.range_above(
            "position_tolerance_m",
            self.position_tolerance_m,
            0.0,
            100.0,
        );
        if self.frames.len() > MAX_FRAMES {
            v.fail(
                "frames",
                format!(
                    "logs {} frames, more than MAX_FRAMES = {MAX_FRAMES}",
                    self.frames.len()
                ),
            );
        }
        let mut frames = BTreeMap::new();
        let mut spans = Vec::new();
        for (i, frame) in self.frames.iter().enumerate() {
            let f = format!("frames[{i}]");
            v.count(
                &format!("{f}.frame"),
                frame.frame as u64,
                0,
                MAX_FRAME_INDEX as u64,
            );
            if let Some(first) = frames.insert(frame.frame, i) {
                frames.insert(frame.frame, first);
                v.fail(
                    format!("{f}.frame"),
                    format!(
                        "logs frame {} a second time (first at frames[{first}])",
                        frame.frame
                    ),
                );
            }
            match (frame.start_stamp_ns, frame.stop_stamp_ns) {
                (Some(start), Some(stop)) => {
                    if start > stop {
                        v.fail(
                            format!("{f}.stop_stamp_ns"),
                            format!("must not be before start_stamp_ns ({stop} < {start})"),
                        );
                    } else if start > MAX_STAMP_NS || stop > MAX_STAMP_NS {
                        v.fail(
                            format!("{f}.stop_stamp_ns"),
                            format!(
                                "must lie in ROS 2 time, 0 … {MAX_STAMP_NS} ns (int32 seconds; got {stop})"
                            ),
                        );
                    } else {
                        spans.push((start, stop, i));
                    }
                }
                (Some(_), None) => v.fail(
                    format!("{f}.stop_stamp_ns"),
                    "is missing: a span needs both start_stamp_ns and stop_stamp_ns",
                ),
                (None, Some(_)) => v.fail(
                    format!("{f}.start_stamp_ns"),
                    "is missing: a span needs both start_stamp_ns and stop_stamp_ns",
                ),
                (None, None) => {}
            }
            let mut ids = BTreeMap::new();
            let mut id = |v: &mut Collector, field: String, id: u32| {
                if id == 0 {
                    v.fail(field, "must be ≥ 1 (0 means background)");
                } else if let Some(other) = ids.insert(id, field.clone()) {
                    v.fail(
                        field,
                        format!("duplicates id {id} of this frame (first at {other})"),
                    );
                }
            };
            for (j, t) in frame.targets.iter().enumerate() {
                let tf = format!("{f}.targets[{j}]");
                id(&mut v, format!("{tf}.id"), t.id);
                if t.kind == TargetKind::Chessboard {
                    v.fail(
                        format!("{tf}.kind"),
                        "must be \"triangle\" or \"v_corner\" (a board is logged as its V's `chessboard_id`)",
                    );
                }
                v.bounded(
                    &format!("{tf}.approx_position_m"),
                    &t.approx_position_m,
                    MAX_TRANSLATION_M,
                );
                if let Some(aim) = &t.aimed_at {
                    let field = format!("{tf}.aimed_at");
                    if let Some(m) = crate::validate::name_problem(aim) {
                        v.fail(field, m);
                    } else if rig.sensor(aim).is_none() {
                        v.fail(
                            field,
                            format!(
                                "names no sensor of the nominal rig ({aim:?}; sensors: {})",
                                rig.sensors
                                    .iter()
                                    .map(|s| s.name.as_str())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        );
                    }
                }
                if let Some(board) = t.chessboard_id {
                    if t.kind != TargetKind::VCorner {
                        v.fail(
                            format!("{tf}.chessboard_id"),
                            "can only be logged on a v_corner (the V that carries the board)",
                        );
                    }
                    id(&mut v, format!("{tf}.chessboard_id"), board);
                }
            }
        }
        // Spans are standing frames: one scan belongs to one frame at most.
        spans.sort_unstable();
        for w in spans.windows(2) {
            let ((_, stop, a), (start, _, b)) = (w[0], w[1]);
            if start <= stop {
                v.fail(
                    format!("frames[{b}].start_stamp_ns"),
                    format!(
                        "overlaps the span of frames[{a}] (starts at {start}, which is not after its \
                         stop_stamp_ns {stop}): a scan belongs to one standing frame"
                    ),
                );
            }
        }
        let with_span = self.frames.iter().filter(|f| f.span_ns().is_some()).count();
        if with_span != 0 && with_span != self.frames.len() {
            if let Some(i) = self
                .frames
                .iter()
                .position(|f| f.start_stamp_ns.is_none() && f.stop_stamp_ns.is_none())
            {
                v.fail(
                    format!("frames[{i}]"),
                    "has no span (start_stamp_ns, stop_stamp_ns) while other frames have one: a recording's \
                     log gives every frame its span",
                );
            }
        }
        v.into_problems()
    }
}

/// The latest stamp a ROS 2 `builtin_interfaces/Time` holds (`int32` seconds), nanoseconds.
pub const MAX_STAMP_NS: u64 = i32::MAX as u64 * 1_000_000_000 + 999_999_999;

/// Reads and checks `capture_log.json` against the nominal rig (`CaptureLog::problems`).
pub fn read_capture_log(path: &Path, rig: &RigDescription) -> Result<CaptureLog, DatasetError> {
    let log: CaptureLog = read_json(path)?;
    let mut v = Collector::new();
    v.extend("", log.problems(rig));
    v.finish(path.display().to_string())
        .map_err(DatasetError::Invalid)?;
    Ok(log)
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
        let capture_log = read_capture_log(&dir.join(CAPTURE_LOG_FILE), &nominal)?;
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

/// The manifest's `nominal` as a [`RigDescription`], checked: every problem named by its field
/// (`nominal.sensors[0]…`).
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
    rig.validate(&manifest_path.display().to_string(), "nominal")
        .map_err(DatasetError::Invalid)?;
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

/// Reads the full manifest (ground truth included) — for `verify`, not for the solver — and checks all of it
/// ([`Manifest::problems`]).
pub fn read_manifest(dir: &Path) -> Result<Manifest, DatasetError> {
    read_manifest_file(&require_dataset(dir)?)
}

/// `dir`'s manifest path, or an error saying what `dir` is instead: a shard to merge first, or no dataset.
fn require_dataset(dir: &Path) -> Result<PathBuf, DatasetError> {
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

/// [`read_manifest`] of the manifest file `path`.
pub fn read_manifest_file(path: &Path) -> Result<Manifest, DatasetError> {
    let manifest: Manifest = read_json(path)?;
    let mut v = Collector::new();
    v.extend("", manifest.problems());
    v.finish(path.display().to_string())
        .map_err(DatasetError::Invalid)?;
    Ok(manifest)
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
