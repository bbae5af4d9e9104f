//! The headless wgpu rasteriser: sun shadow map, metallic-roughness shading, and per-pixel area integration
//! by stratified sub-pixel passes accumulated into an `R32Float` target.
//!
//! Everything is expressed in the camera optical frame (transformed on the CPU in f64, uploaded as f32), so
//! vertex precision does not depend on how far the camera is from the vehicle origin.
//!
//! A frame is two GPU phases with the CPU between them (see [`super::coverage`]):
//! 1. the sun shadow map, then the **centre pass** (a depth pre-pass, then shading with depth compare
//!    `Equal`, so each pixel is shaded once): shade, surface id, depth and target id at every pixel centre,
//!    and the scene's feature edges drawn as lines;
//! 2. the **coverage pass**: the scene rasterised once more, into a finer raster whose pixel centres are the
//!    `n` sub-pixel samples of the edge pixels (a rank-1 lattice), writing the triangle each sample sees.
//!
//! The CPU finds the edge pixels and tiles them between the phases, and after the second resolves each edge
//! pixel as the mean of its samples' values (each sample takes the centre shade of the surface it sees): the
//! box filter of a CCD pixel. Every other pixel takes its centre value.

use std::sync::mpsc;

use rayon::prelude::*;

use bytemuck::{Pod, Zeroable};
use glam::{DMat3, DVec3, Mat4, Vec3, Vec4};

use super::coverage::{self, CentreImage, SampleLattice};
use super::projection::{self, optical_from_vehicle};
use super::{CameraError, RenderedFrame};
use crate::geometry::RigidTransform;
use crate::scenario::{CameraModel, Lighting};
use crate::scene::Scene;

/// WGSL sources (validated by naga in the unit tests).
pub const SCENE_WGSL: &str = include_str!("../../../shaders/scene.wgsl");
pub const SHADOW_WGSL: &str = include_str!("../../../shaders/shadow.wgsl");
pub const FILL_WGSL: &str = include_str!("../../../shaders/fill.wgsl");
pub const COVERAGE_WGSL: &str = include_str!("../../../shaders/coverage.wgsl");

/// Near plane of the reverse-Z projection, metres along the optical axis.
pub const NEAR_PLANE_M: f64 = 0.05;
/// Side of the square sun shadow map, texels.
pub const SHADOW_MAP_SIZE: u32 = 2048;
/// Shadow casters and receivers further than this from the camera are left out of the shadow map's extent.
pub const SHADOW_RADIUS_M: f64 = 60.0;
/// Normal offset applied before the shadow-map lookup, in shadow-map texels.
const SHADOW_NORMAL_OFFSET_TEXELS: f64 = 1.5;
/// Constant depth bias of the shadow lookup, in metres along the sun direction.
const SHADOW_DEPTH_BIAS_M: f64 = 0.01;
/// Value of the sky behind everything, as a multiple of the sky irradiance (a bright overcast-blue sky).
pub const SKY_BACKGROUND_GAIN: f64 = 1.6;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
const ACCUM_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
const ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
/// Centre-pass shade and surface id (as an exact small float).
const CENTRE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Float;
/// Feature-edge lines: non-zero where a line was drawn.
const LINE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R8Unorm;
/// Coverage atlas: 1 + the index of the triangle each sample sees, 0 for the sky.
const COVERAGE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
/// Largest side of the coverage atlas, texels (more edge tiles than fit are drawn in further batches).
const MAX_ATLAS_SIDE: u32 = 4096;
/// A kept coverage atlas is reused while it has at most this many times the texels a batch uses.
const ATLAS_SLACK: u64 = 16;
/// Largest side of one edge tile's slot in the atlas, texels: sets the tile size for large sample counts.
const MAX_SLOT_SIDE: i64 = 512;
/// Side of an edge tile in image pixels, at most (smaller when the slot would exceed [`MAX_SLOT_SIDE`]).
pub const EDGE_TILE_PX: u32 = 8;
/// wgpu's required row alignment for texture→buffer copies.
const COPY_ROW_ALIGN: u32 = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
    uv: [f32; 2],
    target_id: u32,
    /// 1 + index of the draw (primitive) this vertex belongs to; 0 is the sky.
    surface: u32,
}

/// A vertex of the coverage pass: the scene de-indexed, each triangle carrying its own number.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct CoverageVertex {
    position: [f32; 3],
    /// 1 + the triangle's index in [`SceneGeometry::indices`].
    triangle: u32,
}

/// Where the coverage pass draws one edge tile: clip x and y as linear forms of the optical-frame position.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct TileUniform {
    clip_x: [f32; 4],
    clip_y: [f32; 4],
    /// x = near plane (m).
    near: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct PassUniform {
    proj: [f32; 4],
    light_from_optical: [[f32; 4]; 4],
    sun: [f32; 4],
    sky: [f32; 4],
    shadow: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct MaterialUniform {
    base_color: [f32; 4],
    params: [f32; 4],
}

/// Sub-pixel sample offsets in `(-0.5, 0.5)²` (pixel units, u right, v down) for `samples` samples: the
/// rank-1 lattice of [`SampleLattice`] (one sample in each of the n rows and n columns).
pub fn sample_offsets(samples: u32) -> Vec<[f64; 2]> {
    SampleLattice::new(samples).offsets()
}

/// A pinhole camera for the rasteriser: intrinsics in pixels of a `width × height` target.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pinhole {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub u0: f64,
    pub v0: f64,
}

impl Pinhole {
    pub fn of(model: &CameraModel) -> Self {
        Self {
            width: model.width_px,
            height: model.height_px,
            fx: model.fx_px(),
            fy: model.fy_px(),
            u0: model.principal_point_px[0],
            v0: model.principal_point_px[1],
        }
    }

    /// Clip-space x and y of the coverage raster as linear forms of the optical-frame point: the image raster
    /// point `r = (u + ½, v + ½)` goes to `a · r + b` texels of a `size` target.
    fn coverage_clip(&self, a: [[f64; 2]; 2], b: [f64; 2], size: [f64; 2]) -> ([f32; 4], [f32; 4]) {
        // r = (fx·x/z + u0 + ½, fy·y/z + v0 + ½); X = a·r + b; ndc = (2X/W − 1, 1 − 2Y/H); clip = ndc·z.
        let (cu, cv) = (self.u0 + 0.5, self.v0 + 0.5);
        let row = |i: usize| {
            [
                a[i][0] * self.fx,
                a[i][1] * self.fy,
                a[i][0] * cu + a[i][1] * cv + b[i],
            ]
        };
        let (rx, ry) = (row(0), row(1));
        let sx = 2.0 / size[0];
        let sy = 2.0 / size[1];
        (
            [
                (sx * rx[0]) as f32,
                (sx * rx[1]) as f32,
                (sx * rx[2] - 1.0) as f32,
                0.0,
            ],
            [
                (-sy * ry[0]) as f32,
                (-sy * ry[1]) as f32,
                (1.0 - sy * ry[2]) as f32,
                0.0,
            ],
        )
    }

    /// Projection coefficients for a sample at offset `(ox, oy)` from the pixel centre.
    fn proj(&self, offset: [f64; 2]) -> [f32; 4] {
        let (w, h) = (self.width as f64, self.height as f64);
        [
            (2.0 * self.fx / w) as f32,
            (-2.0 * self.fy / h) as f32,
            (2.0 * (self.u0 - offset[0] + 0.5) / w - 1.0) as f32,
            (1.0 - 2.0 * (self.v0 - offset[1] + 0.5) / h) as f32,
        ]
    }
}

/// The GPU: one instance, adapter, device and set of pipelines per run.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    uniform_align: u64,
    frame_layout: wgpu::BindGroupLayout,
    material_layout: wgpu::BindGroupLayout,
    shadow_layout: wgpu::BindGroupLayout,
    fill_layout: wgpu::BindGroupLayout,
    coverage_layout: wgpu::BindGroupLayout,
    prepass_pipeline: wgpu::RenderPipeline,
    centre_pipeline: wgpu::RenderPipeline,
    edge_line_pipeline: wgpu::RenderPipeline,
    coverage_pipeline: wgpu::RenderPipeline,
    shadow_pipeline: wgpu::RenderPipeline,
    fill_pipeline: wgpu::RenderPipeline,
    base_sampler: wgpu::Sampler,
    shadow_sampler: wgpu::Sampler,
    white_texture: wgpu::TextureView,
    /// Sample edge pixels only (see [`super::coverage`]); off = every pixel, for checking.
    edge_mask: bool,
    /// The coverage atlas's targets, kept across frames (see [`ATLAS_SLACK`]): allocating and freeing tens of
    /// MB of differently sized textures and buffers every frame let RSS creep (+8 % over 2,000 frames).
    atlas_cache: std::sync::Mutex<Option<AtlasTargets>>,
}

