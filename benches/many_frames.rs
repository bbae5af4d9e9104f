//! `cargo bench --bench many_frames`: "a scenario of 10,000 frames either generates at the usual rate with flat
//! memory, or is refused with the limit named". rigcal generates it: a frame is simulated, written
//! and dropped, so neither the rate nor the memory depends on how many came before (what grows — the capture
//! log, a few hundred bytes a frame — is bounded by `validate::MAX_FRAMES`, beyond which a scenario is refused:
//! `tests/validation.rs`). This generates 10,000 frames of a one-lidar scenario in-process and prints the CPU
//! time of frames 8,000–10,000 against frames 1,000–3,000 and the growth of resident memory from frame 1,000 to
//! the end (the scenario itself, all 10,000 frames of it, is in memory from the start); it exits non-zero when
//! either is out of bounds. The full rig's 1,000-frame measurement is
//! `cargo bench --bench corpus -- memory`.

use std::path::Path;
use std::time::{Duration, Instant};

use rigcal::generate::{generate_with, GenerateHooks, GenerateOptions};
use rigcal::scenario::{LoadedScenario, Scenario};

const FRAMES: usize = 10_000;
/// The early and the late window of frames compared (2,000 frames each: enough CPU ticks to compare).
const EARLY: (usize, usize) = (1_000, 3_000);
const LATE: (usize, usize) = (7_999, 9_999);
/// Resident memory may grow by at most this much from frame 1,000 to the end, MiB (a leak of a kilobyte a frame
/// would add 9 MiB; the capture log adds ≈ 2 MiB).
const MAX_GROWTH_MIB: f64 = 16.0;
/// The late window may take at most this many times the CPU time of the early one (CPU time, not wall time: the
/// machine is shared; a per-frame cost growing with the frame count would give ≈ 5).
const MAX_SLOWDOWN: f64 = 1.5;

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

/// One lidar with a narrow one-layer field and a triangle in front of it in every frame.
fn scenario(frames: usize) -> Scenario {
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
    for f in 0..frames {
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

/// Current resident memory of this process, MiB.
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

/// Whether frame `f` has been written: generate writes into a hidden sibling of `out` and renames it into
/// place at the end (crate::outputs), so look there.
fn frame_written(parent: &Path, f: usize) -> bool {
    let name = format!("frames/{f:06}");
    std::fs::read_dir(parent).is_ok_and(|rd| {
        rd.flatten().any(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            n.starts_with(".many.rigcal-new-") && e.path().join(&name).exists()
        })
    })
}

/// Waits until frame `f` is written (or the run ends); returns the CPU time then, and keeps `peak` (RSS).
fn wait_for(parent: &Path, f: usize, done: &dyn Fn() -> bool, peak: &mut f64) -> f64 {
    while !frame_written(parent, f) && !done() {
        *peak = peak.max(rss_mib());
        std::thread::sleep(Duration::from_millis(2));
    }
    *peak = peak.max(rss_mib());
    cpu_s()
}

fn main() {
    let loaded = LoadedScenario {
        scenario: scenario(FRAMES),
        origin: "many.toml".into(),
        base_dir: None,
    };
    let tmp = tempfile::tempdir().unwrap();
    let parent = tmp.path().to_path_buf();
    let out = parent.join("many");
    let handle = {
        let out = out.clone();
        std::thread::spawn(move || {
            let hooks = GenerateHooks {
                camera: None,
                write_exr: false,
                write_scene: false,
                ..GenerateHooks::default()
            };
            generate_with(&loaded, &out, &GenerateOptions::default(), hooks)
        })
    };
    let done = || handle.is_finished();
    let mut peak = 0.0f64;
    let t_early = wait_for(&parent, EARLY.0, &done, &mut peak);
    let rss_early = rss_mib();
    let t_early_end = wait_for(&parent, EARLY.1, &done, &mut peak);
    peak = 0.0;
    let t_late = wait_for(&parent, LATE.0, &done, &mut peak);
    let t_late_end = wait_for(&parent, LATE.1, &done, &mut peak);
    let finished_early = done();
    let summary = handle.join().unwrap().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(summary.frames, FRAMES);
    assert!(
        !finished_early,
        "the run ended before frame {} was seen: the frames are not where this looks",
        LATE.1
    );
    let log: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("capture_log.json")).unwrap()).unwrap();
    assert_eq!(log["frames"].as_array().map(Vec::len), Some(FRAMES));
    let (early, late) = (t_early_end - t_early, t_late_end - t_late);
    let slowdown = late / early.max(0.01);
    let growth = peak - rss_early;
    println!(
        "many_frames: {FRAMES} frames; CPU of frames {}–{} / frames {}–{}: {slowdown:.2} ({late:.2} s / {early:.2} s; \
         bound {MAX_SLOWDOWN}); resident memory {rss_early:.1} MiB at frame {}, peak {peak:.1} MiB over frames \
         {}–{}: {growth:+.1} MiB (bound {MAX_GROWTH_MIB})",
        LATE.0, LATE.1, EARLY.0, EARLY.1, EARLY.0, LATE.0, LATE.1
    );
    if slowdown > MAX_SLOWDOWN || growth > MAX_GROWTH_MIB {
        eprintln!("many_frames: out of bounds");
        std::process::exit(1);
    }
}
