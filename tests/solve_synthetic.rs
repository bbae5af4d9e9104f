//! Synthetic exact-geometry tests: the `paper` preset's rig and placements, scans traced analytically
//! (ray–triangle intersections for the true poses, one exact hit per beam), board corners projected with the
//! true camera. The solver sees only the nominal rig, the capture log (positions off by up to 0.4 m) and these.

use std::collections::BTreeMap;

use glam::DVec3;
use rigcal::geometry::{beam_direction, RigidTransform};
use rigcal::scenario::{LoadedScenario, Scenario, SensorKind, TargetKind};
use rigcal::solve::camera::{self, Intrinsics};
use rigcal::solve::{
    self, Calibration, FrameInput, LidarScan, LoggedTarget, Method, NominalSensor, ScanPoint,
    SolveInput, Warning,
};

type Tri = [DVec3; 3];

fn ray_triangle(o: DVec3, d: DVec3, t: &Tri) -> Option<f64> {
    let e1 = t[1] - t[0];
    let e2 = t[2] - t[0];
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-15 {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - t[0];
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let dist = e2.dot(q) * inv;
    (dist > 0.0).then_some(dist)
}

/// Target geometry of one frame in the vehicle frame (scene builder's conventions).
fn frame_triangles(sc: &Scenario, frame: usize) -> Vec<Tri> {
    let mut tris = Vec::new();
    for t in &sc.frames[frame].targets {
        let (s, c) = t.yaw_deg.to_radians().sin_cos();
        let pos = DVec3::new(t.position_m[0], t.position_m[1], 0.0);
        match t.kind {
            TargetKind::Triangle => {
                let d = &sc.targets.triangle;
                let ax = DVec3::new(c, s, 0.0) * (0.5 * d.base_m);
                tris.push([pos - ax, pos + ax, pos + DVec3::Z * d.height_m]);
            }
            TargetKind::VCorner => {
                let d = &sc.targets.v_corner;
                let half = (0.5 * d.opening_deg).to_radians();
                for sign in [-1.0, 1.0] {
                    // Local −x rotated by ±half.
                    let a = t.yaw_deg.to_radians() + std::f64::consts::PI + sign * half;
                    let far = pos + DVec3::new(a.cos(), a.sin(), 0.0) * d.face_width_m;
                    let up = DVec3::Z * d.height_m;
                    tris.push([pos, far, far + up]);
                    tris.push([pos, far + up, pos + up]);
                }
            }
            TargetKind::Chessboard => {}
        }
    }
    tris
}

fn trace(sc: &Scenario, frame: usize, sensor: &str) -> LidarScan {
    let spec = sc.sensors.iter().find(|s| s.name == sensor).unwrap();
    let model = spec.lidar.as_ref().unwrap();
    let vehicle_from_lidar = spec.vehicle_from_sensor();
    let tris = frame_triangles(sc, frame);
    let mut points = Vec::new();
    for (layer, elev) in model.layers_elevation_deg.iter().enumerate() {
        for k in 0..model.beams_per_layer() {
            let az = model.beam_azimuth_deg(k);
            let d_l = beam_direction(az.to_radians(), elev.to_radians());
            let o = vehicle_from_lidar.translation;
            let d = vehicle_from_lidar.transform_vector(d_l);
            let mut best: Option<f64> = None;
            for t in &tris {
                if let Some(r) = ray_triangle(o, d, t) {
                    best = Some(best.map_or(r, |b: f64| b.min(r)));
                }
            }
            // Ground z = 0.
            if d.z < 0.0 {
                let r = -o.z / d.z;
                best = Some(best.map_or(r, |b| b.min(r)));
            }
            if let Some(r) = best.filter(|r| *r <= model.max_range_m) {
                let p = d_l * r;
                points.push(ScanPoint {
                    xyz: p.to_array(),
                    intensity: 1.0,
                    layer: layer as u32,
                    echo: 0,
                    azimuth_deg: az,
                    elevation_deg: *elev,
                    range_m: r,
                });
            }
        }
    }
    LidarScan { points }
}

/// Board corners in canonical order (row 0 top, column 0 left in the image), vehicle frame.
fn board_corners(sc: &Scenario, frame: usize) -> Option<(Vec<DVec3>, f64)> {
    let t = sc.frames[frame]
        .targets
        .iter()
        .find(|t| t.chessboard.is_some())?;
    let mount = t.chessboard.as_ref()?;
    let b = &sc.targets.chessboard;
    let gamma = mount.yaw_deg.to_radians();
    let centre = DVec3::new(t.position_m[0], t.position_m[1], b.centre_height_m);
    let right = camera::board_right(gamma);
    let mut out = Vec::new();
    for row in 0..b.inner_corners[1] {
        for col in 0..b.inner_corners[0] {
            let (a, u) = camera::corner_offset(b, col, row);
            out.push(centre + right * a + DVec3::Z * u);
        }
    }
    Some((out, gamma))
}

fn project_true(sc: &Scenario, p: DVec3) -> [f64; 2] {
    let spec = sc
        .sensors
        .iter()
        .find(|s| s.kind == SensorKind::Camera)
        .unwrap();
    let m = spec.camera.as_ref().unwrap();
    let rpy = spec.rotation_deg.map(f64::to_radians);
    let o = camera::optical_from_vehicle(rpy) * (p - DVec3::from_array(spec.translation_m));
    camera::project(&Intrinsics::from_model(m), m.focal_mm, o)
}

/// Deterministic log errors up to ±0.4 m.
fn log_offset(frame: usize, id: u32) -> [f64; 2] {
    let a = ((frame * 7 + id as usize * 3) % 9) as f64 / 8.0 - 0.5;
    let b = ((frame * 5 + id as usize * 11) % 7) as f64 / 6.0 - 0.5;
    [0.8 * a, 0.8 * b]
}

fn build_input(sc: &Scenario, frames: &[usize]) -> SolveInput {
    let sensors = sc
        .sensors
        .iter()
        .map(|s| {
            let mut camera = s.camera.clone();
            if let Some(c) = camera.as_mut() {
                c.focal_mm = s.nominal_focal_mm().unwrap();
            }
            NominalSensor {
                name: s.name.clone(),
                kind: s.kind,
                pose: s.nominal_pose(),
                lidar: s.lidar.as_ref().map(|l| l.idealised()),
                camera,
            }
        })
        .collect();
    let frames = frames
        .iter()
        .map(|&f| {
            let spec = &sc.frames[f];
            let mut scans = BTreeMap::new();
            for s in sc.sensors.iter().filter(|s| s.kind == SensorKind::Lidar) {
                scans.insert(s.name.clone(), trace(sc, f, &s.name));
            }
            let board_corners_px =
                board_corners(sc, f).map(|(c, _)| c.iter().map(|p| project_true(sc, *p)).collect());
            FrameInput {
                index: f,
                targets: spec
                    .targets
                    .iter()
                    .map(|t| {
                        let o = log_offset(f, t.id);
                        LoggedTarget {
                            id: t.id,
                            kind: t.kind,
                            approx_position_m: [t.position_m[0] + o[0], t.position_m[1] + o[1]],
                            aimed_at: t.aimed_at.clone(),
                            carries_chessboard: t.chessboard.is_some(),
                        }
                    })
                    .collect(),
                scans,
                board_corners_px,
            }
        })
        .collect();
    SolveInput {
        sensors,
        targets: sc.targets.clone(),
        ground_height_m: sc.ground.height_m,
        frames,
    }
}

fn paper() -> Scenario {
    LoadedScenario::load("paper").unwrap().scenario
}

fn errors(sc: &Scenario, cal: &Calibration, name: &str) -> [f64; 3] {
    let truth = sc.sensors.iter().find(|s| s.name == name).unwrap();
    let got = cal.sensor(name).unwrap();
    let t = RigidTransform::from_rpy(DVec3::ZERO, 0.0, 0.0, 0.0);
    let _ = t;
    [0, 1, 2].map(|k| got.rotation_deg[k] - truth.rotation_deg[k])
}

fn gt_reprojection_rms(sc: &Scenario, cal: &Calibration) -> f64 {
    let spec = sc
        .sensors
        .iter()
        .find(|s| s.kind == SensorKind::Camera)
        .unwrap();
    let m = spec.camera.as_ref().unwrap();
    let got = cal.sensor(&spec.name).unwrap();
    let intr = Intrinsics::from_model(m);
    let r = camera::optical_from_vehicle(got.rotation_deg.map(f64::to_radians));
    let mut ss = 0.0;
    let mut n = 0.0;
    for f in 0..sc.frames.len() {
        if let Some((corners, _)) = board_corners(sc, f) {
            for p in corners {
                let truth = project_true(sc, p);
                let est = camera::project(
                    &intr,
                    got.focal_mm.unwrap(),
                    r * (p - DVec3::from_array(spec.translation_m)),
                );
                ss += (truth[0] - est[0]).powi(2) + (truth[1] - est[1]).powi(2);
                n += 1.0;
            }
        }
    }
    (ss / n).sqrt()
}

fn report(sc: &Scenario, cal: &Calibration) {
    for s in &sc.sensors {
        let e = errors(sc, cal, &s.name);
        println!(
            "{:?} {}: error roll {:+.4}° pitch {:+.4}° yaw {:+.4}°",
            cal.method, s.name, e[0], e[1], e[2]
        );
    }
    let cam = sc
        .sensors
        .iter()
        .find(|s| s.kind == SensorKind::Camera)
        .unwrap();
    let f = cal.sensor(&cam.name).unwrap().focal_mm.unwrap();
    let truth_f = cam.camera.as_ref().unwrap().focal_mm;
    println!(
        "{:?} focal {f:.4} mm (true {truth_f}) error {:+.3} %",
        cal.method,
        100.0 * (f / truth_f - 1.0)
    );
    println!(
        "{:?} GT corner reprojection RMS {:.4} px",
        cal.method,
        gt_reprojection_rms(sc, cal)
    );
    for t in &cal.lidar_tilt {
        println!(
            "tilt {}: {:.4} {:.4} {:?} {:?}",
            t.sensor, t.roll_deg, t.pitch_deg, t.lm, t.observability
        );
        for p in &t.placements {
            println!(
                "   {:?} {:?} {:?} bearing {:.2}",
                p.levelled_pose, p.residuals_m, p.layers, p.bearing_deg
            );
        }
    }
    for y in &cal.lidar_yaw {
        println!(
            "yaw {} psi {:.4} std {:.4}",
            y.sensor, y.psi_mean_deg, y.psi_std_deg
        );
        for p in &y.placements {
            println!("   {p:?}");
        }
    }
    for w in &cal.warnings {
        println!("warning: {w:?}");
    }
}

#[test]
fn exact_method_recovers_the_paper_rig_on_ideal_scans() {
    let sc = paper();
    let all: Vec<usize> = (0..sc.frames.len()).collect();
    let cal = solve::solve(&build_input(&sc, &all), Method::Exact).unwrap();
    report(&sc, &cal);
    assert!(cal.warnings.is_empty(), "{:?}", cal.warnings);
    for name in ["lidar_left", "lidar_right"] {
        let e = errors(&sc, &cal, name);
        assert!(
            e[0].abs() < 0.1 && e[1].abs() < 0.1,
            "{name} roll/pitch {e:?}"
        );
        assert!(
            e[2].abs() < 0.01 + e[0].abs().max(e[1].abs()),
            "{name} yaw {e:?}"
        );
    }
    let e = errors(&sc, &cal, "camera");
    assert!(e.iter().all(|v| v.abs() < 0.05), "camera {e:?}");
    let f = cal.sensor("camera").unwrap().focal_mm.unwrap();
    assert!((f / 6.08 - 1.0).abs() < 0.002, "focal {f}");
    assert!(gt_reprojection_rms(&sc, &cal) < 0.3);
    // Written and read back.
    let json = serde_json::to_string_pretty(&cal).unwrap();
    let back: Calibration = serde_json::from_str(&json).unwrap();
    assert_eq!(back.sensors.len(), cal.sensors.len());
}

#[test]
fn paper_method_runs_and_reports_its_tables() {
    let sc = paper();
    let all: Vec<usize> = (0..sc.frames.len()).collect();
    let cal = solve::solve(&build_input(&sc, &all), Method::Paper).unwrap();
    report(&sc, &cal);
    assert_eq!(cal.lidar_tilt.len(), 2);
    for t in &cal.lidar_tilt {
        assert_eq!(t.placements.len(), 3);
        for p in &t.placements {
            let pp = p.paper.as_ref().unwrap();
            let pair = pp.pair.as_ref().unwrap();
            // Table 2's finding: one placement's pair is worse conditioned than p_a at several bearings (here
            // p_a and p_b are ~3.5° apart, the paper's 0.1–0.9°, so less extreme than its 127–1472).
            assert!(
                pair.lm.condition_number > 2.0 * t.lm.condition_number,
                "{} vs {}",
                pair.lm.condition_number,
                t.lm.condition_number
            );
            assert_eq!(p.residuals_m.len(), 3);
        }
        assert!(t.lm.condition_number < 100.0, "{}", t.lm.condition_number);
    }
    let cam = cal.camera.as_ref().unwrap();
    assert_eq!(cam.subsets.len(), 10, "C(5,3) subsets");
    // The literal method is biased (range difference for the chord, chord ends at the last returns): its
    // error is degrees, where the exact method's is millidegrees.
    let exact = solve::solve(&build_input(&sc, &all), Method::Exact).unwrap();
    for name in ["lidar_left", "lidar_right"] {
        let e = errors(&sc, &cal, name);
        let x = errors(&sc, &exact, name);
        assert!(e[0].abs() < 5.0 && e[1].abs() < 5.0, "{name} {e:?}");
        assert!(
            e[0].hypot(e[1]) > 10.0 * x[0].hypot(x[1]),
            "{name}: paper {e:?} exact {x:?}"
        );
    }
}

#[test]
fn single_placement_is_flagged_unobservable_about_its_line_of_sight() {
    let sc = paper();
    let cal = solve::solve(&build_input(&sc, &[0, 3, 4, 5]), Method::Exact).unwrap();
    let flagged: Vec<&Warning> = cal
        .warnings
        .iter()
        .filter(|w| matches!(w, Warning::TiltUnobservableAboutLineOfSight { .. }))
        .collect();
    assert_eq!(flagged.len(), 2, "{:?}", cal.warnings);
    // The weak axis is the placement's line of sight (the triangle's bearing from the lidar).
    for w in flagged {
        let Warning::TiltUnobservableAboutLineOfSight {
            sensor,
            about_bearing_deg,
            ..
        } = w
        else {
            unreachable!()
        };
        let t = cal.lidar_tilt.iter().find(|t| &t.sensor == sensor).unwrap();
        let b = t.placements[0].bearing_deg;
        let d = ((about_bearing_deg - b).rem_euclid(180.0) + 90.0).rem_euclid(180.0) - 90.0;
        assert!(
            d.abs() < 10.0,
            "{sensor}: weak axis {about_bearing_deg}° vs bearing {b}°"
        );
    }
    assert!(cal
        .warnings
        .iter()
        .any(|w| matches!(w, Warning::TooFewPlacements { .. })));
}

#[test]
fn a_target_missing_from_a_frame_is_listed_and_the_solve_goes_on() {
    let sc = paper();
    let all: Vec<usize> = (0..sc.frames.len()).collect();
    let mut input = build_input(&sc, &all);
    // The operator logged frame 1's left triangle 6 m away from where it stands.
    input.frames[1].targets[0].approx_position_m[0] += 6.0;
    let cal = solve::solve(&input, Method::Exact).unwrap();
    assert!(
        cal.warnings.iter().any(|w| matches!(
            w,
            Warning::TargetNotFound {
                frame: 1,
                target_id: 1,
                ..
            }
        )),
        "{:?}",
        cal.warnings
    );
    let t = cal
        .lidar_tilt
        .iter()
        .find(|t| t.sensor == "lidar_left")
        .unwrap();
    let logged = sc
        .frames
        .iter()
        .flat_map(|f| &f.targets)
        .filter(|t| t.kind == TargetKind::Triangle && t.aimed_at.as_deref() == Some("lidar_left"))
        .count();
    assert_eq!(t.placements.len(), logged - 1);
    let e = errors(&sc, &cal, "lidar_left");
    assert!(e[0].abs() < 0.3 && e[1].abs() < 0.3, "{e:?}");
}

/// Distance from `p` to the segment `a–b`.
fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
    (a + ab * t).distance(p)
}

