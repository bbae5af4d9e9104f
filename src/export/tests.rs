//! Round trips: every exported file is read back with an independent reader (yaml-rust2, roxmltree, the URDF
//! spec's rpy formula) and compared with the calibration it was written from.

use super::*;
use crate::geometry::{rotation_from_rpy, PoseDeg};
use crate::pinhole::Intrinsics;
use crate::verify::CalibratedSensor;
use yaml_rust2::{Yaml, YamlLoader};

/// The `small` preset's nominal rig (two lidars, one camera).
fn nominal() -> crate::rig::RigDescription {
    let loaded = crate::scenario::LoadedScenario::load("small").unwrap();
    crate::generate::manifest_for(&loaded.scenario, &Default::default()).nominal
}

/// A calibration with large, distinct angles (so a wrong Euler order shows) and, for the camera, estimated
/// intrinsics unless `camera_intrinsics` is false.
fn calibration(camera_intrinsics: bool) -> CalibrationFile {
    let sensor = |name: &str, t: [f64; 3], r: [f64; 3]| CalibratedSensor {
        name: name.into(),
        translation_m: t,
        rotation_deg: r,
        calibrated: true,
        ..Default::default()
    };
    let mut camera = sensor("camera", [1.9, 0.01, 1.55], [10.0, -20.0, 30.0]);
    if camera_intrinsics {
        camera.fx_px = Some(912.345_678_901_234_5);
        camera.fy_px = Some(972.1 + 1e-9);
        camera.principal_point_px = Some([361.25, 286.0 + 1.0 / 3.0]);
        camera.distortion = Some([-0.21, 0.043, 1.5e-4, -2.0e-5, 1e-7]);
    }
    CalibrationFile {
        sensors: vec![
            sensor(
                "lidar_left",
                [3.55, 0.8, 0.5],
                [0.7773, 1.3961, 42.591_500_000_000_01],
            ),
            sensor("lidar_right", [3.55, -0.8, 0.5], [-35.0, 60.0, -120.0]),
            camera,
        ],
        relative: Vec::new(),
        gauge: None,
        warnings: Vec::new(),
    }
}

fn rig(camera_intrinsics: bool) -> ExportRig {
    ExportRig::new(
        &calibration(camera_intrinsics),
        &nominal(),
        Path::new("calibration.json"),
        false,
    )
    .unwrap()
}

fn real(y: &Yaml) -> f64 {
    match y {
        Yaml::Real(s) => s.parse().unwrap(),
        other => panic!("expected a YAML float, got {other:?}"),
    }
}

fn int(y: &Yaml) -> i64 {
    y.as_i64()
        .unwrap_or_else(|| panic!("expected an int, got {y:?}"))
}

fn reals(y: &Yaml) -> Vec<f64> {
    y.as_vec().unwrap().iter().map(real).collect()
}

fn load_yaml(text: &str) -> Yaml {
    let mut docs = YamlLoader::load_from_str(text).unwrap();
    assert_eq!(docs.len(), 1);
    docs.remove(0)
}

/// OpenCV writes `%YAML:1.0`, which is not a YAML 1.2 directive (`%YAML 1.0`); a generic reader sees the
/// document once the header line is dropped, and ignores the `!!opencv-matrix` tags of the mappings.
fn load_opencv(text: &str) -> Yaml {
    let body = text
        .strip_prefix("%YAML:1.0\n")
        .expect("OpenCV's FileStorage header");
    load_yaml(body)
}

fn rotation_error(a: &DMat3, b: &DMat3) -> f64 {
    (*a - *b)
        .to_cols_array()
        .iter()
        .fold(0.0, |m, v| m.max(v.abs()))
}

