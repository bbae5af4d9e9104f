//! `rigcal export`: the calibration in the formats a vehicle stack loads (docs/export.md).
//!
//! | file | format | frames |
//! |---|---|---|
//! | `tf_static.yaml` | ROS 2 `tf2_msgs/msg/TFMessage` (a list of `geometry_msgs/TransformStamped`) | `base_link` → `<lidar>_link`, `base_link` → `<camera>_link` → `<camera>_optical_frame` |
//! | `rig.urdf` | URDF: links and fixed joints, `<origin xyz rpy>` | the same tree |
//! | `<camera>.opencv.yaml` | OpenCV `FileStorage` (`%YAML:1.0`, `!!opencv-matrix`): K, distortion, image size | |
//! | `<camera>.camera_info.yaml` | ROS `camera_info` (camera_calibration_parsers' YAML, `plumb_bob`) | |
//!
//! Frames follow REP-103/REP-105: `base_link` is rigcal's vehicle frame (DIN 70000: x forward, y left, z up,
//! origin at the rear-axle centre on the ground), a sensor's `_link` is its body frame (x forward, y left,
//! z up) and the camera's `_optical_frame` is x right, y down, z forward ([`BODY_FROM_OPTICAL`]). A
//! `TransformStamped` with `frame_id` P and `child_frame_id` C carries `P_from_C`, as does a URDF joint with
//! parent P and child C; URDF `rpy` is fixed-axis roll, pitch, yaw, i.e. `Rz(yaw)·Ry(pitch)·Rx(roll)`, rigcal's
//! convention. Pixels are OpenCV's and ROS's: (0, 0) is the centre of the top-left pixel, as in rigcal.
//!
//! Numbers are written with Rust's shortest round-trip representation of the f64 (always with a decimal point
//! and, where there is one, a signed exponent — `1.0e-7` — so that YAML 1.1 readers such as PyYAML read
//! floats), so a file read back gives the same f64. Intrinsics the calibration did not estimate
//! (principal point, distortion, or fx/fy) are the camera model's from the dataset's nominal rig.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat, DVec3};
use thiserror::Error;

use crate::dataset::{self, DatasetError, RigDescription};
use crate::geometry::{rpy_from_rotation, RigidTransform, BODY_FROM_OPTICAL};
use crate::pinhole::Intrinsics;
use crate::rig::SensorKind;
use crate::verify::CalibrationFile;

/// The parent of every sensor frame.
pub const BASE_FRAME: &str = "base_link";
pub const TF_STATIC_FILE: &str = "tf_static.yaml";
pub const URDF_FILE: &str = "rig.urdf";

#[derive(Debug, Error)]
pub enum ExportError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{path}: field `{field}`: {message}")]
    Field {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error(
        "{path}: {} not calibrated ({}): its pose there is not a result; refusing to export it (pass \
         --allow-uncalibrated to export it anyway, marked as such)",
        .sensors.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(", "),
        .sensors.iter().map(|(n, why)| format!("{n}: {}", why.join("; "))).collect::<Vec<_>>().join(" | ")
    )]
    NotCalibrated {
        path: PathBuf,
        /// Each sensor the calibration marks not calibrated, with its reasons.
        sensors: Vec<(String, Vec<String>)>,
    },
    #[error(
        "{path}: {}: the nominal stands in for what the calibration's method did not estimate; refusing to \
         export it as a result (pass --allow-uncalibrated to export it anyway, marked as such)",
        .sensors.iter().map(|(n, f)| format!("{n}'s {}", f.join(", "))).collect::<Vec<_>>().join("; ")
    )]
    NominalStandsIn {
        path: PathBuf,
        /// Each sensor with a field taken from the nominal, and those fields.
        sensors: Vec<(String, Vec<String>)>,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// A camera's intrinsics as exported: the image size and rigcal's one camera model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraIntrinsics {
    pub width_px: u32,
    pub height_px: u32,
    /// fx, fy, cx, cy and `[k1, k2, p1, p2, k3]` (OpenCV's order, ROS `plumb_bob`).
    pub pinhole: Intrinsics,
}