/// The coverage atlas, its depth buffer and a read-back buffer for all of it.
struct AtlasTargets {
    size: [u32; 2],
    ids: wgpu::Texture,
    depth: wgpu::Texture,
    readback: wgpu::Buffer,
}

/// The hint every "no GPU" error carries.
pub const LAVAPIPE_HINT: &str = "install the software Vulkan driver lavapipe: `apt-get install -y mesa-vulkan-drivers libvulkan1`";

fn vertex_layout() -> [wgpu::VertexAttribute; 5] {
    wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2, 3 => Uint32, 4 => Uint32]
}

impl Renderer {
    /// Creates the Vulkan instance, picks an adapter (lavapipe is fine) and builds every pipeline.
    pub fn new() -> Result<Self, CameraError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::VULKAN;
        let instance = wgpu::Instance::new(desc);
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .map_err(|e| CameraError::NoAdapter(format!("no Vulkan adapter ({e}); {LAVAPIPE_HINT}")))?;
        let info = adapter.get_info();
        let features = adapter.features();
        if !features.contains(wgpu::Features::FLOAT32_BLENDABLE) {
            return Err(CameraError::NoAdapter(format!(
                "adapter {} cannot blend R32Float targets (FLOAT32_BLENDABLE); {LAVAPIPE_HINT}",
                info.name
            )));
        }
        let limits = adapter.limits();
        if limits.max_texture_dimension_2d < SHADOW_MAP_SIZE {
            return Err(CameraError::NoAdapter(format!(
                "adapter {} supports textures of at most {} px (need {SHADOW_MAP_SIZE}); {LAVAPIPE_HINT}",
                info.name, limits.max_texture_dimension_2d
            )));
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("rigcal camera"),
            required_features: wgpu::Features::FLOAT32_BLENDABLE,
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| {
            CameraError::NoAdapter(format!(
                "cannot open the Vulkan device {}: {e}; {LAVAPIPE_HINT}",
                info.name
            ))
        })?;
        let uniform_align = limits.min_uniform_buffer_offset_alignment.max(256) as u64;

