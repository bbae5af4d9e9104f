//! Lidar tracing benchmark (`cargo bench --bench lidar`; see bench/LIDAR.md).
//!
//! Builds frame 0 of the `paper` preset (by hand until `scene::build` lands: ground, the two triangle targets,
//! a V target, the wall, two poles and the box-car), traces every sub-ray of both lidars' default models
//! many times, single-threaded and on all threads, and prints rays/s for the raw traces and for full scans.
//! Writes under bench/out/: `scene.glb` (the triangles in the vehicle frame, z up, one node, no transform;
//! glTF triangle i = `Scene::world_triangles()[i]`), `rays.f32` (per ray 9 little-endian f32: origin xyz,
//! direction xyz, t_min, t_max, our hit t or +inf), `hits.u32` (our triangle index or u32::MAX) and
//! `lidar_bench.json` (our numbers, read by bench/embree_lidar.py).

use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

use glam::{DVec3, Vec3};
use rayon::prelude::*;
use serde_json::json;

use rigcal::geometry::RigidTransform;
use rigcal::scenario::{LidarModel, LoadedScenario, TargetKind};
use rigcal::scene::{Material, Primitive, Scene, SceneObject};
use rigcal::sensors::lidar::{rays_per_scan, scan, scan_rays, RayHit, SceneTracer};

/// Minimum wall time per measurement.
const MIN_MEASURE: Duration = Duration::from_millis(1500);
/// Rays per rayon task in the all-threads raw trace.
const RAYS_PER_TASK: usize = 512;

fn material(name: &str, nir: f64, double_sided: bool) -> Material {
    Material {
        name: name.into(),
        base_color: [0.5, 0.5, 0.5, 1.0],
        metallic: 0.0,
        roughness: 1.0,
        base_color_texture: None,
        nir_reflectivity: nir as f32,
        double_sided,
    }
}

fn object(
    name: &str,
    target_id: u32,
    kind: Option<TargetKind>,
    pose: RigidTransform,
    mesh: Primitive,
) -> SceneObject {
    SceneObject {
        name: name.into(),
        target_id,
        target_kind: kind,
        vehicle_from_object: pose,
        primitives: vec![mesh],
    }
}

fn mesh(positions: Vec<[f32; 3]>, indices: Vec<u32>, material: usize) -> Primitive {
    Primitive {
        positions,
        indices,
        material,
        ..Primitive::default()
    }
}

/// Axis-aligned box `[0, sx] × [−sy/2, sy/2] × [0, sz]`, outward faces counter-clockwise.
fn box_mesh(sx: f32, sy: f32, sz: f32, material: usize) -> Primitive {
    let h = sy / 2.0;
    let p = |x: f32, y: f32, z: f32| [x, y, z];
    let v = vec![
        p(0.0, -h, 0.0),
        p(sx, -h, 0.0),
        p(sx, h, 0.0),
        p(0.0, h, 0.0),
        p(0.0, -h, sz),
        p(sx, -h, sz),
        p(sx, h, sz),
        p(0.0, h, sz),
    ];
    let quads = [
        [0, 3, 2, 1],
        [4, 5, 6, 7],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [1, 2, 6, 5],
        [3, 0, 4, 7],
    ];
    let indices = quads
        .iter()
        .flat_map(|q| [q[0], q[1], q[2], q[0], q[2], q[3]])
        .collect();
    mesh(v, indices, material)
}

/// Vertical cylinder of radius `r`, height `h`, `n` segments, with caps.
fn cylinder_mesh(r: f32, h: f32, n: u32, material: usize) -> Primitive {
    let mut v = Vec::new();
    for i in 0..n {
        let a = i as f32 / n as f32 * std::f32::consts::TAU;
        v.push([r * a.cos(), r * a.sin(), 0.0]);
        v.push([r * a.cos(), r * a.sin(), h]);
    }
    let (bottom, top) = (2 * n, 2 * n + 1);
    v.push([0.0, 0.0, 0.0]);
    v.push([0.0, 0.0, h]);
    let mut idx = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        let (b0, t0, b1, t1) = (2 * i, 2 * i + 1, 2 * j, 2 * j + 1);
        idx.extend([b0, b1, t1, b0, t1, t0, bottom, b1, b0, top, t0, t1]);
    }
    mesh(v, idx, material)
}

