//! Named warnings a scenario gets before any frame is rendered: it is valid (every field in range), but a
//! sensor or a placement cannot contribute to the calibration. Computed from the scenario alone — the truth
//! it states and the sensors' own models (scan field, layers, range and detection threshold of
//! `LidarModel`, the camera's projection of `CameraModel`, distortion included) — so `rigcal generate` prints
//! them before it simulates anything, and generates the dataset all the same.
//!
//! | name | when |
//! |---|---|
//! | `sensor_below_ground` | a sensor at or below the ground plane (`ground.height_m`) |
//! | `sensor_off_ground_plane` | a sensor outside the ground's square (`ground.extent_m` around the origin) |
//! | `target_outside_field_of_view` | a target no part of which lies in the scan field (bearings `azimuth_min_deg … azimuth_max_deg`) of the lidar it is `aimed_at` — behind it, say — or that no layer meets between the ground and its top; without `aimed_at` (or aimed at a camera): of every lidar |
//! | `target_out_of_range` | a target in the field but wholly beyond the lidar's reach (`max_range_m`, or where the detection threshold loses a target of its reflectivity: `detection_range_m · √(ρ / detection_reflectivity)`) or nearer than `min_range_m` |
//! | `board_outside_image` | a chessboard whose outer corners do not all project into the image of some camera, or that faces away from it |

use std::fmt;

use glam::{DVec2, DVec3};
use serde::Serialize;

use super::rigs::{beam_height, bearing_in, board_outer_corners, footprint, samples};
use super::{LidarModel, Scenario, SensorSpec, TargetKind, TargetPlacement};
use crate::pinhole::Intrinsics;

pub const SENSOR_BELOW_GROUND: &str = "sensor_below_ground";
pub const SENSOR_OFF_GROUND_PLANE: &str = "sensor_off_ground_plane";
pub const TARGET_OUTSIDE_FIELD_OF_VIEW: &str = "target_outside_field_of_view";
pub const TARGET_OUT_OF_RANGE: &str = "target_out_of_range";
pub const BOARD_OUTSIDE_IMAGE: &str = "board_outside_image";

/// Every warning name, as `docs/scenario.md` lists them.
pub const WARNING_NAMES: [&str; 5] = [
    SENSOR_BELOW_GROUND,
    SENSOR_OFF_GROUND_PLANE,
    TARGET_OUTSIDE_FIELD_OF_VIEW,
    TARGET_OUT_OF_RANGE,
    BOARD_OUTSIDE_IMAGE,
];

/// One warning: a stable name ([`WARNING_NAMES`]) and what it is about.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioWarning {
    pub name: &'static str,
    /// The frame and target (a board: its own id) concerned, if any.
    pub frame: Option<usize>,
    pub target: Option<u32>,
    /// The sensor concerned (empty when the warning is about every sensor of a kind).
    pub sensor: String,
    pub message: String,
}

impl fmt::Display for ScenarioWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.name, self.message)
    }
}

/// What one lidar makes of one target.
enum Sight {
    Seen,
    /// Outside the scan field or missed by every layer.
    OutsideField(String),
    OutOfRange(String),
}

