//! The `rigcal` command line. Library errors carry the file and field; this binary adds context and
//! decides exit codes: 0 success, 1 `verify` outside tolerance (or a sensor not calibrated), 2 bad input or
//! failure, 3 `solve` wrote a calibration in which a sensor is not calibrated ([`solve::EXIT_NOT_CALIBRATED`]).
//! `verify` on a dataset without ground truth (a real recording) reports residuals only and exits 0 unless a
//! sensor is not calibrated (docs/real-rig.md).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use rigcal::generate::{generate, GenerateOptions};
use rigcal::outputs;
use rigcal::scenario::{LoadedScenario, PRESETS};
use rigcal::{solve, verify};

#[derive(Parser)]
#[command(
    name = "rigcal",
    version,
    about = "Calibrate a two-lidar + CCD-camera vehicle rig, and prove it"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a labelled synthetic dataset from a scenario (a preset name or a TOML file).
    Generate {
        /// Preset name (`paper`, `small`) or path to a scenario TOML file.
        #[arg(long, default_value = "paper")]
        scenario: String,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Seed of every random stream (noise, fixed patterns, capture log).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// No noise, one ray per beam, no quantisation, no dropouts, ≥ 256 camera samples per pixel: the floor for
        /// verification. The operator's errors stay (see --perfect-operator).
        #[arg(long)]
        ideal: bool,
        /// A perfect operator: the solver is told the true translations, principal point and distortion (the
        /// rotations stay the design angles, the focal length the lens marking). For comparisons only; the
        /// manifest records it.
        #[arg(long)]
        perfect_operator: bool,
        /// Replace a dataset already at `--out`.
        #[arg(long)]
        overwrite: bool,
        /// Do not draw a progress bar.
        #[arg(long)]
        quiet: bool,
        /// Simulate only these sensors (comma-separated names); the manifest still describes the whole rig.
        #[arg(long, value_delimiter = ',')]
        sensors: Option<Vec<String>>,
        /// Write only shard I of N (0-based: frames f with f mod N = I) and a shard.json; join the shards
        /// with `rigcal dataset merge` (docs/dataset.md).
        #[arg(long, value_name = "I/N")]
        shard: Option<rigcal::dataset::shard::Shard>,
    },
    /// Calibrate from the data alone (scans, images, nominal rig, capture log) and write calibration.json.
    Solve {
        /// Dataset directory.
        dataset: PathBuf,
        /// Output file [default: DATASET/calibration.json].
        #[arg(long)]
        out: Option<PathBuf>,
        /// `paper`: the equations as printed (with ERRATA's corrections); `exact`: the true target geometry;
        /// `joint` (the default): exact, then every sensor's 6-DoF pose, the camera intrinsics and every
        /// placement refined together, with 1σ of each parameter.
        #[arg(long, value_enum, default_value_t = MethodArg::Joint)]
        method: MethodArg,
    },
    /// The whole chain on the `paper` preset: generate → solve → verify, into `datasets/`.
    Demo {
        /// Scenario preset or TOML file.
        #[arg(long, default_value = "paper")]
        scenario: String,
        /// Where the dataset goes [default: datasets/demo-SCENARIO].
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Noise-free data (the floor for verification).
        #[arg(long)]
        ideal: bool,
        #[arg(long, value_enum, default_value_t = MethodArg::Joint)]
        method: MethodArg,
        #[command(flatten)]
        tolerances: ToleranceArgs,
    },
    /// Compare a calibration with the dataset's ground truth; exit 0 within tolerances, 1 outside, 2 on bad input.
    /// Without ground truth (a real recording): says so, reports residuals only, no verdict, exit 0.
    Verify {
        /// Dataset directory.
        dataset: PathBuf,
        /// Calibration to verify [default: DATASET/calibration.json].
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Where report.json, report.md, index.html and the pictures go [default: DATASET/verify].
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        tolerances: ToleranceArgs,
    },
    /// Sweep the conditions that break calibration: generate → solve → verify per grid point and seed, then
    /// results.csv, a plot per sweep (SVG + PNG) and summary.md with the breaking points (docs/stress.md).
    Stress {
        /// Preset name (`paper`, `small`) or path to a scenario TOML file.
        #[arg(long, default_value = "paper")]
        scenario: String,
        /// `PARAM=START:STOP:STEPS[:log]`, one parameter per sweep (repeatable); `--list` names the parameters.
        #[arg(long = "sweep")]
        sweeps: Vec<String>,
        /// Built-in sweeps (repeatable): noise, reflectivity, camera, placement, operator, basin, or all.
        #[arg(long = "preset")]
        presets: Vec<String>,
        /// Seeds per grid point (0..K).
        #[arg(long, default_value_t = rigcal::stress::DEFAULT_SEEDS)]
        seeds: u64,
        /// Output directory; rerunning into it resumes [default: datasets/stress-PRESET].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Keep every point's dataset, calibrations and verify reports under OUT/datasets/.
        #[arg(long)]
        keep: bool,
        /// Points run at once [default: the number of CPUs].
        #[arg(long)]
        jobs: Option<usize>,
        /// Do not draw a progress bar.
        #[arg(long)]
        quiet: bool,
        /// Print the parameters and presets, and exit.
        #[arg(long)]
        list: bool,
        /// What the parameters that are not swept are held at: `scenario` (as written) or `quiet` (every
        /// sensor's noise off, so each sweep shows its parameter alone).
        #[arg(long, value_enum, default_value_t = BaseArg::Scenario)]
        base: BaseArg,
        /// Stop after this many points (a deliberate interruption, for testing resumption).
        #[arg(long, hide = true)]
        max_points: Option<usize>,
        #[command(flatten)]
        tolerances: ToleranceArgs,
    },
    /// Export a calibration for a vehicle stack: ROS 2 tf_static YAML, URDF, OpenCV and ROS camera_info YAML.
    Export {
        /// Dataset directory (its nominal rig gives the sensor kinds and the camera models).
        dataset: PathBuf,
        /// Calibration to export [default: DATASET/calibration.json].
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Output directory [default: DATASET/export].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Export a calibration in which a sensor is not calibrated (`"calibrated": false`): its pose is then
        /// the nominal, and every file says so beside it.
        #[arg(long)]
        allow_uncalibrated: bool,
    },
    /// Dataset tools.
    Dataset {
        #[command(subcommand)]
        command: DatasetCommand,
    },
    /// Write the bundled glTF assets (targets at the `paper` dimensions, clutter) and the generated rigs
    /// (`scenarios/<rig>.toml`) into a directory.
    Assets {
        #[arg(long, default_value = "assets")]
        out: PathBuf,
    },
    /// Print a preset scenario as TOML (a starting point for your own).
    Scenario {
        /// Preset name.
        name: String,
    },
}

