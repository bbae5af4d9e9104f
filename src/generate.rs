//! `rigcal generate`: scenario → scenes → sensor data → a dataset on disk (docs/dataset.md).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::DVec3;
use rand::{Rng, SeedableRng};
use thiserror::Error;

use crate::dataset::shard::{self, Shard, ShardManifest};
use crate::dataset::{
    self, pcd::PcdPoint, CaptureFrame, CaptureLog, CaptureTarget, DatasetError, FrameLabels,
    GroundTruthRig, Manifest, SensorRecord, TargetLabel,
};
use crate::geometry::{PoseDeg, RigidTransform};
use crate::outputs::{self, OutputError, StagedDir};
use crate::progress::{Progress, Silent};
use crate::scenario::{
    operator, CameraModel, Lighting, LoadedScenario, OperatorModel, Scenario, SensorSpec,
    TargetKind,
};
use crate::scene::build::{PlacedTarget, SceneBuilder, SceneError};
use crate::scene::gltf_io::{self, GltfError};
use crate::scene::{models, Scene};
use crate::seeds::{self, stream};
use crate::sensors::camera::{self, CameraError, RenderedFrame, Renderer};
use crate::sensors::lidar::{self, FrameTracer, LidarError, LidarReturn, SceneTracer};
use crate::validate::Problems;

/// Stated accuracy of the capture log's target positions, metres (the operator's tape and eye).
pub const CAPTURE_LOG_TOLERANCE_M: f64 = 0.5;
/// The capture log's positions are the truth plus a uniform error of at most this much per axis, metres.
const CAPTURE_LOG_ERROR_M: f64 = 0.3;

#[derive(Debug, Error)]
pub enum GenerateError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    OutputPath(#[from] OutputError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: --sensors names {name:?}, which is not a sensor of scenario {scenario} (sensors: {})", out.display(), sensors.join(", "))]
    UnknownSensor {
        out: PathBuf,
        name: String,
        scenario: String,
        sensors: Vec<String>,
    },
    #[error("{}: the nominal rig the scenario's operator model states is not valid:\n{source}", out.display())]
    InvalidNominal { out: PathBuf, source: Problems },
    #[error("frame {frame}: sensor {sensor}: {source}")]
    Lidar {
        frame: usize,
        sensor: String,
        source: LidarError,
    },
    #[error("frame {frame}: sensor {sensor}: the labels of target {target}: {source}")]
    Label {
        frame: usize,
        sensor: String,
        target: u32,
        source: serde_json::Error,
    },
    #[error("frame {frame}: {source}")]
    Glb { frame: usize, source: GltfError },
    #[error("the static scene: {source}")]
    StaticGlb { source: GltfError },
}

#[derive(Debug, Clone, Default)]
pub struct GenerateOptions {
    pub seed: u64,
    /// No noise, one ray per beam, no quantisation, no dropouts (the operator's errors stay).
    pub ideal: bool,
    /// A perfect operator ([`OperatorModel::perfect`]) instead of the scenario's operator-error model.
    pub perfect_operator: bool,
    /// Replace an existing dataset at the output path.
    pub overwrite: bool,
    /// Simulate only these sensors (all when `None`); the manifest still describes the whole rig.
    pub sensors: Option<Vec<String>>,
    /// Write only this shard's frames, its capture log and `shard.json` instead of the whole dataset
    /// (`rigcal dataset merge` joins the shards; docs/dataset.md).
    pub shard: Option<Shard>,
}

impl GenerateOptions {
    fn simulates(&self, name: &str) -> bool {
        self.sensors
            .as_ref()
            .is_none_or(|s| s.iter().any(|n| n == name))
    }
}

/// Where a frame's linear camera irradiance comes from: the [`Renderer`] itself, or (in `rigcal stress`) a
/// cache that renders each distinct (scene, camera geometry, samples) once and hands out the same frame again.
pub trait CameraSource: Sync {
    fn render(
        &self,
        scene: &Scene,
        model: &CameraModel,
        lighting: &Lighting,
        vehicle_from_camera: &RigidTransform,
    ) -> Result<std::sync::Arc<RenderedFrame>, CameraError>;
}