fn lidar_sight(s: &Scenario, spec: &SensorSpec, model: &LidarModel, t: &TargetPlacement) -> Sight {
    let dims = &s.targets;
    let ground = s.ground.height_m;
    let lidar = spec.vehicle_from_sensor();
    let name = &spec.name;
    let foot = footprint(t, dims);
    let (top, reflectivity) = match t.kind {
        TargetKind::Triangle => (dims.triangle.height_m, dims.triangle.nir_reflectivity),
        _ => (dims.v_corner.height_m, dims.v_corner.nir_reflectivity),
    };
    // The target's height above the ground at a point of its footprint: a triangle narrows to its apex over
    // the base midpoint, a V's faces are rectangles.
    let height_at = |p: DVec2| match t.kind {
        TargetKind::Triangle => {
            let mid = DVec2::from_array(t.position_m);
            let half = dims.triangle.base_m / 2.0;
            top * (1.0 - (p.distance(mid) / half).min(1.0))
        }
        _ => top,
    };
    let points = samples(&foot);
    let bearings: Vec<f64> = points.iter().map(|p| bearing_in(&lidar, *p)).collect();
    let field = model.azimuth_min_deg..=model.azimuth_max_deg;
    let in_field: Vec<DVec2> = points
        .iter()
        .zip(&bearings)
        .filter(|(_, b)| field.contains(*b))
        .map(|(p, _)| *p)
        .collect();
    if in_field.is_empty() {
        let (lo, hi) = bearings
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), b| {
                (lo.min(*b), hi.max(*b))
            });
        let behind = if bearings.iter().all(|b| b.abs() > 90.0) {
            " (behind it)"
        } else {
            ""
        };
        return Sight::OutsideField(format!(
            "spans bearings {lo:.1} … {hi:.1}° in {name}'s frame{behind}, all outside its scan field {} … {}°",
            model.azimuth_min_deg, model.azimuth_max_deg
        ));
    }
    // Range, over the part in the field at the ground and at the target's top.
    let ranges: Vec<f64> = in_field
        .iter()
        .flat_map(|p| {
            [ground, ground + height_at(*p)]
                .map(|z| DVec3::new(p.x, p.y, z).distance(lidar.translation))
        })
        .collect();
    let near = ranges.iter().copied().fold(f64::INFINITY, f64::min);
    let far = ranges.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let detected = if model.detection_reflectivity > 0.0 {
        model.detection_range_m * (reflectivity / model.detection_reflectivity).sqrt()
    } else {
        f64::INFINITY
    };
    let reach = model.max_range_m.min(detected);
    if near > reach {
        let why = if detected < model.max_range_m {
            format!(
                "where its detection threshold loses a target of reflectivity {reflectivity} ({reach:.1} m: \
                 detection_range_m · √(ρ / detection_reflectivity))"
            )
        } else {
            format!("its max_range_m ({} m)", model.max_range_m)
        };
        return Sight::OutOfRange(format!(
            "stands {near:.1} … {far:.1} m from {name}, beyond {why}"
        ));
    }
    if far < model.min_range_m {
        return Sight::OutOfRange(format!(
            "stands {near:.2} … {far:.2} m from {name}, nearer than its min_range_m ({} m)",
            model.min_range_m
        ));
    }
    // The layers across the part in the field: some layer must meet it between the ground and its top.
    let mut heights = Vec::new();
    let met = in_field.iter().any(|p| {
        let az = bearing_in(&lidar, *p);
        model.layers_elevation_deg.iter().any(|e| {
            let z = beam_height(&lidar, az, *e, *p, None, ground);
            if let Some(z) = z {
                heights.push(z);
            }
            z.is_some_and(|z| (0.0..=height_at(*p)).contains(&z))
        })
    });
    if !met {
        let (lo, hi) = heights
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| {
                (lo.min(*z), hi.max(*z))
            });
        let at = if heights.is_empty() {
            "never reach it".to_string()
        } else {
            format!("reach it {lo:.2} … {hi:.2} m above the ground")
        };
        return Sight::OutsideField(format!(
            "no layer of {name} meets it: its layers {at}, outside the target's 0 … {top} m"
        ));
    }
    Sight::Seen
}

fn target_label(frame: usize, t: &TargetPlacement) -> String {
    let aim = t
        .aimed_at
        .as_deref()
        .map(|a| format!(", aimed at {a}"))
        .unwrap_or_default();
    format!(
        "frame {frame} target {} ({}{aim})",
        t.id,
        match t.kind {
            TargetKind::Triangle => "triangle",
            TargetKind::VCorner => "v_corner",
            TargetKind::Chessboard => "chessboard",
        }
    )
}

