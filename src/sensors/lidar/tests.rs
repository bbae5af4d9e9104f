use glam::{DVec3, Vec3};

use super::*;
use crate::geometry::azimuth_elevation;
use crate::scene::{Material, Primitive, Scene, SceneObject, WorldTriangle};

/// A square of side `2·half_m` centred at `centre`, perpendicular to `normal`, front face along `normal`.
fn square(
    centre: DVec3,
    normal: DVec3,
    half_m: f64,
    target_id: u32,
    material: u32,
) -> Vec<WorldTriangle> {
    let n = normal.normalize();
    let helper = if n.z.abs() < 0.9 { DVec3::Z } else { DVec3::X };
    let u = helper.cross(n).normalize() * half_m;
    let v = n.cross(u);
    // Counter-clockwise seen from the +n side: (−u−v), (u−v), (u+v), (−u+v).
    let c = [
        centre - u - v,
        centre + u - v,
        centre + u + v,
        centre - u + v,
    ]
    .map(|p| p.as_vec3());
    vec![
        WorldTriangle {
            vertices: [c[0], c[1], c[2]],
            material,
            target_id,
        },
        WorldTriangle {
            vertices: [c[0], c[2], c[3]],
            material,
            target_id,
        },
    ]
}

/// A rectangle in the plane x = `x`, spanning `y0..y1`, `z0..z1`, facing −x.
fn rect_x(
    x: f64,
    y0: f64,
    y1: f64,
    z0: f64,
    z1: f64,
    target_id: u32,
    material: u32,
) -> Vec<WorldTriangle> {
    let p = |y: f64, z: f64| Vec3::new(x as f32, y as f32, z as f32);
    // Seen from −x, +y is to the right... counter-clockwise seen from −x: (y1,z0) → (y0,z0) → (y0,z1).
    let (a, b, c, d) = (p(y1, z0), p(y0, z0), p(y0, z1), p(y1, z1));
    vec![
        WorldTriangle {
            vertices: [a, b, c],
            material,
            target_id,
        },
        WorldTriangle {
            vertices: [a, c, d],
            material,
            target_id,
        },
    ]
}

/// Materials by index: reflectivity table, all double-sided.
fn tracer_with(tris: &[WorldTriangle], reflectivity: &[f32]) -> SceneTracer {
    SceneTracer::from_world_triangles(tris, |m| reflectivity.get(m as usize).map(|&r| (r, true)))
}

/// A noiseless, loss-free model with a single beam at azimuth 0 in one layer at elevation 0.
fn single_beam(sub_h: u32, sub_v: u32) -> LidarModel {
    LidarModel {
        layers_elevation_deg: vec![0.0],
        azimuth_min_deg: 0.0,
        azimuth_max_deg: 0.0,
        sub_rays_horizontal: sub_h,
        sub_rays_vertical: sub_v,
        range_noise_sigma_m: 0.0,
        range_quantization_m: 0.0,
        dropout_probability: 0.0,
        ..LidarModel::default()
    }
}

fn left_pose() -> RigidTransform {
    RigidTransform::from_rpy(
        DVec3::new(3.55, 0.80, 0.50),
        0.7773f64.to_radians(),
        1.3961f64.to_radians(),
        42.5915f64.to_radians(),
    )
}

