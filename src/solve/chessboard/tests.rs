//! Detector tests on exact synthetic renders (`synth`).

use super::synth::{render, SynthBoard, SynthCamera, SynthFrame, SynthOptions, SynthPose};
use super::*;

fn frame(
    distance_m: f64,
    offset_m: [f64; 2],
    slant_deg: f64,
    roll_deg: f64,
    opts: &SynthOptions,
) -> SynthFrame {
    render(
        &SynthBoard::paper(),
        &SynthCamera::paper(),
        &SynthPose::slanted(distance_m, offset_m, slant_deg, roll_deg),
        opts,
    )
}

/// Mean and max corner error, px.
fn errors(found: &DetectedBoard, truth: &[[f64; 2]]) -> (f64, f64) {
    assert_eq!(found.corners_px.len(), truth.len());
    let e: Vec<f64> = found
        .corners_px
        .iter()
        .zip(truth)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .collect();
    (
        e.iter().sum::<f64>() / e.len() as f64,
        e.iter().cloned().fold(0.0, f64::max),
    )
}

#[test]
#[ignore]
fn diagnostic_sweep() {
    for slant in [0.0, 10.0, 25.0, 45.0] {
        for distance in [4.0, 7.0, 10.0, 15.0] {
            let f = frame(distance, [0.13, -0.07], slant, 3.0, &SynthOptions::ideal());
            match detect(&f.image, [7, 5]).unwrap() {
                Some(b) => {
                    let (mean, max) = errors(&b, &f.corners_px);
                    println!(
                        "slant {slant:4} d {distance:4}: mean {mean:.4} max {max:.4} blur {:.3}",
                        b.blur_sigma_px
                    );
                }
                None => println!("slant {slant:4} d {distance:4}: NOT FOUND"),
            }
        }
    }
}

#[test]
#[ignore]
fn diagnostic_noisy() {
    for slant in [0.0, 10.0, 25.0, 45.0] {
        for distance in [4.0, 7.0, 10.0, 15.0] {
            let mut line = format!("slant {slant:4} d {distance:4}:");
            for (name, opts) in [
                (
                    "blur+gamma",
                    SynthOptions {
                        noise: None,
                        ..SynthOptions::noisy(1)
                    },
                ),
                ("noisy", SynthOptions::noisy(7)),
            ] {
                let f = frame(distance, [0.13, -0.07], slant, 3.0, &opts);
                match detect(&f.image, [7, 5]).unwrap() {
                    Some(b) => {
                        let (mean, max) = errors(&b, &f.corners_px);
                        let s = b.corner_sigma_px.iter().sum::<f64>() / 35.0;
                        line += &format!(
                            " {name} mean {mean:.4} max {max:.4} blur {:.3} σ̂ {s:.4} |",
                            b.blur_sigma_px
                        );
                    }
                    None => line += &format!(" {name} NOT FOUND |"),
                }
            }
            println!("{line}");
        }
    }
}

#[test]
#[ignore]
fn diagnostic_factors() {
    for (name, opts) in [
        ("ideal", SynthOptions::ideal()),
        (
            "blur",
            SynthOptions {
                blur_sigma_px: 0.5,
                ..SynthOptions::ideal()
            },
        ),
        (
            "gamma",
            SynthOptions {
                gamma: 2.2,
                ..SynthOptions::ideal()
            },
        ),
        (
            "blur1",
            SynthOptions {
                blur_sigma_px: 1.0,
                ..SynthOptions::ideal()
            },
        ),
        (
            "ss4",
            SynthOptions {
                supersample: 4,
                blur_sigma_px: 0.5,
                ..SynthOptions::ideal()
            },
        ),
    ] {
        let mut line = format!("{name:8}");
        for slant in [0.0, 25.0, 45.0] {
            let f = frame(7.0, [0.13, -0.07], slant, 3.0, &opts);
            match detect(&f.image, [7, 5]).unwrap() {
                Some(b) => {
                    let (mean, max) = errors(&b, &f.corners_px);
                    let bias = b
                        .corners_px
                        .iter()
                        .zip(&f.corners_px)
                        .fold([0.0, 0.0], |a, (p, q)| {
                            [a[0] + (p[0] - q[0]) / 35.0, a[1] + (p[1] - q[1]) / 35.0]
                        });
                    line += &format!(" | {slant}: mean {mean:.4} max {max:.4} bias {:.4},{:.4} blur {:.3} g {:.3}", bias[0], bias[1], b.blur_sigma_px, b.gamma);
                }
                None => line += " | NOT FOUND",
            }
        }
        println!("{line}");
    }
}
