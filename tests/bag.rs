//! ROS 2 bags: `dataset export-bag` → `dataset import-bag` round trip on the `small` preset, an independent
//! reading of the bag in Python (`tests/support/bag_check.py`: `mcap_ros2` and `rosbags`), a foreign bag
//! written by `rosbags` (`tests/support/bag_foreign.py`), and the bad bags.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use common::{cannot_run, rigcal};

/// The generated `small` dataset (solved) and its bag, shared by the tests of this binary.
struct Fixture {
    _tmp: tempfile::TempDir,
    ds: PathBuf,
    bag: PathBuf,
    log: PathBuf,
}

fn ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {:?}\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let ds = tmp.path().join("small");
        ok(
            &rigcal(&[
                "generate",
                "--scenario",
                "small",
                "--quiet",
                "--out",
                s(&ds),
            ]),
            "generate",
        );
        ok(&rigcal(&["solve", s(&ds)]), "solve");
        let bag = tmp.path().join("small.mcap");
        ok(
            &rigcal(&[
                "dataset",
                "export-bag",
                s(&ds),
                "--out",
                s(&bag),
                "--calibration",
                s(&ds.join("calibration.json")),
            ]),
            "export-bag",
        );
        let log = tmp.path().join("small.capture_log.json");
        assert!(
            log.exists(),
            "export-bag writes the capture log beside the bag"
        );
        Fixture {
            _tmp: tmp,
            ds,
            bag,
            log,
        }
    })
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

/// The largest difference between the numbers of two calibrations' `sensors` (every field, recursively),
/// and whether their structure (names, keys, lengths, strings, booleans) is the same.
fn max_diff(a: &serde_json::Value, b: &serde_json::Value, path: &str) -> f64 {
    use serde_json::Value as V;
    match (a, b) {
        (V::Number(x), V::Number(y)) => (x.as_f64().unwrap() - y.as_f64().unwrap()).abs(),
        (V::Array(x), V::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}: lengths differ");
            x.iter()
                .zip(y)
                .enumerate()
                .map(|(i, (x, y))| max_diff(x, y, &format!("{path}[{i}]")))
                .fold(0.0, f64::max)
        }
        (V::Object(x), V::Object(y)) => {
            let kx: Vec<_> = x.keys().collect();
            let ky: Vec<_> = y.keys().collect();
            assert_eq!(kx, ky, "{path}: keys differ");
            x.iter()
                .map(|(k, v)| max_diff(v, &y[k], &format!("{path}.{k}")))
                .fold(0.0, f64::max)
        }
        (x, y) => {
            assert_eq!(x, y, "{path}");
            0.0
        }
    }
}

fn import(args: &[&str]) -> Output {
    let mut a = vec!["dataset", "import-bag"];
    a.extend_from_slice(args);
    rigcal(&a)
}