#[test]
fn ideal_points_are_the_exact_ray_plane_intersections() {
    let vehicle_from_lidar = left_pose();
    let p0 = DVec3::new(14.0, 9.0, 0.7);
    let n = DVec3::new(-1.0, -0.35, 0.12).normalize();
    let tracer = tracer_with(&square(p0, n, 600.0, 3, 0), &[0.5]);
    let model = LidarModel::default().idealised();
    let returns = scan(&tracer, &model, &vehicle_from_lidar, 7).expect("scan");

    let o = vehicle_from_lidar.translation;
    let mut expected_count = 0;
    for layer in 0..model.layers_elevation_deg.len() {
        for beam in 0..model.beams_per_layer() {
            let d = vehicle_from_lidar.rotation
                * beam_direction(
                    model.beam_azimuth_deg(beam).to_radians(),
                    model.layers_elevation_deg[layer].to_radians(),
                );
            let t = n.dot(p0 - o) / n.dot(d);
            if t >= model.min_range_m && t <= model.max_range_m {
                expected_count += 1;
            }
        }
    }
    assert!(
        expected_count > 500,
        "the plane should fill most of the field ({expected_count})"
    );
    assert_eq!(returns.len(), expected_count);
    for r in &returns {
        let d_lidar = beam_direction(r.azimuth_deg.to_radians(), r.elevation_deg.to_radians());
        let d = vehicle_from_lidar.rotation * d_lidar;
        let t = n.dot(p0 - o) / n.dot(d);
        let exact_in_vehicle = o + d * t;
        let point_in_vehicle = vehicle_from_lidar * r.point_in_lidar;
        let err = (point_in_vehicle - exact_in_vehicle).length();
        assert!(
            err <= 1e-3,
            "layer {} beam {}: {err} m off",
            r.layer,
            r.beam
        );
        assert!((r.range_m - t).abs() <= 1e-3);
        assert!(
            n.dot(point_in_vehicle - p0).abs() <= 1e-3,
            "point off the plane"
        );
        assert_eq!(r.target, 3);
        assert_eq!(r.echo, 0);
        // The point in the lidar frame lies along the nominal beam.
        assert!(r.point_in_lidar.normalize().abs_diff_eq(d_lidar, 1e-12));
    }
}

#[test]
fn a_beam_straddling_two_planes_gives_two_echoes() {
    // Near plane covers y > 0 (the left half of the beam), far plane everything.
    let mut tris = rect_x(10.0, 0.0, 5.0, -5.0, 5.0, 1, 0);
    tris.extend(rect_x(20.0, -50.0, 50.0, -50.0, 50.0, 2, 1));
    let tracer = tracer_with(&tris, &[0.8, 0.4]);
    let model = single_beam(8, 3);
    let returns = scan(&tracer, &model, &RigidTransform::IDENTITY, 1).expect("scan");
    assert_eq!(returns.len(), 2, "{returns:?}");
    let (near, far) = (&returns[0], &returns[1]);
    assert_eq!((near.echo, far.echo), (0, 1));
    assert_eq!((near.target, far.target), (1, 2));
    // Sub-rays are at most 0.4° off axis: ranges within 10 m·(1/cos 0.4° − 1) ≈ 0.25 mm of the plane distance.
    assert!((near.range_m - 10.0).abs() < 1e-3, "{}", near.range_m);
    assert!((far.range_m - 20.0).abs() < 1e-3, "{}", far.range_m);
    // Each plane fills half the beam: apparent reflectivity ρ/2.
    assert!((near.intensity - 0.4).abs() < 1e-3, "{}", near.intensity);
    assert!((far.intensity - 0.2).abs() < 1e-3, "{}", far.intensity);

    // With max_echoes = 1 only the near one is left; with a separation wider than the gap they merge.
    let one = scan(
        &tracer,
        &LidarModel {
            max_echoes: 1,
            ..model.clone()
        },
        &RigidTransform::IDENTITY,
        1,
    )
    .expect("scan");
    assert_eq!(one.len(), 1);
    assert_eq!(one[0].target, 1);
    let merged = scan(
        &tracer,
        &LidarModel {
            echo_separation_m: 15.0,
            ..model.clone()
        },
        &RigidTransform::IDENTITY,
        1,
    )
    .expect("scan");
    assert_eq!(merged.len(), 1);
    // P-weighted mean: the near half carries 0.8/100, the far half 0.4/400 per unit weight.
    let (pn, pf) = (0.8 / 100.0, 0.4 / 400.0);
    let expected = (pn * 10.0 + pf * 20.0) / (pn + pf);
    assert!(
        (merged[0].range_m - expected).abs() < 2e-3,
        "{} vs {expected}",
        merged[0].range_m
    );
    assert_eq!(
        merged[0].target, 1,
        "the near plane carries most of the power"
    );
}

