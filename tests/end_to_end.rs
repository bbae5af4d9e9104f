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

#[test]
fn ideal_small_dataset_calibrates_within_the_issue_4_targets() {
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
    let mut cal = serde_json::json!({"sensors": manifest["ground_truth"]["sensors"]});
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
    assert!(String::from_utf8_lossy(&o.stdout).contains("lidar_left: yaw error +0.2000°"));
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

/// Default noise (σ 3 cm, 4 cm steps, 3 scans per frame): the lidars' angles from targets 1 and 2 (`exact`; this
/// lidar-only `small` dataset has no steep placements, and joint's roll reaches 0.17° on seed 1). Before the
/// chord ends were weighed by their σ and the face returns measured along their rays, roll reached 0.53° and
/// one yaw 2.4° on these seeds.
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
            "--sensors",
            "lidar_left,lidar_right",
            "--out",
            d,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let o = rigcal(&["solve", d, "--method", "exact"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        rigcal(&["verify", d]);
        let r = report(&dir);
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
