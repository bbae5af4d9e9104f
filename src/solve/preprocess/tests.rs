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
