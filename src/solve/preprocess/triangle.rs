//! Target 1 (eq. 9's inputs): per layer the regression points p_a, p_b and the sub-step chord ends.
//!
//! [`find_triangle`]'s steps: the returns near the logged position above the ground ([`target_returns`]), the
//! target's plane shared by every layer ([`plane_layers`]), per layer the run of beams on the target and its
//! line ([`layer_run`]), and the run's chord with its ends from the edge beams' echo energy ([`run_chord`]).

use super::*;
use crate::solve::lines::Line3;

/// Target 1 (eq. 9's inputs) from one scan. `vehicle_from_lidar` is the nominal pose.
pub fn find_triangle(
    scan: &LidarScan,
    sheet: &LidarDatasheet,
    vehicle_from_lidar: &RigidTransform,
    approx_xy: [f64; 2],
    dims: &TriangleTarget,
    ground_clearance_m: f64,
    seed: u64,
) -> Result<TriangleObservation, NotFound> {
    let pts = target_returns(
        scan,
        sheet,
        vehicle_from_lidar,
        approx_xy,
        dims,
        ground_clearance_m,
    )?;
    let band = inlier_band(scan, sheet);
    let cfg = Ransac {
        iterations: RANSAC_ITERATIONS,
        inlier_distance: band,
        min_inliers: MIN_POINTS_PER_LAYER,
        seed,
    };
    let mut chords = Vec::new();
    for (layer, lp) in plane_layers(&pts, band, cfg)? {
        let cfg = Ransac {
            seed: seed ^ u64::from(layer),
            ..cfg
        };
        let Some(run) = layer_run(scan, sheet, vehicle_from_lidar, approx_xy, layer, &lp, cfg)
        else {
            continue;
        };
        if let Some(chord) = run_chord(sheet, dims, layer, &run) {
            chords.push(chord);
        }
    }
    // A chord longer than the base is not this target (a ground arc, a wall).
    chords.retain(|c| {
        DVec3::from_array(c.edge_a).distance(DVec3::from_array(c.edge_b))
            <= CHORD_MAX_FACTOR * dims.base_m
    });
    if chords.len() < MIN_CHORDS {
        return Err(NotFound::TooFewScanLines {
            found: chords.len(),
        });
    }
    // The chords' middle is above the base midpoint (an isosceles triangle), the logged reference point.
    let middle = chords
        .iter()
        .map(|c| {
            vehicle_from_lidar
                .transform_point(0.5 * (DVec3::from_array(c.edge_a) + DVec3::from_array(c.edge_b)))
                .truncate()
        })
        .sum::<DVec2>()
        / chords.len() as f64;
    check_association(vehicle_from_lidar, middle, approx_xy)?;
    Ok(TriangleObservation { chords })
}

/// The returns within the search disc around the logged position, without the whole runs that lie on the
/// ground (a cut-off run would move the chord's ends).
fn target_returns(
    scan: &LidarScan,
    sheet: &LidarDatasheet,
    vehicle_from_lidar: &RigidTransform,
    approx_xy: [f64; 2],
    dims: &TriangleTarget,
    ground_clearance_m: f64,
) -> Result<Vec<ScanPoint>, NotFound> {
    let radius = 0.5 * dims.base_m + SEARCH_MARGIN_M;
    let all = near(
        scan,
        vehicle_from_lidar,
        approx_xy,
        radius,
        f64::NEG_INFINITY,
        dims.height_m + SEARCH_MARGIN_M,
    );
    if all.is_empty() {
        return Err(NotFound::NoReturnsNearLoggedPosition);
    }
    let height = |p: &ScanPoint| vehicle_from_lidar.transform_point(to_vec(p)).z;
    let mut by_layer: BTreeMap<u32, Vec<ScanPoint>> = BTreeMap::new();
    for p in all {
        by_layer.entry(p.layer).or_default().push(p);
    }
    let mut pts = Vec::new();
    for lp in by_layer.values() {
        for seg in segments(sheet, lp) {
            if median(seg.iter().map(height).collect()) > ground_clearance_m {
                pts.extend(seg);
            }
        }
    }
    Ok(pts)
}

/// The target's plane: a line in x–y shared by every layer (the ground is hit by one layer at a time); its
/// inliers by layer.
fn plane_layers(
    pts: &[ScanPoint],
    band: f64,
    cfg: Ransac,
) -> Result<BTreeMap<u32, Vec<ScanPoint>>, NotFound> {
    let xy: Vec<DVec2> = pts.iter().map(|p| to_vec(p).truncate()).collect();
    let groups: Vec<u32> = pts.iter().map(|p| p.layer).collect();
    // The plane leans by the unknown tilt in the lidar frame: layers 8 cm apart shift by a few millimetres.
    let plane_cfg = Ransac {
        inlier_distance: band.max(PLANE_BAND_M),
        ..cfg
    };
    let Some((_, plane_inliers)) = ransac_line2(&xy, Some(&groups), &plane_cfg) else {
        return Err(NotFound::TooFewScanLines { found: 0 });
    };
    let mut by_layer: BTreeMap<u32, Vec<ScanPoint>> = BTreeMap::new();
    for &k in &plane_inliers {
        by_layer.entry(pts[k].layer).or_default().push(pts[k]);
    }
    Ok(by_layer)
}

