//! `rigcal dataset import-bag BAG --capture-log FILE --nominal FILE --out DIR`: a rosbag2 recording as a
//! rigcal dataset (docs/dataset.md, "ROS 2 bags").
//!
//! * **Bag.** One `.mcap` file, or a rosbag2 directory (its `metadata.yaml` beside one or more `.mcap` files,
//!   read in name order). Chunks may be uncompressed or zstd-compressed.
//! * **Topics.** Per sensor of the nominal rig: the `--topic SENSOR=TOPIC` given, else the topic of the right
//!   type named `/<sensor>/…` (rigcal's own `/<sensor>/points`, `/<sensor>/image_raw` first), else the only one
//!   of that type when the rig has one sensor of that kind. Lidars: `sensor_msgs/msg/PointCloud2`; cameras:
//!   `sensor_msgs/msg/Image` or `CompressedImage` (PNG), with the `CameraInfo` beside the image topic
//!   (`…/camera_info`).
//! * **Frames.** The capture log gives each standing frame its span (`start_stamp_ns`, `stop_stamp_ns`, by the
//!   messages' `header.stamp`). Every cloud of a lidar stamped inside the span is one of the frame's scans
//!   (`scan` 0, 1, … in stamp order); the camera image nearest the span's middle, inside it, is the frame's.
//! * **Nominal rig.** The `--nominal` file (a rig description, or a dataset manifest whose `nominal` is taken)
//!   gives every σ, datasheet and the targets. With `--nominal-from-bag` the poses come from `/tf_static`
//!   (`base_link` → `<sensor>_link`, or a camera's `<camera>_optical_frame`) and each camera's image size,
//!   focal length (via the file's horizontal pixel pitch), principal point and `plumb_bob` distortion from
//!   its first `CameraInfo`.
//!
//! Every bad input is an error naming the bag and topic (or the file and field) and nothing is written: a
//! missing topic, a topic of another type, an encoding other than CDR, a message that does not decode, stamps
//! that go back in time, a frame with no scan or no image in its span, a truncated or corrupt file.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat, DVec3};
use image::codecs::png::PngDecoder;
use image::{ColorType, ImageDecoder};

use super::msgs::{self, Header};
use super::{cloud, io, BagError, TF_STATIC_TOPIC};
use crate::dataset::{
    self, frame_dir_name, pcd, read_capture_log, rig_description, to_json_bytes, write_atomic,
    CaptureLog, Manifest, RigDescription, CAPTURE_LOG_FILE, FORMAT_NAME, FORMAT_VERSION,
    FRAMES_DIR, MANIFEST_FILE,
};
use crate::export::{body_from_optical, BASE_FRAME};
use crate::geometry::RigidTransform;
use crate::outputs;
use crate::rig::{SensorKind, IMAGE_SIZE_PX};

/// What to import.
#[derive(Debug, Clone, Default)]
pub struct ImportOptions {
    pub bag: PathBuf,
    pub capture_log: PathBuf,
    pub nominal: PathBuf,
    pub out: PathBuf,
    /// `(sensor, topic)` pairs given with `--topic`.
    pub topics: Vec<(String, String)>,
    /// Poses from `/tf_static`, camera intrinsics from `CameraInfo`.
    pub nominal_from_bag: bool,
    pub overwrite: bool,
}

/// What [`import_bag`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportSummary {
    pub out: PathBuf,
    pub frames: usize,
    /// Per sensor: the topic read and how many messages were kept (scans, or images).
    pub topics: Vec<(String, String, usize)>,
    /// Per lidar topic whose clouds lacked fields: what was derived or defaulted.
    pub notes: Vec<String>,
    /// Points with a NaN/infinite coordinate left out (no return).
    pub no_return: usize,
}

/// One message of the bag as read.
struct Raw {
    stamp_ns: u64,
    data: Vec<u8>,
}

struct Topic {
    schema: String,
    encoding: String,
    messages: Vec<Raw>,
}

