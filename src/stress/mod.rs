//! `rigcal stress`: where calibration breaks. For every grid point of every sweep and every seed: generate a
//! dataset with that one parameter changed → solve it with each of [`STRESS_METHODS`] → verify against the
//! ground truth; then `results.csv`, a plot per sweep (SVG and PNG) and `summary.md` naming each sweep's
//! breaking point. docs/stress.md documents the parameters, the presets and the files.
//!
//! * **Cost.** The camera's linear irradiance of a frame is rendered once per distinct view ([`RenderCache`]):
//!   lidar sweeps and CCD sweeps (noise, exposure, blur — applied after rendering) reuse it, and only geometry
//!   sweeps render again. The lidar is traced anew per point (it is fast).
//! * **Resumable.** Each finished (point, seed) is written atomically to `OUT/points/` with its rows; a rerun
//!   skips those, so an interrupted run resumed ends with the same `results.csv` as an uninterrupted one (rows
//!   are sorted by sweep, grid value, seed and method, never by completion order).
//! * **No corpus left behind.** Each point's dataset lives in `OUT/.work/` and is removed once verified, unless
//!   `keep` (then `OUT/datasets/`).

pub mod cache;
pub mod outcome;
pub mod params;
pub mod report;
pub mod results;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::dataset;
use crate::generate::{
    generate_with, manifest_for, CameraSource, GenerateError, GenerateHooks, GenerateOptions,
};
use crate::outputs;
use crate::progress::{Progress, Silent};
use crate::scenario::{LoadedScenario, Scenario};
use crate::sensors::camera::Renderer;
use crate::solve::{self, Method};
use crate::verify::{self, Tolerances};
pub use cache::RenderCache;
pub use params::{Base, Param, Sweep, ALL_PARAMS};
pub use results::{Row, Status};

/// The methods every point is solved with, in CSV order.
pub const STRESS_METHODS: &[Method] = &[Method::Paper, Method::Exact, Method::Joint];

/// Seeds of a run without `--seeds`.
pub const DEFAULT_SEEDS: u64 = 3;

pub const RESULTS_FILE: &str = "results.csv";
pub const SUMMARY_FILE: &str = "summary.md";
/// The run's fixed settings; a rerun into the same directory must match them.
pub const RUN_FILE: &str = "stress.json";
pub const POINTS_DIR: &str = "points";
const WORK_DIR: &str = ".work";
const KEPT_DIR: &str = "datasets";

