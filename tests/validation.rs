//! The validation layer as a user meets it (docs/dataset.md and docs/scenario.md, "Validation"): every bad input
//! below is refused by the command that reads it — exit 2, one line per problem, each naming the file and the
//! field and what is allowed — and leaves its input tree as it was; a scenario that cannot calibrate gets
//! named warnings before anything is rendered and still generates. The same inputs as files, one per case:
//! `tests/corpus/` (`cargo test --test corpus`).

use std::path::{Path, PathBuf};
use std::process::Output;

use serde_json::{json, Value};

mod common;
use common::{rigcal, tree};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs `args` and asserts that it leaves every tree of `inputs` as it was.
fn run_on(inputs: &[&Path], args: &[&str]) -> Output {
    let before: Vec<_> = inputs.iter().map(|d| tree(d)).collect();
    let o = rigcal(args);
    for (d, b) in inputs.iter().zip(before) {
        assert!(
            tree(d) == b,
            "`rigcal {}` changed its input {}",
            args.join(" "),
            d.display()
        );
    }
    o
}

/// Asserts exit 2 (bad input) and that stderr holds every fragment; returns stderr.
fn refused(o: &Output, fragments: &[&str]) -> String {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "expected exit 2 (bad input): {e}");
    assert!(!e.contains("panicked"), "{e}");
    for f in fragments {
        assert!(e.contains(f), "expected {f:?} in:\n{e}");
    }
    e
}

/// The `small` preset, lidars only (no GPU, a fraction of a second), in `tmp/NAME`.
fn small_dataset(tmp: &Path, name: &str) -> PathBuf {
    let dir = tmp.join(name);
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--quiet",
        "--sensors",
        "lidar_left,lidar_right",
        "--out",
        s(&dir),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    dir
}

fn read(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn write(path: &Path, v: &Value) {
    std::fs::write(path, serde_json::to_vec_pretty(v).unwrap()).unwrap();
}

fn edit(path: &Path, f: impl FnOnce(&mut Value)) {
    let mut v = read(path);
    f(&mut v);
    write(path, &v);
}

/// The dataset's ground truth as a calibration (what a perfect solve would write): verify passes it.
fn truth_calibration(dataset: &Path) -> Value {
    let m = read(&dataset.join("manifest.json"));
    let sensors: Vec<Value> = m["ground_truth"]["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            let mut e = json!({
                "name": t["name"], "kind": t["kind"],
                "translation_m": t["translation_m"], "rotation_deg": t["rotation_deg"],
            });
            if t["kind"] == "camera" {
                let c = &t["camera"];
                let f = c["focal_mm"].as_f64().unwrap() * 1000.0;
                e["fx_px"] = json!(f / c["pixel_pitch_um"][0].as_f64().unwrap());
                e["fy_px"] = json!(f / c["pixel_pitch_um"][1].as_f64().unwrap());
                e["principal_point_px"] = c["principal_point_px"].clone();
                e["distortion"] = c["distortion"].clone();
            }
            e
        })
        .collect();
    json!({ "sensors": sensors })
}

/// A yaw or translation of 1e308 in the nominal rig is refused, both fields named, and
/// nothing written (no calibration.json in the dataset).
#[test]
fn a_nominal_yaw_and_translation_of_1e308_are_refused_naming_both_fields() {
    let tmp = tempfile::tempdir().unwrap();
    let d = small_dataset(tmp.path(), "ds");
    edit(&d.join("manifest.json"), |m| {
        m["nominal"]["sensors"][0]["rotation_deg"][2] = json!(1e308);
        m["nominal"]["sensors"][0]["translation_m"][0] = json!(1e308);
    });
    let o = run_on(&[&d], &["solve", s(&d)]);
    let e = refused(
        &o,
        &[
            "2 problems in",
            "manifest.json: field `nominal.sensors[0].translation_m[0]` must lie in [-1000, 1000] (got 1e308)",
            "manifest.json: field `nominal.sensors[0].rotation_deg[2]` must lie in [-360, 360] (got 1e308)",
        ],
    );
    assert!(!e.contains("no returns near"), "{e}");
}

/// "`azimuth_step_deg = 0` yields a pitch of 23°": refused with the allowed range.
#[test]
fn a_zero_azimuth_step_is_refused_with_its_range() {
    let tmp = tempfile::tempdir().unwrap();
    let d = small_dataset(tmp.path(), "ds");
    edit(&d.join("manifest.json"), |m| {
        m["nominal"]["sensors"][1]["lidar"]["azimuth_step_deg"] = json!(0.0);
    });
    let o = run_on(&[&d], &["solve", s(&d)]);
    refused(
        &o,
        &["manifest.json: field `nominal.sensors[1].lidar.azimuth_step_deg` must lie in (0, 10] (got 0)"],
    );
}

