//! Camera images (`frames/NNNNNN/<camera>.png`): read through one function that bounds the decoder and
//! checks the image against the camera's datasheet before the solver sees it — a PNG, 8-bit (grey, grey +
//! alpha, RGB or RGBA: what a camera delivers), and exactly `width_px × height_px`.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use image::codecs::png::PngDecoder;
use image::{ColorType, DynamicImage, ImageDecoder};
use thiserror::Error;

use crate::rig::{CameraDatasheet, IMAGE_SIZE_PX};

#[derive(Debug, Error)]
pub enum PngError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Not a PNG, or a PNG the decoder cannot read (truncated, corrupt, beyond the size limits).
    #[error("{path}: not a readable PNG image: {message}")]
    Unreadable { path: PathBuf, message: String },
    /// A readable image that contradicts the camera's datasheet (size) or is not 8-bit.
    #[error("{path}: {message}")]
    Mismatch { path: PathBuf, message: String },
}

impl PngError {
    /// Whether the image exists and decodes but is not what the datasheet says (the dataset contradicts its
    /// manifest), as opposed to a missing or unreadable file.
    pub fn is_mismatch(&self) -> bool {
        matches!(self, PngError::Mismatch { .. })
    }
}

/// Reads `path` as a camera image of `camera` (`name`: the sensor, for the message).
pub fn read_camera_image(
    path: &Path,
    name: &str,
    camera: &CameraDatasheet,
) -> Result<DynamicImage, PngError> {
    let bytes = std::fs::read(path).map_err(|source| PngError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let unreadable = |e: image::ImageError| PngError::Unreadable {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(IMAGE_SIZE_PX[1]);
    limits.max_image_height = Some(IMAGE_SIZE_PX[1]);
    let decoder = PngDecoder::with_limits(Cursor::new(&bytes), limits).map_err(unreadable)?;
    let (w, h) = decoder.dimensions();
    let color = decoder.color_type();
    let mismatch = |message: String| PngError::Mismatch {
        path: path.to_path_buf(),
        message,
    };
    if !matches!(
        color,
        ColorType::L8 | ColorType::La8 | ColorType::Rgb8 | ColorType::Rgba8
    ) {
        return Err(mismatch(format!(
            "is a {color:?} image; rigcal reads 8-bit grey or RGB(A) images (L8, La8, Rgb8, Rgba8), as a camera \
             delivers them"
        )));
    }
    if (w, h) != (camera.width_px, camera.height_px) {
        return Err(mismatch(format!(
            "is {w}×{h} px, but the datasheet of camera {name:?} (manifest.json `nominal`) says {}×{} \
             (`width_px` × `height_px`)",
            camera.width_px, camera.height_px
        )));
    }
    DynamicImage::from_decoder(decoder).map_err(unreadable)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, img: &DynamicImage) -> PathBuf {
        let p = dir.join(name);
        img.save(&p).unwrap();
        p
    }

    #[test]
    fn an_image_is_checked_against_the_datasheet() {
        let dir = tempfile::tempdir().unwrap();
        let sheet = crate::rig::tests::camera();
        let good = write(
            dir.path(),
            "good.png",
            &DynamicImage::new_luma8(sheet.width_px, sheet.height_px),
        );
        let img = read_camera_image(&good, "camera", &sheet).unwrap();
        assert_eq!((img.width(), img.height()), (720, 576));

        let small = write(dir.path(), "small.png", &DynamicImage::new_rgb8(640, 480));
        let e = read_camera_image(&small, "camera", &sheet).unwrap_err();
        assert!(e.is_mismatch());
        let e = e.to_string();
        assert!(
            e.contains("small.png") && e.contains("640×480") && e.contains("720×576"),
            "{e}"
        );

        let deep = write(dir.path(), "deep.png", &DynamicImage::new_luma16(720, 576));
        let e = read_camera_image(&deep, "camera", &sheet)
            .unwrap_err()
            .to_string();
        assert!(e.contains("deep.png") && e.contains("8-bit"), "{e}");

        let junk = dir.path().join("junk.png");
        std::fs::write(&junk, b"not a png").unwrap();
        let e = read_camera_image(&junk, "camera", &sheet).unwrap_err();
        assert!(!e.is_mismatch());
        assert!(e.to_string().contains("junk.png"), "{e}");
        let e = read_camera_image(&dir.path().join("missing.png"), "camera", &sheet).unwrap_err();
        assert!(!e.is_mismatch() && e.to_string().contains("missing.png"));
    }
}
