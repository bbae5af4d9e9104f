//! `rigcal generate`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use rigcal::dataset::shard::Shard;
use rigcal::generate::{generate_with, GenerateHooks, GenerateOptions, GenerateSummary};
use rigcal::scenario::LoadedScenario;

use crate::progress::Bar;

#[derive(clap::Args)]
pub struct Args {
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
    shard: Option<Shard>,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let loaded = LoadedScenario::load(&a.scenario)?;
    let opts = GenerateOptions {
        seed: a.seed,
        ideal: a.ideal,
        perfect_operator: a.perfect_operator,
        overwrite: a.overwrite,
        sensors: a.sensors,
        shard: a.shard,
    };
    let summary = generate_dataset(&loaded, &a.out, &opts, !a.quiet)?;
    if !a.quiet {
        let returns: Vec<String> = summary
            .lidar_returns
            .iter()
            .map(|(k, v)| format!("{k}: {v} returns"))
            .collect();
        let what = a.shard.map(|s| format!(" (shard {s})")).unwrap_or_default();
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

/// Prints the scenario's warnings, then generates the dataset into `out` (with a progress bar when `bar`).
pub fn generate_dataset(
    loaded: &LoadedScenario,
    out: &Path,
    opts: &GenerateOptions,
    bar: bool,
) -> Result<GenerateSummary> {
    print_scenario_warnings(loaded);
    let progress = Bar::new(bar);
    let hooks = GenerateHooks {
        progress: &progress,
        ..GenerateHooks::default()
    };
    generate_with(loaded, out, opts, hooks).with_context(|| format!("generating {}", out.display()))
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