#[test]
fn preprocessing_finds_chords_on_the_true_edges() {
    let sc = paper();
    let input = build_input(&sc, &[0, 1, 2]);
    for lidar in ["lidar_left", "lidar_right"] {
        let spec = sc.sensors.iter().find(|s| s.name == lidar).unwrap();
        let lidar_from_vehicle = spec.vehicle_from_sensor().inverse();
        let nominal = input.sensors.iter().find(|s| s.name == lidar).unwrap();
        let model = nominal.lidar.as_ref().unwrap();
        for f in &input.frames {
            let t = f
                .targets
                .iter()
                .find(|t| t.aimed_at.as_deref() == Some(lidar))
                .unwrap();
            let tri = frame_triangles(&sc, f.index)[sc.frames[f.index]
                .targets
                .iter()
                .position(|x| x.id == t.id)
                .unwrap()];
            let tri = tri.map(|p| lidar_from_vehicle * p);
            let obs = rigcal::solve::preprocess::find_triangle(
                &f.scans[lidar],
                model,
                &nominal.vehicle_from_sensor(),
                t.approx_position_m,
                &sc.targets.triangle,
                rigcal::solve::preprocess::GROUND_CLEARANCE_NOMINAL_M,
                1,
            )
            .unwrap();
            assert_eq!(obs.chords.len(), 4, "{lidar} frame {}", f.index);
            for c in &obs.chords {
                let ea = DVec3::from_array(c.edge_a);
                let eb = DVec3::from_array(c.edge_b);
                let da =
                    segment_distance(ea, tri[0], tri[2]).min(segment_distance(ea, tri[1], tri[2]));
                let db =
                    segment_distance(eb, tri[0], tri[2]).min(segment_distance(eb, tri[1], tri[2]));
                println!(
                    "{lidar} frame {} layer {}: beams {} edge distances {da:.4} {db:.4}",
                    f.index, c.layer, c.beams
                );
                assert!(
                    da < 0.08 && db < 0.08,
                    "{lidar} frame {} layer {}: {da} {db}",
                    f.index,
                    c.layer
                );
            }
        }
    }
}

