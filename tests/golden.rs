//! Golden-image regression tests of the camera: canonical frames rendered on the Vulkan adapter (lavapipe)
//! through the CCD model, compared with NVIDIA FLIP (`nv-flip`) against the PNGs in `tests/golden/`.
//!
//! * A missing or unreadable golden fails the test; `RIGCAL_UPDATE_GOLDEN=1` writes it instead.
//! * On failure `<name>-actual.png` and `<name>-difference.png` (FLIP error map, magma) are written beside
//!   the golden.
//! * Regenerate every golden: `RIGCAL_UPDATE_GOLDEN=1 cargo test --test golden`.
//! * Without a Vulkan adapter (or with `RIGCAL_SKIP_GPU_TESTS` set) the tests fail with the install hint,
//!   unless `tests/allowed_skips.txt` lists them (`tests/common/mod.rs`).

mod common;
use common::renderer;
use std::path::{Path, PathBuf};

use glam::DVec3;
use rigcal::geometry::RigidTransform;
use rigcal::scenario::{CameraModel, Lighting};
use rigcal::scene::Scene;
use rigcal::sensors::camera::{self, testscene, CameraImage};

/// Camera pose of the `paper` preset.
fn paper_camera_pose() -> RigidTransform {
    RigidTransform::from_rpy(
        DVec3::new(1.90, 0.0, 1.55),
        0.9701f64.to_radians(),
        1.0797f64.to_radians(),
        0.9987f64.to_radians(),
    )
}

/// The paper camera at `1/scale` resolution (same field of view).
fn camera(scale: u32, samples: u32) -> CameraModel {
    let mut m = CameraModel::default();
    let s = scale as f64;
    m.width_px /= scale;
    m.height_px /= scale;
    m.pixel_pitch_um = [m.pixel_pitch_um[0] * s, m.pixel_pitch_um[1] * s];
    m.principal_point_px = [
        (m.width_px as f64 - 1.0) / 2.0,
        (m.height_px as f64 - 1.0) / 2.0,
    ];
    m.samples_per_pixel = samples;
    m
}

fn board_scene(slant_deg: f64, distance_m: f64) -> Scene {
    let board = testscene::paper_board();
    let eye = paper_camera_pose().translation;
    let centre = DVec3::new(eye.x + distance_m, 0.3, board.centre_height_m);
    let vehicle_from_board = testscene::board_facing(eye, centre, slant_deg.to_radians());
    let mut scene = Scene::default();
    testscene::add_ground(&mut scene, 0.0, 120.0, 0.16, Some(16), 2.0);
    testscene::add_chessboard(&mut scene, &board, vehicle_from_board, 3);
    testscene::add_box(
        &mut scene,
        DVec3::new(centre.x + 0.3, centre.y, 0.3),
        DVec3::new(0.1, 0.1, 0.3),
        0.5,
        4,
    );
    scene
}

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("golden")
}

fn rgb8(img: &CameraImage) -> Vec<u8> {
    img.pixels.iter().flat_map(|&p| [p, p, p]).collect()
}

/// Whether this run writes the goldens (`RIGCAL_UPDATE_GOLDEN=1`) instead of comparing with them.
fn updating() -> bool {
    std::env::var("RIGCAL_UPDATE_GOLDEN").is_ok_and(|v| v == "1")
}

/// The committed golden `name.png`; a missing or unreadable one fails the test with the way to write it.
fn load_golden(name: &str) -> image::RgbImage {
    load_golden_at(&golden_dir().join(format!("{name}.png")), name)
}

fn load_golden_at(golden: &Path, name: &str) -> image::RgbImage {
    match image::open(golden) {
        Ok(img) => img.into_rgb8(),
        Err(e) => panic!(
            "{name}: golden {} is missing or unreadable ({e}); a missing golden fails the test: write it with \
             `RIGCAL_UPDATE_GOLDEN=1 cargo test --test golden`, look at it, and commit it",
            golden.display()
        ),
    }
}

/// Compares with the golden `name.png`; mean FLIP must not exceed `max_mean_flip`.
fn check_golden(name: &str, img: &CameraImage, max_mean_flip: f32) {
    let dir = golden_dir();
    let golden = dir.join(format!("{name}.png"));
    if updating() {
        camera::write_png(&golden, img).unwrap();
        eprintln!("{name}: wrote golden {}", golden.display());
        return;
    }
    let reference = load_golden(name);
    assert_eq!(
        (reference.width(), reference.height()),
        (img.width, img.height),
        "{name}: golden size differs (regenerate with RIGCAL_UPDATE_GOLDEN=1)"
    );
    let ref_img =
        nv_flip::FlipImageRgb8::with_data(reference.width(), reference.height(), &reference);
    let test_img = nv_flip::FlipImageRgb8::with_data(img.width, img.height, &rgb8(img));
    let error_map = nv_flip::flip(ref_img, test_img, nv_flip::DEFAULT_PIXELS_PER_DEGREE);
    let mean = nv_flip::FlipPool::from_image(&error_map).mean();
    eprintln!("{name}: mean FLIP {mean:.5} (threshold {max_mean_flip})");
    if mean > max_mean_flip {
        camera::write_png(&dir.join(format!("{name}-actual.png")), img).unwrap();
        let vis = error_map.apply_color_lut(&nv_flip::magma_lut());
        image::RgbImage::from_raw(vis.width(), vis.height(), vis.to_vec())
            .unwrap()
            .save(dir.join(format!("{name}-difference.png")))
            .unwrap();
        panic!(
            "{name}: mean FLIP {mean:.5} > {max_mean_flip}; wrote {name}-actual.png and {name}-difference.png in {}",
            dir.display()
        );
    }
}

