//! Integration tests of the camera on the Vulkan adapter (lavapipe): edge accuracy of the area-integrated
//! rasteriser, shadows and textures, occlusion-aware corner labels, file outputs, determinism, and the
//! no-adapter error. Without an adapter (or with `RIGCAL_SKIP_GPU_TESTS` set) they fail with the install hint,
//! unless `tests/allowed_skips.txt` lists them (`tests/common/mod.rs`); and the skip mechanism's own checks.

mod common;
use common::{assert_ran_one_test, renderer};
use glam::DVec3;
use rigcal::geometry::RigidTransform;
use rigcal::scenario::{CameraModel, Lighting};
use rigcal::scene::{Material, Primitive, Scene, SceneObject};
use rigcal::sensors::camera::{self, testscene, Renderer};

/// The paper camera's field of view on a `w × h` sensor.
fn small_camera(w: u32, h: u32, samples: u32) -> CameraModel {
    let paper = CameraModel::default();
    CameraModel {
        width_px: w,
        height_px: h,
        pixel_pitch_um: [
            paper.pixel_pitch_um[0] * paper.width_px as f64 / w as f64,
            paper.pixel_pitch_um[1] * paper.height_px as f64 / h as f64,
        ],
        principal_point_px: [(w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0],
        samples_per_pixel: samples,
        ..CameraModel::default()
    }
}

/// A matte vertical quad at `x = depth` (camera at the origin looking along +x) covering `y ∈ [y0, y1]`,
/// `z ∈ [z0, z1]`, target id 1.
fn wall(depth: f64, y0: f64, y1: f64, z0: f64, z1: f64) -> Scene {
    let mut prim = Primitive::default();
    for (y, z) in [(y0, z0), (y1, z0), (y1, z1), (y0, z1)] {
        prim.positions.push([depth as f32, y as f32, z as f32]);
        prim.normals.push([-1.0, 0.0, 0.0]);
        prim.uvs.push([0.0, 0.0]);
    }
    prim.indices = vec![0, 1, 2, 0, 2, 3];
    Scene {
        objects: vec![SceneObject {
            name: "wall".into(),
            target_id: 1,
            target_kind: None,
            vehicle_from_object: RigidTransform::IDENTITY,
            primitives: vec![prim],
        }],
        materials: vec![Material {
            name: "white".into(),
            base_color: [0.8, 0.8, 0.8, 1.0],
            metallic: 0.0,
            roughness: 1.0,
            base_color_texture: None,
            nir_reflectivity: 0.8,
            double_sided: true,
        }],
        textures: vec![],
    }
}

/// Sun straight behind the camera, no sky: the wall reads a constant, the sky zero.
fn sun_behind() -> Lighting {
    Lighting {
        sun_azimuth_deg: 180.0,
        sun_elevation_deg: 0.0,
        sun_irradiance: 1.0,
        sky_irradiance: 0.0,
    }
}

/// Worst error, px, of a straight edge of the wall at ten known sub-pixel positions, each measured from the
/// summed coverage across it. `vertical`: the wall's left edge at a column of a 48 × 16 image (the lattice's
/// sub-pixel columns); else its top edge at a row of a 16 × 48 image (its sub-pixel rows).
fn worst_edge_error(r: &Renderer, vertical: bool) -> f64 {
    let (w, h) = if vertical { (48, 16) } else { (16, 48) };
    let model = small_camera(w, h, 64);
    // Pixel index of (position across the edge, position along it).
    let at = |across: usize, along: usize| {
        if vertical {
            along * w as usize + across
        } else {
            across * w as usize + along
        }
    };
    let depth = 5.0;
    let mut worst: f64 = 0.0;
    for k in 0..10 {
        let edge = 20.0 + k as f64 * 0.1 + if vertical { 0.013 } else { 0.029 };
        // u = u0 − fx·y/x and v = v0 − fy·z/x: the wall's left (largest y) or top (largest z) edge sits at
        // `edge`; the wall extends past the image on the other side.
        let scene = if vertical {
            let y_edge = (model.principal_point_px[0] - edge) * depth / model.fx_px();
            wall(depth, -10.0, y_edge, -10.0, 10.0)
        } else {
            let z_edge = (model.principal_point_px[1] - edge) * depth / model.fy_px();
            wall(depth, -10.0, 10.0, -10.0, z_edge)
        };
        let frame = r
            .render(&scene, &model, &sun_behind(), &RigidTransform::IDENTITY)
            .unwrap();
        assert!(frame.irradiance[at(2, 8)] == 0.0, "sky should be black");
        for along in 2..14 {
            // Against the fully covered value of the same line (the view-dependent specular term varies
            // along the edge).
            let full = frame.irradiance[at(40, along)] as f64;
            assert!(full > 0.5, "wall not lit: {full}");
            // Coverage of pixels 0..47 (pixel i spans [i − 0.5, i + 0.5]): edge = 47.5 − Σ coverage.
            let covered: f64 = (0..48)
                .map(|across| frame.irradiance[at(across, along)] as f64 / full)
                .sum();
            worst = worst.max((47.5 - covered - edge).abs());
        }
    }
    worst
}

/// Edge position accuracy of the area integration: an edge at a known sub-pixel column, measured as the
/// summed coverage along the row, must be within 0.01 px for every offset.
#[test]
fn vertical_edges_land_within_a_hundredth_of_a_pixel() {
    let Some(r) = renderer() else { return };
    let worst = worst_edge_error(r, true);
    assert!(worst < 0.01, "edge error {worst} px");
    eprintln!("worst vertical-edge error: {worst:.5} px");
}

/// The same along the other image axis: the wall's top edge at a known sub-pixel row (the sub-pixel rows of
/// the sample pattern, not its columns).
#[test]
fn horizontal_edges_land_within_a_hundredth_of_a_pixel() {
    let Some(r) = renderer() else { return };
    let worst = worst_edge_error(r, false);
    assert!(worst < 0.01, "edge error {worst} px");
    eprintln!("worst horizontal-edge error: {worst:.5} px");
}

#[test]
fn depth_and_target_id_match_the_geometry() {
    let Some(r) = renderer() else { return };
    let model = small_camera(32, 24, 4);
    let scene = wall(7.5, -1.0, 1.0, -1.0, 1.0);
    let frame = r
        .render(&scene, &model, &sun_behind(), &RigidTransform::IDENTITY)
        .unwrap();
    let centre = 12 * 32 + 16;
    assert_eq!(frame.target_id[centre], 1);
    assert!(
        (frame.depth_m[centre] - 7.5).abs() < 1e-4,
        "{}",
        frame.depth_m[centre]
    );
    assert_eq!(frame.target_id[0], 0);
    assert!(frame.depth_m[0].is_infinite());
}

/// The edge mask (sub-pixel samples at edge pixels only) gives the image of sampling every pixel, to float
/// rounding — including a pole thinner than a pixel, which no pixel centre sees and only its feature edges
/// (drawn as lines) flag.
#[test]
fn edge_mask_matches_sampling_every_pixel_even_for_sub_pixel_features() {
    let Some(_) = renderer() else { return };
    let mut r = Renderer::new().unwrap();
    let model = small_camera(160, 120, 16);
    let mut scene = Scene::default();
    testscene::add_ground(&mut scene, 0.0, 40.0, 0.3, Some(4), 1.0);
    let board = testscene::paper_board();
    let eye = DVec3::new(0.0, 0.0, 1.5);
    let centre = DVec3::new(6.0, 0.4, 1.0);
    testscene::add_chessboard(
        &mut scene,
        &board,
        testscene::board_facing(eye, centre, 25f64.to_radians()),
        3,
    );
    testscene::add_box(
        &mut scene,
        DVec3::new(5.0, -1.0, 0.3),
        DVec3::new(0.2, 0.2, 0.3),
        0.7,
        4,
    );
    // fx ≈ 203 px here: 2 cm at 12 m is 0.34 px wide.
    let (pole_y, pole_x) = (-0.6, 12.0);
    testscene::add_box(
        &mut scene,
        DVec3::new(pole_x, pole_y, 1.5),
        DVec3::new(0.01, 0.01, 1.5),
        0.95,
        5,
    );
    let lighting = Lighting {
        sun_azimuth_deg: 150.0,
        sun_elevation_deg: 35.0,
        sun_irradiance: 1.0,
        sky_irradiance: 0.3,
    };
    let cam = RigidTransform::from_rpy(eye, 0.0, 0.1, 0.0);
    let masked = r.render(&scene, &model, &lighting, &cam).unwrap();
    r.set_edge_mask(false);
    let full = r.render(&scene, &model, &lighting, &cam).unwrap();
    let worst = masked
        .irradiance
        .iter()
        .zip(&full.irradiance)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "masked vs full: {worst}");
    // The pole shows: above the horizon, its column is brighter than the sky beside it.
    let uv = camera::project(&model, &cam, DVec3::new(pole_x, pole_y, 2.8)).unwrap();
    let (u, v) = (uv[0].round() as usize, uv[1].round() as usize);
    let at = |u: usize| masked.irradiance[v * 160 + u];
    let beside = at(u - 3).max(at(u + 3));
    let pole = at(u - 1).max(at(u)).max(at(u + 1));
    assert!(pole > beside + 0.02, "pole {pole} vs sky {beside}");
    assert!(
        masked.target_id[v * 160 + u - 1..=v * 160 + u + 1]
            .iter()
            .all(|&id| id != 5),
        "the pole should be thinner than a pixel and miss every centre"
    );
}