#[test]
fn export_then_import_solves_to_the_same_calibration() {
    let f = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("imported");
    let o = import(&[
        s(&f.bag),
        "--capture-log",
        s(&f.log),
        "--nominal",
        s(&f.ds.join("manifest.json")),
        "--out",
        s(&out),
    ]);
    ok(&o, "import-bag");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("lidar_left: /lidar_left/points"),
        "{stdout}"
    );
    // rigcal's own clouds carry every field: nothing derived.
    assert!(
        !String::from_utf8_lossy(&o.stderr).contains("note:"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let m = json(&out.join("manifest.json"));
    assert!(m.get("ground_truth").is_none() && m["seed"].is_null());
    assert_eq!(m["nominal"], json(&f.ds.join("manifest.json"))["nominal"]);
    // The scans are the original ones, byte for byte as strip-truth writes them.
    let frames = rigcal::dataset::list_frames(&f.ds).unwrap();
    assert!(frames.len() >= 5, "{} frames", frames.len());
    assert_eq!(m["frame_count"], frames.len());
    for (i, dir) in &frames {
        for lidar in ["lidar_left", "lidar_right"] {
            let orig = rigcal::dataset::pcd::read(&dir.join(format!("{lidar}.pcd"))).unwrap();
            let got = std::fs::read(out.join(format!("frames/{i:06}/{lidar}.pcd"))).unwrap();
            assert!(
                got == rigcal::dataset::pcd::encode_recorded(&orig),
                "frame {i} {lidar}: the imported scans differ from the dataset's"
            );
        }
        let a = image::open(dir.join("camera.png")).unwrap();
        let b = image::open(out.join(format!("frames/{i:06}/camera.png"))).unwrap();
        assert!(a == b, "frame {i}: the imported image differs");
    }
    ok(&rigcal(&["solve", s(&out)]), "solve of the import");
    let a = json(&f.ds.join("calibration.json"));
    let b = json(&out.join("calibration.json"));
    let d = max_diff(&a["sensors"], &b["sensors"], "sensors");
    eprintln!("round trip: largest difference of the calibrations {d:e}");
    assert!(d <= 1e-9, "the import solves {d} away from the dataset");
}

/// Whether python3 with rosbags and mcap_ros2 runs here; the reason when not.
fn python() -> Result<(), String> {
    let o = Command::new("python3")
        .args(["-c", "import rosbags, mcap_ros2, numpy"])
        .output();
    match o {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!(
            "python3 lacks rosbags/mcap_ros2 ({}); pip install rosbags mcap-ros2-support",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Err(format!(
            "no python3 ({e}); install it and pip install rosbags mcap-ros2-support"
        )),
    }
}

fn support(script: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/support")
        .join(script)
}

#[test]
fn an_independent_reader_agrees_with_the_dataset() {
    if let Err(why) = python() {
        return cannot_run("python", &why);
    }
    let f = fixture();
    let o = Command::new("python3")
        .arg(support("bag_check.py"))
        .args([s(&f.ds), s(&f.bag), s(&f.log), "--calibration"])
        .arg(f.ds.join("calibration.json"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    ok(&o, "bag_check.py");
    for want in [
        "profile ros2",
        "message counts per topic agree",
        "/lidar_left/points: fields",
        "/camera/image_raw: the first image",
        "and the calibrated tree of 3",
        "bag_check: OK",
    ] {
        assert!(stdout.contains(want), "{want:?} missing:\n{stdout}");
    }
    // The checker can fail: a dataset whose capture log has other spans is not this bag's.
    let tmp = tempfile::tempdir().unwrap();
    let mut log = json(&f.log);
    log["frames"][0]["start_stamp_ns"] = serde_json::json!(1);
    log["frames"][0]["stop_stamp_ns"] = serde_json::json!(2);
    let bad = tmp.path().join("log.json");
    std::fs::write(&bad, serde_json::to_vec(&log).unwrap()).unwrap();
    let o = Command::new("python3")
        .arg(support("bag_check.py"))
        .args([s(&f.ds), s(&f.bag), s(&bad)])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("lies in no capture-log span"));
}

#[test]
fn a_foreign_bag_imports_and_calibrates_with_the_bag_as_the_only_nominal_source() {
    if let Err(why) = python() {
        return cannot_run("python", &why);
    }
    let f = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("foreign_bag");
    let log = tmp.path().join("foreign.capture_log.json");
    let nominal = tmp.path().join("wrong_nominal.json");
    let o = Command::new("python3")
        .arg(support("bag_foreign.py"))
        .args([s(&f.ds), s(&bag), s(&log), s(&nominal)])
        .output()
        .unwrap();
    ok(&o, "bag_foreign.py");
    assert!(
        bag.join("metadata.yaml").exists(),
        "rosbags writes a rosbag2 directory"
    );
    let out = tmp.path().join("imported");
    let args = [
        s(&bag),
        "--capture-log",
        s(&log),
        "--nominal",
        s(&nominal),
        "--out",
        s(&out),
    ];
    let mut with_flag = args.to_vec();
    with_flag.push("--nominal-from-bag");
    let o = import(&with_flag);
    ok(&o, "import-bag of the foreign bag");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("/sensors/lidar_right/cloud: no layer (derived from the elevation"),
        "{stderr}"
    );
    assert!(
        stderr.contains("/sensors/lidar_left/cloud: no beam")
            && !stderr.contains("lidar_left/cloud: no layer"),
        "the first lidar's `ring` is its layer: {stderr}"
    );
    // The poses and intrinsics are the bag's, not the (wrong) file's: those of the dataset's nominal rig.
    let want = json(&f.ds.join("manifest.json"))["nominal"].clone();
    let got = json(&out.join("manifest.json"))["nominal"].clone();
    let d = max_diff(&want, &got, "nominal");
    assert!(
        d < 1e-9,
        "nominal from /tf_static and CameraInfo is {d} off"
    );
    ok(&rigcal(&["solve", s(&out)]), "solve of the foreign import");
    let a = json(&f.ds.join("calibration.json"));
    let b = json(&out.join("calibration.json"));
    let d = max_diff(&a["sensors"], &b["sensors"], "sensors");
    eprintln!("foreign bag: largest difference from the dataset's calibration {d:e}");
    // Only the angles and ranges derived from float32 x y z differ from the dataset's.
    assert!(d < 1e-5, "the foreign import calibrates {d} away");
    // Without --nominal-from-bag the file's wrong poses are taken: the solve is another one.
    let out2 = tmp.path().join("imported-file-nominal");
    let mut a2 = args.to_vec();
    a2[6] = s(&out2);
    ok(&import(&a2), "import-bag with the file's nominal");
    let n2 = json(&out2.join("manifest.json"));
    assert_eq!(
        n2["nominal"]["sensors"][0]["translation_m"],
        serde_json::json!([0.0, 0.0, 0.0])
    );
}

/// Runs a bad import: exit 2, the message names `needles`, and nothing is left beside `out`.
fn refused(args: &[&str], out: &Path, needles: &[&str]) {
    let o = import(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{n:?} missing in: {stderr}");
    }
    assert!(!out.exists(), "{} was written", out.display());
    let parent = out.parent().unwrap();
    let left: Vec<_> = std::fs::read_dir(parent)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("rigcal-new"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// The bag's messages rewritten by `edit` (which may reorder them) into a new MCAP.
fn rewrite(src: &Path, dst: &Path, edit: impl FnOnce(&mut Vec<mcap::Message<'static>>)) {
    let bytes = std::fs::read(src).unwrap();
    let mut msgs: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    edit(&mut msgs);
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(std::fs::File::create(dst).unwrap()))
        .unwrap();
    for m in &msgs {
        w.write(m).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn bad_bags_exit_2_name_the_bag_and_topic_and_leave_nothing() {
    let f = fixture();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let nominal = f.ds.join("manifest.json");
    let base = |bag: &Path, log: &Path| {
        vec![
            s(bag).to_string(),
            "--capture-log".into(),
            s(log).to_string(),
            "--nominal".into(),
            s(&nominal).to_string(),
            "--out".into(),
            s(&out).to_string(),
        ]
    };
    let run = |args: Vec<String>, needles: &[&str]| {
        let a: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        refused(&a, &out, needles);
    };
    let bag: &str = s(&f.bag);

    // Truncated: the first 60 % of the file.
    let bytes = std::fs::read(&f.bag).unwrap();
    let cut = tmp.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    run(base(&cut, &f.log), &[s(&cut), "truncated or corrupt"]);

    // A topic of the wrong type for the sensor.
    let mut a = base(&f.bag, &f.log);
    a.extend(["--topic".into(), "lidar_left=/camera/image_raw".into()]);
    run(
        a,
        &[
            bag,
            "topic /camera/image_raw",
            "is of type sensor_msgs/msg/Image",
            "lidar_left",
        ],
    );

    // A topic that is not in the bag.
    let mut a = base(&f.bag, &f.log);
    a.extend(["--topic".into(), "camera=/front/image".into()]);
    run(a, &[bag, "topic /front/image", "is not in the bag"]);

    // No camera image in a span: frame 0's span shrunk to its first scan (the image is at the middle).
    let mut log = json(&f.log);
    let start = log["frames"][0]["start_stamp_ns"].as_u64().unwrap();
    log["frames"][0]["stop_stamp_ns"] = serde_json::json!(start + 1);
    let short = tmp.path().join("short.json");
    std::fs::write(&short, serde_json::to_vec(&log).unwrap()).unwrap();
    run(
        base(&f.bag, &short),
        &[
            bag,
            "topic /camera/image_raw",
            "no image of camera camera",
            "frame 0",
        ],
    );

    // A frame with no scans: a span in the gap between two frames.
    let stop = json(&f.log)["frames"][0]["stop_stamp_ns"].as_u64().unwrap();
    log["frames"][0]["start_stamp_ns"] = serde_json::json!(stop + 10);
    log["frames"][0]["stop_stamp_ns"] = serde_json::json!(stop + 20);
    std::fs::write(&short, serde_json::to_vec(&log).unwrap()).unwrap();
    run(
        base(&f.bag, &short),
        &[
            bag,
            "topic /lidar_left/points",
            "no scan of lidar lidar_left",
        ],
    );

    // Unsorted stamps: two clouds of one lidar swapped.
    let swapped = tmp.path().join("swapped.mcap");
    rewrite(&f.bag, &swapped, |m| {
        let idx: Vec<usize> = (0..m.len())
            .filter(|&i| m[i].channel.topic == "/lidar_right/points")
            .take(2)
            .collect();
        m.swap(idx[0], idx[1]);
    });
    run(
        base(&swapped, &f.log),
        &[
            s(&swapped),
            "topic /lidar_right/points",
            "stamps are not sorted",
            "message 1",
        ],
    );

    // An encoding other than CDR.
    let ros1 = tmp.path().join("ros1.mcap");
    rewrite(&f.bag, &ros1, |m| {
        for msg in m.iter_mut() {
            if msg.channel.topic == "/lidar_left/points" {
                let mut c = (*msg.channel).clone();
                c.message_encoding = "ros1".into();
                msg.channel = std::sync::Arc::new(c);
            }
        }
    });
    run(
        base(&ros1, &f.log),
        &[
            s(&ros1),
            "topic /lidar_left/points",
            "message encoding \"ros1\"",
        ],
    );

    // A capture log without spans (a generated dataset's) is refused by name.
    run(
        base(&f.bag, &f.ds.join("capture_log.json")),
        &["capture_log.json", "frames[0]", "start_stamp_ns"],
    );
}

#[test]
fn export_bag_refuses_an_output_inside_the_dataset() {
    let f = fixture();
    let inside = f.ds.join("frames/x.mcap");
    let o = rigcal(&["dataset", "export-bag", s(&f.ds), "--out", s(&inside)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("lies inside"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!inside.exists());
}
