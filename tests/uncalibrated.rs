//! A result is either calibrated or marked as not (README, "Calibrated or not"): through the binary, on the `small` preset, a
//! lidar's nominal yaw 22° off still calibrates (the yaw search, `solve::yaw_search`), and the solve never exits
//! 0 with a sensor left at its nominal — a lidar's nominal yaw 40° off, a lidar that sees none of its targets, a
//! camera that sees no board — and `verify` and `export` say so. Returns found 1.3 m from where a placement is
//! logged are not associated with it: reported, and not fitted.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rigcal::dataset::pcd;

/// `rigcal solve` wrote a calibration in which a sensor is not calibrated.
const NOT_CALIBRATED: i32 = rigcal::solve::EXIT_NOT_CALIBRATED as i32;

fn rigcal(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rigcal"))
        .args(args)
        .output()
        .expect("the rigcal binary runs")
}

fn text(o: &Output) -> String {
    format!(
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        let to = dst.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), &to).unwrap();
        }
    }
}

fn frames(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

/// `(calibrated, reasons)` of `name` in `dir/calibration.json`.
fn calibrated(dir: &Path, name: &str) -> (bool, String) {
    let c = json(&dir.join("calibration.json"));
    let s = c["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("{name} missing from the calibration"))
        .clone();
    (
        s["calibrated"].as_bool().expect("`calibrated` is written"),
        s["not_calibrated"].to_string(),
    )
}

/// Solves `dir` and checks that exactly `uncalibrated` are marked not calibrated, each with a reason
/// containing the matching fragment, that the exit code says so, and that verify and export follow.
fn solve_expecting(dir: &Path, uncalibrated: &[(&str, &str)]) {
    let d = dir.to_str().unwrap();
    let o = rigcal(&["solve", d]);
    assert_eq!(o.status.code(), Some(NOT_CALIBRATED), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    for name in ["lidar_left", "lidar_right", "camera"] {
        let (ok, why) = calibrated(dir, name);
        match uncalibrated.iter().find(|(n, _)| *n == name) {
            Some((_, fragment)) => {
                assert!(!ok, "{name} is marked calibrated: {}", text(&o));
                assert!(why.contains(fragment), "{name}: reasons {why}");
                assert!(
                    err.contains(&format!("{name} is NOT calibrated")),
                    "{}",
                    text(&o)
                );
            }
            None => assert!(ok, "{name} is marked not calibrated: {why}"),
        }
    }
    // verify: not measured against the truth, listed as not calibrated, and a FAIL.
    let o = rigcal(&["verify", d]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let report = json(&dir.join("verify/report.json"));
    for (name, _) in uncalibrated {
        assert!(
            report["not_calibrated"].get(name).is_some(),
            "{name}: {}",
            report["not_calibrated"]
        );
        assert!(
            report["sensors"]
                .as_array()
                .unwrap()
                .iter()
                .all(|s| s["name"] != *name),
            "{name} was measured against the truth"
        );
        let md = std::fs::read_to_string(dir.join("verify/report.md")).unwrap();
        assert!(md.contains("## Not calibrated") && md.contains(&format!("| {name} |")));
    }
    // export: refused, then allowed and named.
    let out = dir.join("export");
    let o = rigcal(&["export", d, "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--allow-uncalibrated"),
        "{}",
        text(&o)
    );
    assert!(
        !out.join("tf_static.yaml").exists(),
        "a refused export wrote files"
    );
    let o = rigcal(&[
        "export",
        d,
        "--out",
        out.to_str().unwrap(),
        "--allow-uncalibrated",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let tf = std::fs::read_to_string(out.join("tf_static.yaml")).unwrap();
    for (name, _) in uncalibrated {
        assert!(
            String::from_utf8_lossy(&o.stdout).contains(&format!("{name} is NOT calibrated")),
            "{}",
            text(&o)
        );
        assert!(tf.contains(&format!("NOT CALIBRATED: {name}")), "{tf}");
    }
}

#[test]
fn the_solve_never_exits_0_with_a_sensor_at_its_nominal() {
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("small");
    let b = base.to_str().unwrap();
    let o = rigcal(&["generate", "--scenario", "small", "--quiet", "--out", b]);
    assert!(o.status.success(), "{}", text(&o));
    for f in frames(&base) {
        // Not read by the solve; smaller copies.
        let _ = std::fs::remove_file(f.join("camera.exr"));
        let _ = std::fs::remove_file(f.join("targets.glb"));
    }

    // The untouched dataset calibrates: exit 0, every sensor calibrated (what the cases below are told apart from).
    let o = rigcal(&["solve", b]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    for name in ["lidar_left", "lidar_right", "camera"] {
        assert!(calibrated(&base, name).0, "{name}: {}", text(&o));
    }
    // `exact` calibrates the same sensors but estimates no translation: it says the nominal stands in (exit 4),
    // and export will not pass the taped translations off as a result unless told.
    let exact = tmp.path().join("exact.json");
    let x = exact.to_str().unwrap();
    let o = rigcal(&["solve", b, "--method", "exact", "--out", x]);
    assert_eq!(
        o.status.code(),
        Some(i32::from(rigcal::solve::EXIT_NOMINAL_STANDS_IN)),
        "{}",
        text(&o)
    );
    assert!(
        text(&o).contains("lidar_left's translation_m is the nominal"),
        "{}",
        text(&o)
    );
    for s in json(&exact)["sensors"].as_array().unwrap() {
        assert_eq!(s["calibrated"], true, "{s}");
        assert_eq!(s["from_nominal"][0], "translation_m", "{s}");
    }
    let out = tmp.path().join("export-exact");
    let o = rigcal(&[
        "export",
        b,
        "--calibration",
        x,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("--allow-uncalibrated") && !out.exists(),
        "{}",
        text(&o)
    );

    let yaw_of = |dir: &Path, name: &str| {
        json(&dir.join("calibration.json"))["sensors"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == name)
            .unwrap()["rotation_deg"][2]
            .as_f64()
            .unwrap()
    };
    let turned = |name: &str, by_deg: f64| {
        let dir = tmp.path().join(format!("{name}-yaw{by_deg}"));
        copy_dir(&base, &dir);
        let path = dir.join("manifest.json");
        let mut m = json(&path);
        let s = m["nominal"]["sensors"]
            .as_array_mut()
            .unwrap()
            .iter_mut()
            .find(|s| s["name"] == name)
            .unwrap();
        let yaw = s["rotation_deg"][2].as_f64().unwrap();
        s["rotation_deg"][2] = serde_json::json!(yaw + by_deg);
        std::fs::write(&path, serde_json::to_vec_pretty(&m).unwrap()).unwrap();
        dir
    };

    // 0. Inside the basin: lidar_right's nominal yaw 22° off. The search finds its targets where they stand,
    // the solve calibrates it as from the right nominal, and says the nominal is contradicted.
    let dir = turned("lidar_right", -22.0);
    let o = rigcal(&["solve", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    for name in ["lidar_left", "lidar_right", "camera"] {
        assert!(calibrated(&dir, name).0, "{name}: {}", text(&o));
    }
    let (a, b) = (yaw_of(&base, "lidar_right"), yaw_of(&dir, "lidar_right"));
    assert!(
        (a - b).abs() < 0.02,
        "yaw {b}° against {a}° from the right nominal"
    );
    let warned = json(&dir.join("calibration.json"))["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| {
            w["warning"] == "nominal_contradicted"
                && w["sensor"] == "lidar_right"
                && w["quantity"] == "yaw"
        });
    assert!(warned, "{}", text(&o));

    // 1. lidar_left's nominal yaw 40° off, beyond the ±30° searched: none of its targets is found.
    let dir = turned("lidar_left", 40.0);
    solve_expecting(&dir, &[("lidar_left", "target-1")]);

    // 2. lidar_right sees none of its targets: every target return taken out of its scans.
    let dir = tmp.path().join("blind-lidar");
    copy_dir(&base, &dir);
    for f in frames(&dir) {
        let p = f.join("lidar_right.pcd");
        let points: Vec<pcd::PcdPoint> = pcd::read(&p)
            .unwrap()
            .into_iter()
            .filter(|q| q.target == 0)
            .collect();
        pcd::write(&p, &points).unwrap();
    }
    // The `small` boards stand on Vs only lidar_right places, so the camera has no board position either:
    // it is not calibrated, for that reason, rather than solved against a nominal lidar.
    solve_expecting(
        &dir,
        &[("lidar_right", "target-1"), ("camera", "lidar apex")],
    );

    // 3. The camera sees no board: every image a flat grey.
    let dir = tmp.path().join("blind-camera");
    copy_dir(&base, &dir);
    for f in frames(&dir) {
        let p = f.join("camera.png");
        if p.exists() {
            let (w, h) = image::image_dimensions(&p).unwrap();
            image::GrayImage::from_pixel(w, h, image::Luma([96]))
                .save(&p)
                .unwrap();
        }
    }
    solve_expecting(&dir, &[("camera", "board")]);

    // 4. A mislogged placement: one triangle logged 1.3 m to the side of where it stands (the log states
    // ±0.5 m). The search windows still reach it; what they find is not associated with the log entry
    // (`preprocess::check_association`): reported as not found, for that reason, and not fitted.
    let dir = tmp.path().join("mislogged");
    copy_dir(&base, &dir);
    let log_path = dir.join("capture_log.json");
    let mut log = json(&log_path);
    let (frame, id) = {
        let f = log["frames"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| {
                f["targets"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|t| t["kind"] == "triangle")
            })
            .expect("a triangle placement");
        let t = f["targets"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["kind"] == "triangle")
            .unwrap();
        (f["frame"].as_u64().unwrap(), t["id"].as_u64().unwrap())
    };
    let labels = json(&dir.join(format!("frames/{frame:06}/labels.json")));
    let key = labels["targets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["id"].as_u64() == Some(id))
        .unwrap()["key_points_in_vehicle"]
        .clone();
    let base_mid =
        [0, 1].map(|k| 0.5 * (key[0][k].as_f64().unwrap() + key[1][k].as_f64().unwrap()));
    for f in log["frames"].as_array_mut().unwrap() {
        if f["frame"].as_u64() == Some(frame) {
            for t in f["targets"].as_array_mut().unwrap() {
                if t["id"].as_u64() == Some(id) {
                    t["approx_position_m"] = serde_json::json!([base_mid[0], base_mid[1] + 1.3]);
                }
            }
        }
    }
    std::fs::write(&log_path, serde_json::to_vec_pretty(&log).unwrap()).unwrap();
    let o = rigcal(&["solve", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let warnings = json(&dir.join("calibration.json"))["warnings"].clone();
    let rejected: Vec<&serde_json::Value> = warnings
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["warning"] == "target_not_found" && w["frame"].as_u64() == Some(frame))
        .collect();
    assert!(
        rejected.iter().any(|w| w["target_id"].as_u64() == Some(id)
            && w["reason"].as_str().unwrap().contains("another target's")),
        "{}",
        text(&o)
    );
}