/// Frame 0 of the `paper` preset plus one V target, by hand.
fn paper_like_scene(loaded: &LoadedScenario) -> Scene {
    let sc = &loaded.scenario;
    let dims = &sc.targets;
    let mut scene = Scene {
        materials: vec![
            material("ground", sc.ground.nir_reflectivity, false),
            material("target", dims.triangle.nir_reflectivity, true),
            material("v", dims.v_corner.nir_reflectivity, true),
            material("clutter", 0.4, false),
        ],
        ..Scene::default()
    };
    let e = (sc.ground.extent_m / 2.0) as f32;
    let z = sc.ground.height_m as f32;
    scene.objects.push(object(
        "ground",
        0,
        None,
        RigidTransform::IDENTITY,
        mesh(
            vec![[-e, -e, z], [e, -e, z], [e, e, z], [-e, e, z]],
            vec![0, 1, 2, 0, 2, 3],
            0,
        ),
    ));
    let placed = |x: f64, y: f64, yaw_deg: f64| {
        RigidTransform::from_rpy(
            DVec3::new(x, y, sc.ground.height_m),
            0.0,
            0.0,
            yaw_deg.to_radians(),
        )
    };
    // Target 1: vertical triangle in the local x–z plane, base along local x.
    let (w, hc) = (
        dims.triangle.base_m as f32 / 2.0,
        dims.triangle.height_m as f32,
    );
    for t in sc.frames[0]
        .targets
        .iter()
        .filter(|t| t.kind == TargetKind::Triangle)
    {
        scene.objects.push(object(
            "triangle",
            t.id,
            Some(TargetKind::Triangle),
            placed(t.position_m[0], t.position_m[1], t.yaw_deg),
            mesh(
                vec![[-w, 0.0, 0.0], [w, 0.0, 0.0], [0.0, 0.0, hc]],
                vec![0, 1, 2],
                1,
            ),
        ));
    }
    // Target 2: two vertical faces meeting at the apex (local origin), opening towards −x.
    let v = &dims.v_corner;
    let half = (v.opening_deg / 2.0).to_radians();
    let (fx, fy) = (
        (-half.cos() * v.face_width_m) as f32,
        (half.sin() * v.face_width_m) as f32,
    );
    let vh = v.height_m as f32;
    scene.objects.push(object(
        "v_corner",
        3,
        Some(TargetKind::VCorner),
        placed(13.55, -0.8, 183.0),
        mesh(
            vec![
                [0.0, 0.0, 0.0],
                [0.0, 0.0, vh],
                [fx, fy, 0.0],
                [fx, fy, vh],
                [fx, -fy, 0.0],
                [fx, -fy, vh],
            ],
            vec![0, 2, 3, 0, 3, 1, 0, 1, 5, 0, 5, 4],
            2,
        ),
    ));
    for c in &sc.clutter {
        let m = match c.model.as_str() {
            "builtin:wall" => box_mesh(0.3, 30.0, 8.0, 3),
            "builtin:pole" => cylinder_mesh(0.08, 4.0, 24, 3),
            "builtin:boxcar" => box_mesh(4.4, 1.8, 1.5, 3),
            _ => continue,
        };
        scene
            .objects
            .push(object(&c.model, 0, None, c.vehicle_from_model(), m));
    }
    scene
}

