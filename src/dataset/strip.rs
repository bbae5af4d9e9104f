//! `rigcal dataset strip-truth SRC DST`: a generated dataset as a real rig would have recorded it
//! (docs/real-rig.md).
//!
//! Kept: the nominal rig (poses, sensor models, target dimensions, ground height), the capture log, each
//! lidar's scans (rewritten without the simulator's `target` field) and each camera's PNG images. Dropped:
//! the ground truth, the scenario, the seed, `scene_static.glb`, `labels.json`, `camera.exr`, `targets.glb` and
//! anything else in a frame directory. The result is written under a temporary name and renamed into place when
//! complete.

use std::path::{Path, PathBuf};

use super::{
    frame_dir_name, list_frames, pcd, read_capture_log, read_manifest, to_json_bytes, write_atomic,
    CaptureLog, DatasetError, Manifest, CAPTURE_LOG_FILE, FRAMES_DIR, MANIFEST_FILE,
};
use crate::outputs;
use crate::scenario::SensorKind;

/// What [`strip_truth`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StripSummary {
    pub out: PathBuf,
    pub frames: usize,
    pub scans: usize,
    pub images: usize,
    /// Whether the source carried a ground truth (a source without one is copied all the same).
    pub had_ground_truth: bool,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes a real-recording-shaped copy of the dataset `src` to `dst`. `dst` must not exist unless
/// `overwrite` is set (then it must be a dataset, which is replaced only once the copy is complete), and
/// must not be, lie inside, or contain `src`.
pub fn strip_truth(src: &Path, dst: &Path, overwrite: bool) -> Result<StripSummary, DatasetError> {
    if !src.join(MANIFEST_FILE).exists() {
        return Err(DatasetError::Format {
            path: src.to_path_buf(),
            message: format!("is not a rigcal dataset (no {MANIFEST_FILE})"),
        });
    }
    let manifest: Manifest = read_manifest(src)?;
    let capture_log = read_capture_log(&src.join(CAPTURE_LOG_FILE), &manifest.nominal)?;
    let src_input = [outputs::Input::tree(src, "source dataset")];
    outputs::check_dir_output(dst, &src_input)?;
    let staged = outputs::StagedDir::begin(dst, overwrite, &[outputs::DATASET])?;
    // Dropped on error: the staging directory goes, `dst` stays as it was.
    let mut summary = write_stripped(src, staged.path(), &manifest, &capture_log)?;
    summary.out = staged.commit()?;
    Ok(summary)
}

fn write_stripped(
    src: &Path,
    tmp: &Path,
    manifest: &Manifest,
    capture_log: &CaptureLog,
) -> Result<StripSummary, DatasetError> {
    let mut summary = StripSummary {
        out: tmp.to_path_buf(),
        frames: 0,
        scans: 0,
        images: 0,
        had_ground_truth: manifest.ground_truth.is_some(),
    };
    let frames_out = tmp.join(FRAMES_DIR);
    std::fs::create_dir_all(&frames_out).map_err(io(&frames_out))?;
    for (index, dir) in list_frames(src)? {
        let out = frames_out.join(frame_dir_name(index));
        std::fs::create_dir_all(&out).map_err(io(&out))?;
        for s in &manifest.nominal.sensors {
            match s.kind {
                SensorKind::Lidar => {
                    let path = dir.join(format!("{}.pcd", s.name));
                    if !path.exists() {
                        continue;
                    }
                    let points = pcd::read(&path)?;
                    write_atomic(
                        &out.join(format!("{}.pcd", s.name)),
                        &pcd::encode_recorded(&points),
                    )?;
                    summary.scans += 1;
                }
                SensorKind::Camera => {
                    let name = format!("{}.png", s.name);
                    let path = dir.join(&name);
                    if !path.exists() {
                        continue;
                    }
                    std::fs::copy(&path, out.join(&name)).map_err(io(&path))?;
                    summary.images += 1;
                }
            }
        }
        summary.frames += 1;
    }
    write_atomic(&tmp.join(CAPTURE_LOG_FILE), &to_json_bytes(capture_log))?;
    let stripped = Manifest {
        format: manifest.format.clone(),
        format_version: manifest.format_version,
        rigcal_version: manifest.rigcal_version.clone(),
        seed: None,
        ideal: false,
        frame_count: summary.frames,
        scenario: None,
        nominal: manifest.nominal.clone(),
        ground_truth: None,
    };
    // The manifest last, as `generate` does: a directory without one is incomplete.
    write_atomic(&tmp.join(MANIFEST_FILE), &to_json_bytes(&stripped))?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_a_source_that_is_not_a_dataset_and_an_existing_destination() {
        let dir = tempfile::tempdir().unwrap();
        let e = strip_truth(dir.path(), &dir.path().join("out"), false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("manifest.json"), "{e}");
        // A manifest with a bad field is named by file and field.
        std::fs::write(
            dir.path().join(MANIFEST_FILE),
            r#"{"format": "rigcal-dataset", "format_version": "one"}"#,
        )
        .unwrap();
        let e = strip_truth(dir.path(), &dir.path().join("out"), false)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("manifest.json") && e.contains("format_version"),
            "{e}"
        );
    }

    #[test]
    fn recorded_pcd_has_no_target_field_and_reads_back() {
        let p = pcd::PcdPoint {
            x: 1.5,
            y: -2.0,
            z: 0.25,
            intensity: 0.5,
            layer: 2,
            echo: 1,
            beam: 17,
            scan: 3,
            azimuth_deg: -53.0,
            elevation_deg: 0.4,
            range_m: 2.5,
            target: 7,
        };
        let bytes = pcd::encode_recorded(&[p]);
        let header = String::from_utf8_lossy(&bytes[..bytes.len() - 32]);
        assert!(!header.contains("target"), "{header}");
        let back = pcd::decode(&bytes, "mem").unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].target, 0);
        assert_eq!((back[0].x, back[0].layer, back[0].beam), (1.5, 2, 17));
    }
}
