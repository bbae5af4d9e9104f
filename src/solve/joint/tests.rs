use super::covariance::robust_covariance;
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
    let (mut meat, mut prior) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
    let mut sums = vec![DVector::zeros(n); 3];
    let mut row = 0;
    for (e, c) in pr.entries.iter().zip(of_entry) {
        for _ in 0..JointProblem::entry_rows(e) {
            let jr = j.row(row).transpose();
            match c {
                C::Of(k) => sums[k] += &jr * r[row],
                C::Alone => meat += &jr * jr.transpose() * (r[row] * r[row]),
                C::Prior => prior += &jr * jr.transpose(),
            }
            row += 1;
        }
    }
    for g in &sums {
        meat += g * g.transpose();
    }
    let (m, p, clusters) = pr.cluster_scores(&x);
    assert_eq!(clusters, 4);
    let scale = meat.amax().max(prior.amax());
    assert!((&m - &meat).amax() < 1e-9 * scale, "{m} against {meat}");
    assert!((&p - &prior).amax() < 1e-9 * scale);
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
