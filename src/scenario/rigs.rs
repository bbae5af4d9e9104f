//! Generated rigs: the capture-plan rules of `docs/scenario.md` ("Placement rules") as code.
//!
//! A [`RigSpec`] is a rig's truth — every sensor's pose and model. [`scenario`] applies the `paper` preset's
//! capture plan to it (target 1 shallow, steep and near for each lidar, target 2 straight ahead of each lidar,
//! targets 2 + 3 spread over the camera's image) and [`check`] enforces the placement rules on the result: scan
//! field, range, layers across the targets, occlusion, separation, image margins and coverage. [`generated`] is
//! what `rigcal assets --out assets` writes to `assets/scenarios/`; a test fails while a committed copy is
//! stale, and the committed copies are presets ([`super::PRESETS`]).
//!
//! Bearings are azimuths in a lidar's own frame, from its +x axis, positive to the left
//! (docs/conventions.md); the right-hand lidar mirrors the left's bearings.

use glam::{DVec2, DVec3};
use thiserror::Error;

use super::{
    CameraModel, ChessboardMount, ChessboardTarget, Clutter, FrameSpec, Ground, LidarModel,
    Lighting, OperatorModel, Scenario, ScenarioError, SensorKind, SensorSpec, TargetDimensions,
    TargetKind, TargetPlacement, TriangleTarget, VCornerTarget,
};
use crate::geometry::{beam_direction, PoseDeg, RigidTransform};
use crate::pinhole::Intrinsics;
use crate::scene::models::{chessboard_inner_corners, v_corner_face_directions};

/// Sensor names of every generated rig (the `paper` preset's).
pub const LIDAR_LEFT: &str = "lidar_left";
pub const LIDAR_RIGHT: &str = "lidar_right";
pub const CAMERA: &str = "camera";

/// Target 1 shallow: the angle between the triangle's base line and the line of sight (eq. 9's geometry).
pub const SHALLOW_TO_LINE_OF_SIGHT_DEG: f64 = 15.0;
/// Target 1 steep: the same angle for the steep (and near) placements.
pub const STEEP_TO_LINE_OF_SIGHT_DEG: f64 = 60.0;
/// Target 1 shallow, one frame each: `(range m, bearing in lidar_left's frame °)`; lidar_right mirrors the
/// bearing. Ranges are scaled by [`RigSpec::range_scale`].
pub const SHALLOW_PLACEMENTS: [(f64, f64); 3] = [(6.0, -12.0), (7.0, 4.0), (8.0, 14.0)];
/// Target 1 steep, as [`SHALLOW_PLACEMENTS`].
pub const STEEP_PLACEMENTS: [(f64, f64); 2] = [(6.0, 20.0), (7.0, -35.0)];
/// Target 1 near and steep (the lidar's height against its pitch); the ranges are not scaled.
pub const NEAR_PLACEMENTS: [(f64, f64); 2] = [(3.5, -30.0), (3.5, 15.0)];
/// Target 1 steep at middle ranges and more bearings (the lidars' roll, pitch and height); not scaled.
pub const MIDDLE_PLACEMENTS: [(f64, f64); 4] =
    [(4.5, -10.0), (4.5, 18.0), (5.0, -20.0), (5.0, 5.0)];
/// Scans per frame of the generated rigs' lidars (32 s of a standing target at the LUX's 12.5 Hz): the lidars'
/// relative roll and pitch are range-noise limited, σ ≈ 0.009° at 100 scans and 0.005° at 400
/// (docs/placements.md).
pub const SCANS_PER_FRAME: u32 = 400;
/// Target 2 straight ahead, one frame each: `(range ahead of the lidar m, yaw jitter °)` of lidar_left's V
/// and of lidar_right's V in the same frame (the `paper` preset's). Ranges are scaled.
pub const V_AHEAD: [[(f64, f64); 2]; 3] = [
    [(7.0, 0.0), (10.0, 3.0)],
    [(10.0, -3.0), (14.0, 0.0)],
    [(14.0, 2.0), (7.0, -2.0)],
];

/// Where a board's centre goes across the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Column {
    /// The board centre at `u = cx + fraction·W/2` (positive: right of the centre).
    Centre(f64),
    /// The board's outermost corner [`BOARD_EDGE_MARGIN_PX`] from the left image edge.
    LeftEdge,
    /// … from the right image edge.
    RightEdge,
}

/// One V + chessboard placement: horizontal range from the camera, column, and the board's slant from facing
/// the camera (board `yaw_deg` = heading from the board to the camera + slant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardSlot {
    pub range_m: f64,
    pub column: Column,
    pub slant_deg: f64,
}

/// Targets 2 + 3 for the camera, one frame each (slants as the `paper` preset's).
pub const BOARD_SLOTS: [BoardSlot; 5] = [
    BoardSlot {
        range_m: 6.0,
        column: Column::Centre(0.0),
        slant_deg: 0.0,
    },
    BoardSlot {
        range_m: 4.5,
        column: Column::RightEdge,
        slant_deg: 5.0,
    },
    BoardSlot {
        range_m: 5.0,
        column: Column::LeftEdge,
        slant_deg: -10.0,
    },
    BoardSlot {
        range_m: 7.0,
        column: Column::Centre(-0.4),
        slant_deg: 12.0,
    },
    BoardSlot {
        range_m: 8.5,
        column: Column::Centre(0.35),
        slant_deg: -5.0,
    },
];

/// Targets 2 + 3 for the camera near and off-axis, one frame each after the target-1 frames: the image's lower
/// corners, where a rotation and a principal-point shift differ (a rotation δ moves a point by `u·v/f·δ` in `u`
/// and `f·(1 + v²/f²)·δ` in `v`, a shift the same everywhere), so the camera's pitch and yaw part from `cy` and
/// `cx` (docs/placements.md).
pub const NEAR_BOARD_SLOTS: [BoardSlot; 4] = [
    BoardSlot {
        range_m: 4.0,
        column: Column::RightEdge,
        slant_deg: 0.0,
    },
    BoardSlot {
        range_m: 4.0,
        column: Column::LeftEdge,
        slant_deg: 0.0,
    },
    BoardSlot {
        range_m: 4.0,
        column: Column::Centre(0.0),
        slant_deg: -8.0,
    },
    BoardSlot {
        range_m: 4.5,
        column: Column::Centre(-0.45),
        slant_deg: 10.0,
    },
];

/// A centre column moves sideways in steps of this fraction of the half-width …
pub const COLUMN_STEP: f64 = 0.05;
/// … by at most this much, until the aimed lidar sees its V (inward, a lidar yawed out sees little).
pub const MAX_COLUMN_SHIFT: f64 = 0.6;
/// Boards stand this far (horizontal range, metres) in front of the camera.
pub const BOARD_RANGE_M: [f64; 2] = [4.0, 8.5];
/// The board range rule allows for the rounding of the written positions to the millimetre, metres.
const BOARD_RANGE_TOLERANCE_M: f64 = 0.01;
/// An edge slot puts the board's outermost corner this far inside the image (the rule asks
/// [`IMAGE_MARGIN_PX`]; the rest is room for the operator model's draw of the principal point, 5 px 1σ).
pub const BOARD_EDGE_MARGIN_PX: f64 = 40.0;

/// Rule: a target's angular extent stays this far inside its lidar's scan field, degrees.
pub const FIELD_MARGIN_DEG: f64 = 3.0;
/// Rule: nothing stands within this distance of a target's line of sight from its sensor, metres.
pub const LINE_OF_SIGHT_CLEARANCE_M: f64 = 0.5;
/// Rule: two triangles of one frame stand at least this far apart (base midpoints), metres.
pub const MIN_TRIANGLE_SEPARATION_M: f64 = 3.5;
/// Rule: a board's outer corners project at least this far inside the image, pixels.
pub const IMAGE_MARGIN_PX: f64 = 20.0;
/// Rule: every layer meets target 1 at least this high above the ground, metres …
pub const LAYER_MIN_HEIGHT_M: f64 = 0.1;
/// … and at most this fraction of the triangle's height (where its chord is still 0.1·w).
pub const LAYER_MAX_HEIGHT_FRACTION: f64 = 0.9;
/// Rule: at least this many layers meet target 2 …
pub const V_MIN_LAYERS: usize = 2;
/// … this far inside its height (neither the ground's return nor its top edge).
pub const V_LAYER_CLEARANCE_M: f64 = 0.05;
/// Rule (distorted lens): some board centre lies beyond this fraction of the half-width on each side.
pub const DISTORTED_EDGE_REACH: f64 = 0.6;

/// Rounding of the written placements: positions to the millimetre, yaws to 0.01°.
const POSITION_STEP_M: f64 = 1e-3;
const YAW_STEP_DEG: f64 = 1e-2;
/// Footprint segments are sampled at this many points for angular extents and ranges.
const SEGMENT_SAMPLES: usize = 21;
/// Bisection steps of a board's bearing (to far below a millimetre).
const BISECTION_STEPS: usize = 80;
/// A board's bearing from the camera's heading is searched within ± this, degrees.
const MAX_BOARD_BEARING_DEG: f64 = 60.0;

#[derive(Debug, Error)]
pub enum RigError {
    #[error("rig {rig}: {message}")]
    Plan { rig: String, message: String },
    #[error(
        "rig {rig} breaks {n} placement rule(s) (docs/scenario.md, \"Placement rules\"):\n{list}",
        n = violations.len(),
        list = violations.iter().map(|v| format!("  - {v}")).collect::<Vec<_>>().join("\n")
    )]
    Rules {
        rig: String,
        violations: Vec<Violation>,
    },
    #[error("rig {rig}: the generated TOML does not load back: {source}")]
    Load {
        rig: String,
        #[source]
        source: ScenarioError,
    },
    #[error("rig {rig}: the generated TOML loads back as a different scenario (the writer misses a field)")]
    RoundTrip { rig: String },
}