/// The `.mcap` files of `bag`: itself, or those of a rosbag2 directory in name order.
fn mcap_files(bag: &Path) -> Result<Vec<PathBuf>, BagError> {
    let fail = |message: String| BagError::Bag {
        bag: bag.to_path_buf(),
        message,
    };
    if !bag.exists() {
        return Err(fail("does not exist".into()));
    }
    if !bag.is_dir() {
        return Ok(vec![bag.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(bag)
        .map_err(io(bag))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap") && p.is_file())
        .collect();
    if files.is_empty() {
        return Err(fail(
            "is a directory without a .mcap file (a rosbag2 directory holds metadata.yaml and its .mcap \
             files; rigcal reads the MCAP storage only, not .db3)"
                .into(),
        ));
    }
    // rosbag2 names its splits `<name>_0.mcap`, `<name>_1.mcap`, …: by length, then name, puts _10 after _9.
    files.sort_by_key(|p| {
        let n = p.file_name().map(|n| n.len()).unwrap_or(0);
        (n, p.clone())
    });
    Ok(files)
}

/// Every message of `bag`, by topic, in file order, with its header stamp.
fn read_bag(bag: &Path) -> Result<BTreeMap<String, Topic>, BagError> {
    let mut topics: BTreeMap<String, Topic> = BTreeMap::new();
    for file in mcap_files(bag)? {
        let bytes = std::fs::read(&file).map_err(io(&file))?;
        let stream = mcap::MessageStream::new(&bytes).map_err(|e| BagError::Bag {
            bag: file.clone(),
            message: format!("is not an MCAP file: {e}"),
        })?;
        for m in stream {
            let m = m.map_err(|e| BagError::Bag {
                bag: file.clone(),
                message: format!(
                    "is not a complete MCAP file (truncated or corrupt: {e}); a recording cut off by a crash \
                     can be repaired with `mcap recover`"
                ),
            })?;
            let c = &m.channel;
            let schema = c
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default();
            let t = topics.entry(c.topic.clone()).or_insert_with(|| Topic {
                schema: schema.clone(),
                encoding: c.message_encoding.clone(),
                messages: Vec::new(),
            });
            if t.schema != schema {
                return Err(BagError::Topic {
                    bag: bag.to_path_buf(),
                    topic: c.topic.clone(),
                    message: format!("carries two message types, {} and {schema}", t.schema),
                });
            }
            t.messages.push(Raw {
                stamp_ns: 0,
                data: m.data.into_owned(),
            });
        }
    }
    Ok(topics)
}

/// Reads the `--nominal` file: a rig description, or a manifest whose `nominal` it takes.
fn read_nominal(path: &Path) -> Result<RigDescription, BagError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let value: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| BagError::Input {
        path: path.to_path_buf(),
        message: format!("is not JSON: {e}"),
    })?;
    let value = match value {
        serde_json::Value::Object(mut o) if o.contains_key("nominal") => {
            o.remove("nominal").unwrap_or_default()
        }
        v => v,
    };
    Ok(rig_description(path, value)?)
}

struct Ctx<'a> {
    bag: &'a Path,
}

impl Ctx<'_> {
    fn topic(&self, topic: &str, message: String) -> BagError {
        BagError::Topic {
            bag: self.bag.to_path_buf(),
            topic: topic.to_string(),
            message,
        }
    }
}

/// The topic of `sensor`: the one given, else found by type and name.
fn choose_topic(
    ctx: &Ctx,
    topics: &BTreeMap<String, Topic>,
    sensor: &str,
    kind: SensorKind,
    of_kind: usize,
    given: Option<&str>,
) -> Result<String, BagError> {
    let types: &[&str] = match kind {
        SensorKind::Lidar => &[msgs::POINT_CLOUD2.name],
        SensorKind::Camera => &[msgs::IMAGE.name, msgs::COMPRESSED_IMAGE.name],
    };
    let what = match kind {
        SensorKind::Lidar => "sensor_msgs/msg/PointCloud2",
        SensorKind::Camera => "sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage",
    };
    let candidates: Vec<&String> = topics
        .iter()
        .filter(|(_, t)| types.contains(&t.schema.as_str()))
        .map(|(n, _)| n)
        .collect();
    let list = |c: &[&String]| {
        if c.is_empty() {
            "none".to_string()
        } else {
            c.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
        }
    };
    if let Some(topic) = given {
        let Some(t) = topics.get(topic) else {
            return Err(ctx.topic(
                topic,
                format!(
                    "is not in the bag (given for {sensor} with --topic; {what} topics: {})",
                    list(&candidates)
                ),
            ));
        };
        if !types.contains(&t.schema.as_str()) {
            return Err(ctx.topic(
                topic,
                format!(
                    "is of type {}, but {sensor} is a {} and needs {what}",
                    if t.schema.is_empty() {
                        "(no schema)"
                    } else {
                        &t.schema
                    },
                    kind.as_str()
                ),
            ));
        }
        return Ok(topic.to_string());
    }
    let own = match kind {
        SensorKind::Lidar => super::lidar_topic(sensor),
        SensorKind::Camera => super::image_topic(sensor),
    };
    if candidates.iter().any(|c| **c == own) {
        return Ok(own);
    }
    let named: Vec<&String> = candidates
        .iter()
        .copied()
        .filter(|c| c.split('/').any(|seg| seg == sensor))
        .collect();
    match (named.as_slice(), candidates.as_slice()) {
        ([one], _) => Ok((*one).clone()),
        ([], [one]) if of_kind == 1 => Ok((*one).clone()),
        _ => Err(BagError::Bag {
            bag: ctx.bag.to_path_buf(),
            message: format!(
                "no topic found for {} {sensor}: {what} topics: {} (rigcal looks for {own}, or one named \
                 /{sensor}/…); name it with --topic {sensor}=TOPIC",
                kind.as_str(),
                list(&candidates)
            ),
        }),
    }
}

