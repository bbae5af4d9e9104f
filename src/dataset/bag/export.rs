//! `rigcal dataset export-bag DIR --out BAG.mcap [--calibration FILE]`: a dataset as a rosbag2 (MCAP).
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/<lidar>/points` | `sensor_msgs/msg/PointCloud2` | one message per scan, frame `<lidar>_link`, fields [`cloud::FIELDS`] |
//! | `/<camera>/image_raw` | `sensor_msgs/msg/Image` | the frame's PNG, `mono8` or `rgb8` (`rgba8` for RGBA), frame `<camera>_optical_frame` |
//! | `/<camera>/camera_info` | `sensor_msgs/msg/CameraInfo` | with each image: the nominal intrinsics, `plumb_bob` |
//! | `/tf_static` | `tf2_msgs/msg/TFMessage` | the ground truth (the nominal rig when the dataset has none) and, with `--calibration`, the calibrated tree, every child frame id suffixed `_calibrated` |
//! | `/rigcal/labels` | `visualization_msgs/msg/MarkerArray` | per frame, when it has `labels.json`: target outlines, the V apex, board corners, in `base_link` |
//!
//! **Timeline.** Frame k's scans are 80 ms apart (the LUX's 12.5 Hz), its span runs from its first scan to its
//! last, its image and labels are stamped at the span's middle, and 2 s separate one span from the next; the
//! first span starts at [`T0_NS`]. The spans are written into the capture log beside the bag
//! (`BAG.capture_log.json`), so `import-bag` of the bag with that log gives the dataset back.
//!
//! The bag and its capture log are written through temporary files renamed into place: a failed export leaves
//! neither.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use image::DynamicImage;

use super::msgs::{self, Header, MsgType, Time};
use super::{cloud, io, BagError, CALIBRATED_SUFFIX, LABELS_TOPIC, PROFILE, TF_STATIC_TOPIC};
use crate::dataset::{
    self, pcd, read_capture_log, read_manifest, to_json_bytes, CaptureLog, FrameLabels,
    CAPTURE_LOG_FILE, LABELS_FILE,
};
use crate::export::{quaternion, CameraIntrinsics, ExportRig, ExportSensor, BASE_FRAME};
use crate::outputs;
use crate::rig::{RigDescription, SensorKind, TargetKind};

/// The first span's start: 2023-11-14T22:13:20Z, a plausible recording date (stamps of 0 read as "unset").
pub const T0_NS: u64 = 1_700_000_000_000_000_000;
/// Between two scans of a frame: 80 ms (12.5 Hz).
pub const SCAN_PERIOD_NS: u64 = 80_000_000;
/// Between one span's stop and the next one's start.
pub const GAP_NS: u64 = 2_000_000_000;

/// What [`export_bag`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportBagSummary {
    pub bag: PathBuf,
    pub capture_log: PathBuf,
    pub frames: usize,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Whether `/tf_static` carries the ground truth (else the nominal rig).
    pub truth: bool,
    pub calibrated: bool,
}

/// `BAG.capture_log.json` beside `BAG.mcap` (any extension is replaced).
fn capture_log_path(bag: &Path) -> PathBuf {
    let stem = bag
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "bag".into());
    bag.with_file_name(format!("{stem}.capture_log.json"))
}

/// A file written under a temporary name beside its destination, removed unless committed.
struct TempFile {
    tmp: PathBuf,
    dest: PathBuf,
    done: bool,
}

impl TempFile {
    fn new(dest: &Path) -> Self {
        let dir = dest.parent().filter(|p| !p.as_os_str().is_empty());
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let tmp = dir
            .unwrap_or(Path::new("."))
            .join(format!(".{name}.rigcal-new-{}", std::process::id()));
        Self {
            tmp,
            dest: dest.to_path_buf(),
            done: false,
        }
    }

    fn commit(mut self) -> Result<(), BagError> {
        std::fs::rename(&self.tmp, &self.dest).map_err(io(&self.dest))?;
        self.done = true;
        Ok(())
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// rosbag2's QoS profile of a channel, as `ros2 bag record` stores it (`offered_qos_profiles`): reliable, and
/// for `/tf_static` transient-local so that `ros2 bag play` latches it as tf2 expects.
fn qos(latched: bool) -> String {
    let forever = "\n    sec: 2147483647\n    nsec: 4294967295";
    format!(
        "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {}\n  deadline:{forever}\n  lifespan:{forever}\n  \
         liveliness: 1\n  liveliness_lease_duration:{forever}\n  avoid_ros_namespace_conventions: false",
        if latched { 1 } else { 2 }
    )
}

struct Channels<W: std::io::Write + std::io::Seek> {
    writer: mcap::Writer<W>,
    ids: BTreeMap<String, u16>,
    schemas: BTreeMap<&'static str, u16>,
    sequence: u32,
    counts: BTreeMap<String, u64>,
    path: PathBuf,
}

impl<W: std::io::Write + std::io::Seek> Channels<W> {
    fn err(&self, e: mcap::McapError) -> BagError {
        BagError::Bag {
            bag: self.path.clone(),
            message: format!("writing MCAP: {e}"),
        }
    }

    fn channel(&mut self, topic: &str, t: MsgType) -> Result<u16, BagError> {
        if let Some(id) = self.ids.get(topic) {
            return Ok(*id);
        }
        let schema = match self.schemas.get(t.name) {
            Some(s) => *s,
            None => {
                let s = self
                    .writer
                    .add_schema(t.name, msgs::SCHEMA_ENCODING, t.definition.as_bytes())
                    .map_err(|e| self.err(e))?;
                self.schemas.insert(t.name, s);
                s
            }
        };
        let metadata = BTreeMap::from([(
            "offered_qos_profiles".to_string(),
            qos(topic == TF_STATIC_TOPIC),
        )]);
        let id = self
            .writer
            .add_channel(schema, topic, msgs::MESSAGE_ENCODING, &metadata)
            .map_err(|e| self.err(e))?;
        self.ids.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(
        &mut self,
        topic: &str,
        t: MsgType,
        stamp_ns: u64,
        payload: &[u8],
    ) -> Result<(), BagError> {
        let channel_id = self.channel(topic, t)?;
        self.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        self.writer
            .write_to_known_channel(&header, payload)
            .map_err(|e| self.err(e))?;
        *self.counts.entry(topic.to_string()).or_default() += 1;
        Ok(())
    }
}

/// The nominal camera intrinsics of `rig` (what a `CameraInfo` of the recording would carry).
fn nominal_intrinsics(rig: &RigDescription, name: &str) -> Option<CameraIntrinsics> {
    let c = rig.sensor(name)?.camera.as_ref()?;
    Some(CameraIntrinsics {
        width_px: c.width_px,
        height_px: c.height_px,
        pinhole: crate::pinhole::Intrinsics::from_datasheet(c),
    })
}

/// `sensor_msgs/CameraInfo` of intrinsics `k` in `frame_id`.
pub fn camera_info(k: &CameraIntrinsics, frame_id: &str, stamp: Time) -> msgs::CameraInfo {
    let mut r = [0.0; 9];
    r[0] = 1.0;
    r[4] = 1.0;
    r[8] = 1.0;
    msgs::CameraInfo {
        header: Header {
            stamp,
            frame_id: frame_id.into(),
        },
        height: k.height_px,
        width: k.width_px,
        distortion_model: "plumb_bob".into(),
        d: k.pinhole.distortion.to_vec(),
        k: k.camera_matrix(),
        r,
        p: k.projection_matrix(),
        binning_x: 0,
        binning_y: 0,
        roi: msgs::RegionOfInterest::default(),
    }
}

/// One `TransformStamped` per edge of `tree`, each child (and each parent other than `base_link`) suffixed
/// with `suffix`.
fn transforms(
    tree: &[crate::export::FrameTransform],
    suffix: &str,
    stamp: Time,
) -> Vec<msgs::TransformStamped> {
    tree.iter()
        .map(|t| {
            let q = quaternion(&t.parent_from_child.rotation);
            let p = t.parent_from_child.translation;
            let parent = if t.parent == BASE_FRAME {
                t.parent.clone()
            } else {
                format!("{}{suffix}", t.parent)
            };
            msgs::TransformStamped {
                header: Header {
                    stamp,
                    frame_id: parent,
                },
                child_frame_id: format!("{}{suffix}", t.child),
                transform: msgs::Transform {
                    translation: msgs::Vector3 {
                        x: p.x,
                        y: p.y,
                        z: p.z,
                    },
                    rotation: msgs::Quaternion {
                        x: q.x,
                        y: q.y,
                        z: q.z,
                        w: q.w,
                    },
                },
            }
        })
        .collect()
}

/// A camera PNG as `sensor_msgs/Image`: grey as `mono8`, RGB as `rgb8`, RGBA as `rgba8` (grey + alpha drops
/// the alpha: `mono8`).
fn image_message(img: &DynamicImage, frame_id: &str, stamp: Time) -> msgs::Image {
    let (encoding, channels, data) = match img {
        DynamicImage::ImageRgb8(i) => ("rgb8", 3, i.as_raw().clone()),
        DynamicImage::ImageRgba8(i) => ("rgba8", 4, i.as_raw().clone()),
        DynamicImage::ImageLuma8(i) => ("mono8", 1, i.as_raw().clone()),
        other => ("mono8", 1, other.to_luma8().into_raw()),
    };
    msgs::Image {
        header: Header {
            stamp,
            frame_id: frame_id.into(),
        },
        height: img.height(),
        width: img.width(),
        encoding: encoding.into(),
        is_bigendian: 0,
        step: img.width() * channels,
        data,
    }
}

fn color(r: f32, g: f32, b: f32) -> msgs::ColorRgba {
    msgs::ColorRgba { r, g, b, a: 1.0 }
}

fn marker(
    header: &Header,
    ns: &str,
    id: i32,
    kind: i32,
    points: &[[f64; 3]],
    c: msgs::ColorRgba,
    scale: f64,
) -> msgs::Marker {
    msgs::Marker {
        header: header.clone(),
        ns: ns.into(),
        id,
        r#type: kind,
        action: msgs::marker::ADD,
        pose: msgs::Pose::default(),
        scale: msgs::Vector3 {
            x: scale,
            y: scale,
            z: scale,
        },
        color: c,
        lifetime: msgs::Duration::default(),
        frame_locked: false,
        points: points
            .iter()
            .map(|p| msgs::Vector3 {
                x: p[0],
                y: p[1],
                z: p[2],
            })
            .collect(),
        colors: vec![],
        texture_resource: String::new(),
        texture: msgs::CompressedImage {
            header: Header::default(),
            format: String::new(),
            data: vec![],
        },
        uv_coordinates: vec![],
        text: String::new(),
        mesh_resource: String::new(),
        mesh_file: msgs::MeshFile::default(),
        mesh_use_embedded_materials: false,
    }
}

/// The frame's labels as markers in `base_link`: a `DELETEALL` (the previous frame's go), then per target its
/// outline (triangle: closed line strip through its corners; V: the apex edge and both faces' bottom edges as
/// a line list), the V's apex edge ends (`v_apex`, spheres) and a board's inner corners (`board_corners`,
/// spheres).
fn label_markers(labels: &FrameLabels, stamp: Time) -> msgs::MarkerArray {
    let header = Header {
        stamp,
        frame_id: BASE_FRAME.into(),
    };
    let mut clear = marker(&header, "", 0, 0, &[], color(0.0, 0.0, 0.0), 1.0);
    clear.action = msgs::marker::DELETEALL;
    let mut markers = vec![clear];
    for t in &labels.targets {
        let k = &t.key_points_in_vehicle;
        let id = t.id as i32;
        match t.kind {
            TargetKind::Triangle if k.len() >= 3 => {
                let outline = [k[0], k[1], k[2], k[0]];
                markers.push(marker(
                    &header,
                    "target_outline",
                    id,
                    msgs::marker::LINE_STRIP,
                    &outline,
                    color(1.0, 0.5, 0.0),
                    0.02,
                ));
            }
            TargetKind::VCorner if k.len() >= 4 => {
                let lines = [k[0], k[1], k[0], k[2], k[0], k[3]];
                markers.push(marker(
                    &header,
                    "target_outline",
                    id,
                    msgs::marker::LINE_LIST,
                    &lines,
                    color(0.0, 0.6, 1.0),
                    0.02,
                ));
                markers.push(marker(
                    &header,
                    "v_apex",
                    id,
                    msgs::marker::SPHERE_LIST,
                    &k[..2],
                    color(1.0, 0.0, 0.0),
                    0.05,
                ));
            }
            TargetKind::Chessboard if !k.is_empty() => {
                markers.push(marker(
                    &header,
                    "board_corners",
                    id,
                    msgs::marker::SPHERE_LIST,
                    k,
                    color(0.0, 1.0, 0.2),
                    0.015,
                ));
            }
            _ => {}
        }
    }
    msgs::MarkerArray { markers }
}

/// The rig `/tf_static` carries: the ground truth's poses, or the nominal ones when the dataset has none.
fn rig_tree(
    nominal: &RigDescription,
    truth: Option<&dataset::GroundTruthRig>,
) -> Vec<crate::export::FrameTransform> {
    let sensors = nominal
        .sensors
        .iter()
        .map(|n| {
            let pose = truth
                .and_then(|t| t.sensors.iter().find(|s| s.name == n.name))
                .map_or(n.vehicle_from_sensor(), |s| s.pose().to_transform());
            ExportSensor {
                name: n.name.clone(),
                kind: n.kind,
                vehicle_from_sensor: pose,
                intrinsics: nominal_intrinsics(nominal, &n.name),
                calibrated: true,
                from_nominal: Vec::new(),
            }
        })
        .collect();
    ExportRig { sensors }.transforms()
}

/// A lidar's name and its points, one list per scan index.
type LidarScans<'a> = (&'a str, Vec<Vec<pcd::PcdPoint>>);

/// Each lidar's scans of the frame in `fdir`, by scan index.
fn frame_scans<'a>(
    nominal: &'a RigDescription,
    fdir: &Path,
) -> Result<Vec<LidarScans<'a>>, BagError> {
    let mut scans: Vec<(&str, Vec<Vec<pcd::PcdPoint>>)> = Vec::new();
    for s in nominal
        .sensors
        .iter()
        .filter(|s| s.kind == SensorKind::Lidar)
    {
        let path = fdir.join(format!("{}.pcd", s.name));
        if !path.exists() {
            continue;
        }
        let points = pcd::read(&path).map_err(dataset::DatasetError::from)?;
        let n = points
            .iter()
            .map(|p| usize::from(p.scan) + 1)
            .max()
            .unwrap_or(1);
        let mut by_scan = vec![Vec::new(); n];
        for p in points {
            by_scan[usize::from(p.scan)].push(p);
        }
        scans.push((s.name.as_str(), by_scan));
    }
    Ok(scans)
}

/// What is stamped at the middle of a frame's span: each camera's image and CameraInfo, and the labels.
fn write_frame_middle(
    ch: &mut Channels<impl std::io::Write + std::io::Seek>,
    nominal: &RigDescription,
    fdir: &Path,
    middle: u64,
) -> Result<(), BagError> {
    let mid = Time::from_ns(middle);
    for s in nominal
        .sensors
        .iter()
        .filter(|s| s.kind == SensorKind::Camera)
    {
        let (Some(model), Some(k)) = (s.camera.as_ref(), nominal_intrinsics(nominal, &s.name))
        else {
            continue;
        };
        let path = fdir.join(format!("{}.png", s.name));
        if !path.exists() {
            continue;
        }
        let img = dataset::png::read_camera_image(&path, &s.name, model)
            .map_err(dataset::DatasetError::from)?;
        let optical = format!("{}_optical_frame", s.name);
        let image = image_message(&img, &optical, mid);
        ch.write(
            &super::image_topic(&s.name),
            msgs::IMAGE,
            middle,
            &msgs::encode(&image),
        )?;
        let info = camera_info(&k, &optical, mid);
        ch.write(
            &super::camera_info_topic(&s.name),
            msgs::CAMERA_INFO,
            middle,
            &msgs::encode(&info),
        )?;
    }
    let labels_path = fdir.join(LABELS_FILE);
    if labels_path.exists() {
        let labels: FrameLabels = dataset::read_json(&labels_path)?;
        let m = label_markers(&labels, mid);
        ch.write(LABELS_TOPIC, msgs::MARKER_ARRAY, middle, &msgs::encode(&m))?;
    }
    Ok(())
}

/// Writes dataset `dir` as the rosbag2 MCAP `out` and its capture log (with spans) beside it
/// ([`capture_log_path`]); `calibration` adds the calibrated tree to `/tf_static`.
pub fn export_bag(
    dir: &Path,
    out: &Path,
    calibration: Option<&Path>,
) -> Result<ExportBagSummary, BagError> {
    let manifest = read_manifest(dir)?;
    let nominal = manifest.nominal.clone();
    let log = read_capture_log(&dir.join(CAPTURE_LOG_FILE), &nominal)?;
    let calibrated = match calibration {
        Some(c) => Some(ExportRig::load(c, dir, false)?),
        None => None,
    };
    let log_out = capture_log_path(out);
    let mut inputs = outputs::dataset_inputs(dir);
    if let Some(c) = calibration {
        inputs.push(outputs::Input::at(c, "calibration"));
    }
    outputs::check_file_output(out, &inputs)?;
    outputs::check_file_output(&log_out, &inputs)?;
    if outputs::resolve(out)? == outputs::resolve(&log_out)? {
        return Err(BagError::Bag {
            bag: out.to_path_buf(),
            message: "the bag and its capture log would be the same file; give the bag an extension (.mcap)"
                .into(),
        });
    }
    let frames = dataset::list_frames(dir)?;
    let bag_tmp = TempFile::new(out);
    let log_tmp = TempFile::new(&log_out);
    let file = std::fs::File::create(&bag_tmp.tmp).map_err(io(&bag_tmp.tmp))?;
    let writer = mcap::WriteOptions::new()
        .profile(PROFILE)
        .library(format!("rigcal {}", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(file))
        .map_err(|e| BagError::Bag {
            bag: out.to_path_buf(),
            message: format!("writing MCAP: {e}"),
        })?;
    let mut ch = Channels {
        writer,
        ids: BTreeMap::new(),
        schemas: BTreeMap::new(),
        sequence: 0,
        counts: BTreeMap::new(),
        path: out.to_path_buf(),
    };

    // The static tree first, stamped at the start.
    let t0 = Time::from_ns(T0_NS);
    let mut tf = transforms(&rig_tree(&nominal, manifest.ground_truth.as_ref()), "", t0);
    if let Some(rig) = &calibrated {
        tf.extend(transforms(&rig.transforms(), CALIBRATED_SUFFIX, t0));
    }
    ch.write(
        TF_STATIC_TOPIC,
        msgs::TF_MESSAGE,
        T0_NS,
        &msgs::encode(&msgs::TfMessage { transforms: tf }),
    )?;

    let mut out_log = CaptureLog {
        position_tolerance_m: log.position_tolerance_m,
        frames: Vec::new(),
    };
    let mut start = T0_NS;
    for (index, fdir) in &frames {
        let Some(entry) = log.frames.iter().find(|f| f.frame == *index) else {
            continue;
        };
        let scans = frame_scans(&nominal, fdir)?;
        let n = scans.iter().map(|(_, s)| s.len()).max().unwrap_or(1) as u64;
        let stop = start + (n - 1) * SCAN_PERIOD_NS;
        let middle = start + (stop - start) / 2;
        for k in 0..n {
            let stamp_ns = start + k * SCAN_PERIOD_NS;
            for (name, by_scan) in &scans {
                let Some(points) = by_scan.get(k as usize) else {
                    continue;
                };
                let msg = cloud::encode(points, &format!("{name}_link"), Time::from_ns(stamp_ns));
                ch.write(
                    &super::lidar_topic(name),
                    msgs::POINT_CLOUD2,
                    stamp_ns,
                    &msgs::encode(&msg),
                )?;
            }
            if stamp_ns <= middle && middle < stamp_ns + SCAN_PERIOD_NS {
                write_frame_middle(&mut ch, &nominal, fdir, middle)?;
            }
        }
        let mut e = entry.clone();
        e.start_stamp_ns = Some(start);
        e.stop_stamp_ns = Some(stop);
        out_log.frames.push(e);
        start = stop + GAP_NS;
    }
    ch.writer.finish().map_err(|e| BagError::Bag {
        bag: out.to_path_buf(),
        message: format!("writing MCAP: {e}"),
    })?;
    let counts = std::mem::take(&mut ch.counts);
    let mut inner = ch.writer.into_inner();
    std::io::Write::flush(&mut inner).map_err(io(&bag_tmp.tmp))?;
    drop(inner);
    std::fs::write(&log_tmp.tmp, to_json_bytes(&out_log)).map_err(io(&log_tmp.tmp))?;
    bag_tmp.commit()?;
    log_tmp.commit()?;
    Ok(ExportBagSummary {
        bag: out.to_path_buf(),
        capture_log: log_out,
        frames: out_log.frames.len(),
        messages: counts,
        truth: manifest.ground_truth.is_some(),
        calibrated: calibrated.is_some(),
    })
}