#[test]
fn numbers_round_trip_and_always_read_as_floats() {
    for v in [
        0.0,
        -0.0,
        1.0,
        -2.0,
        0.1 + 0.2,
        std::f64::consts::PI,
        1e-7,
        -2.5e20,
        912.345_678_901_234_5,
        f64::MIN_POSITIVE,
        f64::MAX,
        123_456_789_012.0,
    ] {
        let s = fmt_f64(v);
        assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
        // A YAML 1.1 float (PyYAML's resolver) needs a '.' and a signed exponent.
        assert!(s.contains('.'), "{s}");
        if let Some((_, e)) = s.split_once('e') {
            assert!(e.starts_with('+') || e.starts_with('-'), "{s}");
        }
        let y = load_yaml(&format!("v: {s}"));
        assert_eq!(real(&y["v"]).to_bits(), v.to_bits(), "{s}");
    }
    assert_eq!(fmt_f64(1e-7), "1.0e-7");
    assert_eq!(fmt_f64(-2.5e20), "-2.5e+20");
}

#[test]
fn tf_static_reads_back_as_the_calibration() {
    let rig = rig(true);
    let y = load_yaml(&tf_static_yaml(&rig));
    let list = y["transforms"].as_vec().unwrap();
    // Three sensor links under base_link, plus the camera's optical frame under its link.
    assert_eq!(list.len(), 4);
    let mut read = std::collections::BTreeMap::new();
    for t in list {
        assert_eq!(int(&t["header"]["stamp"]["sec"]), 0);
        assert_eq!(int(&t["header"]["stamp"]["nanosec"]), 0);
        let parent = t["header"]["frame_id"].as_str().unwrap().to_string();
        let child = t["child_frame_id"].as_str().unwrap().to_string();
        let tr = &t["transform"]["translation"];
        let ro = &t["transform"]["rotation"];
        let q = DQuat::from_xyzw(
            real(&ro["x"]),
            real(&ro["y"]),
            real(&ro["z"]),
            real(&ro["w"]),
        );
        assert!((q.length() - 1.0).abs() < 1e-15);
        let p = DVec3::new(real(&tr["x"]), real(&tr["y"]), real(&tr["z"]));
        read.insert(child, (parent, RigidTransform::new(DMat3::from_quat(q), p)));
    }
    for s in &calibration(true).sensors {
        let (parent, t) = &read[&format!("{}_link", s.name)];
        assert_eq!(parent, BASE_FRAME);
        // Translations are written as they are.
        assert_eq!(t.translation.to_array(), s.translation_m);
        let want = rotation_from_rpy(
            s.rotation_deg[0].to_radians(),
            s.rotation_deg[1].to_radians(),
            s.rotation_deg[2].to_radians(),
        );
        assert!(rotation_error(&t.rotation, &want) < 1e-15, "{}", s.name);
    }
    // camera_link → camera_optical_frame is REP-103's optical rotation: optical z along body x, x along −y.
    let (parent, t) = &read["camera_optical_frame"];
    assert_eq!(parent, "camera_link");
    assert_eq!(t.translation, DVec3::ZERO);
    assert!(rotation_error(&t.rotation, &BODY_FROM_OPTICAL) < 1e-15);
    assert!((t.rotation * DVec3::Z - DVec3::X).length() < 1e-15);
    assert!((t.rotation * DVec3::X + DVec3::Y).length() < 1e-15);
}

/// urdfdom_headers' `Rotation::setFromRPY` (urdf_model/pose.h), the reference reader's formula, transcribed.
fn urdfdom_quaternion(roll: f64, pitch: f64, yaw: f64) -> DQuat {
    let (phi, the, psi) = (roll / 2.0, pitch / 2.0, yaw / 2.0);
    DQuat::from_xyzw(
        phi.sin() * the.cos() * psi.cos() - phi.cos() * the.sin() * psi.sin(),
        phi.cos() * the.sin() * psi.cos() + phi.sin() * the.cos() * psi.sin(),
        phi.cos() * the.cos() * psi.sin() - phi.sin() * the.sin() * psi.cos(),
        phi.cos() * the.cos() * psi.cos() + phi.sin() * the.sin() * psi.sin(),
    )
}