/// Decodes each message's header stamp and checks they never go back in time.
fn stamp_topic(ctx: &Ctx, name: &str, t: &mut Topic) -> Result<(), BagError> {
    if t.encoding != msgs::MESSAGE_ENCODING {
        return Err(ctx.topic(
            name,
            format!(
                "has message encoding {:?}; rigcal reads ROS 2's \"cdr\"",
                t.encoding
            ),
        ));
    }
    let mut last: Option<u64> = None;
    for (i, m) in t.messages.iter_mut().enumerate() {
        let h: Header = msgs::decode(&m.data)
            .map_err(|e| ctx.topic(name, format!("message {i}: header: {e}")))?;
        let ns = h.stamp.to_ns().ok_or_else(|| {
            ctx.topic(
                name,
                format!("message {i}: stamp {:?} is not a valid time", h.stamp),
            )
        })?;
        if let Some(prev) = last {
            if ns < prev {
                return Err(ctx.topic(
                    name,
                    format!(
                        "stamps are not sorted: message {i} is stamped {ns} ns, before message {} ({prev} ns) \
                         — the clock jumped back, or the messages were written out of order",
                        i - 1
                    ),
                ));
            }
        }
        last = Some(ns);
        m.stamp_ns = ns;
    }
    Ok(())
}

/// `vehicle_from_<frame>` by walking `/tf_static` up to `base_link`.
fn vehicle_from(
    tree: &BTreeMap<String, (String, RigidTransform)>,
    frame: &str,
) -> Option<RigidTransform> {
    let mut t = RigidTransform::IDENTITY;
    let mut f = frame.to_string();
    for _ in 0..64 {
        if f == BASE_FRAME {
            return Some(t);
        }
        let (parent, parent_from_f) = tree.get(&f)?;
        t = parent_from_f.then(&t);
        f = parent.clone();
    }
    None
}