/// "A duplicated sensor name gives two rows, one at roll −110°": refused.
#[test]
fn a_duplicated_sensor_name_in_the_nominal_rig_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let d = small_dataset(tmp.path(), "ds");
    edit(&d.join("manifest.json"), |m| {
        m["nominal"]["sensors"][1]["name"] = json!("lidar_left");
    });
    for cmd in ["solve", "verify", "export"] {
        let out = tmp.path().join(format!("out-{cmd}"));
        let o = run_on(&[&d], &[cmd, s(&d), "--out", s(&out)]);
        refused(
            &o,
            &[
                "manifest.json: field `nominal.sensors[1].name` duplicates sensor name \"lidar_left\"",
            ],
        );
    }
}

/// "A sensor named `../000001/lidar_left` makes every frame read another frame's scan; in `export`, a camera
/// named `../../x` writes files outside `--out`": every command refuses such a name, in the nominal rig and in
/// the ground truth, and export writes nothing anywhere.
#[test]
fn path_like_sensor_names_are_refused_by_every_command() {
    let tmp = tempfile::tempdir().unwrap();
    let d = small_dataset(tmp.path(), "ds");
    let cal_dir = tmp.path().join("cal");
    std::fs::create_dir(&cal_dir).unwrap();
    let cal = cal_dir.join("calibration.json");
    write(&cal, &truth_calibration(&d));
    edit(&d.join("manifest.json"), |m| {
        m["nominal"]["sensors"][0]["name"] = json!("../000001/lidar_left");
        m["nominal"]["sensors"][2]["name"] = json!("../../x");
    });
    let name_rule = "must be 1–64 ASCII letters, digits, `_` or `-`";
    let o = run_on(&[&d], &["solve", s(&d)]);
    refused(
        &o,
        &[
            "2 problems in",
            "field `nominal.sensors[0].name`",
            "\"../000001/lidar_left\"",
            "field `nominal.sensors[2].name`",
            "\"../../x\"",
            name_rule,
        ],
    );
    let before: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().collect();
    let out = tmp.path().join("export").join("deep");
    let o = run_on(
        &[&d, &cal_dir],
        &["export", s(&d), "--calibration", s(&cal), "--out", s(&out)],
    );
    refused(&o, &["field `nominal.sensors[2].name`", "\"../../x\""]);
    assert!(!tmp.path().join("export").exists());
    assert!(!tmp.path().join("x.opencv.yaml").exists());
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), before.len());

    // The ground truth, read by verify.
    let d = small_dataset(tmp.path(), "ds2");
    edit(&d.join("manifest.json"), |m| {
        m["ground_truth"]["sensors"][2]["name"] = json!("../../x");
    });
    let out = tmp.path().join("verify-out");
    let o = run_on(
        &[&d, &cal_dir],
        &["verify", s(&d), "--calibration", s(&cal), "--out", s(&out)],
    );
    refused(
        &o,
        &[
            "field `ground_truth.sensors[2].name`",
            "\"../../x\"",
            name_rule,
        ],
    );
}