#[derive(Debug, Error)]
pub enum StressError {
    #[error("--sweep {param}: {message}")]
    Sweep { param: String, message: String },
    #[error("unknown preset {0:?} (presets: {presets})", presets = PRESETS.iter().map(|p| p.name).collect::<Vec<_>>().join(", "))]
    UnknownPreset(String),
    #[error("{}: {message}", path.display())]
    Output {
        path: PathBuf,
        message: &'static str,
    },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", path.display())]
    Plot {
        path: PathBuf,
        source: crate::plot::PlotError,
    },
    #[error(transparent)]
    Dataset(#[from] dataset::DatasetError),
    #[error(transparent)]
    Camera(#[from] crate::sensors::camera::CameraError),
    #[error("nothing to sweep: give --sweep PARAM=START:STOP:STEPS or --preset NAME")]
    NoSweep,
}

/// A built-in set of sweeps (`rigcal stress --preset NAME`), sized for the `paper` scenario.
pub struct Preset {
    pub name: &'static str,
    pub description: &'static str,
    /// `PARAM=START:STOP:STEPS[:log]` each.
    pub sweeps: &'static [&'static str],
}

pub const PRESETS: &[Preset] = &[
    Preset {
        name: "noise",
        description: "lidar range noise, range quantisation and scans averaged per frame",
        sweeps: &[
            "range_noise_m=0:0.1:6",
            "range_quantization_m=0:0.2:5",
            "scans_per_frame=25:400:5:log",
        ],
    },
    Preset {
        name: "reflectivity",
        description: "target NIR reflectivity down to 0.2 % (whole targets drop out), lidar placements up to \
                      3× farther, lidar beam divergence",
        sweeps: &[
            "target_reflectivity=0.002:0.85:7:log",
            "placement_range_factor=1:3:5",
            "beam_divergence_deg=0.2:1.6:4",
        ],
    },
    Preset {
        name: "camera",
        description: "CCD read noise, exposure from dark to saturated, PSF blur",
        sweeps: &[
            "read_noise_e=10:1000:4:log",
            "exposure_ms=0.25:16:5:log",
            "psf_sigma_px=0:3:4",
        ],
    },
    Preset {
        name: "placement",
        description: "chessboard slant, number of placements, V apex off the lidar's axis line",
        sweeps: &[
            "board_slant_deg=0:60:4",
            "placements=1:11:6",
            "v_apex_offset_m=0:0.05:6",
        ],
    },
    Preset {
        name: "operator",
        description: "what the operator gets wrong: the tape σ of the nominal translations, a principal point \
                      off the sensor centre, uncalibrated lens distortion",
        sweeps: &[
            "translation_sigma_m=0:0.05:6",
            "principal_point_offset_px=0:20:5",
            "lens_k1=-0.4:0.4:5",
        ],
    },
    Preset {
        name: "basin",
        description: "a wrong drawing, the operator unaware: every sensor's nominal yaw 0–30°, roll/pitch 0–6° and \
                      translation 0–20 cm off (signs seeded per sensor); the summary says whether every break is \
                      loud",
        sweeps: &[
            "nominal_yaw_error_deg=0:30:4",
            "nominal_tilt_error_deg=0:6:4",
            "nominal_translation_error_m=0:0.2:5",
        ],
    },
];

/// The sweeps of presets `names` (`all` = every preset), in preset order.
pub fn preset_sweeps(names: &[String]) -> Result<Vec<Sweep>, StressError> {
    let mut out = Vec::new();
    for n in names {
        let chosen: Vec<&Preset> = if n == "all" {
            PRESETS.iter().collect()
        } else {
            vec![PRESETS
                .iter()
                .find(|p| p.name == n)
                .ok_or_else(|| StressError::UnknownPreset(n.clone()))?]
        };
        for p in chosen {
            for s in p.sweeps {
                out.push(Sweep::parse(s)?);
            }
        }
    }
    Ok(out)
}

/// Everything one `rigcal stress` run needs.
pub struct StressOptions {
    pub scenario: LoadedScenario,
    pub sweeps: Vec<Sweep>,
    /// Seeds `0..seeds`.
    pub seeds: u64,
    pub out: PathBuf,
    /// Keep every point's dataset (with calibrations and verify reports) under `OUT/datasets/`.
    pub keep: bool,
    /// Points run at once.
    pub jobs: usize,
    /// Told of every point run.
    pub progress: Arc<dyn Progress>,
    pub tolerances: Tolerances,
    pub methods: Vec<Method>,
    /// What the parameters that are not swept are held at.
    pub base: Base,
    /// Stop after this many points have been run (an interrupted run, for tests); `None`: run them all.
    pub max_points: Option<usize>,
}

impl StressOptions {
    pub fn new(scenario: LoadedScenario, sweeps: Vec<Sweep>, seeds: u64, out: PathBuf) -> Self {
        Self {
            scenario,
            sweeps,
            seeds,
            out,
            keep: false,
            jobs: std::thread::available_parallelism().map_or(1, |n| n.get()),
            progress: Arc::new(Silent),
            tolerances: Tolerances::default(),
            methods: STRESS_METHODS.to_vec(),
            base: Base::Scenario,
            max_points: None,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct StressSummary {
    pub points_total: usize,
    /// Finished by an earlier run and skipped.
    pub points_skipped: usize,
    pub points_run: usize,
    /// Every point of the grid has its rows (false after `max_points`).
    pub complete: bool,
    pub camera_renders: usize,
    pub camera_reuses: usize,
    pub rows: usize,
    /// Files written: results.csv, plots, summary.md.
    pub files: Vec<PathBuf>,
}

/// The settings a run's points depend on (besides their own parameter value and seed).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RunSettings {
    rigcal_version: String,
    scenario: crate::scenario::Scenario,
    methods: Vec<Method>,
    tolerances: Tolerances,
}

/// One grid point and seed.
#[derive(Debug, Clone, Copy)]
struct Point {
    param: Param,
    value: f64,
    seed: u64,
}

impl Point {
    fn stem(&self) -> String {
        format!("{}={}-seed{}", self.param.name(), self.value, self.seed)
    }
}

/// The version of the rows a point file holds: a point file of another version (an earlier run's metrics,
/// before verify reported relative errors) is run again. Bump it whenever `Row::measured` changes what it
/// records.
pub const POINT_VERSION: u32 = 2;

/// A point file: the rows of one (point, seed), every method.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct PointFile {
    /// [`POINT_VERSION`] of the code that wrote it (absent = 1).
    #[serde(default = "first_point_version")]
    version: u32,
    param: Param,
    value: f64,
    seed: u64,
    rows: Vec<Row>,
}

fn first_point_version() -> u32 {
    1
}

/// The rows of a finished point file of this version with every method's row, if there is one at `path`.
fn read_point(path: &Path, methods: usize) -> Option<PointFile> {
    dataset::read_json::<PointFile>(path)
        .ok()
        .filter(|f| f.version == POINT_VERSION && f.rows.len() == methods)
}

fn out_err(path: &Path, source: std::io::Error) -> StressError {
    StressError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Checks (or records) the run's settings in `OUT/stress.json`.
fn check_settings(out: &Path, settings: &RunSettings) -> Result<(), StressError> {
    let path = out.join(RUN_FILE);
    if path.exists() {
        let old = std::fs::read(&path).map_err(|e| out_err(&path, e))?;
        if old != dataset::to_json_bytes(settings) {
            return Err(StressError::Output {
                path,
                message:
                    "holds a stress run with another scenario, rigcal version, method list or \
                          tolerances; pick another --out (or delete the directory) to start afresh",
            });
        }
        return Ok(());
    }
    dataset::write_atomic(&path, &dataset::to_json_bytes(settings))?;
    Ok(())
}

/// Every point of the grid (sweep, value, seed), each value applied (and so validated) before anything runs.
fn grid_points(opts: &StressOptions, base: &Scenario) -> Result<Vec<Point>, StressError> {
    for (i, s) in opts.sweeps.iter().enumerate() {
        if opts.sweeps[..i].iter().any(|o| o.param == s.param) {
            return Err(StressError::Sweep {
                param: s.param.name().into(),
                message: "swept twice: give each parameter one --sweep".into(),
            });
        }
    }
    let mut points = Vec::new();
    for sweep in &opts.sweeps {
        for &value in &sweep.values {
            sweep.param.apply(base, value)?;
            for seed in 0..opts.seeds {
                points.push(Point {
                    param: sweep.param,
                    value,
                    seed,
                });
            }
        }
    }
    Ok(points)
}

/// Makes `opts.out` ready to run into: this command's own (or new) and holding no input, with the run's
/// settings recorded, and without the half-written datasets of an interrupted run.
fn prepare_output(opts: &StressOptions, base: &Scenario) -> Result<(), StressError> {
    let out = &opts.out;
    // Resuming writes into `out`: it must be this command's own (or new), and hold no input.
    outputs::check_dir_output(out, &opts.scenario.input_files())
        .map_err(|e| StressError::Dataset(e.into()))?;
    match outputs::classify(out).map_err(|e| StressError::Dataset(e.into()))? {
        outputs::Existing::Missing
        | outputs::Existing::Empty
        | outputs::Existing::Rigcal(outputs::STRESS_RUN) => {}
        _ => {
            return Err(StressError::Output {
                path: out.to_path_buf(),
                message:
                    "is not empty and holds no stress run (no stress.json); choose a new or empty \
                          directory",
            })
        }
    }
    std::fs::create_dir_all(out.join(POINTS_DIR)).map_err(|e| out_err(out, e))?;
    check_settings(
        out,
        &RunSettings {
            rigcal_version: env!("CARGO_PKG_VERSION").into(),
            scenario: base.clone(),
            methods: opts.methods.clone(),
            tolerances: opts.tolerances.clone(),
        },
    )?;
    let work = out.join(WORK_DIR);
    if work.exists() {
        std::fs::remove_dir_all(&work).map_err(|e| out_err(&work, e))?;
    }
    Ok(())
}

/// Runs the sweeps (skipping what an earlier run into `opts.out` finished), then writes `results.csv`, the
/// plots and `summary.md`.
pub fn run(opts: &StressOptions) -> Result<StressSummary, StressError> {
    if opts.sweeps.is_empty() {
        return Err(StressError::NoSweep);
    }
    let base = &opts.base.apply(&opts.scenario.scenario);
    let points = grid_points(opts, base)?;
    let out = &opts.out;
    prepare_output(opts, base)?;
    let work = out.join(WORK_DIR);
    let point_path = |p: &Point| out.join(POINTS_DIR).join(format!("{}.json", p.stem()));
    let done = |p: &Point| read_point(&point_path(p), opts.methods.len()).is_some();
    let pending: Vec<Point> = points.iter().copied().filter(|p| !done(p)).collect();
    let skipped = points.len() - pending.len();

    let needs_camera = base.cameras().next().is_some() && !pending.is_empty();
    let renderer = if needs_camera {
        Some(Renderer::new()?)
    } else {
        None
    };
    let inner: Option<&dyn CameraSource> = renderer.as_ref().map(|r| r as &dyn CameraSource);
    let cache = inner.map(RenderCache::new);
    let base_loaded = LoadedScenario {
        scenario: base.clone(),
        origin: opts.scenario.origin.clone(),
        base_dir: opts.scenario.base_dir.clone(),
    };

    let progress = opts.progress.as_ref();
    progress.start("stress", "points", pending.len() as u64);
    if skipped > 0 {
        progress.note(&format!(
            "{skipped} of {} points already done in {}",
            points.len(),
            out.display()
        ));
    }
    let recorded = Recorded::default();
    let limit = opts.max_points.unwrap_or(usize::MAX).min(pending.len());
    let next = AtomicUsize::new(0);
    let ran = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<StressError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..opts.jobs.max(1) {
            scope.spawn(|| loop {
                if failed.load(Ordering::Relaxed) {
                    return;
                }
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= limit {
                    return;
                }
                let p = pending[i];
                progress.current(&p.stem());
                let camera = cache.as_ref().map(|c| c as &dyn CameraSource);
                let result =
                    run_point(opts, &base_loaded, &p, camera, &recorded).and_then(|rows| {
                        let file = PointFile {
                            version: POINT_VERSION,
                            param: p.param,
                            value: p.value,
                            seed: p.seed,
                            rows,
                        };
                        dataset::write_atomic(&point_path(&p), &dataset::to_json_bytes(&file))
                            .map_err(StressError::from)
                    });
                match result {
                    Ok(()) => {
                        ran.fetch_add(1, Ordering::Relaxed);
                        progress.advance(1);
                    }
                    Err(e) => {
                        failed.store(true, Ordering::Relaxed);
                        let mut slot = first_error.lock().unwrap_or_else(|p| p.into_inner());
                        slot.get_or_insert(e);
                        return;
                    }
                }
            });
        }
    });
    progress.finish();
    if let Some(e) = first_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    if work.exists() {
        std::fs::remove_dir_all(&work).map_err(|e| out_err(&work, e))?;
    }