        let scene_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SCENE_WGSL.into()),
        });
        let shadow_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("shadow.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SHADOW_WGSL.into()),
        });
        let fill_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("fill.wgsl"),
            source: wgpu::ShaderSource::Wgsl(FILL_WGSL.into()),
        });
        let coverage_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("coverage.wgsl"),
            source: wgpu::ShaderSource::Wgsl(COVERAGE_WGSL.into()),
        });

        let vis_all = wgpu::ShaderStages::VERTEX_FRAGMENT;
        let frame_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("frame"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: vis_all,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: wgpu::BufferSize::new(
                            std::mem::size_of::<PassUniform>() as u64
                        ),
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Depth,
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Comparison),
                    count: None,
                },
            ],
        });
        let material_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("material"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let uniform_entry = |visibility| wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let shadow_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("shadow"),
            entries: &[uniform_entry(wgpu::ShaderStages::VERTEX)],
        });
        let fill_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("fill"),
            entries: &[uniform_entry(wgpu::ShaderStages::FRAGMENT)],
        });
        let coverage_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("coverage tile"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: wgpu::BufferSize::new(
                        std::mem::size_of::<TileUniform>() as u64
                    ),
                },
                count: None,
            }],
        });

        let scene_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&frame_layout), Some(&material_layout)],
            immediate_size: 0,
        });
        let coverage_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("coverage"),
            bind_group_layouts: &[Some(&coverage_layout)],
            immediate_size: 0,
        });
        let shadow_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("shadow"),
            bind_group_layouts: &[Some(&shadow_layout)],
            immediate_size: 0,
        });
        let fill_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("fill"),
            bind_group_layouts: &[Some(&fill_layout)],
            immediate_size: 0,
        });

        let attrs = vertex_layout();
        let scene_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &attrs,
        })];
        let shadow_attrs = [wgpu::VertexAttribute {
            format: wgpu::VertexFormat::Float32x3,
            offset: 0,
            shader_location: 0,
        }];
        let shadow_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &shadow_attrs,
        })];
        let additive = wgpu::BlendState {
            color: wgpu::BlendComponent {
                src_factor: wgpu::BlendFactor::One,
                dst_factor: wgpu::BlendFactor::One,
                operation: wgpu::BlendOperation::Add,
            },
            alpha: wgpu::BlendComponent {
                src_factor: wgpu::BlendFactor::One,
                dst_factor: wgpu::BlendFactor::One,
                operation: wgpu::BlendOperation::Add,
            },
        };
        let accum_target = |blend: Option<wgpu::BlendState>, mask| {
            [Some(wgpu::ColorTargetState {
                format: ACCUM_FORMAT,
                blend,
                write_mask: mask,
            })]
        };
        let depth_state = |compare, write| {
            Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(write),
                depth_compare: Some(compare),
                stencil: wgpu::StencilState::default(),
                bias: wgpu::DepthBiasState::default(),
            })
        };
        let no_cull = wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            cull_mode: None,
            ..Default::default()
        };
        // A pipeline of the scene shader module. `vertex`: the entry point and its buffers.
        let scene_pipeline = |label: &str,
                              layout: &wgpu::PipelineLayout,
                              vertex: (&str, &[Option<wgpu::VertexBufferLayout>]),
                              topology: wgpu::PrimitiveTopology,
                              fs: &str,
                              targets: &[Option<wgpu::ColorTargetState>],
                              depth: Option<wgpu::DepthStencilState>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(layout),
                vertex: wgpu::VertexState {
                    module: &scene_module,
                    entry_point: Some(vertex.0),
                    compilation_options: Default::default(),
                    buffers: vertex.1,
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    ..no_cull
                },
                depth_stencil: depth,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &scene_module,
                    entry_point: Some(fs),
                    compilation_options: Default::default(),
                    targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        // Depth only, in a render pass of its own (a colour-less pipeline is far faster on llvmpipe than
        // one with masked colour writes).
        let prepass_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("depth pre-pass"),
            layout: Some(&scene_pl),
            vertex: wgpu::VertexState {
                module: &scene_module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &scene_buffers,
            },
            primitive: no_cull,
            depth_stencil: depth_state(wgpu::CompareFunction::Greater, true),
            multisample: wgpu::MultisampleState::default(),
            fragment: None,
            multiview_mask: None,
            cache: None,
        });
        // The coverage pass: nearest triangle per sample (reverse-Z, compare Greater).
        let coverage_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Uint32];
        let coverage_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("coverage"),
            layout: Some(&coverage_pl),
            vertex: wgpu::VertexState {
                module: &coverage_module,
                entry_point: Some("vs_coverage"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<CoverageVertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &coverage_attrs,
                })],
            },
            primitive: no_cull,
            depth_stencil: depth_state(wgpu::CompareFunction::Greater, true),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &coverage_module,
                entry_point: Some("fs_coverage"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: COVERAGE_FORMAT,
                    blend: None,
                    write_mask: wgpu::ColorWrites::RED,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let plain = |format| {
            Some(wgpu::ColorTargetState {
                format,
                blend: None,
                write_mask: wgpu::ColorWrites::RED,
            })
        };
        let centre_pipeline = scene_pipeline(
            "centre",
            &scene_pl,
            ("vs_main", &scene_buffers),
            wgpu::PrimitiveTopology::TriangleList,
            "fs_centre",
            &[
                Some(wgpu::ColorTargetState {
                    format: CENTRE_FORMAT,
                    blend: None,
                    write_mask: wgpu::ColorWrites::RED | wgpu::ColorWrites::GREEN,
                }),
                plain(ACCUM_FORMAT),
                plain(ID_FORMAT),
            ],
            depth_state(wgpu::CompareFunction::Equal, false),
        );
        let edge_line_pipeline = scene_pipeline(
            "feature edges",
            &scene_pl,
            ("vs_main", &scene_buffers),
            wgpu::PrimitiveTopology::LineList,
            "fs_edge_line",
            &[Some(wgpu::ColorTargetState {
                format: LINE_FORMAT,
                blend: None,
                write_mask: wgpu::ColorWrites::RED,
            })],
            None,
        );
        let shadow_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("shadow map"),
            layout: Some(&shadow_pl),
            vertex: wgpu::VertexState {
                module: &shadow_module,
                entry_point: Some("vs_shadow"),
                compilation_options: Default::default(),
                buffers: &shadow_buffers,
            },
            primitive: no_cull,
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::LessEqual),
                stencil: wgpu::StencilState::default(),
                bias: wgpu::DepthBiasState {
                    constant: 2,
                    slope_scale: 2.0,
                    clamp: 0.0,
                },
            }),
            multisample: wgpu::MultisampleState::default(),
            fragment: None,
            multiview_mask: None,
            cache: None,
        });
        let fill_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("fill-rate floor"),
            layout: Some(&fill_pl),
            vertex: wgpu::VertexState {
                module: &fill_module,
                entry_point: Some("vs_fill"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: no_cull,
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &fill_module,
                entry_point: Some("fs_fill"),
                compilation_options: Default::default(),
                targets: &accum_target(Some(additive), wgpu::ColorWrites::RED),
            }),
            multiview_mask: None,
            cache: None,
        });

        let base_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("base colour"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            mipmap_filter: wgpu::MipmapFilterMode::Linear,
            ..Default::default()
        });
        let shadow_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("shadow"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        let white = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("white"),
            size: wgpu::Extent3d {
                width: 1,
                height: 1,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8UnormSrgb,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        write_rgba8_mips(&queue, &white, 1, 1, &[255, 255, 255, 255]);
        let white_texture = white.create_view(&Default::default());

        Ok(Self {
            device,
            queue,
            info,
            uniform_align,
            frame_layout,
            material_layout,
            shadow_layout,
            fill_layout,
            coverage_layout,
            prepass_pipeline,
            centre_pipeline,
            edge_line_pipeline,
            coverage_pipeline,
            shadow_pipeline,
            fill_pipeline,
            base_sampler,
            shadow_sampler,
            white_texture,
            edge_mask: true,
            atlas_cache: std::sync::Mutex::new(None),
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
        let optical_from_vehicle = optical_from_vehicle(vehicle_from_camera);
        let geometry = SceneGeometry::build(scene, &optical_from_vehicle)?;
        if !projection::has_distortion(model) {
            return self.render_pinhole(
                scene,
                &geometry,
                lighting,
                &optical_from_vehicle,
                Pinhole::of(model),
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

    pub(crate) fn render_pinhole(
        &self,
        scene: &Scene,
        geometry: &SceneGeometry,
        lighting: &Lighting,
        optical_from_vehicle: &RigidTransform,
        cam: Pinhole,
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
            return Err(CameraError::Gpu(err.to_string()));
        }
        result
    }

    fn encode_and_read(
        &self,
        scene: &Scene,
        geometry: &SceneGeometry,
        lighting: &Lighting,
        optical_from_vehicle: &RigidTransform,
        cam: Pinhole,
        samples: u32,
    ) -> Result<RenderedFrame, CameraError> {
        use wgpu::util::DeviceExt;
        let device = &self.device;
        let lattice = SampleLattice::new(samples);

        // Sun and shadow-map projection, optical frame.
        let (az, el) = (
            lighting.sun_azimuth_deg.to_radians(),
            lighting.sun_elevation_deg.to_radians(),
        );
        let sun_in_vehicle = DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let sun = (optical_from_vehicle.rotation * sun_in_vehicle).normalize();
        let (light_from_optical, texel_m) =
            shadow_projection(&geometry.vertices, &geometry.casts_shadow, sun);
        let light_cols = light_from_optical.to_cols_array_2d();
        let sky_background = (lighting.sky_irradiance * SKY_BACKGROUND_GAIN) as f32;

        let pass_uniform = PassUniform {
            proj: cam.proj([0.0, 0.0]),
            light_from_optical: light_cols,
            sun: [
                sun.x as f32,
                sun.y as f32,
                sun.z as f32,
                lighting.sun_irradiance as f32,
            ],
            sky: [
                lighting.sky_irradiance as f32,
                sky_background,
                0.0,
                NEAR_PLANE_M as f32,
            ],
            shadow: [
                1.0 / SHADOW_MAP_SIZE as f32,
                (SHADOW_NORMAL_OFFSET_TEXELS * texel_m) as f32,
                (SHADOW_DEPTH_BIAS_M / geometry_depth_range(&light_from_optical)) as f32,
                0.0,
            ],
        };
        let pass_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("centre pass"),
            contents: bytemuck::bytes_of(&pass_uniform),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let light_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("light"),
            contents: bytemuck::cast_slice(&light_cols),
            usage: wgpu::BufferUsages::UNIFORM,
        });

        let shadow_tex = self.texture(
            "shadow map",
            SHADOW_MAP_SIZE,
            SHADOW_MAP_SIZE,
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        );
        let shadow_view = shadow_tex.create_view(&Default::default());
        let frame_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("frame"),
            layout: &self.frame_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: pass_buffer.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&shadow_view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::Sampler(&self.shadow_sampler),
                },
            ],
        });
        let light_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("light"),
            layout: &self.shadow_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: light_buffer.as_entire_binding(),
            }],
        });

        // Materials and textures.
        let texture_views: Vec<wgpu::TextureView> = scene
            .textures
            .iter()
            .map(|t| {
                let (w, h) = (t.width.max(1), t.height.max(1));
                let tex = self.device.create_texture(&wgpu::TextureDescriptor {
                    label: Some(&t.name),
                    size: wgpu::Extent3d {
                        width: w,
                        height: h,
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: mip_count(w, h),
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: wgpu::TextureFormat::Rgba8UnormSrgb,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                    view_formats: &[],
                });
                write_rgba8_mips(&self.queue, &tex, t.width, t.height, &t.rgba8);
                tex.create_view(&Default::default())
            })
            .collect();
        let default_material = crate::scene::Material {
            name: "default".into(),
            base_color: [0.5, 0.5, 0.5, 1.0],
            metallic: 0.0,
            roughness: 1.0,
            base_color_texture: None,
            nir_reflectivity: 0.5,
            double_sided: true,
        };
        let material_groups: Vec<wgpu::BindGroup> = scene
            .materials
            .iter()
            .chain(std::iter::once(&default_material))
            .map(|m| {
                let tex = m.base_color_texture.and_then(|i| texture_views.get(i));
                let uniform = MaterialUniform {
                    base_color: m.base_color,
                    params: [
                        m.metallic,
                        m.roughness,
                        if tex.is_some() { 1.0 } else { 0.0 },
                        0.0,
                    ],
                };
                let buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("material"),
                    contents: bytemuck::bytes_of(&uniform),
                    usage: wgpu::BufferUsages::UNIFORM,
                });
                device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(&m.name),
                    layout: &self.material_layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: buf.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::TextureView(
                                tex.unwrap_or(&self.white_texture),
                            ),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: wgpu::BindingResource::Sampler(&self.base_sampler),
                        },
                    ],
                })
            })
            .collect();
        let default_group = material_groups.len() - 1;

        let line_buffer = (!geometry.lines.is_empty() && !geometry.indices.is_empty()).then(|| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("feature edges"),
                contents: bytemuck::cast_slice(&geometry.lines),
                usage: wgpu::BufferUsages::INDEX,
            })
        });
        let (vertex_buffer, index_buffer) = if geometry.indices.is_empty() {
            (None, None)
        } else {
            (
                Some(
                    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                        label: Some("vertices"),
                        contents: bytemuck::cast_slice(&geometry.vertices),
                        usage: wgpu::BufferUsages::VERTEX,
                    }),
                ),
                Some(
                    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                        label: Some("indices"),
                        contents: bytemuck::cast_slice(&geometry.indices),
                        usage: wgpu::BufferUsages::INDEX,
                    }),
                ),
            )
        };

        // Only shadow casters go into the shadow map: the ground (the lowest surface) shadows nothing.
        let caster_indices: Vec<u32> = geometry
            .indices
            .chunks_exact(3)
            .filter(|t| geometry.casts_shadow[t[0] as usize])
            .flatten()
            .copied()
            .collect();
        let caster_buffer = (!caster_indices.is_empty()).then(|| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("shadow casters"),
                contents: bytemuck::cast_slice(&caster_indices),
                usage: wgpu::BufferUsages::INDEX,
            })
        });

        let usage_rt = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let centre_shade = self.texture(
            "centre shade",
            cam.width,
            cam.height,
            CENTRE_FORMAT,
            usage_rt,
        );
        let label_depth =
            self.texture("label depth", cam.width, cam.height, ACCUM_FORMAT, usage_rt);
        let label_id = self.texture("label id", cam.width, cam.height, ID_FORMAT, usage_rt);
        let edge_lines = self.texture(
            "feature edges",
            cam.width,
            cam.height,
            LINE_FORMAT,
            usage_rt,
        );
        let depth = self.texture(
            "depth",
            cam.width,
            cam.height,
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let centre_shade_view = centre_shade.create_view(&Default::default());
        let label_depth_view = label_depth.create_view(&Default::default());
        let label_id_view = label_id.create_view(&Default::default());
        let edge_lines_view = edge_lines.create_view(&Default::default());
        let depth_view = depth.create_view(&Default::default());

        // Phase 1: shadow map, centre pass, feature edges.
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("shadow map"),
                color_attachments: &[],
                depth_stencil_attachment: Some(depth_attachment(&shadow_view, Some(1.0))),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if let (Some(vb), Some(cb)) = (&vertex_buffer, &caster_buffer) {
                pass.set_pipeline(&self.shadow_pipeline);
                pass.set_bind_group(0, &light_group, &[]);
                pass.set_vertex_buffer(0, vb.slice(..));
                pass.set_index_buffer(cb.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..caster_indices.len() as u32, 0, 0..1);
            }
        }
        {
            let mut pre = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("depth pre-pass"),
                color_attachments: &[],
                depth_stencil_attachment: Some(depth_attachment(&depth_view, Some(0.0))),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if let (Some(vb), Some(ib)) = (&vertex_buffer, &index_buffer) {
                pre.set_pipeline(&self.prepass_pipeline);
                pre.set_bind_group(0, &frame_group, &[]);
                pre.set_bind_group(1, &material_groups[default_group], &[]);
                pre.set_vertex_buffer(0, vb.slice(..));
                pre.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                pre.draw_indexed(0..geometry.indices.len() as u32, 0, 0..1);
            }
        }
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("centre"),
                color_attachments: &[
                    Some(color_attachment(&centre_shade_view, true)),
                    Some(color_attachment(&label_depth_view, true)),
                    Some(color_attachment(&label_id_view, true)),
                ],
                depth_stencil_attachment: Some(depth_attachment(&depth_view, None)),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if let (Some(vb), Some(ib)) = (&vertex_buffer, &index_buffer) {
                pass.set_pipeline(&self.centre_pipeline);
                pass.set_bind_group(0, &frame_group, &[]);
                pass.set_vertex_buffer(0, vb.slice(..));
                pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                for draw in &geometry.draws {
                    let g = material_groups
                        .get(draw.material)
                        .unwrap_or(&material_groups[default_group]);
                    pass.set_bind_group(1, g, &[]);
                    pass.draw_indexed(draw.first..draw.first + draw.count, 0, 0..1);
                }
            }
        }
        {
            let mut lines = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("feature edges"),
                color_attachments: &[Some(color_attachment(&edge_lines_view, true))],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if let (Some(vb), Some(lb)) = (&vertex_buffer, &line_buffer) {
                lines.set_pipeline(&self.edge_line_pipeline);
                lines.set_bind_group(0, &frame_group, &[]);
                lines.set_bind_group(1, &material_groups[default_group], &[]);
                lines.set_vertex_buffer(0, vb.slice(..));
                lines.set_index_buffer(lb.slice(..), wgpu::IndexFormat::Uint32);
                lines.draw_indexed(0..geometry.lines.len() as u32, 0, 0..1);
            }
        }
        let readbacks = [
            self.readback(&mut encoder, &centre_shade, cam.width, cam.height, 8),
            self.readback(&mut encoder, &label_depth, cam.width, cam.height, 4),
            self.readback(&mut encoder, &label_id, cam.width, cam.height, 4),
            self.readback(&mut encoder, &edge_lines, cam.width, cam.height, 1),
        ];
        self.queue.submit([encoder.finish()]);
        let mut planes = Vec::with_capacity(readbacks.len());
        for (buf, row_bytes, texel) in &readbacks {
            planes.push(self.map_plane(buf, *row_bytes, cam.width, cam.height, *texel)?);
        }
        let (w, h) = (cam.width as usize, cam.height as usize);
        let centre: &[[f32; 2]] = bytemuck::cast_slice(&planes[0]);
        let shade: Vec<f32> = centre.iter().map(|c| c[0]).collect();
        let surface: Vec<u32> = centre.iter().map(|c| c[1] as u32).collect();
        let image = CentreImage {
            width: w,
            height: h,
            shade: &shade,
            surface: &surface,
            sky: sky_background,
        };

        // Between the phases: the edge pixels and their tiles.
        let edge = if self.edge_mask {
            coverage::edge_pixels(w, h, &surface, &planes[3])
        } else {
            vec![true; w * h]
        };
        let mut irradiance: Vec<f32> = (0..w * h).map(|i| image.interior_value(i)).collect();
        if !geometry.indices.is_empty() {
            let tile = coverage_tile_px(&lattice);
            let tiles = coverage::edge_tiles(w, h, &edge, tile as usize);
            let fallback = FallbackShade::new(scene, geometry, lighting, sun);
            self.resolve_edges(
                geometry,
                cam,
                &lattice,
                tile,
                &tiles,
                &edge,
                &image,
                &fallback,
                &mut irradiance,
            )?;
        }

        let ids: Vec<u32> = bytemuck::cast_slice(&planes[2]).to_vec();
        let depth_m: Vec<f32> = bytemuck::cast_slice::<u8, f32>(&planes[1])
            .iter()
            .map(|&d| if d > 0.0 { d } else { f32::INFINITY })
            .collect();
        Ok(RenderedFrame {
            width: cam.width,
            height: cam.height,
            irradiance,
            depth_m,
            target_id: ids,
        })
    }

    /// Phase 2: rasterises the samples of every edge tile into the coverage atlas (as many batches as it
    /// takes) and writes the box-filter mean of each edge pixel into `irradiance`.
    #[allow(clippy::too_many_arguments)]
    fn resolve_edges(
        &self,
        geometry: &SceneGeometry,
        cam: Pinhole,
        lattice: &SampleLattice,
        tile: u32,
        tiles: &[[u32; 2]],
        edge: &[bool],
        image: &CentreImage<'_>,
        fallback: &FallbackShade,
        irradiance: &mut [f32],
    ) -> Result<(), CameraError> {
        use wgpu::util::DeviceExt;
        if tiles.is_empty() {
            return Ok(());
        }
        let device = &self.device;
        let (lo, hi) = lattice.tile_extent(tile);
        let slot = [(hi[0] - lo[0] + 1) as u32, (hi[1] - lo[1] + 1) as u32];
        let side = MAX_ATLAS_SIDE.min(device.limits().max_texture_dimension_2d);
        let cols = (side / slot[0]).max(1);
        let rows_max = (side / slot[1]).max(1);
        let per_batch = (cols * rows_max) as usize;
        let vertices: Vec<CoverageVertex> = geometry
            .indices
            .chunks_exact(3)
            .enumerate()
            .flat_map(|(t, tri)| tri.iter().map(move |&i| (t, i)))
            .map(|(t, i)| CoverageVertex {
                position: geometry.vertices[i as usize].position,
                triangle: t as u32 + 1,
            })
            .collect();
        let vertex_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("coverage vertices"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let (tile_indices, tile_ranges) = tile_triangles(geometry, cam, tiles, tile);
        if tile_indices.is_empty() {
            // Nothing in front of the camera reaches an edge tile: every sample sees the sky.
            for (i, &e) in edge.iter().enumerate() {
                if e {
                    irradiance[i] = image.sky;
                }
            }
            return Ok(());
        }
        let index_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("coverage indices"),
            contents: bytemuck::cast_slice(&tile_indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        let m = lattice.lattice_from_pixel;
        let a = [
            [m[0][0] as f64, m[0][1] as f64],
            [m[1][0] as f64, m[1][1] as f64],
        ];
        let origin = 0.5 / lattice.n as f64;
        let stride = self.uniform_align as usize;
        let mut targets = self
            .atlas_cache
            .lock()
            .map_err(|_| CameraError::Gpu("coverage atlas cache poisoned".into()))?
            .take();
        for (batch, ranges) in tiles.chunks(per_batch).zip(tile_ranges.chunks(per_batch)) {
            let rows = (batch.len() as u32).div_ceil(cols);
            // The texels this batch uses, top-left; the targets may be larger (kept from earlier frames).
            let used = [cols.min(batch.len() as u32) * slot[0], rows * slot[1]];
            // Kept while they fit and hold at most ATLAS_SLACK times the texels used (the whole atlas is
            // cleared each batch); otherwise replaced by targets of the larger of the two sizes, or of the size
            // used when the old ones were far too large.
            let used_texels = used[0] as u64 * used[1] as u64;
            let texels = |t: &AtlasTargets| t.size[0] as u64 * t.size[1] as u64;
            let atlas_targets = match targets.take() {
                Some(t) if texels(&t) > ATLAS_SLACK * used_texels => self.atlas_targets(used),
                Some(t) if t.size[0] >= used[0] && t.size[1] >= used[1] => t,
                Some(t) => self.atlas_targets([t.size[0].max(used[0]), t.size[1].max(used[1])]),
                None => self.atlas_targets(used),
            };
            // Slot s of the batch: its top-left texel.
            let slot_origin = |s: usize| [(s as u32 % cols) * slot[0], (s as u32 / cols) * slot[1]];
            let mut uniform_bytes = vec![0u8; stride * batch.len()];
            for (s, t) in batch.iter().enumerate() {
                // Texel X of image raster point r: X = M·(r − o) − (M·tile + lo) + slot + ½.
                let c = lattice.of_pixel(t[0] as i64, t[1] as i64);
                let so = slot_origin(s);
                let b = [
                    -(a[0][0] + a[0][1]) * origin - (c[0] + lo[0]) as f64 + so[0] as f64 + 0.5,
                    -(a[1][0] + a[1][1]) * origin - (c[1] + lo[1]) as f64 + so[1] as f64 + 0.5,
                ];
                // The viewport spans the texels used, whatever the size of the kept targets: a frame rasterises
                // the same way whatever came before it (same seed ⇒ same bytes).
                let (clip_x, clip_y) = cam.coverage_clip(a, b, [used[0] as f64, used[1] as f64]);
                let u = TileUniform {
                    clip_x,
                    clip_y,
                    near: [NEAR_PLANE_M as f32, 0.0, 0.0, 0.0],
                };
                let bytes = bytemuck::bytes_of(&u);
                uniform_bytes[s * stride..s * stride + bytes.len()].copy_from_slice(bytes);
            }
            let tile_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("coverage tiles"),
                contents: &uniform_bytes,
                usage: wgpu::BufferUsages::UNIFORM,
            });
            let tile_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("coverage tiles"),
                layout: &self.coverage_layout,
                entries: &[wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &tile_buffer,
                        offset: 0,
                        size: wgpu::BufferSize::new(std::mem::size_of::<TileUniform>() as u64),
                    }),
                }],
            });
            let atlas_view = atlas_targets.ids.create_view(&Default::default());
            let atlas_depth_view = atlas_targets.depth.create_view(&Default::default());
            let mut encoder = device.create_command_encoder(&Default::default());
            {
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("coverage"),
                    color_attachments: &[Some(color_attachment(&atlas_view, true))],
                    depth_stencil_attachment: Some(depth_attachment(&atlas_depth_view, Some(0.0))),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                pass.set_viewport(0.0, 0.0, used[0] as f32, used[1] as f32, 0.0, 1.0);
                pass.set_pipeline(&self.coverage_pipeline);
                pass.set_vertex_buffer(0, vertex_buffer.slice(..));
                pass.set_index_buffer(index_buffer.slice(..), wgpu::IndexFormat::Uint32);
                for (s, range) in ranges.iter().enumerate() {
                    if range.is_empty() {
                        continue;
                    }
                    let so = slot_origin(s);
                    pass.set_bind_group(0, &tile_group, &[(s * stride) as u32]);
                    pass.set_scissor_rect(so[0], so[1], slot[0], slot[1]);
                    pass.draw_indexed(range.clone(), 0, 0..1);
                }
            }
            let row_bytes = copy_to_buffer(
                &mut encoder,
                &atlas_targets.ids,
                &atlas_targets.readback,
                used[0],
                used[1],
                4,
            );
            self.queue.submit([encoder.finish()]);
            let bytes = row_bytes as u64 * used[1] as u64;
            let view = self.map_read(&atlas_targets.readback, bytes)?;
            let ids: &[u32] = bytemuck::try_cast_slice(&view).map_err(|e| {
                CameraError::Gpu(format!("coverage atlas read-back is not u32-aligned: {e}"))
            })?;
            let atlas = coverage::Atlas {
                ids,
                width: (row_bytes / 4) as usize,
                extent_min: lo,
            };
            // Each tile's edge pixels, resolved independently (and so deterministically) in parallel.
            let values: Vec<Vec<(usize, f32)>> = batch
                .par_iter()
                .enumerate()
                .map(|(s, t)| {
                    let so = slot_origin(s);
                    atlas.resolve_tile(
                        lattice,
                        *t,
                        tile,
                        [so[0] as i64, so[1] as i64],
                        edge,
                        image,
                        |tri| (fallback.surface[tri], fallback.of_triangle(tri)),
                    )
                })
                .collect();
            drop(view);
            atlas_targets.readback.unmap();
            for (i, v) in values.into_iter().flatten() {
                irradiance[i] = v;
            }
            targets = Some(atlas_targets);
        }
        if let Ok(mut cache) = self.atlas_cache.lock() {
            *cache = targets;
        }
        Ok(())
    }

    /// New coverage-atlas targets of `size` texels.
    fn atlas_targets(&self, size: [u32; 2]) -> AtlasTargets {
        let row_bytes = padded_row_bytes(size[0], 4);
        AtlasTargets {
            size,
            ids: self.texture(
                "coverage atlas",
                size[0],
                size[1],
                COVERAGE_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            ),
            depth: self.texture(
                "coverage depth",
                size[0],
                size[1],
                DEPTH_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
            readback: self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("coverage read-back"),
                size: row_bytes as u64 * size[1] as u64,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            }),
        }
    }

    fn texture(
        &self,
        label: &str,
        width: u32,
        height: u32,
        format: wgpu::TextureFormat,
        usage: wgpu::TextureUsages,
    ) -> wgpu::Texture {
        self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    }

    /// Records a copy of a `texel`-byte-per-texel target into a mappable buffer; returns it, its padded row
    /// size and `texel`.
    fn readback(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        tex: &wgpu::Texture,
        width: u32,
        height: u32,
        texel: u32,
    ) -> (wgpu::Buffer, u32, u32) {
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded_row_bytes(width, texel) as u64 * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let row_bytes = copy_to_buffer(encoder, tex, &buf, width, height, texel);
        (buf, row_bytes, texel)
    }

    /// Waits for the GPU and maps the first `bytes` of a read-back buffer (unmap it when done with the view).
    fn map_read(&self, buf: &wgpu::Buffer, bytes: u64) -> Result<wgpu::BufferView, CameraError> {
        let (tx, rx) = mpsc::channel();
        buf.map_async(wgpu::MapMode::Read, ..bytes, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .map_err(|e| CameraError::Gpu(format!("waiting for the GPU: {e}")))?;
        rx.recv()
            .map_err(|e| CameraError::Gpu(format!("buffer map callback lost: {e}")))?
            .map_err(|e| CameraError::Gpu(format!("cannot map the read-back buffer: {e}")))?;
        buf.get_mapped_range(..bytes)
            .map_err(|e| CameraError::Gpu(format!("cannot read the mapped buffer: {e}")))
    }

    /// Maps a read-back buffer and strips the row padding.
    fn map_plane(
        &self,
        buf: &wgpu::Buffer,
        row_bytes: u32,
        width: u32,
        height: u32,
        texel: u32,
    ) -> Result<Vec<u8>, CameraError> {
        let view = self.map_read(buf, buf.size())?;
        let tight = (width * texel) as usize;
        let mut out = Vec::with_capacity(tight * height as usize);
        for row in view.chunks_exact(row_bytes as usize) {
            out.extend_from_slice(&row[..tight]);
        }
        drop(view);
        buf.unmap();
        Ok(out)
    }

    /// The fill-rate floor of this adapter: `samples` passes of one full-screen triangle, additively blended
    /// into a `width × height` R32Float target, then read back — the same sample loop the camera runs with
    /// nothing to draw. Returns the mean of the target (= 1 when every pass covered every pixel).
    pub fn fill_rate_floor(
        &self,
        width: u32,
        height: u32,
        samples: u32,
    ) -> Result<f64, CameraError> {
        use wgpu::util::DeviceExt;
        let n = samples.max(1);
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let value = [1.0f32 / n as f32, 0.0, 0.0, 0.0];
        let buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("fill"),
                contents: bytemuck::cast_slice(&value),
                usage: wgpu::BufferUsages::UNIFORM,
            });
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("fill"),
            layout: &self.fill_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: buf.as_entire_binding(),
            }],
        });
        let target = self.texture(
            "fill",
            width,
            height,
            ACCUM_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let view = target.create_view(&Default::default());
        let mut encoder = self.device.create_command_encoder(&Default::default());
        for k in 0..n {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("fill"),
                color_attachments: &[Some(color_attachment(&view, k == 0))],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.fill_pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.draw(0..3, 0..1);
        }
        let (rb, row_bytes, texel) = self.readback(&mut encoder, &target, width, height, 4);
        self.queue.submit([encoder.finish()]);
        let plane = self.map_plane(&rb, row_bytes, width, height, texel)?;
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(CameraError::Gpu(err.to_string()));
        }
        let v: &[f32] = bytemuck::cast_slice(&plane);
        Ok(v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64)
    }
}