#[derive(Subcommand)]
enum DatasetCommand {
    /// Join the shards of `generate --shard I/N` (all N of them) into the dataset an unsharded run writes.
    Merge {
        /// The shard directories, in any order.
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Output directory (must not exist, or be empty).
        #[arg(long)]
        out: PathBuf,
    },
    /// Copy a generated dataset as a real rig would have recorded it: no ground truth, scenario, labels,
    /// EXR or glTF; scans without the simulator's `target` field (docs/real-rig.md).
    StripTruth {
        /// The generated dataset.
        src: PathBuf,
        /// Where the copy goes (must not exist, unless --overwrite).
        dst: PathBuf,
        #[arg(long)]
        overwrite: bool,
    },
    /// Read a ROS 2 recording (rosbag2 in MCAP: a .mcap file or a rosbag2 directory) as a dataset without
    /// ground truth, cut into standing frames by the capture log's spans (docs/dataset.md, "ROS 2 bags").
    ImportBag {
        /// The bag: a .mcap file, or a rosbag2 directory holding metadata.yaml and its .mcap files.
        bag: PathBuf,
        /// The operator's capture log, each frame with its span (`start_stamp_ns`, `stop_stamp_ns`).
        #[arg(long)]
        capture_log: PathBuf,
        /// The nominal rig with every σ, the datasheets and the targets: a rig description, or a dataset
        /// manifest (its `nominal` is taken).
        #[arg(long)]
        nominal: PathBuf,
        /// Output dataset directory (must not exist, or be empty, unless --overwrite).
        #[arg(long)]
        out: PathBuf,
        /// The topic of a sensor, `SENSOR=TOPIC` (repeatable); a sensor not named is found by message type.
        #[arg(long = "topic", value_name = "SENSOR=TOPIC")]
        topics: Vec<String>,
        /// Take the sensor poses from the bag's /tf_static and the camera intrinsics from its CameraInfo
        /// (the σ, datasheets and targets still from --nominal).
        #[arg(long)]
        nominal_from_bag: bool,
        #[arg(long)]
        overwrite: bool,
    },
    /// Write a dataset as a ROS 2 bag (rosbag2 MCAP) for ros2 bag play, Foxglove and RViz, and its capture
    /// log with the spans of the synthesised timeline beside it (BAG.capture_log.json).
    ExportBag {
        /// The dataset.
        dir: PathBuf,
        /// The bag file to write (.mcap).
        #[arg(long)]
        out: PathBuf,
        /// A calibration (calibration.json) to add to /tf_static as a second tree (`*_calibrated` frames).
        #[arg(long)]
        calibration: Option<PathBuf>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum BaseArg {
    Scenario,
    Quiet,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Paper,
    Exact,
    Joint,
}

impl From<MethodArg> for solve::Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Paper => solve::Method::Paper,
            MethodArg::Exact => solve::Method::Exact,
            MethodArg::Joint => solve::Method::Joint,
        }
    }
}

