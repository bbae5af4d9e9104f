//! The headless wgpu rasteriser: sun shadow map, metallic-roughness shading, and per-pixel area integration
//! of coverage.
//!
//! Everything is expressed in the camera optical frame (transformed on the CPU in f64, uploaded as f32), so
//! vertex precision does not depend on how far the camera is from the vehicle origin.
//!
//! A frame is two GPU phases with the CPU between them (see [`super::coverage`]):
//! 1. the sun shadow map, then the **centre pass** (a depth pre-pass, then shading with depth compare
//!    `Equal`, so each pixel is shaded once): shade, surface id, depth and target id at every pixel centre,
//!    and the scene's feature edges drawn as lines ([`frame`]);
//! 2. the **coverage pass**: the scene rasterised once more, into a finer raster whose pixel centres are the
//!    `n` sub-pixel samples of the edge pixels (a rank-1 lattice), writing the triangle each sample sees
//!    ([`coverage_pass`]).
//!
//! The CPU finds the edge pixels and tiles them between the phases, and after the second resolves each edge
//! pixel as the mean of its samples' values (each sample takes the centre shade of the surface it sees): the
//! box filter of a CCD pixel. Every other pixel takes its centre value.
//!
//! Files: [`pipelines`] (shaders, GPU types, pipelines), [`geometry`] (the scene in the optical frame,
//! feature edges), [`shadow`] (the sun's view), [`texture`] (targets, sRGB textures and mips), [`raster`]
//! (the target as a pinhole camera), [`readback`] (GPU → CPU copies).

mod ambient;
mod coverage_pass;
mod env_brdf;
mod frame;
mod geometry;
mod near_field;
mod occluders;
mod pipelines;
mod raster;
mod readback;
mod shadow;
mod texture;

use std::sync::Mutex;

use super::{CameraError, RenderedFrame};
use crate::geometry::RigidTransform;
use crate::scenario::{CameraModel, Lighting};
use crate::scene::Scene;

pub(crate) use ambient::Ambient;
pub(crate) use geometry::SceneGeometry;
pub use pipelines::FILL_WGSL;
pub(crate) use raster::RasterCamera;

/// Rec. 709 / sRGB luminance weights of linear RGB: the mono CCD's spectral response (`LUMA` in scene.wgsl).
pub(crate) const LUMA: [f64; 3] = [0.2126, 0.7152, 0.0722];

/// The luminance of a linear RGB value.
pub(crate) fn luma(rgb: [f64; 3]) -> f64 {
    (0..3).map(|c| rgb[c] * LUMA[c]).sum()
}

/// Near plane of the reverse-Z projection, metres along the optical axis.
pub(crate) const NEAR_PLANE_M: f64 = 0.05;

/// The hint every "no GPU" error carries.
pub const LAVAPIPE_HINT: &str = "install the software Vulkan driver lavapipe: `apt-get install -y mesa-vulkan-drivers libvulkan1`";

/// The GPU: one instance, adapter, device and set of pipelines per run.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    uniform_align: u64,
    pipelines: pipelines::Pipelines,
    /// Sample edge pixels only (see [`super::coverage`]); off = every pixel, for checking.
    edge_mask: bool,
    /// The coverage atlas's targets, kept across frames: allocating and freeing tens of MB of differently
    /// sized textures and buffers every frame lets the resident set creep.
    atlas_cache: Mutex<Option<coverage_pass::AtlasTargets>>,
}

/// Opens the Vulkan adapter and device the renderer needs (lavapipe is fine), or says how to install one.
fn open_device() -> Result<(wgpu::Device, wgpu::Queue, wgpu::AdapterInfo), CameraError> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN;
    let instance = wgpu::Instance::new(desc);
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: false,
        compatible_surface: None,
        apply_limit_buckets: false,
    }))?;
    let info = adapter.get_info();
    if !adapter
        .features()
        .contains(wgpu::Features::FLOAT32_BLENDABLE)
    {
        return Err(CameraError::NoFloatBlending { adapter: info.name });
    }
    let limits = adapter.limits();
    if limits.max_texture_dimension_2d < shadow::SHADOW_MAP_SIZE {
        return Err(CameraError::TextureLimit {
            adapter: info.name,
            max_px: limits.max_texture_dimension_2d,
            need_px: shadow::SHADOW_MAP_SIZE,
        });
    }
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("rigcal camera"),
        required_features: wgpu::Features::FLOAT32_BLENDABLE,
        required_limits: limits,
        ..Default::default()
    }))
    .map_err(|source| CameraError::OpenDevice {
        adapter: info.name.clone(),
        source,
    })?;
    Ok((device, queue, info))
}