#[test]
fn a_dark_target_drops_out_beyond_the_threshold_range() {
    let model = single_beam(3, 7);
    let rho = 0.02;
    // Threshold range for ρ: detection_range · √(ρ / detection_reflectivity) = 50·√0.2 ≈ 22.36 m.
    let limit = model.detection_range_m * (rho / model.detection_reflectivity).sqrt();
    assert!((limit - 22.36).abs() < 0.01);
    let at = |x: f64, reflectivity: f32| {
        let tracer = tracer_with(&rect_x(x, -20.0, 20.0, -20.0, 20.0, 1, 0), &[reflectivity]);
        scan(&tracer, &model, &RigidTransform::IDENTITY, 5).expect("scan")
    };
    assert_eq!(
        at(limit - 0.3, rho as f32).len(),
        1,
        "seen just inside the limit"
    );
    assert_eq!(at(10.0, rho as f32).len(), 1, "seen near");
    assert!(
        at(limit + 0.3, rho as f32).is_empty(),
        "gone just beyond the limit"
    );
    assert!(at(40.0, rho as f32).is_empty(), "gone far");
    assert_eq!(
        at(limit + 0.3, 0.85).len(),
        1,
        "a bright target is still seen there"
    );
    // The ideal model has no threshold.
    let tracer = tracer_with(&rect_x(40.0, -20.0, 20.0, -20.0, 20.0, 1, 0), &[rho as f32]);
    assert_eq!(
        scan(&tracer, &model.idealised(), &RigidTransform::IDENTITY, 5)
            .expect("scan")
            .len(),
        1
    );
}

/// A wall at x = 10 m seen by a lidar at the origin over ±40°, four layers, one sub-ray per beam.
fn wall_scan(model: &LidarModel, seed: u64) -> Vec<LidarReturn> {
    let tracer = tracer_with(&rect_x(10.0, -40.0, 40.0, -10.0, 10.0, 1, 0), &[0.6]);
    scan(&tracer, model, &RigidTransform::IDENTITY, seed).expect("scan")
}

fn wall_model() -> LidarModel {
    LidarModel {
        azimuth_min_deg: -40.0,
        azimuth_max_deg: 40.0,
        sub_rays_horizontal: 1,
        sub_rays_vertical: 1,
        range_quantization_m: 0.0,
        dropout_probability: 0.0,
        ..LidarModel::default()
    }
}

fn wall_true_range(r: &LidarReturn) -> f64 {
    10.0 / (r.azimuth_deg.to_radians().cos() * r.elevation_deg.to_radians().cos())
}

