//! `rigcal demo`: `generate`, `solve` and `verify` in a row, as the commands run them.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use rigcal::generate::GenerateOptions;
use rigcal::scenario::LoadedScenario;

use crate::solve::MethodArg;
use crate::verify::ToleranceArgs;

#[derive(clap::Args)]
pub struct Args {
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
}

pub fn run(a: Args) -> Result<ExitCode> {
    let loaded = LoadedScenario::load(&a.scenario)?;
    let out = a.out.unwrap_or_else(|| {
        PathBuf::from("datasets").join(format!("demo-{}", loaded.scenario.name))
    });
    let opts = GenerateOptions {
        seed: a.seed,
        ideal: a.ideal,
        overwrite: true,
        ..GenerateOptions::default()
    };
    eprintln!(
        "1/3 generate `{}` → {}",
        loaded.scenario.name,
        out.display()
    );
    crate::generate::generate_dataset(&loaded, &out, &opts, true)?;
    eprintln!("2/3 solve");
    let calibration = out.join("calibration.json");
    // A sensor left uncalibrated fails verify, which says why.
    crate::solve::solve_into(&out, &calibration, a.method.into())?;
    eprintln!("3/3 verify");
    let passed = crate::verify::verify_into(
        &out,
        &calibration,
        &out.join("verify"),
        &a.tolerances.tolerances(),
    )?;
    Ok(if passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