#[test]
fn v_apex_found_at_every_placement_with_the_true_tilt() {
    let sc = paper();
    // The frames with a V (alone or carrying a board).
    let frames: Vec<usize> = (0..sc.frames.len())
        .filter(|&f| {
            sc.frames[f]
                .targets
                .iter()
                .all(|t| t.kind == TargetKind::VCorner)
        })
        .collect();
    assert_eq!(frames.len(), 8);
    let input = build_input(&sc, &frames);
    for f in &input.frames {
        for t in &f.targets {
            let lidar = t.aimed_at.as_deref().unwrap();
            let spec = sc.sensors.iter().find(|s| s.name == lidar).unwrap();
            let nominal = input.sensors.iter().find(|s| s.name == lidar).unwrap();
            let [r, p, _] = spec.rotation_deg.map(f64::to_radians);
            let levelled = rigcal::solve::lidar_tilt::levelled_from_lidar(r, p);
            for fit in [
                rigcal::solve::preprocess::VFit::TwoLines,
                rigcal::solve::preprocess::VFit::Template,
            ] {
                let v = rigcal::solve::preprocess::find_v(
                    &f.scans[lidar],
                    nominal.lidar.as_ref().unwrap(),
                    &nominal.vehicle_from_sensor(),
                    &levelled,
                    t.approx_position_m,
                    &sc.targets.v_corner,
                    3,
                    fit,
                );
                let truth = sc.frames[f.index]
                    .targets
                    .iter()
                    .find(|x| x.id == t.id)
                    .unwrap()
                    .position_m;
                let yaw = spec.rotation_deg[2].to_radians();
                let rel = DVec3::new(
                    truth[0] - spec.translation_m[0],
                    truth[1] - spec.translation_m[1],
                    0.0,
                );
                let expect = rigcal::geometry::rot_z(-yaw) * rel;
                let v = v.unwrap_or_else(|e| panic!("frame {} {lidar}: {e}", f.index));
                let err = ((v.apex_levelled[0] - expect.x).powi(2)
                    + (v.apex_levelled[1] - expect.y).powi(2))
                .sqrt();
                println!(
                    "frame {} {lidar} {fit:?}: apex error {err:.5} m, opening {:.3}°",
                    f.index, v.opening_deg
                );
                assert!(
                    err < 0.005,
                    "frame {} {lidar} {fit:?}: apex error {err}",
                    f.index
                );
            }
        }
    }
}

