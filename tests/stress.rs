//! `rigcal stress` end to end on the `small` preset: a 2-point × 2-seed sweep writes the CSV rows, valid PNG
//! and SVG plots and a summary; an interrupted run, resumed, ends with the same CSV as an uninterrupted one.

use std::path::Path;
use std::process::Command;

const SWEEP: &str = "range_noise_m=0:0.06:2";

fn stress(out: &Path, extra: &[&str]) -> std::process::Output {
    let o = Command::new(env!("CARGO_BIN_EXE_rigcal"))
        .args([
            "stress",
            "--scenario",
            "small",
            "--sweep",
            SWEEP,
            "--seeds",
            "2",
            "--quiet",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Checks that `text` is well-formed XML as far as nesting goes, and returns its root element's name.
fn xml_root(text: &str) -> String {
    let mut stack: Vec<String> = Vec::new();
    let mut root = None;
    let mut rest = text;
    while let Some(start) = rest.find('<') {
        rest = &rest[start..];
        if rest.starts_with("<?") {
            rest = &rest[rest.find("?>").expect("unterminated <?") + 2..];
            continue;
        }
        if rest.starts_with("<!--") {
            rest = &rest[rest.find("-->").expect("unterminated comment") + 3..];
            continue;
        }
        let end = rest.find('>').expect("unterminated tag");
        let tag = &rest[1..end];
        rest = &rest[end + 1..];
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(
                stack.pop().as_deref(),
                Some(name.trim()),
                "mismatched </{name}>"
            );
            continue;
        }
        let name: String = tag
            .chars()
            .take_while(|c| !c.is_whitespace() && *c != '/')
            .collect();
        if stack.is_empty() {
            assert!(root.is_none(), "a second root element <{name}>");
            root = Some(name.clone());
        }
        if !tag.ends_with('/') {
            stack.push(name);
        }
    }
    assert!(stack.is_empty(), "unclosed elements {stack:?}");
    root.expect("no element")
}

#[test]
fn a_tiny_sweep_writes_rows_plots_and_summary_and_resumes_to_the_same_csv() {
    let tmp = tempfile::tempdir().unwrap();
    let full = tmp.path().join("full");
    stress(&full, &["--jobs", "2"]);

    let csv = std::fs::read_to_string(full.join("results.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(&header[..4], &["param", "value", "seed", "method"]);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    // 2 grid values × 2 seeds × every method, in grid order whatever finished first.
    let methods: Vec<String> = rigcal::stress::STRESS_METHODS
        .iter()
        .map(|&m| rigcal::stress::results::method_name(m))
        .collect();
    assert!(methods.len() >= 2 && methods[..2] == ["paper", "exact"]);
    let per_point = methods.len();
    assert_eq!(lines.len(), 1 + 4 * per_point, "{csv}");
    let not_calibrated = lines[1..]
        .iter()
        .filter(|l| l.contains("not_calibrated"))
        .count();
    assert!(
        not_calibrated * 4 < lines.len(),
        "{not_calibrated} of {} rows with a sensor not calibrated:\n{csv}",
        lines.len() - 1
    );
    let keys: Vec<(String, String, String)> = lines[1..]
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), header.len(), "{l}");
            assert_eq!(f[0], "range_noise_m");
            assert_eq!(f[col("status")], "ok", "{l}");
            // Every verified row has its lidar and camera errors, unless it says a sensor is not calibrated
            // (the paper method at 6 cm noise can lose a lidar's targets): then it fails, and what was not
            // calibrated is not measured.
            if f[col("warnings")].contains("not_calibrated") {
                assert_eq!(f[col("passed")], "false", "{l}");
            } else {
                for c in [
                    "lidar_left_roll_err_deg",
                    "camera_yaw_err_deg",
                    "reprojection_rms_px",
                ] {
                    assert!(f[col(c)].parse::<f64>().is_ok(), "{c} in {l}");
                }
            }
            (
                f[1].to_string(),
                f[2].to_string(),
                f[col("method")].to_string(),
            )
        })
        .collect();
    let expected: Vec<(String, String, String)> = ["0", "0.06"]
        .iter()
        .flat_map(|v| {
            let methods = &methods;
            ["0", "1"].iter().flat_map(move |s| {
                methods
                    .iter()
                    .map(move |m| (v.to_string(), s.to_string(), m.clone()))
            })
        })
        .collect();
    assert_eq!(keys, expected);
    // The swept noise reached the data: the same seed and method differ between the two grid values.
    assert_ne!(
        lines[1].split(',').nth(col("lidar_left_roll_err_deg")),
        lines[1 + 2 * per_point]
            .split(',')
            .nth(col("lidar_left_roll_err_deg"))
    );

    let png = image::open(full.join("range_noise_m.png")).unwrap();
    assert!(png.width() >= 800 && png.height() >= 600);
    let rgb = png.to_rgb8();
    let distinct: std::collections::HashSet<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
    assert!(distinct.len() > 10, "the PNG is blank");
    let svg = std::fs::read_to_string(full.join("range_noise_m.svg")).unwrap();
    assert_eq!(xml_root(&svg), "svg");
    assert!(svg.contains("tolerance"), "no tolerance line in the legend");
    let summary = std::fs::read_to_string(full.join("summary.md")).unwrap();
    assert!(summary.contains("## range σ (`range_noise_m`"), "{summary}");
    assert!(summary.contains("- **paper**:") && summary.contains("- **exact**:"));
    assert!(!summary.contains("Incomplete"));
    // No corpus left behind without --keep.
    assert!(!full.join(".work").exists() && !full.join("datasets").exists());

    // Interrupted after one point (and a half-written dataset left behind), then resumed.
    let resumed = tmp.path().join("resumed");
    stress(&resumed, &["--jobs", "1", "--max-points", "1"]);
    let partial = std::fs::read_to_string(resumed.join("results.csv")).unwrap();
    assert_eq!(partial.lines().count(), 1 + per_point, "{partial}");
    assert!(std::fs::read_to_string(resumed.join("summary.md"))
        .unwrap()
        .contains("Incomplete"));
    std::fs::create_dir_all(resumed.join(".work/range_noise_m=0.06-seed1/frames")).unwrap();
    let o = stress(&resumed, &["--jobs", "1"]);
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(log.contains("3 of 4 points run (1 done before)"), "{log}");
    assert_eq!(
        std::fs::read_to_string(resumed.join("results.csv")).unwrap(),
        csv,
        "the resumed run's CSV differs from the uninterrupted run's"
    );
    assert!(!resumed.join(".work").exists());
}

