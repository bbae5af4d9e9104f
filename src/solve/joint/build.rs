//! Assembling the joint problem from the exact pipeline's result: the parameter layout and starting values,
//! the data association (which return, chord end and corner is evidence about which placement) and the priors.

use glam::DMat3;

use super::*;
use crate::solve::{FrameInput, LidarScan, LoggedTarget};

/// Normal of each V face in the target's local frame (faces run from the apex along local −x ± half opening).
pub(super) fn v_face_normals(dims: &TargetDimensions) -> [(DVec3, DVec3); 2] {
    let half = (0.5 * dims.v_corner.opening_deg).to_radians();
    let (s, c) = half.sin_cos();
    [
        (DVec3::new(-c, s, 0.0), DVec3::new(s, c, 0.0)),
        (DVec3::new(-c, -s, 0.0), DVec3::new(s, -c, 0.0)),
    ]
}

pub(super) struct Builder {
    x: Vec<f64>,
    entries: Vec<Entry>,
    groups: Vec<Group>,
    group_ids: BTreeMap<String, usize>,
}

impl Builder {
    pub(super) fn group(
        &mut self,
        name: String,
        unit: &'static str,
        kind: Kind,
        sigma: f64,
    ) -> usize {
        if let Some(&g) = self.group_ids.get(&name) {
            return g;
        }
        self.groups.push(Group {
            name: name.clone(),
            unit,
            kind,
            sigma,
        });
        self.group_ids.insert(name, self.groups.len() - 1);
        self.groups.len() - 1
    }

    pub(super) fn push(&mut self, obs: Obs, group: usize) {
        self.entries.push(Entry { obs, group });
    }

    pub(super) fn alloc(&mut self, values: &[f64]) -> usize {
        let o = self.x.len();
        self.x.extend_from_slice(values);
        o
    }
}

/// A lidar as the joint problem starts it.
pub(super) struct LidarStart {
    index: usize,
    name: String,
    model: LidarDatasheet,
    /// 1σ of a return's range in the averaged scans, measured from the data.
    range_sigma: f64,
    /// Full vehicle frame (ground at `ground_height_m`).
    vehicle_from_lidar: RigidTransform,
}

/// Build the joint problem from the exact pipeline's result `cal`. `None` when there is nothing to refine.
///
/// The steps, in the order they lay out the parameters and rows: the lidars' and the camera's starting poses
/// ([`start_lidars`], [`start_camera`]); per logged target its starting pose from the detections
/// ([`start_placement`]), its parameters and its evidence — face returns by position ([`associate_faces`]),
/// chord ends ([`edge_rows`]), chessboard corners ([`corner_rows`]), the straight-ahead V's apex line
/// ([`apex_line_prior`]); the ground returns ([`ground_rows`]); the nominal poses and intrinsics as priors
/// ([`pose_priors`], [`intrinsic_priors`]).
pub fn build(
    input: &SolveInput,
    cal: &Calibration,
    opts: &JointOptions,
) -> Option<(JointProblem, Vec<Warning>)> {
    let warnings = Vec::new();
    let mut b = Builder {
        x: Vec::new(),
        entries: Vec::new(),
        groups: Vec::new(),
        group_ids: BTreeMap::new(),
    };
    let g = input.ground_height_m;
    let (lidars, starts) = start_lidars(&mut b, input, cal);
    if lidars.is_empty() {
        return None;
    }
    let camera = start_camera(&mut b, input, cal, opts);
    let dims = input.targets.clone();
    let face_normals = v_face_normals(&dims);
    let mut placements: Vec<PlacementParams> = Vec::new();
    for frame in &input.frames {
        for t in &frame.targets {
            let Some((pose, edges)) = start_placement(input, &starts, frame, t, &dims) else {
                continue;
            };
            let index = placements.len();
            let corners = match (&camera, &frame.board_corners_px) {
                (Some(_), Some(c)) if t.carries_chessboard && t.kind == TargetKind::VCorner => {
                    canonical_corners(&dims.chessboard, c)
                }
                _ => None,
            };
            let board = corners.is_some();
            let mut v = pose.to_vec();
            if board {
                v.push(board_heading_start(
                    input,
                    cal,
                    camera.as_ref(),
                    frame.index,
                    t.id,
                    pose,
                ));
            }
            let offset = b.alloc(&v);
            placements.push(PlacementParams {
                frame: frame.index,
                target_id: t.id,
                kind: t.kind,
                offset,
                board,
            });
            let at = PlacementStart {
                index,
                centre: DVec3::new(pose[0], pose[1], g),
                to_local: rot_z(-pose[2]),
            };
            associate_faces(&mut b, &starts, frame, t, &at, &dims, &face_normals);
            edge_rows(&mut b, &starts, edges, &at);
            if let Some(c) = corners {
                corner_rows(&mut b, &c, index, &dims);
            }
            apex_line_prior(&mut b, &starts, t, index, opts);
        }
    }
    ground_rows(&mut b, input, &starts);
    pose_priors(&mut b, input, &lidars, camera.as_ref());
    if let Some(c) = &camera {
        intrinsic_priors(&mut b, c);
    }
    let rows: usize = b.entries.iter().map(JointProblem::entry_rows).sum();
    let n = b.x.len();
    Some((
        JointProblem {
            lidars,
            camera,
            placements,
            entries: b.entries,
            groups: b.groups,
            weights: vec![1.0; rows],
            rows,
            n,
            ground_z: g,
            targets: dims,
            x0: DVector::from_vec(b.x),
        },
        warnings,
    ))
}