/// The nominal rig with poses from `/tf_static` and camera intrinsics from `CameraInfo`.
fn nominal_from_bag(
    ctx: &Ctx,
    topics: &BTreeMap<String, Topic>,
    mut rig: RigDescription,
    image_topics: &BTreeMap<String, String>,
) -> Result<RigDescription, BagError> {
    let Some(tf) = topics.get(TF_STATIC_TOPIC) else {
        return Err(BagError::Bag {
            bag: ctx.bag.to_path_buf(),
            message: format!(
                "has no {TF_STATIC_TOPIC} topic, which --nominal-from-bag takes the poses from"
            ),
        });
    };
    if tf.schema != msgs::TF_MESSAGE.name {
        return Err(ctx.topic(
            TF_STATIC_TOPIC,
            format!("is of type {}, not {}", tf.schema, msgs::TF_MESSAGE.name),
        ));
    }
    let mut tree = BTreeMap::new();
    for (i, m) in tf.messages.iter().enumerate() {
        let msg: msgs::TfMessage = msgs::decode(&m.data)
            .map_err(|e| ctx.topic(TF_STATIC_TOPIC, format!("message {i}: {e}")))?;
        for (j, t) in msg.transforms.iter().enumerate() {
            let r = t.transform.rotation;
            let q = DQuat::from_xyzw(r.x, r.y, r.z, r.w);
            let p = t.transform.translation;
            let v = DVec3::new(p.x, p.y, p.z);
            if !q.is_finite() || !v.is_finite() || q.length() < 1e-9 {
                return Err(ctx.topic(
                    TF_STATIC_TOPIC,
                    format!(
                        "message {i}: transforms[{j}] ({} → {}) is not a finite rigid transform",
                        t.header.frame_id, t.child_frame_id
                    ),
                ));
            }
            tree.insert(
                t.child_frame_id.clone(),
                (
                    t.header.frame_id.clone(),
                    RigidTransform::new(DMat3::from_quat(q.normalize()), v),
                ),
            );
        }
    }
    for s in &mut rig.sensors {
        let link = format!("{}_link", s.name);
        let optical = format!("{}_optical_frame", s.name);
        let pose = vehicle_from(&tree, &link)
            .or_else(|| vehicle_from(&tree, &s.name))
            .or_else(|| {
                (s.kind == SensorKind::Camera)
                    .then(|| {
                        vehicle_from(&tree, &optical)
                            .map(|t| t.then(&body_from_optical().inverse()))
                    })
                    .flatten()
            });
        let Some(pose) = pose else {
            return Err(ctx.topic(
                TF_STATIC_TOPIC,
                format!(
                    "has no chain from {BASE_FRAME} to {link}{} (frames: {})",
                    if s.kind == SensorKind::Camera {
                        format!(" or {optical}")
                    } else {
                        String::new()
                    },
                    tree.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ));
        };
        let t = pose.translation;
        s.translation_m = [t.x, t.y, t.z];
        s.rotation_deg = pose.rpy().map(f64::to_degrees);
        if s.kind != SensorKind::Camera {
            continue;
        }
        let Some(image_topic) = image_topics.get(&s.name) else {
            continue;
        };
        // image_transport: `/cam/image_raw` (or its `/compressed` transport) beside `/cam/camera_info`.
        let base = image_topic
            .strip_suffix("/compressed")
            .unwrap_or(image_topic);
        let info_topic = match base.rsplit_once('/') {
            Some((parent, _)) => format!("{parent}/camera_info"),
            None => "camera_info".into(),
        };
        let Some(info) = topics.get(&info_topic) else {
            return Err(BagError::Bag {
                bag: ctx.bag.to_path_buf(),
                message: format!(
                    "has no {info_topic} beside {image_topic}, which --nominal-from-bag takes {}'s intrinsics \
                     from",
                    s.name
                ),
            });
        };
        if info.schema != msgs::CAMERA_INFO.name {
            return Err(ctx.topic(
                &info_topic,
                format!("is of type {}, not {}", info.schema, msgs::CAMERA_INFO.name),
            ));
        }
        let Some(first) = info.messages.first() else {
            return Err(ctx.topic(&info_topic, "holds no message".into()));
        };
        let ci: msgs::CameraInfo = msgs::decode(&first.data)
            .map_err(|e| ctx.topic(&info_topic, format!("message 0: {e}")))?;
        let distortion = match (ci.distortion_model.as_str(), ci.d.len()) {
            (_, 0) => [0.0; 5],
            ("plumb_bob", 5) => [ci.d[0], ci.d[1], ci.d[2], ci.d[3], ci.d[4]],
            (m, n) => {
                return Err(ctx.topic(
                    &info_topic,
                    format!(
                        "distortion model {m:?} with {n} coefficients; rigcal's camera model is plumb_bob \
                         (k1 k2 p1 p2 k3)"
                    ),
                ))
            }
        };
        let (fx, fy) = (ci.k[0], ci.k[4]);
        if !(fx.is_finite() && fx > 0.0 && fy.is_finite() && fy > 0.0) {
            return Err(ctx.topic(
                &info_topic,
                format!("K has focal lengths fx {fx}, fy {fy}; both must be positive"),
            ));
        }
        if let Some(c) = s.camera.as_mut() {
            c.width_px = ci.width;
            c.height_px = ci.height;
            c.focal_mm = fx * c.pixel_pitch_um[0] / 1000.0;
            c.pixel_pitch_um[1] = c.focal_mm * 1000.0 / fy;
            c.principal_point_px = [ci.k[2], ci.k[5]];
            c.distortion = distortion;
        }
    }
    Ok(rig)
}

/// A camera message as the PNG bytes of the frame, checked against the datasheet's size.
fn image_png(
    ctx: &Ctx,
    topic: &str,
    schema: &str,
    index: usize,
    data: &[u8],
    width: u32,
    height: u32,
) -> Result<Vec<u8>, BagError> {
    let fail = |m: String| ctx.topic(topic, format!("message {index}: {m}"));
    let size = |w: u32, h: u32| {
        if (w, h) != (width, height) {
            Err(fail(format!(
                "image is {w}×{h} px, but the camera's datasheet says {width}×{height}"
            )))
        } else {
            Ok(())
        }
    };
    if schema == msgs::COMPRESSED_IMAGE.name {
        let m: msgs::CompressedImage = msgs::decode(data).map_err(|e| fail(e.to_string()))?;
        let format = m.format.to_ascii_lowercase();
        if !format.contains("png") {
            return Err(fail(format!(
                "CompressedImage format {:?} is not read: rigcal decodes PNG only (republish the camera \
                 with image_transport's png compression, or as sensor_msgs/Image)",
                m.format
            )));
        }
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(IMAGE_SIZE_PX[1]);
        limits.max_image_height = Some(IMAGE_SIZE_PX[1]);
        let dec = PngDecoder::with_limits(Cursor::new(&m.data), limits)
            .map_err(|e| fail(format!("not a readable PNG: {e}")))?;
        let (w, h) = dec.dimensions();
        if !matches!(
            dec.color_type(),
            ColorType::L8 | ColorType::La8 | ColorType::Rgb8 | ColorType::Rgba8
        ) {
            return Err(fail(format!(
                "PNG is {:?}; rigcal reads 8-bit grey or RGB(A)",
                dec.color_type()
            )));
        }
        size(w, h)?;
        let mut buf = vec![0u8; dec.total_bytes() as usize];
        dec.read_image(&mut buf)
            .map_err(|e| fail(format!("not a readable PNG: {e}")))?;
        return Ok(m.data);
    }
    let m: msgs::Image = msgs::decode(data).map_err(|e| fail(e.to_string()))?;
    let (channels, color, swap) = match m.encoding.as_str() {
        "mono8" | "8UC1" => (1, image::ExtendedColorType::L8, false),
        "rgb8" => (3, image::ExtendedColorType::Rgb8, false),
        "bgr8" | "8UC3" => (3, image::ExtendedColorType::Rgb8, true),
        "rgba8" => (4, image::ExtendedColorType::Rgba8, false),
        "bgra8" | "8UC4" => (4, image::ExtendedColorType::Rgba8, true),
        other => {
            return Err(fail(format!(
                "image encoding {other:?} is not read (rigcal reads 8-bit mono8, rgb8, bgr8, rgba8, bgra8)"
            )))
        }
    };
    size(m.width, m.height)?;
    let row = m.width as usize * channels;
    if (m.step as usize) < row || m.data.len() < m.step as usize * m.height as usize {
        return Err(fail(format!(
            "image data of {} bytes does not hold {} rows of step {} (≥ {row})",
            m.data.len(),
            m.height,
            m.step
        )));
    }
    let mut pixels = Vec::with_capacity(row * m.height as usize);
    for r in 0..m.height as usize {
        let line = &m.data[r * m.step as usize..][..row];
        if swap {
            for px in line.chunks_exact(channels) {
                pixels.extend_from_slice(&[px[2], px[1], px[0]]);
                if channels == 4 {
                    pixels.push(px[3]);
                }
            }
        } else {
            pixels.extend_from_slice(line);
        }
    }
    let mut out = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut out),
        &pixels,
        m.width,
        m.height,
        color,
    )
    .map_err(|e| fail(format!("encoding the PNG: {e}")))?;
    Ok(out)
}

