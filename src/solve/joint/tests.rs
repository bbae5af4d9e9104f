use super::covariance::{cr2_meat, imprecise, robust_covariance};
use super::*;
use crate::solve::lm::Problem;
use levenberg_marquardt::differentiate_numerically;

/// A lidar, a camera with distortion, a triangle and a board-carrying V; one observation of every kind.
fn problem() -> JointProblem {
    let targets = crate::rig::tests::targets();
    let faces = v_face_normals(&targets);
    let lidars = vec![LidarParams {
        name: "lidar".into(),
        offset: 0,
    }];
    let camera = Some(CameraParams {
        name: "camera".into(),
        offset: 6,
        distortion: true,
        model: crate::rig::tests::camera(),
    });
    let placements = vec![
        PlacementParams {
            frame: 0,
            target_id: 1,
            kind: TargetKind::Triangle,
            offset: 21,
            board: false,
        },
        PlacementParams {
            frame: 1,
            target_id: 1,
            kind: TargetKind::VCorner,
            offset: 24,
            board: true,
        },
    ];
    let p = DVec3::new(6.0, 0.3, 0.2);
    let obs = vec![
        Obs::Face {
            lidar: 0,
            placement: 0,
            normal_local: DVec3::Y,
            p,
        },
        Obs::Face {
            lidar: 0,
            placement: 1,
            normal_local: faces[1].1,
            p: DVec3::new(4.0, -1.0, 0.1),
        },
        // On the V: in front of the apex, beside face 1.
        Obs::VPoint {
            lidar: 0,
            placement: 1,
            p: DVec3::new(2.5382, -3.0749, -0.2186),
        },
        Obs::VPoint {
            lidar: 0,
            placement: 1,
            p: DVec3::new(2.9961, -3.1696, -0.0084),
        },
        Obs::Edge {
            lidar: 0,
            placement: 0,
            p,
            sign: -1.0,
            weight: 1.5,
        },
        Obs::Ground {
            lidar: 0,
            p: DVec3::new(12.0, 1.0, -0.6),
        },
        Obs::Corner {
            placement: 1,
            offset: (0.2, -0.1),
            px: [300.0, 250.0],
        },
        Obs::Prior {
            index: 14,
            value: 360.0,
            sigma: 10.0,
        },
        Obs::ApexLine {
            placement: 1,
            lidar: 0,
            sigma: 0.005,
        },
    ];
    let groups = vec![Group {
        name: "all".into(),
        unit: "",
        kind: Kind::Faces,
        sigma: 0.01,
    }];
    let entries: Vec<Entry> = obs.into_iter().map(|obs| Entry { obs, group: 0 }).collect();
    let rows = entries.iter().map(JointProblem::entry_rows).sum();
    #[rustfmt::skip]
    let x0 = DVector::from_vec(vec![
        3.5, 0.8, 0.5, 0.01, 0.02, 0.7,
        1.9, 0.05, 1.55, 0.017, 0.019, 0.017, 912.0, 972.0, 359.5, 287.5, -0.1, 0.05, 0.001, -0.002, 0.01,
        8.7, 3.8, 0.8,
        7.5, 0.1, 3.0, 3.1,
    ]);
    JointProblem {
        lidars,
        camera,
        placements,
        entries,
        groups,
        weights: vec![0.7; rows],
        rows,
        n: x0.len(),
        ground_z: 0.0,
        targets,
        x0,
    }
}

