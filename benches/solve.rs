//! Solve time of a recorded dataset, every method (paper, exact, joint), and — when the manifest carries a ground truth — the
//! errors of the result (read here only to report; the solver never sees it).
//!
//! `cargo bench --bench solve -- [DATASET_DIR] [REPEATS]` (default `datasets/paper`, 5 repeats). The ratio
//! printed is exact / paper on the same data in the same run.

use std::path::PathBuf;
use std::time::Instant;

use rigcal::dataset::read_manifest;
use rigcal::solve::{recorded, solve, solve_dataset_with, Calibration, Method, SubPixelDetector};

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let dir = PathBuf::from(args.first().map_or("datasets/paper", String::as_str));
    let repeats: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    if !dir.join("manifest.json").exists() {
        println!("no dataset at {} (make one: cargo run --release -- generate --scenario paper --out {})", dir.display(), dir.display());
        return;
    }
    let t = Instant::now();
    let (input, _) = match recorded::load(&dir, Some(&SubPixelDetector)) {
        Ok(x) => x,
        Err(e) => {
            println!("cannot read {}: {e}", dir.display());
            return;
        }
    };
    let load_s = t.elapsed().as_secs_f64();
    println!(
        "dataset {}: {} frames, load + corner detection {:.1} ms",
        dir.display(),
        input.frames.len(),
        1e3 * load_s
    );
    let truth = read_manifest(&dir).ok().and_then(|m| m.ground_truth);
    let mut times = Vec::new();
    for method in [Method::Paper, Method::Exact, Method::Joint] {
        let mut best = f64::INFINITY;
        let mut cal = None;
        for _ in 0..repeats.max(1) {
            let t = Instant::now();
            let c = solve(&input, method);
            best = best.min(t.elapsed().as_secs_f64());
            cal = Some(c);
        }
        times.push(best);
        println!("{method:?}: solve {:.2} ms (best of {repeats})", 1e3 * best);
        match cal {
            Some(Ok(c)) => {
                print_errors(&c, truth.as_ref());
                // `SOLVE_BENCH_OUT=DIR` keeps each method's calibration.json for inspection.
                if let Ok(out) = std::env::var("SOLVE_BENCH_OUT") {
                    let path = PathBuf::from(out)
                        .join(format!("calibration_{method:?}.json").to_lowercase());
                    let _ =
                        std::fs::write(&path, serde_json::to_vec_pretty(&c).unwrap_or_default());
                }
            }
            Some(Err(e)) => println!("  failed: {e}"),
            None => {}
        }
    }
    println!("ratio exact/paper: {:.2}", times[1] / times[0]);
    let t = Instant::now();
    let _ = solve_dataset_with(&dir, Method::Exact, Some(&SubPixelDetector));
    println!(
        "end to end (read, detect, exact solve): {:.1} ms",
        1e3 * t.elapsed().as_secs_f64()
    );
}

fn print_errors(cal: &Calibration, truth: Option<&rigcal::dataset::GroundTruthRig>) {
    for s in &cal.sensors {
        let line = match truth.and_then(|t| t.sensors.iter().find(|x| x.name == s.name)) {
            Some(t) => {
                let e: Vec<String> = (0..3)
                    .map(|k| format!("{:+.4}", s.rotation_deg[k] - t.rotation_deg[k]))
                    .collect();
                let f = match (s.focal_mm, t.camera.as_ref()) {
                    (Some(f), Some(c)) => {
                        format!(", focal {:+.3} %", 100.0 * (f / c.focal_mm - 1.0))
                    }
                    _ => String::new(),
                };
                format!("error roll/pitch/yaw [{}]°{f}", e.join(", "))
            }
            None => format!("{:?}", s.rotation_deg),
        };
        println!("  {}: {line}", s.name);
    }
    for w in &cal.warnings {
        println!(
            "  warning: {}",
            serde_json::to_string(w).unwrap_or_default()
        );
    }
}