    // Rows of this run's grid, in grid order (sweep, value, seed), methods in list order.
    let mut rows = Vec::new();
    let mut complete = true;
    for p in &points {
        match read_point(&point_path(p), opts.methods.len()) {
            Some(f) => {
                rows.extend(f.rows.into_iter().map(|mut r| {
                    r.derive_metrics(base);
                    r
                }));
            }
            None => complete = false,
        }
    }
    let mut files = Vec::new();
    let columns = results::columns(base);
    let csv_path = out.join(RESULTS_FILE);
    dataset::write_atomic(&csv_path, results::to_csv(&columns, &rows).as_bytes())?;
    files.push(csv_path);
    files.extend(report::write(opts, &rows, complete)?);
    Ok(StressSummary {
        points_total: points.len(),
        points_skipped: skipped,
        points_run: ran.into_inner(),
        complete,
        camera_renders: cache.as_ref().map_or(0, |c| c.renders()),
        camera_reuses: cache.as_ref().map_or(0, |c| c.hits()),
        rows: rows.len(),
        files,
    })
}

/// The datasets of the sweeps' base scenario, one per seed, generated on first use: what a point whose
/// parameter changes only the nominal ([`Param::nominal_only`]) recorded.
#[derive(Default)]
struct Recorded {
    by_seed: Mutex<BTreeMap<u64, Result<PathBuf, Arc<GenerateError>>>>,
}

impl Recorded {
    /// The base dataset of `seed` (generated now if it is not yet), or why it could not be generated.
    fn dataset(
        &self,
        opts: &StressOptions,
        base: &LoadedScenario,
        seed: u64,
        hooks: GenerateHooks<'_>,
    ) -> Result<PathBuf, Arc<GenerateError>> {
        let mut map = self.by_seed.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(r) = map.get(&seed) {
            return r.clone();
        }
        let dir = opts.out.join(WORK_DIR).join(format!("recorded-seed{seed}"));
        let gen = GenerateOptions {
            seed,
            overwrite: true,
            ..Default::default()
        };
        let r = generate_with(base, &dir, &gen, hooks)
            .map(|_| dir)
            .map_err(Arc::new);
        map.insert(seed, r.clone());
        r
    }
}

/// `dst` as a copy of the dataset `src` whose manifest is `manifest`: frames and the static scene hard-linked
/// (copied where the file system cannot link), the capture log copied, the manifest written last as `generate`
/// does.
fn relabel_dataset(
    src: &Path,
    dst: &Path,
    manifest: &dataset::Manifest,
) -> Result<(), StressError> {
    fn link_or_copy(from: &Path, to: &Path) -> std::io::Result<()> {
        if std::fs::hard_link(from, to).is_err() {
            std::fs::copy(from, to)?;
        }
        Ok(())
    }
    fn link_tree(src: &Path, dst: &Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dst)?;
        for entry in std::fs::read_dir(src)? {
            let entry = entry?;
            let to = dst.join(entry.file_name());
            if entry.file_type()?.is_dir() {
                link_tree(&entry.path(), &to)?;
            } else {
                link_or_copy(&entry.path(), &to)?;
            }
        }
        Ok(())
    }
    link_tree(
        &src.join(dataset::FRAMES_DIR),
        &dst.join(dataset::FRAMES_DIR),
    )
    .map_err(|e| out_err(dst, e))?;
    std::fs::copy(
        src.join(dataset::CAPTURE_LOG_FILE),
        dst.join(dataset::CAPTURE_LOG_FILE),
    )
    .map_err(|e| out_err(dst, e))?;
    let static_scene = src.join(dataset::STATIC_SCENE_FILE);
    if static_scene.is_file() {
        link_or_copy(&static_scene, &dst.join(dataset::STATIC_SCENE_FILE))
            .map_err(|e| out_err(dst, e))?;
    }
    dataset::write_atomic(
        &dst.join(dataset::MANIFEST_FILE),
        &dataset::to_json_bytes(manifest),
    )?;
    Ok(())
}

