//! The `rigcal` command line, one module per command. Library errors carry the file and field; this binary
//! adds context, draws the progress bars and decides exit codes: 0 success, 1 `verify` outside tolerance (or
//! a sensor not calibrated), 2 bad input or failure, 3 `solve` wrote a calibration in which a sensor is not
//! calibrated ([`rigcal::solve::EXIT_NOT_CALIBRATED`]), 4 `solve` calibrated every sensor in what its method
//! estimates but the nominal stands in for the rest ([`rigcal::solve::EXIT_NOMINAL_STANDS_IN`]: `paper`'s and
//! `exact`'s translations). `verify` on a dataset without ground truth (a real
//! recording) reports residuals only and exits 0 unless a sensor is not calibrated (docs/real-rig.md).

mod assets;
mod dataset;
mod demo;
mod export;
mod generate;
mod progress;
mod solve;
mod stress;
mod verify;

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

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
    Generate(generate::Args),
    /// Calibrate from the data alone (scans, images, nominal rig, capture log) and write calibration.json.
    Solve(solve::Args),
    /// The whole chain on the `paper` preset: generate → solve → verify, into `datasets/`.
    Demo(demo::Args),
    /// Compare a calibration with the dataset's ground truth; exit 0 within tolerances, 1 outside, 2 on bad input.
    /// Without ground truth (a real recording): says so, reports residuals only, no verdict, exit 0.
    Verify(verify::Args),
    /// Sweep the conditions that break calibration: generate → solve → verify per grid point and seed, then
    /// results.csv, a plot per sweep (SVG + PNG) and summary.md with the breaking points (docs/stress.md).
    Stress(stress::Args),
    /// Export a calibration for a vehicle stack: ROS 2 tf_static YAML, URDF, OpenCV and ROS camera_info YAML.
    Export(export::Args),
    /// Dataset tools.
    Dataset {
        #[command(subcommand)]
        command: dataset::Command,
    },
    /// Write the bundled glTF assets (targets at the `paper` dimensions, clutter) and the generated rigs
    /// (`scenarios/<rig>.toml`) into a directory.
    Assets(assets::AssetsArgs),
    /// Print a preset scenario as TOML (a starting point for your own).
    Scenario(assets::ScenarioArgs),
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Generate(a) => generate::run(a),
        Command::Solve(a) => solve::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Verify(a) => verify::run(a),
        Command::Stress(a) => stress::run(a),
        Command::Export(a) => export::run(a),
        Command::Dataset { command } => dataset::run(command),
        Command::Assets(a) => assets::run_assets(a),
        Command::Scenario(a) => assets::run_scenario(a),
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
