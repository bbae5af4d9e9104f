//! `cargo bench --bench many_frames`: "a scenario of 10,000 frames either generates at the usual rate with flat
//! memory, or is refused with the limit named" (issue 14). rigcal generates it: a frame is simulated, written
//! and dropped, so neither the rate nor the memory depends on how many came before (what grows — the capture
//! log, a few hundred bytes a frame — is bounded by `validate::MAX_FRAMES`, beyond which a scenario is refused:
//! `tests/validation.rs`). This runs 10,000 frames of a one-lidar scenario in-process and prints, as ratios
//! against its own early frames, the CPU time per frame at the end and the growth of resident memory; it exits
//! non-zero when either is out of bounds. The full rig's 1,000-frame measurement is
//! `cargo bench --bench corpus -- memory`.

use std::path::Path;
use std::time::{Duration, Instant};

use rigcal::generate::{generate_with, GenerateHooks, GenerateOptions};
use rigcal::scenario::{LoadedScenario, Scenario};

const FRAMES: usize = 10_000;
/// Resident memory may grow by at most this much between frame 1,000 and frame 10,000, MiB (a leak of a
/// kilobyte a frame would add 9 MiB; the capture log adds ≈ 2 MiB).
const MAX_GROWTH_MIB: f64 = 16.0;
/// The last 1,000 frames may take at most this many times the process CPU time of frames 1,000–2,000 (CPU time,
/// not wall time: the machine is shared; still a generous bound, far below what a per-frame cost growing with the
/// frame count would give).
const MAX_SLOWDOWN: f64 = 3.0;

/// CPU time of this process so far (user + system), seconds.
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    // Fields after the command name (which is in parentheses and may hold spaces): utime and stime are the
    // 14th and 15th fields of the line, in clock ticks (100 per second on Linux).
    let after = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    ticks / 100.0
}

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

/// One lidar with a narrow one-layer field and a triangle in front of it in every frame.
fn scenario() -> Scenario {
    let mut src = String::from(
        r#"name = "many"
[ground]
extent_m = 40.0
[[sensors]]
name = "lidar"
kind = "lidar"
translation_m = [0.0, 0.0, 0.5]
rotation_deg = [0.0, 0.0, 0.0]
[sensors.lidar]
layers_elevation_deg = [0.0]
azimuth_min_deg = -5.0
azimuth_max_deg = 5.0
azimuth_step_deg = 1.0
sub_rays_horizontal = 1
sub_rays_vertical = 1
[targets.triangle]
base_m = 2.0
height_m = 2.0
nir_reflectivity = 0.85
base_color = [0.8, 0.8, 0.78]
[targets.v_corner]
face_width_m = 1.0
height_m = 0.65
opening_deg = 90.0
nir_reflectivity = 0.85
base_color = [0.75, 0.75, 0.72]
[targets.chessboard]
inner_corners = [7, 5]
square_m = 0.1
margin_m = 0.05
centre_height_m = 1.025
nir_reflectivity_white = 0.8
nir_reflectivity_black = 0.06
"#,
    );
    for f in 0..FRAMES {
        src.push_str(&format!(
            "[[frames]]\n[[frames.targets]]\nid = 1\nkind = \"triangle\"\nposition_m = [{:.2}, 0.0]\nyaw_deg = 75.0\naimed_at = \"lidar\"\n",
            6.0 + (f % 7) as f64 * 0.5
        ));
    }
    let started = Instant::now();
    let s = Scenario::from_toml_str(&src, "many.toml").unwrap_or_else(|e| panic!("{e}"));
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "parsing and validating 10,000 frames took {:?}",
        started.elapsed()
    );
    let w = s.warnings();
    assert!(w.is_empty(), "{:?}", w.first());
    s
}

/// Waits until frame `f`'s directory exists (or the run ends); returns the CPU time and the RSS then.
fn wait_for(dir: &Path, f: usize, done: &dyn Fn() -> bool, peak: &mut f64) -> (f64, f64) {
    let path = dir.join(format!("frames/{f:06}"));
    while !path.exists() && !done() {
        *peak = peak.max(rss_mib());
        std::thread::sleep(Duration::from_millis(5));
    }
    let rss = rss_mib();
    *peak = peak.max(rss);
    (cpu_s(), rss)
}

fn main() {
    let loaded = LoadedScenario {
        scenario: scenario(),
        origin: "many.toml".into(),
        base_dir: None,
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("many");
    let handle = {
        let out = out.clone();
        std::thread::spawn(move || {
            let hooks = GenerateHooks {
                camera: None,
                write_exr: false,
                write_scene: false,
            };
            generate_with(&loaded, &out, &GenerateOptions::default(), hooks)
        })
    };
    let done = || handle.is_finished();
    let mut peak = 0.0f64;
    let (t1, rss1) = wait_for(&out, 1_000, &done, &mut peak);
    let (t2, _) = wait_for(&out, 2_000, &done, &mut peak);
    peak = 0.0;
    let (t9, _) = wait_for(&out, 9_000, &done, &mut peak);
    let (t10, _) = wait_for(&out, FRAMES - 1, &done, &mut peak);
    let summary = handle.join().unwrap().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(summary.frames, FRAMES);
    let early = t2 - t1;
    let late = t10 - t9;
    let log: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("capture_log.json")).unwrap()).unwrap();
    assert_eq!(log["frames"].as_array().map(Vec::len), Some(FRAMES));
    let slowdown = late / early.max(0.05);
    let growth = peak - rss1;
    println!(
        "many_frames: {FRAMES} frames; CPU of frames 9000–9999 / frames 1000–1999: {slowdown:.2} ({late:.2} s / \
         {early:.2} s; bound {MAX_SLOWDOWN}); resident memory {rss1:.1} MiB at frame 1000, peak {peak:.1} MiB \
         over frames 2000–9999: +{growth:.1} MiB (bound {MAX_GROWTH_MIB})"
    );
    if slowdown > MAX_SLOWDOWN || growth > MAX_GROWTH_MIB {
        eprintln!("many_frames: out of bounds");
        std::process::exit(1);
    }
}
