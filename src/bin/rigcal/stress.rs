//! `rigcal stress`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use rigcal::scenario::LoadedScenario;
use rigcal::stress;

use crate::progress::Bar;
use crate::verify::ToleranceArgs;

#[derive(clap::Args)]
pub struct Args {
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
    #[arg(long, default_value_t = stress::DEFAULT_SEEDS)]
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
}

/// [`stress::Base`] as clap parses it.
#[derive(Clone, Copy, clap::ValueEnum)]
enum BaseArg {
    Scenario,
    Quiet,
}

impl From<BaseArg> for stress::Base {
    fn from(b: BaseArg) -> Self {
        match b {
            BaseArg::Scenario => stress::Base::Scenario,
            BaseArg::Quiet => stress::Base::Quiet,
        }
    }
}

pub fn run(a: Args) -> Result<ExitCode> {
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
    opts.progress = Arc::new(Bar::new(!a.quiet));
    opts.tolerances = a.tolerances.tolerances();
    opts.max_points = a.max_points;
    opts.base = a.base.into();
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