impl Scenario {
    /// Every warning of the scenario ([`WARNING_NAMES`]), sensors first, then frame by frame. A scenario that
    /// calibrates has none; every bundled preset has none (a test checks it).
    // Long: one short check per named warning, in the order WARNING_NAMES documents them.
    pub fn warnings(&self) -> Vec<ScenarioWarning> {
        let mut out = Vec::new();
        let ground = &self.ground;
        let half = ground.extent_m / 2.0;
        for spec in &self.sensors {
            let [x, y, z] = spec.translation_m;
            let mut warn = |name, message| {
                out.push(ScenarioWarning {
                    name,
                    frame: None,
                    target: None,
                    sensor: spec.name.clone(),
                    message,
                })
            };
            if z <= ground.height_m {
                warn(
                    SENSOR_BELOW_GROUND,
                    format!(
                        "{} {} stands at z = {z} m, at or below the ground plane (ground.height_m = {} m): \
                         it sees nothing of the targets standing on it",
                        spec.kind.as_str(),
                        spec.name,
                        ground.height_m
                    ),
                );
            }
            if x.abs() > half || y.abs() > half {
                warn(
                    SENSOR_OFF_GROUND_PLANE,
                    format!(
                        "{} {} stands at x = {x} m, y = {y} m, outside the ground's {e} m × {e} m square \
                         (ground.extent_m, centred on the origin: |x|, |y| ≤ {half} m)",
                        spec.kind.as_str(),
                        spec.name,
                        e = ground.extent_m
                    ),
                );
            }
        }
        let lidars: Vec<(&SensorSpec, &LidarModel)> = self.lidars().collect();
        for (f, frame) in self.frames.iter().enumerate() {
            for t in &frame.targets {
                if t.kind == TargetKind::Chessboard || lidars.is_empty() {
                    continue;
                }
                let aimed = t
                    .aimed_at
                    .as_deref()
                    .and_then(|a| lidars.iter().find(|(s, _)| s.name == a));
                let label = target_label(f, t);
                let mut warn = |name, sensor: String, message| {
                    out.push(ScenarioWarning {
                        name,
                        frame: Some(f),
                        target: Some(t.id),
                        sensor,
                        message,
                    })
                };
                match aimed {
                    Some((spec, model)) => match lidar_sight(self, spec, model, t) {
                        Sight::Seen => {}
                        Sight::OutsideField(m) => warn(
                            TARGET_OUTSIDE_FIELD_OF_VIEW,
                            spec.name.clone(),
                            format!("{label} {m}"),
                        ),
                        Sight::OutOfRange(m) => warn(
                            TARGET_OUT_OF_RANGE,
                            spec.name.clone(),
                            format!("{label} {m}"),
                        ),
                    },
                    None => {
                        let sights: Vec<Sight> = lidars
                            .iter()
                            .map(|(spec, model)| lidar_sight(self, spec, model, t))
                            .collect();
                        if sights.iter().any(|s| matches!(s, Sight::Seen)) {
                            continue;
                        }
                        let name = if sights.iter().any(|s| matches!(s, Sight::OutOfRange(_))) {
                            TARGET_OUT_OF_RANGE
                        } else {
                            TARGET_OUTSIDE_FIELD_OF_VIEW
                        };
                        let why: Vec<String> = sights
                            .into_iter()
                            .map(|s| match s {
                                Sight::OutsideField(m) | Sight::OutOfRange(m) => m,
                                Sight::Seen => String::new(),
                            })
                            .collect();
                        warn(
                            name,
                            String::new(),
                            format!("{label} is seen by no lidar: {}", why.join("; ")),
                        );
                    }
                }
            }
            // Every board inside the image of some camera, facing it.
            let cameras: Vec<_> = self.cameras().collect();
            if cameras.is_empty() {
                continue;
            }
            for t in &frame.targets {
                let Some(board) = &t.chessboard else {
                    continue;
                };
                let corners = board_outer_corners(
                    &self.targets.chessboard,
                    ground.height_m,
                    t.position_m,
                    board.yaw_deg,
                );
                let facing = DVec2::from_angle(board.yaw_deg.to_radians());
                let mut why = Vec::new();
                let seen = cameras.iter().any(|(spec, model)| {
                    let vehicle_from_camera = spec.vehicle_from_sensor();
                    let to_camera = DVec2::new(
                        spec.translation_m[0] - t.position_m[0],
                        spec.translation_m[1] - t.position_m[1],
                    );
                    if facing.dot(to_camera) <= 0.0 {
                        why.push(format!(
                            "it faces away from {} (yaw_deg {}°)",
                            spec.name, board.yaw_deg
                        ));
                        return false;
                    }
                    let k = Intrinsics::from_model(model);
                    let (w, h) = (f64::from(model.width_px), f64::from(model.height_px));
                    let outside: Vec<String> = corners
                        .iter()
                        .filter_map(|c| match k.project_vehicle(&vehicle_from_camera, *c) {
                            Some([u, v])
                                if (-0.5..=w - 0.5).contains(&u)
                                    && (-0.5..=h - 0.5).contains(&v) =>
                            {
                                None
                            }
                            Some([u, v]) => Some(format!("({u:.0}, {v:.0}) px")),
                            None => Some("behind the camera".into()),
                        })
                        .collect();
                    if outside.is_empty() {
                        return true;
                    }
                    why.push(format!(
                        "in {}'s {w}×{h} image its outer corners fall at {}",
                        spec.name,
                        outside.join(", ")
                    ));
                    false
                });
                if !seen {
                    out.push(ScenarioWarning {
                        name: BOARD_OUTSIDE_IMAGE,
                        frame: Some(f),
                        target: Some(board.id),
                        sensor: String::new(),
                        message: format!(
                            "frame {f} chessboard {} (on V {}) is not wholly inside any camera's image: {}",
                            board.id,
                            t.id,
                            why.join("; ")
                        ),
                    });
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{LoadedScenario, PRESETS};

    #[test]
    fn no_bundled_preset_gets_a_warning() {
        for (name, _) in PRESETS {
            let s = LoadedScenario::load(name).unwrap().scenario;
            let w = s.warnings();
            assert!(
                w.is_empty(),
                "{name}: {}",
                w.iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join("\n")
            );
        }
    }

    fn paper() -> Scenario {
        LoadedScenario::load("paper").unwrap().scenario
    }

    fn names(s: &Scenario) -> Vec<&'static str> {
        s.warnings().iter().map(|w| w.name).collect()
    }

    #[test]
    fn a_sensor_under_the_ground_or_off_it_is_named() {
        let mut s = paper();
        s.sensors[0].translation_m[2] = -0.3;
        s.sensors[1].translation_m[0] = 70.0;
        let w = s.warnings();
        assert!(w
            .iter()
            .any(|w| w.name == SENSOR_BELOW_GROUND && w.sensor == "lidar_left"));
        assert!(w
            .iter()
            .any(|w| w.name == SENSOR_OFF_GROUND_PLANE && w.sensor == "lidar_right"));
        // Under the ground its layers meet no target above it.
        assert!(w.iter().any(|w| w.name == TARGET_OUTSIDE_FIELD_OF_VIEW
            && w.sensor == "lidar_left"
            && w.message.contains("no layer")));
    }

    #[test]
    fn a_target_behind_its_lidar_or_beyond_its_range_is_named() {
        let mut s = paper();
        let left = s.sensors[0].translation_m;
        let t = &mut s.frames[0].targets[0];
        assert_eq!(t.aimed_at.as_deref(), Some("lidar_left"));
        t.position_m = [left[0] - 6.0, left[1]];
        let w = s.warnings();
        let behind = w
            .iter()
            .find(|w| w.name == TARGET_OUTSIDE_FIELD_OF_VIEW && w.frame == Some(0))
            .unwrap_or_else(|| panic!("{w:?}"));
        assert!(behind.message.contains("behind it"), "{behind}");

        let mut s = paper();
        s.frames[0].targets[0].position_m = [400.0, 300.0];
        if let Some(l) = s.sensors[0].lidar.as_mut() {
            l.azimuth_min_deg = -60.0;
        }
        let w = s.warnings();
        assert!(
            w.iter()
                .any(|w| w.name == TARGET_OUT_OF_RANGE && w.message.contains("beyond")),
            "{w:?}"
        );
    }

    #[test]
    fn a_board_out_of_the_image_is_named() {
        let mut s = paper();
        let (f, j) = s
            .frames
            .iter()
            .enumerate()
            .find_map(|(f, fr)| {
                fr.targets
                    .iter()
                    .position(|t| t.chessboard.is_some())
                    .map(|j| (f, j))
            })
            .unwrap();
        if let Some(b) = s.frames[f].targets[j].chessboard.as_mut() {
            b.yaw_deg += 180.0;
        }
        assert!(
            names(&s).contains(&BOARD_OUTSIDE_IMAGE),
            "{:?}",
            s.warnings()
        );
        let mut s = paper();
        s.frames[f].targets[j].position_m[1] += 6.0;
        assert!(names(&s).contains(&BOARD_OUTSIDE_IMAGE));
    }
}