/// "`verify` PASSes a calibration holding a duplicated or unknown sensor, or a lidar whose `kind` says camera";
/// `export` wrote it. The control: the same calibration without the defect passes verify (exit 0) and exports.
#[test]
fn a_calibration_with_a_duplicated_or_unknown_sensor_or_a_lidar_declared_camera_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let d = small_dataset(tmp.path(), "ds");
    let cal_dir = tmp.path().join("cal");
    std::fs::create_dir(&cal_dir).unwrap();
    let good = truth_calibration(&d);
    let cal = cal_dir.join("calibration.json");

    write(&cal, &good);
    let out = tmp.path().join("verify-good");
    let o = run_on(
        &[&d, &cal_dir],
        &["verify", s(&d), "--calibration", s(&cal), "--out", s(&out)],
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let out = tmp.path().join("export-good");
    let o = run_on(
        &[&d, &cal_dir],
        &["export", s(&d), "--calibration", s(&cal), "--out", s(&out)],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out.join("tf_static.yaml").exists());

    type Defect = (&'static str, fn(&mut Value), &'static [&'static str]);
    let defects: [Defect; 5] = [
        (
            "duplicated sensor",
            |c| {
                let mut twin = c["sensors"][0].clone();
                twin["rotation_deg"] = json!([-110.0, 0.0, 0.0]);
                c["sensors"].as_array_mut().unwrap().push(twin);
            },
            &["calibration.json: field `sensors[3].name` duplicates sensor name \"lidar_left\""],
        ),
        (
            "unknown sensor",
            |c| {
                let mut other = c["sensors"][0].clone();
                other["name"] = json!("lidar_middle");
                c["sensors"].as_array_mut().unwrap().push(other);
            },
            &[
                "calibration.json: field `sensors[3].name`",
                "\"lidar_middle\" is not a sensor of the dataset's nominal rig",
            ],
        ),
        (
            "lidar declared camera",
            |c| c["sensors"][1]["kind"] = json!("camera"),
            &["calibration.json: field `sensors[1].kind` is \"camera\", but \"lidar_right\" is a lidar"],
        ),
        (
            "lidar with camera intrinsics",
            |c| c["sensors"][0]["fx_px"] = json!(900.0),
            &["calibration.json: field `sensors[0].fx_px` is a camera intrinsic, but \"lidar_left\" is a lidar"],
        ),
        (
            "path-like camera name",
            |c| c["sensors"][2]["name"] = json!("../../x"),
            &["calibration.json: field `sensors[2].name` must be 1–64 ASCII letters", "\"../../x\""],
        ),
    ];
    for (what, defect, fragments) in defects {
        let mut c = good.clone();
        defect(&mut c);
        write(&cal, &c);
        let out = tmp.path().join("verify-bad");
        let o = run_on(
            &[&d, &cal_dir],
            &["verify", s(&d), "--calibration", s(&cal), "--out", s(&out)],
        );
        assert_ne!(
            o.status.code(),
            Some(0),
            "verify passed a calibration with a {what}"
        );
        refused(&o, fragments);
        let out = tmp.path().join("export-bad");
        let o = run_on(
            &[&d, &cal_dir],
            &["export", s(&d), "--calibration", s(&cal), "--out", s(&out)],
        );
        refused(&o, fragments);
        assert!(
            !out.exists(),
            "export of a calibration with a {what} wrote {}",
            out.display()
        );
    }
}

/// "`export` writes tf/URDF from a rotation of 1e308": refused, nothing written; verify refuses it too.
#[test]
fn export_refuses_a_rotation_of_1e308_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let d = small_dataset(tmp.path(), "ds");
    let cal_dir = tmp.path().join("cal");
    std::fs::create_dir(&cal_dir).unwrap();
    let cal = cal_dir.join("calibration.json");
    let mut c = truth_calibration(&d);
    c["sensors"][1]["rotation_deg"][0] = json!(1e308);
    c["sensors"][2]["translation_m"][2] = json!(-1e308);
    write(&cal, &c);
    let fragments = [
        "2 problems in",
        "calibration.json: field `sensors[1].rotation_deg[0]` must lie in [-360, 360] (got 1e308)",
        "calibration.json: field `sensors[2].translation_m[2]` must lie in [-1000, 1000] (got -1e308)",
    ];
    let out = tmp.path().join("export");
    let o = run_on(
        &[&d, &cal_dir],
        &["export", s(&d), "--calibration", s(&cal), "--out", s(&out)],
    );
    refused(&o, &fragments);
    assert!(!out.exists());
    let out = tmp.path().join("verify");
    let o = run_on(
        &[&d, &cal_dir],
        &["verify", s(&d), "--calibration", s(&cal), "--out", s(&out)],
    );
    refused(&o, &fragments);
}

/// A capture log of nonsense: every problem named at once.
#[test]
fn a_capture_log_of_nonsense_is_refused_naming_every_problem() {
    let tmp = tempfile::tempdir().unwrap();
    let d = small_dataset(tmp.path(), "ds");
    edit(&d.join("capture_log.json"), |l| {
        l["position_tolerance_m"] = json!(0.0);
        l["frames"][1]["frame"] = json!(0);
        let t = &mut l["frames"][0]["targets"];
        t[0]["id"] = json!(0);
        t[1]["aimed_at"] = json!("../000001/lidar_left");
        t[1]["approx_position_m"] = json!([1e308, 0.0]);
        t[1]["chessboard_id"] = json!(5);
        l["frames"][2]["targets"][1]["aimed_at"] = json!("radar");
        l["frames"][2]["targets"][1]["id"] = json!(1);
    });
    let o = run_on(&[&d], &["solve", s(&d)]);
    refused(
        &o,
        &[
            "8 problems in",
            "capture_log.json: field `position_tolerance_m` must lie in (0, 100] (got 0)",
            "capture_log.json: field `frames[0].targets[0].id` must be ≥ 1",
            "capture_log.json: field `frames[0].targets[1].aimed_at` must be 1–64 ASCII letters",
            "capture_log.json: field `frames[0].targets[1].approx_position_m[0]` must lie in [-1000, 1000] (got 1e308)",
            "capture_log.json: field `frames[0].targets[1].chessboard_id` can only be logged on a v_corner",
            "capture_log.json: field `frames[1].frame` logs frame 0 a second time",
            "capture_log.json: field `frames[2].targets[1].id` duplicates id 1 of this frame",
            "capture_log.json: field `frames[2].targets[1].aimed_at` names no sensor of the nominal rig (\"radar\"",
        ],
    );
}

/// A camera image that is not what the camera's datasheet says (size, bit depth) is bad input naming the file;
/// a missing one stays a skipped frame.
#[test]
fn a_camera_image_that_contradicts_its_datasheet_is_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let d = small_dataset(tmp.path(), "ds");
    let log = read(&d.join("capture_log.json"));
    let frame = log["frames"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| {
            f["targets"]
                .as_array()
                .unwrap()
                .iter()
                .any(|t| t.get("chessboard_id").is_some())
        })
        .map(|f| f["frame"].as_u64().unwrap())
        .unwrap();
    let png = d.join(format!("frames/{frame:06}/camera.png"));
    image::DynamicImage::new_luma8(640, 480).save(&png).unwrap();
    let o = run_on(&[&d], &["solve", s(&d)]);
    refused(
        &o,
        &[
            &format!("{frame:06}/camera.png: is 640×480 px"),
            "the datasheet of camera \"camera\"",
            "says 720×576",
        ],
    );
    image::DynamicImage::new_luma16(720, 576)
        .save(&png)
        .unwrap();
    let o = run_on(&[&d], &["solve", s(&d)]);
    refused(&o, &["camera.png: is a L16 image", "8-bit"]);
}