#[test]
fn urdf_rpy_is_rz_ry_rx_and_reads_back_as_the_calibration() {
    let text = urdf(&rig(true));
    let doc = roxmltree::Document::parse(&text).unwrap();
    let robot = doc.root_element();
    assert_eq!(robot.tag_name().name(), "robot");
    let links: Vec<&str> = robot
        .children()
        .filter(|n| n.has_tag_name("link"))
        .map(|n| n.attribute("name").unwrap())
        .collect();
    assert_eq!(
        links,
        [
            "base_link",
            "lidar_left_link",
            "lidar_right_link",
            "camera_link",
            "camera_optical_frame"
        ]
    );
    let mut joints = std::collections::BTreeMap::new();
    let mut names = Vec::new();
    for j in robot.children().filter(|n| n.has_tag_name("joint")) {
        assert_eq!(j.attribute("type"), Some("fixed"));
        names.push(j.attribute("name").unwrap().to_string());
        let child_of = |tag: &str| {
            j.children()
                .find(|n| n.has_tag_name(tag))
                .unwrap_or_else(|| panic!("joint without <{tag}>"))
        };
        let parent = child_of("parent").attribute("link").unwrap().to_string();
        let child = child_of("child").attribute("link").unwrap().to_string();
        let origin = child_of("origin");
        let nums = |a: &str| -> Vec<f64> {
            origin
                .attribute(a)
                .unwrap()
                .split_whitespace()
                .map(|v| v.parse().unwrap())
                .collect()
        };
        joints.insert(child, (parent, nums("xyz"), nums("rpy")));
    }
    assert_eq!(
        names,
        [
            "lidar_left_joint",
            "lidar_right_joint",
            "camera_joint",
            "camera_optical_joint"
        ]
    );
    for s in &calibration(true).sensors {
        let (parent, xyz, rpy) = &joints[&format!("{}_link", s.name)];
        assert_eq!(parent, BASE_FRAME);
        assert_eq!(xyz.as_slice(), s.translation_m.as_slice());
        let urdf_rotation = DMat3::from_quat(urdfdom_quaternion(rpy[0], rpy[1], rpy[2]));
        let ours = rotation_from_rpy(
            s.rotation_deg[0].to_radians(),
            s.rotation_deg[1].to_radians(),
            s.rotation_deg[2].to_radians(),
        );
        assert!(
            rotation_error(&urdf_rotation, &ours) < 1e-14,
            "{}: URDF {rpy:?}",
            s.name
        );
    }
    // The optical joint is the familiar rpy = (−π/2, 0, −π/2).
    let (parent, xyz, rpy) = &joints["camera_optical_frame"];
    assert_eq!(parent, "camera_link");
    assert_eq!(xyz.as_slice(), [0.0; 3].as_slice());
    let half_pi = std::f64::consts::FRAC_PI_2;
    assert_eq!(rpy.as_slice(), [-half_pi, 0.0, -half_pi].as_slice());
    assert!(text.contains("rpy=\"-1.5707963267948966 0.0 -1.5707963267948966\""));
}