/// Every lidar the steps calibrated, started at their result. A lidar the steps could not calibrate stays out:
/// its nominal pose would associate the wrong returns.
fn start_lidars(
    b: &mut Builder,
    input: &SolveInput,
    cal: &Calibration,
) -> (Vec<LidarParams>, Vec<LidarStart>) {
    let mut lidars = Vec::new();
    let mut starts = Vec::new();
    for s in input.sensors.iter().filter(|s| s.kind == SensorKind::Lidar) {
        let (Some(model), Some(c)) = (
            s.lidar.as_ref(),
            cal.sensor(&s.name).filter(|c| c.calibrated),
        ) else {
            continue;
        };
        let rpy = c.rotation_deg.map(f64::to_radians);
        let t = c.translation_m;
        let offset = b.alloc(&[t[0], t[1], t[2], rpy[0], rpy[1], rpy[2]]);
        starts.push(LidarStart {
            index: lidars.len(),
            name: s.name.clone(),
            model: model.clone(),
            range_sigma: input.range_sigma_m(s),
            vehicle_from_lidar: RigidTransform::from_rpy(
                DVec3::from_array(t),
                rpy[0],
                rpy[1],
                rpy[2],
            ),
        });
        lidars.push(LidarParams {
            name: s.name.clone(),
            offset,
        });
    }
    (lidars, starts)
}

/// The camera, when its step ran and calibrated it: pose, `fx, fy, cx, cy` and (when estimated) distortion.
fn start_camera(
    b: &mut Builder,
    input: &SolveInput,
    cal: &Calibration,
    opts: &JointOptions,
) -> Option<CameraParams> {
    let report = cal.camera.as_ref()?;
    let ns = input.sensors.iter().find(|s| s.name == report.sensor)?;
    let c = cal.sensor(&report.sensor).filter(|c| c.calibrated)?;
    let (Some(model), Some(fx), Some(fy)) = (ns.camera.as_ref(), c.fx_px, c.fy_px) else {
        return None;
    };
    let distortion = opts.distortion.unwrap_or(model.estimates_distortion());
    let rpy = c.rotation_deg.map(f64::to_radians);
    let t = c.translation_m;
    let pp = model.principal_point_px;
    let mut v = vec![
        t[0], t[1], t[2], rpy[0], rpy[1], rpy[2], fx, fy, pp[0], pp[1],
    ];
    if distortion {
        v.extend_from_slice(&model.distortion);
    }
    let offset = b.alloc(&v);
    Some(CameraParams {
        name: report.sensor.clone(),
        offset,
        distortion,
        model: model.clone(),
    })
}

/// A chord end for the edge rows: the lidar (index into the starts), the end (lidar frame) and its σ.
type ChordEnd = (usize, DVec3, f64);