/// One broken placement rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    pub frame: usize,
    /// The target's id (a board's: its own id).
    pub target: Option<u32>,
    /// The rule's short name: `scan_field`, `range`, `layers`, `occlusion`, `separation`, `one_per_sensor`,
    /// `image_margin`, `board_range`, `coverage`, `clutter`, `aim`.
    pub rule: &'static str,
    pub message: String,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.target {
            Some(id) => write!(
                f,
                "frame {} target {}: {}: {}",
                self.frame, id, self.rule, self.message
            ),
            None => write!(f, "frame {}: {}: {}", self.frame, self.rule, self.message),
        }
    }
}

/// A lidar's true pose and model.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarMount {
    /// Comment written above the sensor's table.
    pub comment: &'static str,
    pub translation_m: [f64; 3],
    pub rotation_deg: [f64; 3],
    /// Only `scans_per_frame` and the scan field may differ from [`LidarModel::default`] (the writer's
    /// scope; the round trip checks it).
    pub model: LidarModel,
}

/// A camera's true pose and model.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraMount {
    pub comment: &'static str,
    pub translation_m: [f64; 3],
    pub rotation_deg: [f64; 3],
    /// Lens, pixel pitch, principal point, distortion and samples per pixel; the CCD is the default one.
    pub model: CameraModel,
}

/// A rig to generate a scenario for: its name, what it is, every sensor's truth, and the range factor of its
/// lidar placements.
#[derive(Debug, Clone, PartialEq)]
pub struct RigSpec {
    pub name: &'static str,
    pub description: &'static str,
    /// Lines of the file's header comment: how the rig differs from `paper`.
    pub notes: &'static [&'static str],
    pub lidar_left: LidarMount,
    pub lidar_right: LidarMount,
    pub camera: CameraMount,
    /// Factor on the ranges of the shallow and steep target-1 placements and of the straight-ahead V (the
    /// near placements stay at 3.5 m, the boards at [`BOARD_RANGE_M`] times `board_range_scale`).
    pub range_scale: f64,
    /// Factor on the boards' ranges ([`BOARD_SLOTS`], [`NEAR_BOARD_SLOTS`] and the `board_range` rule): a
    /// short lens brings the boards in, so that each spans about as many pixels as the `paper` lens's do at
    /// [`BOARD_RANGE_M`] (the corners' spread within a board is what separates distance from focal length
    /// and the decentering from the camera's yaw).
    pub board_range_scale: f64,
}

impl RigSpec {
    /// The horizontal range from the camera that this rig's boards stand within, metres.
    pub fn board_range_m(&self) -> [f64; 2] {
        BOARD_RANGE_M.map(|r| r * self.board_range_scale)
    }
}

/// The LUX-like lidar of the generated rigs: [`SCANS_PER_FRAME`] scans per frame, the left-hand scan field
/// (−50° … +35°) or its mirror.
fn lux(right_hand: bool) -> LidarModel {
    let (lo, hi) = if right_hand {
        (-35.0, 50.0)
    } else {
        (-50.0, 35.0)
    };
    LidarModel {
        scans_per_frame: SCANS_PER_FRAME,
        azimuth_min_deg: lo,
        azimuth_max_deg: hi,
        ..LidarModel::default()
    }
}

/// The PAL CCD of the `paper` preset (1/3 inch, 720 × 576, 64 samples per pixel) behind another lens.
fn pal_ccd(focal_mm: f64, distortion: [f64; 5]) -> CameraModel {
    CameraModel {
        focal_mm,
        distortion,
        samples_per_pixel: 64,
        ..CameraModel::default()
    }
}

/// Lidars low on the front bumper, yawed and tilted otherwise than `paper`'s; the windshield camera with a
/// "6 mm" lens that is really 5.91 mm.
pub fn bumper() -> RigSpec {
    RigSpec {
        name: "bumper",
        description: "Lidars low on the front bumper (0.35 m), tilted up on the left; windshield camera, a \"6 mm\" lens that is really 5.91 mm",
        notes: &[
            "Differs from `paper`: lidars 0.35 m high at x 3.86 m, y ±0.71 m (paper: 0.50 m, 3.55 m, ±0.80 m), roll",
            "+1.1°/−0.6°, yaw +35.8°/−38.7°; at 0.35 m the bottom layer of a lidar pitched down by more than ≈ 0.4°",
            "reaches the ground before target 1 at 8–9 m (the layers rule), so the left one is tilted up (−0.35°)",
            "and the right one down by 0.2°. Camera off-centre, rolled the other way, focal length below its marking.",
        ],
        lidar_left: LidarMount {
            comment: "Left-hand lidar low on the bumper, tilted up; the left-hand scan field.",
            translation_m: [3.86, 0.71, 0.35],
            rotation_deg: [1.1, -0.35, 35.83],
            model: lux(false),
        },
        lidar_right: LidarMount {
            comment: "Right-hand lidar low on the bumper, field mirrored.",
            translation_m: [3.86, -0.71, 0.35],
            rotation_deg: [-0.6, 0.2, -38.67],
            model: lux(true),
        },
        camera: CameraMount {
            comment: "CCD behind the windshield, 6 cm left of the centre line; a \"6 mm\" lens that is really 5.91 mm.",
            translation_m: [1.87, 0.06, 1.49],
            rotation_deg: [-0.62, 1.84, -1.27],
            model: pal_ccd(5.91, [0.0; 5]),
        },
        range_scale: 1.0,
        board_range_scale: 1.0,
    }
}

/// Lidars higher on the front corners and pitched down 1.2° / 2.2° (placements at 0.8× the ranges); a roof
/// camera pitched down 5.2° with a "4.5 mm" lens that is really 4.42 mm.
pub fn roof() -> RigSpec {
    RigSpec {
        name: "roof",
        description: "Roof camera pitched down 5.2°, a \"4.5 mm\" lens that is really 4.42 mm; lidars 0.60 m high pitched down 1.2°/2.2°, placements at 0.8× the ranges",
        notes: &[
            "Differs from `paper`: the camera on the roof (x 1.50 m, z 1.96 m, pitch 5.2° down) with a wider lens; the",
            "lidars at 0.60 m on the front corners (x 3.62 m, y ±0.84 m), roll −0.9°/+1.4°, pitch 1.2°/2.2° down,",
            "yaw +39.6°/−33.4°; the lidar placements at 0.8× paper's ranges (the steep right lidar's bottom layer",
            "still meets target 1 above 0.1 m at 6.4 m + the triangle's depth).",
        ],
        lidar_left: LidarMount {
            comment: "Left-hand lidar high on the front corner; the left-hand scan field.",
            translation_m: [3.62, 0.84, 0.60],
            rotation_deg: [-0.9, 1.2, 39.6],
            model: lux(false),
        },
        lidar_right: LidarMount {
            comment: "Right-hand lidar high on the front corner, pitched down 2.2°; field mirrored.",
            translation_m: [3.62, -0.84, 0.60],
            rotation_deg: [1.4, 2.2, -33.4],
            model: lux(true),
        },
        camera: CameraMount {
            comment: "CCD on the roof, pitched down 5.2°; a \"4.5 mm\" lens that is really 4.42 mm.",
            translation_m: [1.50, -0.08, 1.96],
            rotation_deg: [0.45, 5.2, 1.6],
            model: pal_ccd(4.42, [0.0; 5]),
        },
        range_scale: 0.8,
        board_range_scale: 1.0,
    }
}

/// A wide lens with real barrel distortion ("3.5 mm", really 3.62 mm, k1 −0.2, k2 0.05) in the grille, boards
/// out to the image edges and brought in to 0.7× the ranges (at 0.6×, as large as `paper`'s in the image, the
/// right-edge board's V leaves lidar_right's scan field); lidar placements at 1.3× the ranges.
pub fn wide() -> RigSpec {
    RigSpec {
        name: "wide",
        description: "Grille camera with a distorted wide lens (\"3.5 mm\", really 3.62 mm, k1 -0.2, k2 0.05); lidars yawed +37.6°/-41.2°, placements at 1.3× the ranges",
        notes: &[
            "Differs from `paper`: a wide lens with barrel distortion (the operator states it as 0 with σ, the joint",
            "solve estimates it) in the grille at 1.02 m, where the boards' rows fall above and below the image",
            "centre, boards out to the image edges; lidars at x 3.80 m, y ±0.76 m, z 0.55 m, roll +0.4°/−1.3°, pitch",
            "0.7°/0.3° down, yaw +37.6°/−41.2°; the lidar placements at 1.3× paper's ranges (V out to 18.2 m), the",
            "boards at 0.7× theirs (2.8–5.95 m), where the short lens sees them 0.85× as large as paper's at 4–8.5 m.",
        ],
        lidar_left: LidarMount {
            comment: "Left-hand lidar on the front corner; the left-hand scan field.",
            translation_m: [3.80, 0.76, 0.55],
            rotation_deg: [0.4, 0.7, 37.6],
            model: lux(false),
        },
        lidar_right: LidarMount {
            comment: "Right-hand lidar on the front corner, yawed out 41.2°; field mirrored.",
            translation_m: [3.80, -0.76, 0.55],
            rotation_deg: [-1.3, 0.3, -41.2],
            model: lux(true),
        },
        camera: CameraMount {
            comment: "CCD in the grille; a \"3.5 mm\" lens that is really 3.62 mm, barrel distortion k1 = -0.2, k2 = 0.05.",
            translation_m: [3.72, 0.02, 1.02],
            rotation_deg: [0.8, 0.6, -2.1],
            model: pal_ccd(3.62, [-0.2, 0.05, 0.0, 0.0, 0.0]),
        },
        range_scale: 1.3,
        board_range_scale: 0.7,
    }
}