impl CameraSource for Renderer {
    fn render(
        &self,
        scene: &Scene,
        model: &CameraModel,
        lighting: &Lighting,
        vehicle_from_camera: &RigidTransform,
    ) -> Result<std::sync::Arc<RenderedFrame>, CameraError> {
        Renderer::render(self, scene, model, lighting, vehicle_from_camera).map(std::sync::Arc::new)
    }
}

/// What [`generate_with`] changes against [`generate`]: the camera source and which derived files are written.
#[derive(Clone, Copy)]
pub struct GenerateHooks<'a> {
    /// Renders the camera frames (`None`: a [`Renderer`] created for this run).
    pub camera: Option<&'a dyn CameraSource>,
    /// Write `camera.exr` (the linear irradiance) beside each frame.
    pub write_exr: bool,
    /// Write the scene as glTF: `scene_static.glb` once, `targets.glb` beside each frame.
    pub write_scene: bool,
    /// Told of every frame written.
    pub progress: &'a dyn Progress,
}

impl Default for GenerateHooks<'_> {
    fn default() -> Self {
        Self {
            camera: None,
            write_exr: true,
            write_scene: true,
            progress: &Silent,
        }
    }
}

#[derive(Debug, Clone)]
pub struct GenerateSummary {
    pub out: PathBuf,
    pub frames: usize,
    /// Total returns per lidar.
    pub lidar_returns: BTreeMap<String, usize>,
}

/// Generates a dataset into `out`. Every input is checked (and every model loaded) before anything is
/// written; on error nothing that this call wrote is left behind.
pub fn generate(
    loaded: &LoadedScenario,
    out: &Path,
    opts: &GenerateOptions,
) -> Result<GenerateSummary, GenerateError> {
    generate_with(loaded, out, opts, GenerateHooks::default())
}

/// [`generate`] with the camera frames from `hooks.camera` and optionally without the EXR / glTF files
/// (what solve and verify do not read).
pub fn generate_with(
    loaded: &LoadedScenario,
    out: &Path,
    opts: &GenerateOptions,
    hooks: GenerateHooks<'_>,
) -> Result<GenerateSummary, GenerateError> {
    outputs::check_dir_output(out, &loaded.input_files())?;
    if let Some(names) = &opts.sensors {
        for n in names {
            if loaded.scenario.sensor(n).is_none() {
                return Err(GenerateError::UnknownSensor {
                    out: out.to_path_buf(),
                    name: n.clone(),
                    scenario: loaded.origin.clone(),
                    sensors: loaded
                        .scenario
                        .sensors
                        .iter()
                        .map(|s| s.name.clone())
                        .collect(),
                });
            }
        }
    }
    // The manifest (the operator's nominal rig, the truth) first; then everything simulates the drawn truth.
    let manifest = manifest_for(&loaded.scenario, opts);
    if let Err(source) = manifest
        .nominal
        .validate(&format!("scenario {}", loaded.origin), "nominal")
    {
        return Err(GenerateError::InvalidNominal {
            out: out.to_path_buf(),
            source,
        });
    }
    let truth = LoadedScenario {
        scenario: operator_draw(&loaded.scenario, opts).truth,
        ..loaded.clone()
    };
    let loaded = &truth;
    let builder = SceneBuilder::new(loaded)?;
    // The GPU device is created once per run, and before anything is written (no adapter ⇒ a clear error).
    let any_camera = loaded
        .scenario
        .cameras()
        .any(|(s, _)| opts.simulates(&s.name));
    let own_renderer = if any_camera && hooks.camera.is_none() {
        Some(Renderer::new()?)
    } else {
        None
    };
    let camera: Option<&dyn CameraSource> = match (hooks.camera, own_renderer.as_ref()) {
        _ if !any_camera => None,
        (Some(c), _) => Some(c),
        (None, r) => r.map(|r| r as &dyn CameraSource),
    };
    let staged = StagedDir::begin(out, opts.overwrite, REPLACEABLE)?;
    let mut summary = generate_into(
        loaded,
        manifest,
        &builder,
        camera,
        staged.path(),
        opts,
        &hooks,
    )?;
    summary.out = staged.commit()?;
    Ok(summary)
}

/// What `generate --overwrite` replaces: its own earlier output, never anything else (crate::outputs).
const REPLACEABLE: &[&str] = &[
    outputs::DATASET,
    outputs::SHARD,
    outputs::INCOMPLETE_DATASET,
];