#[test]
fn range_noise_has_the_configured_sigma() {
    let sigma = 0.05;
    let model = LidarModel {
        range_noise_sigma_m: sigma,
        ..wall_model()
    };
    let returns = wall_scan(&model, 11);
    assert_eq!(returns.len(), 4 * 321);
    let residuals: Vec<f64> = returns
        .iter()
        .map(|r| r.range_m - wall_true_range(r))
        .collect();
    let n = residuals.len() as f64;
    let mean = residuals.iter().sum::<f64>() / n;
    let std = (residuals.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    // Standard errors: mean σ/√n ≈ 0.7 mm, std σ/√(2n) ≈ 1 mm; allow 5 of each.
    assert!(mean.abs() < 5.0 * sigma / n.sqrt(), "mean {mean}");
    assert!(
        (std - sigma).abs() < 5.0 * sigma / (2.0 * n).sqrt(),
        "std {std}"
    );
    // And the points move along their beams, so they stay on the nominal rays.
    for r in &returns {
        assert!((r.point_in_lidar.length() - r.range_m).abs() < 1e-9);
    }
}

#[test]
fn ranges_snap_to_the_quantisation_grid() {
    let q = 0.04;
    let model = LidarModel {
        range_noise_sigma_m: 0.0,
        range_quantization_m: q,
        ..wall_model()
    };
    let returns = wall_scan(&model, 3);
    assert_eq!(returns.len(), 4 * 321);
    let mut distinct = std::collections::BTreeSet::new();
    for r in &returns {
        let steps = r.range_m / q;
        assert!(
            (steps - steps.round()).abs() < 1e-6,
            "{} is not a multiple of {q}",
            r.range_m
        );
        assert!((r.range_m - wall_true_range(r)).abs() <= q / 2.0 + 1e-6);
        distinct.insert(steps.round() as i64);
    }
    assert!(
        distinct.len() > 20,
        "the slanted ranges should span many steps ({})",
        distinct.len()
    );
}

#[test]
fn dropout_loses_about_the_configured_fraction() {
    let model = LidarModel {
        dropout_probability: 0.25,
        ..wall_model()
    };
    let n: f64 = 4.0 * 321.0;
    let kept = wall_scan(&model, 9).len() as f64;
    let expected = n * 0.75;
    let sd = (n * 0.25 * 0.75).sqrt();
    assert!((kept - expected).abs() < 5.0 * sd, "kept {kept} of {n}");
}

fn cluttered_tracer() -> SceneTracer {
    let mut tris = rect_x(8.0, -1.0, 1.5, -3.0, 3.0, 1, 0);
    tris.extend(rect_x(8.3, 1.2, 3.0, -0.3, 0.1, 2, 1));
    // A low wall whose top edge cuts layer 2's footprint (vertical footprints tile the field): two echoes.
    tris.extend(rect_x(6.0, -3.0, -1.5, -1.0, 0.45, 3, 0));
    tris.extend(square(
        DVec3::new(25.0, -5.0, 0.0),
        DVec3::new(-1.0, 0.4, 0.0),
        30.0,
        0,
        2,
    ));
    tris.extend(square(DVec3::new(0.0, 0.0, -0.5), DVec3::Z, 100.0, 0, 2));
    tracer_with(&tris, &[0.85, 0.05, 0.3])
}

#[test]
fn same_seed_same_output_for_any_thread_count() {
    let tracer = cluttered_tracer();
    let model = LidarModel {
        dropout_probability: 0.05,
        ..LidarModel::default()
    };
    let pose = RigidTransform::from_rpy(DVec3::new(0.0, 0.0, 0.5), 0.01, 0.02, 0.1);
    let run = |threads: usize, seed: u64| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool")
            .install(|| scan(&tracer, &model, &pose, seed).expect("scan"))
    };
    let one = run(1, 42);
    let two = run(2, 42);
    assert!(one.len() > 1000, "{}", one.len());
    assert!(
        one.iter().any(|r| r.echo > 0),
        "the scene has multi-echo beams"
    );
    assert_eq!(one, two);
    let other_seed = run(2, 43);
    assert_ne!(one, other_seed);
}