#[test]
fn a_sensor_pose_the_data_do_not_shrink_rests_on_its_prior() {
    let mut pr = problem();
    let deg = 1f64.to_radians();
    // The lidar's height and angles (indices 2–5) and the camera's pitch (10) at their operator σ; a
    // placement's x (21) too, which is not a sensor's.
    for (index, sigma) in [
        (2, 0.01),
        (3, 2.0 * deg),
        (4, 2.0 * deg),
        (5, 2.5 * deg),
        (10, 2.0 * deg),
        (21, 0.3),
    ] {
        pr.entries.push(Entry {
            obs: Obs::Prior {
                index,
                value: pr.x0[index],
                sigma,
            },
            group: 0,
        });
    }
    let x = pr.x0.clone();
    let mut sigma = DVector::from_element(x.len(), 1e-4);
    // The lidar's pitch barely moved from its 2° prior; the camera's pitch at 40 % of it is data;
    // the placement's x and the camera's cx (a prior at index 14) at their priors are not sensor poses.
    sigma[4] = 1.5 * deg;
    sigma[10] = 0.8 * deg;
    sigma[21] = 0.3;
    sigma[14] = 10.0;
    let r = pr.resting_on_priors(&x, &sigma);
    assert_eq!(r.len(), 1, "{r:?}");
    assert_eq!(
        (r[0].sensor.as_str(), r[0].parameter.as_str()),
        ("lidar", "pitch")
    );
    assert!((r[0].posterior_sigma - 1.5).abs() < 1e-9 && (r[0].prior_sigma - 2.0).abs() < 1e-9);
    // A height at 0.6 of its prior's σ is data; at 0.9 of it, the prior.
    sigma[2] = 0.006;
    assert_eq!(pr.resting_on_priors(&x, &sigma).len(), 1);
    sigma[2] = 0.009;
    let r = pr.resting_on_priors(&x, &sigma);
    assert!(r.iter().any(|r| r.parameter == "z"), "{r:?}");
    // A height stated with σ 0 is held: its 1σ stays at the hold's, and that is the operator's statement,
    // not a nominal the data failed to move.
    let mut held = pr.clone();
    for e in &mut held.entries {
        if let Obs::Prior {
            index: 2, sigma, ..
        } = &mut e.obs
        {
            *sigma = EXACT_PRIOR_SIGMA;
        }
    }
    let mut s_held = sigma.clone();
    s_held[2] = EXACT_PRIOR_SIGMA;
    let r = held.resting_on_priors(&x, &s_held);
    assert!(!r.iter().any(|r| r.parameter == "z"), "{r:?}");
    assert!(r.iter().any(|r| r.parameter == "pitch"), "{r:?}");
    // NaN (a singular information matrix) rests on the prior.
    sigma[3] = f64::NAN;
    let r = pr.resting_on_priors(&x, &sigma);
    assert!(r.iter().any(|r| r.parameter == "roll"), "{r:?}");
}

#[test]
fn analytic_jacobian_matches_finite_differences() {
    let pr = problem();
    let x = pr.x0.clone();
    let mut p = Problem {
        model: &pr,
        x: x.clone(),
    };
    let num = differentiate_numerically(&mut p).unwrap();
    let ana = Model::jacobian(&pr, &x);
    assert_eq!(ana.nrows(), 10);
    // The V returns: 8.5 cm from the apex edge in front of it; 3.5 cm behind face 1's plane, which its
    // ray, 46° off the face's normal, crosses 5.1 cm short of the return.
    let raw = pr.raw_residuals(&x);
    assert!((raw[2].1 - 0.0854).abs() < 1e-3, "{raw:?}");
    assert!((raw[3].1 - 0.0514).abs() < 1e-3, "{raw:?}");
    for r in 0..ana.nrows() {
        let scale = ana.row(r).abs().max();
        let err = (num.row(r) - ana.row(r)).abs().max();
        assert!(
            err <= 1e-6 * scale,
            "row {r}: err {err} scale {scale}\n{}\n{}",
            num.row(r),
            ana.row(r)
        );
    }
    // Every parameter block is touched by some row.
    for c in 0..ana.ncols() {
        assert!(ana.column(c).abs().max() > 0.0, "column {c} is empty");
    }
}

#[test]
fn sparse_normal_equations_match_the_dense_jacobian() {
    let pr = problem();
    let x = pr.x0.clone();
    let (h, g, c) = pr.normal_equations(&x);
    let j = Model::jacobian(&pr, &x);
    let r = Model::residuals(&pr, &x);
    let jtj = j.transpose() * &j;
    assert!((&h - &jtj).abs().max() <= 1e-9 * jtj.abs().max());
    assert!((&g - j.transpose() * &r).abs().max() <= 1e-9 * g.abs().max());
    assert!((c - 0.5 * r.norm_squared()).abs() <= 1e-12 * c);
}