/// Every generated rig: `(file name under assets/scenarios/, spec)`.
pub(crate) fn specs() -> Vec<(&'static str, RigSpec)> {
    vec![
        ("bumper.toml", bumper()),
        ("roof.toml", roof()),
        ("wide.toml", wide()),
    ]
}

/// The committed rigs: `(file name under assets/scenarios/, TOML text with a header comment)`, exactly what
/// `rigcal assets --out assets` writes. Panics with the broken rules if a spec of [`specs`] breaks one (a bug
/// in this file, caught by its tests).
pub fn generated() -> Vec<(&'static str, String)> {
    specs()
        .into_iter()
        .map(|(file, spec)| (file, toml_text(&spec).unwrap_or_else(|e| panic!("{e}"))))
        .collect()
}

/// The `paper-site` preset: `(file name under assets/scenarios/, TOML text)`, exactly what `rigcal assets
/// --out assets` writes — the `paper` preset (rig, targets, placements, every comment) with its four clutter
/// models replaced by the test site (`builtin:site`, [`crate::scene::site`]: parked cars behind and beside
/// the targets, kerbs, lamp posts, a façade, a fence) at the site's origin.
pub fn paper_site() -> (&'static str, String) {
    const PAPER: &str = include_str!("../../assets/scenarios/paper.toml");
    let mut out = vec![
        "# rigcal scenario \"paper-site\" — the `paper` preset in a parking lot of 10⁶ triangles (builtin:site)".to_string(),
        "# Generated by `rigcal assets --out assets` from src/scenario/rigs.rs (paper_site): paper.toml with its".to_string(),
        "# clutter replaced by the test site of src/scene/site.rs. Do not edit; edit paper.toml or the generator.".to_string(),
    ];
    let mut skipping = false;
    // The scenario's own `name` and `description` come before its first table.
    let mut top_level = true;
    for line in PAPER.lines().skip(1) {
        top_level &= !line.starts_with('[');
        if line.starts_with("[[clutter]]") {
            if !skipping {
                out.push("[[clutter]]   # the test site: cars, kerbs, lamp posts, a façade and a fence around the placements".into());
                out.push("model = \"builtin:site\"".into());
                out.push("translation_m = [0.0, 0.0, 0.0]".into());
                out.push(String::new());
            }
            skipping = true;
            continue;
        }
        if skipping && (line.starts_with("[[") || line.starts_with('#')) {
            skipping = false;
        }
        if skipping {
            continue;
        }
        out.push(match line {
            l if top_level && l.starts_with("name = ") => "name = \"paper-site\"".to_string(),
            l if top_level && l.starts_with("description = ") => format!(
                "description = \"The paper preset in a parking lot of parked cars, kerbs, lamp posts, a façade and a fence (10⁶ triangles); {}",
                l.trim_start_matches("description = \"")
            ),
            l => l.to_string(),
        });
    }
    let mut text = out.join("\n");
    text.push('\n');
    ("paper-site.toml", text)
}

/// The scenario of `spec`: the `paper` preset's ground, lighting, targets and clutter, the rig, and the
/// capture plan placed by the rules — checked by [`check`].
pub fn scenario(spec: &RigSpec) -> Result<Scenario, RigError> {
    Ok(plan(spec)?.scenario)
}

/// The TOML file of `spec` (header comment, one comment per placement), checked to load back as
/// [`scenario`]`(spec)`.
fn toml_text(spec: &RigSpec) -> Result<String, RigError> {
    let planned = plan(spec)?;
    let text = write_toml(spec, &planned);
    let again =
        Scenario::from_toml_str(&text, &format!("generated:{}", spec.name)).map_err(|source| {
            RigError::Load {
                rig: spec.name.to_string(),
                source,
            }
        })?;
    if again != planned.scenario {
        return Err(RigError::RoundTrip {
            rig: spec.name.to_string(),
        });
    }
    Ok(text)
}

/// Checks every placement rule on `scenario` (any scenario whose targets name their sensor in `aimed_at`),
/// its boards `board_range_m` (horizontal, metres) from the camera.
pub fn check(scenario: &Scenario, board_range_m: [f64; 2]) -> Result<(), RigError> {
    let violations = violations(scenario, board_range_m);
    if violations.is_empty() {
        Ok(())
    } else {
        Err(RigError::Rules {
            rig: scenario.name.clone(),
            violations,
        })
    }
}

// ---------------------------------------------------------------------------------------------------------
// The plan.

struct Planned {
    scenario: Scenario,
    /// Per frame: its comment and one comment per target.
    comments: Vec<(String, Vec<String>)>,
}

/// A sensor of the rig during planning.
struct Mount {
    name: &'static str,
    vehicle_from_sensor: RigidTransform,
    translation_m: [f64; 3],
    yaw_deg: f64,
    model: LidarModel,
}

impl Mount {
    fn lidar(name: &'static str, m: &LidarMount) -> Self {
        Self {
            name,
            vehicle_from_sensor: pose(m.translation_m, m.rotation_deg),
            translation_m: m.translation_m,
            yaw_deg: m.rotation_deg[2],
            model: m.model.clone(),
        }
    }

    fn xy(&self) -> DVec2 {
        DVec2::new(self.translation_m[0], self.translation_m[1])
    }
}

fn pose(translation_m: [f64; 3], rotation_deg: [f64; 3]) -> RigidTransform {
    PoseDeg {
        translation_m,
        rotation_deg,
    }
    .to_transform()
}

fn round_to(v: f64, step: f64) -> f64 {
    // `+ 0.0` turns −0.0 into 0.0.
    (v / step).round() * step + 0.0
}

fn round_position(p: DVec2) -> [f64; 2] {
    // Divide rather than multiply by the step so 8.715 is the double nearest to 8.715.
    [p.x, p.y].map(|v| (v / POSITION_STEP_M).round() / (1.0 / POSITION_STEP_M) + 0.0)
}

fn round_yaw(deg: f64) -> f64 {
    let wrapped = wrap_deg(deg);
    (wrapped / YAW_STEP_DEG).round() / (1.0 / YAW_STEP_DEG) + 0.0
}

/// An angle in (−180°, 180°].
fn wrap_deg(deg: f64) -> f64 {
    let mut a = deg % 360.0;
    if a <= -180.0 {
        a += 360.0;
    }
    if a > 180.0 {
        a -= 360.0;
    }
    a
}

fn heading_deg(from: DVec2, to: DVec2) -> f64 {
    let d = to - from;
    d.y.atan2(d.x).to_degrees()
}

fn unit(heading_deg: f64) -> DVec2 {
    let (s, c) = heading_deg.to_radians().sin_cos();
    DVec2::new(c, s)
}

/// A triangle for `lidar` at `range_m` and `bearing_deg` (its own frame), its base `angle_deg` from the line
/// of sight (counter-clockwise; the right-hand lidar passes it negated).
fn triangle_for(
    lidar: &Mount,
    id: u32,
    range_m: f64,
    bearing_deg: f64,
    angle_deg: f64,
) -> TargetPlacement {
    let heading = lidar.yaw_deg + bearing_deg;
    let position = lidar.xy() + unit(heading) * range_m;
    TargetPlacement {
        id,
        kind: TargetKind::Triangle,
        position_m: round_position(position),
        yaw_deg: round_yaw(heading + angle_deg),
        aimed_at: Some(lidar.name.to_string()),
        chessboard: None,
    }
}

fn signed(v: f64) -> String {
    if v >= 0.0 {
        format!("+{v}")
    } else {
        format!("{v}")
    }
}

/// Places a group of target-1 placements, one frame per left-hand placement, pairing each with a mirrored
/// right-hand one: of all pairings, the one whose closest pair of triangles stands farthest apart.
fn triangle_group(
    left: &Mount,
    right: &Mount,
    placements: &[(f64, f64)],
    angle_deg: f64,
    label: &str,
) -> Vec<(FrameSpec, String, Vec<String>)> {
    let lefts: Vec<(TargetPlacement, String)> = placements
        .iter()
        .map(|&(r, b)| {
            (
                triangle_for(left, 1, r, b, angle_deg),
                format!(
                    "{r:.1} m at {}° from {}'s axis, {label}",
                    signed(b),
                    left.name
                ),
            )
        })
        .collect();
    let rights: Vec<(TargetPlacement, String)> = placements
        .iter()
        .map(|&(r, b)| {
            (
                triangle_for(right, 2, r, -b, -angle_deg),
                format!(
                    "{r:.1} m at {}° from {}'s axis, {label}",
                    signed(-b),
                    right.name
                ),
            )
        })
        .collect();
    let apart = |a: &TargetPlacement, b: &TargetPlacement| {
        DVec2::from_array(a.position_m).distance(DVec2::from_array(b.position_m))
    };
    let mut best: Option<(f64, Vec<usize>)> = None;
    for perm in permutations(placements.len()) {
        let closest = perm
            .iter()
            .enumerate()
            .map(|(i, &j)| apart(&lefts[i].0, &rights[j].0))
            .fold(f64::INFINITY, f64::min);
        if best.as_ref().is_none_or(|(d, _)| closest > *d) {
            best = Some((closest, perm));
        }
    }
    let perm = best.map(|(_, p)| p).unwrap_or_default();
    perm.iter()
        .enumerate()
        .map(|(i, &j)| {
            (
                FrameSpec {
                    targets: vec![lefts[i].0.clone(), rights[j].0.clone()],
                },
                format!("target 1 for each lidar, {label}"),
                vec![lefts[i].1.clone(), rights[j].1.clone()],
            )
        })
        .collect()
}

