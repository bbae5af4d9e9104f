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
