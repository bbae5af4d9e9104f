//! The GPU side of the renderer that is fixed for a run: the shaders, the vertex and uniform types they read,
//! the target formats, the bind-group layouts, the render pipelines and the samplers.

use bytemuck::{Pod, Zeroable};

use super::texture::write_rgba8_mips;

/// WGSL sources (validated by naga in the unit tests).
pub(crate) const SCENE_WGSL: &str = include_str!("../../../../shaders/scene.wgsl");
pub(crate) const SHADOW_WGSL: &str = include_str!("../../../../shaders/shadow.wgsl");
/// The fill-rate floor shader (one full-screen triangle, constant fragment) that benches/camera.rs times
/// the renderer against.
pub const FILL_WGSL: &str = include_str!("../../../../shaders/fill.wgsl");
pub(crate) const COVERAGE_WGSL: &str = include_str!("../../../../shaders/coverage.wgsl");

pub(super) const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
pub(super) const ACCUM_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
pub(super) const ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
/// Centre-pass shade and surface id (as an exact small float).
pub(super) const CENTRE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Float;
/// The centre pass's near-field coefficients (`scene.wgsl`'s `near_a`, `near_b`).
pub(super) const NEAR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
/// Feature-edge lines: non-zero where a line was drawn.
pub(super) const LINE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R8Unorm;
/// Coverage atlas: 1 + the index of the triangle each sample sees, 0 for the sky.
pub(super) const COVERAGE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;

/// A vertex of the scene, optical frame.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(crate) struct Vertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
    pub uv: [f32; 2],
    pub target_id: u32,
    /// 1 + index of the draw (primitive) this vertex belongs to; 0 is the sky.
    pub surface: u32,
}

/// A vertex of the coverage pass: the scene de-indexed, each triangle carrying its own number.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct CoverageVertex {
    pub position: [f32; 3],
    /// 1 + the triangle's index in [`super::SceneGeometry::indices`].
    pub triangle: u32,
}

/// Where the coverage pass draws one edge tile: clip x and y as linear forms of the optical-frame position.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct TileUniform {
    pub clip_x: [f32; 4],
    pub clip_y: [f32; 4],
    /// x = near plane (m).
    pub near: [f32; 4],
}

/// The per-frame uniform of the scene shader (`scene.wgsl`'s `Pass`).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct PassUniform {
    pub proj: [f32; 4],
    pub light_from_optical: [[f32; 4]; 4],
    pub sun: [f32; 4],
    pub sky: [f32; 4],
    pub shadow: [f32; 4],
    pub up: [f32; 4],
    pub below: [f32; 4],
}

/// One material of the scene shader.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct MaterialUniform {
    pub base_color: [f32; 4],
    pub params: [f32; 4],
}

fn vertex_layout() -> [wgpu::VertexAttribute; 5] {
    wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2, 3 => Uint32, 4 => Uint32]
}

/// The bind-group layouts: per frame (pass uniform, shadow map and its sampler), per material, the sun's
/// view for the shadow map, and the coverage pass's per-tile uniform.
pub(super) struct Layouts {
    pub frame: wgpu::BindGroupLayout,
    pub material: wgpu::BindGroupLayout,
    pub shadow: wgpu::BindGroupLayout,
    pub coverage: wgpu::BindGroupLayout,
}

/// A uniform-buffer entry at binding 0.
fn uniform_entry(
    visibility: wgpu::ShaderStages,
    has_dynamic_offset: bool,
    min_binding_size: Option<wgpu::BufferSize>,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding: 0,
        visibility,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset,
            min_binding_size,
        },
        count: None,
    }
}

/// A 2-D texture entry.
fn texture_entry(binding: u32, sample_type: wgpu::TextureSampleType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Texture {
            sample_type,
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    }
}

/// A sampler entry.
fn sampler_entry(binding: u32, kind: wgpu::SamplerBindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Sampler(kind),
        count: None,
    }
}

