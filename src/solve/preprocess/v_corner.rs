//! Target 2: both face lines in the levelled frame, their intersection p_c* (eq. 16's input) and the V
//! template fit.

use super::*;

/// How target 2's apex is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VFit {
    /// The two face lines' intersection (the paper's eq. 16 input).
    TwoLines,
    /// The rigid template of known opening and face width, started from the two lines (see `v_template`).
    Template,
}

/// Target 2 from one scan: both faces' lines in the levelled frame `levelled_from_lidar` (eq. 8 with the
/// step-1 roll and pitch) and their intersection, the apex p_c* of eq. 16; with [`VFit::Template`] the apex
/// of the V template fitted to every layer's returns, started from there.
#[allow(clippy::too_many_arguments)]
pub fn find_v(
    scan: &LidarScan,
    sheet: &LidarDatasheet,
    vehicle_from_lidar: &RigidTransform,
    levelled_from_lidar: &DMat3,
    approx_xy: [f64; 2],
    dims: &VCornerTarget,
    seed: u64,
    fit: VFit,
) -> Result<VObservation, NotFound> {
    let radius = dims.face_width_m + SEARCH_MARGIN_M;
    // Heights from the levelled frame (step 1 done): ground returns beyond ~10 m would otherwise pass as faces.
    let levelled_pose = levelled_vehicle_pose(vehicle_from_lidar, levelled_from_lidar);
    let pts = near(
        scan,
        &levelled_pose,
        approx_xy,
        radius,
        f64::NEG_INFINITY,
        dims.height_m + SEARCH_MARGIN_M,
    );
    if pts.is_empty() {
        return Err(NotFound::NoReturnsNearLoggedPosition);
    }
    // Keep the segments of each scan line that are long enough to be a face.
    let mut by_layer: BTreeMap<u32, Vec<ScanPoint>> = BTreeMap::new();
    for p in pts {
        by_layer.entry(p.layer).or_default().push(p);
    }
    let mut xy = Vec::new();
    let mut groups = Vec::new();
    let mut layers = 0;
    let height = |p: &ScanPoint| levelled_pose.transform_point(to_vec(p)).z;
    for (layer, lp) in &by_layer {
        // Whole runs on the ground go; of the rest, the run nearest the logged apex.
        let above: Vec<Vec<ScanPoint>> = segments(sheet, lp)
            .into_iter()
            .filter(|s| median(s.iter().map(height).collect()) > GROUND_CLEARANCE_LEVELLED_M)
            .collect();
        if let Some(seg) = nearest_segment(above, &levelled_pose, approx_xy) {
            layers += 1;
            xy.extend(
                seg.iter()
                    .map(|p| (*levelled_from_lidar * to_vec(p)).truncate()),
            );
            groups.extend(seg.iter().map(|_| *layer));
        }
    }
    if layers == 0 {
        return Err(NotFound::TooFewScanLines { found: 0 });
    }
    let band = inlier_band(scan, sheet);
    let cfg = Ransac {
        iterations: RANSAC_ITERATIONS,
        inlier_distance: band,
        min_inliers: MIN_POINTS_PER_LAYER,
        seed,
    };
    let grouped = (layers > 1).then_some(groups.as_slice());
    let (first, inl1) = ransac_line2(&xy, grouped, &cfg).ok_or(NotFound::NoTwoFaces)?;
    let rest_idx: Vec<usize> = (0..xy.len()).filter(|k| !inl1.contains(k)).collect();
    let rest: Vec<DVec2> = rest_idx.iter().map(|&k| xy[k]).collect();
    let rest_groups: Vec<u32> = rest_idx.iter().map(|&k| groups[k]).collect();
    let grouped = (layers > 1).then_some(rest_groups.as_slice());
    let second_cfg = Ransac {
        seed: seed.wrapping_add(1),
        ..cfg
    };
    let (second, _) = ransac_line2(&rest, grouped, &second_cfg).ok_or(NotFound::NoTwoFaces)?;
    // Reassign every return to its nearer face, leave out the apex zone (near both lines) and strays, refit.
    let (mut first, mut second) = (first, second);
    for _ in 0..REASSIGN_ROUNDS {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for p in &xy {
            let (d1, d2) = (first.distance(*p).abs(), second.distance(*p).abs());
            if d1.min(d2) > band || d1.max(d2) <= band {
                continue;
            }
            if d1 < d2 {
                a.push(*p);
            } else {
                b.push(*p);
            }
        }
        first = fit_line2(&a).ok_or(NotFound::NoTwoFaces)?;
        second = fit_line2(&b).ok_or(NotFound::NoTwoFaces)?;
    }
    let angle_deg = first
        .direction
        .dot(second.direction)
        .abs()
        .clamp(0.0, 1.0)
        .acos()
        .to_degrees();
    // Lines are undirected: the angle between faces is the angle or its supplement; both equal at 90°.
    let opening_err = (angle_deg - dims.opening_deg)
        .abs()
        .min((180.0 - angle_deg - dims.opening_deg).abs());
    if opening_err > V_OPENING_TOLERANCE_DEG {
        return Err(NotFound::FacesNotAtOpening { angle_deg });
    }
    let apex = intersect(&first, &second).ok_or(NotFound::NoTwoFaces)?;
    let template = match fit {
        VFit::TwoLines => None,
        VFit::Template => {
            let heading = heading_from_lines(&first, &second, apex).ok_or(NotFound::NoTwoFaces)?;
            Some(
                fit_v_template(&xy, dims, apex, heading, band, scan.range_sigma(sheet))
                    .ok_or(NotFound::NoTwoFaces)?,
            )
        }
    };
    let apex_used = template
        .as_ref()
        .map_or(apex, |t| DVec2::from_array(t.apex_levelled));
    let apex_vehicle = (rot_z(vehicle_from_lidar.rpy()[2]) * apex_used.extend(0.0)
        + vehicle_from_lidar.translation)
        .truncate();
    check_association(vehicle_from_lidar, apex_vehicle, approx_xy)?;
    Ok(VObservation {
        apex_levelled: template
            .as_ref()
            .map_or(apex.to_array(), |t| t.apex_levelled),
        two_line_apex_levelled: apex.to_array(),
        template,
        face_rms_m: [first.rms, second.rms],
        face_points: [first.count, second.count],
        opening_deg: angle_deg,
    })
}
