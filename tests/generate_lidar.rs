//! Generated lidar data checked: geometry against an analytic intersection, the ground-truth
//! pose, determinism across seeds and thread counts, and clear errors on bad input.

mod files;
use files::files_under;
use std::path::Path;
use std::process::Command;

use glam::DVec3;
use rigcal::dataset::{self, pcd, FrameLabels, Manifest};
use rigcal::geometry::beam_direction;
use rigcal::scenario::TargetKind;

fn rigcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rigcal"))
}

/// Runs `rigcal generate`; the lidars only unless `args` holds the marker `--with-camera` (not passed on).
fn generate(args: &[&str], out: &Path, threads: Option<usize>) {
    let mut cmd = rigcal();
    let real: Vec<&str> = args
        .iter()
        .copied()
        .filter(|a| *a != "--with-camera")
        .collect();
    cmd.arg("generate")
        .args(&real)
        .arg("--out")
        .arg(out)
        .arg("--quiet");
    if !args.contains(&"--with-camera") {
        cmd.args(["--sensors", "lidar_left,lidar_right"]);
    }
    if let Some(n) = threads {
        cmd.env("RAYON_NUM_THREADS", n.to_string());
    }
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "generate failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Plane of a triangle/V face through three points: (unit normal, offset).
fn plane(a: DVec3, b: DVec3, c: DVec3) -> (DVec3, f64) {
    let n = (b - a).cross(c - a).normalize();
    (n, n.dot(a))
}

/// The planes a target's surfaces lie in, from its ground-truth key points.
fn target_planes(kind: TargetKind, kp: &[[f64; 3]]) -> Vec<(DVec3, f64)> {
    let p: Vec<DVec3> = kp.iter().map(|v| DVec3::from_array(*v)).collect();
    match kind {
        TargetKind::Triangle => vec![plane(p[0], p[1], p[2])],
        // apex bottom, apex top, face end a, face end b
        TargetKind::VCorner => vec![plane(p[0], p[1], p[2]), plane(p[0], p[1], p[3])],
        TargetKind::Chessboard => vec![plane(p[0], p[1], p[7])],
    }
}

struct Frame {
    labels: FrameLabels,
    scans: Vec<(String, Vec<pcd::PcdPoint>)>,
}

fn load(dir: &Path) -> (Manifest, Vec<Frame>) {
    let manifest = dataset::read_manifest(dir).unwrap();
    let mut frames = Vec::new();
    for (_, fdir) in dataset::list_frames(dir).unwrap() {
        let labels: FrameLabels = dataset::read_json(&fdir.join("labels.json")).unwrap();
        let mut scans = Vec::new();
        for s in &manifest.ground_truth.as_ref().unwrap().sensors {
            if s.lidar.is_some() {
                scans.push((
                    s.name.clone(),
                    pcd::read(&fdir.join(format!("{}.pcd", s.name))).unwrap(),
                ));
            }
        }
        frames.push(Frame { labels, scans });
    }
    (manifest, frames)
}

#[test]
fn ideal_ranges_match_an_analytic_ray_plane_intersection() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ideal");
    generate(&["--scenario", "small", "--ideal"], &out, None);
    let (manifest, frames) = load(&out);
    let truth = manifest.ground_truth.unwrap();
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for f in &frames {
        for (name, points) in &f.scans {
            let sensor = truth.sensors.iter().find(|s| &s.name == name).unwrap();
            let vehicle_from_lidar = sensor.pose().to_transform();
            for p in points.iter().filter(|p| p.target != 0) {
                let label = f.labels.targets.iter().find(|t| t.id == p.target).unwrap();
                let dir_in_lidar =
                    beam_direction(p.azimuth_deg.to_radians(), p.elevation_deg.to_radians());
                let origin = vehicle_from_lidar.translation;
                let dir = vehicle_from_lidar.transform_vector(dir_in_lidar);
                // The nearest intersection with any of the target's planes that lies in front.
                let analytic = target_planes(label.kind, &label.key_points_in_vehicle)
                    .iter()
                    .filter_map(|(n, d)| {
                        let t = (d - n.dot(origin)) / n.dot(dir);
                        (t > 0.0).then_some(t)
                    })
                    .fold(f64::INFINITY, |best, t| {
                        if (t - p.range_m).abs() < (best - p.range_m).abs() {
                            t
                        } else {
                            best
                        }
                    });
                let err = (analytic - p.range_m).abs();
                worst = worst.max(err);
                assert!(
                    err <= 1e-3,
                    "{name} layer {} beam {}: range {} vs analytic {analytic}",
                    p.layer,
                    p.beam,
                    p.range_m
                );
                // The point, taken to the vehicle frame with vehicle_from_lidar, is where the ray meets the plane.
                let point_in_vehicle =
                    vehicle_from_lidar.transform_point(DVec3::new(p.x, p.y, p.z));
                let expected = origin + dir * analytic;
                assert!((point_in_vehicle - expected).length() <= 1e-3);
                checked += 1;
            }
        }
    }
    assert!(checked > 200, "only {checked} target returns checked");
    eprintln!("checked {checked} target returns, worst |Δrange| = {worst:.2e} m");
}