/// At most this many scenario warnings are printed one by one; the rest are counted.
const MAX_PRINTED_WARNINGS: usize = 20;

/// Prints the scenario's named warnings (`warning: <name>: <message>`) on stderr, before anything is rendered.
fn print_scenario_warnings(loaded: &LoadedScenario) {
    let warnings = loaded.scenario.warnings();
    for w in warnings.iter().take(MAX_PRINTED_WARNINGS) {
        eprintln!("warning: {}: {}", w.name, w.message);
    }
    if warnings.len() > MAX_PRINTED_WARNINGS {
        eprintln!(
            "warning: … and {} more warnings of scenario {}",
            warnings.len() - MAX_PRINTED_WARNINGS,
            loaded.origin
        );
    }
    if !warnings.is_empty() {
        eprintln!(
            "warning: scenario {} has {} warning(s): the dataset is generated, but what they name will not \
             calibrate (docs/scenario.md, \"Validation and warnings\")",
            loaded.origin,
            warnings.len()
        );
    }
}

/// Solves `dataset` and writes the calibration to `out`; prints a summary.
/// Solves `dataset` into `out`; `Ok(false)` when a sensor of the written calibration is not calibrated.
fn run_solve(dataset: &Path, out: &Path, method: MethodArg) -> Result<bool> {
    outputs::check_file_output(out, &outputs::dataset_inputs(dataset))?;
    let spinner = indicatif::ProgressBar::new_spinner();
    spinner.set_message(format!("solving {}", dataset.display()));
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let cal = solve::solve_dataset(dataset, method.into());
    spinner.finish_and_clear();
    let cal = cal.with_context(|| format!("solving {}", dataset.display()))?;
    rigcal::dataset::write_atomic(out, &rigcal::dataset::to_json_bytes(&cal))?;
    println!(
        "| sensor | roll (°) | pitch (°) | yaw (°) | focal (mm) | calibrated |\n|---|---|---|---|---|---|"
    );
    for s in &cal.sensors {
        println!(
            "| {} | {:.4} | {:.4} | {:.4} | {} | {} |",
            s.name,
            s.rotation_deg[0],
            s.rotation_deg[1],
            s.rotation_deg[2],
            s.focal_mm
                .map(|f| format!("{f:.4}"))
                .unwrap_or_else(|| "—".into()),
            if s.calibrated {
                "yes"
            } else {
                "**NO** (not a result)"
            }
        );
    }
    for w in &cal.warnings {
        println!("warning: {}", serde_json::to_string(w).unwrap_or_default());
    }
    println!("calibration: {}", out.display());
    let mut all = true;
    for s in cal.uncalibrated() {
        all = false;
        eprintln!(
            "error: {} is NOT calibrated: {}",
            s.name,
            s.not_calibrated.join("; ")
        );
    }
    if !all {
        eprintln!(
            "calibration.json marks it `\"calibrated\": false`; its pose there is not a result (exit code {})",
            solve::EXIT_NOT_CALIBRATED
        );
    }
    Ok(all)
}

