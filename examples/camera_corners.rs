//! Writes the inputs of `bench/opencv_corners.py`: noise-free (`--ideal`) images of the `paper` preset's
//! camera looking at the `paper` chessboard turned by 0°, 5°, 10°, 15°, 25° and 45°, and their labels.
//!
//! ```text
//! cargo run --example camera_corners -- OUT_DIR [SAMPLES_PER_PIXEL [PSF_SIGMA_PX [K1]]]
//! python3 bench/opencv_corners.py OUT_DIR
//! ```

use std::path::PathBuf;

use anyhow::Context;
use glam::{DMat3, DVec3};
use rigcal::geometry::RigidTransform;
use rigcal::scenario::{LoadedScenario, TargetKind};
use rigcal::scene::models;
use rigcal::sensors::camera::{self, testscene, Renderer};

/// Board slants about its vertical axis, degrees.
const SLANTS_DEG: [f64; 6] = [0.0, 5.0, 10.0, 15.0, 25.0, 45.0];
/// Board centre in the vehicle frame: 4.6 m ahead of the camera, a little to the left.
const BOARD_CENTRE: [f64; 2] = [6.5, 0.3];

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(
        args.next()
            .context("usage: camera_corners OUT_DIR [SAMPLES_PER_PIXEL [PSF_SIGMA_PX [K1]]]")?,
    );
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let loaded = LoadedScenario::load("paper")?;
    let scenario = &loaded.scenario;
    let (spec, model) = scenario
        .cameras()
        .next()
        .context("the paper preset has a camera")?;
    let mut model = model.clone();
    if let Some(spp) = args.next() {
        model.samples_per_pixel = spp
            .parse()
            .context("SAMPLES_PER_PIXEL must be an integer")?;
    }
    if let Some(psf) = args.next() {
        model.ccd.psf_sigma_px = psf.parse().context("PSF_SIGMA_PX must be a number")?;
    }
    if let Some(k1) = args.next() {
        // Radial distortion k1 (k2 = −k1/4), to check that labels follow the distorted pixels.
        let k1: f64 = k1.parse().context("K1 must be a number")?;
        model.distortion = [k1, -k1 / 4.0, 0.0, 0.0, 0.0];
    }
    let vehicle_from_camera = spec.vehicle_from_sensor();
    let board = scenario.targets.chessboard.clone();
    let renderer = Renderer::new()?;
    eprintln!("adapter: {}", renderer.adapter_description());
    let eye = vehicle_from_camera.translation;
    let centre = DVec3::new(BOARD_CENTRE[0], BOARD_CENTRE[1], board.centre_height_m);
    for slant in SLANTS_DEG {
        let vehicle_from_board = testscene::board_facing(eye, centre, slant.to_radians());
        let mut scene = rigcal::scene::Scene::default();
        testscene::add_ground(
            &mut scene,
            scenario.ground.height_m,
            scenario.ground.extent_m,
            0.16,
            Some(16),
            2.0,
        );
        // The scene builder's board model (frame: x = face normal, y = right as seen from the front, z up).
        let r = vehicle_from_board.rotation;
        let builder_pose = RigidTransform::new(
            DMat3::from_cols(r.z_axis, r.x_axis, r.y_axis),
            vehicle_from_board.translation,
        );
        scene.append(
            models::chessboard_target(&board),
            builder_pose,
            3,
            Some(TargetKind::Chessboard),
        );
        testscene::add_box(
            &mut scene,
            DVec3::new(centre.x + 0.3, centre.y, 0.3),
            DVec3::new(0.1, 0.1, 0.3),
            0.5,
            4,
        );
        let t = std::time::Instant::now();
        let frame = renderer.render(&scene, &model, &scenario.lighting, &vehicle_from_camera)?;
        let image = camera::expose(&frame, &model, &spec.name, 0, true)?;
        let corners: Vec<DVec3> = models::chessboard_inner_corners(&board)
            .into_iter()
            .map(|p| builder_pose * p)
            .collect();
        let label = camera::chessboard_labels(
            &model,
            &vehicle_from_camera,
            &frame,
            3,
            board.inner_corners,
            &corners,
            vehicle_from_board.translation,
        )?;
        let stem = format!("slant_{:02}", slant as u32);
        camera::write_png(&out.join(format!("{stem}.png")), &image)?;
        camera::write_exr(&out.join(format!("{stem}.exr")), &frame)?;
        std::fs::write(
            out.join(format!("{stem}.json")),
            serde_json::to_string_pretty(&label)?,
        )?;
        let visible = label.visible.iter().filter(|&&v| v).count();
        eprintln!(
            "{stem}: {:.2} s, {visible}/{} corners visible, centre {:?}",
            t.elapsed().as_secs_f64(),
            label.visible.len(),
            label.centre_px
        );
    }
    Ok(())
}