/// The box under the board shadows the ground on the side away from the sun, and the ground's texture
/// modulates the ground.
/// A grey ground and a 1 m box on it 4 m ahead (x ∈ [3.9, 4.1], y ∈ [−0.1, 0.1]), and a camera 1.5 m up
/// looking down at it.
fn box_on_the_ground() -> (Scene, RigidTransform) {
    let mut scene = Scene::default();
    testscene::add_ground(&mut scene, 0.0, 40.0, 0.5, None, 1.0);
    testscene::add_box(
        &mut scene,
        DVec3::new(4.0, 0.0, 0.5),
        DVec3::new(0.1, 0.1, 0.5),
        0.5,
        2,
    );
    let cam = RigidTransform::from_rpy(DVec3::new(0.0, 0.0, 1.5), 0.0, 0.35, 0.0);
    (scene, cam)
}

#[test]
fn sun_casts_shadows_and_textures_show() {
    let Some(r) = renderer() else { return };
    let model = small_camera(160, 120, 4);
    // The sun is low behind-left, so the box's shadow falls ahead-right of it.
    let (scene, cam) = box_on_the_ground();
    let lighting = Lighting {
        sun_azimuth_deg: 135.0,
        sun_elevation_deg: 30.0,
        sun_irradiance: 1.0,
        sky_irradiance: 0.2,
    };
    let frame = r.render(&scene, &model, &lighting, &cam).unwrap();
    // The ground point 1 m beyond the box, shifted right, along the shadow direction (away from the sun).
    let shadow_dir = -DVec3::new(135f64.to_radians().cos(), 135f64.to_radians().sin(), 0.0);
    let in_shadow = DVec3::new(4.0, 0.0, 0.0) + shadow_dir * 1.0;
    let lit = DVec3::new(4.0, 0.0, 0.0) - shadow_dir * 1.0;
    let px = |p: DVec3| {
        let uv = camera::project(&model, &cam, p).unwrap();
        assert!(camera::in_image(&model, uv), "{uv:?}");
        frame.irradiance[uv[1].round() as usize * 160 + uv[0].round() as usize]
    };
    let (dark, bright) = (px(in_shadow), px(lit));
    assert!(dark < 0.5 * bright, "shadow {dark} vs lit {bright}");
    // Textured ground: a checker of 255/170 cells modulates the irradiance.
    let mut textured = Scene::default();
    testscene::add_ground(&mut textured, 0.0, 40.0, 0.5, Some(4), 1.0);
    let f2 = r.render(&textured, &model, &lighting, &cam).unwrap();
    let row = &f2.irradiance[100 * 160..101 * 160];
    let (lo, hi) = row
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(hi > 1.5 * lo, "texture contrast {lo}..{hi}");
}

