//! The whole chain as a user runs it: generate → solve → verify, through the binary, on the `small` preset.

use std::path::Path;
use std::process::Command;

fn rigcal(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rigcal"))
        .args(args)
        .output()
        .unwrap()
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("verify/report.json")).unwrap()).unwrap()
}

fn sensor<'a>(r: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    r["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap()
}

fn max_abs(v: &serde_json::Value) -> f64 {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap().abs())
        .fold(0.0, f64::max)
}

/// `--ideal` switches off the sensors' noise, not the operator's: the solver gets a tape-measured rig (1 cm per
/// axis) and a principal point it does not know, and the default tolerances hold (relative errors, heights,
/// overlay, corners with the gauge removed, absolute errors within 3σ).
#[test]
fn ideal_small_dataset_calibrates_a_tape_measured_rig() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("small-ideal");
    let d = dir.to_str().unwrap();
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--ideal",
        "--quiet",
        "--out",
        d,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = rigcal(&["solve", d]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.join("calibration.json").exists());
    let o = rigcal(&["verify", d]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("PASS"));
    let r = report(&dir);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    let (nominal, truth) = (
        &manifest["nominal"]["sensors"][0]["translation_m"],
        &manifest["ground_truth"]["sensors"][0]["translation_m"],
    );
    assert!(
        (0..3).any(|k| (nominal[k].as_f64().unwrap() - truth[k].as_f64().unwrap()).abs() > 1e-3),
        "the nominal translation is the truth: {nominal} {truth}"
    );
    for p in r["pairs"].as_array().unwrap() {
        assert!(
            p["rotation_error_total_deg"].as_f64().unwrap() < 0.01
                && p["translation_error_norm_m"].as_f64().unwrap() < 0.002,
            "{p}"
        );
    }
    for s in r["sensors"].as_array().unwrap() {
        let z = s["translation_error_xyz_m"][2].as_f64().unwrap();
        assert!(z.abs() < 0.002, "{} height {z}", s["name"]);
    }
    for lidar in ["lidar_left", "lidar_right"] {
        let yaw = sensor(&r, lidar)["rotation_error_deg"][2].as_f64().unwrap();
        assert!(yaw.abs() < 0.01, "{lidar} yaw error {yaw}°");
    }
    let cam = sensor(&r, "camera");
    assert!(
        max_abs(&cam["rotation_error_deg"]) < 0.02,
        "camera {}",
        cam["rotation_error_deg"]
    );
    assert!(cam["focal_error_pct"].as_f64().unwrap().abs() < 0.2);
    assert!(r["reprojection"]["rms_px"].as_f64().unwrap() < 0.1);
    // The detector finds every labelled board, to a few hundredths of a pixel of the labels.
    let det = &r["detector"];
    assert_eq!(det["boards_detected"], det["boards_labelled"]);
    assert!(det["boards_labelled"].as_u64().unwrap() >= 3);
    assert!(det["mean_px"].as_f64().unwrap() < 0.02, "detector {det}");
    // The pictures exist and are PNGs.
    for p in r["pictures"].as_array().unwrap() {
        let img = image::open(p.as_str().unwrap()).unwrap();
        assert!(img.width() > 100);
    }
    assert!(std::fs::read_to_string(dir.join("verify/report.md"))
        .unwrap()
        .contains("| camera |"));
    // A calibration that states no intrinsics is measured with the nominal lens (its marking, the principal
    // point at the sensor centre), never the true one: the true poses alone miss the corners by pixels.
    let poses: Vec<serde_json::Value> = manifest["ground_truth"]["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            serde_json::json!({
                "name": t["name"], "kind": t["kind"],
                "translation_m": t["translation_m"], "rotation_deg": t["rotation_deg"],
            })
        })
        .collect();
    let poses_only = dir.join("poses_only.json");
    std::fs::write(
        &poses_only,
        serde_json::json!({ "sensors": poses }).to_string(),
    )
    .unwrap();
    let out = dir.join("verify-poses-only");
    let o = rigcal(&[
        "verify",
        d,
        "--calibration",
        poses_only.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let corners = r["reprojection"]["rms_px"].as_f64().unwrap();
    assert!(
        corners > 1.0,
        "corners {corners} px: the true lens was used"
    );
    // Without the scans the overlay cannot be measured: that is a failed tolerance, not a pass.
    for (_, frame) in rigcal::dataset::list_frames(&dir).unwrap() {
        std::fs::remove_file(frame.join("lidar_left.pcd")).unwrap();
    }
    let o = rigcal(&["verify", d]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("lidar_left returns in camera: the overlay was not measured"),
        "{stdout}"
    );
    assert!(
        !stdout.contains("lidar_right returns in camera: the overlay"),
        "{stdout}"
    );
}

#[test]
fn verify_fails_a_wrong_calibration_and_rejects_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("small");
    let d = dir.to_str().unwrap();
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--ideal",
        "--quiet",
        "--sensors",
        "lidar_left,lidar_right",
        "--out",
        d,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The ground truth itself passes; the truth with 0.2° of yaw added fails with exit code 1.
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    // The truth's poses, and its intrinsics stated as a calibration states them (verify fills any left out
    // from the nominal datasheet, never from the truth).
    let mut sensors = manifest["ground_truth"]["sensors"].clone();
    for s in sensors.as_array_mut().unwrap() {
        if let Some(m) = s.get("camera").cloned() {
            let f = m["focal_mm"].as_f64().unwrap();
            let pitch = &m["pixel_pitch_um"];
            s["fx_px"] = serde_json::json!(f * 1000.0 / pitch[0].as_f64().unwrap());
            s["fy_px"] = serde_json::json!(f * 1000.0 / pitch[1].as_f64().unwrap());
            s["principal_point_px"] = m["principal_point_px"].clone();
            s["focal_mm"] = m["focal_mm"].clone();
            s["distortion"] = m["distortion"].clone();
        }
    }
    let mut cal = serde_json::json!({ "sensors": sensors });
    std::fs::write(dir.join("truth.json"), cal.to_string()).unwrap();
    let o = rigcal(&[
        "verify",
        d,
        "--calibration",
        dir.join("truth.json").to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    cal["sensors"][0]["rotation_deg"][2] =
        serde_json::json!(cal["sensors"][0]["rotation_deg"][2].as_f64().unwrap() + 0.2);
    std::fs::write(dir.join("wrong.json"), cal.to_string()).unwrap();
    let o = rigcal(&[
        "verify",
        d,
        "--calibration",
        dir.join("wrong.json").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("lidar_left ↔ lidar_right: relative rotation error 0.2000°"),
        "{stdout}"
    );
    // A calibration file with a missing field is bad input: exit code 2, the file and field named.
    std::fs::write(
        dir.join("broken.json"),
        r#"{"sensors": [{"name": "lidar_left"}]}"#,
    )
    .unwrap();
    let o = rigcal(&[
        "verify",
        d,
        "--calibration",
        dir.join("broken.json").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("broken.json") && err.contains("translation_m"),
        "{err}"
    );
}

/// Default noise (σ 3 cm, 4 cm steps, 3 scans per frame): the lidars' angles from targets 1 and 2 (`exact`, with a
/// perfect operator: exact keeps the nominal translations, and a taped height 1 cm off tilts its pitch by
/// ≈ 0.08° at 7 m). Before the chord ends were weighed by their σ and the face returns measured along their rays,
/// roll reached 0.53° and one yaw 2.4° on these seeds.
#[test]
fn noisy_small_lidars_roll_pitch_yaw_stay_within_0_15_0_1_and_0_05_deg() {
    let tmp = tempfile::tempdir().unwrap();
    for seed in ["0", "1", "2"] {
        let dir = tmp.path().join(format!("small-{seed}"));
        let d = dir.to_str().unwrap();
        let o = rigcal(&[
            "generate",
            "--scenario",
            "small",
            "--seed",
            seed,
            "--quiet",
            "--perfect-operator",
            "--sensors",
            "lidar_left,lidar_right",
            "--out",
            d,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        // No images: the camera cannot be calibrated, and the solve says so (exit 3) rather than pass its
        // nominal off as a result; verify lists it as not calibrated (exit 1) and measures the lidars.
        let o = rigcal(&["solve", d, "--method", "exact"]);
        assert_eq!(
            o.status.code(),
            Some(i32::from(rigcal::solve::EXIT_NOT_CALIBRATED)),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(String::from_utf8_lossy(&o.stderr).contains("camera is NOT calibrated"));
        let o = rigcal(&["verify", d]);
        assert_eq!(
            o.status.code(),
            Some(1),
            "{}",
            String::from_utf8_lossy(&o.stdout)
        );
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("Verdict: FAIL"),
            "seed {seed}: verify's exit code and its verdict disagree"
        );
        let r = report(&dir);
        let uncalibrated: Vec<&String> = r["not_calibrated"].as_object().unwrap().keys().collect();
        assert_eq!(uncalibrated, ["camera"]);
        // The calibrated lidars' translations are exact's taped nominal, and verify says so.
        let stood_in: Vec<&String> = r["from_nominal"].as_object().unwrap().keys().collect();
        assert_eq!(stood_in, ["lidar_left", "lidar_right"]);
        assert_eq!(r["from_nominal"]["lidar_left"][0], "translation_m");
        let md = std::fs::read_to_string(dir.join("verify/report.md")).unwrap();
        assert!(
            md.contains("## The nominal stands in")
                && md.contains("| lidar_left | translation_m |"),
            "{md}"
        );
        for lidar in ["lidar_left", "lidar_right"] {
            let e: Vec<f64> = sensor(&r, lidar)["rotation_error_deg"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap().abs())
                .collect();
            assert!(
                e[0] < 0.15 && e[1] < 0.1,
                "seed {seed}, {lidar}: roll/pitch {e:?}°"
            );
            assert!(e[2] < 0.05, "seed {seed}, {lidar}: yaw {e:?}°");
        }
    }
}
