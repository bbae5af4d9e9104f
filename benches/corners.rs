//! Chessboard corner detector bench: accuracy vs ground truth and time per image, next to OpenCV's
//! `findChessboardCornersSB` + `CALIB_CB_ACCURACY` on the same images.
//!
//! `cargo bench --bench corners` renders the image set into `bench/out/` (PNG + `truth.json`), times
//! `rigcal::solve::chessboard::detect` on every image, runs `python3 bench/opencv_detector.py` on the same
//! files (skipped with a note when Python or OpenCV is missing) and prints, per image set and slant, both
//! detectors' mean corner error, detection count and time per image, and the ratios. With
//! `RIGCAL_BENCH_DATASET=DIR` the labelled camera frames of a generated dataset are added as set `dataset`.
//!
//! Sets: `ideal` — exact area-integrated 16×16-supersampled renders, linear, 8-bit, no blur or noise;
//! `ccd` — PSF σ 0.5 px, shot + read noise, gamma 2.2. Boards 4–15 m away (squares ≈ 6–23 px), the
//! paper preset's camera (f ≈ 912 px) and board (7 × 5 inner corners, 0.1 m squares).

#[path = "../src/solve/chessboard/synth.rs"]
mod synth;

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use rigcal::solve::chessboard::detect;
use serde_json::{json, Value};
use synth::{render, SynthBoard, SynthCamera, SynthOptions, SynthPose};

const SLANTS_DEG: [f64; 4] = [0.0, 10.0, 25.0, 45.0];
const DISTANCES_M: [f64; 6] = [4.0, 6.0, 8.0, 10.0, 12.5, 15.0];
const TIMING_REPEATS: usize = 5;
const OUT_DIR: &str = "bench/out";
/// Set this to a dataset folder (`rigcal generate …`) to add its labelled camera frames as set `dataset`
/// (one row, all slants).
const DATASET_ENV: &str = "RIGCAL_BENCH_DATASET";
/// The slant column of rows that mix slants.
const ALL_SLANTS: f64 = -1.0;

/// Adds every frame of a generated dataset that has chessboard labels: truth from `labels.json`.
fn bench_dataset(
    dir: &Path,
    truth: &mut Vec<Value>,
    ours: &mut Vec<Value>,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut frames: Vec<_> = std::fs::read_dir(dir.join("frames"))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .collect();
    frames.sort();
    for frame in frames {
        let Ok(text) = std::fs::read_to_string(frame.join("labels.json")) else {
            continue;
        };
        let labels: Value = serde_json::from_str(&text)?;
        let Some(targets) = labels["targets"].as_array() else {
            continue;
        };
        for target in targets {
            let Some(cam) = target["cameras"]["camera"].as_object() else {
                continue;
            };
            let (Some(corners), Some(grid)) = (cam.get("corners_px"), cam.get("grid")) else {
                continue;
            };
            let corners: Vec<[f64; 2]> = serde_json::from_value(corners.clone())?;
            let grid: [u32; 2] = serde_json::from_value(grid.clone())?;
            let png = frame.join("camera.png");
            let image = image::open(&png)?.to_luma8();
            let mut best = f64::INFINITY;
            let mut result = None;
            for _ in 0..TIMING_REPEATS {
                let t = Instant::now();
                let r = detect(&image, grid)?;
                best = best.min(t.elapsed().as_secs_f64());
                result = r;
            }
            let err = result.as_ref().map(|b| {
                b.corners_px
                    .iter()
                    .zip(&corners)
                    .map(|(a, t)| (a[0] - t[0]).hypot(a[1] - t[1]))
                    .sum::<f64>()
                    / corners.len() as f64
            });
            let file = png.canonicalize()?.to_string_lossy().into_owned();
            ours.push(
                json!({ "file": file, "found": err.is_some(), "mean_err_px": err, "time_s": best }),
            );
            truth.push(json!({
                "file": file, "set": "dataset", "slant_deg": ALL_SLANTS,
                "inner_corners": grid, "corners_px": corners,
            }));
        }
    }
    Ok(())
}