#[test]
fn noisy_points_land_on_the_target_planes_with_the_true_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("noisy");
    generate(&["--scenario", "small", "--seed", "7"], &out, None);
    let (manifest, frames) = load(&out);
    let truth = manifest.ground_truth.unwrap();
    let model = truth.sensors[0].lidar.clone().unwrap();
    // 4σ of the range noise plus half a quantisation step, plus the beam footprint's spread on a slanted face.
    let tolerance = 4.0 * model.range_noise_sigma_m + model.range_quantization_m / 2.0 + 0.03;
    let mut residuals = Vec::new();
    for f in &frames {
        for (name, points) in &f.scans {
            let vehicle_from_lidar = truth
                .sensors
                .iter()
                .find(|s| &s.name == name)
                .unwrap()
                .pose()
                .to_transform();
            for p in points.iter().filter(|p| p.target != 0 && p.echo == 0) {
                let label = f.labels.targets.iter().find(|t| t.id == p.target).unwrap();
                let q = vehicle_from_lidar.transform_point(DVec3::new(p.x, p.y, p.z));
                let d = target_planes(label.kind, &label.key_points_in_vehicle)
                    .iter()
                    .map(|(n, off)| (n.dot(q) - off).abs())
                    .fold(f64::INFINITY, f64::min);
                residuals.push(d);
            }
        }
    }
    assert!(residuals.len() > 200);
    let inside =
        residuals.iter().filter(|&&d| d <= tolerance).count() as f64 / residuals.len() as f64;
    let rms = (residuals.iter().map(|d| d * d).sum::<f64>() / residuals.len() as f64).sqrt();
    eprintln!(
        "{} points, rms plane distance {rms:.4} m, {:.1} % within {tolerance:.3} m",
        residuals.len(),
        inside * 100.0
    );
    assert!(
        inside > 0.98,
        "only {:.1} % of target returns within {tolerance} m of their plane",
        inside * 100.0
    );
    // And with a wrong pose they do not: 1° of yaw moves points at 5–10 m by 9–17 cm.
    assert!(rms < 0.06, "rms {rms}");
}

fn assert_same_tree(a: &Path, b: &Path) {
    let (fa, fb) = (files_under(a), files_under(b));
    assert_eq!(fa, fb);
    for f in &fa {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{} differs",
            f.display()
        );
    }
}

#[test]
fn same_seed_gives_byte_identical_datasets_for_any_thread_count() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c, d) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
        tmp.path().join("d"),
    );
    // Camera included: PNG and EXR must be byte-identical too.
    generate(
        &["--scenario", "small", "--seed", "42", "--with-camera"],
        &a,
        Some(1),
    );
    generate(
        &["--scenario", "small", "--seed", "42", "--with-camera"],
        &b,
        Some(2),
    );
    generate(
        &["--scenario", "small", "--seed", "42", "--with-camera"],
        &c,
        Some(2),
    );
    assert!(
        a.join("frames/000000/camera.png").exists() && a.join("frames/000000/camera.exr").exists()
    );
    assert_same_tree(&a, &b);
    assert_same_tree(&b, &c);
    // A different seed changes the noise.
    generate(
        &["--scenario", "small", "--seed", "43", "--with-camera"],
        &d,
        Some(2),
    );
    assert_ne!(
        std::fs::read(a.join("frames/000000/camera.png")).unwrap(),
        std::fs::read(d.join("frames/000000/camera.png")).unwrap()
    );
    let pcd_a = std::fs::read(a.join("frames/000000/lidar_left.pcd")).unwrap();
    let pcd_d = std::fs::read(d.join("frames/000000/lidar_left.pcd")).unwrap();
    assert_ne!(pcd_a, pcd_d);
}