/// One imported frame before it is written.
struct FrameOut {
    index: usize,
    scans: Vec<(String, Vec<u8>)>,
    images: Vec<(String, Vec<u8>)>,
}

/// What can be checked before the bag is read: every capture-log frame has its span, `--topic` names
/// sensors of the rig, and the output is none of the inputs.
fn check_inputs(
    opts: &ImportOptions,
    log: &CaptureLog,
    file_nominal: &RigDescription,
) -> Result<(), BagError> {
    for (i, f) in log.frames.iter().enumerate() {
        if f.span_ns().is_none() {
            return Err(BagError::Input {
                path: opts.capture_log.clone(),
                message: format!(
                    "field `frames[{i}]` (frame {}) has no start_stamp_ns/stop_stamp_ns: import-bag needs each \
                     standing frame's span in the recording",
                    f.frame
                ),
            });
        }
    }
    if log.frames.is_empty() {
        return Err(BagError::Input {
            path: opts.capture_log.clone(),
            message: "field `frames` is empty: no standing frame to import".into(),
        });
    }
    for (sensor, _) in &opts.topics {
        if file_nominal.sensor(sensor).is_none() {
            return Err(BagError::Input {
                path: opts.nominal.clone(),
                message: format!("--topic names {sensor:?}, which is no sensor of the nominal rig"),
            });
        }
    }
    let mut inputs = vec![
        outputs::Input::at(&opts.capture_log, "capture log"),
        outputs::Input::at(&opts.nominal, "nominal rig"),
    ];
    inputs.push(if opts.bag.is_dir() {
        outputs::Input::tree(&opts.bag, "bag")
    } else {
        outputs::Input::at(&opts.bag, "bag")
    });
    outputs::check_dir_output(&opts.out, &inputs)?;
    Ok(())
}

