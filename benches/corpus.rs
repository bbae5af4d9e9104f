//! Whole-corpus benchmarks: end-to-end throughput of generate → solve on the `paper` rig, and the memory of
//! a long `generate` (it must stay flat as the corpus grows).
//!
//! ```text
//! cargo bench --bench corpus                    # both parts
//! cargo bench --bench corpus -- e2e             # generate → solve of `paper`, as `rigcal demo` runs it
//! cargo bench --bench corpus -- memory [FRAMES] [SPP] [lidar]
//!     # FRAMES (default 1000) frames: the `paper` placements repeated, the camera at SPP samples per pixel
//!     # (default 1; the preset's 64 take ~1 s a frame here), `lidar` = lidars only
//! ```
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
