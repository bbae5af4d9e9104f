//! Per-frame encoding: the frame's uniforms, bind groups and buffers, phase 1 (sun shadow map, depth
//! pre-pass, centre pass, feature-edge lines) and its read-back, then the CPU step between the phases that
//! finds the edge pixels and hands them to the coverage pass ([`super::coverage_pass`]).

use glam::{DVec3, Mat4};
use wgpu::util::DeviceExt;

use super::coverage_pass::EdgeResolve;
use super::near_field;
use super::occluders::Occluders;
use super::pipelines::{
    MaterialUniform, PassUniform, ACCUM_FORMAT, CENTRE_FORMAT, DEPTH_FORMAT, ID_FORMAT,
    LINE_FORMAT, NEAR_FORMAT,
};
use super::raster::projection_coefficients;
use super::shadow::{
    caster_indices, geometry_depth_range, map_casters, shadow_projection, SHADOW_DEPTH_BIAS_M,
    SHADOW_MAP_SIZE, SHADOW_NORMAL_OFFSET_TEXELS,
};
use super::{Ambient, RasterCamera, Renderer, SceneGeometry, NEAR_PLANE_M};
use crate::geometry::RigidTransform;
use crate::scenario::Lighting;
use crate::scene::{Material, Scene};
use crate::sensors::camera::coverage::{
    self, coverage_tile_px, CentreImage, FallbackShade, SampleLattice,
};
use crate::sensors::camera::{CameraError, RenderedFrame};

/// The material of draws whose material index is out of range, and of the passes that shade nothing.
fn default_material() -> Material {
    Material {
        name: "default".into(),
        base_color: [0.5, 0.5, 0.5, 1.0],
        metallic: 0.0,
        roughness: 1.0,
        base_color_texture: None,
        nir_reflectivity: 0.5,
        double_sided: true,
    }
}

/// The unit sun direction in the optical frame.
fn sun_in_optical(lighting: &Lighting, optical_from_vehicle: &RigidTransform) -> DVec3 {
    let (az, el) = (
        lighting.sun_azimuth_deg.to_radians(),
        lighting.sun_elevation_deg.to_radians(),
    );
    let sun_in_vehicle = DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    (optical_from_vehicle.rotation * sun_in_vehicle).normalize()
}

/// The scene shader's per-frame uniform.
fn pass_uniform(
    cam: &RasterCamera,
    lighting: &Lighting,
    sun: DVec3,
    light_from_optical: &Mat4,
    texel_m: f64,
    ambient: &Ambient,
) -> PassUniform {
    PassUniform {
        proj: projection_coefficients(&cam.intrinsics, [cam.width, cam.height], [0.0, 0.0]),
        light_from_optical: light_from_optical.to_cols_array_2d(),
        sun: [
            sun.x as f32,
            sun.y as f32,
            sun.z as f32,
            lighting.sun_irradiance as f32,
        ],
        sky: [
            ambient.sky as f32,
            ambient.sky as f32,
            0.0,
            NEAR_PLANE_M as f32,
        ],
        shadow: [
            1.0 / SHADOW_MAP_SIZE as f32,
            (SHADOW_NORMAL_OFFSET_TEXELS * texel_m) as f32,
            (SHADOW_DEPTH_BIAS_M / geometry_depth_range(light_from_optical)) as f32,
            0.0,
        ],
        up: [
            ambient.up.x as f32,
            ambient.up.y as f32,
            ambient.up.z as f32,
            0.0,
        ],
        below: [
            ambient.below[0] as f32,
            ambient.below[1] as f32,
            ambient.below[2] as f32,
            0.0,
        ],
    }
}

/// The bind groups of one frame: the pass uniform with the shadow map, the sun's view for the shadow map,
/// and one group per material (the default material last).
struct FrameBindings {
    shadow_view: wgpu::TextureView,
    frame: wgpu::BindGroup,
    light: wgpu::BindGroup,
    materials: Vec<wgpu::BindGroup>,
}