#[test]
fn a_shadow_edge_lies_where_the_geometry_puts_it_to_a_tenth_of_a_pixel() {
    let Some(r) = renderer() else { return };
    let model = CameraModel::default();
    let (w, h) = (model.width_px as usize, model.height_px as usize);
    // The sun from the left (+y) at 45°: the box's shadow is the band x ∈ [3.9, 4.1] on the ground from
    // y = −0.1 to −1.1, bounded by the lines x = 3.9 and x = 4.1. No sky, so what is not sun is the little
    // the box sends back.
    let (scene, cam) = box_on_the_ground();
    let lighting = Lighting {
        sun_azimuth_deg: 90.0,
        sun_elevation_deg: 45.0,
        sun_irradiance: 1.0,
        sky_irradiance: 0.0,
    };
    let frame = r.render(&scene, &model, &lighting, &cam).unwrap();
    let at = |u: usize, v: usize| frame.irradiance[v * w + u] as f64;
    let mut worst: f64 = 0.0;
    for y in [-0.35, -0.6, -0.85] {
        // The edge lines cross the column through their projection at this y; a column crosses the far
        // edge (x = 4.1, lit above it in the image) and then the near one (x = 3.9, lit below).
        let uv = |x: f64| camera::project(&model, &cam, DVec3::new(x, y, 0.0)).unwrap();
        let u = uv(4.0)[0].round() as usize;
        let row_at = |x: f64| {
            // The image line through two points of the ground line x, met with the column u.
            let (a, b) = (
                uv(x),
                camera::project(&model, &cam, DVec3::new(x, y + 0.05, 0.0)).unwrap(),
            );
            a[1] + (b[1] - a[1]) * (u as f64 - a[0]) / (b[0] - a[0])
        };
        let (far, near) = (row_at(4.1), row_at(3.9));
        assert!(near - far > 14.0 && u < w, "band of {} px", near - far);
        let middle = ((far + near) / 2.0).round() as usize;
        let dark = at(u, middle);
        // Lit fraction summed from 7 rows outside the edge to the middle of the band: the edge's row.
        let lit_above = ((far - 7.0).round() as usize..(far - 4.0).round() as usize)
            .map(|v| at(u, v))
            .sum::<f64>()
            / 3.0;
        let start = (far - 4.0).round() as usize;
        let sum: f64 = (start..middle)
            .map(|v| ((at(u, v) - dark) / (lit_above - dark)).clamp(-0.5, 1.5))
            .sum();
        let far_edge = start as f64 - 0.5 + sum;
        let lit_below = ((near + 5.0).round() as usize..(near + 8.0).round() as usize)
            .map(|v| at(u, v))
            .sum::<f64>()
            / 3.0;
        let end = (near + 4.0).round() as usize;
        let sum: f64 = (middle + 1..=end)
            .map(|v| ((at(u, v) - dark) / (lit_below - dark)).clamp(-0.5, 1.5))
            .sum();
        let near_edge = end as f64 + 0.5 - sum;
        assert!(
            end < h && lit_above > 5.0 * dark,
            "lit {lit_above} vs shadow {dark}"
        );
        worst = worst
            .max((far_edge - far).abs())
            .max((near_edge - near).abs());
        eprintln!(
            "y {y}: far edge {far_edge:.3} vs {far:.3} px, near edge {near_edge:.3} vs {near:.3} px"
        );
    }
    assert!(worst <= 0.1, "worst shadow-edge error {worst:.3} px");
}