/// Bytes per row of a `width`-texel row in a texture→buffer copy (padded to wgpu's alignment).
fn padded_row_bytes(width: u32, texel: u32) -> u32 {
    (width * texel).div_ceil(COPY_ROW_ALIGN) * COPY_ROW_ALIGN
}

/// Records a copy of the top-left `width × height` texels (`texel` bytes each) of `tex` into `buf`; returns
/// the padded row size.
fn copy_to_buffer(
    encoder: &mut wgpu::CommandEncoder,
    tex: &wgpu::Texture,
    buf: &wgpu::Buffer,
    width: u32,
    height: u32,
    texel: u32,
) -> u32 {
    let row_bytes = padded_row_bytes(width, texel);
    encoder.copy_texture_to_buffer(
        tex.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: buf,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row_bytes),
                rows_per_image: Some(height),
            },
        },
        wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
    );
    row_bytes
}

/// A depth attachment, cleared to `clear` or loaded; stored either way.
fn depth_attachment(
    view: &wgpu::TextureView,
    clear: Option<f32>,
) -> wgpu::RenderPassDepthStencilAttachment<'_> {
    wgpu::RenderPassDepthStencilAttachment {
        view,
        depth_ops: Some(wgpu::Operations {
            load: clear.map_or(wgpu::LoadOp::Load, wgpu::LoadOp::Clear),
            store: wgpu::StoreOp::Store,
        }),
        stencil_ops: None,
    }
}

