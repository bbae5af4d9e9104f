//! The camera's host memory must not grow frame after frame (a corpus is thousands of frames). lavapipe
//! (Mesa 22.3) leaked ≈ 4 MB per 720×576 frame while the scene shader sampled its base texture inside a
//! divergent branch; this renders a textured `paper` frame repeatedly and bounds the growth. The full-size
//! measurement over 1,000 frames is `cargo bench --bench corpus -- memory`.

mod common;

use rigcal::scenario::LoadedScenario;
use rigcal::scene::build::SceneBuilder;

/// Frames rendered before the first reading (device warm-up, pipeline variants, allocator pools).
const WARM_UP_FRAMES: usize = 4;
/// Frames between the two readings.
const MEASURED_FRAMES: usize = 16;
/// Allowed growth over the measured frames, MiB (the leak was ≈ 4 MiB per frame).
const MAX_GROWTH_MIB: f64 = 16.0;

fn rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let kib: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap();
    kib / 1024.0
}

#[test]
fn rendering_frame_after_frame_does_not_grow_memory() {
    let Some(renderer) = common::renderer() else {
        return;
    };
    let mut loaded = LoadedScenario::load("paper").unwrap();
    for s in &mut loaded.scenario.sensors {
        if let Some(c) = s.camera.as_mut() {
            c.samples_per_pixel = 1;
        }
    }
    let builder = SceneBuilder::new(&loaded).unwrap();
    let scene = builder.frame(0).unwrap();
    assert!(
        scene
            .materials
            .iter()
            .any(|m| m.base_color_texture.is_some()),
        "the test needs a textured material (the asphalt ground)"
    );
    let (spec, model) = loaded.scenario.cameras().next().unwrap();
    let vehicle_from_camera = spec.vehicle_from_sensor();
    let render = || {
        renderer
            .render(
                &scene,
                model,
                &loaded.scenario.lighting,
                &vehicle_from_camera,
            )
            .unwrap()
    };
    for _ in 0..WARM_UP_FRAMES {
        render();
    }
    let before = rss_mib();
    let mut lit = 0usize;
    for _ in 0..MEASURED_FRAMES {
        let frame = render();
        lit = frame.irradiance.iter().filter(|&&v| v > 0.0).count();
    }
    let growth = rss_mib() - before;
    eprintln!("RSS grew {growth:.1} MiB over {MEASURED_FRAMES} frames");
    assert!(lit > 0, "the frames rendered nothing");
    assert!(
        growth < MAX_GROWTH_MIB,
        "RSS grew {growth:.1} MiB over {MEASURED_FRAMES} frames (≥ {MAX_GROWTH_MIB})"
    );
}
