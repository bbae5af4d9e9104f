//! Camera throughput: frames/s at 720×576 with the default samples per pixel, next to the fill-rate floor of
//! the same adapter (the same number of full-screen additive passes with a constant fragment, plus the
//! read-back). The ratio is the figure (target ≤ 2).
//!
//! ```text
//! cargo bench --bench camera                 # release profile
//! cargo bench --bench camera --profile dev   # no release build needed; the GPU work is the same
//! ```

use std::time::Instant;

use glam::DVec3;
use rigcal::scenario::LoadedScenario;
use rigcal::scene::Scene;
use rigcal::sensors::camera::{self, testscene, Renderer};
use wgpu::util::DeviceExt;

/// Timed repetitions of each measurement (after one warm-up).
const REPS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The fill-rate floor of an adapter: `samples` passes of one full-screen triangle (`render::FILL_WGSL`),
/// additively blended into a `width × height` R32Float target, then read back — the same sample loop the
/// camera would run with nothing to draw.
struct FillRateFloor {
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::RenderPipeline,
}

const FILL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;

impl FillRateFloor {
    fn new(device: &wgpu::Device) -> Self {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("fill.wgsl"),
            source: wgpu::ShaderSource::Wgsl(camera::render::FILL_WGSL.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("fill"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("fill"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let add = wgpu::BlendComponent {
            src_factor: wgpu::BlendFactor::One,
            dst_factor: wgpu::BlendFactor::One,
            operation: wgpu::BlendOperation::Add,
        };
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("fill-rate floor"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_fill"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_fill"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: FILL_FORMAT,
                    blend: Some(wgpu::BlendState {
                        color: add,
                        alpha: add,
                    }),
                    write_mask: wgpu::ColorWrites::RED,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        Self { layout, pipeline }
    }

    /// Runs the floor once; returns the mean of the target (= 1 when every pass covered every pixel).
    fn run(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        width: u32,
        height: u32,
        samples: u32,
    ) -> Result<f64, Box<dyn std::error::Error>> {
        let n = samples.max(1);
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let value = [1.0f32 / n as f32, 0.0, 0.0, 0.0];
        let buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("fill"),
            contents: bytemuck::cast_slice(&value),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("fill"),
            layout: &self.layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: buf.as_entire_binding(),
            }],
        });
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let target = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("fill"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: FILL_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = target.create_view(&Default::default());
        let mut encoder = device.create_command_encoder(&Default::default());
        for k in 0..n {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("fill"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: if k == 0 {
                            wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT)
                        } else {
                            wgpu::LoadOp::Load
                        },
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.draw(0..3, 0..1);
        }
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let row_bytes = (width * 4).div_ceil(align) * align;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: row_bytes as u64 * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        encoder.copy_texture_to_buffer(
            target.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row_bytes),
                    rows_per_image: Some(height),
                },
            },
            size,
        );
        queue.submit([encoder.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        readback.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: None,
        })?;
        rx.recv()??;
        let mut sum = 0.0f64;
        {
            let mapped = readback.get_mapped_range(..)?;
            for row in mapped.chunks_exact(row_bytes as usize) {
                let texels: &[f32] = bytemuck::cast_slice(&row[..(width * 4) as usize]);
                sum += texels.iter().map(|&x| x as f64).sum::<f64>();
            }
        }
        readback.unmap();
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(err.into());
        }
        Ok(sum / (width as f64 * height as f64))
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let loaded = LoadedScenario::load("paper")?;
    let scenario = &loaded.scenario;
    let (spec, model) = scenario
        .cameras()
        .next()
        .ok_or("the paper preset has a camera")?;
    let vehicle_from_camera = spec.vehicle_from_sensor();
    let board = scenario.targets.chessboard.clone();
    let eye = vehicle_from_camera.translation;
    let centre = DVec3::new(6.5, 0.3, board.centre_height_m);
    let vehicle_from_board = testscene::board_facing(eye, centre, 10f64.to_radians());
    let mut scene = Scene::default();
    testscene::add_ground(
        &mut scene,
        0.0,
        scenario.ground.extent_m,
        0.16,
        Some(16),
        2.0,
    );
    testscene::add_chessboard(&mut scene, &board, vehicle_from_board, 3);
    testscene::add_box(
        &mut scene,
        DVec3::new(centre.x + 0.3, centre.y, 0.3),
        DVec3::new(0.1, 0.1, 0.3),
        0.5,
        4,
    );

    let mut renderer = Renderer::new()?;
    let fill = FillRateFloor::new(renderer.device());
    println!("adapter: {}", renderer.adapter_description());
    println!(
        "camera {}×{}, {} samples/pixel, {} triangles",
        model.width_px,
        model.height_px,
        model.samples_per_pixel,
        scene.triangle_count()
    );

    let time = |f: &mut dyn FnMut() -> Result<(), Box<dyn std::error::Error>>| -> Result<f64, Box<dyn std::error::Error>> {
        f()?;
        let mut t = Vec::with_capacity(REPS);
        for _ in 0..REPS {
            let start = Instant::now();
            f()?;
            t.push(start.elapsed().as_secs_f64());
        }
        Ok(median(t))
    };
    // Interleaved (floor, render) pairs: on a shared machine the load changes between measurements, and the
    // per-pair ratio is the robust figure.
    let floor = || -> Result<f64, Box<dyn std::error::Error>> {
        let start = Instant::now();
        let mean = fill.run(
            renderer.device(),
            renderer.queue(),
            model.width_px,
            model.height_px,
            model.samples_per_pixel,
        )?;
        if (mean - 1.0).abs() > 1e-3 {
            return Err(format!("fill-rate floor covered {mean} of the target").into());
        }
        Ok(start.elapsed().as_secs_f64())
    };
    let render = || -> Result<f64, Box<dyn std::error::Error>> {
        let start = Instant::now();
        renderer.render(&scene, model, &scenario.lighting, &vehicle_from_camera)?;
        Ok(start.elapsed().as_secs_f64())
    };
    floor()?;
    render()?;
    let (mut floors, mut renders, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..REPS {
        let f = floor()?;
        let r = render()?;
        floors.push(f);
        renders.push(r);
        ratios.push(r / f);
    }
    let (floor_s, render_s, ratio) = (median(floors), median(renders), median(ratios));
    // The same render with every pixel sampled (no edge mask), interleaved with the masked one.
    let (mut full_ratios, mut full_times) = (Vec::new(), Vec::new());
    for _ in 0..REPS {
        renderer.set_edge_mask(false);
        let start = Instant::now();
        renderer.render(&scene, model, &scenario.lighting, &vehicle_from_camera)?;
        let full = start.elapsed().as_secs_f64();
        renderer.set_edge_mask(true);
        let start = Instant::now();
        renderer.render(&scene, model, &scenario.lighting, &vehicle_from_camera)?;
        let masked = start.elapsed().as_secs_f64();
        full_times.push(full);
        full_ratios.push(full / masked);
    }
    let one = rigcal::scenario::CameraModel {
        samples_per_pixel: 1,
        ..model.clone()
    };
    let one_s = time(&mut || {
        renderer.render(&scene, &one, &scenario.lighting, &vehicle_from_camera)?;
        Ok(())
    })?;
    let frame = renderer.render(&scene, model, &scenario.lighting, &vehicle_from_camera)?;
    let ccd_s = time(&mut || {
        camera::expose(&frame, model, &spec.name, 1, false)?;
        Ok(())
    })?;
    println!(
        "fill-rate floor : {:8.3} s/frame  {:7.3} frames/s",
        floor_s,
        1.0 / floor_s
    );
    println!(
        "camera render   : {:8.3} s/frame  {:7.3} frames/s",
        render_s,
        1.0 / render_s
    );
    println!("  of which fixed (shadow map, upload, centre pass, read-back; = 1-sample render): {one_s:.3} s");
    println!(
        "every pixel sampled (no edge mask): {:8.3} s/frame, {:.2}× the masked render (median of {REPS} pairs)",
        median(full_times),
        median(full_ratios)
    );
    println!("CCD model (CPU) : {:8.3} s/frame", ccd_s);
    println!("ratio render / floor = {ratio:.2} (median of {REPS} interleaved pairs; target ≤ 2)");
    println!(
        "ratio (render + CCD) / floor = {:.2}",
        (render_s + ccd_s) / floor_s
    );
    Ok(())
}