#[test]
fn projection_without_distortion_is_the_pinhole() {
    let k = Intrinsics::from_array([900.0, 960.0, 359.5, 287.5, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let uv = k.project_with_jacobian(DVec3::new(0.5, -0.2, 5.0)).pixel;
    assert!((uv[0] - (359.5 + 90.0)).abs() < 1e-12 && (uv[1] - (287.5 - 38.4)).abs() < 1e-12);
    let intr = crate::pinhole::Intrinsics {
        fx: 900.0,
        fy: 960.0,
        cx: 359.5,
        cy: 287.5,
        distortion: [-0.2, 0.05, 0.001, -0.002, 0.01],
    };
    let mut kd = k.to_array();
    kd[4..].copy_from_slice(&intr.distortion);
    let o = DVec3::new(1.5, -1.0, 4.0);
    let uv = Intrinsics::from_array(kd).project_with_jacobian(o).pixel;
    let want = intr.project_optical(o).unwrap();
    assert!((uv[0] - want[0]).abs() < 1e-9 && (uv[1] - want[1]).abs() < 1e-9);
}

#[test]
fn a_distortion_stated_with_sigma_0_is_held_not_dropped() {
    // A lens calibrated beforehand: its distortion stated exactly, so not estimated, but still projected with.
    let mut pr = problem();
    let dist = [-0.2, 0.05, 0.001, -0.002, 0.01];
    if let Some(c) = pr.camera.as_mut() {
        c.distortion = false;
        c.model.distortion = dist;
        c.model.distortion_sigma = [0.0; 5];
    }
    let k = pr.intrinsics(&pr.x0.clone()).unwrap();
    assert_eq!(k.to_array()[4..], dist);
}

#[test]
fn cluster_scores_sum_each_clusters_rows_before_the_outer_product() {
    let pr = problem();
    let x = pr.x0.clone();
    let (j, r) = (pr.jacobian(&x), pr.residuals(&x));
    // The toy problem's entries, in order, and the cluster each belongs to: (placement, lidar) for lidar
    // evidence, (placement, camera) for corners, each ground return alone, priors apart.
    #[derive(Clone, Copy, PartialEq)]
    enum C {
        Of(usize),
        Alone,
        Prior,
    }
    let of_entry = [
        C::Of(0), // face, triangle, lidar 0
        C::Of(1), // face, V, lidar 0
        C::Of(1), // V point
        C::Of(1), // V point
        C::Of(0), // chord end on the triangle
        C::Alone, // ground
        C::Of(2), // corner (two rows)
        C::Prior, // cx prior
        C::Prior, // apex line
    ];
    assert_eq!(of_entry.len(), pr.entries.len());
    let n = pr.n;
    let mut prior = DMatrix::zeros(n, n);
    let mut sums = vec![(DVector::zeros(n), DMatrix::zeros(n, n)); 3];
    let mut singles = Vec::new();
    let mut row = 0;
    for (e, c) in pr.entries.iter().zip(of_entry) {
        for _ in 0..JointProblem::entry_rows(e) {
            let jr = j.row(row).transpose();
            match c {
                C::Of(k) => {
                    sums[k].0 += &jr * r[row];
                    sums[k].1 += &jr * jr.transpose();
                }
                C::Alone => singles.push((jr.clone(), r[row])),
                C::Prior => prior += &jr * jr.transpose(),
            }
            row += 1;
        }
    }
    let got = pr.cluster_scores(&x);
    assert_eq!((got.clusters.len(), got.singles.len()), (3, 1));
    let scale = j.amax() * j.amax().max(r.amax());
    let close = |a: &DMatrix<f64>, b: &DMatrix<f64>| (a - b).amax() < 1e-9 * scale;
    for ((g, h), (want_g, want_h)) in got.clusters.iter().zip(&sums) {
        assert!((g - want_g).amax() < 1e-9 * scale, "{g} against {want_g}");
        assert!(close(h, want_h));
    }
    let (grad, r1) = &got.singles[0];
    let mut j1 = DVector::zeros(n);
    for &(i, d) in grad {
        j1[i] += d;
    }
    assert!(
        (&j1 - &singles[0].0).amax() < 1e-9 * scale && (r1 - singles[0].1).abs() < 1e-9 * scale
    );
    assert!(close(&got.prior, &prior));
}

/// A linear least-squares toy: `m` rows in clusters of `size`, `p` unknowns, a fixed seed.
fn linear_toy(m: usize, p: usize, size: usize) -> (DMatrix<f64>, Vec<std::ops::Range<usize>>) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut j = DMatrix::from_fn(m, p, |_, _| rng.gen_range(-1.0..1.0));
    // Parameter 0 is carried by the first two clusters only (as lidar ↔ lidar is by the placements both see).
    for i in 2 * size..m {
        j[(i, 0)] = 0.0;
    }
    let clusters = (0..m / size).map(|c| c * size..(c + 1) * size).collect();
    (j, clusters)
}

/// The row-space definition: `g̃_c = J_cᵀ (I − J_c H⁻¹ J_cᵀ)^{-1/2} r_c`.
fn cr2_by_definition(
    j: &DMatrix<f64>,
    r: &DVector<f64>,
    clusters: &[std::ops::Range<usize>],
) -> DMatrix<f64> {
    let p = j.ncols();
    let hinv = (j.transpose() * j).try_inverse().expect("full rank");
    let mut meat = DMatrix::zeros(p, p);
    for c in clusters {
        let jc = j.rows(c.start, c.len()).clone_owned();
        let hat = &jc * &hinv * jc.transpose();
        let eig = (DMatrix::identity(c.len(), c.len()) - hat).symmetric_eigen();
        let root = &eig.eigenvectors
            * DMatrix::from_diagonal(&eig.eigenvalues.map(|v| 1.0 / v.sqrt()))
            * eig.eigenvectors.transpose();
        let g = jc.transpose() * root * r.rows(c.start, c.len());
        meat += &g * g.transpose();
    }
    meat
}

fn scores_of(
    j: &DMatrix<f64>,
    r: &DVector<f64>,
    clusters: &[std::ops::Range<usize>],
) -> ClusterScores {
    let p = j.ncols();
    ClusterScores {
        clusters: clusters
            .iter()
            .map(|c| {
                let jc = j.rows(c.start, c.len());
                (
                    jc.transpose() * r.rows(c.start, c.len()),
                    jc.transpose() * jc,
                )
            })
            .collect(),
        singles: Vec::new(),
        prior: DMatrix::zeros(p, p),
    }
}

#[test]
fn cr2_meat_is_the_leverage_corrected_sum_of_the_clusters_scores() {
    use rand::{Rng, SeedableRng};
    let (j, clusters) = linear_toy(48, 5, 6);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let r = DVector::from_fn(48, |_, _| rng.gen_range(-1.0..1.0));
    let chol = (j.transpose() * &j).cholesky().expect("full rank");
    let got = cr2_meat(&chol, &scores_of(&j, &r, &clusters)).expect("finite");
    let want = cr2_by_definition(&j, &r, &clusters);
    assert!(
        (&got - &want).amax() < 1e-10 * want.amax(),
        "{got} against {want}"
    );
    // A lone row's correction: `g_i / √(1 − h_ii)`.
    let mut lone = scores_of(&j, &r, &clusters[1..]);
    lone.singles = (0..6)
        .map(|i| ((0..5).map(|k| (k, j[(i, k)])).collect(), r[i]))
        .collect();
    let single_rows: Vec<_> = (0..6).map(|i| i..i + 1).collect();
    let want = cr2_by_definition(&j, &r, &[single_rows, clusters[1..].to_vec()].concat());
    let got = cr2_meat(&chol, &lone).expect("finite");
    assert!(
        (&got - &want).amax() < 1e-10 * want.amax(),
        "{got} against {want}"
    );
}

#[test]
fn cr2_meat_is_unbiased_where_the_plain_sandwich_is_low() {
    // Independent unit errors, the fit's residuals `r = (I − J H⁻¹ Jᵀ) e`: E[M] = H, so the variance of the
    // parameter two clusters alone carry comes out right on average; the uncorrected sum Σ (J_cᵀ r_c)(…)ᵀ is
    // short by the leverage those two clusters have on it.
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let (j, clusters) = linear_toy(48, 5, 6);
    let h = j.transpose() * &j;
    let chol = h.clone().cholesky().expect("full rank");
    let hinv = chol.inverse();
    let annihilator = DMatrix::identity(48, 48) - &j * &hinv * j.transpose();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let draws = 20000;
    let (mut cr2, mut plain) = (0.0, 0.0);
    for _ in 0..draws {
        let e = DVector::from_fn(48, |_, _| StandardNormal.sample(&mut rng));
        let r = &annihilator * e;
        let scores = scores_of(&j, &r, &clusters);
        let var = |m: &DMatrix<f64>| (&hinv * m * &hinv)[(0, 0)];
        cr2 += var(&cr2_meat(&chol, &scores).expect("finite"));
        let mut m = DMatrix::zeros(5, 5);
        for (g, _) in &scores.clusters {
            m += g * g.transpose();
        }
        plain += var(&m);
    }
    let truth = hinv[(0, 0)];
    let (cr2, plain) = (cr2 / draws as f64 / truth, plain / draws as f64 / truth);
    assert!((cr2 - 1.0).abs() < 0.05, "CR2 variance ratio {cr2}");
    assert!(plain < 0.85, "plain sandwich ratio {plain}");
}

#[test]
fn the_reported_covariance_is_the_sandwich_and_never_below_the_model() {
    // A well-conditioned information matrix H and a direction v the clusters' scores show more of.
    #[rustfmt::skip]
    let h = DMatrix::from_row_slice(4, 4, &[
        4.0, 1.0, 0.5, 0.0,
        1.0, 3.0, 0.2, 0.1,
        0.5, 0.2, 2.0, 0.3,
        0.0, 0.1, 0.3, 1.5,
    ]);
    let chol = h.clone().cholesky().expect("H is positive definite");
    let inv = chol.inverse();
    let close = |a: &DMatrix<f64>, b: &DMatrix<f64>| (a - b).amax() < 1e-10 * b.amax();
    // Independent errors of the model's size: M = H gives the model, s²·H⁻¹.
    assert!(close(&robust_covariance(&chol, &h, 1.0).unwrap(), &inv));
    assert!(close(
        &robust_covariance(&chol, &h, 2.5).unwrap(),
        &(&inv * 2.5)
    ));
    // Errors shared along v: M = H + 8 (Hv)(Hv)ᵀ gives H⁻¹ + 8 v vᵀ, the sandwich itself.
    let v = DVector::from_vec(vec![0.3, -0.2, 0.5, 0.1]);
    let hv = &h * &v;
    let meat = &h + &hv * hv.transpose() * 8.0;
    let want = &inv + &v * v.transpose() * 8.0;
    let got = robust_covariance(&chol, &meat, 1.0).unwrap();
    assert!(close(&got, &want), "{got} against {want}");
    assert!(got[(2, 2)] > 1.5 * inv[(2, 2)]);
    // Residuals smaller than the model's σ (noise-free data, σ floors) do not shrink it.
    assert!(close(
        &robust_covariance(&chol, &(&h * 0.25), 1.0).unwrap(),
        &inv
    ));
    // Mixed: more along v, less elsewhere — never below the model in any direction.
    let meat = &h * 0.25 + &hv * hv.transpose() * 8.0;
    let diff = robust_covariance(&chol, &meat, 1.0).unwrap() - &inv;
    assert!(diff.clone().symmetric_eigen().eigenvalues.min() > -1e-12);
    assert!(diff[(2, 2)] > 0.5 * inv[(2, 2)]);
}

#[test]
fn a_gauge_free_sigma_above_the_precision_goal_is_imprecise_and_above_the_threshold_unobservable() {
    use crate::solve::{RelativePose, SensorCalibration, SensorUncertainty};
    let relative = vec![RelativePose {
        parent: "lidar_left".into(),
        child: "camera".into(),
        translation_m: [0.0; 3],
        rotation_deg: [0.0; 3],
        // x within the goal, y above it, z above the unobservable threshold (that warning's, not this one's).
        translation_sigma_m: [0.002, 0.004, 0.03],
        // roll within, pitch above the goal, yaw exactly at it (not above).
        rotation_sigma_deg: [0.01, 0.035, PRECISION_GOAL.rotation_deg],
    }];
    let sensor = |name: &str, height_sigma: f64| SensorCalibration {
        name: name.into(),
        kind: crate::rig::SensorKind::Lidar,
        translation_m: [0.0; 3],
        rotation_deg: [0.0; 3],
        focal_mm: None,
        fx_px: None,
        fy_px: None,
        principal_point_px: None,
        distortion: None,
        uncertainty: Some(SensorUncertainty {
            translation_m: [0.01, 0.01, height_sigma],
            ..Default::default()
        }),
        calibrated: true,
        not_calibrated: Vec::new(),
        from_nominal: Vec::new(),
    };
    let sensors = vec![sensor("lidar_left", 0.0031), sensor("lidar_right", 0.0005)];
    let named: Vec<(String, String, f64)> = imprecise(&relative, &sensors, PRECISION_GOAL)
        .into_iter()
        .map(|w| match w {
            Warning::Imprecise {
                sensor,
                parameter,
                sigma,
                goal,
                ..
            } => {
                assert!(sigma > goal);
                (sensor, parameter, sigma)
            }
            other => panic!("not an imprecise warning: {other:?}"),
        })
        .collect();
    assert_eq!(
        named,
        vec![
            (
                "lidar_left → camera".to_string(),
                "relative y".to_string(),
                0.004
            ),
            (
                "lidar_left → camera".to_string(),
                "relative pitch".to_string(),
                0.035
            ),
            ("lidar_left".to_string(), "height".to_string(), 0.0031),
        ]
    );
    // The same relative pose passes through `relative_unobservable` for z alone.
    let weak = relative_unobservable(&relative);
    assert_eq!(weak.len(), 1);
}
