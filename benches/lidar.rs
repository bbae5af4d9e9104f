//! Lidar tracing benchmark (`cargo bench --bench lidar`; see bench/LIDAR.md).
//!
//! Builds frame 0 of the `paper` preset (or `cargo bench --bench lidar -- SCENARIO FRAME`) (`scene::build`: ground, the two triangle targets, the wall, poles
//! and the box-car), traces every sub-ray of both lidars' models many times, single rays and per-beam
//! bundles, single-threaded and on all threads, and prints rays/s for the raw traces and for full scans.
//! Writes under bench/out/: `scene.glb` (`scene::gltf_io::write_glb`; its triangles in node order are
//! `Scene::world_triangles()`), `rays.f32` (per ray 9 little-endian f32: origin xyz,
//! direction xyz, t_min, t_max, our hit t or +inf), `hits.u32` (our triangle index or u32::MAX) and
//! `lidar_bench.json` (our numbers, read by bench/embree_lidar.py).

use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

use glam::Vec3;
use rayon::prelude::*;
use serde_json::json;

use rigcal::geometry::RigidTransform;
use rigcal::scenario::{LidarModel, LoadedScenario};
use rigcal::scene::build::SceneBuilder;
use rigcal::scene::gltf_io;
use rigcal::sensors::lidar::{rays_per_scan, scan, scan_rays, RayHit, SceneTracer};

/// Minimum wall time per measurement.
const MIN_MEASURE: Duration = Duration::from_millis(1500);
/// Rays per rayon task in the all-threads raw trace.
const RAYS_PER_TASK: usize = 512;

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
    // `cargo bench --bench lidar -- [SCENARIO [FRAME]]` (cargo adds `--bench`; flags are ignored).
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let scenario = args.first().map_or("paper", String::as_str);
    let frame: usize = args.get(1).map_or(Ok(0), |f| f.parse())?;
    let loaded = LoadedScenario::load(scenario)?;
    let scene = SceneBuilder::new(&loaded)?.frame(frame)?;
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
    for (i, (_, model, pose)) in lidars.iter().enumerate() {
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
            scan_rays(model, pose, i as u64)?
                .into_iter()
                .map(|r| (r.origin_in_vehicle, r.direction_in_vehicle, min_r, max_r)),
        );
    }
    let n = rays.len();
    let threads = rayon::current_num_threads();
    println!(
        "lidar bench: {scenario} frame {frame}, {} triangles, BVH built in {build_ms:.2} ms, {} lidars, {n} sub-rays per frame, {threads} threads",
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
        "per-beam bundle trace, 1 thread      : {:>8.3} Mrays/s",
        bundle_1t / 1e6
    );
    println!(
        "per-beam bundle trace, {threads:>2} threads    : {:>8.3} Mrays/s",
        bundle_nt / 1e6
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
    fs::write(out_dir.join("scene.glb"), gltf_io::write_glb(&scene)?)?;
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