/// A chord cut short — the first returns of one layer missing, as when a run is split by dropped edge returns —
/// is rejected as an outlier, and roll/pitch stay where the other chords put them.
#[test]
fn a_shortened_chord_is_rejected_and_does_not_tilt_the_solution() {
    let sc = paper();
    let all: Vec<usize> = (0..sc.frames.len()).collect();
    let clean = solve::solve(&build_input(&sc, &all), Method::Exact).unwrap();
    let mut input = build_input(&sc, &all);
    let sensor = "lidar_left";
    let spec = sc.sensors.iter().find(|s| s.name == sensor).unwrap();
    let vehicle_from_lidar = spec.vehicle_from_sensor();
    let target = &sc.frames[0].targets[0];
    assert_eq!(target.aimed_at.as_deref(), Some(sensor));
    let centre = DVec3::new(target.position_m[0], target.position_m[1], 0.0);
    let layer = 2;
    let scan = input.frames[0].scans.get_mut(sensor).unwrap();
    let mut on_target: Vec<usize> = (0..scan.points.len())
        .filter(|&i| {
            let p = &scan.points[i];
            let v = vehicle_from_lidar.transform_point(DVec3::from_array(p.xyz));
            p.layer == layer && v.z > 0.05 && (v - centre).truncate().length() < 1.2
        })
        .collect();
    on_target.sort_by(|&a, &b| {
        scan.points[a]
            .azimuth_deg
            .total_cmp(&scan.points[b].azimuth_deg)
    });
    assert!(on_target.len() > 12, "{} returns", on_target.len());
    let cut: Vec<usize> = on_target[..6].to_vec();
    let mut k = 0;
    scan.points.retain(|_| {
        let keep = !cut.contains(&k);
        k += 1;
        keep
    });
    let cal = solve::solve(&input, Method::Exact).unwrap();
    let tilt = cal.lidar_tilt.iter().find(|t| t.sensor == sensor).unwrap();
    let placement = tilt.placements.iter().find(|p| p.frame == 0).unwrap();
    assert_eq!(placement.rejected_layers, vec![layer], "{placement:?}");
    let (e, e0) = (errors(&sc, &cal, sensor), errors(&sc, &clean, sensor));
    for k in 0..2 {
        assert!((e[k] - e0[k]).abs() < 0.01, "{e:?} vs clean {e0:?}");
    }
    // And on the clean scans nothing is rejected.
    let clean_tilt = clean
        .lidar_tilt
        .iter()
        .find(|t| t.sensor == sensor)
        .unwrap();
    assert!(clean_tilt
        .placements
        .iter()
        .all(|p| p.rejected_layers.is_empty()));
}
// ---- `--method joint` (issue 5) ----

