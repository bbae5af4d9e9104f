//! `rigcal assets` and `rigcal scenario`: what rigcal bundles, written out.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use rigcal::scenario::{LoadedScenario, PRESETS};

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct AssetsArgs {
    #[arg(long, default_value = "assets")]
    out: PathBuf,
    #[command(subcommand)]
    what: Option<AssetsCommand>,
}

#[derive(clap::Subcommand)]
enum AssetsCommand {
    /// Write the test site (a parking lot: rows of parked cars, kerbs, lamp posts, a building façade with
    /// windows, a fence; src/scene/site.rs) as one GLB, y-up, metres: what `builtin:site:N` places.
    Site {
        /// Total triangles, 100000 … 10000000 (the cars take what the fixed parts leave; within 1 %).
        #[arg(long, default_value_t = rigcal::scene::site::SITE_DEFAULT_TRIANGLES)]
        triangles: usize,
        /// The GLB file to write.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(clap::Args)]
pub struct ScenarioArgs {
    /// Preset name.
    name: String,
}

pub fn run_assets(a: AssetsArgs) -> Result<ExitCode> {
    if let Some(AssetsCommand::Site { triangles, out }) = a.what {
        rigcal::outputs::check_file_output(&out, &[])?;
        let scene = rigcal::scene::site::site(triangles)?;
        let glb = rigcal::scene::gltf_io::write_glb(&scene)?;
        rigcal::dataset::write_atomic(&out, &glb)?;
        println!(
            "{}: {} triangles, {} objects, {} bytes",
            out.display(),
            scene.triangle_count(),
            scene.objects.len(),
            glb.len()
        );
        return Ok(ExitCode::SUCCESS);
    }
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
    let rigs = rigcal::scenario::rigs::generated();
    for (file, text) in rigs
        .into_iter()
        .chain([rigcal::scenario::rigs::paper_site()])
    {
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