/// One layer's run of adjacent beams on the target and its fitted line.
struct LayerRun {
    /// The run (every return of it).
    seg: Vec<ScanPoint>,
    /// The line's inliers.
    inl: Vec<ScanPoint>,
    line: Line3,
    /// Mean elevation of the inliers, radians.
    elevation: f64,
    /// The inliers at the lowest and highest azimuth, and their beams.
    first: ScanPoint,
    last: ScanPoint,
    first_beam: i64,
    last_beam: i64,
    beams: usize,
}

/// The run of `layer` nearest the logged position and its line, `None` where there is none or it is cut
/// ([`chord_is_cut`]).
fn layer_run(
    scan: &LidarScan,
    sheet: &LidarDatasheet,
    vehicle_from_lidar: &RigidTransform,
    approx_xy: [f64; 2],
    layer: u32,
    lp: &[ScanPoint],
    cfg: Ransac,
) -> Option<LayerRun> {
    // One run of adjacent beams: the target's chord.
    let seg = nearest_segment(segments(sheet, lp), vehicle_from_lidar, approx_xy)?;
    let xy: Vec<DVec2> = seg.iter().map(|p| to_vec(p).truncate()).collect();
    let (_, inliers) = ransac_line2(&xy, None, &cfg)?;
    let inl: Vec<ScanPoint> = inliers.iter().map(|&k| seg[k]).collect();
    let line = fit_line3(&inl.iter().map(to_vec).collect::<Vec<_>>())?;
    let elevation =
        (inl.iter().map(|p| p.elevation_deg).sum::<f64>() / inl.len() as f64).to_radians();
    let (Some(first), Some(last)) = (
        inl.iter()
            .min_by(|a, b| a.azimuth_deg.total_cmp(&b.azimuth_deg)),
        inl.iter()
            .max_by(|a, b| a.azimuth_deg.total_cmp(&b.azimuth_deg)),
    ) else {
        return None;
    };
    let beams =
        (beam_index(sheet, last.azimuth_deg) - beam_index(sheet, first.azimuth_deg) + 1) as usize;
    let first_beam = beam_index(sheet, first.azimuth_deg);
    let last_beam = beam_index(sheet, last.azimuth_deg);
    // A run that stops at the edge of the scan field or behind a nearer object is cut, not ended by the
    // triangle: its width is not the chord's (a cut end read as an edge tilts a lidar by about 0.5°).
    if chord_is_cut(
        sheet,
        scan,
        layer,
        (first_beam, first.range_m),
        (last_beam, last.range_m),
    ) {
        return None;
    }
    Some(LayerRun {
        first: *first,
        last: *last,
        seg,
        inl,
        line,
        elevation,
        first_beam,
        last_beam,
        beams,
    })
}