/// Per-sensor translation error (m) and, for the camera, fx / fy relative errors.
fn translation_error(sc: &Scenario, cal: &Calibration, name: &str) -> f64 {
    let truth = sc.sensors.iter().find(|s| s.name == name).unwrap();
    let got = cal.sensor(name).unwrap();
    DVec3::from_array(got.translation_m).distance(DVec3::from_array(truth.translation_m))
}

/// Total rotation error (angle of `R_est⁻¹·R_true`), degrees.
fn total_rotation_error(sc: &Scenario, cal: &Calibration, name: &str) -> f64 {
    let truth = sc.sensors.iter().find(|s| s.name == name).unwrap();
    let got = cal.sensor(name).unwrap();
    let pose = |r: [f64; 3]| {
        let r = r.map(f64::to_radians);
        RigidTransform::from_rpy(DVec3::ZERO, r[0], r[1], r[2]).rotation
    };
    let d = pose(got.rotation_deg).transpose() * pose(truth.rotation_deg);
    (((d.x_axis.x + d.y_axis.y + d.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0))
        .acos()
        .to_degrees()
}

/// Ground-truth corners projected with the estimated camera (pose, fx, fy, principal point, distortion) vs the
/// true camera, RMS px.
fn gt_reprojection_rms_full(sc: &Scenario, cal: &Calibration) -> f64 {
    let spec = sc
        .sensors
        .iter()
        .find(|s| s.kind == SensorKind::Camera)
        .unwrap();
    let m = spec.camera.as_ref().unwrap();
    let got = cal.sensor(&spec.name).unwrap();
    let mut intr = rigcal::pinhole::Intrinsics::from_model(m);
    intr.fx = got.fx_px.unwrap();
    intr.fy = got.fy_px.unwrap();
    if let Some(pp) = got.principal_point_px {
        [intr.cx, intr.cy] = pp;
    }
    if let Some(d) = got.distortion {
        intr.distortion = d;
    }
    let r = got.rotation_deg.map(f64::to_radians);
    let pose = RigidTransform::from_rpy(DVec3::from_array(got.translation_m), r[0], r[1], r[2]);
    let (mut ss, mut n) = (0.0, 0.0);
    for f in 0..sc.frames.len() {
        if let Some((corners, _)) = board_corners(sc, f) {
            for p in corners {
                let truth = project_true(sc, p);
                let est = intr.project_vehicle(&pose, p).unwrap();
                ss += (truth[0] - est[0]).powi(2) + (truth[1] - est[1]).powi(2);
                n += 1.0;
            }
        }
    }
    (ss / n).sqrt()
}

/// Gaussian range noise (σ metres, along each beam) on every return and pixel noise (σ px) on every corner,
/// seeded per frame; the nominal lidar model says σ. (The generated datasets: σ 3 cm + 4 cm quantisation;
/// the detector is good to ~0.01 px.)
fn with_noise(
    sc: &Scenario,
    mut input: SolveInput,
    seed: u64,
    range_sigma: f64,
    px_sigma: f64,
) -> SolveInput {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let _ = sc;
    for s in &mut input.sensors {
        if let Some(l) = s.lidar.as_mut() {
            l.range_noise_sigma_m = range_sigma;
        }
    }
    for f in &mut input.frames {
        let mut rng =
            rand_chacha::ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1000) + f.index as u64);
        let range = Normal::new(0.0, range_sigma).unwrap();
        let px = Normal::new(0.0, px_sigma).unwrap();
        for scan in f.scans.values_mut() {
            for p in &mut scan.points {
                let dr = range.sample(&mut rng);
                let k = (p.range_m + dr) / p.range_m;
                p.xyz = p.xyz.map(|v| v * k);
                p.range_m += dr;
            }
        }
        if let Some(c) = f.board_corners_px.as_mut() {
            for uv in c {
                uv[0] += px.sample(&mut rng);
                uv[1] += px.sample(&mut rng);
            }
        }
    }
    input
}

