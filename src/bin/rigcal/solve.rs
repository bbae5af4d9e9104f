//! `rigcal solve`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use rigcal::{outputs, solve};

#[derive(clap::Args)]
pub struct Args {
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
}

/// [`solve::Method`] as clap parses it (the library does not depend on clap).
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum MethodArg {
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

pub fn run(a: Args) -> Result<ExitCode> {
    let out = a.out.unwrap_or_else(|| a.dataset.join("calibration.json"));
    Ok(match solve_into(&a.dataset, &out, a.method.into())? {
        Solved::Calibrated => ExitCode::SUCCESS,
        Solved::NominalStandsIn => ExitCode::from(solve::EXIT_NOMINAL_STANDS_IN),
        Solved::NotCalibrated => ExitCode::from(solve::EXIT_NOT_CALIBRATED),
    })
}

/// What the written calibration holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solved {
    /// Every sensor calibrated, every field estimated.
    Calibrated,
    /// Every sensor calibrated in what the method estimates; some field is the nominal.
    NominalStandsIn,
    /// Some sensor not calibrated.
    NotCalibrated,
}

/// Solves `dataset` into `out` and prints a summary: what the written calibration holds.
pub fn solve_into(dataset: &Path, out: &Path, method: solve::Method) -> Result<Solved> {
    outputs::check_file_output(out, &outputs::dataset_inputs(dataset))?;
    let spinner = indicatif::ProgressBar::new_spinner();
    spinner.set_message(format!("solving {}", dataset.display()));
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let cal = solve::solve_dataset(dataset, method);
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
        return Ok(Solved::NotCalibrated);
    }
    let mut nominal = false;
    for s in cal.with_nominal_fields() {
        nominal = true;
        eprintln!(
            "note: {}'s {} is the nominal, not estimated by `--method {}` (`from_nominal` in calibration.json)",
            s.name,
            s.from_nominal.join(", "),
            method.name()
        );
    }
    Ok(if nominal {
        eprintln!(
            "every sensor is calibrated in what the method estimates; the nominal stands in for the rest (exit \
             code {}; `--method joint` estimates it)",
            solve::EXIT_NOMINAL_STANDS_IN
        );
        Solved::NominalStandsIn
    } else {
        Solved::Calibrated
    })
}
