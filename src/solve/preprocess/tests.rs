use super::*;

fn point(sheet: &LidarDatasheet, beam: i64, range_m: f64) -> ScanPoint {
    let azimuth_deg = sheet.azimuth_min_deg + beam as f64 * sheet.azimuth_step_deg;
    ScanPoint {
        xyz: [range_m, 0.0, 0.0],
        intensity: 0.2,
        layer: 0,
        echo: 0,
        azimuth_deg,
        elevation_deg: 0.0,
        range_m,
    }
}

fn runs(sheet: &LidarDatasheet, beams: &[(i64, f64)]) -> Vec<usize> {
    let pts: Vec<ScanPoint> = beams.iter().map(|&(b, r)| point(sheet, b, r)).collect();
    let mut lens: Vec<usize> = segments(sheet, &pts).iter().map(Vec::len).collect();
    lens.sort_unstable();
    lens
}

#[test]
fn a_run_at_the_field_edge_or_behind_a_nearer_echo_is_cut() {
    let sheet = crate::rig::tests::lidar();
    let last = sheet.beams_per_layer() as i64 - 1;
    let scan = |beams: &[(i64, f64)]| LidarScan {
        points: beams.iter().map(|&(b, r)| point(&sheet, b, r)).collect(),
        range_sigma_m: None,
    };
    let run: Vec<(i64, f64)> = (10..20).map(|b| (b, 7.0)).collect();
    // Ended by the target: nothing, or something farther, just outside either end.
    let mut behind = run.clone();
    behind.extend([(9, 20.0), (20, 9.0)]);
    assert!(!chord_is_cut(&sheet, &scan(&run), 0, (10, 7.0), (19, 7.0)));
    assert!(!chord_is_cut(
        &sheet,
        &scan(&behind),
        0,
        (10, 7.0),
        (19, 7.0)
    ));
    // A nearer echo just outside the high end, or the low end: something stands in front.
    let mut front = run.clone();
    front.push((20, 6.0));
    assert!(chord_is_cut(&sheet, &scan(&front), 0, (10, 7.0), (19, 7.0)));
    let mut front_low = run.clone();
    front_low.push((9, 5.0));
    assert!(chord_is_cut(
        &sheet,
        &scan(&front_low),
        0,
        (10, 7.0),
        (19, 7.0)
    ));
    // The same echo on another layer does not count.
    assert!(!chord_is_cut(
        &sheet,
        &scan(&front),
        1,
        (10, 7.0),
        (19, 7.0)
    ));
    // The run reaches the first or the last beam of the field.
    assert!(chord_is_cut(&sheet, &scan(&run), 0, (0, 7.0), (19, 7.0)));
    assert!(chord_is_cut(&sheet, &scan(&run), 0, (10, 7.0), (last, 7.0)));
}

#[test]
fn one_dropped_return_does_not_split_a_run_but_two_or_a_range_jump_do() {
    let sheet = crate::rig::tests::lidar();
    let line = |skip: &[i64]| -> Vec<(i64, f64)> {
        (10..20)
            .filter(|b| !skip.contains(b))
            .map(|b| (b, 7.0 + 0.1 * b as f64))
            .collect()
    };
    assert_eq!(runs(&sheet, &line(&[])), vec![10]);
    assert_eq!(runs(&sheet, &line(&[14])), vec![9]);
    assert_eq!(runs(&sheet, &line(&[14, 15])), vec![4, 4]);
    let mut jump = line(&[]);
    for p in jump.iter_mut().skip(6) {
        p.1 += 1.0;
    }
    assert_eq!(runs(&sheet, &jump), vec![4, 6]);
}

/// Filled fraction of a beam at `beam_az` sampled on an `n × m` grid of rays (a finer beam than the
/// continuous sheet assumes nothing about), edge slope `slope`, target below `edge` (high end).
fn sampled_coverage(fp: &Footprint, beam_az: f64, edge: f64, n: usize, m: usize) -> f64 {
    let mut hit = 0;
    for i in 0..n {
        for j in 0..m {
            let a = ((i as f64 + 0.5) / n as f64 - 0.5) * fp.horizontal_deg;
            let b = ((j as f64 + 0.5) / m as f64 - 0.5) * fp.vertical_deg;
            if beam_az + a < edge + fp.edge_slope * b {
                hit += 1;
            }
        }
    }
    f64::from(hit) / (n * m) as f64
}

