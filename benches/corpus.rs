//! Whole-corpus benchmarks: end-to-end throughput of generate → solve on the `paper` rig, and the memory of
//! a long `generate` (it must stay flat as the corpus grows).
//!
//! ```text
//! cargo bench --bench corpus                    # both parts
//! cargo bench --bench corpus -- e2e             # generate → solve of `paper`, as `rigcal demo` runs it
//! cargo bench --bench corpus -- memory [FRAMES] [SPP] [lidar]
//!     # FRAMES (default 1000) frames: the `paper` placements repeated, the camera at SPP samples per pixel
//!     # (default 1; the preset's 64 take ~1 s a frame here), `lidar` = lidars only
//! cargo bench --bench corpus -- site N [FRAMES] [nocamera]
//!     # the `paper-site` preset with the site at N triangles (`builtin:site:N`, 10⁵ … 10⁷), FRAMES frames
//!     # (default 3) spread over its capture plan, beside the same frames of `paper` (the small-scene peer);
//!     # also writes bench/out/site/ for `bench/embree_lidar.py --scene site:N`
//! ```
//!
//! site prints, once per run, the scene load and the static BVH build (obvhs, built once: two-level
//! tracing), and per frame the targets' BVH build, one scan of each lidar (ms and rays/s), the camera
//! render at the preset's samples per pixel, the process's peak RSS (VmHWM) and the bytes the frame's
//! directory holds once `generate` has written it; then the ratios site / paper.
//!
//! e2e prints frames/s, lidar points/s and images/s of `generate`, the solve time, and each rate as a ratio to
//! the real rig's (an IBEO LUX scans at 12.5 Hz, a PAL camera delivers 25 frames/s). memory samples the
//! process's VmRSS and VmHWM (`/proc/self/status`) every 10 % of the frames and prints RSS(last)/RSS(first).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rigcal::generate::{generate, GenerateOptions, GenerateSummary};
use rigcal::scenario::LoadedScenario;
use rigcal::solve::{self, Method};

/// The IBEO LUX's lowest scan frequency, Hz (it offers 12.5, 25 and 50).
const LIDAR_SCAN_HZ: f64 = 12.5;
/// A PAL camera's frame rate, Hz.
const PAL_FRAME_HZ: f64 = 25.0;
/// How often the memory sampler looks at the output, seconds.
const SAMPLE_PERIOD_S: f64 = 0.005;
/// The memory part's checkpoints: every this fraction of the frames.
const CHECKPOINTS: usize = 10;

type BenchResult<T> = Result<T, Box<dyn std::error::Error>>;

fn main() -> BenchResult<()> {
    // As the binary does: Mesa's Vulkan loader complains on every start without it.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let part = args.first().map(String::as_str).unwrap_or("all");
    let tmp = tempfile::tempdir()?;
    if matches!(part, "all" | "e2e") {
        end_to_end(tmp.path())?;
    }
    if part == "site" {
        let n = args
            .get(1)
            .and_then(|s| s.parse().ok())
            .ok_or("site: give the triangle count N (100000 … 10000000)")?;
        let frames = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3);
        let camera = !args.iter().any(|a| a == "nocamera");
        site::run(tmp.path(), n, frames, camera)?;
    }
    if matches!(part, "all" | "memory") {
        let frames = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1000);
        let spp = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
        let lidar_only = args.get(3).is_some_and(|s| s == "lidar");
        memory(tmp.path(), frames, spp, lidar_only)?;
    }
    Ok(())
}

fn options(sensors: Option<Vec<String>>) -> GenerateOptions {
    GenerateOptions {
        seed: 0,
        sensors,
        ..GenerateOptions::default()
    }
}

fn points(summary: &GenerateSummary) -> usize {
    summary.lidar_returns.values().sum()
}