/// A golden that is not there, or not a PNG, fails the comparison instead of passing it (as a first run once
/// did, writing the golden and saying so).
#[test]
fn a_missing_or_unreadable_golden_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let garbage = tmp.path().join("garbage.png");
    std::fs::write(&garbage, b"not a png").unwrap();
    for (path, name) in [
        (tmp.path().join("absent.png"), "absent"),
        (garbage, "garbage"),
    ] {
        let panic = std::panic::catch_unwind(|| load_golden_at(&path, name)).unwrap_err();
        let msg = panic.downcast_ref::<String>().cloned().unwrap_or_default();
        for needle in [
            &format!("{name}: golden {}", path.display()),
            "missing or unreadable",
            "RIGCAL_UPDATE_GOLDEN=1 cargo test --test golden",
        ] {
            assert!(msg.contains(needle), "expected {needle:?} in: {msg}");
        }
    }
    // And every golden the tests compare with is committed and readable.
    for name in [
        "board_head_on_ideal",
        "board_head_on_noisy",
        "board_slanted_60_ideal",
        "board_slanted_60_noisy",
        "dark_low_contrast_noisy",
        "board_distorted_ideal",
    ] {
        let img = load_golden(name);
        assert!(img.width() > 0, "{name}");
    }
}

/// The metric discriminates: two different committed goldens of the same size are far apart.
#[test]
fn flip_tells_different_frames_apart() {
    let (a, b) = (
        load_golden("board_head_on_noisy"),
        load_golden("board_slanted_60_noisy"),
    );
    let fa = nv_flip::FlipImageRgb8::with_data(a.width(), a.height(), &a);
    let fb = nv_flip::FlipImageRgb8::with_data(b.width(), b.height(), &b);
    let mean =
        nv_flip::FlipPool::from_image(&nv_flip::flip(fa, fb, nv_flip::DEFAULT_PIXELS_PER_DEGREE))
            .mean();
    assert!(
        mean > FLIP_NOISY,
        "FLIP between different frames is only {mean}"
    );
    eprintln!("FLIP between the head-on and the 60° frame: {mean:.4}");
}

/// Noise-free images only differ across platforms by rounding in the shader maths.
const FLIP_IDEAL: f32 = 0.01;
/// Noisy images use a fixed seed, so they are identical too; the margin covers rounding amplified by noise.
const FLIP_NOISY: f32 = 0.02;

fn render(
    scene: &Scene,
    model: &CameraModel,
    lighting: &Lighting,
    seed: u64,
    ideal: bool,
) -> Option<CameraImage> {
    let r = renderer()?;
    let frame = r
        .render(scene, model, lighting, &paper_camera_pose())
        .unwrap();
    Some(camera::expose(&frame, model, "camera", seed, ideal).unwrap())
}

#[test]
fn golden_board_head_on_ideal_720x576() {
    let model = camera(1, 16);
    if let Some(img) = render(
        &board_scene(0.0, 4.6),
        &model,
        &Lighting::default(),
        0,
        true,
    ) {
        assert_eq!((img.width, img.height), (720, 576));
        check_golden("board_head_on_ideal", &img, FLIP_IDEAL);
    }
}

#[test]
fn golden_board_head_on_noisy() {
    let model = camera(2, 16);
    if let Some(img) = render(
        &board_scene(0.0, 4.6),
        &model,
        &Lighting::default(),
        1234,
        false,
    ) {
        check_golden("board_head_on_noisy", &img, FLIP_NOISY);
    }
}

#[test]
fn golden_board_steeply_slanted_ideal() {
    let model = camera(2, 16);
    if let Some(img) = render(
        &board_scene(60.0, 3.5),
        &model,
        &Lighting::default(),
        0,
        true,
    ) {
        check_golden("board_slanted_60_ideal", &img, FLIP_IDEAL);
    }
}

#[test]
fn golden_board_steeply_slanted_noisy() {
    let model = camera(2, 16);
    if let Some(img) = render(
        &board_scene(60.0, 3.5),
        &model,
        &Lighting::default(),
        99,
        false,
    ) {
        check_golden("board_slanted_60_noisy", &img, FLIP_NOISY);
    }
}

#[test]
fn golden_dark_low_contrast_noisy() {
    let model = camera(2, 16);
    let dusk = Lighting {
        sun_azimuth_deg: 20.0,
        sun_elevation_deg: 4.0,
        sun_irradiance: 0.04,
        sky_irradiance: 0.03,
    };
    if let Some(img) = render(&board_scene(10.0, 6.0), &model, &dusk, 7, false) {
        let mean = img.pixels.iter().map(|&p| p as f64).sum::<f64>() / img.pixels.len() as f64;
        assert!(mean < 40.0, "dusk frame should be dark (mean {mean} DN)");
        check_golden("dark_low_contrast_noisy", &img, FLIP_NOISY);
    }
}

#[test]
fn golden_distorted_ideal() {
    let mut model = camera(2, 16);
    model.distortion = [-0.25, 0.08, 0.0005, -0.0005, 0.0];
    if let Some(img) = render(
        &board_scene(20.0, 3.0),
        &model,
        &Lighting::default(),
        0,
        true,
    ) {
        check_golden("board_distorted_ideal", &img, FLIP_IDEAL);
    }
}