#[test]
fn opencv_yaml_reads_back_and_projects_like_rigcal() {
    let rig = rig(true);
    let (cam, k) = rig.cameras().next().unwrap();
    let text = opencv_yaml(cam, k);
    assert!(text.starts_with("%YAML:1.0\n---\n"));
    assert!(text.contains("camera_matrix: !!opencv-matrix\n"));
    let y = load_opencv(&text);
    assert_eq!(int(&y["image_width"]), 720);
    assert_eq!(int(&y["image_height"]), 576);
    let m = &y["camera_matrix"];
    assert_eq!((int(&m["rows"]), int(&m["cols"])), (3, 3));
    assert_eq!(m["dt"].as_str(), Some("d"));
    let kk = reals(&m["data"]);
    let c = &calibration(true).sensors[2];
    assert_eq!(kk[0], c.fx_px.unwrap());
    assert_eq!(kk[4], c.fy_px.unwrap());
    assert_eq!([kk[2], kk[5]], c.principal_point_px.unwrap());
    assert_eq!(
        [kk[1], kk[3], kk[6], kk[7], kk[8]],
        [0.0, 0.0, 0.0, 0.0, 1.0]
    );
    let d = &y["distortion_coefficients"];
    assert_eq!((int(&d["rows"]), int(&d["cols"])), (1, 5));
    assert_eq!(reals(&d["data"]), c.distortion.unwrap());
    // optical_from_vehicle and K as OpenCV's projectPoints uses them reproduce rigcal's projection.
    let t = &y["optical_from_vehicle"];
    assert_eq!((int(&t["rows"]), int(&t["cols"])), (4, 4));
    let m4 = reals(&t["data"]);
    assert_eq!(&m4[12..], &[0.0, 0.0, 0.0, 1.0]);
    let rigcal_k = Intrinsics {
        fx: kk[0],
        fy: kk[4],
        cx: kk[2],
        cy: kk[5],
        distortion: c.distortion.unwrap(),
    };
    let pose = PoseDeg {
        translation_m: c.translation_m,
        rotation_deg: c.rotation_deg,
    }
    .to_transform();
    for p in [DVec3::new(8.0, 1.0, 0.5), DVec3::new(12.0, -2.5, 2.0)] {
        let want = rigcal_k.project_vehicle(&pose, p).unwrap();
        let o = [0, 1, 2]
            .map(|r| m4[4 * r] * p.x + m4[4 * r + 1] * p.y + m4[4 * r + 2] * p.z + m4[4 * r + 3]);
        let (xd, yd) = rigcal_k.distort(o[0] / o[2], o[1] / o[2]);
        let got = [kk[0] * xd + kk[2], kk[4] * yd + kk[5]];
        assert!(
            (got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9,
            "{got:?} vs {want:?}"
        );
    }
}

#[test]
fn camera_info_yaml_reads_back() {
    let rig = rig(true);
    let (cam, k) = rig.cameras().next().unwrap();
    let y = load_yaml(&camera_info_yaml(cam, k));
    assert_eq!(int(&y["image_width"]), 720);
    assert_eq!(int(&y["image_height"]), 576);
    assert_eq!(y["camera_name"].as_str(), Some("camera"));
    assert_eq!(y["distortion_model"].as_str(), Some("plumb_bob"));
    let mat = |name: &str, rows: i64, cols: i64| {
        let m = &y[name];
        assert_eq!((int(&m["rows"]), int(&m["cols"])), (rows, cols), "{name}");
        reals(&m["data"])
    };
    assert_eq!(mat("camera_matrix", 3, 3), k.camera_matrix());
    assert_eq!(mat("distortion_coefficients", 1, 5), k.pinhole.distortion);
    assert_eq!(
        mat("rectification_matrix", 3, 3),
        [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    );
    let p = mat("projection_matrix", 3, 4);
    assert_eq!(p, k.projection_matrix());
    assert_eq!(
        [p[0], p[2], p[5], p[6]],
        [k.pinhole.fx, k.pinhole.cx, k.pinhole.fy, k.pinhole.cy]
    );
}

#[test]
fn intrinsics_not_estimated_are_the_camera_models() {
    let n = nominal();
    let model = n
        .sensors
        .iter()
        .find(|s| s.name == "camera")
        .and_then(|s| s.camera.clone())
        .unwrap();
    let k = *rig(false).cameras().next().unwrap().1;
    assert_eq!((k.pinhole.fx, k.pinhole.fy), (model.fx_px(), model.fy_px()));
    assert_eq!([k.pinhole.cx, k.pinhole.cy], model.principal_point_px);
    assert_eq!(k.pinhole.distortion, model.distortion);
    assert_eq!((k.width_px, k.height_px), (model.width_px, model.height_px));
    // Estimated values win.
    let k = *rig(true).cameras().next().unwrap().1;
    assert_eq!(k.pinhole.fx, 912.345_678_901_234_5);
    assert_eq!(k.pinhole.distortion[0], -0.21);
}

#[test]
fn a_calibration_that_does_not_match_the_rig_names_the_field() {
    let mut c = calibration(true);
    c.sensors.remove(1);
    let e = ExportRig::new(&c, &nominal(), Path::new("cal.json"), false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cal.json") && e.contains("`sensors`") && e.contains("lidar_right"),
        "{e}"
    );
    let mut c = calibration(true);
    c.sensors[1].name = "lidar_middle".into();
    let e = ExportRig::new(&c, &nominal(), Path::new("cal.json"), false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("sensors[1].name") && e.contains("lidar_middle"),
        "{e}"
    );
    let mut c = calibration(true);
    c.sensors[2].fx_px = Some(-1.0);
    let e = ExportRig::new(&c, &nominal(), Path::new("cal.json"), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("sensors[2].fx_px"), "{e}");
}

#[test]
fn write_all_writes_every_file() {
    let dir = tempfile::tempdir().unwrap();
    let written = rig(true).write_all(dir.path()).unwrap();
    let names: Vec<String> = written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "tf_static.yaml",
            "rig.urdf",
            "camera.opencv.yaml",
            "camera.camera_info.yaml"
        ]
    );
    for p in &written {
        assert!(std::fs::metadata(p).unwrap().len() > 100, "{}", p.display());
    }
}