/// The sensor model actually simulated (idealised with `--ideal`).
fn effective_lidar(spec: &SensorSpec, ideal: bool) -> Option<crate::scenario::LidarModel> {
    spec.lidar
        .as_ref()
        .map(|m| if ideal { m.idealised() } else { m.clone() })
}

/// The camera model actually rendered (idealised with `--ideal`).
fn effective_camera(spec: &SensorSpec, ideal: bool) -> Option<crate::scenario::CameraModel> {
    spec.camera
        .as_ref()
        .map(|m| if ideal { m.idealised() } else { m.clone() })
}

fn truth_record(spec: &SensorSpec, ideal: bool) -> SensorRecord {
    SensorRecord {
        name: spec.name.clone(),
        kind: spec.kind,
        translation_m: spec.translation_m,
        rotation_deg: spec.rotation_deg,
        lidar: effective_lidar(spec, ideal),
        camera: effective_camera(spec, ideal),
    }
}

/// The scenario as a run records it: with a perfect operator when `opts` asks for one.
fn recorded_scenario(scenario: &Scenario, opts: &GenerateOptions) -> Scenario {
    let mut s = scenario.clone();
    if opts.perfect_operator {
        s.operator = OperatorModel::perfect();
    }
    s
}

/// The seeded operator draw of a run: the truth it simulates and the nominal rig the solver gets.
fn operator_draw(scenario: &Scenario, opts: &GenerateOptions) -> operator::OperatorDraw {
    let recorded = recorded_scenario(scenario, opts);
    operator::draw(&recorded, &recorded.operator, opts.seed)
}

/// The manifest of a dataset generated from `scenario` (frames counted by the caller).
pub fn manifest_for(scenario: &Scenario, opts: &GenerateOptions) -> Manifest {
    let draw = operator_draw(scenario, opts);
    Manifest {
        format: dataset::FORMAT_NAME.into(),
        format_version: dataset::FORMAT_VERSION,
        rigcal_version: env!("CARGO_PKG_VERSION").into(),
        seed: Some(opts.seed),
        ideal: opts.ideal,
        frame_count: scenario.frames.len(),
        scenario: Some(recorded_scenario(scenario, opts)),
        nominal: draw.nominal,
        ground_truth: Some(GroundTruthRig {
            sensors: draw
                .truth
                .sensors
                .iter()
                .map(|s| truth_record(s, opts.ideal))
                .collect(),
        }),
    }
}

fn generate_into(
    loaded: &LoadedScenario,
    manifest: Manifest,
    builder: &SceneBuilder,
    renderer: Option<&dyn CameraSource>,
    out: &Path,
    opts: &GenerateOptions,
    hooks: &GenerateHooks<'_>,
) -> Result<GenerateSummary, GenerateError> {
    let scenario = &loaded.scenario;
    let total = builder.frame_count();
    let frames: Vec<usize> = match opts.shard {
        Some(s) => s.frames(total),
        None => (0..total).collect(),
    };
    let n = frames.len();
    hooks.progress.start("generate", "frames", n as u64);
    let mut totals: BTreeMap<String, usize> = BTreeMap::new();
    let mut capture = Vec::with_capacity(n);
    // The static scene is stored once (every shard writes the same bytes; `dataset merge` checks so).
    if hooks.write_scene {
        let glb = gltf_io::write_glb(builder.background())
            .map_err(|source| GenerateError::StaticGlb { source })?;
        let path = out.join(dataset::STATIC_SCENE_FILE);
        std::fs::write(&path, glb).map_err(|source| GenerateError::Io { path, source })?;
    }
    // Two-level tracing: the static scene's BVH once per run, each frame's targets in a small one.
    let static_tracer = SceneTracer::new(builder.background());
    for &frame in &frames {
        let stats = write_frame(
            loaded,
            builder,
            &static_tracer,
            renderer,
            out,
            frame,
            opts,
            hooks,
        )?;
        for (k, v) in stats {
            *totals.entry(k).or_default() += v;
        }
        capture.push(capture_frame(builder, frame, opts.seed)?);
        hooks.progress.advance(1);
    }
    hooks.progress.finish();
    let log = CaptureLog {
        position_tolerance_m: CAPTURE_LOG_TOLERANCE_M,
        frames: capture,
    };
    dataset::write_atomic(
        &out.join(dataset::CAPTURE_LOG_FILE),
        &dataset::to_json_bytes(&log),
    )?;
    match opts.shard {
        Some(s) => shard::write_shard_manifest(
            out,
            &ShardManifest {
                format: shard::SHARD_FORMAT_NAME.into(),
                format_version: shard::SHARD_FORMAT_VERSION,
                shard_index: s.index,
                shard_count: s.count,
                frames,
                simulated_sensors: scenario
                    .sensors
                    .iter()
                    .filter(|x| opts.simulates(&x.name))
                    .map(|x| x.name.clone())
                    .collect(),
                manifest,
            },
        )?,
        None => dataset::write_atomic(
            &out.join(dataset::MANIFEST_FILE),
            &dataset::to_json_bytes(&manifest),
        )?,
    }
    Ok(GenerateSummary {
        out: out.to_path_buf(),
        frames: n,
        lidar_returns: totals,
    })
}