impl CameraIntrinsics {
    /// Row-major 3×3 camera matrix K.
    pub fn camera_matrix(&self) -> [f64; 9] {
        let k = &self.pinhole;
        [
            k.fx, 0.0, k.cx, //
            0.0, k.fy, k.cy, //
            0.0, 0.0, 1.0,
        ]
    }

    /// Row-major 3×4 projection matrix P of ROS `camera_info` for an unrectified monocular camera: `[K | 0]`.
    pub fn projection_matrix(&self) -> [f64; 12] {
        let k = &self.pinhole;
        [
            k.fx, 0.0, k.cx, 0.0, //
            0.0, k.fy, k.cy, 0.0, //
            0.0, 0.0, 1.0, 0.0,
        ]
    }
}

/// One calibrated sensor, ready to export.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSensor {
    pub name: String,
    pub kind: SensorKind,
    pub vehicle_from_sensor: RigidTransform,
    /// Cameras only.
    pub intrinsics: Option<CameraIntrinsics>,
    /// `false`: the calibration marks the sensor not calibrated (exported only with `--allow-uncalibrated`;
    /// every file then says so beside it).
    pub calibrated: bool,
    /// The fields the calibration's method took from the nominal (`from_nominal`: exported only with
    /// `--allow-uncalibrated`, and every file then says so beside them).
    pub from_nominal: Vec<String>,
}

impl ExportSensor {
    /// The sensor's body frame: `<name>_link`.
    pub fn link_frame(&self) -> String {
        format!("{}_link", self.name)
    }

    /// A camera's REP-103 optical frame: `<name>_optical_frame`.
    pub fn optical_frame(&self) -> String {
        format!("{}_optical_frame", self.name)
    }
}

/// One transform of the tree: `parent_from_child`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTransform {
    pub parent: String,
    pub child: String,
    pub parent_from_child: RigidTransform,
}

/// The calibrated rig.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportRig {
    pub sensors: Vec<ExportSensor>,
}

/// `body_from_optical` as a transform.
pub fn body_from_optical() -> RigidTransform {
    RigidTransform::new(BODY_FROM_OPTICAL, DVec3::ZERO)
}