/// Target `t`'s starting ground pose `[x, y, heading]` from the first lidar that finds it (the one it is aimed
/// at first), and every lidar's chord ends on it (target 1). `None` when no lidar finds it.
fn start_placement(
    input: &SolveInput,
    starts: &[LidarStart],
    frame: &FrameInput,
    t: &LoggedTarget,
    dims: &TargetDimensions,
) -> Option<([f64; 3], Vec<ChordEnd>)> {
    let g = input.ground_height_m;
    let mut order: Vec<&LidarStart> = starts.iter().collect();
    order.sort_by_key(|s| t.aimed_at.as_deref() != Some(s.name.as_str()));
    let mut start: Option<[f64; 3]> = None;
    let mut edges: Vec<ChordEnd> = Vec::new();
    for s in &order {
        let Some(scan) = frame.scans.get(&s.name) else {
            continue;
        };
        let Some(ns) = input.sensors.iter().find(|n| n.name == s.name) else {
            continue;
        };
        let mut above = above_ground(ns, g);
        above.rotation = s.vehicle_from_lidar.rotation;
        let seed = item_seed(frame.index, &s.name, t.id);
        match t.kind {
            TargetKind::Triangle => {
                let Ok(obs) = preprocess::find_triangle(
                    scan,
                    &s.model,
                    &above,
                    t.approx_position_m,
                    &dims.triangle,
                    preprocess::GROUND_CLEARANCE_LEVELLED_M,
                    seed,
                ) else {
                    continue;
                };
                if start.is_none() {
                    start = triangle_start(s, &obs);
                }
                for c in &obs.chords {
                    edges.push((s.index, DVec3::from_array(c.edge_a), c.edge_sigma_m[0]));
                    edges.push((s.index, DVec3::from_array(c.edge_b), c.edge_sigma_m[1]));
                }
            }
            TargetKind::VCorner => {
                let levelled = {
                    let [r, p, _] = s.vehicle_from_lidar.rpy();
                    levelled_from_lidar(r, p)
                };
                let Ok(v) = preprocess::find_v(
                    scan,
                    &s.model,
                    &above,
                    &levelled,
                    t.approx_position_m,
                    &dims.v_corner,
                    seed,
                    preprocess::VFit::Template,
                ) else {
                    continue;
                };
                if start.is_none() {
                    let yaw = s.vehicle_from_lidar.rpy()[2];
                    let p = rot_z(yaw) * DVec3::new(v.apex_levelled[0], v.apex_levelled[1], 0.0)
                        + s.vehicle_from_lidar.translation;
                    let heading = v.template.as_ref().map_or_else(
                        || (s.vehicle_from_lidar.translation - p).truncate().to_angle(),
                        |tf| tf.heading_deg.to_radians() + yaw,
                    );
                    start = Some([p.x, p.y, heading]);
                }
            }
            TargetKind::Chessboard => {}
        }
    }
    start.map(|pose| (pose, edges))
}

/// Target 1's starting pose from its longest chord: the chord ends' midpoint and direction (vehicle frame).
fn triangle_start(s: &LidarStart, obs: &preprocess::TriangleObservation) -> Option<[f64; 3]> {
    let c = obs.chords.iter().max_by(|a, c| {
        DVec3::from_array(a.edge_a)
            .distance(DVec3::from_array(a.edge_b))
            .total_cmp(&DVec3::from_array(c.edge_a).distance(DVec3::from_array(c.edge_b)))
    })?;
    let qa = s
        .vehicle_from_lidar
        .transform_point(DVec3::from_array(c.edge_a));
    let qb = s
        .vehicle_from_lidar
        .transform_point(DVec3::from_array(c.edge_b));
    let m = 0.5 * (qa + qb);
    let d = qb - qa;
    Some([m.x, m.y, d.y.atan2(d.x)])
}

/// A board's starting heading: the camera step's fitted heading for this placement, else facing the camera.
fn board_heading_start(
    input: &SolveInput,
    cal: &Calibration,
    camera: Option<&CameraParams>,
    frame: usize,
    target_id: u32,
    pose: [f64; 3],
) -> f64 {
    let heading = cal
        .camera
        .as_ref()
        .and_then(|r| {
            r.placements
                .iter()
                .find(|p| p.frame == frame && p.target_id == target_id)
        })
        .and_then(|p| p.board_heading_deg)
        .map(f64::to_radians);
    let cam_xy = camera
        .and_then(|c| input.sensors.iter().find(|s| s.name == c.name))
        .map_or([0.0, 0.0], |s| [s.translation_m[0], s.translation_m[1]]);
    heading.unwrap_or((cam_xy[1] - pose[1]).atan2(cam_xy[0] - pose[0]))
}

/// A placement as the association sees it: its index, its started reference point on the ground (vehicle
/// frame) and the rotation into its local frame.
struct PlacementStart {
    index: usize,
    centre: DVec3,
    to_local: DMat3,
}