/// The operator's log of one frame: each target's kind and position to within the stated tolerance.
fn capture_frame(
    builder: &SceneBuilder,
    frame: usize,
    seed: u64,
) -> Result<CaptureFrame, GenerateError> {
    let placed = builder.targets(frame)?;
    let mut targets = Vec::new();
    for (i, t) in placed.iter().enumerate() {
        if t.kind == TargetKind::Chessboard {
            continue;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seeds::derive(&[
            seed,
            frame as u64,
            t.id as u64,
            stream::CAPTURE_LOG,
        ]));
        let p = t.vehicle_from_target.translation;
        let chessboard_id = placed
            .get(i + 1)
            .filter(|b| b.kind == TargetKind::Chessboard)
            .map(|b| b.id);
        targets.push(CaptureTarget {
            id: t.id,
            kind: t.kind,
            approx_position_m: [
                p.x + rng.gen_range(-CAPTURE_LOG_ERROR_M..=CAPTURE_LOG_ERROR_M),
                p.y + rng.gen_range(-CAPTURE_LOG_ERROR_M..=CAPTURE_LOG_ERROR_M),
            ],
            aimed_at: t.aimed_at.clone(),
            chessboard_id,
        });
    }
    Ok(CaptureFrame {
        frame,
        targets,
        start_stamp_ns: None,
        stop_stamp_ns: None,
    })
}

fn pcd_point(r: &LidarReturn, scan: u16) -> PcdPoint {
    PcdPoint {
        x: r.point_in_lidar.x,
        y: r.point_in_lidar.y,
        z: r.point_in_lidar.z,
        intensity: r.intensity as f64,
        layer: r.layer,
        echo: r.echo,
        beam: r.beam as u16,
        scan,
        azimuth_deg: r.azimuth_deg,
        elevation_deg: r.elevation_deg,
        range_m: r.range_m,
        target: r.target,
    }
}

/// The ground-truth label of a placed target.
fn target_label(scenario: &Scenario, t: &PlacedTarget) -> TargetLabel {
    let dims = &scenario.targets;
    let pose = t.vehicle_from_target;
    let to_v = |p: DVec3| pose.transform_point(p).to_array();
    let mut v_apex_in_sensor = BTreeMap::new();
    let key_points_in_vehicle = match t.kind {
        TargetKind::Triangle => {
            let (w, h) = (dims.triangle.base_m, dims.triangle.height_m);
            vec![
                to_v(DVec3::new(-w / 2.0, 0.0, 0.0)),
                to_v(DVec3::new(w / 2.0, 0.0, 0.0)),
                to_v(DVec3::new(0.0, 0.0, h)),
            ]
        }
        TargetKind::VCorner => {
            let v = &dims.v_corner;
            let [a, b] = models::v_corner_face_directions(v);
            for (spec, _) in scenario.lidars() {
                let vehicle_from_lidar = spec.vehicle_from_sensor();
                let apex_at_lidar_height = DVec3::new(
                    pose.translation.x,
                    pose.translation.y,
                    vehicle_from_lidar.translation.z,
                );
                let apex_in_lidar = vehicle_from_lidar
                    .inverse()
                    .transform_point(apex_at_lidar_height);
                v_apex_in_sensor.insert(spec.name.clone(), apex_in_lidar.to_array());
            }
            vec![
                to_v(DVec3::ZERO),
                to_v(DVec3::Z * v.height_m),
                to_v(a * v.face_width_m),
                to_v(b * v.face_width_m),
            ]
        }
        TargetKind::Chessboard => models::chessboard_inner_corners(&dims.chessboard)
            .into_iter()
            .map(to_v)
            .collect(),
    };
    TargetLabel {
        id: t.id,
        kind: t.kind,
        vehicle_from_target: PoseDeg::from_transform(&pose),
        key_points_in_vehicle,
        v_apex_in_sensor,
        lidar_returns: BTreeMap::new(),
        cameras: BTreeMap::new(),
    }
}