/// Generate → solve (each method) → verify one point; its rows in method order.
fn run_point(
    opts: &StressOptions,
    base: &LoadedScenario,
    p: &Point,
    camera: Option<&dyn CameraSource>,
    recorded: &Recorded,
) -> Result<Vec<Row>, StressError> {
    let parent = if opts.keep { KEPT_DIR } else { WORK_DIR };
    let dir = opts.out.join(parent).join(p.stem());
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| out_err(&dir, e))?;
    }
    let key = (p.param, p.value, p.seed);
    let fail_all = |status: Status, message: String| {
        opts.methods
            .iter()
            .map(|&m| Row::failed(p.param, p.value, p.seed, m, status, message.clone()))
            .collect::<Vec<_>>()
    };
    let loaded = LoadedScenario {
        scenario: p.param.apply(&base.scenario, p.value)?,
        origin: base.origin.clone(),
        base_dir: base.base_dir.clone(),
    };
    let gen = GenerateOptions {
        seed: p.seed,
        overwrite: true,
        ..Default::default()
    };
    let hooks = GenerateHooks {
        camera,
        write_exr: opts.keep,
        write_scene: opts.keep,
        ..GenerateHooks::default()
    };
    if p.param.nominal_only() {
        // The sensors record the base's scans and images; only what the operator states differs.
        match recorded.dataset(opts, base, p.seed, hooks) {
            Ok(src) => relabel_dataset(&src, &dir, &manifest_for(&loaded.scenario, &gen))?,
            Err(e) => return Ok(fail_all(Status::GenerateFailed, e.to_string())),
        }
    } else if let Err(e) = generate_with(&loaded, &dir, &gen, hooks) {
        return Ok(fail_all(Status::GenerateFailed, e.to_string()));
    }
    let mut rows = Vec::with_capacity(opts.methods.len());
    let detector = SharedDetector::default();
    for &method in &opts.methods {
        let name = results::method_name(method);
        let cal = match solve::solve_dataset_with(&dir, method, Some(&detector)) {
            Ok(c) => c,
            Err(e) => {
                rows.push(Row::failed(
                    p.param,
                    p.value,
                    p.seed,
                    method,
                    Status::SolveFailed,
                    e.to_string(),
                ));
                continue;
            }
        };
        let cal_path = dir.join(format!("calibration-{name}.json"));
        dataset::write_atomic(&cal_path, &dataset::to_json_bytes(&cal))?;
        match verify::verify(
            &dir,
            &cal_path,
            &opts.tolerances,
            &dir.join(format!("verify-{name}")),
        ) {
            Ok(report) => rows.push(Row::measured(key, &cal, &report)),
            Err(e) => rows.push(Row::failed(
                p.param,
                p.value,
                p.seed,
                method,
                Status::VerifyFailed,
                e.to_string(),
            )),
        }
    }
    if !opts.keep {
        std::fs::remove_dir_all(&dir).map_err(|e| out_err(&dir, e))?;
    }
    Ok(rows)
}