/// Every file under `dir`, relative path → bytes.
fn tree_bytes(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut std::collections::BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = std::collections::BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

#[test]
fn a_basin_sweep_relabels_one_recording_exactly_and_says_whether_its_breaks_are_loud() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("basin");
    let o = Command::new(env!("CARGO_BIN_EXE_rigcal"))
        .args([
            "stress",
            "--scenario",
            "small",
            "--sweep",
            "nominal_yaw_error_deg=0:20:2",
            "--seeds",
            "1",
            "--quiet",
            "--keep",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // A nominal-only point records what `generate` records for its scenario, byte for byte: the base's scans
    // and images, relabelled with the wrong drawing's manifest.
    let scenario = tmp.path().join("small-wrong-drawing.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_rigcal"))
        .args(["scenario", "small"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut toml = String::from_utf8(o.stdout).unwrap();
    toml.push_str("\n[operator.drawing_error]\nyaw_deg = 20.0\n");
    std::fs::write(&scenario, toml).unwrap();
    let direct = tmp.path().join("direct");
    let o = Command::new(env!("CARGO_BIN_EXE_rigcal"))
        .args(["generate", "--seed", "0", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&direct)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let kept = out.join("datasets/nominal_yaw_error_deg=20-seed0");
    let kept_files: std::collections::BTreeMap<String, Vec<u8>> = tree_bytes(&kept)
        .into_iter()
        .filter(|(k, _)| {
            k == "manifest.json"
                || k == "capture_log.json"
                || k == "scene_static.glb"
                || k.starts_with("frames")
        })
        .collect();
    let direct_files = tree_bytes(&direct);
    assert_eq!(
        kept_files.keys().collect::<Vec<_>>(),
        direct_files.keys().collect::<Vec<_>>()
    );
    for (k, v) in &direct_files {
        assert!(kept_files[k] == *v, "{k} differs from `rigcal generate`'s");
    }
    // The nominal yaws are 20° off the zero point's, in both directions over the sensors.
    let yaws = |dir: &Path| -> Vec<f64> {
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
        m["nominal"]["sensors"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["rotation_deg"][2].as_f64().unwrap())
            .collect()
    };
    let zero = yaws(&out.join("datasets/nominal_yaw_error_deg=0-seed0"));
    let off: Vec<f64> = yaws(&kept).iter().zip(&zero).map(|(a, b)| a - b).collect();
    assert!(off.iter().all(|d| (d.abs() - 20.0).abs() < 1e-9), "{off:?}");

    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("**Every break is loud**") || summary.contains("**Silent failures**"),
        "{summary}"
    );
    assert!(
        summary.contains("- **joint** outcomes (2 rows):"),
        "{summary}"
    );
    // The joint solve of a 20°-off drawing finds the targets (the yaw search), calibrates every sensor, says
    // the nominal is contradicted, and lands where the right drawing's solve lands.
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let row = |value: &str| -> Vec<String> {
        csv.lines()
            .find(|l| l.starts_with(&format!("nominal_yaw_error_deg,{value},0,joint,")))
            .unwrap_or_else(|| panic!("no joint row at {value}:\n{csv}"))
            .split(',')
            .map(str::to_string)
            .collect()
    };
    let (right, wrong) = (row("0"), row("20"));
    assert!(
        !wrong[col("warnings")].contains("not_calibrated"),
        "{wrong:?}"
    );
    assert!(
        wrong[col("warnings")].contains("nominal_contradicted"),
        "{wrong:?}"
    );
    for c in [
        "rel_rot_err_max_deg",
        "rel_trans_err_max_m",
        "overlay_rms_max_px",
    ] {
        let (a, b): (f64, f64) = (
            right[col(c)].parse().unwrap(),
            wrong[col(c)].parse().unwrap(),
        );
        assert!(
            (a - b).abs() <= 0.05 * a.abs() + 1e-4,
            "{c}: {b} at 20° against {a} at 0°"
        );
    }
}
