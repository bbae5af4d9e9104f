//! Phase 2, the coverage pass: the samples of every edge tile rasterised into a coverage atlas (one scissored
//! draw per tile, as many batches as the atlas needs), read back and resolved on the CPU into the box-filter
//! mean of each edge pixel (see [`crate::sensors::camera::coverage`]).

use std::ops::Range;

use rayon::prelude::*;
use wgpu::util::DeviceExt;

use super::frame::{color_attachment, depth_attachment};
use super::pipelines::{CoverageVertex, TileUniform, COVERAGE_FORMAT, DEPTH_FORMAT};
use super::raster::coverage_clip;
use super::readback::{copy_to_buffer, padded_row_bytes};
use super::{RasterCamera, Renderer, SceneGeometry, NEAR_PLANE_M};
use crate::sensors::camera::coverage::{
    tile_triangles, Atlas, CentreImage, FallbackShade, SampleLattice,
};
use crate::sensors::camera::CameraError;

/// Largest side of the coverage atlas, texels (more edge tiles than fit are drawn in further batches).
const MAX_ATLAS_SIDE: u32 = 4096;
/// A kept coverage atlas is reused while it has at most this many times the texels a batch uses.
const ATLAS_SLACK: u64 = 16;

/// The coverage atlas, its depth buffer and a read-back buffer for all of it.
pub(super) struct AtlasTargets {
    size: [u32; 2],
    ids: wgpu::Texture,
    depth: wgpu::Texture,
    readback: wgpu::Buffer,
}

/// What the coverage pass resolves: the edge pixels of one frame, their tiles, and what each sample's value
/// is taken from.
pub(super) struct EdgeResolve<'a> {
    pub geometry: &'a SceneGeometry,
    pub cam: &'a RasterCamera,
    pub lattice: &'a SampleLattice,
    /// Side of an edge tile, pixels.
    pub tile: u32,
    /// Top-left pixel of every edge tile.
    pub tiles: &'a [[u32; 2]],
    /// Per pixel: whether it is an edge pixel.
    pub edge: &'a [bool],
    pub image: &'a CentreImage<'a>,
    pub fallback: &'a FallbackShade,
}

/// How edge tiles are laid out in the atlas: one `slot`-texel slot per tile, `cols` slots per row.
struct AtlasLayout {
    /// [`SampleLattice::tile_extent`]`(tile)`: lattice coordinates of a slot's first and last texel.
    lo: [i64; 2],
    slot: [u32; 2],
    cols: u32,
    /// Tiles per batch.
    per_batch: usize,
}

impl AtlasLayout {
    fn new(lattice: &SampleLattice, tile: u32, max_side: u32) -> Self {
        let (lo, hi) = lattice.tile_extent(tile);
        let slot = [(hi[0] - lo[0] + 1) as u32, (hi[1] - lo[1] + 1) as u32];
        let side = MAX_ATLAS_SIDE.min(max_side);
        let cols = (side / slot[0]).max(1);
        let rows_max = (side / slot[1]).max(1);
        Self {
            lo,
            slot,
            cols,
            per_batch: (cols * rows_max) as usize,
        }
    }

    /// Top-left texel of slot `s` of a batch.
    fn slot_origin(&self, s: usize) -> [u32; 2] {
        [
            (s as u32 % self.cols) * self.slot[0],
            (s as u32 / self.cols) * self.slot[1],
        ]
    }

    /// The texels a batch of `tiles` tiles uses, top-left.
    fn used(&self, tiles: usize) -> [u32; 2] {
        let rows = (tiles as u32).div_ceil(self.cols);
        [
            self.cols.min(tiles as u32) * self.slot[0],
            rows * self.slot[1],
        ]
    }
}

