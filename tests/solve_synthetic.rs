//! Synthetic exact-geometry tests: a rig's placements, scans traced analytically (ray–triangle intersections
//! for the true poses, one exact hit per beam), board corners projected by hand with the true camera. The
//! solver sees only what an operator knows — the seeded operator-error model's nominal rig (translations off by
//! a tape's 1 cm, the principal point at the sensor centre while the true one is drawn 5 px off, the lens
//! marking, the design angles), the capture log (positions off by up to 0.4 m) — and these data. Errors are
//! scored with `verify`'s own functions (pairs, gauge) against pixels made here by hand, not by the solver's
//! projection.

use std::collections::BTreeMap;

use glam::DVec3;
use rigcal::geometry::{beam_direction, RigidTransform};
use rigcal::scenario::operator::{self, OperatorDraw};
use rigcal::scenario::{LoadedScenario, OperatorModel, Scenario, SensorKind, TargetKind};
use rigcal::solve::camera;
use rigcal::solve::{
    self, noise, Calibration, FrameInput, LidarScan, LoggedTarget, Method, ScanPoint, SolveInput,
    Warning,
};
use rigcal::verify::errors::{gauge_errors, pair_errors, remove_gauge, PairErrors};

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

/// One exact hit per beam of the true lidar (the ground z = 0 included), as the solver reads a scan.
fn trace(truth: &Scenario, frame: usize, sensor: &str) -> LidarScan {
    let spec = truth.sensors.iter().find(|s| s.name == sensor).unwrap();
    let model = spec.lidar.as_ref().unwrap();
    let vehicle_from_lidar = spec.vehicle_from_sensor();
    let tris = frame_triangles(truth, frame);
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
    LidarScan {
        points,
        range_sigma_m: None,
    }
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

/// The true camera's pixel of a vehicle-frame point, written out by hand: body = Rᵀ(p − t) with
/// R = Rz(yaw)·Ry(pitch)·Rx(roll); optical (x right, y down, z forward) = (−y_body, −z_body, x_body);
/// u = cx + (f/dy)·x/z, v = cy + (f/dz)·y/z. (The lenses of these tests have no distortion.)
fn project_true(truth: &Scenario, p: DVec3) -> [f64; 2] {
    let spec = truth
        .sensors
        .iter()
        .find(|s| s.kind == SensorKind::Camera)
        .unwrap();
    let m = spec.camera.as_ref().unwrap();
    assert_eq!(m.distortion, [0.0; 5], "project_true has no distortion");
    let [roll, pitch, yaw] = spec.rotation_deg.map(f64::to_radians);
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    // Columns of R are the body axes in the vehicle frame.
    let x_axis = DVec3::new(cy * cp, sy * cp, -sp);
    let y_axis = DVec3::new(cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr);
    let z_axis = DVec3::new(cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr);
    let d = p - DVec3::from_array(spec.translation_m);
    let body = DVec3::new(d.dot(x_axis), d.dot(y_axis), d.dot(z_axis));
    let (xo, yo, zo) = (-body.y, -body.z, body.x);
    let fx = m.focal_mm * 1000.0 / m.pixel_pitch_um[0];
    let fy = m.focal_mm * 1000.0 / m.pixel_pitch_um[1];
    [
        m.principal_point_px[0] + fx * xo / zo,
        m.principal_point_px[1] + fy * yo / zo,
    ]
}

/// Deterministic log errors up to ±0.4 m.
fn log_offset(frame: usize, id: u32) -> [f64; 2] {
    let a = ((frame * 7 + id as usize * 3) % 9) as f64 / 8.0 - 0.5;
    let b = ((frame * 5 + id as usize * 11) % 7) as f64 / 6.0 - 0.5;
    [0.8 * a, 0.8 * b]
}

/// A rig as the solver gets it: the operator draw of `sc` and the traced frames.
struct Case {
    draw: OperatorDraw,
    input: SolveInput,
}

impl Case {
    fn truth(&self) -> &Scenario {
        &self.draw.truth
    }
}

/// `sc` with the operator `op` drawn with `seed`, the `frames` traced through the drawn truth.
fn case_with(sc: &Scenario, op: &OperatorModel, seed: u64, frames: &[usize]) -> Case {
    let draw = operator::draw(sc, op, seed);
    let truth = &draw.truth;
    let frames = frames
        .iter()
        .map(|&f| {
            let spec = &truth.frames[f];
            let mut scans = BTreeMap::new();
            for s in truth.sensors.iter().filter(|s| s.kind == SensorKind::Lidar) {
                let mut scan = trace(truth, f, &s.name);
                let sheet = draw
                    .nominal
                    .sensor(&s.name)
                    .unwrap()
                    .lidar
                    .as_ref()
                    .unwrap();
                scan.range_sigma_m = noise::range_sigma(&scan.points, sheet);
                scans.insert(s.name.clone(), scan);
            }
            let board_corners_px = board_corners(truth, f)
                .map(|(c, _)| c.iter().map(|p| project_true(truth, *p)).collect());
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
    let input = SolveInput {
        sensors: draw.nominal.sensors.clone(),
        targets: draw.nominal.targets.clone(),
        ground_height_m: draw.nominal.ground_height_m,
        frames,
    };
    Case { draw, input }
}

/// The `paper` preset as a tape-measuring operator knows it (the default operator-error model).
fn case(seed: u64, frames: &[usize]) -> Case {
    case_with(&paper(), &OperatorModel::default(), seed, frames)
}

fn all_frames() -> Vec<usize> {
    (0..paper().frames.len()).collect()
}

fn paper() -> Scenario {
    LoadedScenario::load("paper").unwrap().scenario
}

/// Estimated minus true `[roll, pitch, yaw]` of a sensor, degrees.
fn errors(truth: &Scenario, cal: &Calibration, name: &str) -> [f64; 3] {
    let t = truth.sensors.iter().find(|s| s.name == name).unwrap();
    let got = cal.sensor(name).unwrap();
    [0, 1, 2].map(|k| got.rotation_deg[k] - t.rotation_deg[k])
}

/// (name, estimated, true) `vehicle_from_sensor` of every sensor.
fn posed(truth: &Scenario, cal: &Calibration) -> Vec<(String, RigidTransform, RigidTransform)> {
    truth
        .sensors
        .iter()
        .map(|t| {
            let e = cal.sensor(&t.name).unwrap();
            let r = e.rotation_deg.map(f64::to_radians);
            let est =
                RigidTransform::from_rpy(DVec3::from_array(e.translation_m), r[0], r[1], r[2]);
            (t.name.clone(), est, t.vehicle_from_sensor())
        })
        .collect()
}

/// `verify`'s relative errors of every sensor pair (with the calibration's stated σ).
fn pairs(truth: &Scenario, cal: &Calibration) -> Vec<PairErrors> {
    pair_errors(&posed(truth, cal), &cal.relative)
}

/// The worst |height error| of any sensor, metres.
fn worst_height(truth: &Scenario, cal: &Calibration) -> f64 {
    posed(truth, cal)
        .iter()
        .map(|(_, e, t)| (e.translation.z - t.translation.z).abs())
        .fold(0.0, f64::max)
}

/// Ground-truth corners through the estimated camera — its pose (the gauge removed when `relative`), its
/// intrinsics where estimated, the nominal datasheet's where not — against pixels made by hand with the true
/// camera: RMS px.
fn gt_reprojection(case: &Case, cal: &Calibration, relative: bool) -> f64 {
    let truth = case.truth();
    let p = posed(truth, cal);
    let est: Vec<RigidTransform> = p.iter().map(|x| x.1).collect();
    let tru: Vec<RigidTransform> = p.iter().map(|x| x.2).collect();
    let poses = if relative {
        remove_gauge(&est, &tru)
    } else {
        est
    };
    let cam = truth
        .sensors
        .iter()
        .position(|s| s.kind == SensorKind::Camera)
        .unwrap();
    let name = &truth.sensors[cam].name;
    let got: rigcal::verify::CalibratedSensor =
        serde_json::from_value(serde_json::to_value(cal.sensor(name).unwrap()).unwrap()).unwrap();
    let nominal = case.draw.nominal.sensor(name).unwrap();
    let k = rigcal::verify::intrinsics_with(nominal, &got).unwrap();
    let (mut ss, mut n) = (0.0, 0.0);
    for f in 0..truth.frames.len() {
        if let Some((corners, _)) = board_corners(truth, f) {
            for q in corners {
                let a = project_true(truth, q);
                let b = k.project_vehicle(&poses[cam], q).unwrap();
                ss += (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
                n += 1.0;
            }
        }
    }
    (ss / n).sqrt()
}

fn report(case: &Case, cal: &Calibration) {
    let truth = case.truth();
    for s in &truth.sensors {
        let e = errors(truth, cal, &s.name);
        println!(
            "{:?} {}: error roll {:+.4}° pitch {:+.4}° yaw {:+.4}°",
            cal.method, s.name, e[0], e[1], e[2]
        );
    }
    for p in pairs(truth, cal) {
        println!(
            "{:?} {} → {}: relative {:.4}° {:.2} mm (σ-normalised {:?})",
            cal.method,
            p.parent,
            p.child,
            p.rotation_error_total_deg,
            p.translation_error_norm_m * 1000.0,
            p.normalised
        );
    }
    println!(
        "{:?} heights ≤ {:.2} mm; GT corners {:.4} px (gauge removed), {:.4} px (absolute)",
        cal.method,
        worst_height(truth, cal) * 1000.0,
        gt_reprojection(case, cal, true),
        gt_reprojection(case, cal, false)
    );
    for w in &cal.warnings {
        println!("warning: {w:?}");
    }
}

#[test]
fn exact_with_a_perfect_operator_recovers_the_rotations_on_ideal_scans() {
    // A perfect operator (the true translations and principal point): what `exact` assumes, the paper's setup.
    let c = case_with(&paper(), &OperatorModel::perfect(), 0, &all_frames());
    let cal = solve::solve(&c.input, Method::Exact).unwrap();
    report(&c, &cal);
    // Nothing to warn of but what exact does not estimate: the translations and principal point the operator
    // stated with a σ (here the truth, σ 1 mm and 0.5 px), which it carries as the nominal.
    assert!(
        cal.warnings
            .iter()
            .all(|w| matches!(w, solve::Warning::NominalStandsIn { .. })),
        "{:?}",
        cal.warnings
    );
    assert_eq!(cal.warnings.len(), 4, "{:?}", cal.warnings);
    for name in ["lidar_left", "lidar_right"] {
        let e = errors(c.truth(), &cal, name);
        assert!(
            e[0].abs() < 0.02 && e[1].abs() < 0.02,
            "{name} roll/pitch {e:?}"
        );
        assert!(e[2].abs() < 0.01, "{name} yaw {e:?}");
    }
    let e = errors(c.truth(), &cal, "camera");
    assert!(e.iter().all(|v| v.abs() < 0.01), "camera {e:?}");
    let f = cal.sensor("camera").unwrap().focal_mm.unwrap();
    assert!((f / 6.08 - 1.0).abs() < 5e-4, "focal {f}");
    assert!(gt_reprojection(&c, &cal, false) < 0.05);
    // Written and read back.
    let json = serde_json::to_string_pretty(&cal).unwrap();
    let back: Calibration = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cal);
}

/// A tape stated exact (σ 0: the operator gives the true translations and says they are known) holds them:
/// the sensors calibrate from the rest. (It once marked every sensor not calibrated, its held height "resting
/// on its prior", in `rigcal stress --preset operator` at σ 0.)
#[test]
fn a_tape_stated_exact_holds_the_translations_and_calibrates() {
    let op = OperatorModel {
        translation_sigma_m: 0.0,
        ..OperatorModel::default()
    };
    let c = case_with(&paper(), &op, 0, &all_frames());
    let truth = c.truth();
    let cal = solve::solve(&c.input, Method::Joint).unwrap();
    report(&c, &cal);
    let uncalibrated: Vec<_> = cal.uncalibrated().collect();
    assert!(uncalibrated.is_empty(), "{uncalibrated:?}");
    for t in &truth.sensors {
        let got = cal.sensor(&t.name).unwrap();
        for k in 0..3 {
            assert!(
                (got.translation_m[k] - t.translation_m[k]).abs() < 1e-5,
                "{} held translation {:?} against {:?}",
                t.name,
                got.translation_m,
                t.translation_m
            );
        }
    }
    for p in pairs(truth, &cal) {
        assert!(p.rotation_error_total_deg < 0.02, "{p:?}");
    }
}

/// What `exact` cannot do: it keeps the nominal translations and principal point. With a tape-measured rig
/// its camera is as far off as the tape and the sensor centring, and joint is not.
#[test]
fn exact_keeps_the_operators_errors_and_joint_removes_them() {
    let c = case(0, &all_frames());
    let exact = solve::solve(&c.input, Method::Exact).unwrap();
    let joint = solve::solve(&c.input, Method::Joint).unwrap();
    report(&c, &exact);
    report(&c, &joint);
    let (e, j) = (
        gt_reprojection(&c, &exact, true),
        gt_reprojection(&c, &joint, true),
    );
    assert!(e > 0.5, "exact reprojects the true corners to {e} px");
    assert!(j < 0.1 && j < e / 10.0, "joint {j} px vs exact {e} px");
    // And exact says so: every sensor's translation, and the camera's principal point (stated σ 5 px), are
    // marked as the nominal standing in, each with its warning; joint, which estimates them, marks nothing.
    for s in &exact.sensors {
        let mut want = vec!["translation_m"];
        if s.name == "camera" {
            want.push("principal_point_px");
        }
        assert!(s.calibrated, "{}", s.name);
        assert_eq!(s.from_nominal, want, "{}", s.name);
        for field in want {
            assert!(
                exact.warnings.iter().any(|w| matches!(w,
                    solve::Warning::NominalStandsIn { sensor, quantity, reason }
                        if sensor == &s.name && quantity == field && reason.contains("--method joint")
                            && !reason.contains("  "))),
                "no nominal_stands_in warning for {}'s {field}",
                s.name
            );
        }
    }
    assert_eq!(exact.with_nominal_fields().count(), exact.sensors.len());
    assert_eq!(joint.with_nominal_fields().count(), 0);
    assert!(!joint
        .warnings
        .iter()
        .any(|w| matches!(w, solve::Warning::NominalStandsIn { .. })));
}

#[test]
fn paper_method_runs_and_reports_its_tables() {
    let c = case_with(&paper(), &OperatorModel::perfect(), 0, &all_frames());
    let cal = solve::solve(&c.input, Method::Paper).unwrap();
    report(&c, &cal);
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
    // Every 3 of the 9 boards (the paper's 5 and the 4 near, off-axis ones).
    assert_eq!(cam.subsets.len(), 84, "C(9,3) subsets");
    // The literal method is biased (the range difference for the chord, chord ends at the last returns): on
    // these exact scans its lidar tilt is degrees off, its yaw and camera hundredths. Pinned to what it gives
    // (measured 2026-12-16): a change to eq. 9–16 or to the preprocessing the paper method shares moves these.
    // Exact is at least ten times better.
    let pinned = [
        ("lidar_left", [-2.9158, -1.3880]),
        ("lidar_right", [-0.6169, -1.5868]),
    ];
    let exact = solve::solve(&c.input, Method::Exact).unwrap();
    for (name, want) in pinned {
        let e = errors(c.truth(), &cal, name);
        let x = errors(c.truth(), &exact, name);
        assert!(
            (e[0] - want[0]).abs() < 0.01 && (e[1] - want[1]).abs() < 0.01,
            "{name} {e:?}, pinned {want:?}"
        );
        assert!(e[2].abs() < 0.05, "{name} yaw {e:?}");
        assert!(
            e[0].hypot(e[1]) > 10.0 * x[0].hypot(x[1]),
            "{name}: paper {e:?} exact {x:?}"
        );
    }
    let e = errors(c.truth(), &cal, "camera");
    assert!(e.iter().all(|v| v.abs() < 0.2), "camera {e:?}");
}

#[test]
fn single_placement_is_flagged_unobservable_about_its_line_of_sight() {
    let c = case(0, &[0, 3, 4, 5]);
    let cal = solve::solve(&c.input, Method::Exact).unwrap();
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
    let mut c = case(0, &all_frames());
    // The operator logged frame 1's left triangle 6 m away from where it stands.
    c.input.frames[1].targets[0].approx_position_m[0] += 6.0;
    let cal = solve::solve(&c.input, Method::Exact).unwrap();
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
    let logged = c
        .truth()
        .frames
        .iter()
        .flat_map(|f| &f.targets)
        .filter(|t| t.kind == TargetKind::Triangle && t.aimed_at.as_deref() == Some("lidar_left"))
        .count();
    assert_eq!(t.placements.len(), logged - 1);
    // One placement fewer still calibrates the lidar.
    assert!(cal.sensor("lidar_left").is_some_and(|s| s.calibrated));
    let e = errors(c.truth(), &cal, "lidar_left");
    assert!(e[0].abs() < 0.3 && e[1].abs() < 0.3, "{e:?}");
}

/// A target logged where another stands is not fitted as the other: the found returns are checked against
/// the logged position.
#[test]
fn a_target_logged_at_another_targets_place_is_not_associated() {
    let mut c = case(0, &all_frames());
    // Frame 0: log the right lidar's triangle at the left one's position.
    let left = c.input.frames[0].targets[0].approx_position_m;
    c.input.frames[0].targets[1].approx_position_m = [left[0] + 1.8, left[1]];
    let found = rigcal::solve::preprocess::find_triangle(
        &c.input.frames[0].scans["lidar_left"],
        c.input.sensors[0].lidar.as_ref().unwrap(),
        &c.input.sensors[0].vehicle_from_sensor(),
        c.input.frames[0].targets[1].approx_position_m,
        &c.input.targets.triangle,
        rigcal::solve::preprocess::GROUND_CLEARANCE_NOMINAL_M,
        1,
    );
    assert!(
        matches!(
            found,
            Err(rigcal::solve::preprocess::NotFound::FarFromLoggedPosition { .. })
        ),
        "{found:?}"
    );
}

/// Distance from `p` to the segment `a–b`.
fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
    (a + ab * t).distance(p)
}

#[test]
fn preprocessing_finds_chords_on_the_true_edges() {
    let c = case(0, &[0, 1, 2]);
    let truth = c.truth();
    for lidar in ["lidar_left", "lidar_right"] {
        let spec = truth.sensors.iter().find(|s| s.name == lidar).unwrap();
        let lidar_from_vehicle = spec.vehicle_from_sensor().inverse();
        let nominal = c.input.sensors.iter().find(|s| s.name == lidar).unwrap();
        let sheet = nominal.lidar.as_ref().unwrap();
        for f in &c.input.frames {
            let t = f
                .targets
                .iter()
                .find(|t| t.aimed_at.as_deref() == Some(lidar))
                .unwrap();
            let tri = frame_triangles(truth, f.index)[truth.frames[f.index]
                .targets
                .iter()
                .position(|x| x.id == t.id)
                .unwrap()];
            let tri = tri.map(|p| lidar_from_vehicle * p);
            let obs = rigcal::solve::preprocess::find_triangle(
                &f.scans[lidar],
                sheet,
                &nominal.vehicle_from_sensor(),
                t.approx_position_m,
                &truth.targets.triangle,
                rigcal::solve::preprocess::GROUND_CLEARANCE_NOMINAL_M,
                1,
            )
            .unwrap();
            assert_eq!(obs.chords.len(), 4, "{lidar} frame {}", f.index);
            for ch in &obs.chords {
                let ea = DVec3::from_array(ch.edge_a);
                let eb = DVec3::from_array(ch.edge_b);
                let da =
                    segment_distance(ea, tri[0], tri[2]).min(segment_distance(ea, tri[1], tri[2]));
                let db =
                    segment_distance(eb, tri[0], tri[2]).min(segment_distance(eb, tri[1], tri[2]));
                println!(
                    "{lidar} frame {} layer {}: beams {} edge distances {da:.4} {db:.4}",
                    f.index, ch.layer, ch.beams
                );
                assert!(
                    da < 0.08 && db < 0.08,
                    "{lidar} frame {} layer {}: {da} {db}",
                    f.index,
                    ch.layer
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
    // 3 frames of two straight-ahead Vs, 9 of a V carrying a board (the paper's 5, 4 near and off-axis).
    assert_eq!(frames.len(), 12);
    let c = case(0, &frames);
    let truth = c.truth();
    for f in &c.input.frames {
        for t in &f.targets {
            let lidar = t.aimed_at.as_deref().unwrap();
            let spec = truth.sensors.iter().find(|s| s.name == lidar).unwrap();
            let nominal = c.input.sensors.iter().find(|s| s.name == lidar).unwrap();
            let [r, p, _] = spec.rotation_deg.map(f64::to_radians);
            let levelled = rigcal::solve::lidar_tilt::levelled_from_lidar(r, p);
            // The true translation (the levelled frame's origin); the nominal yaw.
            let mut pose = nominal.vehicle_from_sensor();
            pose.translation = spec.vehicle_from_sensor().translation;
            for fit in [
                rigcal::solve::preprocess::VFit::TwoLines,
                rigcal::solve::preprocess::VFit::Template,
            ] {
                let v = rigcal::solve::preprocess::find_v(
                    &f.scans[lidar],
                    nominal.lidar.as_ref().unwrap(),
                    &pose,
                    &levelled,
                    t.approx_position_m,
                    &truth.targets.v_corner,
                    3,
                    fit,
                );
                let position = truth.frames[f.index]
                    .targets
                    .iter()
                    .find(|x| x.id == t.id)
                    .unwrap()
                    .position_m;
                let yaw = spec.rotation_deg[2].to_radians();
                let rel = DVec3::new(
                    position[0] - spec.translation_m[0],
                    position[1] - spec.translation_m[1],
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
    let c = case_with(&paper(), &OperatorModel::perfect(), 0, &all_frames());
    let truth = c.truth();
    let clean = solve::solve(&c.input, Method::Exact).unwrap();
    let mut input = c.input.clone();
    let sensor = "lidar_left";
    let spec = truth.sensors.iter().find(|s| s.name == sensor).unwrap();
    let vehicle_from_lidar = spec.vehicle_from_sensor();
    let target = &truth.frames[0].targets[0];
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
    let (e, e0) = (errors(truth, &cal, sensor), errors(truth, &clean, sensor));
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

// ---- `--method joint` ----

/// Gaussian range noise (σ metres, along each beam) on every return and pixel noise (σ px) on every corner,
/// seeded per frame; the scans' noise is then measured again from the data, as `solve` does.
fn with_noise(mut c: Case, seed: u64, range_sigma: f64, px_sigma: f64) -> Case {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let sheets: BTreeMap<String, rigcal::rig::LidarDatasheet> = c
        .input
        .sensors
        .iter()
        .filter_map(|s| Some((s.name.clone(), s.lidar.clone()?)))
        .collect();
    for f in &mut c.input.frames {
        let mut rng =
            rand_chacha::ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1000) + f.index as u64);
        let range = Normal::new(0.0, range_sigma).unwrap();
        let px = Normal::new(0.0, px_sigma).unwrap();
        for (name, scan) in f.scans.iter_mut() {
            for p in &mut scan.points {
                let dr = range.sample(&mut rng);
                let k = (p.range_m + dr) / p.range_m;
                p.xyz = p.xyz.map(|v| v * k);
                p.range_m += dr;
            }
            scan.range_sigma_m = noise::range_sigma(&scan.points, &sheets[name]);
        }
        if let Some(corners) = f.board_corners_px.as_mut() {
            for uv in corners {
                uv[0] += px.sample(&mut rng);
                uv[1] += px.sample(&mut rng);
            }
        }
    }
    c
}

/// Drop the returns that hit the ground (a lidar whose beams never reach it, or a rig on rough ground).
fn without_ground(mut c: Case) -> Case {
    let truth = c.draw.truth.clone();
    for f in &mut c.input.frames {
        for (name, scan) in f.scans.iter_mut() {
            let t = truth
                .sensors
                .iter()
                .find(|s| &s.name == name)
                .unwrap()
                .vehicle_from_sensor();
            scan.points
                .retain(|p| t.transform_point(DVec3::from_array(p.xyz)).z > 0.01);
        }
    }
    c
}

/// The accuracy targets (README, "Where it stands") on the data that need no noise model: a tape-measured rig (translations 1 cm off,
/// the principal point drawn 5 px from the centre the operator states), exact scans.
#[test]
fn joint_calibrates_a_tape_measured_rig_on_ideal_scans() {
    for seed in [0, 1] {
        let c = case(seed, &all_frames());
        let truth = c.truth();
        let cal = solve::solve(&c.input, Method::Joint).unwrap();
        report(&c, &cal);
        assert_eq!(cal.method, Method::Joint);
        let uncalibrated: Vec<_> = cal.uncalibrated().collect();
        assert!(uncalibrated.is_empty(), "seed {seed}: {uncalibrated:?}");
        for p in pairs(truth, &cal) {
            assert!(
                p.rotation_error_total_deg < 0.02 && p.translation_error_norm_m < 0.003,
                "seed {seed}: {p:?}"
            );
            // (Whether the stated σ is honest is a question for noisy data: `cargo bench --bench joint --
            // calibration`. Exact scans have no noise, only the beams' quantisation.)
            assert!(p.normalised.is_some(), "no σ for {p:?}");
        }
        let h = worst_height(truth, &cal);
        assert!(h < 0.003, "seed {seed}: height {h}");
        let rms = gt_reprojection(&c, &cal, true);
        assert!(
            rms < 0.1,
            "seed {seed}: GT corners {rms} px with the gauge removed"
        );
        // The principal point the operator did not know, recovered from the data.
        let cam = truth
            .sensors
            .iter()
            .find(|s| s.kind == SensorKind::Camera)
            .unwrap();
        let m = cam.camera.as_ref().unwrap();
        let got = cal.sensor(&cam.name).unwrap();
        let pp = got.principal_point_px.unwrap();
        let off = (pp[0] - m.principal_point_px[0]).hypot(pp[1] - m.principal_point_px[1]);
        let centred = (m.principal_point_px[0] - 359.5).hypot(m.principal_point_px[1] - 287.5);
        println!(
            "seed {seed}: principal point {pp:?}, true {:?}, error {off:.3} px",
            m.principal_point_px
        );
        assert!(
            off < 0.5 && centred > 2.0,
            "seed {seed}: pp {pp:?} vs {:?}",
            m.principal_point_px
        );
        for (est, t) in [
            (got.fx_px.unwrap(), m.fx_px()),
            (got.fy_px.unwrap(), m.fy_px()),
        ] {
            assert!(
                (est / t - 1.0).abs() < 5e-4,
                "seed {seed}: focal {est} vs {t}"
            );
        }
        let joint = cal.joint.as_ref().unwrap();
        assert!(joint.lm.as_ref().unwrap().converged);
        let corners = joint
            .residuals
            .iter()
            .find(|g| g.group == "chessboard corners")
            .unwrap();
        // Two coordinates of the 35 inner corners of each of the 9 boards.
        assert_eq!(corners.count, 2 * 35 * 9);
        assert!(cal.gauge.is_some() && cal.relative.len() == 3);
        assert!(
            !cal.warnings
                .iter()
                .any(|w| matches!(w, Warning::NominalContradicted { .. })),
            "seed {seed}: {:?}",
            cal.warnings
        );
        // Written and read back.
        let back: Calibration =
            serde_json::from_str(&serde_json::to_string(&cal).unwrap()).unwrap();
        assert_eq!(back, cal);
    }
}

/// A nominal translation 5 cm off on one axis (the tape slipped): named, and the relative results hold.
#[test]
fn a_nominal_translation_off_by_5_cm_is_named_and_the_rig_still_calibrates() {
    let mut sc = paper();
    let right = sc
        .sensors
        .iter()
        .position(|s| s.name == "lidar_right")
        .unwrap();
    let t = sc.sensors[right].translation_m;
    sc.sensors[right].nominal = Some(rigcal::scenario::NominalSpec {
        translation_m: Some([t[0], t[1], t[2] + 0.05]),
        ..Default::default()
    });
    let c = case_with(&sc, &OperatorModel::default(), 0, &all_frames());
    let cal = solve::solve(&c.input, Method::Joint).unwrap();
    report(&c, &cal);
    let named: Vec<(&str, &str)> = cal
        .warnings
        .iter()
        .filter_map(|w| match w {
            Warning::NominalContradicted {
                sensor, quantity, ..
            } => Some((sensor.as_str(), quantity.as_str())),
            _ => None,
        })
        .collect();
    assert!(named.contains(&("lidar_right", "z")), "{named:?}");
    assert!(
        !named.iter().any(|(s, q)| *s == "lidar_left"
            || *s == "camera"
            || (*s == "lidar_right" && *q != "z")),
        "only lidar_right z: {named:?}"
    );
    for p in pairs(c.truth(), &cal) {
        assert!(
            p.rotation_error_total_deg < 0.02 && p.translation_error_norm_m < 0.003,
            "{p:?}"
        );
    }
    assert!(worst_height(c.truth(), &cal) < 0.003);
}

/// Every sensor calibrated, every pair within `verify`'s relative tolerances (0.02°, 3 mm), heights ≤ 3 mm.
fn assert_calibrated_within_tolerance(c: &Case, cal: &Calibration) {
    assert!(cal.uncalibrated().next().is_none(), "{:?}", cal.warnings);
    for p in pairs(c.truth(), cal) {
        assert!(
            p.rotation_error_total_deg < 0.02 && p.translation_error_norm_m < 0.003,
            "{p:?}"
        );
    }
    assert!(worst_height(c.truth(), cal) < 0.003);
}

/// A drawing wrong everywhere (every sensor's nominal x, y, z 6 cm off, stated with the tape's 1 cm): the
/// relative results hold, and the gauge — which rests on those same nominals — is not claimed to the tape's
/// σ/√n. The y errors share one sign, so the data cannot see them; the x and z errors show the tape is bad,
/// and the stated σ are widened by what they show (`priors_widened`).
#[test]
fn a_drawing_off_everywhere_widens_the_gauge_to_what_the_data_show() {
    let mut sc = paper();
    let signs = [
        ("lidar_left", [1.0, 1.0, -1.0]),
        ("lidar_right", [1.0, 1.0, 1.0]),
        ("camera", [-1.0, 1.0, 1.0]),
    ];
    for (name, sign) in signs {
        let s = sc.sensors.iter_mut().find(|s| s.name == name).unwrap();
        let t = s.translation_m;
        s.nominal = Some(rigcal::scenario::NominalSpec {
            translation_m: Some([0, 1, 2].map(|k| t[k] + 0.06 * sign[k])),
            ..Default::default()
        });
    }
    let c = case_with(&sc, &OperatorModel::default(), 0, &all_frames());
    let cal = solve::solve(&c.input, Method::Joint).unwrap();
    report(&c, &cal);
    assert_calibrated_within_tolerance(&c, &cal);
    let factor = cal
        .warnings
        .iter()
        .find_map(|w| match w {
            Warning::PriorsWidened { group, factor, .. } if group.contains("translations") => {
                Some(*factor)
            }
            _ => None,
        })
        .unwrap_or_else(|| panic!("no priors_widened: {:?}", cal.warnings));
    assert!(factor > 2.0, "factor {factor}");
    // What rests on nothing but the widened (or set-aside) nominals is the gauge, stated as such: no
    // sensor is called unobservable for it.
    assert!(
        !cal.warnings
            .iter()
            .any(|w| matches!(w, Warning::Unobservable { .. })),
        "{:?}",
        cal.warnings
    );
    let posed = posed(c.truth(), &cal);
    let est: Vec<RigidTransform> = posed.iter().map(|p| p.1).collect();
    let truth: Vec<RigidTransform> = posed.iter().map(|p| p.2).collect();
    let g = gauge_errors(&est, &truth, cal.gauge.clone()).unwrap();
    let z = g.normalised().unwrap();
    println!(
        "gauge error {:?} m, {z:?} of its σ (factor {factor:.2})",
        g.position_error_m
    );
    // The y error (+6 cm on every sensor) is the gauge's own: 10σ of the tape's σ/√3 unwidened.
    assert!(g.position_error_m[1] > 0.05, "{g:?}");
    assert!(z.iter().all(|v| v.abs() < 3.0), "gauge {z:?}: {g:?}");
    // Nor does any sensor's absolute position claim better.
    for (name, e, t) in &posed {
        let u = cal.sensor(name).unwrap().uncertainty.clone().unwrap();
        let d = e.translation - t.translation;
        for k in 0..2 {
            assert!(
                (d[k] / u.translation_m[k]).abs() < 3.0,
                "{name} axis {k}: {d:?} vs {u:?}"
            );
        }
    }
}

/// `bumper`, seed 1, every sensor's nominal x, y and z `translation_m` off (a wrong drawing), solved by `joint`:
/// every sensor calibrated, every pair and height within `verify`'s tolerances, fx within 0.05 %.
fn bumper_with_a_drawing_off(translation_m: f64) -> Calibration {
    let sc = LoadedScenario::load("bumper").unwrap().scenario;
    let op = OperatorModel {
        drawing_error: rigcal::scenario::DrawingError {
            translation_m,
            ..Default::default()
        },
        ..OperatorModel::default()
    };
    let frames: Vec<usize> = (0..sc.frames.len()).collect();
    let c = case_with(&sc, &op, 1, &frames);
    let cal = solve::solve(&c.input, Method::Joint).unwrap();
    report(&c, &cal);
    assert_calibrated_within_tolerance(&c, &cal);
    let cam = c
        .truth()
        .sensors
        .iter()
        .find(|s| s.kind == SensorKind::Camera)
        .unwrap();
    let fx = cal.sensor(&cam.name).unwrap().fx_px.unwrap();
    let true_fx = cam.camera.as_ref().unwrap().fx_px();
    assert!((fx / true_fx - 1.0).abs() < 5e-4, "fx {fx} vs {true_fx}");
    cal
}

/// 5 cm off (the basin sweep's first step): the exact steps fit the camera's rotation and focal length at the
/// wrong camera position (≈ 6 px RMS), and a refinement from there settled with the lidars' yaws 0.27° off, the
/// focal length 3 % and the camera 12 cm — every sensor "calibrated". The steps now run again from where the
/// refinement put the sensors.
#[test]
fn a_drawing_5_cm_off_on_bumper_calibrates_from_a_second_start() {
    let cal = bumper_with_a_drawing_off(0.05);
    // The step tables are the exact method's from the operator's nominal, not from the second start.
    assert!(!cal.lidar_yaw.is_empty() && cal.camera.is_some());
}

/// 10 cm off: the exact steps place the two lidars' boards 23 cm apart sideways and fit the camera's focal length
/// 11 % long at the taped position; from there both passes of the refinement settled in the
/// zoom-against-distance valley (relative 5.7°) and every sensor was refused. The second start's camera
/// registered to the boards (`solve::joint::register`) starts it in the right basin, and the calibration says so.
#[test]
fn a_drawing_10_cm_off_on_bumper_calibrates_from_the_boards() {
    let cal = bumper_with_a_drawing_off(0.10);
    let start = cal.joint.as_ref().and_then(|j| j.camera_start.as_ref());
    let start = start.expect("the second start registered the camera");
    assert!(start.boards >= 3 && start.rms_m < 0.02, "{start:?}");
}

#[test]
fn joint_is_never_worse_than_paper_on_noisy_scans() {
    for seed in 0..3 {
        let c = with_noise(case(seed, &all_frames()), seed, 0.03, 0.01);
        let paper = solve::solve(&c.input, Method::Paper).unwrap();
        let joint = solve::solve(&c.input, Method::Joint).unwrap();
        let (p, j) = (pairs(c.truth(), &paper), pairs(c.truth(), &joint));
        for (p, j) in p.iter().zip(&j) {
            println!(
                "seed {seed} {} → {}: paper {:.4}° {:.1} mm, joint {:.4}° {:.1} mm",
                p.parent,
                p.child,
                p.rotation_error_total_deg,
                p.translation_error_norm_m * 1000.0,
                j.rotation_error_total_deg,
                j.translation_error_norm_m * 1000.0
            );
            assert!(
                j.rotation_error_total_deg <= p.rotation_error_total_deg,
                "seed {seed}: {j:?} vs {p:?}"
            );
        }
        let (p, j) = (
            gt_reprojection(&c, &paper, true),
            gt_reprojection(&c, &joint, true),
        );
        println!("seed {seed} reprojection: paper {p:.4} px joint {j:.4} px");
        assert!(j <= p, "seed {seed}: reprojection joint {j} vs paper {p}");
    }
}

#[test]
fn degenerate_data_yields_named_unobservable_warnings() {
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
    let c = without_ground(with_noise(
        case(7, &[0, 3, 4, 5, 6, 7, 8, 9, 10]),
        7,
        0.03,
        0.05,
    ));
    let cal = solve::solve(&c.input, Method::Joint).unwrap();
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
    let c = with_noise(case(7, &[0, 1, 2, 3, 4, 5, 6]), 7, 0.03, 0.01);
    let cal = solve::solve(&c.input, Method::Joint).unwrap();
    let w = unobservable(&cal);
    assert!(
        w.iter()
            .any(|(s, _, h)| s == "camera" && h.contains("chessboard views")),
        "{w:?}"
    );
    // The full data set at the same noise flags nothing of the camera.
    let c = with_noise(case(7, &all_frames()), 7, 0.03, 0.05);
    let cal = solve::solve(&c.input, Method::Joint).unwrap();
    let w = unobservable(&cal);
    assert!(!w.iter().any(|(s, _, _)| s == "camera"), "{w:?}");
}
