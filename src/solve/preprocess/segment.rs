//! Segmentation: one scan line's returns split into runs of adjacent beams, the run nearest a logged
//! position, whether a run is cut rather than ended by its target, and the association margin.

use super::*;

pub(super) fn beam_index(sheet: &LidarDatasheet, azimuth_deg: f64) -> i64 {
    sheet.beam_index(azimuth_deg)
}

/// Split one scan line's returns into runs of adjacent beams without range jumps; every echo is a node, two
/// nodes join when their beams are at most [`MAX_BEAM_GAP`] steps apart (one missing return bridged) and their
/// ranges within [`RANGE_JUMP_M`].
pub(super) fn segments(sheet: &LidarDatasheet, pts: &[ScanPoint]) -> Vec<Vec<ScanPoint>> {
    let n = pts.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        let mut j = i;
        while p[j] != r {
            let next = p[j];
            p[j] = r;
            j = next;
        }
        r
    }
    let beams: Vec<i64> = pts
        .iter()
        .map(|p| beam_index(sheet, p.azimuth_deg))
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| beams[i]);
    for (oi, &i) in order.iter().enumerate() {
        for &j in &order[oi + 1..] {
            if beams[j] - beams[i] > MAX_BEAM_GAP {
                break;
            }
            if beams[j] != beams[i] && (pts[i].range_m - pts[j].range_m).abs() < RANGE_JUMP_M {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                parent[a] = b;
            }
        }
    }
    let mut groups: BTreeMap<usize, Vec<ScanPoint>> = BTreeMap::new();
    for (i, p) in pts.iter().enumerate() {
        let r = find(&mut parent, i);
        groups.entry(r).or_default().push(*p);
    }
    groups.into_values().collect()
}

/// Whether a run of beams of `layer`, from `(beam, range)` `first` to `last`, is cut rather than ended by its
/// target: it reaches the first or last beam of the scan field, or the beam just outside an end returns an echo
/// more than [`RANGE_JUMP_M`] nearer than that end (something stands in front of it).
pub(super) fn chord_is_cut(
    sheet: &LidarDatasheet,
    scan: &LidarScan,
    layer: u32,
    first: (i64, f64),
    last: (i64, f64),
) -> bool {
    let last_of_field = sheet.beams_per_layer() as i64 - 1;
    if first.0 <= 0 || last.0 >= last_of_field {
        return true;
    }
    scan.points.iter().filter(|p| p.layer == layer).any(|p| {
        let b = beam_index(sheet, p.azimuth_deg);
        (b == first.0 - 1 && p.range_m < first.1 - RANGE_JUMP_M)
            || (b == last.0 + 1 && p.range_m < last.1 - RANGE_JUMP_M)
    })
}

/// A target found at `found` (vehicle frame) is the logged one at `logged` only within the association margin.
pub(super) fn check_association(
    vehicle_from_lidar: &RigidTransform,
    found: DVec2,
    logged: [f64; 2],
) -> Result<(), NotFound> {
    let logged = DVec2::from_array(logged);
    let range = logged.distance(vehicle_from_lidar.translation.truncate());
    let distance_m = found.distance(logged);
    if distance_m > ASSOCIATION_MARGIN_M + ASSOCIATION_MARGIN_PER_M * range {
        return Err(NotFound::FarFromLoggedPosition { distance_m });
    }
    Ok(())
}

/// Of the runs with at least [`MIN_POINTS_PER_LAYER`] returns, the one whose centroid (vehicle frame) is
/// nearest the logged position — another target or clutter may share the search disc.
pub(super) fn nearest_segment(
    segs: Vec<Vec<ScanPoint>>,
    vehicle_from_lidar: &RigidTransform,
    xy: [f64; 2],
) -> Option<Vec<ScanPoint>> {
    let c = DVec2::from_array(xy);
    let dist = |s: &Vec<ScanPoint>| {
        let m = s
            .iter()
            .map(|p| vehicle_from_lidar.transform_point(to_vec(p)).truncate())
            .sum::<DVec2>()
            / s.len() as f64;
        m.distance(c)
    };
    segs.into_iter()
        .filter(|s| s.len() >= MIN_POINTS_PER_LAYER)
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))
}