fn end_to_end(tmp: &Path) -> BenchResult<()> {
    let loaded = LoadedScenario::load("paper")?;
    let s = &loaded.scenario;
    let lidars: Vec<String> = s.lidars().map(|(x, _)| x.name.clone()).collect();
    let cameras = s.cameras().count();
    let spp = s.cameras().next().map_or(0, |(_, m)| m.samples_per_pixel);
    println!(
        "end to end: `paper` ({} frames, {} lidars, {} camera at {spp} samples/pixel, default noise, seed 0)",
        s.frames.len(),
        lidars.len(),
        cameras
    );

    // Lidars alone first (no GPU device), then the whole rig, then the solve of the whole rig's dataset.
    let dir = tmp.join("e2e-lidar");
    let t = Instant::now();
    let lidar = generate(&loaded, &dir, &options(Some(lidars.clone())))?;
    let lidar_s = t.elapsed().as_secs_f64();
    std::fs::remove_dir_all(&dir)?;
    let dir = tmp.join("e2e");
    let t = Instant::now();
    let full = generate(&loaded, &dir, &options(None))?;
    let gen_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let cal = solve::solve_dataset(&dir, Method::Joint)?;
    let solve_s = t.elapsed().as_secs_f64();
    let frames = full.frames as f64;
    let images = frames * cameras as f64;
    // Every lidar records its `scans_per_frame` scans per frame; a frame of the rig takes the longest of them.
    let scans_per_frame: Vec<f64> = s
        .lidars()
        .map(|(_, m)| f64::from(m.scans_per_frame))
        .collect();
    let scans = frames * scans_per_frame.iter().sum::<f64>();
    let frame_s = scans_per_frame.iter().copied().fold(1.0, f64::max) / LIDAR_SCAN_HZ;
    println!(
        "  generate, lidars only : {:7.3} s  {:8.1} frames/s  {:8.1} scans/s  {:10.0} lidar points/s  = {:6.2}× the rig's {LIDAR_SCAN_HZ} Hz scan rate",
        lidar_s,
        frames / lidar_s,
        scans / lidar_s,
        points(&lidar) as f64 / lidar_s,
        scans / lidar_s / (lidars.len() as f64 * LIDAR_SCAN_HZ)
    );
    println!(
        "  generate, whole rig   : {:7.3} s  {:8.2} frames/s  {:10.0} lidar points/s  {:6.2} images/s = {:.4}× real time (PAL {PAL_FRAME_HZ} Hz)",
        gen_s,
        frames / gen_s,
        points(&full) as f64 / gen_s,
        images / gen_s,
        images / gen_s / PAL_FRAME_HZ
    );
    println!(
        "  solve (read, detect, joint): {:.3} s ({} sensors, {} warnings)",
        solve_s,
        cal.sensors.len(),
        cal.warnings.len()
    );
    let total = gen_s + solve_s;
    println!(
        "  generate → solve      : {:7.3} s  {:8.2} samples (frames)/s, {:.0} lidar points/s + {:.2} images/s",
        total,
        frames / total,
        points(&full) as f64 / total,
        images / total
    );
    println!(
        "ratio end-to-end / real time = {:.4} (frames/s over the rig's, a frame being {frame_s:.2} s of scans at {LIDAR_SCAN_HZ} Hz); solve share = {:.3}",
        frames / total * frame_s,
        solve_s / total
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// `(VmRSS, VmHWM)` of this process, KiB.
fn rss_kib() -> (u64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// Complete frame directories under `dir/frames`.
fn frames_written(dir: &Path) -> usize {
    std::fs::read_dir(dir.join("frames"))
        .map(|rd| {
            rd.filter_map(Result::ok)
                .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
                .count()
        })
        .unwrap_or(0)
}

fn memory(tmp: &Path, frames: usize, spp: u32, lidar_only: bool) -> BenchResult<()> {
    if frames < CHECKPOINTS {
        return Err(format!("memory: at least {CHECKPOINTS} frames").into());
    }
    let mut loaded = LoadedScenario::load("paper")?;
    let placements = loaded.scenario.frames.clone();
    // One frame more than measured, so that the last checkpoint is sampled while `generate` still runs.
    loaded.scenario.frames = placements
        .iter()
        .cycle()
        .take(frames + 1)
        .cloned()
        .collect();
    for s in &mut loaded.scenario.sensors {
        if let Some(c) = s.camera.as_mut() {
            c.samples_per_pixel = spp;
        }
    }
    let sensors = lidar_only.then(|| {
        loaded
            .scenario
            .lidars()
            .map(|(s, _)| s.name.clone())
            .collect::<Vec<_>>()
    });
    println!(
        "memory: `paper` placements repeated to {frames} (+1) frames, {}",
        if lidar_only {
            "lidars only".to_string()
        } else {
            format!("lidars + camera at {spp} samples/pixel")
        }
    );
    let dir = tmp.join("memory");
    let before = rss_kib();
    let done = Arc::new(AtomicBool::new(false));
    let sampler = {
        let (dir, done) = (dir.clone(), done.clone());
        std::thread::spawn(move || {
            let step = frames / CHECKPOINTS;
            let mut samples: BTreeMap<usize, (u64, u64, f64)> = BTreeMap::new();
            let t = Instant::now();
            let mut next = step;
            while !done.load(Ordering::Relaxed) && next <= frames {
                let n = frames_written(&dir);
                if n >= next {
                    let (rss, hwm) = rss_kib();
                    samples.insert(n, (rss, hwm, t.elapsed().as_secs_f64()));
                    next = (n / step + 1) * step;
                }
                std::thread::sleep(Duration::from_secs_f64(SAMPLE_PERIOD_S));
            }
            samples
        })
    };
    let t = Instant::now();
    let result = generate(&loaded, &dir, &options(sensors));
    let elapsed = t.elapsed().as_secs_f64();
    done.store(true, Ordering::Relaxed);
    let samples = sampler.join().map_err(|_| "sampler thread panicked")?;
    let _ = std::fs::remove_dir_all(&dir);
    let summary = result?;
    let after = rss_kib();
    println!(
        "  before generate: VmRSS {:.1} MiB; after: VmRSS {:.1} MiB, VmHWM {:.1} MiB; {} frames in {elapsed:.1} s ({:.2} frames/s)",
        before.0 as f64 / 1024.0,
        after.0 as f64 / 1024.0,
        after.1 as f64 / 1024.0,
        summary.frames,
        summary.frames as f64 / elapsed
    );
    println!("  frames | VmRSS MiB | VmHWM MiB | s");
    for (n, (rss, hwm, s)) in &samples {
        println!(
            "  {n:6} | {:9.1} | {:9.1} | {s:6.1}",
            *rss as f64 / 1024.0,
            *hwm as f64 / 1024.0
        );
    }
    let (Some((n0, first)), Some((n1, last))) =
        (samples.first_key_value(), samples.last_key_value())
    else {
        return Err("memory: the sampler saw no checkpoint".into());
    };
    println!(
        "ratio RSS({n1}) / RSS({n0}) = {:.3}; VmHWM({n1}) / VmHWM({n0}) = {:.3} (flat = 1)",
        last.0 as f64 / first.0 as f64,
        last.1 as f64 / first.1 as f64
    );
    Ok(())
}

mod site {
    //! `cargo bench --bench corpus -- site N [FRAMES] [nocamera]` (module docs of the bench).

    use std::path::Path;
    use std::time::Instant;

    use glam::Vec3;
    use rayon::prelude::*;
    use serde_json::json;

    use rigcal::generate::{generate_with, GenerateHooks, GenerateOptions};
    use rigcal::scenario::LoadedScenario;
    use rigcal::scene::build::SceneBuilder;
    use rigcal::scene::gltf_io;
    use rigcal::sensors::camera::Renderer;
    use rigcal::sensors::lidar::{self, FrameTracer, RayHit, SceneTracer, Tracer};

    use super::{rss_kib, BenchResult};

    /// What one scenario's run measured.
    #[derive(Default)]
    struct Totals {
        label: String,
        triangles: usize,
        load_s: f64,
        static_bvh_s: f64,
        targets_bvh_s: f64,
        scans_s: f64,
        rays: usize,
        camera_s: f64,
        bytes: u64,
        frames: usize,
        peak_mib: f64,
    }

    fn dir_bytes(dir: &Path) -> u64 {
        std::fs::read_dir(dir)
            .map(|rd| {
                rd.filter_map(Result::ok)
                    .map(|e| {
                        let p = e.path();
                        if p.is_dir() {
                            dir_bytes(&p)
                        } else {
                            e.metadata().map(|m| m.len()).unwrap_or(0)
                        }
                    })
                    .sum()
            })
            .unwrap_or(0)
    }

    /// `loaded` cut to `frames` frames spread over its capture plan.
    fn spread(loaded: &mut LoadedScenario, frames: usize) {
        let all = std::mem::take(&mut loaded.scenario.frames);
        let step = (all.len() / frames.max(1)).max(1);
        loaded.scenario.frames = all.into_iter().step_by(step).take(frames).collect();
    }

    fn measure(
        tmp: &Path,
        loaded: &LoadedScenario,
        renderer: Option<&Renderer>,
        dump: Option<&Path>,
    ) -> BenchResult<Totals> {
        let s = &loaded.scenario;
        let mut t = Totals {
            label: loaded.scenario.name.clone(),
            ..Totals::default()
        };
        let t0 = Instant::now();
        let builder = SceneBuilder::new(loaded)?;
        t.load_s = t0.elapsed().as_secs_f64();
        t.triangles = builder.background().triangle_count();
        let t0 = Instant::now();
        let static_tracer = SceneTracer::new(builder.background());
        t.static_bvh_s = t0.elapsed().as_secs_f64();
        println!(
            "{}: {} static triangles; scene load {:.2} s, static BVH build {:.3} s (once per run)",
            t.label, t.triangles, t.load_s, t.static_bvh_s
        );

        // The dataset as generate writes it, for the bytes (and its own wall time).
        let out = tmp.join(format!("ds-{}", t.label));
        let t0 = Instant::now();
        let hooks = GenerateHooks {
            camera: renderer.map(|r| r as &dyn rigcal::generate::CameraSource),
            ..GenerateHooks::default()
        };
        let opts = GenerateOptions {
            sensors: renderer
                .is_none()
                .then(|| s.lidars().map(|(x, _)| x.name.clone()).collect()),
            ..GenerateOptions::default()
        };
        generate_with(loaded, &out, &opts, hooks)?;
        let generate_s = t0.elapsed().as_secs_f64();

        println!(
            "  frame | targets BVH ms | lidar scans ms (both, 1 scan each) | Mrays/s | camera ms | peak RSS MiB | frame bytes"
        );
        for f in 0..builder.frame_count() {
            let t0 = Instant::now();
            let tracer =
                FrameTracer::new(&static_tracer, SceneTracer::new(&builder.targets_scene(f)?));
            let bvh_s = t0.elapsed().as_secs_f64();
            let t0 = Instant::now();
            let mut rays = 0;
            for (i, (spec, model)) in s.lidars().enumerate() {
                let pose = spec.vehicle_from_sensor();
                std::hint::black_box(lidar::scan(&tracer, model, &pose, f as u64 * 7 + i as u64)?);
                rays += lidar::rays_per_scan(model);
            }
            let scans_s = t0.elapsed().as_secs_f64();
            let mut camera_s = f64::NAN;
            if let Some(r) = renderer {
                let scene = builder.frame(f)?;
                let t0 = Instant::now();
                for (spec, model) in s.cameras() {
                    std::hint::black_box(r.render(
                        &scene,
                        model,
                        &s.lighting,
                        &spec.vehicle_from_sensor(),
                    )?);
                }
                camera_s = t0.elapsed().as_secs_f64();
            }
            let bytes = dir_bytes(&out.join("frames").join(format!("{f:06}")));
            let (_, hwm) = rss_kib();
            println!(
                "  {f:5} | {:14.2} | {:34.1} | {:7.2} | {:9.0} | {:12.0} | {bytes}",
                bvh_s * 1e3,
                scans_s * 1e3,
                rays as f64 / scans_s / 1e6,
                camera_s * 1e3,
                hwm as f64 / 1024.0
            );
            t.targets_bvh_s += bvh_s;
            t.scans_s += scans_s;
            t.rays += rays;
            t.camera_s += camera_s;
            t.bytes += bytes;
            t.frames += 1;
            if f == 0 {
                if let Some(dir) = dump {
                    dump_for_embree(dir, &builder, &tracer, &t, loaded)?;
                }
            }
        }
        t.peak_mib = rss_kib().1 as f64 / 1024.0;
        println!(
            "  generate of these {} frames: {generate_s:.1} s, {} bytes in all",
            t.frames,
            dir_bytes(&out)
        );
        std::fs::remove_dir_all(&out)?;
        Ok(t)
    }

    /// bench/out/site/: frame 0's whole scene, both lidars' first-scan sub-rays with our hits, and our rays/s
    /// (per-beam bundles and full scans, 1 thread and all) — what bench/embree_lidar.py reads.
    fn dump_for_embree(
        dir: &Path,
        builder: &SceneBuilder,
        tracer: &FrameTracer<'_>,
        t: &Totals,
        loaded: &LoadedScenario,
    ) -> BenchResult<()> {
        std::fs::create_dir_all(dir)?;
        let scene = builder.frame(0)?;
        std::fs::write(dir.join("scene.glb"), gltf_io::write_glb(&scene)?)?;
        let s = &loaded.scenario;
        // Each beam's sub-rays: (origin, directions, t_min, t_max).
        let mut beams: Vec<(Vec3, Vec<Vec3>, f32, f32)> = Vec::new();
        for (i, (spec, model)) in s.lidars().enumerate() {
            let rays = lidar::scan_rays(model, &spec.vehicle_from_sensor(), i as u64)?;
            let per_beam = (model.sub_rays_horizontal * model.sub_rays_vertical) as usize;
            for chunk in rays.chunks(per_beam) {
                beams.push((
                    chunk[0].origin_in_vehicle,
                    chunk.iter().map(|r| r.direction_in_vehicle).collect(),
                    model.min_range_m as f32,
                    model.max_range_m as f32,
                ));
            }
        }
        let n_rays: usize = beams.iter().map(|b| b.1.len()).sum();
        let trace_all = |beams: &[(Vec3, Vec<Vec3>, f32, f32)]| -> Vec<Vec<Option<RayHit>>> {
            beams
                .par_iter()
                .map(|(o, d, lo, hi)| {
                    let mut h = vec![None; d.len()];
                    Tracer::trace_bundle(tracer, *o, d, *lo, *hi, &mut h);
                    h
                })
                .collect()
        };
        let rate = |threads: usize, f: &(dyn Fn() -> usize + Sync)| -> BenchResult<f64> {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()?;
            Ok(pool.install(|| {
                let _ = f();
                let (start, mut work) = (Instant::now(), 0);
                while start.elapsed().as_secs_f64() < 1.5 {
                    work += f();
                }
                work as f64 / start.elapsed().as_secs_f64()
            }))
        };
        let threads = rayon::current_num_threads();
        let bundle = |n: usize| {
            rate(n, &|| {
                std::hint::black_box(trace_all(&beams));
                n_rays
            })
        };
        let scans = |n: usize| {
            rate(n, &|| {
                let mut r = 0;
                for (i, (spec, model)) in s.lidars().enumerate() {
                    let pose = spec.vehicle_from_sensor();
                    let _ = std::hint::black_box(lidar::scan(tracer, model, &pose, i as u64));
                    r += lidar::rays_per_scan(model);
                }
                r
            })
        };
        let (b1, bn, s1, sn) = (bundle(1)?, bundle(threads)?, scans(1)?, scans(threads)?);
        let hits = trace_all(&beams);
        let mut rays_f32 = Vec::with_capacity(n_rays * 36);
        let mut hits_u32 = Vec::with_capacity(n_rays * 4);
        for ((o, d, lo, hi), h) in beams.iter().zip(&hits) {
            for (dir, hit) in d.iter().zip(h) {
                let t_hit = hit.map_or(f32::INFINITY, |h| h.t);
                for v in [o.x, o.y, o.z, dir.x, dir.y, dir.z, *lo, *hi, t_hit] {
                    rays_f32.extend_from_slice(&v.to_le_bytes());
                }
                hits_u32.extend_from_slice(&hit.map_or(u32::MAX, |h| h.triangle).to_le_bytes());
            }
        }
        std::fs::write(dir.join("rays.f32"), rays_f32)?;
        std::fs::write(dir.join("hits.u32"), hits_u32)?;
        let report = json!({
            "scenario": s.name,
            "triangles": scene.triangle_count(),
            "rays": n_rays,
            "threads": threads,
            "static_bvh_build_s": t.static_bvh_s,
            "bundle_trace_rays_per_s_1_thread": b1,
            "bundle_trace_rays_per_s_all_threads": bn,
            "scan_rays_per_s_1_thread": s1,
            "scan_rays_per_s_all_threads": sn,
        });
        std::fs::write(
            dir.join("lidar_bench.json"),
            serde_json::to_vec_pretty(&report)?,
        )?;
        println!(
            "  (bench/out/site: {n_rays} rays; bundles {:.2} / {:.2} Mrays/s, scans {:.2} / {:.2} Mrays/s at 1 / {threads} threads)",
            b1 / 1e6,
            bn / 1e6,
            s1 / 1e6,
            sn / 1e6
        );
        Ok(())
    }

    pub fn run(tmp: &Path, n: usize, frames: usize, camera: bool) -> BenchResult<()> {
        let renderer = if camera { Some(Renderer::new()?) } else { None };
        let mut paper = LoadedScenario::load("paper")?;
        spread(&mut paper, frames);
        let mut site = LoadedScenario::load("paper-site")?;
        spread(&mut site, frames);
        site.scenario.clutter[0].model = format!("builtin:site:{n}");
        let small = measure(tmp, &paper, renderer.as_ref(), None)?;
        let dump = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/out/site");
        let big = measure(tmp, &site, renderer.as_ref(), Some(&dump))?;
        let per = |t: &Totals, v: f64| v / t.frames as f64;
        println!(
            "\nper frame, site ({} static triangles) vs paper ({}):",
            big.triangles, small.triangles
        );
        for (what, a, b) in [
            (
                "targets BVH build s",
                per(&big, big.targets_bvh_s),
                per(&small, small.targets_bvh_s),
            ),
            (
                "lidar scans s (both, 1 each)",
                per(&big, big.scans_s),
                per(&small, small.scans_s),
            ),
            (
                "camera render s",
                per(&big, big.camera_s),
                per(&small, small.camera_s),
            ),
            (
                "frame bytes",
                per(&big, big.bytes as f64),
                per(&small, small.bytes as f64),
            ),
        ] {
            println!("  {what:30} {a:12.4} vs {b:12.4}  ({:.2}x)", a / b);
        }
        println!(
            "  static BVH build (once) {:.3} s; lidar {:.2} vs {:.2} Mrays/s; peak RSS {:.0} MiB (after paper: {:.0} MiB)",
            big.static_bvh_s,
            big.rays as f64 / big.scans_s / 1e6,
            small.rays as f64 / small.scans_s / 1e6,
            big.peak_mib,
            small.peak_mib
        );
        Ok(())
    }
}