/// Every permutation of `0..n` in lexicographic order.
fn permutations(n: usize) -> Vec<Vec<usize>> {
    fn go(prefix: &mut Vec<usize>, n: usize, out: &mut Vec<Vec<usize>>) {
        if prefix.len() == n {
            out.push(prefix.clone());
            return;
        }
        for k in 0..n {
            if !prefix.contains(&k) {
                prefix.push(k);
                go(prefix, n, out);
                prefix.pop();
            }
        }
    }
    let mut out = Vec::new();
    go(&mut Vec::new(), n, &mut out);
    out
}

/// The V straight ahead of `lidar` (apex on the line through it parallel to the vehicle x axis), facing back.
fn v_ahead(lidar: &Mount, id: u32, range_m: f64, jitter_deg: f64) -> TargetPlacement {
    TargetPlacement {
        id,
        kind: TargetKind::VCorner,
        position_m: round_position(lidar.xy() + DVec2::new(range_m, 0.0)),
        yaw_deg: round_to(180.0 + jitter_deg, YAW_STEP_DEG),
        aimed_at: Some(lidar.name.to_string()),
        chessboard: None,
    }
}

/// The bearing of a vehicle point in `lidar`'s own frame, degrees (the point taken at the lidar's height).
pub(super) fn bearing_in(lidar: &RigidTransform, p: DVec2) -> f64 {
    let q = lidar
        .inverse()
        .transform_point(DVec3::new(p.x, p.y, lidar.translation.z));
    q.y.atan2(q.x).to_degrees()
}

