//! The joint refinement (`--method joint`), two measurements:
//!
//! * `cargo bench --bench joint -- solvers DATASET [REPEATS]` — the same joint problem solved by LM on sparse
//!   rows + dense `n × n` Cholesky (the default) and by the `levenberg-marquardt` crate on the dense Jacobian
//!   (QR); prints both times, their ratio and the largest parameter difference.
//! * `cargo bench --bench joint -- calibration DATASET...` — is the reported 1σ honest? For every dataset with a
//!   ground truth (each seed its own operator draw: tape errors, a principal point off centre), solve `joint`
//!   and, per gauge-free quantity — every sensor pair's relative pose (`relative`, six components), every
//!   sensor's height, the camera's fx, fy, cx, cy — and per gauge quantity (the rig's mean x, y and heading,
//!   `gauge`), count how often `|error| ≤ 3σ` and print the mean and RMS of `error/σ` (a mean beyond ±0.5 is a
//!   bias the noise does not explain). E.g.
//!   `for s in $(seq 100 139); do rigcal generate --scenario paper --seed $s --quiet --out cov/s$s; done`,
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

/// Per quantity: `(name, within 3σ, count, Σz, Σz²)`.
#[derive(Default)]
struct Scores(Vec<(String, usize, usize, f64, f64)>);

impl Scores {
    fn add(&mut self, name: String, err: f64, sigma: f64) {
        let z = err / sigma;
        let i = match self.0.iter().position(|s| s.0 == name) {
            Some(i) => i,
            None => {
                self.0.push((name, 0, 0, 0.0, 0.0));
                self.0.len() - 1
            }
        };
        let s = &mut self.0[i];
        s.1 += usize::from(z.abs() <= 3.0);
        s.2 += 1;
        s.3 += z;
        s.4 += z * z;
    }

    fn print(&self, title: &str) {
        let (mut inside, mut total) = (0, 0);
        let mut worst_mean: f64 = 0.0;
        println!("\n{title}\n| quantity | within 3σ | mean z | RMS z |\n|---|---|---|---|");
        for (name, i, n, z, z2) in &self.0 {
            let mean = z / *n as f64;
            worst_mean = worst_mean.max(mean.abs());
            println!(
                "| {name} | {i}/{n} ({:.0} %) | {mean:+.2} | {:.2} |",
                100.0 * *i as f64 / *n as f64,
                (z2 / *n as f64).sqrt()
            );
            inside += i;
            total += n;
        }
        println!(
            "all: {inside}/{total} ({:.1} %) within 3σ; worst per-quantity fraction within 3σ {:.1} %; largest |mean z| {worst_mean:.2}",
            100.0 * inside as f64 / total.max(1) as f64,
            self.0
                .iter()
                .map(|s| 100.0 * s.1 as f64 / s.2 as f64)
                .fold(100.0, f64::min)
        );
    }
}

fn calibration(dirs: &[String]) {
    use glam::DVec3;
    use rigcal::geometry::RigidTransform;
    let (mut free, mut gauge) = (Scores::default(), Scores::default());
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
        let mut posed = Vec::new();
        for s in &cal.sensors {
            let Some(tr) = truth.sensors.iter().find(|t| t.name == s.name) else {
                continue;
            };
            let r = s.rotation_deg.map(f64::to_radians);
            let est =
                RigidTransform::from_rpy(DVec3::from_array(s.translation_m), r[0], r[1], r[2]);
            posed.push((s.name.clone(), est, tr.pose().to_transform()));
            let Some(u) = s.uncertainty.as_ref() else {
                continue;
            };
            free.add(
                format!("{} height", s.name),
                s.translation_m[2] - tr.translation_m[2],
                u.translation_m[2],
            );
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
                        free.add(format!("{} {name}", s.name), est - want, sd);
                    }
                }
            }
        }
        let mut line = format!("{d} ({:.1} s):", t.elapsed().as_secs_f64());
        for p in rigcal::verify::errors::pair_errors(&posed, &cal.relative) {
            let Some(z) = p.normalised else { continue };
            const AXES: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
            for (k, axis) in AXES.iter().enumerate() {
                let err = if k < 3 {
                    p.translation_error_m[k]
                } else {
                    p.rotation_error_deg[k - 3]
                };
                free.add(format!("{}→{} {axis}", p.parent, p.child), err, err / z[k]);
            }
            line += &format!(
                " {}→{} {:.4}°",
                p.parent, p.child, p.rotation_error_total_deg
            );
        }
        let est: Vec<RigidTransform> = posed.iter().map(|p| p.1).collect();
        let tru: Vec<RigidTransform> = posed.iter().map(|p| p.2).collect();
        if let Some(g) = rigcal::verify::errors::gauge_errors(&est, &tru, cal.gauge.clone()) {
            if let Some(st) = &g.stated {
                gauge.add("x".into(), g.position_error_m[0], st.position_sigma_m[0]);
                gauge.add("y".into(), g.position_error_m[1], st.position_sigma_m[1]);
                gauge.add("heading".into(), g.heading_error_deg, st.heading_sigma_deg);
            }
        }
        println!("{line}");
    }
    free.print("Gauge-free quantities (relative poses, heights, intrinsics)");
    gauge.print("The gauge (the rig's mean x, y and heading)");
}