#[test]
fn output_is_ordered_and_covers_the_mirrored_fields() {
    // A closed double-sided box 30 m around the origin: every beam hits.
    let mut tris = Vec::new();
    for n in [
        DVec3::X,
        -DVec3::X,
        DVec3::Y,
        -DVec3::Y,
        DVec3::Z,
        -DVec3::Z,
    ] {
        tris.extend(square(n * 30.0, -n, 30.0, 0, 0));
    }
    let tracer = tracer_with(&tris, &[0.5]);
    let left = LidarModel::default().idealised();
    let right = LidarModel {
        azimuth_min_deg: -35.0,
        azimuth_max_deg: 50.0,
        ..left.clone()
    };
    assert_eq!(left.beams_per_layer(), 341);
    assert_eq!(right.beams_per_layer(), 341);
    let mut fields = Vec::new();
    for model in [&left, &right] {
        let returns = scan(&tracer, model, &RigidTransform::IDENTITY, 0).expect("scan");
        assert_eq!(returns.len(), 4 * 341);
        for (i, r) in returns.iter().enumerate() {
            assert_eq!(usize::from(r.layer), i / 341);
            assert_eq!(r.beam as usize, i % 341);
            assert_eq!(r.azimuth_deg, model.beam_azimuth_deg(r.beam as usize));
            assert_eq!(
                r.elevation_deg,
                model.layers_elevation_deg[usize::from(r.layer)]
            );
            let (az, el) = azimuth_elevation(r.point_in_lidar);
            assert!((az.to_degrees() - r.azimuth_deg).abs() < 1e-9);
            assert!((el.to_degrees() - r.elevation_deg).abs() < 1e-9);
        }
        let first = returns.first().map(|r| r.azimuth_deg);
        let last = returns.last().map(|r| r.azimuth_deg);
        assert_eq!(first, Some(model.azimuth_min_deg));
        assert!((last.unwrap_or(f64::NAN) - model.azimuth_max_deg).abs() < 1e-9);
        fields.push(returns);
    }
    // Mirrored: right beam k is left beam 340 − k reflected in the x–z plane.
    for (l, r) in fields[0].iter().zip(&fields[1]) {
        let mirror = fields[0][usize::from(l.layer) * 341 + 340 - l.beam as usize];
        assert!((r.azimuth_deg + mirror.azimuth_deg).abs() < 1e-9);
        let reflected = DVec3::new(
            mirror.point_in_lidar.x,
            -mirror.point_in_lidar.y,
            mirror.point_in_lidar.z,
        );
        assert!(
            r.point_in_lidar.abs_diff_eq(reflected, 1e-3),
            "{:?} vs {reflected:?}",
            r.point_in_lidar
        );
    }
}

#[test]
fn intensity_is_the_apparent_reflectivity_of_a_scene_material() {
    // Through a real Scene: a plane of ρ = 0.6 turned 30° from the beam, filling it.
    let tilt = 30f64.to_radians();
    let normal = DVec3::new(-tilt.cos(), tilt.sin(), 0.0);
    let tris = square(DVec3::new(12.0, 0.0, 0.0), normal, 5.0, 4, 0);
    let positions: Vec<[f32; 3]> = tris
        .iter()
        .flat_map(|t| t.vertices)
        .map(|v| v.to_array())
        .collect();
    let scene = Scene {
        objects: vec![SceneObject {
            name: "plane".into(),
            target_id: 4,
            target_kind: None,
            vehicle_from_object: RigidTransform::IDENTITY,
            primitives: vec![Primitive {
                indices: (0..positions.len() as u32).collect(),
                positions,
                material: 0,
                ..Primitive::default()
            }],
        }],
        materials: vec![Material {
            name: "grey".into(),
            base_color: [0.5, 0.5, 0.5, 1.0],
            metallic: 0.0,
            roughness: 1.0,
            base_color_texture: None,
            nir_reflectivity: 0.6,
            double_sided: false,
        }],
        textures: Vec::new(),
    };
    let tracer = SceneTracer::new(&scene);
    let returns = scan(&tracer, &single_beam(3, 7), &RigidTransform::IDENTITY, 2).expect("scan");
    assert_eq!(returns.len(), 1);
    assert_eq!(returns[0].target, 4);
    let expected = 0.6 * tilt.cos() as f32;
    assert!(
        (returns[0].intensity - expected).abs() < 2e-3,
        "{} vs {expected}",
        returns[0].intensity
    );
    assert!((returns[0].range_m - 12.0).abs() < 0.01);
    // A white plane at normal incidence reads 1.0.
    let white = tracer_with(&rect_x(12.0, -5.0, 5.0, -5.0, 5.0, 1, 0), &[1.0]);
    let w = scan(&white, &single_beam(3, 7), &RigidTransform::IDENTITY, 2).expect("scan");
    assert!((w[0].intensity - 1.0).abs() < 1e-3, "{}", w[0].intensity);
}