/// The solver's chessboard detector, run once per image of a point however many methods solve it.
#[derive(Default)]
struct SharedDetector {
    found: Mutex<BTreeMap<u64, DetectorResult>>,
}

type DetectorResult = Result<Option<Vec<[f64; 2]>>, solve::BoardDetectionError>;

impl solve::BoardDetector for SharedDetector {
    fn detect(&self, image: &image::GrayImage, inner_corners: [u32; 2]) -> DetectorResult {
        use std::hash::{Hash, Hasher};
        let mut h = std::hash::DefaultHasher::new();
        (image.width(), image.height(), inner_corners).hash(&mut h);
        image.as_raw().hash(&mut h);
        let key = h.finish();
        if let Some(r) = self
            .found
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(&key)
        {
            return r.clone();
        }
        let r = solve::SubPixelDetector.detect(image, inner_corners);
        self.found
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(key, r.clone());
        r
    }
}

/// The grid values of each sweep with the rows that belong to them, for the report.
pub(crate) fn rows_by_sweep<'a>(
    sweeps: &'a [Sweep],
    rows: &'a [Row],
) -> Vec<(&'a Sweep, BTreeMap<usize, Vec<&'a Row>>)> {
    sweeps
        .iter()
        .map(|s| {
            let mut by_value: BTreeMap<usize, Vec<&Row>> = BTreeMap::new();
            for r in rows.iter().filter(|r| r.param == s.param) {
                if let Some(i) = s.values.iter().position(|&v| v == r.value) {
                    by_value.entry(i).or_default().push(r);
                }
            }
            (s, by_value)
        })
        .collect()
}