impl FrameBindings {
    fn default_material(&self) -> &wgpu::BindGroup {
        &self.materials[self.materials.len() - 1]
    }

    fn material(&self, index: usize) -> &wgpu::BindGroup {
        self.materials
            .get(index)
            .unwrap_or_else(|| self.default_material())
    }
}

/// The scene's buffers for phase 1; `None` where there is nothing to draw.
struct SceneBuffers {
    vertices: Option<wgpu::Buffer>,
    indices: Option<wgpu::Buffer>,
    lines: Option<wgpu::Buffer>,
    casters: Option<(wgpu::Buffer, u32)>,
}

/// Phase 1's targets, each `width × height`.
struct CentreTargets {
    /// Shade and surface id at each pixel centre.
    shade: wgpu::Texture,
    /// Depth along the optical axis, metres (0 = sky).
    depth_m: wgpu::Texture,
    target_id: wgpu::Texture,
    /// The near-field coefficients (`scene.wgsl`'s `near_a`, `near_b`).
    near: [wgpu::Texture; 2],
    lines: wgpu::Texture,
    depth: wgpu::Texture,
}

/// A colour attachment, cleared to transparent black or loaded; stored either way.
pub(super) fn color_attachment(
    view: &wgpu::TextureView,
    clear: bool,
) -> wgpu::RenderPassColorAttachment<'_> {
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

/// A depth attachment, cleared to `clear` or loaded; stored either way.
pub(super) fn depth_attachment(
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

/// A render pass with these attachments and nothing else.
fn begin_pass<'e>(
    encoder: &'e mut wgpu::CommandEncoder,
    label: &str,
    color: &[Option<wgpu::RenderPassColorAttachment<'_>>],
    depth: Option<wgpu::RenderPassDepthStencilAttachment<'_>>,
) -> wgpu::RenderPass<'e> {
    encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: color,
        depth_stencil_attachment: depth,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}

fn view(tex: &wgpu::Texture) -> wgpu::TextureView {
    tex.create_view(&Default::default())
}