/// Writes the decoded frames, the capture log and the manifest as a dataset at `opts.out`, staged so that
/// it appears complete or not at all.
fn write_dataset(
    opts: &ImportOptions,
    frames: &[FrameOut],
    log: &CaptureLog,
    nominal: RigDescription,
) -> Result<PathBuf, BagError> {
    let staged = outputs::StagedDir::begin(&opts.out, opts.overwrite, &[outputs::DATASET])?;
    let tmp = staged.path().to_path_buf();
    let frames_dir = tmp.join(FRAMES_DIR);
    for f in frames {
        let dir = frames_dir.join(frame_dir_name(f.index));
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        for (name, bytes) in &f.scans {
            write_atomic(&dir.join(format!("{name}.pcd")), bytes)?;
        }
        for (name, bytes) in &f.images {
            write_atomic(&dir.join(format!("{name}.png")), bytes)?;
        }
    }
    write_atomic(&tmp.join(CAPTURE_LOG_FILE), &to_json_bytes(log))?;
    let manifest = Manifest {
        format: FORMAT_NAME.into(),
        format_version: FORMAT_VERSION,
        rigcal_version: env!("CARGO_PKG_VERSION").into(),
        seed: None,
        ideal: false,
        frame_count: frames.len(),
        scenario: None,
        nominal,
        ground_truth: None,
    };
    write_atomic(&tmp.join(MANIFEST_FILE), &to_json_bytes(&manifest))?;
    Ok(staged.commit()?)
}

