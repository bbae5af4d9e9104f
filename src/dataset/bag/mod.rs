//! ROS 2 bags (rosbag2 in MCAP) in and out of rigcal datasets (docs/dataset.md, "ROS 2 bags").
//!
//! * [`import::import_bag`] — `rigcal dataset import-bag`: a recording's lidar clouds and camera images, cut
//!   into standing frames by the capture log's spans, become a dataset without ground truth (as
//!   `dataset strip-truth` writes one), ready for `solve`, `verify` and `export`.
//! * [`export::export_bag`] — `rigcal dataset export-bag`: any dataset as a bag that `ros2 bag play`,
//!   Foxglove and RViz open: `PointCloud2` per lidar, `Image` + `CameraInfo` per camera, `/tf_static`, the
//!   labels as `MarkerArray`, on a synthesised timeline whose spans it writes into a capture log.
//!
//! MCAP is read and written by the `mcap` crate (Foxglove's); the CDR payloads by `cdr-encoding` ([`msgs`]).

pub mod cloud;
pub mod export;
pub mod import;
pub mod msgs;

use std::path::PathBuf;

use thiserror::Error;

use super::DatasetError;
use crate::outputs::OutputError;

/// The topics rigcal writes, and looks for first when no `--topic` names one.
pub fn lidar_topic(sensor: &str) -> String {
    format!("/{sensor}/points")
}
pub fn image_topic(sensor: &str) -> String {
    format!("/{sensor}/image_raw")
}
pub fn camera_info_topic(sensor: &str) -> String {
    format!("/{sensor}/camera_info")
}
pub const TF_STATIC_TOPIC: &str = "/tf_static";
pub const LABELS_TOPIC: &str = "/rigcal/labels";
/// Appended to every child frame id of the calibrated tree in `/tf_static`.
pub const CALIBRATED_SUFFIX: &str = "_calibrated";
/// The MCAP header profile of a rosbag2.
pub const PROFILE: &str = "ros2";

#[derive(Debug, Error)]
pub enum BagError {
    /// The bag as a whole: not MCAP, truncated, no such file.
    #[error("{bag}: {message}")]
    Bag { bag: PathBuf, message: String },
    /// One topic of the bag (missing, of the wrong type or encoding, a message that does not decode, stamps).
    #[error("{bag}: topic {topic}: {message}")]
    Topic {
        bag: PathBuf,
        topic: String,
        message: String,
    },
    /// An input file other than the bag (the nominal rig, the capture log) by its field.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Export(#[from] crate::export::ExportError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> BagError + '_ {
    move |source| BagError::Io {
        path: path.to_path_buf(),
        source,
    }
}