impl Renderer {
    /// Rasterises the samples of every edge tile into the coverage atlas and writes the box-filter mean of
    /// each edge pixel into `irradiance`.
    pub(super) fn resolve_edges(
        &self,
        job: &EdgeResolve<'_>,
        irradiance: &mut [f32],
    ) -> Result<(), CameraError> {
        if job.tiles.is_empty() {
            return Ok(());
        }
        let layout = AtlasLayout::new(
            job.lattice,
            job.tile,
            self.device.limits().max_texture_dimension_2d,
        );
        let vertex_buffer = self.coverage_vertices(job.geometry);
        let (tile_indices, tile_ranges) =
            tile_triangles(job.geometry, job.cam, job.tiles, job.tile);
        if tile_indices.is_empty() {
            // Nothing in front of the camera reaches an edge tile: every sample sees the sky.
            for (i, &e) in job.edge.iter().enumerate() {
                if e {
                    irradiance[i] = job.image.sky;
                }
            }
            return Ok(());
        }
        let index_buffer = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("coverage indices"),
                contents: bytemuck::cast_slice(&tile_indices),
                usage: wgpu::BufferUsages::INDEX,
            });
        let mut targets = self
            .atlas_cache
            .lock()
            .map_err(|_| CameraError::AtlasCachePoisoned)?
            .take();
        let batches = job
            .tiles
            .chunks(layout.per_batch)
            .zip(tile_ranges.chunks(layout.per_batch));
        for (batch, ranges) in batches {
            let used = layout.used(batch.len());
            let atlas = self.atlas_for(targets.take(), used);
            let draw = BatchDraw {
                layout: &layout,
                atlas: &atlas,
                used,
                batch,
                ranges,
                vertices: &vertex_buffer,
                indices: &index_buffer,
            };
            let row_bytes = self.draw_batch(job, &draw);
            for (i, v) in self.resolve_batch(job, &draw, row_bytes)? {
                irradiance[i] = v;
            }
            targets = Some(atlas);
        }
        if let Ok(mut cache) = self.atlas_cache.lock() {
            *cache = targets;
        }
        Ok(())
    }

    /// The scene de-indexed, each vertex carrying 1 + its triangle's index.
    fn coverage_vertices(&self, geometry: &SceneGeometry) -> wgpu::Buffer {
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
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("coverage vertices"),
                contents: bytemuck::cast_slice(&vertices),
                usage: wgpu::BufferUsages::VERTEX,
            })
    }

    /// Atlas targets for a batch using `used` texels: the kept ones while they fit and hold at most
    /// [`ATLAS_SLACK`] times the texels used (the whole atlas is cleared each batch); otherwise new ones of
    /// the larger of the two sizes, or of the size used when the kept ones were far too large.
    fn atlas_for(&self, kept: Option<AtlasTargets>, used: [u32; 2]) -> AtlasTargets {
        let used_texels = used[0] as u64 * used[1] as u64;
        let texels = |t: &AtlasTargets| t.size[0] as u64 * t.size[1] as u64;
        match kept {
            Some(t) if texels(&t) > ATLAS_SLACK * used_texels => self.atlas_targets(used),
            Some(t) if t.size[0] >= used[0] && t.size[1] >= used[1] => t,
            Some(t) => self.atlas_targets([t.size[0].max(used[0]), t.size[1].max(used[1])]),
            None => self.atlas_targets(used),
        }
    }

    /// New coverage-atlas targets of `size` texels.
    fn atlas_targets(&self, size: [u32; 2]) -> AtlasTargets {
        let row_bytes = padded_row_bytes(size[0], 4);
        AtlasTargets {
            size,
            ids: self.target(
                "coverage atlas",
                size[0],
                size[1],
                COVERAGE_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            ),
            depth: self.target(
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

    /// Per slot of a batch, at the device's uniform alignment: where its tile's samples land in the atlas.
    fn tile_uniforms(&self, job: &EdgeResolve<'_>, draw: &BatchDraw<'_>) -> Vec<u8> {
        let lattice = job.lattice;
        let m = lattice.lattice_from_pixel;
        let a = [
            [m[0][0] as f64, m[0][1] as f64],
            [m[1][0] as f64, m[1][1] as f64],
        ];
        let origin = 0.5 / lattice.n as f64;
        let lo = draw.layout.lo;
        let stride = self.uniform_align as usize;
        let mut uniform_bytes = vec![0u8; stride * draw.batch.len()];
        for (s, t) in draw.batch.iter().enumerate() {
            // Texel X of image raster point r: X = M·(r − o) − (M·tile + lo) + slot + ½.
            let c = lattice.of_pixel(t[0] as i64, t[1] as i64);
            let so = draw.layout.slot_origin(s);
            let b = [
                -(a[0][0] + a[0][1]) * origin - (c[0] + lo[0]) as f64 + so[0] as f64 + 0.5,
                -(a[1][0] + a[1][1]) * origin - (c[1] + lo[1]) as f64 + so[1] as f64 + 0.5,
            ];
            // The viewport spans the texels used, whatever the size of the kept targets: a frame rasterises
            // the same way whatever came before it (same seed ⇒ same bytes).
            let (clip_x, clip_y) = coverage_clip(
                &job.cam.intrinsics,
                a,
                b,
                [draw.used[0] as f64, draw.used[1] as f64],
            );
            let u = TileUniform {
                clip_x,
                clip_y,
                near: [NEAR_PLANE_M as f32, 0.0, 0.0, 0.0],
            };
            let bytes = bytemuck::bytes_of(&u);
            uniform_bytes[s * stride..s * stride + bytes.len()].copy_from_slice(bytes);
        }
        uniform_bytes
    }

    /// Draws one batch of tiles into the atlas and records its read-back; returns the padded row size.
    fn draw_batch(&self, job: &EdgeResolve<'_>, draw: &BatchDraw<'_>) -> u32 {
        let device = &self.device;
        let (slot, used) = (draw.layout.slot, draw.used);
        let stride = self.uniform_align as usize;
        let tile_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("coverage tiles"),
            contents: &self.tile_uniforms(job, draw),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let tile_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("coverage tiles"),
            layout: &self.pipelines.layouts.coverage,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &tile_buffer,
                    offset: 0,
                    size: wgpu::BufferSize::new(std::mem::size_of::<TileUniform>() as u64),
                }),
            }],
        });
        let atlas_view = draw.atlas.ids.create_view(&Default::default());
        let atlas_depth_view = draw.atlas.depth.create_view(&Default::default());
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
            pass.set_pipeline(&self.pipelines.coverage);
            pass.set_vertex_buffer(0, draw.vertices.slice(..));
            pass.set_index_buffer(draw.indices.slice(..), wgpu::IndexFormat::Uint32);
            for (s, range) in draw.ranges.iter().enumerate() {
                if range.is_empty() {
                    continue;
                }
                let so = draw.layout.slot_origin(s);
                pass.set_bind_group(0, &tile_group, &[(s * stride) as u32]);
                pass.set_scissor_rect(so[0], so[1], slot[0], slot[1]);
                pass.draw_indexed(range.clone(), 0, 0..1);
            }
        }
        let row_bytes = copy_to_buffer(
            &mut encoder,
            &draw.atlas.ids,
            &draw.atlas.readback,
            used[0],
            used[1],
            4,
        );
        self.queue.submit([encoder.finish()]);
        row_bytes
    }

    /// Maps a drawn batch's atlas and resolves each of its tiles' edge pixels independently (and so
    /// deterministically) in parallel: (pixel index, value).
    fn resolve_batch(
        &self,
        job: &EdgeResolve<'_>,
        draw: &BatchDraw<'_>,
        row_bytes: u32,
    ) -> Result<Vec<(usize, f32)>, CameraError> {
        let bytes = row_bytes as u64 * draw.used[1] as u64;
        let view = self.map_read(&draw.atlas.readback, bytes)?;
        let ids: &[u32] = bytemuck::try_cast_slice(&view).map_err(CameraError::ReadbackLayout)?;
        let atlas = Atlas {
            ids,
            width: (row_bytes / 4) as usize,
            extent_min: draw.layout.lo,
        };
        let values: Vec<Vec<(usize, f32)>> = draw
            .batch
            .par_iter()
            .enumerate()
            .map(|(s, t)| {
                let so = draw.layout.slot_origin(s);
                atlas.resolve_tile(
                    job.lattice,
                    *t,
                    job.tile,
                    [so[0] as i64, so[1] as i64],
                    job.edge,
                    job.image,
                    |tri| (job.fallback.surface[tri], job.fallback.of_triangle(tri)),
                )
            })
            .collect();
        drop(view);
        draw.atlas.readback.unmap();
        Ok(values.into_iter().flatten().collect())
    }
}

/// One batch of edge tiles and the buffers and targets it is drawn with.
struct BatchDraw<'a> {
    layout: &'a AtlasLayout,
    atlas: &'a AtlasTargets,
    /// Texels the batch uses, top-left of the atlas.
    used: [u32; 2],
    /// Top-left pixel of each tile.
    batch: &'a [[u32; 2]],
    /// Per tile: its range of `indices`.
    ranges: &'a [Range<u32>],
    vertices: &'a wgpu::Buffer,
    indices: &'a wgpu::Buffer,
}