impl ExportRig {
    /// Every sensor of `nominal`, posed and (cameras) with the intrinsics of `calibration`; what the calibration
    /// does not carry is the camera model's. `path` names the calibration in errors; the calibration is checked
    /// against `nominal` first ([`CalibrationFile::validate`]). A sensor the calibration marks not calibrated is
    /// refused ([`ExportError::NotCalibrated`]) unless `allow_uncalibrated`, and so is a field the nominal stands
    /// in for ([`ExportError::NominalStandsIn`]: `paper`'s and `exact`'s translations).
    pub fn new(
        calibration: &CalibrationFile,
        nominal: &RigDescription,
        path: &Path,
        allow_uncalibrated: bool,
    ) -> Result<Self, ExportError> {
        let field = |field: String, message: String| ExportError::Field {
            path: path.to_path_buf(),
            field,
            message,
        };
        // Every problem of the file first (`crate::calibration`): no duplicated or unknown sensor, no kind or
        // intrinsic against the rig's, every value finite and bounded (no tf from a rotation of 1e308).
        calibration.validate(path, nominal)?;
        let uncalibrated = calibration.not_calibrated();
        if !uncalibrated.is_empty() && !allow_uncalibrated {
            return Err(ExportError::NotCalibrated {
                path: path.to_path_buf(),
                sensors: uncalibrated,
            });
        }
        let from_nominal = calibration.from_nominal();
        if !from_nominal.is_empty() && !allow_uncalibrated {
            return Err(ExportError::NominalStandsIn {
                path: path.to_path_buf(),
                sensors: from_nominal,
            });
        }
        for (i, s) in calibration.sensors.iter().enumerate() {
            if !nominal.sensors.iter().any(|n| n.name == s.name) {
                return Err(field(
                    format!("sensors[{i}].name"),
                    format!("{:?} is not a sensor of the dataset's nominal rig", s.name),
                ));
            }
        }
        let mut sensors = Vec::new();
        for n in &nominal.sensors {
            let Some((i, s)) = calibration
                .sensors
                .iter()
                .enumerate()
                .find(|(_, s)| s.name == n.name)
            else {
                return Err(field(
                    "sensors".into(),
                    format!("has no entry for the rig's sensor {:?}", n.name),
                ));
            };
            let finite = |name: &str, v: &[f64]| {
                if v.iter().all(|x| x.is_finite()) {
                    Ok(())
                } else {
                    Err(field(
                        format!("sensors[{i}].{name}"),
                        format!("is not finite: {v:?}"),
                    ))
                }
            };
            finite("translation_m", &s.translation_m)?;
            finite("rotation_deg", &s.rotation_deg)?;
            let intrinsics = match (n.kind, n.camera.as_ref()) {
                (SensorKind::Camera, Some(model)) => {
                    let fx = s.fx_px.unwrap_or_else(|| model.fx_px());
                    let fy = s.fy_px.unwrap_or_else(|| model.fy_px());
                    for (name, v) in [("fx_px", fx), ("fy_px", fy)] {
                        if !(v.is_finite() && v > 0.0) {
                            return Err(field(
                                format!("sensors[{i}].{name}"),
                                format!("is {v}, not a positive focal length"),
                            ));
                        }
                    }
                    let [cx, cy] = s.principal_point_px.unwrap_or(model.principal_point_px);
                    finite("principal_point_px", &[cx, cy])?;
                    let distortion = s.distortion.unwrap_or(model.distortion);
                    finite("distortion", &distortion)?;
                    Some(CameraIntrinsics {
                        width_px: model.width_px,
                        height_px: model.height_px,
                        pinhole: Intrinsics {
                            fx,
                            fy,
                            cx,
                            cy,
                            distortion,
                        },
                    })
                }
                (SensorKind::Camera, None) => {
                    return Err(ExportError::Field {
                        path: PathBuf::from(dataset::MANIFEST_FILE),
                        field: format!("nominal.sensors[{:?}].camera", n.name),
                        message: "a camera without its model (image size, pixel pitch)".into(),
                    })
                }
                _ => None,
            };
            sensors.push(ExportSensor {
                name: n.name.clone(),
                kind: n.kind,
                vehicle_from_sensor: s.vehicle_from_sensor(),
                intrinsics,
                calibrated: s.calibrated,
                from_nominal: if s.calibrated {
                    s.from_nominal.clone()
                } else {
                    Vec::new()
                },
            });
        }
        Ok(Self { sensors })
    }

    /// Reads `calibration_path` and the nominal rig of `dataset_dir` ([`ExportRig::new`]).
    pub fn load(
        calibration_path: &Path,
        dataset_dir: &Path,
        allow_uncalibrated: bool,
    ) -> Result<Self, ExportError> {
        let nominal = dataset::RecordedDataset::open(dataset_dir)?.nominal;
        // The reader `verify` uses too: checked against the rig before a number of it is written.
        let calibration = crate::calibration::read(calibration_path, &nominal)?;
        Self::new(&calibration, &nominal, calibration_path, allow_uncalibrated)
    }

    /// The sensors exported although not calibrated (`--allow-uncalibrated`).
    pub fn uncalibrated(&self) -> impl Iterator<Item = &ExportSensor> {
        self.sensors.iter().filter(|s| !s.calibrated)
    }

    /// The calibrated sensors exported with a field the nominal stands in for (`--allow-uncalibrated`).
    pub fn with_nominal_fields(&self) -> impl Iterator<Item = &ExportSensor> {
        self.sensors.iter().filter(|s| !s.from_nominal.is_empty())
    }

    /// One comment line per sensor not calibrated and per sensor with nominal fields, after `prefix`
    /// (`"# "`, `"<!-- "`…`" -->"`).
    fn uncalibrated_comments(&self, prefix: &str, suffix: &str) -> String {
        let mut out: String = self
            .uncalibrated()
            .map(|s| {
                format!(
                    "{prefix}NOT CALIBRATED: {} — its pose is what the solve was left with (the nominal), not a \
                     result{suffix}\n",
                    s.name
                )
            })
            .collect();
        for s in self.with_nominal_fields() {
            out.push_str(&format!("{prefix}{}{suffix}\n", nominal_fields_line(s)));
        }
        out
    }