/// The triangles each edge tile's coverage draw needs: those whose image bounding box (plus a pixel) reaches
/// the tile, and every triangle crossing the near plane (its projection is unbounded); triangles wholly
/// behind the near plane are left out. Returns indices into the de-indexed coverage vertices (three per
/// triangle) and, per tile, its range of them.
fn tile_triangles(
    geometry: &SceneGeometry,
    cam: Pinhole,
    tiles: &[[u32; 2]],
    tile: u32,
) -> (Vec<u32>, Vec<std::ops::Range<u32>>) {
    let (w, h) = (cam.width as i64, cam.height as i64);
    let t = tile as i64;
    let (tw, th) = ((w + t - 1) / t, (h + t - 1) / t);
    let mut slot_of = vec![usize::MAX; (tw * th) as usize];
    for (s, c) in tiles.iter().enumerate() {
        slot_of[(c[1] as i64 / t * tw + c[0] as i64 / t) as usize] = s;
    }
    let mut lists: Vec<Vec<u32>> = vec![Vec::new(); tiles.len()];
    for (tri, idx) in geometry.indices.chunks_exact(3).enumerate() {
        let p: [DVec3; 3] = std::array::from_fn(|k| {
            Vec3::from_array(geometry.vertices[idx[k] as usize].position).as_dvec3()
        });
        let behind = p.iter().filter(|p| p.z <= NEAR_PLANE_M).count();
        if behind == 3 {
            continue;
        }
        // Tile range (inclusive) of the bounding box, in pixel indices.
        let (x0, x1, y0, y1) = if behind > 0 {
            (0, tw - 1, 0, th - 1)
        } else {
            let (mut umin, mut umax, mut vmin, mut vmax) = (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            );
            for q in &p {
                let u = cam.fx * q.x / q.z + cam.u0;
                let v = cam.fy * q.y / q.z + cam.v0;
                umin = umin.min(u);
                umax = umax.max(u);
                vmin = vmin.min(v);
                vmax = vmax.max(v);
            }
            let px = |u: f64, hi: i64| (u.clamp(-2.0, hi as f64 + 1.0)).round() as i64;
            let (a, b) = (px(umin - 1.5, w), px(umax + 1.5, w));
            let (c, d) = (px(vmin - 1.5, h), px(vmax + 1.5, h));
            if b < 0 || a >= w || d < 0 || c >= h {
                continue;
            }
            (
                a.max(0) / t,
                b.min(w - 1) / t,
                c.max(0) / t,
                d.min(h - 1) / t,
            )
        };
        for ty in y0..=y1 {
            for tx in x0..=x1 {
                let s = slot_of[(ty * tw + tx) as usize];
                if s != usize::MAX {
                    let v = 3 * tri as u32;
                    lists[s].extend([v, v + 1, v + 2]);
                }
            }
        }
    }
    let mut indices = Vec::with_capacity(lists.iter().map(Vec::len).sum());
    let ranges = lists
        .into_iter()
        .map(|l| {
            let start = indices.len() as u32;
            indices.extend(l);
            start..indices.len() as u32
        })
        .collect();
    (indices, ranges)
}