#[test]
fn invalid_models_are_rejected() {
    let ok = LidarModel::default();
    assert_eq!(validate_model(&ok), Ok(()));
    let bad = [
        LidarModel {
            azimuth_step_deg: 0.0,
            ..ok.clone()
        },
        LidarModel {
            sub_rays_vertical: 0,
            ..ok.clone()
        },
        LidarModel {
            layers_elevation_deg: Vec::new(),
            ..ok.clone()
        },
        LidarModel {
            max_range_m: 0.1,
            ..ok.clone()
        },
        LidarModel {
            dropout_probability: 1.5,
            ..ok.clone()
        },
        LidarModel {
            range_noise_sigma_m: f64::NAN,
            ..ok.clone()
        },
    ];
    let tracer = SceneTracer::new(&Scene::default());
    for model in &bad {
        assert!(validate_model(model).is_err(), "{model:?}");
        assert!(scan(&tracer, model, &RigidTransform::IDENTITY, 0).is_err());
    }
}

#[test]
fn scan_rays_match_the_scan_order_and_count() {
    let model = LidarModel::default();
    let rays = scan_rays(&model, &left_pose(), 5).expect("rays");
    assert_eq!(rays.len(), rays_per_scan(&model));
    assert_eq!(rays.len(), 4 * 341 * 21);
    assert_eq!((rays[0].layer, rays[0].beam), (0, 0));
    assert_eq!((rays[21].layer, rays[21].beam), (0, 1));
    let last = rays[rays.len() - 1];
    assert_eq!((last.layer, last.beam), (3, 340));
    for r in &rays {
        assert!((r.direction_in_vehicle.length() - 1.0).abs() < 1e-6);
    }
    // Sub-ray j = iv·3 + ih of a beam passes through its own cell of the 3 × 7 split of the footprint.
    let lidar_from_vehicle = left_pose().rotation.transpose();
    let (nh, nv) = (3, 7);
    for (k, r) in rays.iter().enumerate().take(21 * 341 * 2).step_by(7) {
        let j = k % 21;
        let (ih, iv) = ((j % nh) as f64, (j / nh) as f64);
        let (az, el) = azimuth_elevation(lidar_from_vehicle * r.direction_in_vehicle.as_dvec3());
        let daz = az.to_degrees() - model.beam_azimuth_deg(r.beam as usize);
        let del = el.to_degrees() - model.layers_elevation_deg[r.layer as usize];
        let (h, v) = (
            model.horizontal_divergence_deg,
            model.vertical_divergence_deg,
        );
        let cell_h = (ih / nh as f64 - 0.5) * h..=((ih + 1.0) / nh as f64 - 0.5) * h;
        let cell_v = (iv / nv as f64 - 0.5) * v..=((iv + 1.0) / nv as f64 - 0.5) * v;
        let tol = 1e-4;
        assert!(
            daz >= cell_h.start() - tol && daz <= cell_h.end() + tol,
            "ray {k}: Δaz {daz}° outside {cell_h:?}"
        );
        assert!(
            del >= cell_v.start() - tol && del <= cell_v.end() + tol,
            "ray {k}: Δel {del}° outside {cell_v:?}"
        );
    }
    // The draw is the scan's: the same seed gives the same rays, another seed other rays.
    assert_eq!(rays, scan_rays(&model, &left_pose(), 5).expect("rays"));
    let other = scan_rays(&model, &left_pose(), 6).expect("rays");
    let moved = rays.iter().zip(&other).filter(|(a, b)| a != b).count();
    assert!(
        moved > rays.len() * 99 / 100,
        "{moved} of {} moved",
        rays.len()
    );
    // One sub-ray per beam is the beam's axis, whatever the seed.
    let ideal = model.idealised();
    let axis = left_pose().rotation * beam_direction((-50f64).to_radians(), (-1.2f64).to_radians());
    for seed in [0, 1, 2] {
        let r = scan_rays(&ideal, &left_pose(), seed).expect("rays")[0];
        assert!(r.direction_in_vehicle.as_dvec3().abs_diff_eq(axis, 1e-6));
    }
}