fn edge_error(fp: &Footprint, edge: f64, side: EdgeSide) -> f64 {
    let step = 0.25;
    let az = |b: i64| b as f64 * step;
    // Beams 0..=20 would cover the target; keep those with any energy.
    let mut coverage = BTreeMap::new();
    for b in -10..=30 {
        let f = match side {
            EdgeSide::High => sampled_coverage(fp, az(b), edge, 9, 41),
            EdgeSide::Low => sampled_coverage(fp, -az(b), -edge, 9, 41),
        };
        if f > 0.0 {
            coverage.insert(b, snap_fraction(f));
        }
    }
    let first = *coverage.keys().next().unwrap();
    let last = *coverage.keys().last().unwrap();
    edge_from_coverage(&coverage, first, last, side, fp, step, az).azimuth_deg - edge
}

#[test]
fn chord_ends_from_echo_energy_are_sub_step_for_wide_and_narrow_footprints() {
    // A tall beam across a slanted edge (transition wider than the step) and the LUX's narrow one across
    // a steep edge (transition narrower than the step: the edge is pinned only when a beam is partial).
    let wide = Footprint {
        horizontal_deg: 0.08,
        vertical_deg: 0.8,
        edge_slope: 0.5,
    };
    let narrow = Footprint {
        edge_slope: 0.12,
        ..wide
    };
    for k in 0..40 {
        let edge = 3.0 + 0.25 * f64::from(k) / 40.0;
        let high = edge_error(&wide, edge, EdgeSide::High);
        assert!(high.abs() < 0.01, "wide, high edge at {edge}: error {high}");
        // The low end mirrors the beams: `edge_error` flips azimuths, so the edge sits at -edge.
        let low = edge_error(&wide, -edge + 5.0, EdgeSide::Low);
        assert!(low.abs() < 0.01, "wide, low edge at {edge}: error {low}");
        let n = edge_error(&narrow, edge, EdgeSide::High);
        // Partial beam: within 0.01°; no partial beam: the middle of the gap, within half of it (widened
        // by the footprint tails that snap to filled or empty, ≈ 0.02°).
        let gap = 0.25 - narrow.transition_deg();
        assert!(
            n.abs() < 0.01 || n.abs() <= 0.5 * gap + 0.02,
            "narrow at {edge}: {n}"
        );
    }
    // The middle of the gap exactly, when no beam is partial: beams at 3.0 (full) and 3.25 (empty).
    let fp = Footprint {
        horizontal_deg: 0.05,
        vertical_deg: 0.0,
        edge_slope: 0.0,
    };
    let e = edge_error(&fp, 3.1, EdgeSide::High);
    assert!((e - 0.025).abs() < 1e-6, "{e}");
}

/// One noise-free scan of a triangle standing at `range_m` on bearing `bearing_deg`, its base `sight_deg` off
/// the line of sight, from a level lidar 0.5 m above the ground. Each beam's filled fraction is sampled on a
/// fine grid over its footprint (not the solver's footprint sheet) and its intensity is the Lambertian
/// `ρ·|cos θ|·filled`. Returns the scan and the triangle (base midpoint, base direction) in the lidar frame.
fn triangle_scan(
    sheet: &LidarDatasheet,
    dims: &TriangleTarget,
    range_m: f64,
    bearing_deg: f64,
    sight_deg: f64,
) -> (LidarScan, DVec3, DVec3) {
    let height = 0.5;
    let b = bearing_deg.to_radians();
    let mid = DVec3::new(range_m * b.cos(), range_m * b.sin(), -height);
    let a = b + sight_deg.to_radians();
    let along = DVec3::new(a.cos(), a.sin(), 0.0);
    let normal = along.cross(DVec3::Z);
    let rho = 0.85;
    // Where the ray `dir` from the lidar meets the triangle: its range, or `None`.
    let hit = |dir: DVec3| {
        let t = normal.dot(mid) / normal.dot(dir);
        let q = dir * t - mid;
        let x = q.dot(along);
        (t > 0.0 && q.z >= 0.0 && x.abs() <= 0.5 * dims.base_m * (1.0 - q.z / dims.height_m))
            .then_some(t)
    };
    let (nh, nv) = (16, 64);
    let mut points = Vec::new();
    for (layer, &el) in sheet.layers_elevation_deg.iter().enumerate() {
        for k in 0..sheet.beams_per_layer() as i64 {
            let az = sheet.beam_azimuth_deg(k);
            let (mut filled, mut range) = (0usize, 0.0);
            for i in 0..nh {
                for j in 0..nv {
                    let da = ((i as f64 + 0.5) / nh as f64 - 0.5) * sheet.horizontal_divergence_deg;
                    let de = ((j as f64 + 0.5) / nv as f64 - 0.5) * sheet.vertical_divergence_deg;
                    let dir = beam_direction((az + da).to_radians(), (el + de).to_radians());
                    if let Some(t) = hit(dir) {
                        filled += 1;
                        range += t;
                    }
                }
            }
            if filled == 0 {
                continue;
            }
            let dir = beam_direction(az.to_radians(), el.to_radians());
            let range_m = range / filled as f64;
            points.push(ScanPoint {
                xyz: (dir * range_m).to_array(),
                intensity: rho * normal.dot(dir).abs() * filled as f64 / (nh * nv) as f64,
                layer: layer as u32,
                echo: 0,
                azimuth_deg: az,
                elevation_deg: el,
                range_m,
            });
        }
    }
    let scan = LidarScan {
        points,
        range_sigma_m: Some(0.002),
    };
    (scan, mid, along)
}