/// Reads the bag, cuts it into the capture log's frames and writes the dataset `opts.out`.
pub fn import_bag(opts: &ImportOptions) -> Result<ImportSummary, BagError> {
    let ctx = Ctx { bag: &opts.bag };
    let file_nominal = read_nominal(&opts.nominal)?;
    let log: CaptureLog = read_capture_log(&opts.capture_log, &file_nominal)?;
    check_inputs(opts, &log, &file_nominal)?;
    let mut topics = read_bag(&opts.bag)?;
    let count = |k: SensorKind| file_nominal.sensors.iter().filter(|s| s.kind == k).count();
    let mut chosen: Vec<(String, SensorKind, String)> = Vec::new();
    for s in &file_nominal.sensors {
        let given = opts
            .topics
            .iter()
            .find(|(n, _)| *n == s.name)
            .map(|(_, t)| t.as_str());
        let t = choose_topic(&ctx, &topics, &s.name, s.kind, count(s.kind), given)?;
        chosen.push((s.name.clone(), s.kind, t));
    }
    for (_, _, t) in &chosen {
        if let Some(topic) = topics.get_mut(t) {
            stamp_topic(&ctx, t, topic)?;
        }
    }
    let image_topics: BTreeMap<String, String> = chosen
        .iter()
        .filter(|(_, k, _)| *k == SensorKind::Camera)
        .map(|(n, _, t)| (n.clone(), t.clone()))
        .collect();
    let nominal = if opts.nominal_from_bag {
        let rig = nominal_from_bag(&ctx, &topics, file_nominal.clone(), &image_topics)?;
        rig.validate(
            &format!(
                "{} (from the bag's /tf_static and CameraInfo)",
                opts.nominal.display()
            ),
            "nominal",
        )
        .map_err(dataset::DatasetError::Invalid)?;
        rig
    } else {
        file_nominal.clone()
    };

    let mut frames = Vec::new();
    let mut kept: BTreeMap<String, usize> = BTreeMap::new();
    let mut missing: BTreeMap<String, cloud::Missing> = BTreeMap::new();
    let mut no_return = 0;
    for (fi, f) in log.frames.iter().enumerate() {
        let Some([start, stop]) = f.span_ns() else {
            continue;
        };
        let span = format!(
            "frame {} (capture log frames[{fi}], span {start} … {stop} ns)",
            f.frame
        );
        let mut out = FrameOut {
            index: f.frame,
            scans: Vec::new(),
            images: Vec::new(),
        };
        for (name, kind, t) in &chosen {
            let Some(topic) = topics.get(t) else { continue };
            let Some(sensor) = nominal.sensor(name) else {
                continue;
            };
            let inside: Vec<(usize, &Raw)> = topic
                .messages
                .iter()
                .enumerate()
                .filter(|(_, m)| (start..=stop).contains(&m.stamp_ns))
                .collect();
            match kind {
                SensorKind::Lidar => {
                    if inside.is_empty() {
                        return Err(
                            ctx.topic(t, format!("no scan of lidar {name} is stamped in {span}"))
                        );
                    }
                    if inside.len() > usize::from(u16::MAX) {
                        return Err(ctx.topic(
                            t,
                            format!(
                                "{} scans in {span}: more than a PCD `scan` field counts",
                                inside.len()
                            ),
                        ));
                    }
                    let lidar = sensor.lidar.clone().unwrap_or_default();
                    let mut points = Vec::new();
                    for (scan, (i, m)) in inside.iter().enumerate() {
                        let pc: msgs::PointCloud2 = msgs::decode(&m.data)
                            .map_err(|e| ctx.topic(t, format!("message {i}: {e}")))?;
                        let d = cloud::decode(&pc, &lidar, scan as u16)
                            .map_err(|e| ctx.topic(t, format!("message {i}: PointCloud2 {e}")))?;
                        missing.entry(t.clone()).or_default().merge(d.missing);
                        no_return += d.no_return;
                        points.extend(d.points);
                    }
                    *kept.entry(name.clone()).or_default() += inside.len();
                    out.scans
                        .push((name.clone(), pcd::encode_recorded(&points)));
                }
                SensorKind::Camera => {
                    let middle = start + (stop - start) / 2;
                    let Some((i, m)) = inside
                        .iter()
                        .min_by_key(|(_, m)| m.stamp_ns.abs_diff(middle))
                    else {
                        return Err(
                            ctx.topic(t, format!("no image of camera {name} is stamped in {span}"))
                        );
                    };
                    let Some(model) = sensor.camera.as_ref() else {
                        continue;
                    };
                    let png = image_png(
                        &ctx,
                        t,
                        &topic.schema,
                        *i,
                        &m.data,
                        model.width_px,
                        model.height_px,
                    )?;
                    *kept.entry(name.clone()).or_default() += 1;
                    out.images.push((name.clone(), png));
                }
            }
        }
        frames.push(out);
    }
    // Every message is decoded: the bag's buffers can go before the dataset is written.
    topics.clear();

    let out = write_dataset(opts, &frames, &log, nominal)?;
    let notes = missing
        .iter()
        .filter_map(|(t, m)| m.describe().map(|d| format!("{t}: no {d}")))
        .collect();
    Ok(ImportSummary {
        out,
        frames: frames.len(),
        topics: chosen
            .into_iter()
            .map(|(n, _, t)| {
                let k = kept.get(&n).copied().unwrap_or(0);
                (n, t, k)
            })
            .collect(),
        notes,
        no_return,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn topics(list: &[(&str, &str)]) -> BTreeMap<String, Topic> {
        list.iter()
            .map(|(n, t)| {
                (
                    n.to_string(),
                    Topic {
                        schema: t.to_string(),
                        encoding: "cdr".into(),
                        messages: vec![],
                    },
                )
            })
            .collect()
    }

    #[test]
    fn topics_are_found_by_type_and_name_or_refused_with_the_candidates() {
        let bag = PathBuf::from("b.mcap");
        let ctx = Ctx { bag: &bag };
        let pc = msgs::POINT_CLOUD2.name;
        let t = topics(&[
            ("/sensors/lidar_left/cloud", pc),
            ("/lidar_right/points", pc),
            ("/cam/image_raw/compressed", msgs::COMPRESSED_IMAGE.name),
            ("/tf_static", msgs::TF_MESSAGE.name),
        ]);
        let lidar = |name: &str, given: Option<&str>| {
            choose_topic(&ctx, &t, name, SensorKind::Lidar, 2, given)
        };
        assert_eq!(lidar("lidar_right", None).unwrap(), "/lidar_right/points");
        assert_eq!(
            lidar("lidar_left", None).unwrap(),
            "/sensors/lidar_left/cloud"
        );
        let e = lidar("lidar_top", None).unwrap_err().to_string();
        assert!(
            e.contains("b.mcap")
                && e.contains("/lidar_right/points")
                && e.contains("--topic lidar_top="),
            "{e}"
        );
        // The only camera topic serves the only camera, whatever its name.
        let cam = choose_topic(&ctx, &t, "camera", SensorKind::Camera, 1, None).unwrap();
        assert_eq!(cam, "/cam/image_raw/compressed");
        let e = lidar("lidar_left", Some("/tf_static"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("topic /tf_static") && e.contains("tf2_msgs/msg/TFMessage"),
            "{e}"
        );
        let e = lidar("lidar_left", Some("/nope")).unwrap_err().to_string();
        assert!(e.contains("is not in the bag"), "{e}");
    }

    #[test]
    fn tf_chains_compose_to_base_link() {
        let mount = RigidTransform::from_rpy(DVec3::new(1.0, 0.0, 1.0), 0.0, 0.0, 0.3);
        let lidar_in_mount = RigidTransform::from_rpy(DVec3::new(0.5, 0.2, 0.0), 0.01, 0.02, -0.1);
        let tree = BTreeMap::from([
            ("mount".to_string(), (BASE_FRAME.to_string(), mount)),
            ("l_link".to_string(), ("mount".to_string(), lidar_in_mount)),
            ("loop_a".to_string(), ("loop_b".to_string(), mount)),
            ("loop_b".to_string(), ("loop_a".to_string(), mount)),
        ]);
        let got = vehicle_from(&tree, "l_link").unwrap();
        let want = mount.then(&lidar_in_mount);
        assert!((got.translation - want.translation).length() < 1e-12);
        assert!(got.rotation.abs_diff_eq(want.rotation, 1e-12));
        assert!(
            vehicle_from(&tree, "loop_a").is_none(),
            "a cycle never reaches base_link"
        );
        assert!(vehicle_from(&tree, "unknown").is_none());
    }

    #[test]
    fn stamps_going_back_are_refused_with_the_message_index() {
        let bag = PathBuf::from("b.mcap");
        let ctx = Ctx { bag: &bag };
        let msg = |ns: u64| Raw {
            stamp_ns: 0,
            data: msgs::encode(&Header {
                stamp: msgs::Time::from_ns(ns),
                frame_id: "x".into(),
            }),
        };
        let mut t = Topic {
            schema: msgs::POINT_CLOUD2.name.into(),
            encoding: "cdr".into(),
            messages: vec![msg(10), msg(10), msg(30)],
        };
        stamp_topic(&ctx, "/a", &mut t).unwrap();
        assert_eq!(t.messages[2].stamp_ns, 30);
        t.messages.push(msg(20));
        let e = stamp_topic(&ctx, "/a", &mut t).unwrap_err().to_string();
        assert!(
            e.contains("topic /a") && e.contains("message 3") && e.contains("not sorted"),
            "{e}"
        );
        t.encoding = "ros1".into();
        let e = stamp_topic(&ctx, "/a", &mut t).unwrap_err().to_string();
        assert!(e.contains("\"ros1\""), "{e}");
    }
}
