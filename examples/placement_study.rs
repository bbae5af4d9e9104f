//! How the solve's errors fall with the number of placements (docs/placements.md): every dataset given is solved with the
//! first k placements of one step's frames (the other steps keep all theirs) and verified against its ground
//! truth; the table gives, per k, the mean |error| over the datasets (worst in brackets).
//!
//! ```text
//! for s in 0 1 2 3 4; do cargo run --release -- generate --scenario paper --seed $s --out /tmp/seeds/s$s; done
//! cargo run --release --example placement_study -- [--method exact|paper] /tmp/seeds/s0 … /tmp/seeds/s4
//! ```
//! The frames of a step are recognised from the capture log: target-1 frames, target-2-only frames and
//! target-2 + chessboard frames (the `paper` preset has 3, 3 and 5). A second table keeps every placement and
//! averages only each frame's first k lidar scans (the `paper` preset records 10).

use std::path::{Path, PathBuf};

use rigcal::scenario::TargetKind;
use rigcal::solve::{self, recorded, FrameInput, Method, SolveInput};
use rigcal::verify::{self, Tolerances, VerifyReport};

#[derive(Clone, Copy, PartialEq)]
enum Step {
    Triangle,
    V,
    Board,
}

fn step_of(f: &FrameInput) -> Option<Step> {
    let kinds: Vec<_> = f
        .targets
        .iter()
        .map(|t| (t.kind, t.carries_chessboard))
        .collect();
    if kinds.iter().any(|&(_, b)| b) {
        Some(Step::Board)
    } else if kinds.iter().any(|&(k, _)| k == TargetKind::Triangle) {
        Some(Step::Triangle)
    } else if kinds.iter().any(|&(k, _)| k == TargetKind::VCorner) {
        Some(Step::V)
    } else {
        None
    }
}

fn subset(input: &SolveInput, step: Step, k: usize) -> SolveInput {
    let mut seen = 0;
    let frames = input
        .frames
        .iter()
        .filter(|f| {
            if step_of(f) != Some(step) {
                return true;
            }
            seen += 1;
            seen <= k
        })
        .cloned()
        .collect();
    SolveInput {
        frames,
        ..input.clone()
    }
}

/// `[lidar roll, lidar pitch, lidar yaw, camera angle, focal %, reprojection px]`, worst over sensors/axes.
fn figures(r: &VerifyReport) -> [f64; 6] {
    let mut f = [0.0f64; 6];
    for s in &r.sensors {
        let e = s.rotation_error_deg.map(f64::abs);
        if s.kind == rigcal::scenario::SensorKind::Lidar {
            for k in 0..3 {
                f[k] = f[k].max(e[k]);
            }
        } else {
            f[3] = f[3].max(e[0].max(e[1]).max(e[2]));
            f[4] = f[4].max(s.focal_error_pct.unwrap_or(0.0).abs());
        }
    }
    f[5] = r.reprojection.as_ref().map_or(f64::NAN, |p| p.rms_px);
    f
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut method = Method::Exact;
    let mut dirs: Vec<PathBuf> = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--method" {
            method = match args.next().as_deref() {
                Some("paper") => Method::Paper,
                Some("exact") => Method::Exact,
                Some("joint") => Method::Joint,
                other => return Err(format!("--method: unknown {other:?}").into()),
            };
        } else {
            dirs.push(a.into());
        }
    }
    if dirs.is_empty() {
        return Err("usage: placement_study [--method exact|paper|joint] DATASET…".into());
    }
    let scratch = tempfile::tempdir()?;
    let inputs: Vec<(PathBuf, SolveInput)> = dirs
        .iter()
        .map(|d| recorded::load(d, Some(&recorded::SubPixelDetector)).map(|(i, _)| (d.clone(), i)))
        .collect::<Result<_, _>>()?;
    println!("method {method:?}, {} datasets: {:?}\n", dirs.len(), dirs);
    println!("| step | placements | lidar roll (°) | lidar pitch (°) | lidar yaw (°) | camera angle (°) | focal (%) | reprojection (px RMS) |");
    println!("|---|---|---|---|---|---|---|---|");
    for (step, name) in [
        (Step::Triangle, "1: target 1 per lidar"),
        (Step::V, "2: target 2 per lidar"),
        (Step::Board, "3–4: boards"),
    ] {
        let total = inputs[0]
            .1
            .frames
            .iter()
            .filter(|f| step_of(f) == Some(step))
            .count();
        for k in 1..=total {
            let mut rows = Vec::new();
            for (i, (dir, input)) in inputs.iter().enumerate() {
                rows.push(solve_and_verify(
                    dir,
                    &subset(input, step, k),
                    method,
                    scratch.path(),
                    i,
                )?);
            }
            println!("| {name} | {k} | {} |", cells(&rows));
        }
    }
    println!("\n| scans averaged per frame | lidar roll (°) | lidar pitch (°) | lidar yaw (°) | camera angle (°) | focal (%) | reprojection (px RMS) |");
    println!("|---|---|---|---|---|---|---|");
    for k in [1, 2, 5, 10] {
        let mut rows = Vec::new();
        for (i, dir) in dirs.iter().enumerate() {
            let (input, _) = recorded::load_scans(dir, Some(&recorded::SubPixelDetector), k)?;
            rows.push(solve_and_verify(dir, &input, method, scratch.path(), i)?);
        }
        println!("| {k} | {} |", cells(&rows));
    }
    Ok(())
}

/// Solve `input` (from dataset `dir`), verify it and return its [`figures`].
fn solve_and_verify(
    dir: &Path,
    input: &SolveInput,
    method: Method,
    scratch: &Path,
    i: usize,
) -> Result<[f64; 6], Box<dyn std::error::Error>> {
    let cal = solve::solve(input, method)?;
    let path = scratch.join(format!("cal{i}.json"));
    std::fs::write(&path, serde_json::to_vec_pretty(&cal)?)?;
    let report = verify::verify(
        dir,
        &path,
        &Tolerances::default(),
        &scratch.join(format!("v{i}")),
    )?;
    Ok(figures(&report))
}

/// Every column as `mean (worst)` over the datasets, joined into table cells.
fn cells(rows: &[[f64; 6]]) -> String {
    (0..6)
        .map(|c| {
            let v: Vec<f64> = rows.iter().map(|r| r[c]).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let worst = v.iter().copied().fold(0.0, f64::max);
            format!("{mean:.3} ({worst:.3})")
        })
        .collect::<Vec<_>>()
        .join(" | ")
}
