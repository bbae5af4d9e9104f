//! The `rigcal` command line. Library errors carry the file and field; this binary adds context and
//! decides exit codes: 0 success, 1 `verify` outside tolerance, 2 bad input or failure.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use rigcal::generate::{generate, GenerateOptions};
use rigcal::scenario::{LoadedScenario, PRESETS};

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
        /// No noise, one ray per beam, no quantisation, no dropouts: the floor for verification.
        #[arg(long)]
        ideal: bool,
        /// Replace a dataset already at `--out`.
        #[arg(long)]
        overwrite: bool,
        /// Do not draw a progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Write the bundled glTF assets (targets at the `paper` dimensions, clutter) into a directory.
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

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Generate {
            scenario,
            out,
            seed,
            ideal,
            overwrite,
            quiet,
        } => {
            let loaded = LoadedScenario::load(&scenario)?;
            let opts = GenerateOptions {
                seed,
                ideal,
                overwrite,
                progress: !quiet,
            };
            let summary = generate(&loaded, &out, &opts)
                .with_context(|| format!("generating {}", out.display()))?;
            if !quiet {
                let returns: Vec<String> = summary
                    .lidar_returns
                    .iter()
                    .map(|(k, v)| format!("{k}: {v} returns"))
                    .collect();
                eprintln!(
                    "wrote {} frames of `{}` to {} ({})",
                    summary.frames,
                    loaded.scenario.name,
                    summary.out.display(),
                    returns.join(", ")
                );
            }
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
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