impl Layouts {
    fn new(device: &wgpu::Device) -> Self {
        let size_of = |n: usize| wgpu::BufferSize::new(n as u64);
        let frame = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("frame"),
            entries: &[
                uniform_entry(
                    wgpu::ShaderStages::VERTEX_FRAGMENT,
                    false,
                    size_of(std::mem::size_of::<PassUniform>()),
                ),
                texture_entry(1, wgpu::TextureSampleType::Depth),
                sampler_entry(2, wgpu::SamplerBindingType::Comparison),
                wgpu::BindGroupLayoutEntry {
                    binding: 3,
                    ..uniform_entry(
                        wgpu::ShaderStages::FRAGMENT,
                        false,
                        size_of(std::mem::size_of_val(super::env_brdf::table())),
                    )
                },
            ],
        });
        let material = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("material"),
            entries: &[
                uniform_entry(wgpu::ShaderStages::FRAGMENT, false, None),
                texture_entry(1, wgpu::TextureSampleType::Float { filterable: true }),
                sampler_entry(2, wgpu::SamplerBindingType::Filtering),
            ],
        });
        let shadow = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("shadow"),
            entries: &[uniform_entry(wgpu::ShaderStages::VERTEX, false, None)],
        });
        let coverage = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("coverage tile"),
            entries: &[uniform_entry(
                wgpu::ShaderStages::VERTEX,
                true,
                size_of(std::mem::size_of::<TileUniform>()),
            )],
        });
        Self {
            frame,
            material,
            shadow,
            coverage,
        }
    }
}

/// Everything fixed for a run: layouts, pipelines, samplers and the white texture of untextured materials.
pub(super) struct Pipelines {
    pub layouts: Layouts,
    /// Depth only, reverse-Z.
    pub prepass: wgpu::RenderPipeline,
    /// Shading at the pixel centres, depth compare `Equal` against the pre-pass.
    pub centre: wgpu::RenderPipeline,
    /// The scene's feature edges as lines.
    pub edge_lines: wgpu::RenderPipeline,
    /// Nearest triangle per coverage sample.
    pub coverage: wgpu::RenderPipeline,
    /// The sun's depth map.
    pub shadow: wgpu::RenderPipeline,
    pub base_sampler: wgpu::Sampler,
    pub shadow_sampler: wgpu::Sampler,
    pub white_texture: wgpu::TextureView,
    /// The split-sum environment BRDF table ([`super::env_brdf`]), `scene.wgsl`'s `env_brdf_table`.
    pub env_brdf: wgpu::Buffer,
}

fn shader(device: &wgpu::Device, label: &str, source: &str) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

fn pipeline_layout(
    device: &wgpu::Device,
    label: &str,
    groups: &[Option<&wgpu::BindGroupLayout>],
) -> wgpu::PipelineLayout {
    device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: groups,
        immediate_size: 0,
    })
}

/// Reverse-Z depth (`Greater` nearest) or an equal-depth test, writing depth or not.
fn depth_state(compare: wgpu::CompareFunction, write: bool) -> Option<wgpu::DepthStencilState> {
    Some(wgpu::DepthStencilState {
        format: DEPTH_FORMAT,
        depth_write_enabled: Some(write),
        depth_compare: Some(compare),
        stencil: wgpu::StencilState::default(),
        bias: wgpu::DepthBiasState::default(),
    })
}

const NO_CULL: wgpu::PrimitiveState = wgpu::PrimitiveState {
    topology: wgpu::PrimitiveTopology::TriangleList,
    strip_index_format: None,
    front_face: wgpu::FrontFace::Ccw,
    cull_mode: None,
    unclipped_depth: false,
    polygon_mode: wgpu::PolygonMode::Fill,
    conservative: false,
};

/// A colour target written in its red channel only, no blending.
fn red_target(format: wgpu::TextureFormat) -> Option<wgpu::ColorTargetState> {
    Some(wgpu::ColorTargetState {
        format,
        blend: None,
        write_mask: wgpu::ColorWrites::RED,
    })
}

impl Pipelines {
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Self {
        let layouts = Layouts::new(device);
        let (prepass, centre, edge_lines) = scene_pipelines(device, &layouts);
        let coverage = coverage_pipeline(device, &layouts);
        let shadow = shadow_pipeline(device, &layouts);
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
        let white_texture = white_texture(device, queue);
        let env_brdf = wgpu::util::DeviceExt::create_buffer_init(
            device,
            &wgpu::util::BufferInitDescriptor {
                label: Some("environment BRDF"),
                contents: bytemuck::cast_slice(super::env_brdf::table()),
                usage: wgpu::BufferUsages::UNIFORM,
            },
        );
        Self {
            layouts,
            prepass,
            centre,
            edge_lines,
            coverage,
            shadow,
            base_sampler,
            shadow_sampler,
            white_texture,
            env_brdf,
        }
    }
}