/// Face returns of every lidar on the placement `at`, by position against its started pose: target 1's plane
/// inside its outline, a V's faces (point-to-segment) away from their outer ends and the top.
fn associate_faces(
    b: &mut Builder,
    starts: &[LidarStart],
    frame: &FrameInput,
    t: &LoggedTarget,
    at: &PlacementStart,
    dims: &TargetDimensions,
    face_normals: &[(DVec3, DVec3); 2],
) {
    let (c0, to_local, index) = (at.centre, at.to_local, at.index);
    for s in starts {
        let Some(scan) = frame.scans.get(&s.name) else {
            continue;
        };
        let band = (FACE_BAND_SIGMAS * s.range_sigma).max(FACE_BAND_MIN_M);
        let group = b.group(
            format!("{} target faces", s.name),
            "m",
            Kind::Faces,
            s.range_sigma.max(SIGMA_FLOORS[0]),
        );
        let reach = dims.triangle.base_m.max(dims.v_corner.face_width_m) + 0.5;
        for p in &scan.points {
            let pl = DVec3::from_array(p.xyz);
            let q = s.vehicle_from_lidar.transform_point(pl);
            if (q - c0).truncate().length() > reach {
                continue;
            }
            let l = to_local * (q - c0);
            let m = FACE_EDGE_MARGIN_M;
            let face = match t.kind {
                TargetKind::Triangle => {
                    let tri = &dims.triangle;
                    let inside = l.z > preprocess::GROUND_CLEARANCE_LEVELLED_M
                        && l.x.abs() < 0.5 * tri.base_m * (1.0 - l.z / tri.height_m) - m;
                    (inside && l.y.abs() < band).then_some(DVec3::Y)
                }
                TargetKind::VCorner => {
                    let vd = &dims.v_corner;
                    if l.z < preprocess::GROUND_CLEARANCE_LEVELLED_M || l.z > vd.height_m - m {
                        continue;
                    }
                    let dist = face_normals
                        .iter()
                        .map(|(dir, nrm)| l.dot(*nrm).hypot((-l.dot(*dir)).max(0.0)))
                        .fold(f64::INFINITY, f64::min);
                    // Returns near a face's outer end (mixed footprints, the end quantised by the azimuth
                    // step) are left out.
                    let near_end = face_normals.iter().any(|(dir, nrm)| {
                        l.dot(*nrm).abs() < band && l.dot(*dir) > vd.face_width_m - m
                    });
                    if dist < band && !near_end {
                        b.push(
                            Obs::VPoint {
                                lidar: s.index,
                                placement: index,
                                p: pl,
                            },
                            group,
                        );
                    }
                    None
                }
                TargetKind::Chessboard => None,
            };
            if let Some(normal_local) = face {
                b.push(
                    Obs::Face {
                        lidar: s.index,
                        placement: index,
                        normal_local,
                        p: pl,
                    },
                    group,
                );
            }
        }
    }
}

/// Target 1's chord ends against its slanted edges, each on the side of the base midpoint it lies on,
/// weighed by [`EDGE_SIGMA_REF_M`] over its own σ.
fn edge_rows(b: &mut Builder, starts: &[LidarStart], edges: Vec<ChordEnd>, at: &PlacementStart) {
    for (l, p, sigma) in edges {
        let s = &starts[l];
        let q = s.vehicle_from_lidar.transform_point(p);
        let along = (at.to_local * (q - at.centre)).x;
        let step = s.model.azimuth_step_deg.to_radians() * p.length();
        let group = b.group(
            format!("{} triangle edges", s.name),
            "m",
            Kind::Edges,
            (0.5 * step).max(SIGMA_FLOORS[1]),
        );
        b.push(
            Obs::Edge {
                lidar: l,
                placement: at.index,
                p,
                sign: if along < 0.0 { 1.0 } else { -1.0 },
                weight: chord_end_weight(EDGE_SIGMA_REF_M, sigma),
            },
            group,
        );
    }
}

/// Every detected corner of the board on placement `index` (canonical order).
fn corner_rows(b: &mut Builder, corners: &[[f64; 2]], index: usize, dims: &TargetDimensions) {
    let group = b.group(
        "chessboard corners".into(),
        "px",
        Kind::Corners,
        CORNER_SIGMA_START_PX,
    );
    let cols = dims.chessboard.inner_corners[0];
    for (k, px) in corners.iter().enumerate() {
        let off = corner_offset(&dims.chessboard, k as u32 % cols, k as u32 / cols);
        b.push(
            Obs::Corner {
                placement: index,
                offset: off,
                px: *px,
            },
            group,
        );
    }
}