impl Renderer {
    /// Creates the Vulkan instance, picks an adapter (lavapipe is fine) and builds every pipeline. Without a
    /// usable adapter the error carries [`LAVAPIPE_HINT`].
    pub fn new() -> Result<Self, CameraError> {
        let (device, queue, info) = open_device()?;
        let uniform_align = device.limits().min_uniform_buffer_offset_alignment.max(256) as u64;
        let pipelines = pipelines::Pipelines::new(&device, &queue);
        Ok(Self {
            device,
            queue,
            info,
            uniform_align,
            pipelines,
            edge_mask: true,
            atlas_cache: Mutex::new(None),
        })
    }

    /// With the edge mask on (the default) the coverage pass samples only pixels near an edge (a change of
    /// surface among the 3×3 pixel centres, or a feature edge drawn as a line); every other pixel takes its
    /// centre value, which is what all its samples would add up to. Off: every pixel is sampled — the same
    /// image to float rounding (tests/camera.rs checks it), slower.
    pub fn set_edge_mask(&mut self, on: bool) {
        self.edge_mask = on;
    }

    /// Name, driver and backend of the adapter in use.
    pub fn adapter_description(&self) -> String {
        format!(
            "{} ({:?}, {:?}, driver {} {})",
            self.info.name,
            self.info.device_type,
            self.info.backend,
            self.info.driver,
            self.info.driver_info
        )
    }

    /// The device the renderer draws with, for benchmarks that time other GPU work on the same adapter
    /// (benches/camera.rs's fill-rate floor).
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The queue of [`Self::device`].
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// Renders `scene` through the camera `model` mounted at `vehicle_from_camera` (body frame: x forward,
    /// y left, z up). `irradiance` is mono linear (see docs/camera.md), `depth_m` the distance along the
    /// optical axis at each pixel centre (+∞ for sky), `target_id` the object id at each pixel centre.
    pub fn render(
        &self,
        scene: &Scene,
        model: &CameraModel,
        lighting: &Lighting,
        vehicle_from_camera: &RigidTransform,
    ) -> Result<RenderedFrame, CameraError> {
        super::check_model(model)?;
        let optical_from_vehicle = super::optical_from_vehicle(vehicle_from_camera);
        let geometry = SceneGeometry::build(scene, &optical_from_vehicle)?;
        if !super::projection::has_distortion(model) {
            return self.render_pinhole(
                scene,
                &geometry,
                lighting,
                &optical_from_vehicle,
                RasterCamera::of(model),
                model.samples_per_pixel,
            );
        }
        super::distortion::render_distorted(
            self,
            scene,
            &geometry,
            model,
            lighting,
            &optical_from_vehicle,
        )
    }

    /// Renders an undistorted `cam` raster with `samples` samples per edge pixel, catching wgpu validation
    /// errors as [`CameraError::Gpu`].
    pub(crate) fn render_pinhole(
        &self,
        scene: &Scene,
        geometry: &SceneGeometry,
        lighting: &Lighting,
        optical_from_vehicle: &RigidTransform,
        cam: RasterCamera,
        samples: u32,
    ) -> Result<RenderedFrame, CameraError> {
        let max_dim = self.device.limits().max_texture_dimension_2d;
        if cam.width > max_dim || cam.height > max_dim {
            return Err(CameraError::InvalidModel(format!(
                "render target {}×{} exceeds the adapter's {max_dim} px limit",
                cam.width, cam.height
            )));
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = self.encode_and_read(
            scene,
            geometry,
            lighting,
            optical_from_vehicle,
            cam,
            samples,
        );
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(CameraError::Gpu(err));
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renderer_can_be_shared_across_threads() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<Renderer>();
    }
}
