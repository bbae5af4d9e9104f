//! The CCD camera: a headless wgpu rasteriser ([`Renderer`]) producing linear irradiance, depth and target
//! ids ([`RenderedFrame`]), a CCD sensor model ([`ccd`]) turning irradiance into the 8-bit image the camera
//! delivers, the projection used for labels ([`project`]), chessboard corner labels ([`chessboard_labels`]),
//! and the per-frame files `camera.png` / `camera.exr` ([`write_png`], [`write_exr`]). See docs/camera.md.

pub mod ccd;
pub(crate) mod coverage;
mod distortion;
pub mod projection;
pub mod render;
pub mod testscene;

use std::path::{Path, PathBuf};

use glam::DVec3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::geometry::RigidTransform;
use crate::scenario::CameraModel;

pub use ccd::{expose, CameraImage, CcdModel};
pub use projection::{in_image, optical_from_vehicle, project};
pub use render::{Renderer, LAVAPIPE_HINT};

/// What can go wrong in the camera: no usable GPU (each such error says how to install lavapipe), a GPU
/// failure while rendering, an invalid camera model or scene, or a frame file that cannot be written or read.
#[derive(Debug, Error)]
pub enum CameraError {
    /// The Vulkan loader offers no adapter.
    #[error("no GPU for the camera renderer: no Vulkan adapter ({0}); {LAVAPIPE_HINT}")]
    NoAdapter(#[from] wgpu::RequestAdapterError),
    #[error("no GPU for the camera renderer: adapter {adapter} cannot blend R32Float targets (FLOAT32_BLENDABLE); {LAVAPIPE_HINT}")]
    NoFloatBlending { adapter: String },
    #[error("no GPU for the camera renderer: adapter {adapter} supports textures of at most {max_px} px (need {need_px}); {LAVAPIPE_HINT}")]
    TextureLimit {
        adapter: String,
        max_px: u32,
        need_px: u32,
    },
    #[error("no GPU for the camera renderer: cannot open the Vulkan device {adapter}: {source}; {LAVAPIPE_HINT}")]
    OpenDevice {
        adapter: String,
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// A wgpu validation error caught around a frame.
    #[error("GPU error while rendering: {0}")]
    Gpu(#[from] wgpu::Error),
    #[error("GPU error while rendering: waiting for the GPU: {0}")]
    Poll(#[from] wgpu::PollError),
    #[error("GPU error while rendering: buffer map callback lost: {0}")]
    MapCallbackLost(#[from] std::sync::mpsc::RecvError),
    #[error("GPU error while rendering: cannot map the read-back buffer: {0}")]
    Map(#[from] wgpu::BufferAsyncError),
    #[error("GPU error while rendering: cannot read the mapped buffer: {0}")]
    MapRange(#[from] wgpu::MapRangeError),
    /// bytemuck's cast error (not a `std::error::Error` without its `std` feature, so not a source).
    #[error("GPU error while rendering: coverage atlas read-back is not u32-aligned: {0:?}")]
    ReadbackLayout(bytemuck::PodCastError),
    /// A thread panicked while holding the renderer's kept coverage atlas.
    #[error("GPU error while rendering: coverage atlas cache poisoned")]
    AtlasCachePoisoned,
    /// The error of another caller's render of the same view, shared with every caller waiting for it.
    #[error(transparent)]
    Shared(std::sync::Arc<CameraError>),
    #[error("invalid camera model: {0}")]
    InvalidModel(String),
    #[error("invalid camera model: ccd.read_noise_e: {0}")]
    ReadNoise(#[source] rand_distr::NormalError),
    #[error("invalid scene for the camera: {0}")]
    InvalidScene(String),
    #[error("cannot write {path}: pixel buffer of {len} bytes does not match the {width}×{height} image size")]
    PngSize {
        path: PathBuf,
        len: usize,
        width: u32,
        height: u32,
    },
    #[error("cannot write {path}: {source}")]
    WritePng {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("cannot write {path}: channel lengths do not match the frame size")]
    ExrChannels { path: PathBuf },
    #[error("cannot write {path}: {source}")]
    WriteExr {
        path: PathBuf,
        #[source]
        source: exr::error::Error,
    },
    #[error("cannot read {path}: {source}")]
    ReadExr {
        path: PathBuf,
        #[source]
        source: exr::error::Error,
    },
    #[error("cannot read {path}: no layer")]
    ExrNoLayer { path: PathBuf },
}

/// One rendered frame before the sensor: row-major, top row first, `width × height` each.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedFrame {
    pub width: u32,
    pub height: u32,
    /// Mono linear irradiance at the sensor, box-filtered over each pixel, in the units of the scenario's
    /// `Lighting` (π × scene luminance: a white Lambertian surface facing the sun reads sun + sky).
    pub irradiance: Vec<f32>,
    /// Depth along the optical axis (metres) of the surface at each pixel centre; +∞ for sky.
    pub depth_m: Vec<f32>,
    /// `SceneObject::target_id` at each pixel centre (0 = background or sky).
    pub target_id: Vec<u32>,
}

/// Checks the camera fields the renderer relies on (the scenario validator checks the same ranges).
pub fn check_model(model: &CameraModel) -> Result<(), CameraError> {
    let ok = model.width_px >= 1
        && model.height_px >= 1
        && model.samples_per_pixel >= 1
        && model.fx_px().is_finite()
        && model.fx_px() > 0.0
        && model.fy_px().is_finite()
        && model.fy_px() > 0.0
        && model
            .principal_point_px
            .iter()
            .chain(&model.distortion)
            .all(|v| v.is_finite());
    if ok {
        Ok(())
    } else {
        Err(CameraError::InvalidModel(format!(
            "{}×{} px, f = {} mm, pitch {:?} µm, principal point {:?}, distortion {:?}, {} samples",
            model.width_px,
            model.height_px,
            model.focal_mm,
            model.pixel_pitch_um,
            model.principal_point_px,
            model.distortion,
            model.samples_per_pixel
        )))
    }
}

/// Ground truth of one chessboard in one camera frame (an entry of `labels.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChessboardLabel {
    /// The board's target id.
    pub target_id: u32,
    /// Inner-corner grid `[columns, rows]`.
    pub grid: [u32; 2],
    /// Pixel `[u, v]` of every inner corner, row-major (top row first, left to right as the corners were
    /// given), distortion applied; `null` for a corner behind the camera.
    pub corners_px: Vec<Option<[f64; 2]>>,
    /// Per corner: on the sensor and not occluded (the depth buffer at its pixel is not nearer).
    pub visible: Vec<bool>,
    /// Pixel of the board centre (the point the paper uses), `null` if behind the camera.
    pub centre_px: Option<[f64; 2]>,
    pub centre_visible: bool,
}

/// A corner counts as occluded when the depth buffer at its pixel is nearer than the corner by more than
/// this (metres) plus [`OCCLUSION_TOLERANCE_REL`] of its depth.
pub const OCCLUSION_TOLERANCE_M: f64 = 0.03;
pub const OCCLUSION_TOLERANCE_REL: f64 = 0.01;

/// Whether `point_in_vehicle`, seen at pixel `uv`, is on the sensor and not hidden in `frame`.
fn point_visible(
    model: &CameraModel,
    frame: &RenderedFrame,
    optical_from_vehicle: &RigidTransform,
    point_in_vehicle: DVec3,
    uv: Option<[f64; 2]>,
) -> bool {
    let Some(uv) = uv else { return false };
    if !in_image(model, uv) || frame.width != model.width_px || frame.height != model.height_px {
        return false;
    }
    let z = (*optical_from_vehicle * point_in_vehicle).z;
    let (u, v) = (
        uv[0].round().max(0.0) as usize,
        uv[1].round().max(0.0) as usize,
    );
    let (u, v) = (
        u.min(frame.width as usize - 1),
        v.min(frame.height as usize - 1),
    );
    let seen = frame.depth_m[v * frame.width as usize + u] as f64;
    seen >= z - (OCCLUSION_TOLERANCE_M + OCCLUSION_TOLERANCE_REL * z)
}

/// Labels one chessboard: `corners_in_vehicle` are its inner corners row-major (`grid[0]` per row,
/// `grid[1]` rows), `centre_in_vehicle` its centre; `frame` is the camera's rendered frame (its depth buffer
/// decides occlusion).
pub fn chessboard_labels(
    model: &CameraModel,
    vehicle_from_camera: &RigidTransform,
    frame: &RenderedFrame,
    target_id: u32,
    grid: [u32; 2],
    corners_in_vehicle: &[DVec3],
    centre_in_vehicle: DVec3,
) -> Result<ChessboardLabel, CameraError> {
    if corners_in_vehicle.len() != (grid[0] * grid[1]) as usize {
        return Err(CameraError::InvalidScene(format!(
            "chessboard {target_id}: {} corners given for a {}×{} grid",
            corners_in_vehicle.len(),
            grid[0],
            grid[1]
        )));
    }
    let ofv = optical_from_vehicle(vehicle_from_camera);
    let corners_px: Vec<Option<[f64; 2]>> = corners_in_vehicle
        .iter()
        .map(|&p| project(model, vehicle_from_camera, p))
        .collect();
    let visible = corners_in_vehicle
        .iter()
        .zip(&corners_px)
        .map(|(&p, &uv)| point_visible(model, frame, &ofv, p, uv))
        .collect();
    let centre_px = project(model, vehicle_from_camera, centre_in_vehicle);
    Ok(ChessboardLabel {
        target_id,
        grid,
        corners_px,
        visible,
        centre_px,
        centre_visible: point_visible(model, frame, &ofv, centre_in_vehicle, centre_px),
    })
}

/// Writes the camera image as an 8-bit greyscale PNG at `path`.
pub fn write_png(path: &Path, image: &CameraImage) -> Result<(), CameraError> {
    let buf = image::GrayImage::from_raw(image.width, image.height, image.pixels.clone())
        .ok_or_else(|| CameraError::PngSize {
            path: path.to_path_buf(),
            len: image.pixels.len(),
            width: image.width,
            height: image.height,
        })?;
    buf.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| CameraError::WritePng {
            path: path.to_path_buf(),
            source,
        })
}

/// EXR channel names of [`write_exr`].
pub const EXR_IRRADIANCE: &str = "Y";
pub const EXR_DEPTH: &str = "Z";
pub const EXR_TARGET_ID: &str = "target_id";

/// Writes the rendered frame as an OpenEXR file at `path`: channels `Y` (linear irradiance, f32), `Z`
/// (depth along the optical axis in metres, f32, +∞ for sky) and `target_id` (u32), ZIP-compressed scan
/// lines in increasing order.
pub fn write_exr(path: &Path, frame: &RenderedFrame) -> Result<(), CameraError> {
    use exr::prelude::*;
    let n = (frame.width * frame.height) as usize;
    if frame.irradiance.len() != n || frame.depth_m.len() != n || frame.target_id.len() != n {
        return Err(CameraError::ExrChannels {
            path: path.to_path_buf(),
        });
    }
    let channels = SmallVec::from_vec(vec![
        AnyChannel::new(EXR_IRRADIANCE, FlatSamples::F32(frame.irradiance.clone())),
        AnyChannel::new(EXR_DEPTH, FlatSamples::F32(frame.depth_m.clone())),
        AnyChannel::new(EXR_TARGET_ID, FlatSamples::U32(frame.target_id.clone())),
    ]);
    let layer = Layer::new(
        (frame.width as usize, frame.height as usize),
        LayerAttributes::named("camera"),
        Encoding {
            compression: Compression::ZIP16,
            blocks: Blocks::ScanLines,
            line_order: LineOrder::Increasing,
        },
        AnyChannels::sort(channels),
    );
    Image::from_layer(layer)
        .write()
        .non_parallel()
        .to_file(path)
        .map_err(|source| CameraError::WriteExr {
            path: path.to_path_buf(),
            source,
        })
}

/// Reads back a file written by [`write_exr`] (for tests and tools).
pub fn read_exr(path: &Path) -> Result<RenderedFrame, CameraError> {
    use exr::prelude::*;
    let image = read_all_flat_layers_from_file(path).map_err(|source| CameraError::ReadExr {
        path: path.to_path_buf(),
        source,
    })?;
    let layer = image
        .layer_data
        .first()
        .ok_or_else(|| CameraError::ExrNoLayer {
            path: path.to_path_buf(),
        })?;
    let (w, h) = (layer.size.0 as u32, layer.size.1 as u32);
    let mut frame = RenderedFrame {
        width: w,
        height: h,
        irradiance: Vec::new(),
        depth_m: Vec::new(),
        target_id: Vec::new(),
    };
    for ch in &layer.channel_data.list {
        let name = ch.name.to_string();
        match (name.as_str(), &ch.sample_data) {
            (EXR_IRRADIANCE, FlatSamples::F32(v)) => frame.irradiance = v.clone(),
            (EXR_DEPTH, FlatSamples::F32(v)) => frame.depth_m = v.clone(),
            (EXR_TARGET_ID, FlatSamples::U32(v)) => frame.target_id = v.clone(),
            _ => {}
        }
    }
    Ok(frame)
}