/// Drop the returns that hit the ground (a lidar whose beams never reach it, or a rig on rough ground).
fn without_ground(sc: &Scenario, mut input: SolveInput) -> SolveInput {
    for f in &mut input.frames {
        for (name, scan) in f.scans.iter_mut() {
            let t = sc
                .sensors
                .iter()
                .find(|s| &s.name == name)
                .unwrap()
                .vehicle_from_sensor();
            scan.points
                .retain(|p| t.transform_point(DVec3::from_array(p.xyz)).z > 0.01);
        }
    }
    input
}

#[test]
fn joint_meets_the_issue_5_targets_on_ideal_scans() {
    let sc = paper();
    let all: Vec<usize> = (0..sc.frames.len()).collect();
    let cal = solve::solve(&build_input(&sc, &all), Method::Joint).unwrap();
    report(&sc, &cal);
    assert_eq!(cal.method, Method::Joint);
    for s in &sc.sensors {
        let e = errors(&sc, &cal, &s.name);
        assert!(
            e.iter().all(|v| v.abs() < 0.005),
            "{} rotation {e:?}",
            s.name
        );
        let t = translation_error(&sc, &cal, &s.name);
        assert!(t < 0.002, "{} translation {t}", s.name);
        assert!(cal.sensor(&s.name).unwrap().uncertainty.is_some());
    }
    let cam = sc
        .sensors
        .iter()
        .find(|s| s.kind == SensorKind::Camera)
        .unwrap();
    let m = cam.camera.as_ref().unwrap();
    let got = cal.sensor(&cam.name).unwrap();
    for (est, truth) in [
        (got.fx_px.unwrap(), m.fx_px()),
        (got.fy_px.unwrap(), m.fy_px()),
    ] {
        assert!((est / truth - 1.0).abs() < 5e-4, "focal {est} vs {truth}");
    }
    let rms = gt_reprojection_rms_full(&sc, &cal);
    assert!(rms < 0.02, "GT corner reprojection {rms} px");
    let joint = cal.joint.as_ref().unwrap();
    assert!(joint.lm.as_ref().unwrap().converged);
    let corners = joint
        .residuals
        .iter()
        .find(|g| g.group == "chessboard corners")
        .unwrap();
    assert_eq!(corners.count, 2 * 35 * 5);
    assert!(corners.rms < 0.01, "{corners:?}");
    assert!(joint
        .residuals
        .iter()
        .any(|g| g.group == "lidar_left target faces" && g.count > 100));
    // Written and read back.
    let back: Calibration = serde_json::from_str(&serde_json::to_string(&cal).unwrap()).unwrap();
    assert_eq!(back, cal);
}