#[test]
fn corner_labels_flag_occluded_and_out_of_image_corners() {
    let Some(r) = renderer() else { return };
    let model = small_camera(360, 288, 1);
    let board = testscene::paper_board();
    let cam = RigidTransform::from_rpy(DVec3::new(0.0, 0.0, 1.0), 0.0, 0.0, 0.0);
    let vehicle_from_board =
        testscene::board_facing(cam.translation, DVec3::new(4.0, 0.0, 1.0), 0.0);
    let mut scene = Scene::default();
    testscene::add_chessboard(&mut scene, &board, vehicle_from_board, 5);
    // A post 1 m in front of the board hides its left-most corner column (board +x is to the viewer's right).
    testscene::add_box(
        &mut scene,
        DVec3::new(3.0, 0.225, 1.0),
        DVec3::new(0.02, 0.03, 0.6),
        0.3,
        6,
    );
    let frame = r.render(&scene, &model, &sun_behind(), &cam).unwrap();
    let corners = testscene::inner_corners_in_vehicle(&board, &vehicle_from_board);
    let label = camera::chessboard_labels(
        &model,
        &cam,
        &frame,
        5,
        board.inner_corners,
        &corners,
        vehicle_from_board.translation,
    )
    .unwrap();
    assert_eq!(label.grid, [7, 5]);
    assert_eq!(label.corners_px.len(), 35);
    for (i, vis) in label.visible.iter().enumerate() {
        let col = i % 7;
        assert_eq!(*vis, col != 0, "corner {i} (column {col})");
    }
    assert!(label.centre_visible);
    // JSON round trip of the label.
    let json = serde_json::to_string(&label).unwrap();
    let back: camera::ChessboardLabel = serde_json::from_str(&json).unwrap();
    assert_eq!(back, label);
    // Turn the camera so the board leaves the image: nothing visible, pixels still reported.
    let away = RigidTransform::from_rpy(cam.translation, 0.0, 0.0, 0.6);
    let label = camera::chessboard_labels(
        &model,
        &away,
        &frame,
        5,
        board.inner_corners,
        &corners,
        vehicle_from_board.translation,
    )
    .unwrap();
    assert!(label.visible.iter().all(|v| !v));
    assert!(label.corners_px.iter().all(|c| c.is_some()));
    // Wrong corner count is an error.
    assert!(
        camera::chessboard_labels(&model, &cam, &frame, 5, [7, 4], &corners, DVec3::ZERO).is_err()
    );
}