#[test]
fn a_sensor_not_calibrated_is_refused_unless_allowed_and_then_marked_in_every_file() {
    let mut c = calibration(true);
    c.sensors[2].calibrated = false;
    c.sensors[2].not_calibrated = vec!["camera (steps 3–4): no board found".into()];
    let e = ExportRig::new(&c, &nominal(), Path::new("cal.json"), false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cal.json")
            && e.contains("camera not calibrated")
            && e.contains("no board found")
            && e.contains("--allow-uncalibrated"),
        "{e}"
    );
    let rig = ExportRig::new(&c, &nominal(), Path::new("cal.json"), true).unwrap();
    let names: Vec<&str> = rig.uncalibrated().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["camera"]);
    let dir = tempfile::tempdir().unwrap();
    for p in rig.write_all(dir.path()).unwrap() {
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(
            text.contains("NOT CALIBRATED: camera"),
            "{} does not say the camera is not calibrated",
            p.display()
        );
        assert!(!text.contains("NOT CALIBRATED: lidar"), "{}", p.display());
    }
    // The files still parse: the marks are comments.
    let tf = tf_static_yaml(&rig);
    let docs = YamlLoader::load_from_str(&tf).unwrap();
    assert_eq!(docs[0]["transforms"].as_vec().unwrap().len(), 4);
    // A calibrated rig carries no mark.
    assert!(!tf_static_yaml(&rig_of(&calibration(true))).contains("NOT CALIBRATED"));
}

#[test]
fn a_translation_the_nominal_stands_in_for_is_refused_unless_allowed_and_then_marked_in_every_file()
{
    let mut c = calibration(true);
    c.sensors[0].from_nominal = vec!["translation_m".into()];
    let e = ExportRig::new(&c, &nominal(), Path::new("cal.json"), false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cal.json")
            && e.contains("lidar_left's translation_m")
            && e.contains("--allow-uncalibrated"),
        "{e}"
    );
    let rig = ExportRig::new(&c, &nominal(), Path::new("cal.json"), true).unwrap();
    let names: Vec<&str> = rig.with_nominal_fields().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["lidar_left"]);
    assert_eq!(rig.uncalibrated().count(), 0);
    let dir = tempfile::tempdir().unwrap();
    let mut marked = 0;
    for p in rig.write_all(dir.path()).unwrap() {
        let text = std::fs::read_to_string(&p).unwrap();
        // Camera files carry only the camera's marks; the frame tree carries every sensor's.
        if text.contains("NOMINAL, NOT ESTIMATED: lidar_left translation_m") {
            marked += 1;
        }
        assert!(
            !text.contains("NOMINAL, NOT ESTIMATED: camera"),
            "{}",
            p.display()
        );
    }
    assert!(marked >= 2, "tf_static and the URDF mark it: {marked}");
    let tf = tf_static_yaml(&rig);
    assert_eq!(
        YamlLoader::load_from_str(&tf).unwrap()[0]["transforms"]
            .as_vec()
            .unwrap()
            .len(),
        4
    );
}

fn rig_of(c: &CalibrationFile) -> ExportRig {
    ExportRig::new(c, &nominal(), Path::new("calibration.json"), false).unwrap()
}