/// The straight-ahead V of fig. 14: its apex on the x-parallel line of the lidar it is aimed at.
fn apex_line_prior(
    b: &mut Builder,
    starts: &[LidarStart],
    t: &LoggedTarget,
    index: usize,
    opts: &JointOptions,
) {
    if t.kind != TargetKind::VCorner || t.carries_chessboard {
        return;
    }
    let Some(l) = starts
        .iter()
        .find(|s| t.aimed_at.as_deref() == Some(s.name.as_str()))
    else {
        return;
    };
    let group = b.group(
        "apex on the lidar's x-parallel line (prior)".into(),
        "σ",
        Kind::Prior,
        1.0,
    );
    b.push(
        Obs::ApexLine {
            placement: index,
            lidar: l.index,
            sigma: opts.apex_line_prior_sigma_m,
        },
        group,
    );
}

/// Each lidar's ground returns (pencil beams only, [`preprocess::select_ground`]) against `z = ground`, at most
/// [`MAX_GROUND_POINTS`] of them.
fn ground_rows(b: &mut Builder, input: &SolveInput, starts: &[LidarStart]) {
    let g = input.ground_height_m;
    for s in starts {
        let scans: Vec<&LidarScan> = input
            .frames
            .iter()
            .filter_map(|f| f.scans.get(&s.name))
            .collect();
        let [r, p, _] = s.vehicle_from_lidar.rpy();
        let t_z = s.vehicle_from_lidar.translation.z - g;
        let ground = preprocess::select_ground(
            &scans,
            &s.model,
            &levelled_from_lidar(r, p),
            t_z,
            preprocess::GROUND_SELECT_TIGHT,
        );
        if ground.len() < preprocess::MIN_GROUND_POINTS {
            continue;
        }
        let stride = ground.len().div_ceil(MAX_GROUND_POINTS);
        let group = b.group(
            format!("{} ground", s.name),
            "m",
            Kind::Ground,
            s.range_sigma.max(SIGMA_FLOORS[2]),
        );
        for q in ground.into_iter().step_by(stride) {
            b.push(
                Obs::Ground {
                    lidar: s.index,
                    p: q,
                },
                group,
            );
        }
    }
}

/// Every posed sensor's nominal translation and rotation at the operator's σ (σ 0: [`EXACT_PRIOR_SIGMA`]).
fn pose_priors(
    b: &mut Builder,
    input: &SolveInput,
    lidars: &[LidarParams],
    camera: Option<&CameraParams>,
) {
    let tgroup = b.group("nominal translations (prior)".into(), "σ", Kind::Prior, 1.0);
    let rgroup = b.group("nominal rotations (prior)".into(), "σ", Kind::Prior, 1.0);
    let posed = lidars
        .iter()
        .map(|l| (l.name.as_str(), l.offset))
        .chain(camera.map(|c| (c.name.as_str(), c.offset)));
    let mut priors = Vec::new();
    for (name, o) in posed {
        let Some(ns) = input.sensors.iter().find(|s| s.name == name) else {
            continue;
        };
        for k in 0..3 {
            priors.push((
                o + k,
                ns.translation_m[k],
                ns.translation_sigma_m[k],
                tgroup,
            ));
            priors.push((
                o + 3 + k,
                ns.rotation_deg[k].to_radians(),
                ns.rotation_sigma_deg[k].to_radians(),
                rgroup,
            ));
        }
    }
    for (index, value, sigma, group) in priors {
        b.push(
            Obs::Prior {
                index,
                value,
                sigma: sigma.max(EXACT_PRIOR_SIGMA),
            },
            group,
        );
    }
}

/// The camera datasheet's fx, fy (lens marking over the pixel pitch), principal point and, when estimated,
/// distortion, each at its σ.
fn intrinsic_priors(b: &mut Builder, c: &CameraParams) {
    let ig = b.group("nominal intrinsics (prior)".into(), "σ", Kind::Prior, 1.0);
    let m = &c.model;
    let mut priors = Vec::new();
    let [sfx, sfy] = m.focal_sigma_px();
    priors.push((c.offset + 6, m.fx_px(), sfx));
    priors.push((c.offset + 7, m.fy_px(), sfy));
    for k in 0..2 {
        priors.push((
            c.offset + 8 + k,
            m.principal_point_px[k],
            m.principal_point_sigma_px[k],
        ));
    }
    if c.distortion {
        for k in 0..5 {
            priors.push((c.offset + 10 + k, m.distortion[k], m.distortion_sigma[k]));
        }
    }
    for (index, value, sigma) in priors {
        b.push(
            Obs::Prior {
                index,
                value,
                sigma: sigma.max(EXACT_PRIOR_SIGMA),
            },
            ig,
        );
    }
}