/// Same seed ⇒ byte-identical PNG and EXR, whatever the rayon thread count; another seed differs.
#[test]
fn same_seed_gives_byte_identical_files_across_runs_and_thread_counts() {
    let Some(r) = renderer() else { return };
    let model = small_camera(180, 144, 16);
    let board = testscene::paper_board();
    let cam = RigidTransform::from_rpy(DVec3::new(1.9, 0.0, 1.55), 0.0, 0.02, 0.0);
    let mut scene = Scene::default();
    testscene::add_ground(&mut scene, 0.0, 120.0, 0.16, Some(8), 2.0);
    testscene::add_chessboard(
        &mut scene,
        &board,
        testscene::board_facing(cam.translation, DVec3::new(6.0, 0.2, 1.0), 0.3),
        3,
    );
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: usize, seed: u64, tag: &str| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let frame = r
                .render(&scene, &model, &Lighting::default(), &cam)
                .unwrap();
            let img = camera::expose(&frame, &model, "camera", seed, false).unwrap();
            let png = dir.path().join(format!("{tag}.png"));
            let exr = dir.path().join(format!("{tag}.exr"));
            camera::write_png(&png, &img).unwrap();
            camera::write_exr(&exr, &frame).unwrap();
            (
                std::fs::read(png).unwrap(),
                std::fs::read(exr).unwrap(),
                frame,
            )
        })
    };
    let (png1, exr1, frame) = run(1, 42, "a");
    let (png2, exr2, _) = run(4, 42, "b");
    assert!(png1 == png2, "PNG differs across runs/thread counts");
    assert!(exr1 == exr2, "EXR differs across runs/thread counts");
    let (png3, _, _) = run(2, 43, "c");
    assert!(
        png1 != png3,
        "another seed must give another noise realisation"
    );
    // The EXR reads back to the frame.
    let back = camera::read_exr(&dir.path().join("a.exr")).unwrap();
    assert_eq!(back, frame);
}