/// The chord of a run: its regression points and its ends from the edge beams' echo energy
/// ([`edge_from_coverage`]), each end with its σ along the chord.
fn run_chord(
    sheet: &LidarDatasheet,
    dims: &TriangleTarget,
    layer: u32,
    run: &LayerRun,
) -> Option<Chord> {
    let LayerRun {
        seg,
        inl,
        line,
        elevation,
        first,
        last,
        first_beam,
        last_beam,
        beams,
    } = run;
    let (elevation, first_beam, last_beam, beams) = (*elevation, *first_beam, *last_beam, *beams);
    // A filled beam's intensity is ρ·cos θ (θ between the beam and the target's normal), which curves along
    // an oblique chord: a line in azimuth through the beams clear of the ends, extrapolated to them, reads
    // every edge beam as less filled than it is (at 3.5 m and 60° to the line of sight the ends moved
    // inwards by ≈ 0.002°, the lidars' heights up by ≈ 1 mm). So divide out cos θ, with the normal horizontal
    // and across the chord's line (the lidar's tilt scales it by a constant), fit the rest (ρ, and any trend a
    // real target has) as a line in azimuth, and measure each beam's filled fraction against that.
    let normal = line.direction.cross(DVec3::Z).normalize_or_zero();
    let incidence = |az_deg: f64| {
        normal
            .dot(beam_direction(az_deg.to_radians(), elevation))
            .abs()
            .max(MIN_SIN_SIGHT)
    };
    let clear = EDGE_CLEARANCE_BEAMS;
    let filled: Vec<(f64, f64)> = inl
        .iter()
        .filter(|p| {
            let b = beam_index(sheet, p.azimuth_deg);
            p.intensity > 0.0 && b >= first_beam + clear && b <= last_beam - clear
        })
        .map(|p| (p.azimuth_deg, p.intensity / incidence(p.azimuth_deg)))
        .collect();
    let reference = filled_intensity(&filled);
    let coverage: BTreeMap<i64, f64> = seg
        .iter()
        .filter_map(|p| {
            let full = reference?.at(p.azimuth_deg) * incidence(p.azimuth_deg);
            (full > 0.0).then(|| {
                (
                    beam_index(sheet, p.azimuth_deg),
                    snap_fraction(p.intensity / full),
                )
            })
        })
        .collect();
    // The edge's slope across the beam footprint: at height z the chord is w_c·(1 − z/h_c) wide, so each
    // edge moves w_c/(2h_c) sideways per unit of height, foreshortened by the line of sight.
    let sin_sight = |az_deg: f64| {
        let ray = beam_direction(az_deg.to_radians(), elevation);
        line.direction.normalize().cross(ray).length()
    };
    let slope = 0.5 * dims.base_m / dims.height_m;
    let footprint = |az_deg: f64| Footprint {
        horizontal_deg: sheet.horizontal_divergence_deg,
        vertical_deg: sheet.vertical_divergence_deg,
        edge_slope: slope * sin_sight(az_deg),
    };
    // Without a filled beam's intensity to measure against, or where no beam near an end is partly filled
    // (pencil beams: the data contradict the datasheet's footprint), only the gap between two beams is
    // known.
    let reach =
        (footprint(first.azimuth_deg).transition_deg() / sheet.azimuth_step_deg).ceil() as i64 + 1;
    let partly_filled = |end: i64| {
        (end - reach..=end + reach).any(|b| coverage.get(&b).is_some_and(|&f| f > 0.0 && f < 1.0))
    };
    let idealised = reference.is_none();
    let azimuth_of = |b: i64| sheet.azimuth_min_deg + b as f64 * sheet.azimuth_step_deg;
    let step = sheet.azimuth_step_deg;
    let halfway = |az_deg: f64| EdgeEstimate {
        azimuth_deg: az_deg,
        sigma_deg: step / 12f64.sqrt(),
    };
    // Edge at the low-azimuth end: target on the high side of the edge.
    let low_edge = if idealised || !partly_filled(first_beam) {
        halfway(first.azimuth_deg - 0.5 * step)
    } else {
        edge_from_coverage(
            &coverage,
            first_beam,
            last_beam,
            EdgeSide::Low,
            &footprint(first.azimuth_deg),
            step,
            azimuth_of,
        )
    };
    let high_edge = if idealised || !partly_filled(last_beam) {
        halfway(last.azimuth_deg + 0.5 * step)
    } else {
        edge_from_coverage(
            &coverage,
            first_beam,
            last_beam,
            EdgeSide::High,
            &footprint(last.azimuth_deg),
            step,
            azimuth_of,
        )
    };
    // 1σ along the chord: the azimuth's, at the edge's range, stretched by the oblique line of sight.
    let along_sigma = |e: &EdgeEstimate, point: DVec3| {
        e.sigma_deg.to_radians() * point.length() / sin_sight(e.azimuth_deg).max(MIN_SIN_SIGHT)
    };
    let at = |az_deg: f64| {
        closest_on_line_to_ray(
            line,
            DVec3::ZERO,
            beam_direction(az_deg.to_radians(), elevation),
        )
    };
    // A chord end on its ray (exact direction: the edge azimuth, the layer's elevation), at the range
    // where the ray passes the scan line's fit.
    let on_ray = |az_deg: f64| {
        let dir = beam_direction(az_deg.to_radians(), elevation);
        at(az_deg).map(|p| dir * p.dot(dir))
    };
    let (Some(r_first), Some(r_last), Some(e_low), Some(e_high)) = (
        at(first.azimuth_deg),
        at(last.azimuth_deg),
        on_ray(low_edge.azimuth_deg),
        on_ray(high_edge.azimuth_deg),
    ) else {
        return None;
    };
    let (s_low, s_high) = (
        along_sigma(&low_edge, e_low),
        along_sigma(&high_edge, e_high),
    );
    let (p_a, p_b, edge_a, edge_b, sigma_a, sigma_b) = if r_first.length() <= r_last.length() {
        (r_first, r_last, e_low, e_high, s_low, s_high)
    } else {
        (r_last, r_first, e_high, e_low, s_high, s_low)
    };
    Some(Chord {
        layer,
        p_a: p_a.to_array(),
        p_b: p_b.to_array(),
        edge_a: edge_a.to_array(),
        edge_b: edge_b.to_array(),
        edge_sigma_m: [sigma_a, sigma_b],
        interior: inl.iter().map(|p| p.xyz).collect(),
        beams,
    })
}
