//! `rigcal export`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use rigcal::outputs;

#[derive(clap::Args)]
pub struct Args {
    /// Dataset directory (its nominal rig gives the sensor kinds and the camera models).
    dataset: PathBuf,
    /// Calibration to export [default: DATASET/calibration.json].
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Output directory [default: DATASET/export].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Export a calibration in which a sensor is not calibrated (`"calibrated": false`), or in which the
    /// nominal stands in for a field the method did not estimate (`from_nominal`: `paper`'s and `exact`'s
    /// translations): those values are then the nominal, and every file says so beside them.
    #[arg(long)]
    allow_uncalibrated: bool,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let calibration = a
        .calibration
        .unwrap_or_else(|| a.dataset.join("calibration.json"));
    let out = a.out.unwrap_or_else(|| a.dataset.join("export"));
    let rig = rigcal::export::ExportRig::load(&calibration, &a.dataset, a.allow_uncalibrated)
        .with_context(|| {
            format!(
                "exporting {} (rig of {})",
                calibration.display(),
                a.dataset.display()
            )
        })?;
    let mut inputs = outputs::dataset_inputs(&a.dataset);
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
    for s in rig.with_nominal_fields() {
        println!(
            "warning: {}'s {} exported as the nominal (the calibration's method does not estimate it), marked \
             so in every file",
            s.name,
            s.from_nominal.join(", ")
        );
    }
    created.keep();
    Ok(ExitCode::SUCCESS)
}