/// With `VK_ICD_FILENAMES` pointing nowhere the Vulkan loader finds no driver: `Renderer::new` must return
/// an error naming the lavapipe package, not panic. Runs itself as a child process with that environment.
#[test]
fn missing_adapter_is_an_error_with_the_install_hint() {
    if std::env::var_os("RIGCAL_NO_ADAPTER_CHILD").is_some() {
        let err = Renderer::new()
            .err()
            .expect("no adapter expected")
            .to_string();
        assert!(
            err.contains("apt-get install -y mesa-vulkan-drivers libvulkan1"),
            "{err}"
        );
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new(exe)
        .args([
            "--exact",
            "missing_adapter_is_an_error_with_the_install_hint",
            "--nocapture",
        ])
        .env("RIGCAL_NO_ADAPTER_CHILD", "1")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    // A filter that matches nothing (a renamed test) runs 0 tests and exits 0: that must not pass.
    assert_ran_one_test(&out, true);
}

/// With `RIGCAL_SKIP_GPU_TESTS` set a GPU test does not report `ok` silently: unless `tests/allowed_skips.txt`
/// lists it, it fails with the reason and the fix; if it is listed, it prints a `SKIPPED` line. Runs a GPU
/// test of this binary as a child process with that environment.
#[test]
fn a_gpu_test_that_cannot_run_fails_unless_listed() {
    let test = "vertical_edges_land_within_a_hundredth_of_a_pixel";
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", test, "--test-threads", "1"])
        .env("RIGCAL_SKIP_GPU_TESTS", "1")
        .output()
        .unwrap();
    // libtest prints a failed test's panic in its stdout summary; a SKIPPED line goes to stderr.
    let output = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let list = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(common::ALLOWED_SKIPS),
    )
    .unwrap_or_else(|e| panic!("{} must exist: {e}", common::ALLOWED_SKIPS));
    let name = format!("camera::{test}");
    if common::is_listed(&list, &name) {
        assert_ran_one_test(&out, true);
        assert!(
            output.contains(&format!("SKIPPED {name} [gpu]: RIGCAL_SKIP_GPU_TESTS")),
            "{output}"
        );
    } else {
        assert_ran_one_test(&out, false);
        for needle in [
            &format!("{name} cannot run"),
            "RIGCAL_SKIP_GPU_TESTS is set",
            "apt-get install -y mesa-vulkan-drivers libvulkan1",
            "tests/allowed_skips.txt",
        ] {
            assert!(output.contains(needle), "expected {needle:?} in:\n{output}");
        }
    }
}

#[test]
fn allowed_skips_are_matched_by_exact_name_or_binary_wildcard() {
    let list = "# comment\n\ncamera::a_test   # why\ngolden::*\nmemory*\n";
    assert!(common::is_listed(list, "camera::a_test"));
    assert!(!common::is_listed(list, "camera::a_test_2"));
    assert!(!common::is_listed(list, "camera::a"));
    assert!(common::is_listed(list, "golden::anything"));
    // A wildcard covers a whole binary, never a prefix of test names.
    assert!(!common::is_listed(list, "memory::x"));
    assert!(!common::is_listed("# camera::a_test\n", "camera::a_test"));
}

#[test]
fn libtest_counts_are_parsed() {
    let ok = "\nrunning 1 test\ntest x ... ok\n\ntest result: ok. 1 passed; 0 failed; 0 ignored; 0 measured; 12 filtered out; finished in 0.01s\n";
    assert_eq!(common::libtest_counts(ok), (Some(1), Some(1), Some(0)));
    let none = "\nrunning 0 tests\n\ntest result: ok. 0 passed; 0 failed; 0 ignored; 0 measured; 13 filtered out; finished in 0.00s\n";
    assert_eq!(common::libtest_counts(none), (Some(0), Some(0), Some(0)));
    let failed =
        "running 1 test\ntest x ... FAILED\ntest result: FAILED. 0 passed; 1 failed; 0 ignored\n";
    assert_eq!(common::libtest_counts(failed), (Some(1), Some(0), Some(1)));
    assert_eq!(common::libtest_counts(""), (None, None, None));
}