/// "A file with several errors reports all of them": a scenario with seven, each named, and nothing written.
#[test]
fn a_scenario_with_several_errors_reports_all_of_them_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let src_dir = tmp.path().join("scenario");
    std::fs::create_dir(&src_dir).unwrap();
    let small = String::from_utf8(rigcal(&["scenario", "small"]).stdout).unwrap();
    let bad = small
        .replacen("extent_m = 120.0", "extent_m = 0.0", 1)
        .replacen(
            "rotation_deg = [0.7773, 1.3961, 42.5915]",
            "rotation_deg = [nan, 1.3961, 1e308]",
            1,
        )
        .replacen(
            "scans_per_frame = 3   # averaged",
            "azimuth_step_deg = 0.0\nsub_rays_horizontal = 0\nscans_per_frame = 3   # averaged",
            1,
        )
        .replacen("aimed_at = \"lidar_left\"", "aimed_at = \"radar\"", 1)
        .replacen(
            "id = 2\nkind = \"triangle\"",
            "id = 0\nkind = \"triangle\"",
            1,
        );
    let path = src_dir.join("bad.toml");
    std::fs::write(&path, bad).unwrap();
    let out = tmp.path().join("out");
    let o = run_on(
        &[&src_dir],
        &[
            "generate",
            "--quiet",
            "--scenario",
            s(&path),
            "--out",
            s(&out),
        ],
    );
    refused(
        &o,
        &[
            "7 problems in scenario",
            "bad.toml: field `ground.extent_m` must lie in (0, 100000] (got 0)",
            "bad.toml: field `sensors[0].rotation_deg[0]` must be a finite number in [-360, 360] (got NaN)",
            "bad.toml: field `sensors[0].rotation_deg[2]` must lie in [-360, 360] (got 1e308)",
            "bad.toml: field `sensors[0].lidar.azimuth_step_deg` must lie in (0, 10] (got 0)",
            "bad.toml: field `sensors[0].lidar.sub_rays_horizontal` must be an integer in [1, 64] (got 0)",
            "bad.toml: field `frames[0].targets[0].aimed_at` names no sensor of the rig (\"radar\"",
            "bad.toml: field `frames[0].targets[1].id` must be ≥ 1",
        ],
    );
    assert!(!out.exists(), "a refused scenario left {}", out.display());
}