/// Runs `generate` on a scenario file and returns (exit code, stderr); asserts no dataset is left.
fn generate_bad(scenario_src: &str, extra_files: &[(&str, &[u8])]) -> (i32, String) {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("bad.toml");
    std::fs::write(&path, scenario_src).unwrap();
    for (name, bytes) in extra_files {
        std::fs::write(tmp.path().join(name), bytes).unwrap();
    }
    let out = tmp.path().join("out");
    let o = rigcal()
        .args(["generate", "--quiet", "--scenario"])
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    assert!(
        !out.exists(),
        "a dataset directory was left behind: {stderr}"
    );
    (o.status.code().unwrap_or(-1), stderr)
}

fn paper_src() -> String {
    let o = rigcal().args(["scenario", "paper"]).output().unwrap();
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn malformed_toml_is_a_clear_error() {
    let src = paper_src().replacen("[[sensors]]", "[[sensors]", 1);
    let (code, err) = generate_bad(&src, &[]);
    assert_ne!(code, 0);
    assert!(err.contains("bad.toml") && err.contains("TOML"), "{err}");
}

#[test]
fn missing_gltf_is_a_clear_error() {
    let src = paper_src().replacen(
        "model = \"builtin:wall\"",
        "model = \"models/no_such_wall.glb\"",
        1,
    );
    let (code, err) = generate_bad(&src, &[]);
    assert_ne!(code, 0);
    assert!(
        err.contains("clutter[0].model") && err.contains("no_such_wall.glb"),
        "{err}"
    );
}

#[test]
fn a_gltf_that_is_not_gltf_is_a_clear_error() {
    let src = paper_src().replacen("model = \"builtin:wall\"", "model = \"wall.glb\"", 1);
    let (code, err) = generate_bad(&src, &[("wall.glb", b"definitely not a glb")]);
    assert_ne!(code, 0);
    assert!(
        err.contains("clutter[0].model") && err.contains("wall.glb"),
        "{err}"
    );
}

#[test]
fn negative_beam_count_is_a_clear_error() {
    let src = paper_src().replacen(
        "azimuth_min_deg = -50.0",
        "azimuth_min_deg = -50.0\nsub_rays_horizontal = -4",
        1,
    );
    let (code, err) = generate_bad(&src, &[]);
    assert_ne!(code, 0);
    assert!(err.contains("sub_rays_horizontal"), "{err}");
}

#[test]
fn nan_pose_is_a_clear_error() {
    let src = paper_src().replacen(
        "rotation_deg = [0.7773, 1.3961, 42.5915]",
        "rotation_deg = [nan, 1.3961, 42.5915]",
        1,
    );
    let (code, err) = generate_bad(&src, &[]);
    assert_ne!(code, 0);
    assert!(
        err.contains("sensors[0].rotation_deg[0]") && err.contains("finite"),
        "{err}"
    );
}

#[test]
fn an_existing_dataset_is_not_overwritten_without_asking() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("d");
    generate(&["--scenario", "small", "--ideal"], &out, None);
    let before = std::fs::read(out.join("manifest.json")).unwrap();
    let o = rigcal()
        .args(["generate", "--quiet", "--scenario", "small", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--overwrite"));
    assert_eq!(before, std::fs::read(out.join("manifest.json")).unwrap());
}

/// `scans_per_frame = 4`: every frame's PCD holds four scans of the same beams with fresh noise each (the
/// scan-to-scan spread of a beam's range is the configured noise), the first of them the very scan a one-scan
/// frame records, and `solve`'s beam-by-beam average is their mean.
#[test]
fn several_scans_per_frame_repeat_the_beams_with_fresh_noise() {
    let tmp = tempfile::tempdir().unwrap();
    let one_src = rigcal()
        .args(["scenario", "small"])
        .output()
        .unwrap()
        .stdout;
    let small = String::from_utf8(one_src).unwrap();
    assert!(
        small.contains("scans_per_frame = 3"),
        "the small preset records 3 scans"
    );
    let one_src = small.replace("scans_per_frame = 3", "scans_per_frame = 1");
    let four_src = small.replace("scans_per_frame = 3", "scans_per_frame = 4");
    let (one, four) = (tmp.path().join("one.toml"), tmp.path().join("four.toml"));
    std::fs::write(&one, &one_src).unwrap();
    std::fs::write(&four, &four_src).unwrap();
    let (d1, d4) = (tmp.path().join("d1"), tmp.path().join("d4"));
    generate(
        &["--scenario", one.to_str().unwrap(), "--seed", "3"],
        &d1,
        None,
    );
    generate(
        &["--scenario", four.to_str().unwrap(), "--seed", "3"],
        &d4,
        None,
    );
    let (m4, frames4) = load(&d4);
    let (_, frames1) = load(&d1);
    let model = m4.ground_truth.as_ref().unwrap().sensors[0]
        .lidar
        .clone()
        .unwrap();
    let sheet = m4.nominal.sensors[0].lidar.clone().unwrap();
    assert_eq!(model.scans_per_frame, 4);
    let sigma =
        (model.range_noise_sigma_m.powi(2) + model.range_quantization_m.powi(2) / 12.0).sqrt();
    let mut measured = Vec::new();
    let (mut sum_sq, mut dof, mut beams) = (0.0, 0usize, 0usize);
    for (f4, f1) in frames4.iter().zip(&frames1) {
        for ((name, pts4), (_, pts1)) in f4.scans.iter().zip(&f1.scans) {
            let scan0: Vec<_> = pts4.iter().filter(|p| p.scan == 0).copied().collect();
            assert_eq!(
                &scan0, pts1,
                "{name}: scan 0 differs from the one-scan frame"
            );
            let counts: Vec<usize> = (0..4)
                .map(|s| pts4.iter().filter(|p| p.scan == s).count())
                .collect();
            assert!(
                counts
                    .iter()
                    // Within 5 %: each scan draws its own sub-rays inside the footprint cells, so a beam
                    // grazing an edge may split into echoes or fall under the threshold on one scan only.
                    .all(|&c| c.abs_diff(counts[0]) * 20 <= counts[0]),
                "{counts:?}"
            );
            let avg = rigcal::solve::scan_average::average_scans(pts4, &sheet);
            let points: Vec<_> = avg
                .iter()
                .map(|p| rigcal::solve::ScanPoint {
                    xyz: [p.x, p.y, p.z],
                    intensity: p.intensity,
                    layer: u32::from(p.layer),
                    echo: u32::from(p.echo),
                    azimuth_deg: p.azimuth_deg,
                    elevation_deg: p.elevation_deg,
                    range_m: p.range_m,
                })
                .collect();
            measured.extend(rigcal::solve::noise::range_sigma(&points, &sheet));
            for p in pts4
                .iter()
                .filter(|p| p.scan == 0 && p.target != 0 && p.echo == 0)
            {
                let same: Vec<f64> = pts4
                    .iter()
                    .filter(|q| q.layer == p.layer && q.beam == p.beam && q.echo == 0)
                    .map(|q| q.range_m)
                    .collect();
                if same.len() != 4 || same.iter().any(|r| (r - p.range_m).abs() > 0.3) {
                    continue;
                }
                let mean = same.iter().sum::<f64>() / 4.0;
                sum_sq += same.iter().map(|r| (r - mean).powi(2)).sum::<f64>();
                dof += 3;
                beams += 1;
                let a = avg
                    .iter()
                    .find(|a| a.layer == p.layer && a.beam == p.beam && a.echo == 0)
                    .unwrap();
                assert!((a.range_m - mean).abs() < 1e-5, "{} vs {mean}", a.range_m);
            }
        }
    }
    assert!(beams > 200, "{beams} beams");
    let spread = (sum_sq / dof as f64).sqrt();
    eprintln!("scan-to-scan range σ {spread:.4} m over {beams} beams (configured {sigma:.4} m)");
    assert!(
        (spread / sigma - 1.0).abs() < 0.15,
        "spread {spread} vs σ {sigma}"
    );
    // The solver measures the averaged scans' noise from the data alone: σ/√4 where the footprint spreads
    // little in range, more where it spreads far (the ground at grazing incidence: each scan draws its own
    // sub-rays inside the footprint, so a beam's range moves with where they land). Measured on this preset:
    // 1.5 × σ/2.
    measured.sort_by(f64::total_cmp);
    let median = measured[measured.len() / 2];
    eprintln!(
        "measured σ of the 4-scan averages {median:.4} m (σ/2 = {:.4} m)",
        sigma / 2.0
    );
    let ratio = median / (sigma / 2.0);
    assert!(
        (0.8..1.8).contains(&ratio),
        "measured {median} vs σ/2 {} ({ratio:.2}×)",
        sigma / 2.0
    );
}
