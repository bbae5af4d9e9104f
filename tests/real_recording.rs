//! A real recording as a user makes one (docs/real-rig.md): generate a tiny dataset, strip its truth, then
//! solve, verify and export it through the binary — plus the committed example `datasets/real-paper`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use yaml_rust2::{Yaml, YamlLoader};

fn rigcal(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rigcal"))
        .args(args)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn float(y: &Yaml) -> f64 {
    match y {
        Yaml::Real(s) => s.parse().unwrap(),
        other => panic!("expected a YAML float, got {other:?}"),
    }
}

fn yaml(path: &Path) -> Yaml {
    let t = std::fs::read_to_string(path).unwrap();
    let t = t.strip_prefix("%YAML:1.0\n").unwrap_or(&t);
    YamlLoader::load_from_str(t).unwrap().remove(0)
}

fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(files_under(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// The residual row whose name contains `what`.
fn residual<'a>(report: &'a serde_json::Value, what: &str) -> &'a serde_json::Value {
    report["residuals"]
        .as_array()
        .unwrap()
        .iter()
        .find(|g| g["group"].as_str().unwrap().contains(what))
        .unwrap_or_else(|| panic!("no residual row {what:?} in {}", report["residuals"]))
}

#[test]
fn stripped_dataset_solves_verifies_without_truth_and_exports() {
    let tmp = tempfile::tempdir().unwrap();
    let generated = tmp.path().join("generated");
    let real = tmp.path().join("real");
    let (g, r) = (generated.to_str().unwrap(), real.to_str().unwrap());
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--ideal",
        "--quiet",
        "--out",
        g,
    ]);
    assert!(o.status.success(), "{}", text(&o));

    // Strip: only what a real rig records is left.
    let o = rigcal(&["dataset", "strip-truth", g, r]);
    assert!(o.status.success(), "{}", text(&o));
    let manifest = json(&real.join("manifest.json"));
    for gone in ["ground_truth", "scenario"] {
        assert!(manifest.get(gone).is_none(), "manifest still has {gone}");
    }
    assert!(manifest["seed"].is_null());
    let files = files_under(&real);
    for f in &files {
        let name = f.file_name().unwrap().to_str().unwrap();
        assert!(
            [".pcd", ".png", ".json"].iter().any(|e| name.ends_with(e)) && name != "labels.json",
            "{} left in the stripped dataset",
            f.display()
        );
        if name.ends_with(".pcd") {
            let bytes = std::fs::read(f).unwrap();
            let end = bytes
                .windows(5)
                .position(|w| w == b"DATA ")
                .expect("a PCD header");
            let header = String::from_utf8_lossy(&bytes[..end]);
            assert!(!header.contains("target"), "{}: {header}", f.display());
        }
    }
    assert_eq!(
        files
            .iter()
            .filter(|f| f.extension().unwrap() == "png")
            .count(),
        8
    );
    // A second strip into the same place is refused, naming the directory.
    let o = rigcal(&["dataset", "strip-truth", g, r]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--overwrite"), "{}", text(&o));

    // Solve both: the solver reads nothing the strip removed, so the calibrations agree exactly.
    for d in [g, r] {
        let o = rigcal(&["solve", d]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let cal_real = json(&real.join("calibration.json"));
    assert_eq!(
        cal_real["sensors"],
        json(&generated.join("calibration.json"))["sensors"]
    );

    // Verify says plainly there is no truth, gives residuals, and exits 0.
    let o = rigcal(&["verify", r]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("No ground truth"), "{stdout}");
    assert!(stdout.contains("no PASS/FAIL verdict"), "{stdout}");
    assert!(!stdout.contains("Verdict"), "{stdout}");
    assert!(stdout.contains("## Residuals"), "{stdout}");
    let report = json(&real.join("verify/report.json"));
    assert_eq!(report["has_ground_truth"], false);
    assert!(report["sensors"].as_array().unwrap().is_empty());
    // The lidar-on-camera pictures of the board frames, with the calibration.
    let pictures = report["pictures"].as_array().unwrap();
    assert_eq!(pictures.len(), 3, "{pictures:?}");
    for p in pictures {
        let img = image::open(p.as_str().unwrap()).unwrap();
        assert_eq!((img.width(), img.height()), (720, 576));
    }
    let corners = residual(&report, "detected corners");
    assert_eq!(corners["count"], 105);
    // Step 3's boards carry its single-image board heading (several degrees off at 4.5–8.5 m): 0.25 px on
    // noise-free data; a lidar or camera pose centimetres or a degree off gives pixels.
    assert!(corners["rms"].as_f64().unwrap() < 0.5, "{corners}");
    for lidar in ["lidar_left", "lidar_right"] {
        let r = residual(&report, &format!("{lidar} step 1"));
        assert!(r["rms"].as_f64().unwrap() < 0.05, "{r}");
    }

    // Export, and read the files back against calibration.json.
    let out = tmp.path().join("export");
    let o = rigcal(&["export", r, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let camera = cal_real["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "camera")
        .unwrap();
    let tf = yaml(&out.join("tf_static.yaml"));
    let link = tf["transforms"]
        .as_vec()
        .unwrap()
        .iter()
        .find(|t| t["child_frame_id"].as_str() == Some("camera_link"))
        .unwrap();
    assert_eq!(link["header"]["frame_id"].as_str(), Some("base_link"));
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        assert_eq!(
            float(&link["transform"]["translation"][*axis]),
            camera["translation_m"][i].as_f64().unwrap()
        );
    }
    let fx = camera["fx_px"].as_f64().unwrap();
    let cv = yaml(&out.join("camera.opencv.yaml"));
    assert_eq!(float(&cv["camera_matrix"]["data"][0]), fx);
    let info = yaml(&out.join("camera.camera_info.yaml"));
    assert_eq!(float(&info["projection_matrix"]["data"][0]), fx);
    let urdf = std::fs::read_to_string(out.join("rig.urdf")).unwrap();
    assert!(roxmltree::Document::parse(&urdf).is_ok());

    // The joint refinement: its residual groups and 1σ are reported, its principal point exported.
    let joint = tmp.path().join("joint.json");
    let j = joint.to_str().unwrap();
    let o = rigcal(&["solve", r, "--method", "joint", "--out", j]);
    assert!(o.status.success(), "{}", text(&o));
    let vj = tmp.path().join("verify-joint");
    let o = rigcal(&[
        "verify",
        r,
        "--calibration",
        j,
        "--out",
        vj.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("Reported 1σ"),
        "{}",
        text(&o)
    );
    let report = json(&vj.join("report.json"));
    assert!(
        residual(&report, "joint: chessboard corners")["rms"]
            .as_f64()
            .unwrap()
            < 0.1
    );
    assert!(
        report["uncertainty"]["camera"]["rotation_deg"][0]
            .as_f64()
            .unwrap()
            > 0.0
    );
    let out_joint = tmp.path().join("export-joint");
    let o = rigcal(&[
        "export",
        r,
        "--calibration",
        j,
        "--out",
        out_joint.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let pp = json(&joint)["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "camera")
        .unwrap()["principal_point_px"]
        .clone();
    let info = yaml(&out_joint.join("camera.camera_info.yaml"));
    assert_eq!(
        float(&info["camera_matrix"]["data"][2]),
        pp[0].as_f64().unwrap()
    );
    assert_eq!(
        float(&info["camera_matrix"]["data"][5]),
        pp[1].as_f64().unwrap()
    );

    // Bad input is named by file and field.
    let mut m = manifest.clone();
    m["nominal"]["ground_height_m"] = serde_json::json!("zero");
    std::fs::write(real.join("manifest.json"), m.to_string()).unwrap();
    let o = rigcal(&["solve", r]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("manifest.json") && err.contains("nominal.ground_height_m"),
        "{err}"
    );
}

#[test]
fn committed_real_recording_example_has_no_truth_and_calibrates() {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/real-paper");
    let ds = rigcal::dataset::RecordedDataset::open(&example).unwrap();
    assert!(!ds.has_ground_truth);
    assert_eq!(ds.frames.len(), ds.capture_log.frames.len());
    for f in files_under(&example) {
        let name = f.file_name().unwrap().to_str().unwrap();
        assert!(
            ![
                "labels.json",
                "camera.exr",
                "targets.glb",
                "scene_static.glb",
                "calibration.json"
            ]
            .contains(&name),
            "{} is committed",
            f.display()
        );
    }
    let tmp = tempfile::tempdir().unwrap();
    let cal = tmp.path().join("calibration.json");
    let o = rigcal(&[
        "solve",
        example.to_str().unwrap(),
        "--out",
        cal.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = rigcal(&[
        "verify",
        example.to_str().unwrap(),
        "--calibration",
        cal.to_str().unwrap(),
        "--out",
        tmp.path().join("verify").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("No ground truth"));
}

/// PCL marks a beam without a return by NaN coordinates: such points are left out of the solve and counted
/// in its report, and the calibration does not move (< 0.03° with every 10th point at NaN).
#[test]
fn nan_points_are_no_returns_counted_and_left_out() {
    let tmp = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/real-paper");
    let clean = tmp.path().join("clean");
    let holed = tmp.path().join("holed");
    for d in [&clean, &holed] {
        for f in files_under(&src) {
            let dst = d.join(f.strip_prefix(&src).unwrap());
            std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
            std::fs::copy(&f, &dst).unwrap();
        }
    }
    // Binary PCD, 34-byte records with x first: every 10th point's x becomes NaN.
    let (mut marked, mut scans) = (0, 0);
    for f in files_under(&holed.join("frames")) {
        if f.file_name().unwrap() != "lidar_left.pcd" {
            continue;
        }
        scans += 1;
        let mut bytes = std::fs::read(&f).unwrap();
        let header = b"DATA binary\n";
        let start = bytes
            .windows(header.len())
            .position(|w| w == header)
            .unwrap()
            + header.len();
        let n = (bytes.len() - start) / 34;
        for i in (0..n).step_by(10) {
            bytes[start + 34 * i..start + 34 * i + 4].copy_from_slice(&f32::NAN.to_le_bytes());
            marked += 1;
        }
        std::fs::write(&f, bytes).unwrap();
    }
    assert!(marked > 1000, "{marked}");
    for d in [&clean, &holed] {
        let o = rigcal(&["solve", d.to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let (c, h) = (
        json(&clean.join("calibration.json")),
        json(&holed.join("calibration.json")),
    );
    let counted: Vec<&serde_json::Value> = h["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["warning"] == "no_return_points")
        .collect();
    assert_eq!(counted.len(), 1, "{}", h["warnings"]);
    assert_eq!(counted[0]["sensor"], "lidar_left");
    assert_eq!(counted[0]["points"], marked);
    assert_eq!(counted[0]["frames"], scans);
    assert!(!c["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w["warning"] == "no_return_points"));
    // A tenth fewer points of each target: the rotation moves by its noise, not by 0.2°.
    let rot = |cal: &serde_json::Value, axis: usize| {
        cal["sensors"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == "lidar_left")
            .unwrap()["rotation_deg"][axis]
            .as_f64()
            .unwrap()
    };
    for axis in 0..3 {
        let moved = (rot(&h, axis) - rot(&c, axis)).abs();
        assert!(moved < 0.03, "axis {axis} moved {moved}°");
    }
}