/// "A scenario with a lidar under the ground, outside the ground extent, or with a target behind it, generates
/// without a warning a dataset in which that lidar sees none of its targets": each gets its named warning,
/// printed before anything is rendered, and the dataset is generated all the same.
#[test]
fn a_scenario_that_cannot_calibrate_gets_named_warnings_first_and_still_generates() {
    let tmp = tempfile::tempdir().unwrap();
    let src_dir = tmp.path().join("scenario");
    std::fs::create_dir(&src_dir).unwrap();
    let small = String::from_utf8(rigcal(&["scenario", "small"]).stdout).unwrap();
    let cases = [
        (
            "under.toml",
            small.replacen(
                "translation_m = [3.55, 0.80, 0.50]",
                "translation_m = [3.55, 0.80, -0.30]",
                1,
            ),
            vec![
                "warning: sensor_below_ground: lidar lidar_left stands at z = -0.3 m",
                "warning: target_outside_field_of_view: frame 0 target 1 (triangle, aimed at lidar_left) no layer of lidar_left meets it",
            ],
        ),
        (
            "off.toml",
            small.replacen(
                "translation_m = [3.55, -0.80, 0.50]",
                "translation_m = [3.55, -70.0, 0.50]",
                1,
            ),
            vec!["warning: sensor_off_ground_plane: lidar lidar_right stands at x = 3.55 m, y = -70 m"],
        ),
        (
            "behind.toml",
            small.replacen("position_m = [8.715, 3.853]", "position_m = [-2.0, 0.8]", 1),
            vec!["warning: target_outside_field_of_view: frame 0 target 1 (triangle, aimed at lidar_left) spans bearings", "(behind it)"],
        ),
    ];
    for (file, text, warnings) in cases {
        let path = src_dir.join(file);
        std::fs::write(&path, text).unwrap();
        let out = tmp.path().join(file.replace(".toml", ""));
        let o = run_on(
            &[&src_dir],
            &[
                "generate",
                "--scenario",
                s(&path),
                "--sensors",
                "lidar_left,lidar_right",
                "--out",
                s(&out),
            ],
        );
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{file}: {e}");
        assert!(out.join("manifest.json").exists(), "{file}: no dataset");
        let wrote = e
            .find("wrote 8 frames")
            .unwrap_or_else(|| panic!("{file}: {e}"));
        for w in warnings {
            let at = e
                .find(w)
                .unwrap_or_else(|| panic!("{file}: expected {w:?} in:\n{e}"));
            assert!(
                at < wrote,
                "{file}: {w:?} printed after the frames were written:\n{e}"
            );
        }
    }
    // The preset itself warns of nothing.
    let out = tmp.path().join("small");
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--sensors",
        "lidar_left,lidar_right",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success());
    assert!(!stderr(&o).contains("warning:"), "{}", stderr(&o));
}

/// "A scenario of 10,000 frames either generates at the usual rate with flat memory, or is refused with the
/// limit named": 10,000 generates (`cargo bench --bench many_frames`); beyond `MAX_FRAMES` it is refused, the limit named.
#[test]
fn a_scenario_beyond_max_frames_is_refused_with_the_limit_named() {
    use rigcal::scenario::LoadedScenario;
    use rigcal::validate::MAX_FRAMES;
    let mut s = LoadedScenario::load("small").unwrap().scenario;
    let plan = s.frames.clone();
    s.frames = plan.iter().cycle().take(MAX_FRAMES).cloned().collect();
    assert!(s.validate("big.toml").is_ok());
    s.frames.push(plan[0].clone());
    let e = s.validate("big.toml").unwrap_err().to_string();
    assert!(
        e.contains(
            "scenario big.toml: field `frames` lists 100001 frames, more than MAX_FRAMES = 100000"
        ),
        "{e}"
    );
}

/// verify reads the camera images itself (the detector's accuracy against the labels): one it cannot read is
/// named in the report, not skipped in silence.
#[test]
fn verify_names_a_camera_image_it_cannot_read() {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("ds");
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--ideal",
        "--quiet",
        "--out",
        s(&ds),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = rigcal(&["solve", s(&ds)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let png = ds.join("frames/000000/camera.png");
    std::fs::write(&png, b"not a png").unwrap();
    let o = rigcal(&["verify", s(&ds)]);
    let report: Value =
        serde_json::from_slice(&std::fs::read(ds.join("verify/report.json")).unwrap()).unwrap();
    let notes = report["residual_notes"].to_string();
    assert!(
        notes.contains("could not be read") && notes.contains("000000/camera.png"),
        "exit {:?}, notes {notes}",
        o.status.code()
    );
}
