//! `rigcal verify`, and the tolerance flags `demo` and `stress` share with it.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use rigcal::{outputs, verify};

#[derive(clap::Args)]
pub struct Args {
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
}

pub fn run(a: Args) -> Result<ExitCode> {
    let calibration = a
        .calibration
        .unwrap_or_else(|| a.dataset.join("calibration.json"));
    let out = a.out.unwrap_or_else(|| a.dataset.join("verify"));
    let passed = verify_into(&a.dataset, &calibration, &out, &a.tolerances.tolerances())?;
    Ok(if passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

#[derive(clap::Args)]
pub struct ToleranceArgs {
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
    pub fn tolerances(&self) -> verify::Tolerances {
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

/// Runs verify, writes report.json / report.md / index.html, prints the summary; returns whether it passed.
pub fn verify_into(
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
    println!("{}", verify::summary_markdown(&report).trim());
    println!("\nreport: {}", out.join("report.md").display());
    println!("page: {}", out.join(verify::html::INDEX_FILE).display());
    for p in &report.pictures {
        println!("picture: {}", p.display());
    }
    created.keep();
    // Without ground truth only a sensor the solve could not calibrate fails the run.
    Ok(report.passed() || (!report.has_ground_truth && report.not_calibrated.is_empty()))
}