/// Simulates and writes one frame directory atomically; returns the returns per lidar.
#[allow(clippy::too_many_arguments)]
fn write_frame(
    loaded: &LoadedScenario,
    builder: &SceneBuilder,
    static_tracer: &SceneTracer,
    renderer: Option<&dyn CameraSource>,
    out: &Path,
    frame: usize,
    opts: &GenerateOptions,
    hooks: &GenerateHooks<'_>,
) -> Result<BTreeMap<String, usize>, GenerateError> {
    let scenario = &loaded.scenario;
    let scene = builder.frame(frame)?;
    let placed = builder.targets(frame)?;
    let frames_dir = out.join(dataset::FRAMES_DIR);
    let name = dataset::frame_dir_name(frame);
    let tmp = frames_dir.join(format!(".{name}.partial-{}", std::process::id()));
    let io = |path: &Path, source: std::io::Error| GenerateError::Io {
        path: path.to_path_buf(),
        source,
    };
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    let frame_seed = seeds::frame_seed(opts.seed, frame);

    let mut labels: Vec<TargetLabel> = placed.iter().map(|t| target_label(scenario, t)).collect();
    let targets_scene = builder.targets_scene(frame)?;
    let tracer = FrameTracer::new(static_tracer, SceneTracer::new(&targets_scene));
    let mut stats = BTreeMap::new();
    for (sensor_index, spec) in scenario.sensors.iter().enumerate() {
        let Some(model) = effective_lidar(spec, opts.ideal) else {
            continue;
        };
        let vehicle_from_lidar: RigidTransform = spec.vehicle_from_sensor();
        let seed = seeds::derive(&[frame_seed, sensor_index as u64, stream::LIDAR]);
        let mut points: Vec<PcdPoint> = Vec::new();
        for scan in 0..model.scans_per_frame {
            // Scan 0 keeps the sensor's own seed: a one-scan frame draws the same noise as the frame's first scan.
            let scan_seed = if scan == 0 {
                seed
            } else {
                seeds::derive(&[seed, u64::from(scan)])
            };
            let returns =
                lidar::scan(&tracer, &model, &vehicle_from_lidar, scan_seed).map_err(|source| {
                    GenerateError::Lidar {
                        frame,
                        sensor: spec.name.clone(),
                        source,
                    }
                })?;
            if scan == 0 {
                for label in &mut labels {
                    let hits = returns.iter().filter(|r| r.target == label.id).count();
                    if hits > 0 {
                        label.lidar_returns.insert(spec.name.clone(), hits);
                    }
                }
            }
            points.extend(returns.iter().map(|r| pcd_point(r, scan as u16)));
        }
        stats.insert(spec.name.clone(), points.len());
        let path = tmp.join(format!("{}.pcd", spec.name));
        std::fs::write(&path, dataset::pcd::encode(&points)).map_err(|e| io(&path, e))?;
    }

    for (sensor_index, spec) in scenario.sensors.iter().enumerate() {
        let (Some(model), Some(renderer)) = (effective_camera(spec, opts.ideal), renderer) else {
            continue;
        };
        let vehicle_from_camera = spec.vehicle_from_sensor();
        let rendered = renderer.render(&scene, &model, &scenario.lighting, &vehicle_from_camera)?;
        let seed = seeds::derive(&[frame_seed, sensor_index as u64, stream::CAMERA]);
        let image = camera::expose(&rendered, &model, &spec.name, seed, opts.ideal)?;
        camera::write_png(&tmp.join(format!("{}.png", spec.name)), &image)?;
        if hooks.write_exr {
            camera::write_exr(&tmp.join(format!("{}.exr", spec.name)), &rendered)?;
        }
        let board = &scenario.targets.chessboard;
        for (label, t) in labels.iter_mut().zip(&placed) {
            if t.kind != TargetKind::Chessboard {
                continue;
            }
            let corners: Vec<DVec3> = label
                .key_points_in_vehicle
                .iter()
                .map(|p| DVec3::from_array(*p))
                .collect();
            let board_label = camera::chessboard_labels(
                &model,
                &vehicle_from_camera,
                &rendered,
                t.id,
                board.inner_corners,
                &corners,
                t.vehicle_from_target.translation,
            )?;
            let value =
                serde_json::to_value(&board_label).map_err(|source| GenerateError::Label {
                    frame,
                    sensor: spec.name.clone(),
                    target: t.id,
                    source,
                })?;
            label.cameras.insert(spec.name.clone(), value);
        }
    }

    if hooks.write_scene {
        let glb = gltf_io::write_glb(&targets_scene)
            .map_err(|source| GenerateError::Glb { frame, source })?;
        let glb_path = tmp.join(dataset::TARGETS_SCENE_FILE);
        std::fs::write(&glb_path, glb).map_err(|e| io(&glb_path, e))?;
    }
    let frame_labels = FrameLabels {
        frame,
        seed: frame_seed,
        targets: labels,
    };
    let labels_path = tmp.join(dataset::LABELS_FILE);
    std::fs::write(&labels_path, dataset::to_json_bytes(&frame_labels))
        .map_err(|e| io(&labels_path, e))?;
    let final_dir = frames_dir.join(&name);
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir).map_err(|e| io(&final_dir, e))?;
    }
    std::fs::rename(&tmp, &final_dir).map_err(|e| io(&final_dir, e))?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::Ordering::Relaxed;

    use super::*;
    use crate::progress::Counter;

    /// Two-level tracing (the static scene's BVH once, each frame's targets apart) scans exactly what one BVH
    /// of the frame's whole scene scans: every return of every frame of `small`, both lidars.
    #[test]
    fn two_level_scans_are_the_whole_scene_scans() {
        let loaded = LoadedScenario::load("small").unwrap();
        let builder = SceneBuilder::new(&loaded).unwrap();
        let static_tracer = SceneTracer::new(builder.background());
        let mut returns = 0;
        for frame in 0..builder.frame_count() {
            let mut on_targets = 0;
            let whole = SceneTracer::new(&builder.frame(frame).unwrap());
            let two = FrameTracer::new(
                &static_tracer,
                SceneTracer::new(&builder.targets_scene(frame).unwrap()),
            );
            assert_eq!(two.triangle_count(), whole.triangle_count());
            for (i, (spec, model)) in loaded.scenario.lidars().enumerate() {
                let pose = spec.vehicle_from_sensor();
                let seed = seeds::derive(&[frame as u64, i as u64]);
                let a = lidar::scan(&whole, model, &pose, seed).unwrap();
                let b = lidar::scan(&two, model, &pose, seed).unwrap();
                assert!(a == b, "frame {frame} lidar {}", spec.name);
                on_targets += a.iter().filter(|r| r.target > 0).count();
                returns += a.len();
            }
            assert!(on_targets > 0, "frame {frame}: no lidar sees a target");
        }
        assert!(returns > 1000, "{returns} returns");
    }

    /// The library reports each frame through the `Progress` it is given (the binary draws it), once started,
    /// once finished, with the shard's frame count as the total.
    #[test]
    fn generate_reports_every_frame_to_its_progress() {
        let loaded = LoadedScenario::load("small").unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let lidars: Vec<String> = loaded
            .scenario
            .sensors
            .iter()
            .filter(|s| s.lidar.is_some())
            .map(|s| s.name.clone())
            .collect();
        let opts = GenerateOptions {
            sensors: Some(lidars),
            shard: Some("1/2".parse().unwrap()),
            ..GenerateOptions::default()
        };
        let counter = Counter::default();
        let hooks = GenerateHooks {
            write_exr: false,
            write_scene: false,
            progress: &counter,
            ..GenerateHooks::default()
        };
        let summary = generate_with(&loaded, &tmp.path().join("ds"), &opts, hooks).unwrap();
        let frames = SceneBuilder::new(&loaded).unwrap().frame_count();
        assert_eq!(summary.frames, frames / 2, "shard 1/2 of {frames} frames");
        assert_eq!(counter.started.load(Relaxed), 1);
        assert_eq!(counter.total.load(Relaxed), summary.frames as u64);
        assert_eq!(counter.steps.load(Relaxed), summary.frames as u64);
        assert_eq!(counter.finished.load(Relaxed), 1);
    }
}