    /// The frame tree, parents before children: each sensor's link under `base_link`, each camera's optical
    /// frame under its link.
    pub fn transforms(&self) -> Vec<FrameTransform> {
        let mut out = Vec::new();
        for s in &self.sensors {
            out.push(FrameTransform {
                parent: BASE_FRAME.into(),
                child: s.link_frame(),
                parent_from_child: s.vehicle_from_sensor,
            });
            if s.intrinsics.is_some() {
                out.push(FrameTransform {
                    parent: s.link_frame(),
                    child: s.optical_frame(),
                    parent_from_child: body_from_optical(),
                });
            }
        }
        out
    }

    pub fn cameras(&self) -> impl Iterator<Item = (&ExportSensor, &CameraIntrinsics)> {
        self.sensors
            .iter()
            .filter_map(|s| s.intrinsics.as_ref().map(|k| (s, k)))
    }

    /// Writes every file into `out_dir` (created if missing); returns the paths written.
    pub fn write_all(&self, out_dir: &Path) -> Result<Vec<PathBuf>, ExportError> {
        std::fs::create_dir_all(out_dir).map_err(|source| ExportError::Io {
            path: out_dir.to_path_buf(),
            source,
        })?;
        let mut files = vec![
            (out_dir.join(TF_STATIC_FILE), tf_static_yaml(self)),
            (out_dir.join(URDF_FILE), urdf(self)),
        ];
        for (s, k) in self.cameras() {
            files.push((out_dir.join(opencv_file(&s.name)), opencv_yaml(s, k)));
            files.push((
                out_dir.join(camera_info_file(&s.name)),
                camera_info_yaml(s, k),
            ));
        }
        let mut written = Vec::new();
        for (path, text) in files {
            dataset::write_atomic(&path, text.as_bytes())?;
            written.push(path);
        }
        Ok(written)
    }
}

/// `<camera>.opencv.yaml`.
fn opencv_file(camera: &str) -> String {
    format!("{camera}.opencv.yaml")
}

/// `<camera>.camera_info.yaml`.
fn camera_info_file(camera: &str) -> String {
    format!("{camera}.camera_info.yaml")
}

/// An f64 as the shortest text that reads back as the same f64, always with a decimal point and a signed
/// exponent where one is used (`1.0`, `0.25`, `1.0e-7`, `-2.5e+20`), so YAML 1.1 and 1.2 readers and
/// OpenCV's parser all see a float. Non-finite values (which no calibration produces) are written as YAML's
/// `.nan` / `.inf`.
pub fn fmt_f64(v: f64) -> String {
    if v.is_nan() {
        return ".nan".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { ".inf" } else { "-.inf" }.into();
    }
    let s = format!("{v:?}");
    let (mantissa, exponent) = match s.split_once('e') {
        Some((m, e)) => (m.to_string(), Some(e.to_string())),
        None => (s, None),
    };
    let mantissa = if mantissa.contains('.') {
        mantissa
    } else {
        format!("{mantissa}.0")
    };
    match exponent {
        Some(e) if e.starts_with('-') => format!("{mantissa}e{e}"),
        Some(e) => format!("{mantissa}e+{e}"),
        None => mantissa,
    }
}

fn fmt_list(v: &[f64]) -> String {
    v.iter().map(|x| fmt_f64(*x)).collect::<Vec<_>>().join(", ")
}

