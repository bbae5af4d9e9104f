//! Evaluates chess-corners 2.1 and calib-targets 0.16 on the images of `cargo bench --bench corners`:
//! `cargo run --release --manifest-path bench/crates_eval/Cargo.toml -- bench/out/truth.json`.
//! Each truth corner is matched to the nearest detected corner within 1.5 px.
use calib_targets::chessboard::ChessboardParams;
use calib_targets::detect;
use chess_corners::{Detector, DetectorConfig, ImageRefiner};
use std::time::Instant;

fn main() {
    let truth_path = std::env::args().nth(1).expect("truth.json");
    let base = std::path::Path::new(&truth_path)
        .parent()
        .unwrap()
        .to_path_buf();
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&truth_path).unwrap()).unwrap();
    let configs: Vec<(&str, DetectorConfig)> = vec![
        ("cc chess+com", DetectorConfig::chess()),
        ("cc chess+saddle", {
            let mut c = DetectorConfig::chess();
            c.refiner = Some(ImageRefiner::saddle_point());
            c
        }),
        ("cc radon", DetectorConfig::radon()),
    ];
    // (name) -> per (set, slant): (sum err, n matched, n truth, time, images, bias sums)
    use std::collections::BTreeMap;
    let mut acc: BTreeMap<(String, String, i64), (f64, usize, usize, f64, usize, f64, f64)> =
        BTreeMap::new();
    for t in truth.as_array().unwrap() {
        let img = image::open(base.join(t["file"].as_str().unwrap()))
            .unwrap()
            .to_luma8();
        let set = t["set"].as_str().unwrap().to_string();
        let slant = t["slant_deg"].as_f64().unwrap() as i64;
        let gt: Vec<[f64; 2]> = t["corners_px"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
            .collect();
        let mut record = |name: &str, pts: Vec<[f64; 2]>, time: f64| {
            let e = acc
                .entry((name.to_string(), set.clone(), slant))
                .or_insert((0.0, 0, 0, 0.0, 0, 0.0, 0.0));
            e.3 += time;
            e.4 += 1;
            e.2 += gt.len();
            for g in &gt {
                let best = pts
                    .iter()
                    .map(|p| ((p[0] - g[0]).hypot(p[1] - g[1]), *p))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                if let Some((d, p)) = best {
                    if d < 1.5 {
                        e.0 += d;
                        e.1 += 1;
                        e.5 += p[0] - g[0];
                        e.6 += p[1] - g[1];
                    }
                }
            }
        };
        for (name, cfg) in &configs {
            let mut det = Detector::new(cfg.clone()).unwrap();
            let mut best = f64::INFINITY;
            let mut pts = Vec::new();
            for _ in 0..3 {
                let t0 = Instant::now();
                let c = det.detect(&img).unwrap();
                best = best.min(t0.elapsed().as_secs_f64());
                pts = c.iter().map(|c| [c.x as f64, c.y as f64]).collect();
            }
            record(name, pts, best);
        }
        for (name, cfg) in [
            ("ct chessboard", detect::default_chess_config()),
            ("ct chessboard+saddle", {
                let mut c = detect::default_chess_config();
                c.refiner = Some(ImageRefiner::saddle_point());
                c
            }),
        ] {
            let params = ChessboardParams::default();
            let mut best = f64::INFINITY;
            let mut pts = Vec::new();
            for _ in 0..3 {
                let t0 = Instant::now();
                let r = detect::detect_chessboard(&img, &cfg, &params);
                best = best.min(t0.elapsed().as_secs_f64());
                pts = r
                    .map(|d| {
                        d.corners
                            .iter()
                            .map(|c| [c.position.x as f64, c.position.y as f64])
                            .collect()
                    })
                    .unwrap_or_default();
            }
            record(name, pts, best);
        }
    }
    println!(
        "{:22} {:6} {:>5} | {:>8} {:>9} {:>8} | bias u, v",
        "detector", "set", "slant", "mean px", "matched", "ms/img"
    );
    for ((name, set, slant), (s, n, tot, time, imgs, bu, bv)) in &acc {
        println!(
            "{name:22} {set:6} {slant:>4}° | {:>8.4} {:>9} {:>8.2} | {:+.3}, {:+.3}",
            s / (*n).max(1) as f64,
            format!("{n}/{tot}"),
            1e3 * time / *imgs as f64,
            bu / (*n).max(1) as f64,
            bv / (*n).max(1) as f64
        );
    }
}