/// The 1×1 white sRGB texture bound for materials without a base-colour texture.
fn white_texture(device: &wgpu::Device, queue: &wgpu::Queue) -> wgpu::TextureView {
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
    write_rgba8_mips(queue, &white, 1, 1, &[255, 255, 255, 255]);
    white.create_view(&Default::default())
}

/// The three pipelines of the scene shader: depth pre-pass, centre pass and feature-edge lines.
fn scene_pipelines(
    device: &wgpu::Device,
    layouts: &Layouts,
) -> (
    wgpu::RenderPipeline,
    wgpu::RenderPipeline,
    wgpu::RenderPipeline,
) {
    let module = shader(device, "scene.wgsl", SCENE_WGSL);
    let layout = pipeline_layout(
        device,
        "scene",
        &[Some(&layouts.frame), Some(&layouts.material)],
    );
    let attrs = vertex_layout();
    let buffers = [Some(wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<Vertex>() as u64,
        step_mode: wgpu::VertexStepMode::Vertex,
        attributes: &attrs,
    })];
    let pipeline = |label: &str,
                    topology: wgpu::PrimitiveTopology,
                    fragment: Option<(&str, &[Option<wgpu::ColorTargetState>])>,
                    depth: Option<wgpu::DepthStencilState>| {
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(label),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &buffers,
            },
            primitive: wgpu::PrimitiveState {
                topology,
                ..NO_CULL
            },
            depth_stencil: depth,
            multisample: wgpu::MultisampleState::default(),
            fragment: fragment.map(|(fs, targets)| wgpu::FragmentState {
                module: &module,
                entry_point: Some(fs),
                compilation_options: Default::default(),
                targets,
            }),
            multiview_mask: None,
            cache: None,
        })
    };
    let triangles = wgpu::PrimitiveTopology::TriangleList;
    // Depth only, in a render pass of its own (a colour-less pipeline is far faster on llvmpipe than one with
    // masked colour writes).
    let prepass = pipeline(
        "depth pre-pass",
        triangles,
        None,
        depth_state(wgpu::CompareFunction::Greater, true),
    );
    let centre_targets = [
        Some(wgpu::ColorTargetState {
            format: CENTRE_FORMAT,
            blend: None,
            write_mask: wgpu::ColorWrites::RED | wgpu::ColorWrites::GREEN,
        }),
        red_target(ACCUM_FORMAT),
        red_target(ID_FORMAT),
        Some(wgpu::ColorTargetState {
            format: NEAR_FORMAT,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        }),
        Some(wgpu::ColorTargetState {
            format: NEAR_FORMAT,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        }),
    ];
    let centre = pipeline(
        "centre",
        triangles,
        Some(("fs_centre", &centre_targets)),
        depth_state(wgpu::CompareFunction::Equal, false),
    );
    let edge_lines = pipeline(
        "feature edges",
        wgpu::PrimitiveTopology::LineList,
        Some(("fs_edge_line", &[red_target(LINE_FORMAT)])),
        None,
    );
    (prepass, centre, edge_lines)
}

/// The coverage pass: nearest triangle per sample (reverse-Z, compare Greater).
fn coverage_pipeline(device: &wgpu::Device, layouts: &Layouts) -> wgpu::RenderPipeline {
    let module = shader(device, "coverage.wgsl", COVERAGE_WGSL);
    let layout = pipeline_layout(device, "coverage", &[Some(&layouts.coverage)]);
    let attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Uint32];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("coverage"),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_coverage"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<CoverageVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &attrs,
            })],
        },
        primitive: NO_CULL,
        depth_stencil: depth_state(wgpu::CompareFunction::Greater, true),
        multisample: wgpu::MultisampleState::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_coverage"),
            compilation_options: Default::default(),
            targets: &[red_target(COVERAGE_FORMAT)],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// The sun's shadow map: positions only (the scene's vertex buffer), slope-scaled depth bias.
fn shadow_pipeline(device: &wgpu::Device, layouts: &Layouts) -> wgpu::RenderPipeline {
    let module = shader(device, "shadow.wgsl", SHADOW_WGSL);
    let layout = pipeline_layout(device, "shadow", &[Some(&layouts.shadow)]);
    let attrs = [wgpu::VertexAttribute {
        format: wgpu::VertexFormat::Float32x3,
        offset: 0,
        shader_location: 0,
    }];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("shadow map"),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_shadow"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &attrs,
            })],
        },
        primitive: NO_CULL,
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
    })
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
}
