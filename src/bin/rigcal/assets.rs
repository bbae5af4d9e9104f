//! `rigcal assets` and `rigcal scenario`: what rigcal bundles, written out.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use rigcal::scenario::{LoadedScenario, PRESETS};

#[derive(clap::Args)]
pub struct AssetsArgs {
    #[arg(long, default_value = "assets")]
    out: PathBuf,
}

#[derive(clap::Args)]
pub struct ScenarioArgs {
    /// Preset name.
    name: String,
}

pub fn run_assets(a: AssetsArgs) -> Result<ExitCode> {
    let dims = LoadedScenario::load("paper")?.scenario.targets;
    for (rel, bytes) in rigcal::scene::models::asset_files(&dims)? {
        let path = a.out.join(&rel);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        rigcal::dataset::write_atomic(&path, &bytes)?;
        println!("{}", path.display());
    }
    // The generated rigs (src/scenario/rigs.rs, docs/scenario.md "Placement rules").
    let dir = a.out.join("scenarios");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    for (file, text) in rigcal::scenario::rigs::generated() {
        let path = dir.join(file);
        rigcal::dataset::write_atomic(&path, text.as_bytes())?;
        println!("{}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

pub fn run_scenario(a: ScenarioArgs) -> Result<ExitCode> {
    let name = a.name;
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