#[test]
fn joint_is_never_worse_than_paper_on_noisy_scans() {
    let sc = paper();
    let all: Vec<usize> = (0..sc.frames.len()).collect();
    let clean = build_input(&sc, &all);
    for seed in 0..3 {
        let input = with_noise(&sc, clean.clone(), seed, 0.03, 0.01);
        let paper = solve::solve(&input, Method::Paper).unwrap();
        let joint = solve::solve(&input, Method::Joint).unwrap();
        for s in &sc.sensors {
            let (p, j) = (
                total_rotation_error(&sc, &paper, &s.name),
                total_rotation_error(&sc, &joint, &s.name),
            );
            println!(
                "seed {seed} {}: paper {p:.4}° joint {j:.4}° ({:?} vs {:?}, σ {:?})",
                s.name,
                errors(&sc, &paper, &s.name),
                errors(&sc, &joint, &s.name),
                joint.sensor(&s.name).unwrap().uncertainty
            );
            assert!(j <= p, "seed {seed} {}: joint {j}° vs paper {p}°", s.name);
        }
        let (p, j) = (
            gt_reprojection_rms_full(&sc, &paper),
            gt_reprojection_rms_full(&sc, &joint),
        );
        println!("seed {seed} reprojection: paper {p:.4} px joint {j:.4} px");
        assert!(j <= p, "seed {seed}: reprojection joint {j} vs paper {p}");
    }
}