impl Renderer {
    /// Renders one pinhole frame: phase 1, its read-back, then the edge pixels through the coverage pass.
    pub(super) fn encode_and_read(
        &self,
        scene: &Scene,
        geometry: &SceneGeometry,
        lighting: &Lighting,
        optical_from_vehicle: &RigidTransform,
        cam: RasterCamera,
        samples: u32,
    ) -> Result<RenderedFrame, CameraError> {
        let sun = sun_in_optical(lighting, optical_from_vehicle);
        let ambient = Ambient::new(scene, geometry, lighting, optical_from_vehicle);
        let occluders = Occluders::build(scene, geometry, &ambient, sun, lighting.sun_irradiance);
        let casters = map_casters(geometry, &occluders.analytic);
        let (light_from_optical, texel_m) = shadow_projection(&geometry.vertices, &casters, sun);
        // The sky behind everything: its radiance, π L_sky = E_sky (docs/camera.md, "Light transport").
        let sky_background = ambient.sky as f32;
        let uniform = pass_uniform(&cam, lighting, sun, &light_from_optical, texel_m, &ambient);
        let bindings = self.frame_bindings(scene, &uniform, casters.iter().any(|&c| c));
        let buffers = self.scene_buffers(geometry, &casters);
        let targets = self.centre_targets(&cam);

        let mut encoder = self.device.create_command_encoder(&Default::default());
        self.encode_shadow_map(&mut encoder, &bindings, &buffers);
        self.encode_centre(&mut encoder, geometry, &bindings, &buffers, &targets);
        let readbacks = [
            self.readback(&mut encoder, &targets.shade, cam.width, cam.height, 8),
            self.readback(&mut encoder, &targets.depth_m, cam.width, cam.height, 4),
            self.readback(&mut encoder, &targets.target_id, cam.width, cam.height, 4),
            self.readback(&mut encoder, &targets.lines, cam.width, cam.height, 1),
        ];
        // The near-field coefficients are read only where there are occluders to apply.
        let near_readbacks = (!occluders.objects.is_empty()).then(|| {
            targets
                .near
                .each_ref()
                .map(|t| self.readback(&mut encoder, t, cam.width, cam.height, 16))
        });
        self.queue.submit([encoder.finish()]);
        let [centre, depth_m, target_id, lines] = &readbacks;
        let mut centre = self.map_plane(centre, cam.width, cam.height)?;
        let depth_m = self.map_plane(depth_m, cam.width, cam.height)?;
        let target_id = self.map_plane(target_id, cam.width, cam.height)?;
        let lines = self.map_plane(lines, cam.width, cam.height)?;
        if let Some([a, b]) = &near_readbacks {
            let a = self.map_plane(a, cam.width, cam.height)?;
            let b = self.map_plane(b, cam.width, cam.height)?;
            near_field::apply(
                &occluders,
                &ambient,
                sun,
                &cam,
                near_field::Planes {
                    depth_m: bytemuck::cast_slice(&depth_m),
                    a: bytemuck::cast_slice(&a),
                    b: bytemuck::cast_slice(&b),
                },
                bytemuck::cast_slice_mut(&mut centre),
            );
        }

        let irradiance = self.resolve_irradiance(
            scene,
            geometry,
            lighting,
            sun,
            &ambient,
            &cam,
            samples,
            Phase1 {
                centre: &centre,
                lines: &lines,
                sky: sky_background,
            },
        )?;
        Ok(RenderedFrame {
            width: cam.width,
            height: cam.height,
            irradiance,
            depth_m: bytemuck::cast_slice::<u8, f32>(&depth_m)
                .iter()
                .map(|&d| if d > 0.0 { d } else { f32::INFINITY })
                .collect(),
            target_id: bytemuck::cast_slice(&target_id).to_vec(),
        })
    }

