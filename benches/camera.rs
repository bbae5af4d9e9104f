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

/// Timed repetitions of each measurement (after one warm-up).
const REPS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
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
        let mean =
            renderer.fill_rate_floor(model.width_px, model.height_px, model.samples_per_pixel)?;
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