#[test]
fn degenerate_data_yields_named_unobservable_warnings() {
    let sc = paper();
    let unobservable = |cal: &Calibration| -> Vec<(String, String, String)> {
        cal.warnings
            .iter()
            .filter_map(|w| match w {
                Warning::Unobservable {
                    sensor,
                    parameter,
                    hint,
                    ..
                } => Some((sensor.clone(), parameter.clone(), hint.clone())),
                _ => None,
            })
            .collect()
    };
    // Every target-1 placement of a lidar at one bearing, no ground returns: its tilt about that line of sight
    // rests on the few centimetres of layer spread on the vertical faces.
    let input = without_ground(
        &sc,
        with_noise(
            &sc,
            build_input(&sc, &[0, 3, 4, 5, 6, 7, 8, 9, 10]),
            7,
            0.03,
            0.05,
        ),
    );
    let cal = solve::solve(&input, Method::Joint).unwrap();
    let w = unobservable(&cal);
    for lidar in ["lidar_left", "lidar_right"] {
        let hit = w
            .iter()
            .find(|(s, p, _)| s == lidar && (p == "roll" || p == "pitch"))
            .unwrap_or_else(|| panic!("{lidar}: {w:?}"));
        assert!(
            hit.2.contains(lidar) && hit.2.contains("add a placement"),
            "{hit:?}"
        );
    }
    // One chessboard view only.
    let cal = solve::solve(
        &with_noise(&sc, build_input(&sc, &[0, 1, 2, 3, 4, 5, 6]), 7, 0.03, 0.01),
        Method::Joint,
    )
    .unwrap();
    let w = unobservable(&cal);
    assert!(
        w.iter()
            .any(|(s, _, h)| s == "camera" && h.contains("chessboard views")),
        "{w:?}"
    );
    // The full data set at the same noise flags nothing of the camera.
    let cal = solve::solve(
        &with_noise(
            &sc,
            build_input(&sc, &(0..sc.frames.len()).collect::<Vec<_>>()),
            7,
            0.03,
            0.05,
        ),
        Method::Joint,
    )
    .unwrap();
    let w = unobservable(&cal);
    assert!(!w.iter().any(|(s, _, _)| s == "camera"), "{w:?}");
}