    /// The frame's bind groups: pass uniform and a fresh shadow map, the sun's view, and the materials with
    /// their textures uploaded.
    fn frame_bindings(&self, scene: &Scene, uniform: &PassUniform, map: bool) -> FrameBindings {
        let device = &self.device;
        let layouts = &self.pipelines.layouts;
        let pass_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("centre pass"),
            contents: bytemuck::bytes_of(uniform),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let light_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("light"),
            contents: bytemuck::cast_slice(&uniform.light_from_optical),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        // Without casters left to the map, a 1 × 1 map cleared to the far plane: every lookup is lit.
        let map_size = if map { SHADOW_MAP_SIZE } else { 1 };
        let shadow_tex = self.target(
            "shadow map",
            map_size,
            map_size,
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        );
        let shadow_view = view(&shadow_tex);
        let frame = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("frame"),
            layout: &layouts.frame,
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
                    resource: wgpu::BindingResource::Sampler(&self.pipelines.shadow_sampler),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: self.pipelines.env_brdf.as_entire_binding(),
                },
            ],
        });
        let light = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("light"),
            layout: &layouts.shadow,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: light_buffer.as_entire_binding(),
            }],
        });
        FrameBindings {
            shadow_view,
            frame,
            light,
            materials: self.material_groups(scene),
        }
    }

    /// One bind group per scene material, then the default material's.
    fn material_groups(&self, scene: &Scene) -> Vec<wgpu::BindGroup> {
        let device = &self.device;
        let texture_views: Vec<wgpu::TextureView> = scene
            .textures
            .iter()
            .map(|t| self.upload_texture(t))
            .collect();
        let default_material = default_material();
        scene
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
                    layout: &self.pipelines.layouts.material,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: buf.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::TextureView(
                                tex.unwrap_or(&self.pipelines.white_texture),
                            ),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: wgpu::BindingResource::Sampler(&self.pipelines.base_sampler),
                        },
                    ],
                })
            })
            .collect()
    }

    /// Uploads the scene's vertices, triangles, feature-edge lines and the shadow map's caster triangles
    /// (`casters`, per vertex).
    fn scene_buffers(&self, geometry: &SceneGeometry, casters: &[bool]) -> SceneBuffers {
        let buffer = |label: &str, contents: &[u8], usage| {
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents,
                    usage,
                })
        };
        let index = wgpu::BufferUsages::INDEX;
        let has_triangles = !geometry.indices.is_empty();
        let casters = caster_indices(geometry, casters);
        SceneBuffers {
            vertices: has_triangles.then(|| {
                buffer(
                    "vertices",
                    bytemuck::cast_slice(&geometry.vertices),
                    wgpu::BufferUsages::VERTEX,
                )
            }),
            indices: has_triangles
                .then(|| buffer("indices", bytemuck::cast_slice(&geometry.indices), index)),
            lines: (!geometry.lines.is_empty() && has_triangles).then(|| {
                buffer(
                    "feature edges",
                    bytemuck::cast_slice(&geometry.lines),
                    index,
                )
            }),
            casters: (!casters.is_empty()).then(|| {
                (
                    buffer("shadow casters", bytemuck::cast_slice(&casters), index),
                    casters.len() as u32,
                )
            }),
        }
    }

    fn centre_targets(&self, cam: &RasterCamera) -> CentreTargets {
        let usage_rt = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let (w, h) = (cam.width, cam.height);
        CentreTargets {
            shade: self.target("centre shade", w, h, CENTRE_FORMAT, usage_rt),
            depth_m: self.target("label depth", w, h, ACCUM_FORMAT, usage_rt),
            target_id: self.target("label id", w, h, ID_FORMAT, usage_rt),
            near: [
                self.target("near field a", w, h, NEAR_FORMAT, usage_rt),
                self.target("near field b", w, h, NEAR_FORMAT, usage_rt),
            ],
            lines: self.target("feature edges", w, h, LINE_FORMAT, usage_rt),
            depth: self.target(
                "depth",
                w,
                h,
                DEPTH_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
        }
    }

    /// The sun's depth map of the shadow casters.
    fn encode_shadow_map(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        bindings: &FrameBindings,
        buffers: &SceneBuffers,
    ) {
        let mut pass = begin_pass(
            encoder,
            "shadow map",
            &[],
            Some(depth_attachment(&bindings.shadow_view, Some(1.0))),
        );
        if let (Some(vb), Some((cb, count))) = (&buffers.vertices, &buffers.casters) {
            pass.set_pipeline(&self.pipelines.shadow);
            pass.set_bind_group(0, &bindings.light, &[]);
            pass.set_vertex_buffer(0, vb.slice(..));
            pass.set_index_buffer(cb.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..*count, 0, 0..1);
        }
    }

    /// Depth pre-pass, centre pass (one shade per pixel) and the feature-edge lines.
    fn encode_centre(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        geometry: &SceneGeometry,
        bindings: &FrameBindings,
        buffers: &SceneBuffers,
        targets: &CentreTargets,
    ) {
        let depth_view = view(&targets.depth);
        let (shade, depth_m, target_id, lines) = (
            view(&targets.shade),
            view(&targets.depth_m),
            view(&targets.target_id),
            view(&targets.lines),
        );
        let (near_a, near_b) = (view(&targets.near[0]), view(&targets.near[1]));
        let drawable = buffers.vertices.as_ref().zip(buffers.indices.as_ref());
        {
            let mut pre = begin_pass(
                encoder,
                "depth pre-pass",
                &[],
                Some(depth_attachment(&depth_view, Some(0.0))),
            );
            if let Some((vb, ib)) = drawable {
                pre.set_pipeline(&self.pipelines.prepass);
                pre.set_bind_group(0, &bindings.frame, &[]);
                pre.set_bind_group(1, bindings.default_material(), &[]);
                pre.set_vertex_buffer(0, vb.slice(..));
                pre.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                pre.draw_indexed(0..geometry.indices.len() as u32, 0, 0..1);
            }
        }
        {
            let mut pass = begin_pass(
                encoder,
                "centre",
                &[
                    Some(color_attachment(&shade, true)),
                    Some(color_attachment(&depth_m, true)),
                    Some(color_attachment(&target_id, true)),
                    Some(color_attachment(&near_a, true)),
                    Some(color_attachment(&near_b, true)),
                ],
                Some(depth_attachment(&depth_view, None)),
            );
            if let Some((vb, ib)) = drawable {
                pass.set_pipeline(&self.pipelines.centre);
                pass.set_bind_group(0, &bindings.frame, &[]);
                pass.set_vertex_buffer(0, vb.slice(..));
                pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                for draw in &geometry.draws {
                    pass.set_bind_group(1, bindings.material(draw.material), &[]);
                    pass.draw_indexed(draw.first..draw.first + draw.count, 0, 0..1);
                }
            }
        }
        let mut pass = begin_pass(
            encoder,
            "feature edges",
            &[Some(color_attachment(&lines, true))],
            None,
        );
        if let (Some(vb), Some(lb)) = (&buffers.vertices, &buffers.lines) {
            pass.set_pipeline(&self.pipelines.edge_lines);
            pass.set_bind_group(0, &bindings.frame, &[]);
            pass.set_bind_group(1, bindings.default_material(), &[]);
            pass.set_vertex_buffer(0, vb.slice(..));
            pass.set_index_buffer(lb.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..geometry.lines.len() as u32, 0, 0..1);
        }
    }

    /// Between the phases and after: every pixel's centre value, then the box-filter mean of each edge pixel
    /// from the coverage pass.
    #[allow(clippy::too_many_arguments)] // the frame's inputs, each used once
    fn resolve_irradiance(
        &self,
        scene: &Scene,
        geometry: &SceneGeometry,
        lighting: &Lighting,
        sun: DVec3,
        ambient: &Ambient,
        cam: &RasterCamera,
        samples: u32,
        phase1: Phase1<'_>,
    ) -> Result<Vec<f32>, CameraError> {
        let (w, h) = (cam.width as usize, cam.height as usize);
        let centre: &[[f32; 2]] = bytemuck::cast_slice(phase1.centre);
        let shade: Vec<f32> = centre.iter().map(|c| c[0]).collect();
        let surface: Vec<u32> = centre.iter().map(|c| c[1] as u32).collect();
        let image = CentreImage {
            width: w,
            height: h,
            shade: &shade,
            surface: &surface,
            sky: phase1.sky,
        };
        let edge = if self.edge_mask {
            coverage::edge_pixels(w, h, &surface, phase1.lines)
        } else {
            vec![true; w * h]
        };
        let mut irradiance: Vec<f32> = (0..w * h).map(|i| image.interior_value(i)).collect();
        if !geometry.indices.is_empty() {
            let lattice = SampleLattice::new(samples);
            let tile = coverage_tile_px(&lattice);
            let tiles = coverage::edge_tiles(w, h, &edge, tile as usize);
            let fallback = FallbackShade::new(scene, geometry, lighting, sun, ambient);
            self.resolve_edges(
                &EdgeResolve {
                    geometry,
                    cam,
                    lattice: &lattice,
                    tile,
                    tiles: &tiles,
                    edge: &edge,
                    image: &image,
                    fallback: &fallback,
                },
                &mut irradiance,
            )?;
        }
        Ok(irradiance)
    }
}

/// What phase 1 read back that the resolve needs.
struct Phase1<'a> {
    /// Shade and surface id per pixel, `[f32; 2]` each.
    centre: &'a [u8],
    /// Non-zero where a feature edge was drawn.
    lines: &'a [u8],
    /// Value of the sky.
    sky: f32,
}