#[derive(clap::Args)]
struct ToleranceArgs {
    /// Rotation tolerance of every sensor pair's relative pose (total angle), degrees.
    #[arg(long, default_value_t = verify::DEFAULT_RELATIVE_ROTATION_TOLERANCE_DEG)]
    relative_rotation_tol_deg: f64,
    /// Translation tolerance of every sensor pair's relative pose, metres.
    #[arg(long, default_value_t = verify::DEFAULT_RELATIVE_TRANSLATION_TOLERANCE_M)]
    relative_translation_tol_m: f64,
    /// Height tolerance of every sensor, metres.
    #[arg(long, default_value_t = verify::DEFAULT_HEIGHT_TOLERANCE_M)]
    height_tol_m: f64,
    /// Focal-length tolerance, percent.
    #[arg(long, default_value_t = verify::DEFAULT_FOCAL_TOLERANCE_PCT)]
    focal_tol_pct: f64,
    /// RMS tolerance of every lidar's target returns in the camera image, pixels.
    #[arg(long, default_value_t = verify::DEFAULT_OVERLAY_TOLERANCE_PX)]
    overlay_tol_px: f64,
    /// RMS reprojection tolerance of the ground-truth corners with the gauge removed, pixels.
    #[arg(long, default_value_t = verify::DEFAULT_REPROJECTION_TOLERANCE_PX)]
    reprojection_tol_px: f64,
    /// Absolute errors (each sensor's pose, the gauge) within this many of their stated 1σ.
    #[arg(long, default_value_t = verify::DEFAULT_ABSOLUTE_SIGMAS)]
    absolute_tol_sigmas: f64,
}

impl ToleranceArgs {
    fn tolerances(&self) -> verify::Tolerances {
        verify::Tolerances {
            relative_rotation_deg: self.relative_rotation_tol_deg,
            relative_translation_m: self.relative_translation_tol_m,
            height_m: self.height_tol_m,
            focal_pct: self.focal_tol_pct,
            overlay_rms_px: self.overlay_tol_px,
            reprojection_rms_px: self.reprojection_tol_px,
            absolute_sigmas: self.absolute_tol_sigmas,
        }
    }
}

/// Runs verify, writes report.json / report.md / index.html, prints the table; returns whether it passed.
fn run_verify(
    dataset: &Path,
    calibration: &Path,
    out: &Path,
    tolerances: &verify::Tolerances,
) -> Result<bool> {
    let mut inputs = outputs::dataset_inputs(dataset);
    inputs.push(outputs::Input::at(calibration, "calibration"));
    outputs::check_dir_output(out, &inputs)?;
    // Removed again (with what went into it) if verify fails: a failed run leaves no empty directory.
    let created = outputs::CreatedDirs::create(out)?;
    let report = verify::verify(dataset, calibration, tolerances, out).with_context(|| {
        format!(
            "verifying {} against {}",
            calibration.display(),
            dataset.display()
        )
    })?;
    let md = verify::to_markdown(&report);
    let json = rigcal::dataset::to_json_bytes(&report);
    rigcal::dataset::write_atomic(&out.join("report.json"), &json)?;
    rigcal::dataset::write_atomic(&out.join("report.md"), md.as_bytes())?;
    // One self-contained page: the verdict, the tables and every picture, for a browser opened from disk.
    let html = verify::html::page(&report, &md, &String::from_utf8_lossy(&json))?;
    rigcal::dataset::write_atomic(&out.join(verify::html::INDEX_FILE), html.as_bytes())?;
    let table: String = md
        .lines()
        .take_while(|l| !l.starts_with("## Pictures"))
        .filter(|l| !l.starts_with("![") && !l.starts_with("# rigcal verify"))
        .collect::<Vec<_>>()
        .join("\n");
    println!("{}", table.trim());
    println!("\nreport: {}", out.join("report.md").display());
    println!("page: {}", out.join(verify::html::INDEX_FILE).display());
    for p in &report.pictures {
        println!("picture: {}", p.display());
    }
    created.keep();
    // Without ground truth only a sensor the solve could not calibrate fails the run.
    Ok(report.passed() || (!report.has_ground_truth && report.not_calibrated.is_empty()))
}