/// Minimal GLB: one mesh, one primitive (POSITION + u32 indices), the triangles in the vehicle frame.
fn write_glb(path: &Path, tracer_triangles: &[[Vec3; 3]]) -> std::io::Result<()> {
    let positions: Vec<f32> = tracer_triangles
        .iter()
        .flat_map(|t| t.iter().flat_map(|v| v.to_array()))
        .collect();
    let n_vertices = positions.len() / 3;
    let indices: Vec<u32> = (0..n_vertices as u32).collect();
    let mut bin: Vec<u8> = positions.iter().flat_map(|f| f.to_le_bytes()).collect();
    let pos_len = bin.len();
    bin.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    let idx_len = bin.len() - pos_len;
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for v in tracer_triangles.iter().flatten() {
        lo = lo.min(*v);
        hi = hi.max(*v);
    }
    let doc = json!({
        "asset": {"version": "2.0", "generator": "rigcal benches/lidar.rs"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "frame (vehicle frame, z up)"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": n_vertices, "type": "VEC3",
             "min": lo.to_array(), "max": hi.to_array()},
            {"bufferView": 1, "componentType": 5125, "count": indices.len(), "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": pos_len, "target": 34962},
            {"buffer": 0, "byteOffset": pos_len, "byteLength": idx_len, "target": 34963},
        ],
        "buffers": [{"byteLength": bin.len()}],
    });
    let mut json_bytes = serde_json::to_vec(&doc).map_err(std::io::Error::other)?;
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend((total as u32).to_le_bytes());
    out.extend((json_bytes.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(&json_bytes);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(&bin);
    fs::write(path, out)
}

/// Runs `f` (which does `work` units) until `MIN_MEASURE` has passed; returns units per second.
fn measure(work: usize, mut f: impl FnMut() -> usize) -> (f64, usize) {
    let mut checksum = f(); // warm-up
    let start = Instant::now();
    let mut reps = 0usize;
    while start.elapsed() < MIN_MEASURE {
        checksum = checksum.wrapping_add(f());
        reps += 1;
    }
    (
        (work * reps) as f64 / start.elapsed().as_secs_f64(),
        checksum,
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let loaded = LoadedScenario::load("paper")?;
    let scene = paper_like_scene(&loaded);
    let world = scene.world_triangles();

    let t0 = Instant::now();
    let tracer = SceneTracer::new(&scene);
    let build_ms = t0.elapsed().as_secs_f64() * 1e3;

    let lidars: Vec<(String, LidarModel, RigidTransform)> = loaded
        .scenario
        .lidars()
        .map(|(spec, model)| (spec.name.clone(), model.clone(), spec.vehicle_from_sensor()))
        .collect();
    let mut rays = Vec::new();
    // Beams as bundles: (origin, first ray, ray count, t_min, t_max).
    let mut beams: Vec<(Vec3, usize, usize, f32, f32)> = Vec::new();
    for (_, model, pose) in &lidars {
        let (min_r, max_r) = (model.min_range_m as f32, model.max_range_m as f32);
        let per_beam = (model.sub_rays_horizontal * model.sub_rays_vertical) as usize;
        let first = rays.len();
        let count = rays_per_scan(model);
        beams.extend((0..count / per_beam).map(|b| {
            (
                pose.translation.as_vec3(),
                first + b * per_beam,
                per_beam,
                min_r,
                max_r,
            )
        }));
        rays.extend(
            scan_rays(model, pose)?
                .into_iter()
                .map(|r| (r.origin_in_vehicle, r.direction_in_vehicle, min_r, max_r)),
        );
    }
    let n = rays.len();
    let threads = rayon::current_num_threads();
    println!(
        "lidar bench: {} triangles, BVH built in {build_ms:.2} ms, {} lidars, {n} sub-rays per frame, {threads} threads",
        world.len(),
        lidars.len()
    );

    let trace_all_serial = || {
        rays.iter()
            .filter(|(o, d, t0, t1)| tracer.trace_range(*o, *d, *t0, *t1).is_some())
            .count()
    };
    let trace_all_parallel = || {
        rays.par_chunks(RAYS_PER_TASK)
            .map(|c| {
                c.iter()
                    .filter(|(o, d, t0, t1)| tracer.trace_range(*o, *d, *t0, *t1).is_some())
                    .count()
            })
            .sum::<usize>()
    };
    let dirs: Vec<Vec3> = rays.iter().map(|r| r.1).collect();
    let trace_beam = |&(o, first, count, t0, t1): &(Vec3, usize, usize, f32, f32)| {
        let mut hits = [None::<RayHit>; 64];
        let hits = &mut hits[..count.min(64)];
        tracer.trace_bundle(o, &dirs[first..first + hits.len()], t0, t1, hits);
        hits.iter().filter(|h| h.is_some()).count()
    };
    let bundles_serial = || beams.iter().map(trace_beam).sum::<usize>();
    let bundles_parallel = || {
        beams
            .par_iter()
            .with_min_len(8)
            .map(trace_beam)
            .sum::<usize>()
    };
    let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let (raw_1t, hits) = measure(n, trace_all_serial);
    let (raw_nt, _) = measure(n, trace_all_parallel);
    let (bundle_1t, bundle_hits) = measure(n, bundles_serial);
    let (bundle_nt, _) = measure(n, bundles_parallel);
    assert_eq!(
        bundles_serial(),
        trace_all_serial(),
        "bundles and single rays hit the same rays"
    );
    let scan_both = || -> usize {
        lidars
            .iter()
            .enumerate()
            .map(|(i, (_, model, pose))| {
                scan(&tracer, model, pose, i as u64)
                    .map(|r| r.len())
                    .unwrap_or(0)
            })
            .sum()
    };
    let (scan_1t, points) = one_thread.install(|| measure(n, scan_both));
    let (scan_nt, _) = measure(n, scan_both);
    let hit_fraction = trace_all_serial() as f64 / n as f64;
    let _ = (hits, points, bundle_hits);

    println!(
        "raw closest-hit trace, 1 thread      : {:>8.3} Mrays/s",
        raw_1t / 1e6
    );
    println!(
        "raw closest-hit trace, {threads:>2} threads    : {:>8.3} Mrays/s",
        raw_nt / 1e6
    );
    println!(
        "full scan (both lidars), 1 thread    : {:>8.3} Mrays/s = {:.1} frames/s",
        scan_1t / 1e6,
        scan_1t / n as f64
    );
    println!(
        "full scan (both lidars), {threads:>2} threads  : {:>8.3} Mrays/s = {:.1} frames/s",
        scan_nt / 1e6,
        scan_nt / n as f64
    );
    println!("hit fraction {hit_fraction:.3}");

    // Export for bench/embree_lidar.py.
    let out_dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bench")
        .join("out");
    fs::create_dir_all(&out_dir)?;
    let tris: Vec<[Vec3; 3]> = world.iter().map(|t| t.vertices).collect();
    write_glb(&out_dir.join("scene.glb"), &tris)?;
    let mut ray_bytes = Vec::with_capacity(n * 36);
    let mut hit_bytes = Vec::with_capacity(n * 4);
    for &(o, d, t0, t1) in &rays {
        let hit = tracer.trace_range(o, d, t0, t1);
        let t = hit.map_or(f32::INFINITY, |h| h.t);
        for f in [o.x, o.y, o.z, d.x, d.y, d.z, t0, t1, t] {
            ray_bytes.extend(f.to_le_bytes());
        }
        hit_bytes.extend(hit.map_or(u32::MAX, |h| h.triangle).to_le_bytes());
    }
    fs::write(out_dir.join("rays.f32"), ray_bytes)?;
    fs::write(out_dir.join("hits.u32"), hit_bytes)?;
    let report = json!({
        "triangles": world.len(),
        "rays": n,
        "threads": threads,
        "bvh_build_ms": build_ms,
        "raw_trace_rays_per_s_1_thread": raw_1t,
        "raw_trace_rays_per_s_all_threads": raw_nt,
        "bundle_trace_rays_per_s_1_thread": bundle_1t,
        "bundle_trace_rays_per_s_all_threads": bundle_nt,
        "scan_rays_per_s_1_thread": scan_1t,
        "scan_rays_per_s_all_threads": scan_nt,
        "hit_fraction": hit_fraction,
    });
    fs::write(
        out_dir.join("lidar_bench.json"),
        serde_json::to_vec_pretty(&report)?,
    )?;
    println!(
        "wrote {}/{{scene.glb, rays.f32, hits.u32, lidar_bench.json}}",
        out_dir.display()
    );
    Ok(())
}