/// The outer corners of a board centred `centre_height_m` above `position` facing `yaw_deg`, vehicle frame.
pub(super) fn board_outer_corners(
    c: &ChessboardTarget,
    ground_m: f64,
    position: [f64; 2],
    yaw_deg: f64,
) -> [DVec3; 4] {
    let [w, h] = c.size_m();
    let pose = board_pose(c, ground_m, position, yaw_deg);
    [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
        .map(|(sy, sz)| pose.transform_point(DVec3::new(0.0, sy * w / 2.0, sz * h / 2.0)))
}

fn board_pose(
    c: &ChessboardTarget,
    ground_m: f64,
    position: [f64; 2],
    yaw_deg: f64,
) -> RigidTransform {
    RigidTransform::from_rpy(
        DVec3::new(position[0], position[1], ground_m + c.centre_height_m),
        0.0,
        0.0,
        yaw_deg.to_radians(),
    )
}

/// Solves `f(β) = target` for a decreasing `f` on `[lo, hi]` by bisection; `None` when not bracketed.
fn solve_decreasing(f: impl Fn(f64) -> Option<f64>, target: f64, lo: f64, hi: f64) -> Option<f64> {
    let (mut lo, mut hi) = (lo, hi);
    if !(f(lo)? >= target && f(hi)? <= target) {
        return None;
    }
    for _ in 0..BISECTION_STEPS {
        let mid = 0.5 * (lo + hi);
        if f(mid)? >= target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

struct BoardFrame {
    v: TargetPlacement,
    comment: String,
}

/// Places one V + chessboard: the board's bearing from the camera solved for its column, the V aimed at the
/// lidar that sees it nearer its axis and turned towards it. A centre column whose V that lidar does not see
/// inside its scan field (with [`FIELD_MARGIN_DEG`]) moves sideways in steps of [`COLUMN_STEP`] of the
/// half-width, the smallest move first, up to [`MAX_COLUMN_SHIFT`].
fn board_frame(
    spec: &RigSpec,
    dims: &TargetDimensions,
    ground_m: f64,
    lidars: &[Mount; 2],
    slot: &BoardSlot,
) -> Result<BoardFrame, RigError> {
    let cam = &spec.camera;
    let range_m = slot.range_m * spec.board_range_scale;
    let vehicle_from_camera = pose(cam.translation_m, cam.rotation_deg);
    let intrinsics = Intrinsics::from_model(&cam.model);
    let cam_xy = DVec2::new(cam.translation_m[0], cam.translation_m[1]);
    let cam_yaw = cam.rotation_deg[2];
    let (w, cx) = (
        f64::from(cam.model.width_px),
        cam.model.principal_point_px[0],
    );
    // The board at bearing β (from the camera's heading), facing the camera turned by the slant.
    let place = |beta: f64| -> ([f64; 2], f64) {
        let p = cam_xy + unit(cam_yaw + beta) * range_m;
        let yaw = heading_deg(p, cam_xy) + slot.slant_deg;
        ([p.x, p.y], yaw)
    };
    let corner_us = |beta: f64| -> Option<Vec<f64>> {
        let (p, yaw) = place(beta);
        board_outer_corners(&dims.chessboard, ground_m, p, yaw)
            .iter()
            .map(|c| {
                intrinsics
                    .project_vehicle(&vehicle_from_camera, *c)
                    .map(|uv| uv[0])
            })
            .collect()
    };
    let centre_u = |beta: f64| -> Option<f64> {
        let (p, _) = place(beta);
        intrinsics
            .project_vehicle(
                &vehicle_from_camera,
                DVec3::new(p[0], p[1], ground_m + dims.chessboard.centre_height_m),
            )
            .map(|uv| uv[0])
    };
    let m = MAX_BOARD_BEARING_DEG;
    let candidates: Vec<(Option<f64>, String)> = match slot.column {
        Column::Centre(fraction) => {
            let steps = (MAX_COLUMN_SHIFT / COLUMN_STEP).round() as i32;
            (0..=2 * steps)
                .map(|i| {
                    let k = (i + 1) / 2 * if i % 2 == 1 { 1 } else { -1 };
                    fraction + f64::from(k) * COLUMN_STEP
                })
                .map(|f| {
                    (
                        solve_decreasing(centre_u, cx + f * w / 2.0, -m, m),
                        format!("centre at {:+.0} % of the half-width", f * 100.0),
                    )
                })
                .collect()
        }
        Column::LeftEdge => vec![(
            solve_decreasing(
                |b| corner_us(b).map(|us| us.into_iter().fold(f64::INFINITY, f64::min)),
                -0.5 + BOARD_EDGE_MARGIN_PX,
                0.0,
                m,
            ),
            format!("{BOARD_EDGE_MARGIN_PX:.0} px from the left image edge"),
        )],
        Column::RightEdge => vec![(
            solve_decreasing(
                |b| corner_us(b).map(|us| us.into_iter().fold(f64::NEG_INFINITY, f64::max)),
                w - 0.5 - BOARD_EDGE_MARGIN_PX,
                -m,
                0.0,
            ),
            format!("{BOARD_EDGE_MARGIN_PX:.0} px from the right image edge"),
        )],
    };
    let mut tried = Vec::new();
    for (beta, where_) in candidates {
        let Some(beta) = beta else {
            tried.push(format!("{where_}: no bearing within ±{m}°"));
            continue;
        };
        let (p, _) = place(beta);
        let position = round_position(DVec2::from_array(p));
        let apex = DVec2::from_array(position);
        let board_yaw = round_yaw(heading_deg(apex, cam_xy) + slot.slant_deg);
        // The lidar that sees the V nearer its axis.
        let (a, b) = (&lidars[0], &lidars[1]);
        let aimed = if bearing_in(&a.vehicle_from_sensor, apex).abs()
            <= bearing_in(&b.vehicle_from_sensor, apex).abs()
        {
            a
        } else {
            b
        };
        let v = TargetPlacement {
            id: 1,
            kind: TargetKind::VCorner,
            position_m: position,
            yaw_deg: round_yaw(heading_deg(apex, aimed.xy())),
            aimed_at: Some(aimed.name.to_string()),
            chessboard: Some(ChessboardMount {
                id: 2,
                yaw_deg: board_yaw,
            }),
        };
        let (lo, hi) = field_extent(&aimed.vehicle_from_sensor, &footprint(&v, dims));
        if lo < aimed.model.azimuth_min_deg + FIELD_MARGIN_DEG
            || hi > aimed.model.azimuth_max_deg - FIELD_MARGIN_DEG
        {
            tried.push(format!(
                "{where_}: the V spans {lo:.1}° … {hi:.1}° in {}'s frame",
                aimed.name
            ));
            continue;
        }
        let comment = format!(
            "targets 2 + 3 for the camera: {} m ahead, {where_}, board slanted {}° from facing it; V seen by {}",
            round_range(range_m),
            signed(slot.slant_deg),
            aimed.name
        );
        return Ok(BoardFrame { v, comment });
    }
    Err(RigError::Plan {
        rig: spec.name.to_string(),
        message: format!(
            "no column puts a board {} m from the camera with its V inside a lidar's scan field ({})",
            round_range(range_m),
            tried.join("; ")
        ),
    })
}

/// A board range as the comments write it: to the centimetre.
fn round_range(r: f64) -> f64 {
    (r * 100.0).round() / 100.0
}

/// The bearings a footprint spans in a lidar's frame, degrees.
fn field_extent(lidar: &RigidTransform, footprint: &[Segment]) -> (f64, f64) {
    samples(footprint)
        .iter()
        .map(|p| bearing_in(lidar, *p))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), b| {
            (lo.min(b), hi.max(b))
        })
}

/// The target dimensions of the `paper` preset.
pub fn paper_targets() -> TargetDimensions {
    TargetDimensions {
        triangle: TriangleTarget {
            base_m: 2.0,
            height_m: 2.0,
            nir_reflectivity: 0.85,
            base_color: [0.8, 0.8, 0.78],
        },
        v_corner: VCornerTarget {
            face_width_m: 1.0,
            height_m: 0.65,
            opening_deg: 90.0,
            nir_reflectivity: 0.85,
            base_color: [0.75, 0.75, 0.72],
        },
        chessboard: ChessboardTarget {
            inner_corners: [7, 5],
            square_m: 0.1,
            margin_m: 0.05,
            centre_height_m: 1.025,
            nir_reflectivity_white: 0.8,
            nir_reflectivity_black: 0.06,
        },
    }
}

/// The clutter of the `paper` preset: a building wall ahead, two poles, a parked box-car.
fn paper_clutter() -> Vec<Clutter> {
    let c = |model: &str, t: [f64; 3], yaw: f64| Clutter {
        model: model.to_string(),
        translation_m: t,
        rotation_deg: [0.0, 0.0, yaw],
        nir_reflectivity: None,
    };
    vec![
        c("builtin:wall", [32.0, 2.0, 0.0], 180.0),
        c("builtin:pole", [13.0, 6.5, 0.0], 0.0),
        c("builtin:pole", [17.0, -7.5, 0.0], 0.0),
        c("builtin:boxcar", [21.0, -10.5, 0.0], 75.0),
    ]
}

fn plan(spec: &RigSpec) -> Result<Planned, RigError> {
    let plan_error = |message: String| RigError::Plan {
        rig: spec.name.to_string(),
        message,
    };
    if !(spec.range_scale.is_finite() && spec.range_scale > 0.0) {
        return Err(plan_error(format!(
            "range_scale must be a positive number (got {})",
            spec.range_scale
        )));
    }
    let ground = Ground {
        height_m: 0.0,
        extent_m: 120.0,
        nir_reflectivity: 0.25,
        base_color: [0.16, 0.155, 0.15],
    };
    let lighting = Lighting {
        sun_azimuth_deg: 150.0,
        sun_elevation_deg: 38.0,
        sun_irradiance: 1.0,
        sky_irradiance: 0.35,
    };
    let targets = paper_targets();
    let lidar_sensor = |name: &str, m: &LidarMount| SensorSpec {
        name: name.to_string(),
        kind: SensorKind::Lidar,
        translation_m: m.translation_m,
        rotation_deg: m.rotation_deg,
        lidar: Some(m.model.clone()),
        camera: None,
        nominal: None,
    };
    let sensors = vec![
        lidar_sensor(LIDAR_LEFT, &spec.lidar_left),
        lidar_sensor(LIDAR_RIGHT, &spec.lidar_right),
        SensorSpec {
            name: CAMERA.to_string(),
            kind: SensorKind::Camera,
            translation_m: spec.camera.translation_m,
            rotation_deg: spec.camera.rotation_deg,
            lidar: None,
            camera: Some(spec.camera.model.clone()),
            nominal: None,
        },
    ];
    let left = Mount::lidar(LIDAR_LEFT, &spec.lidar_left);
    let right = Mount::lidar(LIDAR_RIGHT, &spec.lidar_right);
    let k = spec.range_scale;
    let scaled =
        |p: &[(f64, f64)]| -> Vec<(f64, f64)> { p.iter().map(|&(r, b)| (r * k, b)).collect() };

    let mut frames: Vec<(FrameSpec, String, Vec<String>)> = Vec::new();
    frames.extend(triangle_group(
        &left,
        &right,
        &scaled(&SHALLOW_PLACEMENTS),
        SHALLOW_TO_LINE_OF_SIGHT_DEG,
        "shallow (15° to the line of sight)",
    ));
    for [(rl, jl), (rr, jr)] in V_AHEAD {
        let (rl, rr) = (rl * k, rr * k);
        frames.push((
            FrameSpec {
                targets: vec![v_ahead(&left, 1, rl, jl), v_ahead(&right, 2, rr, jr)],
            },
            "target 2 straight ahead (parallel to the vehicle x axis) of each lidar".to_string(),
            vec![
                format!("{rl:.1} m ahead of {}", left.name),
                format!("{rr:.1} m ahead of {}", right.name),
            ],
        ));
    }
    let lidars = [left, right];
    let board_frames = |slots: &[BoardSlot]| -> Result<Vec<_>, RigError> {
        slots
            .iter()
            .map(|slot| {
                let b = board_frame(spec, &targets, ground.height_m, &lidars, slot)?;
                Ok((
                    FrameSpec { targets: vec![b.v] },
                    b.comment,
                    vec![String::new()],
                ))
            })
            .collect()
    };
    frames.extend(board_frames(&BOARD_SLOTS)?);
    let near_boards = board_frames(&NEAR_BOARD_SLOTS)?;
    let [left, right] = &lidars;
    frames.extend(triangle_group(
        left,
        right,
        &scaled(&STEEP_PLACEMENTS),
        STEEP_TO_LINE_OF_SIGHT_DEG,
        "steep (60° to the line of sight)",
    ));
    frames.extend(triangle_group(
        left,
        right,
        &NEAR_PLACEMENTS,
        STEEP_TO_LINE_OF_SIGHT_DEG,
        "near and steep",
    ));
    frames.extend(triangle_group(
        left,
        right,
        &MIDDLE_PLACEMENTS,
        STEEP_TO_LINE_OF_SIGHT_DEG,
        "steep, middle range",
    ));
    frames.extend(near_boards);

    let scenario = Scenario {
        name: spec.name.to_string(),
        description: spec.description.to_string(),
        ground,
        lighting,
        sensors,
        operator: OperatorModel::default(),
        targets,
        clutter: paper_clutter(),
        frames: frames.iter().map(|f| f.0.clone()).collect(),
    };
    check(&scenario, spec.board_range_m())?;
    Ok(Planned {
        scenario,
        comments: frames.into_iter().map(|(_, c, t)| (c, t)).collect(),
    })
}

// ---------------------------------------------------------------------------------------------------------
// The rules.

/// A horizontal segment of a footprint, vehicle frame.
pub(super) type Segment = (DVec2, DVec2);

/// The target's footprint on the ground: the triangle's base, the V's two faces.
pub(super) fn footprint(t: &TargetPlacement, dims: &TargetDimensions) -> Vec<Segment> {
    let p = DVec2::from_array(t.position_m);
    let yaw = t.yaw_deg.to_radians();
    let rotate = |v: DVec2| {
        DVec2::new(
            v.x * yaw.cos() - v.y * yaw.sin(),
            v.x * yaw.sin() + v.y * yaw.cos(),
        )
    };
    match t.kind {
        TargetKind::Triangle => {
            let half = rotate(DVec2::new(dims.triangle.base_m / 2.0, 0.0));
            vec![(p - half, p + half)]
        }
        TargetKind::VCorner => v_corner_face_directions(&dims.v_corner)
            .iter()
            .map(|d| {
                (
                    p,
                    p + rotate(DVec2::new(d.x, d.y)) * dims.v_corner.face_width_m,
                )
            })
            .collect(),
        TargetKind::Chessboard => Vec::new(),
    }
}

pub(super) fn samples(segments: &[Segment]) -> Vec<DVec2> {
    segments
        .iter()
        .flat_map(|&(a, b)| {
            (0..SEGMENT_SAMPLES).map(move |i| a.lerp(b, i as f64 / (SEGMENT_SAMPLES - 1) as f64))
        })
        .collect()
}

fn point_segment_distance(p: DVec2, (a, b): Segment) -> f64 {
    let ab = b - a;
    let len2 = ab.length_squared();
    if len2 == 0.0 {
        return p.distance(a);
    }
    let t = ((p - a).dot(ab) / len2).clamp(0.0, 1.0);
    p.distance(a + ab * t)
}

fn segment_distance(s: Segment, r: Segment) -> f64 {
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let (a, b) = s;
    let (c, d) = r;
    let (o1, o2) = (cross(a, b, c), cross(a, b, d));
    let (o3, o4) = (cross(c, d, a), cross(c, d, b));
    if o1 * o2 < 0.0 && o3 * o4 < 0.0 {
        return 0.0;
    }
    point_segment_distance(a, r)
        .min(point_segment_distance(b, r))
        .min(point_segment_distance(c, s))
        .min(point_segment_distance(d, s))
}

fn min_distance(a: &[Segment], b: &[Segment]) -> f64 {
    a.iter()
        .flat_map(|&s| b.iter().map(move |&r| segment_distance(s, r)))
        .fold(f64::INFINITY, f64::min)
}

/// The footprint of a builtin clutter model (`src/scene/models.rs`), vehicle frame; `None` for a glTF file.
fn clutter_footprint(c: &Clutter) -> Option<(String, Vec<Segment>)> {
    let rect = |x0: f64, y0: f64, x1: f64, y1: f64| {
        let p = [
            DVec2::new(x0, y0),
            DVec2::new(x1, y0),
            DVec2::new(x1, y1),
            DVec2::new(x0, y1),
        ];
        (0..4).map(|i| (p[i], p[(i + 1) % 4])).collect::<Vec<_>>()
    };
    let name = c.model.strip_prefix("builtin:")?;
    let local = match name {
        _ if crate::scene::site::builtin_site_triangles(name).is_some() => {
            crate::scene::site::site_footprints()
                .into_iter()
                .flat_map(|(lo, hi)| rect(lo.x, lo.y, hi.x, hi.y))
                .collect()
        }
        "wall" => rect(-0.3, -12.0, 0.0, 12.0),
        "pole" => vec![(DVec2::ZERO, DVec2::ZERO)],
        "boxcar" => rect(-2.2, -0.9, 2.2, 0.9),
        _ => return None,
    };
    let t = c.vehicle_from_model();
    let to_vehicle = |v: DVec2| {
        let q = t.transform_point(DVec3::new(v.x, v.y, 0.0));
        DVec2::new(q.x, q.y)
    };
    Some((
        c.model.clone(),
        local
            .into_iter()
            .map(|(a, b)| (to_vehicle(a), to_vehicle(b)))
            .collect(),
    ))
}

/// The height above the ground at which a beam of `lidar` at `azimuth_deg` / `elevation_deg` (its frame)
/// reaches the horizontal distance of `at` from the lidar (or meets the vertical plane through `at` with the
/// horizontal `normal`, when given).
pub(super) fn beam_height(
    lidar: &RigidTransform,
    azimuth_deg: f64,
    elevation_deg: f64,
    at: DVec2,
    plane_normal: Option<DVec2>,
    ground_m: f64,
) -> Option<f64> {
    let d = lidar.transform_vector(beam_direction(
        azimuth_deg.to_radians(),
        elevation_deg.to_radians(),
    ));
    let o = lidar.translation;
    let t = match plane_normal {
        Some(n) => {
            let denom = n.x * d.x + n.y * d.y;
            if denom.abs() < 1e-9 {
                return None;
            }
            (n.x * (at.x - o.x) + n.y * (at.y - o.y)) / denom
        }
        None => (at - DVec2::new(o.x, o.y)).length() / d.x.hypot(d.y),
    };
    (t > 0.0).then_some(o.z + t * d.z - ground_m)
}

/// Every broken placement rule of `s`, frame by frame.
// Long: one block per placement rule of docs/scenario.md, in the doc's order, sharing the frame's geometry.
pub fn violations(s: &Scenario, board_range_m: [f64; 2]) -> Vec<Violation> {
    let dims = &s.targets;
    let ground = s.ground.height_m;
    let clutter: Vec<(String, Vec<Segment>)> =
        s.clutter.iter().filter_map(clutter_footprint).collect();
    let mut out = Vec::new();
    for (f, frame) in s.frames.iter().enumerate() {
        let mut v = |target: Option<u32>, rule: &'static str, message: String| {
            out.push(Violation {
                frame: f,
                target,
                rule,
                message,
            })
        };
        // Every target with its aimed lidar and line of sight.
        let mut seen: Vec<(u32, &str)> = Vec::new();
        let mut sights: Vec<(u32, Segment)> = Vec::new();
        for t in &frame.targets {
            let id = Some(t.id);
            let foot = footprint(t, dims);
            let Some(aim) = t.aimed_at.as_deref() else {
                v(id, "aim", "names no sensor in `aimed_at`".into());
                continue;
            };
            if let Some((other, _)) = seen.iter().find(|(_, a)| *a == aim) {
                v(
                    id,
                    "one_per_sensor",
                    format!("target {other} of this frame is aimed at {aim} too"),
                );
            }
            seen.push((t.id, aim));
            let Some((sensor, model)) = s.lidars().find(|(spec, _)| spec.name == aim) else {
                v(
                    id,
                    "aim",
                    format!("`aimed_at` = {aim:?} is no lidar of the rig"),
                );
                continue;
            };
            let lidar = sensor.vehicle_from_sensor();
            let origin = DVec2::new(lidar.translation.x, lidar.translation.y);
            let reference = DVec2::from_array(t.position_m);
            sights.push((t.id, (origin, reference)));
            // Scan field and range.
            let pts = samples(&foot);
            let (lo, hi) = field_extent(&lidar, &foot);
            if lo < model.azimuth_min_deg + FIELD_MARGIN_DEG
                || hi > model.azimuth_max_deg - FIELD_MARGIN_DEG
            {
                v(
                    id,
                    "scan_field",
                    format!(
                        "spans {lo:.2}° … {hi:.2}° in {aim}'s frame, outside its field {} … {} less {FIELD_MARGIN_DEG}°",
                        model.azimuth_min_deg, model.azimuth_max_deg
                    ),
                );
            }
            let top = match t.kind {
                TargetKind::Triangle => dims.triangle.height_m,
                _ => dims.v_corner.height_m,
            };
            let ranges: Vec<f64> = pts
                .iter()
                .flat_map(|p| {
                    [ground, ground + top]
                        .map(|z| DVec3::new(p.x, p.y, z).distance(lidar.translation))
                })
                .collect();
            let near = ranges.iter().copied().fold(f64::INFINITY, f64::min);
            let far = ranges.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if near < model.min_range_m || far > model.max_range_m {
                v(
                    id,
                    "range",
                    format!(
                        "at {near:.2} … {far:.2} m from {aim}, outside its range {} … {} m",
                        model.min_range_m, model.max_range_m
                    ),
                );
            }
            // The layers across the target.
            match t.kind {
                TargetKind::Triangle => {
                    let (a, b) = foot[0];
                    let normal = (b - a).perp().normalize();
                    let h = dims.triangle.height_m;
                    let (min_h, max_h) = (LAYER_MIN_HEIGHT_M, LAYER_MAX_HEIGHT_FRACTION * h);
                    for end in [a, b] {
                        let az = bearing_in(&lidar, end);
                        for (layer, e) in model.layers_elevation_deg.iter().enumerate() {
                            match beam_height(&lidar, az, *e, end, Some(normal), ground) {
                                Some(z) if (min_h..=max_h).contains(&z) => {}
                                Some(z) => v(
                                    id,
                                    "layers",
                                    format!(
                                        "{aim}'s layer {layer} ({e}°) meets the triangle {z:.3} m high at the bearing {az:.2}° of a base corner, outside {min_h} … {max_h} m"
                                    ),
                                ),
                                None => v(
                                    id,
                                    "layers",
                                    format!("{aim}'s layer {layer} does not meet the triangle's plane"),
                                ),
                            }
                        }
                    }
                }
                TargetKind::VCorner => {
                    let az = bearing_in(&lidar, reference);
                    let h = dims.v_corner.height_m;
                    let heights: Vec<f64> = model
                        .layers_elevation_deg
                        .iter()
                        .filter_map(|e| beam_height(&lidar, az, *e, reference, None, ground))
                        .collect();
                    let on = heights
                        .iter()
                        .filter(|z| (V_LAYER_CLEARANCE_M..=h - V_LAYER_CLEARANCE_M).contains(*z))
                        .count();
                    if on < V_MIN_LAYERS {
                        v(
                            id,
                            "layers",
                            format!(
                                "only {on} of {aim}'s layers meet the V's apex between {V_LAYER_CLEARANCE_M} and {:.2} m (heights {:?} m), fewer than {V_MIN_LAYERS}",
                                h - V_LAYER_CLEARANCE_M,
                                heights.iter().map(|z| (z * 1000.0).round() / 1000.0).collect::<Vec<_>>()
                            ),
                        );
                    }
                }
                TargetKind::Chessboard => {}
            }
            // Clear of the clutter.
            for (name, c) in &clutter {
                let d = min_distance(&foot, c).min(min_distance(&[(origin, reference)], c));
                if d < LINE_OF_SIGHT_CLEARANCE_M {
                    v(
                        id,
                        "clutter",
                        format!("{name} stands {d:.2} m from the target or its line of sight from {aim}"),
                    );
                }
            }
            // The board for every camera.
            if let Some(board) = &t.chessboard {
                check_board(s, t, board, board_range_m, &mut v);
            }
        }
        // Occlusion: nothing within the clearance of a target's line of sight.
        for (id, sight) in &sights {
            for other in frame.targets.iter().filter(|o| o.id != *id) {
                let d = min_distance(&[*sight], &footprint(other, dims));
                if d < LINE_OF_SIGHT_CLEARANCE_M {
                    v(
                        Some(*id),
                        "occlusion",
                        format!(
                            "target {} stands {d:.2} m from this target's line of sight (less than {LINE_OF_SIGHT_CLEARANCE_M} m)",
                            other.id
                        ),
                    );
                }
            }
        }
        // Two triangles of one frame stand apart.
        let triangles: Vec<&TargetPlacement> = frame
            .targets
            .iter()
            .filter(|t| t.kind == TargetKind::Triangle)
            .collect();
        for (i, a) in triangles.iter().enumerate() {
            for b in &triangles[i + 1..] {
                let d = DVec2::from_array(a.position_m).distance(DVec2::from_array(b.position_m));
                if d < MIN_TRIANGLE_SEPARATION_M {
                    v(
                        Some(a.id),
                        "separation",
                        format!(
                            "stands {d:.2} m from triangle {} (less than {MIN_TRIANGLE_SEPARATION_M} m)",
                            b.id
                        ),
                    );
                }
            }
        }
    }
    check_coverage(s, board_range_m, &mut out);
    out
}

