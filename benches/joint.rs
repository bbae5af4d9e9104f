//! The joint refinement (`--method joint`), two measurements:
//!
//! * `cargo bench --bench joint -- solvers DATASET [REPEATS]` — the same joint problem solved by LM on sparse
//!   rows + dense `n × n` Cholesky (the default) and by the `levenberg-marquardt` crate on the dense Jacobian
//!   (QR); prints both times, their ratio and the largest parameter difference.
//! * `cargo bench --bench joint -- calibration DATASET...` — the covariance calibration test of issue 5: for
//!   every dataset with a ground truth, solve `joint` and count, per estimated parameter (lidar and camera pose,
//!   fx, fy, cx, cy), how often `|error| ≤ 3σ` (σ from calibration.json's `uncertainty`). Made cheap with
//!   datasets generated at 4 camera samples per pixel, e.g.
//!   `rigcal scenario paper | sed 's/^samples_per_pixel = 64/samples_per_pixel = 4/' > p4.toml` and
//!   `for s in $(seq 100 139); do rigcal generate --scenario p4.toml --seed $s --quiet --out cov/s$s; done`,
//!   then `cargo bench --bench joint -- calibration cov/s*`.

use std::path::PathBuf;
use std::time::Instant;

use rigcal::dataset::read_manifest;
use rigcal::solve::joint::{self, JointOptions, LinearSolver};
use rigcal::solve::{recorded, solve, Method, SubPixelDetector};

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    match args.first().map(String::as_str) {
        Some("solvers") => solvers(&args[1..]),
        Some("calibration") => calibration(&args[1..]),
        _ => println!("usage: cargo bench --bench joint -- solvers DATASET [REPEATS] | calibration DATASET..."),
    }
}

fn solvers(args: &[String]) {
    let dir = PathBuf::from(args.first().map_or("datasets/paper", String::as_str));
    let repeats: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let Ok((input, _)) = recorded::load(&dir, Some(&SubPixelDetector)) else {
        println!("no dataset at {}", dir.display());
        return;
    };
    let Ok(exact) = solve(&input, Method::Exact) else {
        println!("exact solve failed");
        return;
    };
    let Some((problem, _)) = joint::build(&input, &exact, &JointOptions::default()) else {
        println!("nothing to refine");
        return;
    };
    println!(
        "{}: joint problem {} unknowns × {} residuals",
        dir.display(),
        problem.parameter_count(),
        problem.residual_count()
    );
    let mut results = Vec::new();
    for solver in [LinearSolver::Sparse, LinearSolver::Dense] {
        let mut best = f64::INFINITY;
        let mut x = None;
        for _ in 0..repeats.max(1) {
            let mut p = problem.clone();
            let t = Instant::now();
            let out = joint::refine_problem(&mut p, solver);
            best = best.min(t.elapsed().as_secs_f64());
            println!(
                "  {solver:?}: {:.1} ms, cost {:.6}, {} evaluations, {}",
                1e3 * t.elapsed().as_secs_f64(),
                out.summary.cost,
                out.summary.evaluations,
                out.summary.termination
            );
            x = Some(out.x);
        }
        results.push((best, x));
    }
    if let [(ts, Some(xs)), (td, Some(xd))] = &results[..] {
        println!(
            "best: sparse {:.1} ms, dense {:.1} ms, ratio dense/sparse {:.2}; max |Δx| {:.2e}",
            1e3 * ts,
            1e3 * td,
            td / ts,
            (xs - xd).abs().max()
        );
    }
}

fn calibration(dirs: &[String]) {
    // (name, within 3σ, total, Σ z²)
    let mut stats: Vec<(String, usize, usize, f64)> = Vec::new();
    let mut add = |name: String, err: f64, sigma: f64| {
        let z = err / sigma;
        let i = match stats.iter().position(|s| s.0 == name) {
            Some(i) => i,
            None => {
                stats.push((name, 0, 0, 0.0));
                stats.len() - 1
            }
        };
        stats[i].1 += usize::from(z.abs() <= 3.0);
        stats[i].2 += 1;
        stats[i].3 += z * z;
    };
    for d in dirs {
        let dir = PathBuf::from(d);
        let Some(truth) = read_manifest(&dir).ok().and_then(|m| m.ground_truth) else {
            println!("{d}: no ground truth, skipped");
            continue;
        };
        let t = Instant::now();
        let cal = match rigcal::solve::solve_dataset(&dir, Method::Joint) {
            Ok(c) => c,
            Err(e) => {
                println!("{d}: {e}");
                continue;
            }
        };
        let mut line = format!("{d} ({:.1} s):", t.elapsed().as_secs_f64());
        for s in &cal.sensors {
            let (Some(tr), Some(u)) = (
                truth.sensors.iter().find(|t| t.name == s.name),
                s.uncertainty.as_ref(),
            ) else {
                continue;
            };
            for k in 0..3 {
                let e = s.rotation_deg[k] - tr.rotation_deg[k];
                add(
                    format!("{} {}", s.name, ["roll", "pitch", "yaw"][k]),
                    e,
                    u.rotation_deg[k],
                );
                line += &format!(" {:+.1}", e / u.rotation_deg[k]);
                let e = s.translation_m[k] - tr.translation_m[k];
                add(
                    format!("{} t{}", s.name, ["x", "y", "z"][k]),
                    e,
                    u.translation_m[k],
                );
            }
            if let Some(cam) = tr.camera.as_ref() {
                for (name, est, sd, want) in [
                    ("fx", s.fx_px, u.fx_px, cam.fx_px()),
                    ("fy", s.fy_px, u.fy_px, cam.fy_px()),
                    (
                        "cx",
                        s.principal_point_px.map(|p| p[0]),
                        u.principal_point_px.map(|p| p[0]),
                        cam.principal_point_px[0],
                    ),
                    (
                        "cy",
                        s.principal_point_px.map(|p| p[1]),
                        u.principal_point_px.map(|p| p[1]),
                        cam.principal_point_px[1],
                    ),
                ] {
                    if let (Some(est), Some(sd)) = (est, sd) {
                        add(format!("{} {name}", s.name), est - want, sd);
                    }
                }
            }
        }
        println!("{line}  (rotation z-scores)");
    }
    let (mut inside, mut total) = (0, 0);
    println!("| parameter | within 3σ | RMS z |\n|---|---|---|");
    for (name, i, n, z2) in &stats {
        println!(
            "| {name} | {i}/{n} ({:.0} %) | {:.2} |",
            100.0 * *i as f64 / *n as f64,
            (z2 / *n as f64).sqrt()
        );
        inside += i;
        total += n;
    }
    println!(
        "all parameters: {inside}/{total} ({:.1} %) within 3σ",
        100.0 * inside as f64 / total.max(1) as f64
    );
}