/// A YAML double-quoted scalar.
fn yaml_str(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// XML attribute text.
fn xml_attr(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Unit quaternion of a rotation matrix, `w ≥ 0` (one of the two signs, chosen so the output is unique).
pub fn quaternion(r: &DMat3) -> DQuat {
    let q = DQuat::from_mat3(r).normalize();
    if q.w < 0.0 {
        -q
    } else {
        q
    }
}

/// `tf_static.yaml`: a `tf2_msgs/msg/TFMessage` (docs/export.md shows how to publish it).
pub fn tf_static_yaml(rig: &ExportRig) -> String {
    let mut s = String::new();
    s.push_str(
        "# rigcal calibration as ROS 2 static transforms: a tf2_msgs/msg/TFMessage of geometry_msgs/TransformStamped.\n\
         # REP-103 frames: base_link = vehicle frame (x forward, y left, z up; origin rear-axle centre on the ground);\n\
         # <sensor>_link = sensor body frame (x forward, y left, z up); <camera>_optical_frame = x right, y down, z forward.\n\
         # Each transform maps points of child_frame_id into header.frame_id.\n\
         # Publish: ros2 topic pub --once --qos-durability transient_local --qos-reliability reliable \\\n\
         #   /tf_static tf2_msgs/msg/TFMessage \"$(cat tf_static.yaml)\"\n",
    );
    s.push_str(&rig.uncalibrated_comments("# ", ""));
    s.push_str("transforms:\n");
    for t in rig.transforms() {
        let p = t.parent_from_child.translation;
        let q = quaternion(&t.parent_from_child.rotation);
        let _ = write!(
            s,
            "  - header:\n      stamp:\n        sec: 0\n        nanosec: 0\n      frame_id: {}\n    child_frame_id: {}\n    transform:\n      translation:\n        x: {}\n        y: {}\n        z: {}\n      rotation:\n        x: {}\n        y: {}\n        z: {}\n        w: {}\n",
            yaml_str(&t.parent),
            yaml_str(&t.child),
            fmt_f64(p.x),
            fmt_f64(p.y),
            fmt_f64(p.z),
            fmt_f64(q.x),
            fmt_f64(q.y),
            fmt_f64(q.z),
            fmt_f64(q.w),
        );
    }
    s
}

/// `rig.urdf`: one link per frame and a fixed joint per transform, under a `base_link` declared so the file
/// is a complete robot on its own (`check_urdf rig.urdf`); paste the joints and sensor links into your robot.
pub fn urdf(rig: &ExportRig) -> String {
    let mut s = String::new();
    s.push_str(
        "<?xml version=\"1.0\"?>\n\
         <!-- rigcal calibration: sensor links and fixed joints, REP-103 frames (docs/export.md).\n     \
         base_link is the vehicle frame (x forward, y left, z up; origin at the rear-axle centre on the ground).\n     \
         It is declared here so that the file is a robot on its own; in your robot, keep your base_link and\n     \
         paste the links and joints below. origin rpy is fixed-axis roll, pitch, yaw (R = Rz·Ry·Rx), radians. -->\n",
    );
    s.push_str(&rig.uncalibrated_comments("<!-- ", " -->"));
    s.push_str("<robot name=\"rigcal_sensors\">\n");
    let _ = writeln!(s, "  <link name=\"{}\"/>", xml_attr(BASE_FRAME));
    for t in rig.transforms() {
        let p = t.parent_from_child.translation;
        // `+ 0.0` turns the −0.0 that asin gives for an exact 0 into 0.0.
        let (r, pi, y) = rpy_from_rotation(&t.parent_from_child.rotation);
        let (r, pi, y) = (r + 0.0, pi + 0.0, y + 0.0);
        let _ = write!(
            s,
            "  <link name=\"{child}\"/>\n  <joint name=\"{joint}\" type=\"fixed\">\n    <parent link=\"{parent}\"/>\n    <child link=\"{child}\"/>\n    <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>\n  </joint>\n",
            fmt_f64(p.x),
            fmt_f64(p.y),
            fmt_f64(p.z),
            fmt_f64(r),
            fmt_f64(pi),
            fmt_f64(y),
            joint = xml_attr(&joint_name(&t.child)),
            child = xml_attr(&t.child),
            parent = xml_attr(&t.parent),
        );
    }
    s.push_str("</robot>\n");
    s
}

/// `<sensor>_joint` for `<sensor>_link`, `<camera>_optical_joint` for `<camera>_optical_frame`.
fn joint_name(child: &str) -> String {
    if let Some(s) = child.strip_suffix("_link") {
        format!("{s}_joint")
    } else if let Some(s) = child.strip_suffix("_optical_frame") {
        format!("{s}_optical_joint")
    } else {
        format!("{child}_joint")
    }
}

fn opencv_matrix(s: &mut String, name: &str, rows: usize, cols: usize, data: &[f64]) {
    let _ = write!(
        s,
        "{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
        fmt_list(data)
    );
}

/// The mark of a sensor exported with fields the nominal stands in for.
fn nominal_fields_line(s: &ExportSensor) -> String {
    format!(
        "NOMINAL, NOT ESTIMATED: {} {} — the operator's nominal, which the calibration's method does not \
         estimate, not a result",
        s.name,
        s.from_nominal.join(", ")
    )
}

/// A YAML comment line when `camera` is exported although not calibrated, or with nominal fields.
fn not_calibrated_comment(s: &mut String, camera: &ExportSensor) {
    if !camera.calibrated {
        let _ = writeln!(
            s,
            "# NOT CALIBRATED: {} — this pose and these intrinsics are what the solve was left with (the nominal), \
             not a result.",
            camera.name
        );
    }
    if !camera.from_nominal.is_empty() {
        let _ = writeln!(s, "# {}", nominal_fields_line(camera));
    }
}

/// `<camera>.opencv.yaml`: an OpenCV `FileStorage` file (`cv::FileStorage(path, READ)["camera_matrix"]`).
/// Besides K, the distortion and the image size it carries `optical_from_vehicle` (4×4), so
/// `cv::projectPoints(points_in_vehicle, rvec = Rodrigues(R), tvec = t, K, dist)` gives rigcal's pixels.
pub fn opencv_yaml(camera: &ExportSensor, k: &CameraIntrinsics) -> String {
    let mut s = String::from("%YAML:1.0\n---\n");
    let _ = writeln!(
        s,
        "# rigcal calibration of camera {:?}: pixel (0, 0) is the centre of the top-left pixel (OpenCV's convention).",
        camera.name
    );
    not_calibrated_comment(&mut s, camera);
    let _ = writeln!(s, "image_width: {}", k.width_px);
    let _ = writeln!(s, "image_height: {}", k.height_px);
    opencv_matrix(&mut s, "camera_matrix", 3, 3, &k.camera_matrix());
    s.push_str("# k1, k2, p1, p2, k3\n");
    opencv_matrix(
        &mut s,
        "distortion_coefficients",
        1,
        5,
        &k.pinhole.distortion,
    );
    s.push_str(
        "# Points of the vehicle frame (base_link) into the optical frame (x right, y down, z forward).\n",
    );
    opencv_matrix(
        &mut s,
        "optical_from_vehicle",
        4,
        4,
        &row_major_4x4(&crate::pinhole::optical_from_vehicle(
            &camera.vehicle_from_sensor,
        )),
    );
    s
}

/// Row-major 4×4 of a rigid transform.
fn row_major_4x4(t: &RigidTransform) -> [f64; 16] {
    let r = t.rotation;
    let p = t.translation;
    [
        r.x_axis.x, r.y_axis.x, r.z_axis.x, p.x, //
        r.x_axis.y, r.y_axis.y, r.z_axis.y, p.y, //
        r.x_axis.z, r.y_axis.z, r.z_axis.z, p.z, //
        0.0, 0.0, 0.0, 1.0,
    ]
}

fn ros_matrix(s: &mut String, name: &str, rows: usize, cols: usize, data: &[f64]) {
    let _ = write!(
        s,
        "{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{}]\n",
        fmt_list(data)
    );
}

/// `<camera>.camera_info.yaml`: the YAML of ROS `camera_calibration_parsers` (what `camera_info_manager` loads
/// from a `camera_info_url`), `plumb_bob` distortion, identity rectification, `P = [K | 0]`.
pub fn camera_info_yaml(camera: &ExportSensor, k: &CameraIntrinsics) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# rigcal calibration of camera {:?} (ROS camera_info; frame_id {}).",
        camera.name,
        camera.optical_frame()
    );
    not_calibrated_comment(&mut s, camera);
    let _ = writeln!(s, "image_width: {}", k.width_px);
    let _ = writeln!(s, "image_height: {}", k.height_px);
    let _ = writeln!(s, "camera_name: {}", yaml_str(&camera.name));
    ros_matrix(&mut s, "camera_matrix", 3, 3, &k.camera_matrix());
    s.push_str("distortion_model: plumb_bob\n");
    ros_matrix(
        &mut s,
        "distortion_coefficients",
        1,
        5,
        &k.pinhole.distortion,
    );
    ros_matrix(
        &mut s,
        "rectification_matrix",
        3,
        3,
        &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    );
    ros_matrix(&mut s, "projection_matrix", 3, 4, &k.projection_matrix());
    s
}

#[cfg(test)]
mod tests;
