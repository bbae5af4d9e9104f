//! Replays the corpus of malformed inputs in `tests/corpus/`: every case listed in `tests/corpus/README.md`
//! gives the error (or the reading) the table states, fast and without a panic; every file there is listed.
//! Every error names the file; the validation layer's (`rigcal::validate`) names every problem of it.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rigcal::dataset::{self, pcd, shard, RigDescription};
use rigcal::scenario::LoadedScenario;
use rigcal::scene::gltf_io;

/// Longest a case may take: a reader that allocates or loops without bound would take far longer (or abort).
const MAX_CASE_TIME: Duration = Duration::from_secs(5);

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus")
}

struct Case {
    path: String,
    error: bool,
    fragments: Vec<String>,
}

/// The rows of the README's table: `| path | error or reads | "fragment" "fragment" … |`.
fn cases() -> Vec<Case> {
    let readme = std::fs::read_to_string(corpus_dir().join("README.md")).unwrap();
    readme
        .lines()
        .filter_map(|l| {
            let cols: Vec<&str> = l
                .trim()
                .trim_matches('|')
                .split('|')
                .map(str::trim)
                .collect();
            let [path, outcome, fragments] = cols[..] else {
                return None;
            };
            let error = match outcome {
                "error" => true,
                "reads" => false,
                _ => return None,
            };
            let fragments: Vec<String> = fragments
                .split('"')
                .skip(1)
                .step_by(2)
                .map(str::to_string)
                .collect();
            assert!(!fragments.is_empty(), "README row {l:?} states no fragment");
            Some(Case {
                path: path.to_string(),
                error,
                fragments,
            })
        })
        .collect()
}

/// The rig capture logs and calibrations of the corpus are read against: the `small` preset's nominal rig as
/// `generate --seed 0` states it (`lidar_left`, `lidar_right`, `camera`).
fn small_rig() -> RigDescription {
    let small = LoadedScenario::load("small").unwrap();
    rigcal::generate::manifest_for(&small.scenario, &Default::default()).nominal
}

/// Reads one case as its format's reader does: `Ok(summary)` or `Err(message)`.
fn replay(path: &Path, scratch: &Path) -> Result<String, String> {
    let kind = path
        .strip_prefix(corpus_dir())
        .ok()
        .and_then(|p| p.iter().next())
        .and_then(|k| k.to_str())
        .unwrap_or("");
    match kind {
        "pcd" => pcd::read_cloud(path)
            .map(|c| format!("{} points, {} no return", c.points.len(), c.no_return))
            .map_err(|e| e.to_string()),
        "gltf" => {
            let bytes = std::fs::read(path).unwrap();
            gltf_io::read_glb(&bytes, &path.display().to_string())
                .map(|s| format!("{} triangles", s.triangle_count()))
                .map_err(|e| e.to_string())
        }
        "shard" => {
            let out = scratch.join("merged");
            let r = shard::merge(&[path.to_path_buf()], &out)
                .map(|s| format!("{} frames", s.frames))
                .map_err(|e| e.to_string());
            assert!(
                r.is_ok() || !out.exists(),
                "a failed merge left {}",
                out.display()
            );
            r
        }
        "manifest" => dataset::read_manifest_file(path)
            .map(|m| {
                format!(
                    "{} sensors, {}",
                    m.nominal.sensors.len(),
                    if m.ground_truth.is_some() {
                        "ground truth"
                    } else {
                        "no ground truth"
                    }
                )
            })
            .map_err(|e| e.to_string()),
        "capture_log" => dataset::read_capture_log(path, &small_rig())
            .map(|l| format!("{} frames", l.frames.len()))
            .map_err(|e| e.to_string()),
        "calibration" => rigcal::calibration::read(path, &small_rig())
            .map(|c| format!("{} sensors", c.sensors.len()))
            .map_err(|e| e.to_string()),
        "scenario" => LoadedScenario::load(&path.display().to_string())
            .map(|l| {
                let warnings = l.scenario.warnings();
                let mut s = format!(
                    "{} frames, {} warnings",
                    l.scenario.frames.len(),
                    warnings.len()
                );
                for w in warnings {
                    s.push_str(&format!("\n{w}"));
                }
                s
            })
            .map_err(|e| e.to_string()),
        other => panic!("{}: no reader for corpus kind {other:?}", path.display()),
    }
}

#[test]
fn every_corpus_case_gives_its_stated_error() {
    let cases = cases();
    assert!(cases.len() >= 15, "only {} cases parsed", cases.len());
    let scratch = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for case in &cases {
        let path = corpus_dir().join(&case.path);
        assert!(
            path.exists(),
            "tests/corpus/{} is listed but missing",
            case.path
        );
        let started = Instant::now();
        let result = std::panic::catch_unwind(|| replay(&path, scratch.path()));
        let took = started.elapsed();
        let Ok(result) = result else {
            failures.push(format!("{}: panicked", case.path));
            continue;
        };
        if took > MAX_CASE_TIME {
            failures.push(format!("{}: took {took:?}", case.path));
        }
        let text = match (&result, case.error) {
            (Err(e), true) => {
                if !e.contains(&case.path) {
                    failures.push(format!(
                        "{}: the error does not name the file: {e}",
                        case.path
                    ));
                }
                e
            }
            (Ok(s), false) => s,
            (Ok(s), true) => {
                failures.push(format!("{}: read ({s}) but must fail", case.path));
                continue;
            }
            (Err(e), false) => {
                failures.push(format!("{}: must read but failed: {e}", case.path));
                continue;
            }
        };
        for f in &case.fragments {
            if !text.contains(f.as_str()) {
                failures.push(format!("{}: expected {f:?} in: {text}", case.path));
            }
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

/// Every file under `tests/corpus/` belongs to a listed case (a shard case is a directory).
#[test]
fn every_corpus_file_is_a_listed_case() {
    let listed: Vec<PathBuf> = cases().iter().map(|c| PathBuf::from(&c.path)).collect();
    let mut stack = vec![corpus_dir()];
    let mut unlisted = Vec::new();
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let rel = p.strip_prefix(corpus_dir()).unwrap().to_path_buf();
            if rel != Path::new("README.md") && !listed.iter().any(|l| rel.starts_with(l)) {
                unlisted.push(rel.display().to_string());
            }
        }
    }
    assert!(
        unlisted.is_empty(),
        "not listed in tests/corpus/README.md: {unlisted:?}"
    );
}