struct Row {
    found: usize,
    total: usize,
    err_sum: f64,
    err_n: usize,
    time_s: f64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = root.join(OUT_DIR);
    std::fs::create_dir_all(&out)?;
    let board = SynthBoard::paper();
    let camera = SynthCamera::paper();
    let mut truth = Vec::new();
    let mut ours = Vec::new();
    for (set, base) in [
        ("ideal", SynthOptions::ideal()),
        ("ccd", SynthOptions::noisy(0)),
    ] {
        for &slant in &SLANTS_DEG {
            for (k, &distance) in DISTANCES_M.iter().enumerate() {
                // Vary the side of the slant, the board's place in the image and its roll; the sub-pixel
                // phase follows from the pose.
                let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                let offset = [
                    0.37 * distance * ((k as f64) * 0.9).sin() * 0.3,
                    0.11 * distance * ((k as f64) * 1.7).cos() * 0.3,
                ];
                let roll = 2.0 * ((k as f64) * 2.3).sin();
                let pose = SynthPose::slanted(distance, offset, sign * slant, roll);
                let opts = SynthOptions {
                    seed: 1000 + k as u64 + (slant as u64) * 10,
                    ..base
                };
                let frame = render(&board, &camera, &pose, &opts);
                let file = format!("{set}_s{slant:02}_{k}.png");
                frame.image.save(out.join(&file))?;
                // Time our detector.
                let mut best = f64::INFINITY;
                let mut result = None;
                for _ in 0..TIMING_REPEATS {
                    let t = Instant::now();
                    let r = detect(&frame.image, board.inner_corners)?;
                    best = best.min(t.elapsed().as_secs_f64());
                    result = r;
                }
                let err = result.as_ref().map(|b| {
                    b.corners_px
                        .iter()
                        .zip(&frame.corners_px)
                        .map(|(a, t)| (a[0] - t[0]).hypot(a[1] - t[1]))
                        .sum::<f64>()
                        / frame.corners_px.len() as f64
                });
                ours.push(json!({ "file": file, "found": err.is_some(), "mean_err_px": err, "time_s": best }));
                truth.push(json!({
                    "file": file, "set": set, "slant_deg": slant, "distance_m": distance,
                    "inner_corners": board.inner_corners, "corners_px": frame.corners_px,
                }));
            }
        }
    }
    if let Ok(dir) = std::env::var(DATASET_ENV) {
        bench_dataset(Path::new(&dir), &mut truth, &mut ours)?;
    }
    std::fs::write(
        out.join("truth.json"),
        serde_json::to_string_pretty(&Value::Array(truth.clone()))?,
    )?;
    std::fs::write(
        out.join("rigcal.json"),
        serde_json::to_string_pretty(&Value::Array(ours.clone()))?,
    )?;

    let script = root.join("bench/opencv_detector.py");
    let opencv: Option<Vec<Value>> = Command::new("python3")
        .arg(&script)
        .arg(out.join("truth.json"))
        .arg(out.join("opencv.json"))
        .status()
        .ok()
        .filter(|s| s.success())
        .and_then(|_| std::fs::read_to_string(out.join("opencv.json")).ok())
        .and_then(|s| serde_json::from_str(&s).ok());
    if opencv.is_none() {
        println!("(OpenCV peer not run: needs python3 + `pip install opencv-python-headless`)");
    }

    let summarise = |results: &[Value], set: &str, slant: f64| -> Row {
        let mut row = Row {
            found: 0,
            total: 0,
            err_sum: 0.0,
            err_n: 0,
            time_s: 0.0,
        };
        for (r, t) in results.iter().zip(&truth) {
            if t["set"] != set || t["slant_deg"].as_f64() != Some(slant) {
                continue;
            }
            row.total += 1;
            row.time_s += r["time_s"].as_f64().unwrap_or(f64::NAN);
            if let Some(e) = r["mean_err_px"].as_f64() {
                row.found += 1;
                row.err_sum += e;
                row.err_n += 1;
            }
        }
        row
    };
    println!(
        "{:7} {:>5} | {:>9} {:>6} {:>8} | {:>9} {:>6} {:>8} | {:>9} {:>9}",
        "set",
        "slant",
        "rigcal px",
        "found",
        "ms/img",
        "opencv px",
        "found",
        "ms/img",
        "err ratio",
        "time ratio"
    );
    let mut groups: Vec<(String, f64)> = Vec::new();
    for t in &truth {
        let key = (
            t["set"].as_str().unwrap_or("").to_string(),
            t["slant_deg"].as_f64().unwrap_or(f64::NAN),
        );
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    for (set, slant) in &groups {
        let (set, slant) = (set.as_str(), *slant);
        {
            let a = summarise(&ours, set, slant);
            let a_err = a.err_sum / a.err_n.max(1) as f64;
            let a_ms = 1e3 * a.time_s / a.total as f64;
            let slant_label = if slant == ALL_SLANTS {
                "all".to_string()
            } else {
                format!("{slant}°")
            };
            let mut line = format!(
                "{set:7} {slant_label:>5} | {a_err:>9.4} {:>6} {a_ms:>8.2} |",
                format!("{}/{}", a.found, a.total)
            );
            if let Some(cv) = &opencv {
                let b = summarise(cv, set, slant);
                let b_err = b.err_sum / b.err_n.max(1) as f64;
                let b_ms = 1e3 * b.time_s / b.total as f64;
                line += &format!(
                    " {b_err:>9.4} {:>6} {b_ms:>8.2} | {:>9.3} {:>9.3}",
                    format!("{}/{}", b.found, b.total),
                    a_err / b_err,
                    a_ms / b_ms
                );
            }
            println!("{line}");
        }
    }
    println!("ratios are rigcal / OpenCV (below 1 = rigcal better); times are the best of {TIMING_REPEATS} runs, one thread");
    Ok(())
}