/// Side of an edge tile in image pixels: [`EDGE_TILE_PX`], halved until its atlas slot fits
/// [`MAX_SLOT_SIDE`].
fn coverage_tile_px(lattice: &SampleLattice) -> u32 {
    let mut tile = EDGE_TILE_PX;
    while tile > 1 {
        let (lo, hi) = lattice.tile_extent(tile);
        if (hi[0] - lo[0]).max(hi[1] - lo[1]) < MAX_SLOT_SIDE {
            break;
        }
        tile /= 2;
    }
    tile
}

/// What the resolve needs per triangle: its surface id, and the shade of a sample whose surface no
/// neighbouring pixel centre sees (a feature thinner than a pixel): Lambertian sun + sky on the untextured
/// base colour, no shadow, with the normal of the triangle's first vertex turned towards the camera.
pub(crate) struct FallbackShade {
    /// Per triangle: its surface id (1 + its draw's index, as the centre pass writes it).
    surface: Vec<u32>,
    /// Per triangle: (position, normal) of its first vertex, optical frame.
    first_vertex: Vec<([f32; 3], [f32; 3])>,
    /// Per triangle: its diffuse albedo, luma-weighted per channel (`base_color·(1 − metallic)`).
    diffuse: Vec<[f32; 3]>,
    sun: [f32; 3],
    sun_irradiance: f32,
    sky_irradiance: f32,
}

/// Rec. 709 / sRGB luminance weights of linear RGB (as `LUMA` in scene.wgsl).
const LUMA: [f32; 3] = [0.2126, 0.7152, 0.0722];