/// A board's outer corners inside every camera's image with the margin, and its range from the camera.
fn check_board(
    s: &Scenario,
    t: &TargetPlacement,
    board: &ChessboardMount,
    board_range_m: [f64; 2],
    v: &mut impl FnMut(Option<u32>, &'static str, String),
) {
    let c = &s.targets.chessboard;
    for (cam, model) in s.cameras() {
        let vehicle_from_camera = cam.vehicle_from_sensor();
        let k = Intrinsics::from_model(model);
        let (w, h) = (f64::from(model.width_px), f64::from(model.height_px));
        let range = DVec2::from_array(t.position_m)
            .distance(DVec2::new(cam.translation_m[0], cam.translation_m[1]));
        let allowed =
            board_range_m[0] - BOARD_RANGE_TOLERANCE_M..=board_range_m[1] + BOARD_RANGE_TOLERANCE_M;
        if !allowed.contains(&range) {
            v(
                Some(board.id),
                "board_range",
                format!(
                    "stands {range:.2} m from {}, outside {} … {} m",
                    cam.name, board_range_m[0], board_range_m[1]
                ),
            );
        }
        for corner in board_outer_corners(c, s.ground.height_m, t.position_m, board.yaw_deg) {
            let inside = k
                .project_vehicle(&vehicle_from_camera, corner)
                .filter(|[u, vv]| {
                    *u >= -0.5 + IMAGE_MARGIN_PX
                        && *u <= w - 0.5 - IMAGE_MARGIN_PX
                        && *vv >= -0.5 + IMAGE_MARGIN_PX
                        && *vv <= h - 0.5 - IMAGE_MARGIN_PX
                });
            if inside.is_none() {
                let at = k
                    .project_vehicle(&vehicle_from_camera, corner)
                    .map_or("behind the camera".to_string(), |[u, vv]| {
                        format!("at ({u:.1}, {vv:.1}) px")
                    });
                v(
                    Some(board.id),
                    "image_margin",
                    format!(
                        "an outer corner projects {at} in {}, not {IMAGE_MARGIN_PX} px inside its {w}×{h} image",
                        cam.name
                    ),
                );
            }
        }
    }
}

/// A distorted lens sees boards towards its image edges: a board centre beyond [`DISTORTED_EDGE_REACH`] of the
/// half-width on each side, and inner corners above and below the image centre where a board can reach there.
fn check_coverage(s: &Scenario, board_range_m: [f64; 2], out: &mut Vec<Violation>) {
    let c = &s.targets.chessboard;
    let ground = s.ground.height_m;
    let boards: Vec<([f64; 2], f64, usize)> =
        s.frames
            .iter()
            .enumerate()
            .flat_map(|(f, frame)| {
                frame.targets.iter().filter_map(move |t| {
                    t.chessboard.as_ref().map(|b| (t.position_m, b.yaw_deg, f))
                })
            })
            .collect();
    let last = s.frames.len().saturating_sub(1);
    for (cam, model) in s.cameras() {
        if model.distortion.iter().all(|k| *k == 0.0) {
            continue;
        }
        let vehicle_from_camera = cam.vehicle_from_sensor();
        let k = Intrinsics::from_model(model);
        let (cx, cy) = (model.principal_point_px[0], model.principal_point_px[1]);
        let half = f64::from(model.width_px) / 2.0;
        let project = |p: DVec3| k.project_vehicle(&vehicle_from_camera, p);
        let inner = |position: [f64; 2], yaw: f64| -> Vec<[f64; 2]> {
            let pose = board_pose(c, ground, position, yaw);
            chessboard_inner_corners(c)
                .iter()
                .filter_map(|q| project(pose.transform_point(*q)))
                .collect()
        };
        let centres: Vec<f64> = boards
            .iter()
            .filter_map(|(p, _, _)| project(DVec3::new(p[0], p[1], ground + c.centre_height_m)))
            .map(|uv| uv[0])
            .collect();
        let mut fail = |message: String| {
            out.push(Violation {
                frame: last,
                target: None,
                rule: "coverage",
                message,
            })
        };
        if !centres
            .iter()
            .any(|u| *u < cx - DISTORTED_EDGE_REACH * half)
        {
            fail(format!(
                "{} has distortion but no board centre lies beyond {:.0} % of the half-width left of the centre",
                cam.name,
                DISTORTED_EDGE_REACH * 100.0
            ));
        }
        if !centres
            .iter()
            .any(|u| *u > cx + DISTORTED_EDGE_REACH * half)
        {
            fail(format!(
                "{} has distortion but no board centre lies beyond {:.0} % of the half-width right of the centre",
                cam.name,
                DISTORTED_EDGE_REACH * 100.0
            ));
        }
        // Where can a board's rows reach: a board facing the camera straight ahead at the far and near range.
        let cam_xy = DVec2::new(cam.translation_m[0], cam.translation_m[1]);
        let ahead = |r: f64| {
            let p = cam_xy + unit(cam.rotation_deg[2]) * r;
            inner([p.x, p.y], heading_deg(p, cam_xy))
        };
        let rows: Vec<f64> = boards
            .iter()
            .flat_map(|(p, yaw, _)| inner(*p, *yaw))
            .map(|uv| uv[1])
            .collect();
        let can_above = ahead(board_range_m[1]).iter().any(|uv| uv[1] < cy);
        let can_below = ahead(board_range_m[0]).iter().any(|uv| uv[1] > cy);
        if can_above && !rows.iter().any(|v| *v < cy) {
            fail(format!(
                "{} has distortion and a board can reach above the image centre, but no board's inner corner does",
                cam.name
            ));
        }
        if can_below && !rows.iter().any(|v| *v > cy) {
            fail(format!(
                "{} has distortion and a board can reach below the image centre, but no board's inner corner does",
                cam.name
            ));
        }
    }
}

// ---------------------------------------------------------------------------------------------------------
// The TOML writer.

/// A float as TOML writes it back exactly (Rust's shortest round-trip form, always with a point or exponent).
fn num(v: f64) -> String {
    format!("{:?}", v + 0.0)
}

fn nums(vs: &[f64]) -> String {
    format!(
        "[{}]",
        vs.iter().map(|v| num(*v)).collect::<Vec<_>>().join(", ")
    )
}

fn colour(c: [f32; 3]) -> String {
    format!("[{:?}, {:?}, {:?}]", c[0], c[1], c[2])
}

fn quoted(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

// Long: the generated TOML's sections in file order, one `push_str` run each.
fn write_toml(spec: &RigSpec, p: &Planned) -> String {
    let s = &p.scenario;
    let mut o: Vec<String> = Vec::new();
    let mut push = |line: String| o.push(line);
    push(format!(
        "# rigcal scenario {} — {}",
        quoted(&s.name),
        s.description
    ));
    push(
        "# GENERATED by `rigcal assets --out assets` from src/scenario/rigs.rs (the placement rules of".into(),
    );
    push(
        "# docs/scenario.md); edit the rig there, not here. A test fails while this file is stale."
            .into(),
    );
    for n in spec.notes {
        push(format!("# {n}"));
    }
    push("# Schema: docs/scenario.md. Vehicle frame DIN 70000 (x forward, y left, z up, origin rear-axle centre on the ground).".into());
    push("# Poses are vehicle_from_sensor: translation_m [x, y, z], rotation_deg [roll, pitch, yaw], R = Rz(yaw)·Ry(pitch)·Rx(roll).".into());
    push(format!("name = {}", quoted(&s.name)));
    push(format!("description = {}", quoted(&s.description)));
    push(String::new());
    let g = &s.ground;
    push("[ground]".into());
    push(format!("height_m = {}", num(g.height_m)));
    push(format!("extent_m = {}", num(g.extent_m)));
    push(format!("nir_reflectivity = {}", num(g.nir_reflectivity)));
    push(format!("base_color = {}", colour(g.base_color)));
    push(String::new());
    let l = &s.lighting;
    push("[lighting]".into());
    push(format!("sun_azimuth_deg = {}", num(l.sun_azimuth_deg)));
    push(format!("sun_elevation_deg = {}", num(l.sun_elevation_deg)));
    push(format!("sun_irradiance = {}", num(l.sun_irradiance)));
    push(format!("sky_irradiance = {}", num(l.sky_irradiance)));
    let comments = [
        spec.lidar_left.comment,
        spec.lidar_right.comment,
        spec.camera.comment,
    ];
    for (sensor, comment) in s.sensors.iter().zip(comments) {
        push(String::new());
        push(format!("# {comment}"));
        push("[[sensors]]".into());
        push(format!("name = {}", quoted(&sensor.name)));
        push(format!("kind = {}", quoted(sensor.kind.as_str())));
        push(format!("translation_m = {}", nums(&sensor.translation_m)));
        push(format!("rotation_deg = {}", nums(&sensor.rotation_deg)));
        if let Some(m) = &sensor.lidar {
            push("[sensors.lidar]".into());
            push(format!(
                "scans_per_frame = {}   # 32 s of a static target at the LUX's 12.5 Hz; the solver averages them",
                m.scans_per_frame
            ));
            push(format!("azimuth_min_deg = {}", num(m.azimuth_min_deg)));
            push(format!("azimuth_max_deg = {}", num(m.azimuth_max_deg)));
        }
        if let Some(m) = &sensor.camera {
            push("[sensors.camera]".into());
            push(format!("width_px = {}", m.width_px));
            push(format!("height_px = {}", m.height_px));
            push(format!("focal_mm = {}", num(m.focal_mm)));
            push(format!("pixel_pitch_um = {}", nums(&m.pixel_pitch_um)));
            push(format!(
                "principal_point_px = {}",
                nums(&m.principal_point_px)
            ));
            push(format!("distortion = {}", nums(&m.distortion)));
            push(format!("samples_per_pixel = {}", m.samples_per_pixel));
        }
    }
    let t = &s.targets;
    push(String::new());
    push("[targets.triangle]   # target 1: w_c = base, h_c = apex height".into());
    push(format!("base_m = {}", num(t.triangle.base_m)));
    push(format!("height_m = {}", num(t.triangle.height_m)));
    push(format!(
        "nir_reflectivity = {}",
        num(t.triangle.nir_reflectivity)
    ));
    push(format!("base_color = {}", colour(t.triangle.base_color)));
    push(String::new());
    push("[targets.v_corner]   # target 2: two faces at the opening angle, apex edge towards the sensor".into());
    push(format!("face_width_m = {}", num(t.v_corner.face_width_m)));
    push(format!("height_m = {}", num(t.v_corner.height_m)));
    push(format!("opening_deg = {}", num(t.v_corner.opening_deg)));
    push(format!(
        "nir_reflectivity = {}",
        num(t.v_corner.nir_reflectivity)
    ));
    push(format!("base_color = {}", colour(t.v_corner.base_color)));
    push(String::new());
    let c = &t.chessboard;
    push("[targets.chessboard] # target 3, carried above target 2".into());
    push(format!(
        "inner_corners = [{}, {}]",
        c.inner_corners[0], c.inner_corners[1]
    ));
    push(format!("square_m = {}", num(c.square_m)));
    push(format!("margin_m = {}", num(c.margin_m)));
    push(format!("centre_height_m = {}", num(c.centre_height_m)));
    push(format!(
        "nir_reflectivity_white = {}",
        num(c.nir_reflectivity_white)
    ));
    push(format!(
        "nir_reflectivity_black = {}",
        num(c.nir_reflectivity_black)
    ));
    for cl in &s.clutter {
        push(String::new());
        push("[[clutter]]".into());
        push(format!("model = {}", quoted(&cl.model)));
        push(format!("translation_m = {}", nums(&cl.translation_m)));
        if cl.rotation_deg != [0.0; 3] {
            push(format!("rotation_deg = {}", nums(&cl.rotation_deg)));
        }
        if let Some(r) = cl.nir_reflectivity {
            push(format!("nir_reflectivity = {}", num(r)));
        }
    }
    for (f, (frame, (comment, target_comments))) in s.frames.iter().zip(&p.comments).enumerate() {
        push(String::new());
        push(format!("# frame {f}: {comment}"));
        push("[[frames]]".into());
        for (i, tp) in frame.targets.iter().enumerate() {
            match target_comments.get(i).filter(|c| !c.is_empty()) {
                Some(c) => push(format!("[[frames.targets]]   # {c}")),
                None => push("[[frames.targets]]".into()),
            }
            push(format!("id = {}", tp.id));
            push(format!("kind = {}", quoted(tp.kind.as_str())));
            push(format!("position_m = {}", nums(&tp.position_m)));
            push(format!("yaw_deg = {}", num(tp.yaw_deg)));
            if let Some(a) = &tp.aimed_at {
                push(format!("aimed_at = {}", quoted(a)));
            }
            if let Some(b) = &tp.chessboard {
                push(format!(
                    "chessboard = {{ id = {}, yaw_deg = {} }}",
                    b.id,
                    num(b.yaw_deg)
                ));
            }
        }
    }
    let mut text = o.join("\n");
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_generated_rig_passes_every_rule_and_round_trips() {
        for (file, spec) in specs() {
            let text = toml_text(&spec).unwrap_or_else(|e| panic!("{file}: {e}"));
            let s = Scenario::from_toml_str(&text, file).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(s, scenario(&spec).unwrap_or_else(|e| panic!("{e}")));
            let range = spec.board_range_m();
            assert!(
                violations(&s, range).is_empty(),
                "{:?}",
                violations(&s, range)
            );
            assert!(text.starts_with("# rigcal scenario"), "{file}");
            assert!(!text.contains("[operator]"), "{file}");
            // The paper preset's 19 frames and the four near, off-axis boards.
            assert_eq!(s.frames.len(), 23, "{file}");
        }
    }

    #[test]
    fn the_plan_mirrors_the_paper_preset() {
        // The paper preset's own placements follow the plan's geometry: its first left triangle.
        let paper = crate::scenario::LoadedScenario::load("paper")
            .unwrap_or_else(|e| panic!("{e}"))
            .scenario;
        let left = paper
            .sensor(LIDAR_LEFT)
            .unwrap_or_else(|| panic!("no lidar"));
        let mount = LidarMount {
            comment: "",
            translation_m: left.translation_m,
            rotation_deg: left.rotation_deg,
            model: lux(false),
        };
        let m = Mount::lidar(LIDAR_LEFT, &mount);
        let t = triangle_for(&m, 1, 6.0, -12.0, SHALLOW_TO_LINE_OF_SIGHT_DEG);
        assert_eq!(t.position_m, paper.frames[0].targets[0].position_m);
        assert!((t.yaw_deg - paper.frames[0].targets[0].yaw_deg).abs() < 0.006);
        // And the paper's targets and clutter are the generated rigs'.
        assert_eq!(paper.targets, paper_targets());
        assert_eq!(paper.clutter, paper_clutter());
    }

    #[test]
    fn generated_rigs_differ_from_the_paper_and_from_each_other() {
        let rigs: Vec<Scenario> = specs()
            .iter()
            .map(|(_, s)| scenario(s).unwrap_or_else(|e| panic!("{e}")))
            .collect();
        let paper = crate::scenario::LoadedScenario::load("paper")
            .unwrap_or_else(|e| panic!("{e}"))
            .scenario;
        for (i, a) in rigs.iter().enumerate() {
            assert_ne!(a.sensors, paper.sensors);
            for b in &rigs[i + 1..] {
                assert_ne!(a.sensors, b.sensors);
            }
            // Every sensor's design angle is the operator model's: no stated nominal.
            assert!(a.sensors.iter().all(|s| s.nominal.is_none()));
            assert!(a
                .lidars()
                .all(|(_, m)| m.scans_per_frame == SCANS_PER_FRAME));
        }
        // The wide rig's lens has real distortion.
        let wide = &rigs[2];
        let cam = wide.sensor(CAMERA).and_then(|s| s.camera.clone());
        assert!(cam.is_some_and(|c| c.distortion[0] < -0.1));
    }

    #[test]
    fn paper_site_is_paper_in_the_site_and_the_site_hides_no_target() {
        let (file, text) = paper_site();
        let site = Scenario::from_toml_str(&text, file).unwrap_or_else(|e| panic!("{e}"));
        let mut paper = crate::scenario::LoadedScenario::load("paper")
            .unwrap_or_else(|e| panic!("{e}"))
            .scenario;
        let paper_violations = violations(&paper, BOARD_RANGE_M);
        assert_eq!(site.clutter.len(), 1);
        assert_eq!(site.clutter[0].model, "builtin:site");
        assert_eq!(site.name, "paper-site");
        paper.clutter = site.clutter.clone();
        paper.name = site.name.clone();
        paper.description = site.description.clone();
        assert_eq!(site, paper);
        // The site's footprints (every car slot, kerb, lamp post, the façade, the fence) keep 0.5 m from
        // every target and line of sight: it breaks no rule the paper preset keeps.
        let rules = |v: &[Violation]| v.iter().map(|x| (x.frame, x.rule)).collect::<Vec<_>>();
        assert_eq!(
            rules(&violations(&site, BOARD_RANGE_M)),
            rules(&paper_violations)
        );
        // And the occlusion check sees the site: a target moved onto a car slot is named.
        let mut moved = site.clone();
        moved.frames[0].targets[0].position_m = [24.5, 0.0];
        assert!(violations(&moved, BOARD_RANGE_M)
            .iter()
            .any(|v| v.rule == "clutter"));
        // The committed preset is what the generator writes.
        let committed = crate::scenario::PRESETS
            .iter()
            .find(|(n, _)| *n == "paper-site")
            .map(|(_, s)| *s);
        assert!(
            committed == Some(text.as_str()),
            "assets/scenarios/{file} is stale: run `cargo run --release -- assets --out assets`"
        );
    }

    #[test]
    fn a_short_lens_brings_the_boards_in() {
        let spec = wide();
        let [near, far] = spec.board_range_m();
        assert!((near - 2.8).abs() < 1e-9 && (far - 5.95).abs() < 1e-9);
        let s = scenario(&spec).unwrap_or_else(|e| panic!("{e}"));
        let cam = s.sensor(CAMERA).unwrap_or_else(|| panic!("no camera"));
        let cam_xy = DVec2::new(cam.translation_m[0], cam.translation_m[1]);
        let ranges: Vec<f64> = s
            .frames
            .iter()
            .flat_map(|f| &f.targets)
            .filter(|t| t.chessboard.is_some())
            .map(|t| DVec2::from_array(t.position_m).distance(cam_xy))
            .collect();
        assert_eq!(ranges.len(), BOARD_SLOTS.len() + NEAR_BOARD_SLOTS.len());
        assert!(
            ranges
                .iter()
                .all(|r| (near - 0.01..=far + 0.01).contains(r)),
            "{ranges:?}"
        );
        // Every slot's range, scaled: the nearest at 0.7 × 4.0 m, the farthest at 0.7 × 8.5 m.
        let lo = ranges.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ranges.iter().copied().fold(0.0, f64::max);
        assert!(
            (lo - near).abs() < 0.01 && (hi - far).abs() < 0.01,
            "{lo} … {hi}"
        );
        // Judged by paper's range instead, the same boards break the board_range rule.
        assert!(violations(&s, BOARD_RANGE_M)
            .iter()
            .any(|v| v.rule == "board_range"));
    }

    #[test]
    fn a_broken_rule_is_named() {
        let mut s = scenario(&bumper()).unwrap_or_else(|e| panic!("{e}"));
        // A triangle far outside the left lidar's field, and a board half out of the image.
        s.frames[0].targets[0].position_m = [4.0, 8.0];
        let board = s
            .frames
            .iter()
            .position(|f| f.targets.iter().any(|t| t.chessboard.is_some()))
            .unwrap_or_else(|| panic!("no board"));
        s.frames[board].targets[0].position_m[1] += 3.0;
        let err = check(&s, BOARD_RANGE_M)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("frame 0 target 1: scan_field"), "{err}");
        assert!(err.contains("image_margin"), "{err}");
        // Two triangles side by side.
        let mut s = scenario(&bumper()).unwrap_or_else(|e| panic!("{e}"));
        s.frames[0].targets[1].position_m = s.frames[0].targets[0].position_m;
        s.frames[0].targets[1].position_m[0] += 1.0;
        let err = check(&s, BOARD_RANGE_M)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("separation"), "{err}");
        // A lidar pitched down so far its layers hit the ground before the triangles.
        let mut spec = bumper();
        spec.lidar_left.rotation_deg[1] = 3.0;
        let err = scenario(&spec)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("layers"), "{err}");
    }
}