/// Mean apparent reflectivity over `scans` seeds of one beam (3 × 7 sub-rays, ρ = 1 wall at 10 m) whose
/// footprint a horizontal edge cuts at `covered` of its height from the bottom (the wall below the edge).
fn mean_covered_fraction(covered: f64, scans: u64) -> f64 {
    let model = LidarModel {
        detection_reflectivity: 0.0,
        ..single_beam(3, 7)
    };
    let half = model.vertical_divergence_deg / 2.0;
    let edge_z = 10.0
        * (-half + covered * model.vertical_divergence_deg)
            .to_radians()
            .tan();
    let tracer = tracer_with(&rect_x(10.0, -5.0, 5.0, -5.0, edge_z, 1, 0), &[1.0]);
    let total: f64 = (0..scans)
        .map(|seed| {
            let r = scan(&tracer, &model, &RigidTransform::IDENTITY, seed).expect("scan");
            r.first().map_or(0.0, |r| f64::from(r.intensity))
        })
        .sum();
    total / scans as f64
}

#[test]
fn a_footprint_cut_by_an_edge_returns_its_covered_fraction_on_average() {
    // The edge 0.3 of the way into the fourth of seven rows: the footprint is 3.3/7 = 0.471 covered. Fixed
    // cell centres would return 3/7 = 0.429 on every scan; the drawn sub-rays return the continuous
    // fraction on average (σ of one scan ≈ √(0.3·0.7)/7 = 0.065, of the mean of 400 ≈ 0.003).
    let covered = 3.3 / 7.0;
    let mean = mean_covered_fraction(covered, 400);
    assert!(
        (mean - covered).abs() < 0.012,
        "mean covered fraction {mean:.4}, the footprint's {covered:.4}"
    );
    // Near a row boundary too (0.9 of the way into the second row).
    let covered = 1.9 / 7.0;
    let mean = mean_covered_fraction(covered, 400);
    assert!(
        (mean - covered).abs() < 0.012,
        "mean covered fraction {mean:.4}, the footprint's {covered:.4}"
    );
}

#[test]
fn beam_seeds_differ_per_beam_and_layer() {
    let mut seen = std::collections::HashSet::new();
    for layer in 0..4u8 {
        for beam in 0..341u32 {
            assert!(seen.insert(beam_seed(1, layer, beam)));
        }
    }
    assert_ne!(beam_seed(1, 0, 0), beam_seed(2, 0, 0));
}

#[test]
fn paper_frame_0_lidar_left_sees_its_triangle_where_it_stands() {
    use crate::scenario::LoadedScenario;
    use crate::scene::build::SceneBuilder;
    let loaded = LoadedScenario::load("paper").expect("paper preset");
    let builder = SceneBuilder::new(&loaded).expect("scene builder");
    let tracer = SceneTracer::new(&builder.frame(0).expect("frame 0"));
    let spec = loaded.scenario.sensor("lidar_left").expect("lidar_left");
    let model = spec.lidar.clone().expect("lidar model").idealised();
    let vehicle_from_lidar = spec.vehicle_from_sensor();
    let target = builder
        .targets(0)
        .expect("targets")
        .into_iter()
        .find(|t| t.aimed_at.as_deref() == Some("lidar_left"))
        .expect("a target aimed at lidar_left");
    let returns = scan(&tracer, &model, &vehicle_from_lidar, 0).expect("scan");
    let on_target: Vec<_> = returns.iter().filter(|r| r.target == target.id).collect();
    // 6 m away a 2 m-wide target spans ~19° of azimuth: dozens of beams in every layer that reaches it.
    assert!(
        on_target.len() > 60,
        "{} points on target {}",
        on_target.len(),
        target.id
    );
    let target_from_vehicle = target.vehicle_from_target.inverse();
    for r in &on_target {
        let p = target_from_vehicle * (vehicle_from_lidar * r.point_in_lidar);
        // The triangle stands in its local x–z plane, base on the ground, apex 2 m up.
        assert!(p.y.abs() < 1e-3, "{} m off the target plane", p.y);
        assert!(p.z > -1e-3 && p.z < 2.0 + 1e-3, "height {}", p.z);
        assert!(p.x.abs() < 1.0 + 1e-3, "across {}", p.x);
    }
    // Background points exist too (ground, clutter), and the ground is background.
    assert!(returns.iter().any(|r| r.target == 0));
}