struct StressArgs {
    scenario: String,
    sweeps: Vec<String>,
    presets: Vec<String>,
    seeds: u64,
    out: Option<PathBuf>,
    keep: bool,
    jobs: Option<usize>,
    quiet: bool,
    list: bool,
    base: rigcal::stress::Base,
    max_points: Option<usize>,
    tolerances: verify::Tolerances,
}

fn run_stress(a: StressArgs) -> Result<ExitCode> {
    use rigcal::stress;
    if a.list {
        println!("parameters (--sweep PARAM=START:STOP:STEPS[:log]):");
        for p in stress::ALL_PARAMS {
            let unit = if p.unit().is_empty() { "—" } else { p.unit() };
            println!("  {:<26} [{unit}] {}", p.name(), p.description());
        }
        println!("presets (--preset NAME, or all):");
        for p in stress::PRESETS {
            println!("  {:<13} {}: {}", p.name, p.description, p.sweeps.join(" "));
        }
        return Ok(ExitCode::SUCCESS);
    }
    let loaded = LoadedScenario::load(&a.scenario)?;
    let mut sweeps = stress::preset_sweeps(&a.presets)?;
    for s in &a.sweeps {
        sweeps.push(stress::Sweep::parse(s)?);
    }
    if a.seeds == 0 {
        anyhow::bail!("--seeds must be at least 1");
    }
    let out = a.out.unwrap_or_else(|| {
        let name = if a.presets.is_empty() {
            "custom".to_string()
        } else {
            a.presets.join("-")
        };
        PathBuf::from("datasets").join(format!("stress-{name}"))
    });
    let mut opts = stress::StressOptions::new(loaded, sweeps, a.seeds, out.clone());
    opts.keep = a.keep;
    opts.progress = !a.quiet;
    opts.tolerances = a.tolerances;
    opts.max_points = a.max_points;
    opts.base = a.base;
    if let Some(j) = a.jobs {
        opts.jobs = j.max(1);
    }
    let start = std::time::Instant::now();
    let summary =
        stress::run(&opts).with_context(|| format!("stress run into {}", out.display()))?;
    eprintln!(
        "{} of {} points run ({} done before), {} rows; camera frames rendered {} times, reused {} times; {:.1} s",
        summary.points_run,
        summary.points_total,
        summary.points_skipped,
        summary.rows,
        summary.camera_renders,
        summary.camera_reuses,
        start.elapsed().as_secs_f64()
    );
    if !summary.complete {
        eprintln!("incomplete: rerun the same command to finish the remaining points");
    }
    for f in &summary.files {
        println!("{}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Generate {
            scenario,
            out,
            seed,
            ideal,
            perfect_operator,
            overwrite,
            quiet,
            sensors,
            shard,
        } => {
            let loaded = LoadedScenario::load(&scenario)?;
            print_scenario_warnings(&loaded);
            let opts = GenerateOptions {
                seed,
                ideal,
                perfect_operator,
                overwrite,
                progress: !quiet,
                sensors,
                shard,
            };
            let summary = generate(&loaded, &out, &opts)
                .with_context(|| format!("generating {}", out.display()))?;
            if !quiet {
                let returns: Vec<String> = summary
                    .lidar_returns
                    .iter()
                    .map(|(k, v)| format!("{k}: {v} returns"))
                    .collect();
                let what = shard.map(|s| format!(" (shard {s})")).unwrap_or_default();
                eprintln!(
                    "wrote {} frames{what} of `{}` to {} ({})",
                    summary.frames,
                    loaded.scenario.name,
                    summary.out.display(),
                    returns.join(", ")
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Dataset {
            command: DatasetCommand::Merge { shards, out },
        } => {
            let summary = rigcal::dataset::shard::merge(&shards, &out)
                .with_context(|| format!("merging into {}", out.display()))?;
            eprintln!(
                "merged {} shards, {} frames, into {}",
                summary.shards,
                summary.frames,
                summary.out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Solve {
            dataset,
            out,
            method,
        } => {
            let out = out.unwrap_or_else(|| dataset.join("calibration.json"));
            Ok(if run_solve(&dataset, &out, method)? {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(solve::EXIT_NOT_CALIBRATED)
            })
        }
        Command::Demo {
            scenario,
            out,
            seed,
            ideal,
            method,
            tolerances,
        } => {
            let loaded = LoadedScenario::load(&scenario)?;
            print_scenario_warnings(&loaded);
            let out = out.unwrap_or_else(|| {
                PathBuf::from("datasets").join(format!("demo-{}", loaded.scenario.name))
            });
            let opts = GenerateOptions {
                seed,
                ideal,
                perfect_operator: false,
                overwrite: true,
                progress: true,
                sensors: None,
                shard: None,
            };
            eprintln!(
                "1/3 generate `{}` → {}",
                loaded.scenario.name,
                out.display()
            );
            generate(&loaded, &out, &opts)
                .with_context(|| format!("generating {}", out.display()))?;
            eprintln!("2/3 solve");
            let calibration = out.join("calibration.json");
            // A sensor left uncalibrated fails verify, which says why.
            run_solve(&out, &calibration, method)?;
            eprintln!("3/3 verify");
            let passed = run_verify(
                &out,
                &calibration,
                &out.join("verify"),
                &tolerances.tolerances(),
            )?;
            Ok(if passed {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Verify {
            dataset,
            calibration,
            out,
            tolerances,
        } => {
            let calibration = calibration.unwrap_or_else(|| dataset.join("calibration.json"));
            let out = out.unwrap_or_else(|| dataset.join("verify"));
            let passed = run_verify(&dataset, &calibration, &out, &tolerances.tolerances())?;
            Ok(if passed {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Stress {
            scenario,
            sweeps,
            presets,
            seeds,
            out,
            keep,
            jobs,
            quiet,
            list,
            base,
            max_points,
            tolerances,
        } => run_stress(StressArgs {
            scenario,
            sweeps,
            presets,
            seeds,
            out,
            keep,
            jobs,
            quiet,
            list,
            base: match base {
                BaseArg::Scenario => rigcal::stress::Base::Scenario,
                BaseArg::Quiet => rigcal::stress::Base::Quiet,
            },
            max_points,
            tolerances: tolerances.tolerances(),
        }),
        Command::Export {
            dataset,
            calibration,
            out,
            allow_uncalibrated,
        } => {
            let calibration = calibration.unwrap_or_else(|| dataset.join("calibration.json"));
            let out = out.unwrap_or_else(|| dataset.join("export"));
            let rig = rigcal::export::ExportRig::load(&calibration, &dataset, allow_uncalibrated)
                .with_context(|| {
                format!(
                    "exporting {} (rig of {})",
                    calibration.display(),
                    dataset.display()
                )
            })?;
            let mut inputs = outputs::dataset_inputs(&dataset);
            inputs.push(outputs::Input::at(&calibration, "calibration"));
            outputs::check_dir_output(&out, &inputs)?;
            let created = outputs::CreatedDirs::create(&out)?;
            for p in rig.write_all(&out)? {
                println!("{}", p.display());
            }
            for s in rig.uncalibrated() {
                println!(
                    "warning: {} is NOT calibrated; exported at the pose the solve was left with (the nominal), \
                     marked so in every file",
                    s.name
                );
            }
            created.keep();
            Ok(ExitCode::SUCCESS)
        }
        Command::Dataset {
            command:
                DatasetCommand::StripTruth {
                    src,
                    dst,
                    overwrite,
                },
        } => {
            let s =
                rigcal::dataset::strip::strip_truth(&src, &dst, overwrite).with_context(|| {
                    format!(
                        "stripping the ground truth of {} into {}",
                        src.display(),
                        dst.display()
                    )
                })?;
            if !s.had_ground_truth {
                eprintln!("note: {} had no ground truth already", src.display());
            }
            println!(
                "wrote {} ({} frames, {} point clouds, {} images; no ground truth, scenario, labels, EXR or glTF)",
                s.out.display(),
                s.frames,
                s.scans,
                s.images
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Dataset {
            command:
                DatasetCommand::ImportBag {
                    bag,
                    capture_log,
                    nominal,
                    out,
                    topics,
                    nominal_from_bag,
                    overwrite,
                },
        } => {
            let mut pairs = Vec::new();
            for t in &topics {
                let Some((sensor, topic)) = t.split_once('=') else {
                    anyhow::bail!(
                        "--topic {t:?}: expected SENSOR=TOPIC (e.g. lidar_left=/lidar_left/points)"
                    );
                };
                pairs.push((sensor.to_string(), topic.to_string()));
            }
            let opts = rigcal::dataset::bag::import::ImportOptions {
                bag: bag.clone(),
                capture_log,
                nominal,
                out: out.clone(),
                topics: pairs,
                nominal_from_bag,
                overwrite,
            };
            let s = rigcal::dataset::bag::import::import_bag(&opts).with_context(|| {
                format!("importing the bag {} into {}", bag.display(), out.display())
            })?;
            for note in &s.notes {
                eprintln!("note: {note}");
            }
            if s.no_return > 0 {
                eprintln!(
                    "note: {} points with a NaN or infinite coordinate (no return) left out",
                    s.no_return
                );
            }
            for (sensor, topic, n) in &s.topics {
                println!("{sensor}: {topic} ({n} messages kept)");
            }
            println!(
                "wrote {} ({} frames; no ground truth)",
                s.out.display(),
                s.frames
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Dataset {
            command:
                DatasetCommand::ExportBag {
                    dir,
                    out,
                    calibration,
                },
        } => {
            let s = rigcal::dataset::bag::export::export_bag(&dir, &out, calibration.as_deref())
                .with_context(|| {
                    format!("exporting {} as the bag {}", dir.display(), out.display())
                })?;
            for (topic, n) in &s.messages {
                println!("{topic}: {n} messages");
            }
            println!(
                "wrote {} ({} frames; /tf_static: {}{}) and {}",
                s.bag.display(),
                s.frames,
                if s.truth {
                    "ground truth"
                } else {
                    "nominal rig (no ground truth)"
                },
                if s.calibrated {
                    " + calibrated tree (*_calibrated)"
                } else {
                    ""
                },
                s.capture_log.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Assets { out } => {
            let dims = LoadedScenario::load("paper")?.scenario.targets;
            for (rel, bytes) in rigcal::scene::models::asset_files(&dims)? {
                let path = out.join(&rel);
                if let Some(dir) = path.parent() {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("creating {}", dir.display()))?;
                }
                rigcal::dataset::write_atomic(&path, &bytes)?;
                println!("{}", path.display());
            }
            // The generated rigs (src/scenario/rigs.rs, docs/scenario.md "Placement rules").
            let dir = out.join("scenarios");
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            for (file, text) in rigcal::scenario::rigs::generated() {
                let path = dir.join(file);
                rigcal::dataset::write_atomic(&path, text.as_bytes())?;
                println!("{}", path.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Scenario { name } => {
            let src = PRESETS
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, s)| *s)
                .with_context(|| {
                    format!(
                        "no preset named {name:?} (presets: {})",
                        PRESETS.iter().map(|p| p.0).collect::<Vec<_>>().join(", ")
                    )
                })?;
            print!("{src}");
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    // Mesa's Vulkan loader complains on every start when this is unset (headless CI, containers); give it
    // the temporary directory before any thread exists.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