#[test]
fn chord_ends_of_a_near_oblique_triangle_are_unbiased() {
    // Near and oblique, a filled beam's intensity ρ·cos θ curves along the chord. Extrapolating a line in
    // azimuth to the ends read the edge beams as less filled than they were and put both ends inwards:
    // −0.19 mm on average here, −0.18 mm on the generated rigs' steep placements, and their lidars came out
    // 0.5–1.2 mm high (4σ).
    let sheet = crate::rig::tests::lidar();
    let dims = crate::rig::tests::targets().triangle;
    let vehicle_from_lidar = RigidTransform::from_rpy(DVec3::new(0.0, 0.0, 0.5), 0.0, 0.0, 0.0);
    let mut errors = Vec::new();
    for (range_m, bearing_deg, sight_deg) in
        [(3.5, -30.0, 60.0), (3.5, 15.0, -60.0), (4.5, 5.0, 60.0)]
    {
        let (scan, mid, along) = triangle_scan(&sheet, &dims, range_m, bearing_deg, sight_deg);
        let approx = vehicle_from_lidar.transform_point(mid);
        let obs = find_triangle(
            &scan,
            &sheet,
            &vehicle_from_lidar,
            [approx.x, approx.y],
            &dims,
            GROUND_CLEARANCE_NOMINAL_M,
            1,
        )
        .unwrap_or_else(|e| panic!("{range_m} m, {bearing_deg}°: {e:?}"));
        assert_eq!(obs.chords.len(), 4);
        for ch in &obs.chords {
            for e in [ch.edge_a, ch.edge_b] {
                let q = DVec3::from_array(e) - mid;
                // Outwards positive, along the base, at the chord end's height.
                let x = q.dot(along).abs() - 0.5 * dims.base_m * (1.0 - q.z / dims.height_m);
                errors.push(x);
            }
        }
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let worst = errors.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(
        mean.abs() < 3e-5,
        "mean outward error of the chord ends {:.3} mm",
        mean * 1e3
    );
    // One end of a chord may sit 0.3 mm off where no beam is partly filled there (the gap between two beams).
    assert!(
        worst < 5e-4,
        "worst chord end {:.3} mm off its edge",
        worst * 1e3
    );
}

/// The footprint correction against the echo it undoes, summed ray by ray with exact trigonometry: a uniform
/// fan of sub-rays over the divergence, each meeting flat ground `h` below at `h/sin a` with power
/// `sin a / R²`, the echo their power-weighted range.
#[test]
fn ground_footprint_factor_restores_the_centre_rays_range() {
    let h = 0.5;
    for (div_deg, dep_deg) in [(0.2, 2.0), (0.2, 4.0), (0.1, 1.5), (0.8, 8.0)] {
        let (div, dep) = (f64::to_radians(div_deg), f64::to_radians(dep_deg));
        let n = 20_000;
        let (mut wr, mut w) = (0.0, 0.0);
        for i in 0..n {
            let a = dep + ((f64::from(i) + 0.5) / f64::from(n) - 0.5) * div;
            let r = h / a.sin();
            let power = a.sin() / (r * r);
            wr += power * r;
            w += power;
        }
        let echo = wr / w;
        let centre = h / dep.sin();
        let factor = ground_footprint_range_factor(div, dep);
        // Small angles: to 3 % of the 0.17 % bias at 8°, to 0.1 % of it at 2°.
        assert!(
            (echo * factor / centre - 1.0).abs() < 5e-5,
            "δ {div_deg}° at {dep_deg}°: echo {echo}, ×{factor} against {centre}"
        );
        // And the bias it removes is not negligible at the 10-divergence limit.
        if dep_deg / div_deg == 10.0 {
            assert!((centre - echo) / centre > 1e-3, "{}", centre - echo);
        }
    }
}