impl FallbackShade {
    fn new(scene: &Scene, geometry: &SceneGeometry, lighting: &Lighting, sun: DVec3) -> Self {
        let triangles = geometry.indices.len() / 3;
        let mut diffuse = vec![[0.5f32; 3]; triangles];
        let mut surface = vec![0u32; triangles];
        for (d, draw) in geometry.draws.iter().enumerate() {
            let albedo = scene
                .materials
                .get(draw.material)
                .map(|m| {
                    let k = 1.0 - m.metallic.clamp(0.0, 1.0);
                    [
                        m.base_color[0] * k,
                        m.base_color[1] * k,
                        m.base_color[2] * k,
                    ]
                })
                .unwrap_or([0.5; 3]);
            for t in draw.first / 3..(draw.first + draw.count) / 3 {
                diffuse[t as usize] = albedo;
                surface[t as usize] = d as u32 + 1;
            }
        }
        let first_vertex = geometry
            .indices
            .chunks_exact(3)
            .map(|t| {
                let v = &geometry.vertices[t[0] as usize];
                (v.position, v.normal)
            })
            .collect();
        Self {
            surface,
            first_vertex,
            diffuse,
            sun: sun.as_vec3().to_array(),
            sun_irradiance: lighting.sun_irradiance as f32,
            sky_irradiance: lighting.sky_irradiance as f32,
        }
    }

    fn of_triangle(&self, tri: usize) -> f32 {
        let (p, n) = self.first_vertex[tri];
        let v = -Vec3::from_array(p).normalize_or_zero();
        let mut n = Vec3::from_array(n).normalize_or_zero();
        if n.dot(v) < 0.0 {
            n = -n;
        }
        let e =
            self.sky_irradiance + self.sun_irradiance * n.dot(Vec3::from_array(self.sun)).max(0.0);
        let d = self.diffuse[tri];
        (d[0] * LUMA[0] + d[1] * LUMA[1] + d[2] * LUMA[2]) * e
    }
}

fn color_attachment(view: &wgpu::TextureView, clear: bool) -> wgpu::RenderPassColorAttachment<'_> {
    wgpu::RenderPassColorAttachment {
        view,
        depth_slice: None,
        resolve_target: None,
        ops: wgpu::Operations {
            load: if clear {
                wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT)
            } else {
                wgpu::LoadOp::Load
            },
            store: wgpu::StoreOp::Store,
        },
    }
}

fn mip_count(width: u32, height: u32) -> u32 {
    32 - width.max(height).max(1).leading_zeros()
}

fn srgb_to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn linear_to_srgb(l: f32) -> u8 {
    let c = if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    };
    (c * 255.0).round().clamp(0.0, 255.0) as u8
}

/// Uploads an sRGB texture and its mip chain (2×2 box filter in linear light).
fn write_rgba8_mips(
    queue: &wgpu::Queue,
    tex: &wgpu::Texture,
    width: u32,
    height: u32,
    rgba: &[u8],
) {
    if width == 0 || height == 0 || rgba.len() < (width * height * 4) as usize {
        return;
    }
    let mut level: Vec<u8> = rgba[..(width * height * 4) as usize].to_vec();
    let (mut w, mut h) = (width, height);
    for mip in 0..tex.mip_level_count() {
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: tex,
                mip_level: mip,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            &level,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(w * 4),
                rows_per_image: Some(h),
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
        let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
        let mut next = vec![0u8; (nw * nh * 4) as usize];
        for y in 0..nh {
            for x in 0..nw {
                for c in 0..4 {
                    let mut acc = 0.0;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (sx, sy) = ((2 * x + dx).min(w - 1), (2 * y + dy).min(h - 1));
                        let v = level[((sy * w + sx) * 4 + c) as usize];
                        acc += if c == 3 {
                            v as f32 / 255.0
                        } else {
                            srgb_to_linear(v)
                        };
                    }
                    acc /= 4.0;
                    next[((y * nw + x) * 4 + c) as usize] = if c == 3 {
                        (acc * 255.0).round() as u8
                    } else {
                        linear_to_srgb(acc)
                    };
                }
            }
        }
        level = next;
        w = nw;
        h = nh;
    }
}

/// One draw call: a range of the index buffer with one material.
pub(crate) struct Draw {
    first: u32,
    count: u32,
    material: usize,
}

/// The scene flattened into one vertex and index buffer in the camera optical frame.
pub(crate) struct SceneGeometry {
    vertices: Vec<Vertex>,
    indices: Vec<u32>,
    draws: Vec<Draw>,
    /// Per vertex: whether its object can cast a shadow (it rises above the lowest surface of the scene).
    casts_shadow: Vec<bool>,
    /// Line list (pairs into `vertices`) of every feature edge: see [`feature_edges`].
    lines: Vec<u32>,
}

/// Two faces of one surface meeting at more than this angle make a crease (a feature edge).
const CREASE_COS: f64 = 0.999_85; // 1°

/// The edges of one primitive's triangles (`tris`, indices into `positions`) where what a pixel sees can
/// change: a boundary (one triangle), a crease (faces more than 1° apart, or wound oppositely, as the two
/// sides of a sheet) or a non-manifold edge — i.e. every
/// edge except those inside a flat, welded or unwelded, tessellation. Vertices are matched by position.
fn feature_edges(positions: &[DVec3], tris: &[u32]) -> Vec<[u32; 2]> {
    use std::collections::BTreeMap;
    type PositionKey = [i64; 3];
    let key = |i: u32| -> PositionKey {
        let p = positions[i as usize] * 1e6;
        [p.x.round() as i64, p.y.round() as i64, p.z.round() as i64]
    };
    // Edge (ordered position keys) → (a vertex pair, face normals).
    let mut edges: BTreeMap<(PositionKey, PositionKey), ([u32; 2], Vec<DVec3>)> = BTreeMap::new();
    for t in tris.chunks_exact(3) {
        let (a, b, c) = (
            positions[t[0] as usize],
            positions[t[1] as usize],
            positions[t[2] as usize],
        );
        let n = (b - a).cross(c - a).normalize_or_zero();
        for (i, j) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            let (ki, kj) = (key(i), key(j));
            if ki == kj {
                continue;
            }
            let k = if ki < kj { (ki, kj) } else { (kj, ki) };
            edges
                .entry(k)
                .or_insert_with(|| ([i, j], Vec::new()))
                .1
                .push(n);
        }
    }
    edges
        .into_values()
        .filter(|(_, normals)| normals.len() != 2 || normals[0].dot(normals[1]) < CREASE_COS)
        .map(|(pair, _)| pair)
        .collect()
}

/// An object that rises less than this above the lowest vertex of the scene (the ground) casts no shadow and
/// does not size the shadow map.
const SHADOW_CASTER_MIN_HEIGHT_M: f64 = 0.01;

impl SceneGeometry {
    pub fn build(
        scene: &Scene,
        optical_from_vehicle: &RigidTransform,
    ) -> Result<Self, CameraError> {
        let mut vertices = Vec::new();
        let mut indices = Vec::new();
        let mut draws = Vec::new();
        let mut casts_shadow = Vec::new();
        let mut lines = Vec::new();
        let heights: Vec<(f64, f64)> = scene
            .objects
            .iter()
            .map(|obj| {
                obj.primitives
                    .iter()
                    .flat_map(|p| &p.positions)
                    .map(|p| {
                        (obj.vehicle_from_object
                            * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                        .z
                    })
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| {
                        (lo.min(z), hi.max(z))
                    })
            })
            .collect();
        let lowest = heights.iter().map(|h| h.0).fold(f64::INFINITY, f64::min);
        for (obj, &(_, top)) in scene.objects.iter().zip(&heights) {
            let caster = top > lowest + SHADOW_CASTER_MIN_HEIGHT_M;
            let optical_from_object = optical_from_vehicle.then(&obj.vehicle_from_object);
            let rot: DMat3 = optical_from_object.rotation;
            for (pi, prim) in obj.primitives.iter().enumerate() {
                let nv = prim.positions.len();
                if let Some(&bad) = prim.indices.iter().find(|&&i| i as usize >= nv) {
                    return Err(CameraError::InvalidScene(format!(
                        "object {:?} primitive {pi}: index {bad} out of range ({nv} vertices)",
                        obj.name
                    )));
                }
                let base = vertices.len() as u32;
                let pos: Vec<DVec3> = prim
                    .positions
                    .iter()
                    .map(|p| {
                        optical_from_object.transform_point(DVec3::new(
                            p[0] as f64,
                            p[1] as f64,
                            p[2] as f64,
                        ))
                    })
                    .collect();
                let normals: Vec<DVec3> = if prim.normals.len() == nv {
                    prim.normals
                        .iter()
                        .map(|n| {
                            (rot * DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64))
                                .normalize_or_zero()
                        })
                        .collect()
                } else {
                    // Area-weighted vertex normals from the faces.
                    let mut acc = vec![DVec3::ZERO; nv];
                    for t in prim.indices.chunks_exact(3) {
                        let (a, b, c) =
                            (pos[t[0] as usize], pos[t[1] as usize], pos[t[2] as usize]);
                        let n = (b - a).cross(c - a);
                        for &i in t {
                            acc[i as usize] += n;
                        }
                    }
                    acc.into_iter().map(|n| n.normalize_or_zero()).collect()
                };
                let surface = draws.len() as u32 + 1;
                casts_shadow.extend(std::iter::repeat_n(caster, nv));
                for i in 0..nv {
                    let uv = prim.uvs.get(i).copied().unwrap_or([0.0, 0.0]);
                    vertices.push(Vertex {
                        position: pos[i].as_vec3().to_array(),
                        normal: normals[i].as_vec3().to_array(),
                        uv,
                        target_id: obj.target_id,
                        surface,
                    });
                }
                let first = indices.len() as u32;
                let count = (prim.indices.len() / 3 * 3) as u32;
                lines.extend(
                    feature_edges(&pos, &prim.indices[..count as usize])
                        .into_iter()
                        .flat_map(|[i, j]| [i + base, j + base]),
                );
                indices.extend(prim.indices[..count as usize].iter().map(|i| i + base));
                if count > 0 {
                    draws.push(Draw {
                        first,
                        count,
                        material: prim.material,
                    });
                }
            }
        }
        Ok(Self {
            vertices,
            indices,
            draws,
            casts_shadow,
            lines,
        })
    }
}

/// The orthographic sun view, as a column-major matrix `light_from_optical` (xy in [-1, 1], z in [0, 1],
/// 0 nearest the sun) and the size of one shadow texel in metres. Its footprint is fitted to the shadow
/// casters within [`SHADOW_RADIUS_M`] of the camera (their shadows fall inside it, since the view is along the
/// sun); its depth range covers every vertex.
fn shadow_projection(vertices: &[Vertex], casts_shadow: &[bool], sun: DVec3) -> (Mat4, f64) {
    let forward = -sun;
    let helper = if forward.z.abs() < 0.9 {
        DVec3::Z
    } else {
        DVec3::X
    };
    let right = helper.cross(forward).normalize();
    let up = forward.cross(right);
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let mut zlo = f64::INFINITY;
    let mut zhi = f64::NEG_INFINITY;
    for (v, &caster) in vertices.iter().zip(casts_shadow) {
        let p = Vec3::from_array(v.position).as_dvec3();
        let l = DVec3::new(p.dot(right), p.dot(up), p.dot(forward));
        zlo = zlo.min(l.z);
        zhi = zhi.max(l.z);
        if caster && p.length() <= SHADOW_RADIUS_M {
            lo = lo.min(l);
            hi = hi.max(l);
        }
    }
    if !lo.x.is_finite() {
        lo = DVec3::splat(-1.0);
        hi = DVec3::splat(1.0);
    }
    if !zlo.is_finite() {
        zlo = -1.0;
        zhi = 1.0;
    }
    let margin = 0.5;
    let (cx, cy) = ((lo.x + hi.x) * 0.5, (lo.y + hi.y) * 0.5);
    let half = ((hi.x - lo.x).max(hi.y - lo.y) * 0.5 + margin).max(1.0);
    let (z0, z1) = (zlo - margin, zhi + margin);
    let dz = z1 - z0;
    // Rows: x_l = (p·right − cx)/half, y_l = (p·up − cy)/half, z_l = (p·forward − z0)/dz.
    let rows = [
        (right / half, -cx / half),
        (up / half, -cy / half),
        (forward / dz, -z0 / dz),
    ];
    let row = |r: (DVec3, f64)| Vec4::new(r.0.x as f32, r.0.y as f32, r.0.z as f32, r.1 as f32);
    let m = Mat4::from_cols(row(rows[0]), row(rows[1]), row(rows[2]), Vec4::W).transpose();
    (m, 2.0 * half / SHADOW_MAP_SIZE as f64)
}

/// Metres per unit of light-clip depth, from the matrix's z row.
fn geometry_depth_range(light_from_optical: &Mat4) -> f64 {
    let zrow = light_from_optical.row(2);
    1.0 / (zrow.truncate().length() as f64).max(1e-12)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_wgsl_file_validates_with_naga() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
        let mut count = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
                continue;
            }
            let src = std::fs::read_to_string(&path).unwrap();
            let module = naga::front::wgsl::parse_str(&src)
                .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&src)));
            naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::all(),
            )
            .validate(&module)
            .unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
            count += 1;
        }
        assert!(count >= 4, "found {count} WGSL files");
        // The embedded copies are the files on disk.
        assert!(
            SCENE_WGSL.contains("fn fs_centre")
                && SHADOW_WGSL.contains("fn vs_shadow")
                && FILL_WGSL.contains("fn fs_fill")
                && COVERAGE_WGSL.contains("fn fs_coverage")
        );
    }

    #[test]
    fn feature_edges_are_boundaries_and_creases_not_the_inside_of_a_flat_tessellation() {
        // A flat 2 × 2 grid of quads (8 triangles, unwelded: every triangle has its own vertices).
        let mut pos = Vec::new();
        let mut tris = Vec::new();
        for (gx, gy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
            let c = |dx: f64, dy: f64| DVec3::new(gx + dx, gy + dy, 0.0);
            for t in [
                [c(0.0, 0.0), c(1.0, 0.0), c(1.0, 1.0)],
                [c(0.0, 0.0), c(1.0, 1.0), c(0.0, 1.0)],
            ] {
                let base = pos.len() as u32;
                pos.extend(t);
                tris.extend([base, base + 1, base + 2]);
            }
        }
        // Only the 8 unit edges of the outline remain.
        assert_eq!(feature_edges(&pos, &tris).len(), 8);
        // Folding the second column up by 90° adds its 2 crease edges.
        let folded: Vec<DVec3> = pos
            .iter()
            .map(|p| {
                if p.x > 1.0 {
                    DVec3::new(1.0, p.y, p.x - 1.0)
                } else {
                    *p
                }
            })
            .collect();
        assert_eq!(feature_edges(&folded, &tris).len(), 10);
    }

    #[test]
    fn renderer_can_be_shared_across_threads() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<Renderer>();
    }

    #[test]
    fn sample_pattern_is_stratified_in_cells_rows_and_columns() {
        let s = sample_offsets(64);
        assert_eq!(s.len(), 64);
        let mut xs: Vec<i64> = s
            .iter()
            .map(|p| ((p[0] + 0.5) * 64.0).floor() as i64)
            .collect();
        let mut ys: Vec<i64> = s
            .iter()
            .map(|p| ((p[1] + 0.5) * 64.0).floor() as i64)
            .collect();
        xs.sort();
        ys.sort();
        assert_eq!(xs, (0..64).collect::<Vec<_>>());
        assert_eq!(ys, (0..64).collect::<Vec<_>>());
        let mut cells: Vec<(i64, i64)> = s
            .iter()
            .map(|p| {
                (
                    ((p[0] + 0.5) * 8.0).floor() as i64,
                    ((p[1] + 0.5) * 8.0).floor() as i64,
                )
            })
            .collect();
        cells.sort();
        cells.dedup();
        assert_eq!(cells.len(), 64);
        let mean = s
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / 64.0, a[1] + p[1] / 64.0]);
        assert!(mean[0].abs() < 1e-12 && mean[1].abs() < 1e-12);
        assert_eq!(sample_offsets(1), vec![[0.0, 0.0]]);
        assert!(sample_offsets(10).len() >= 10);
    }

    #[test]
    fn projection_coefficients_put_the_principal_point_at_its_pixel() {
        let m = CameraModel::default();
        let p = Pinhole::of(&m).proj([0.0, 0.0]);
        // A point on the optical axis: x_ndc = proj.z, which maps to framebuffer x = (ndc+1)/2·W = u0 + 0.5.
        let fb_x = (p[2] as f64 + 1.0) * 0.5 * 720.0;
        let fb_y = (1.0 - p[3] as f64) * 0.5 * 576.0;
        assert!(
            (fb_x - 360.0).abs() < 1e-3 && (fb_y - 288.0).abs() < 1e-3,
            "{fb_x} {fb_y}"
        );
    }
}
