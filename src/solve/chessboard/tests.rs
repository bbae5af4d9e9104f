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

fn detect_ok(f: &SynthFrame) -> DetectedBoard {
    detect(&f.image, [7, 5])
        .expect("valid arguments")
        .expect("board found")
}

#[test]
fn ideal_renders_head_on_and_slanted_are_located_to_hundredths() {
    for slant in [0.0, 10.0, 25.0, 45.0, -45.0] {
        for distance in [4.0, 9.0, 15.0] {
            let f = frame(distance, [0.13, -0.07], slant, 3.0, &SynthOptions::ideal());
            let (mean, max) = errors(&detect_ok(&f), &f.corners_px);
            assert!(
                mean < 0.01 && max < 0.03,
                "slant {slant}° at {distance} m: mean {mean:.4} max {max:.4} px"
            );
        }
    }
}

#[test]
fn gamma_is_estimated_and_does_not_bias_corners() {
    let opts = SynthOptions {
        gamma: 2.2,
        ..SynthOptions::ideal()
    };
    for slant in [0.0, 30.0] {
        let f = frame(7.0, [-0.2, 0.1], slant, -4.0, &opts);
        let b = detect_ok(&f);
        let (mean, _) = errors(&b, &f.corners_px);
        assert!((b.gamma - 2.2).abs() < 0.05, "estimated gamma {}", b.gamma);
        assert!(mean < 0.01, "slant {slant}°: mean {mean:.4} px");
        // A wrong, given gamma costs accuracy: the model really uses it.
        let wrong = detect_with(
            &f.image,
            [7, 5],
            &DetectOptions {
                gamma: Some(1.0),
                ..Default::default()
            },
        )
        .unwrap()
        .unwrap();
        let (mean_wrong, _) = errors(&wrong, &f.corners_px);
        assert!(
            mean_wrong > 2.0 * mean,
            "gamma 1 gave {mean_wrong:.4}, estimated gave {mean:.4}"
        );
    }
}

#[test]
fn noisy_ccd_frames_stay_within_a_few_hundredths() {
    for (seed, slant, distance) in [(1, 0.0, 6.0), (2, 20.0, 10.0), (3, -40.0, 14.0)] {
        let f = frame(
            distance,
            [0.1, 0.05],
            slant,
            1.0,
            &SynthOptions::noisy(seed),
        );
        let b = detect_ok(&f);
        let (mean, max) = errors(&b, &f.corners_px);
        assert!(
            mean < 0.04 && max < 0.12,
            "seed {seed} slant {slant}°: mean {mean:.4} max {max:.4}"
        );
        // The fit's own uncertainty is of the size of the actual error.
        let sigma = b.corner_sigma_px.iter().sum::<f64>() / b.corner_sigma_px.len() as f64;
        assert!(
            sigma > 0.2 * mean && sigma < 5.0 * mean,
            "σ̂ {sigma:.4} vs error {mean:.4}"
        );
        assert!(
            b.contrast > 100.0 && b.blur_sigma_px > 0.2 && b.blur_sigma_px < 0.8,
            "{b:?}"
        );
    }
}

#[test]
fn board_partly_outside_the_frame_or_absent_is_none() {
    // Board centre 2.2 m right at 6 m: its right columns fall outside the 720 px image.
    let f = frame(6.0, [2.2, 0.0], 0.0, 0.0, &SynthOptions::ideal());
    assert!(
        f.corners_px.iter().any(|p| p[0] > 719.5),
        "test setup: some corners must be outside"
    );
    assert_eq!(detect(&f.image, [7, 5]).unwrap(), None);
    // Board behind the camera: only background.
    let empty = frame(-5.0, [0.0, 0.0], 0.0, 0.0, &SynthOptions::noisy(4));
    assert_eq!(detect(&empty.image, [7, 5]).unwrap(), None);
    // A different board (9 × 6 inner corners asked, 7 × 5 shown): not this one.
    let f = frame(6.0, [0.0, 0.0], 10.0, 0.0, &SynthOptions::ideal());
    assert_eq!(detect(&f.image, [9, 6]).unwrap(), None);
    assert_eq!(
        detect(&f.image, [6, 5]).unwrap(),
        None,
        "a sub-grid of the board is not a board"
    );
}

#[test]
fn orientation_is_top_left_first_rows_down_whatever_the_roll() {
    let n = 35;
    for roll in [0.0, 20.0, -30.0, 160.0, 180.0, -150.0] {
        let f = frame(8.0, [0.0, 0.0], 15.0, roll, &SynthOptions::ideal());
        let b = detect_ok(&f);
        // The truth is listed in the board's own order; within ±90° of upright that is the image order,
        // beyond it the detector returns the 180°-turned reading.
        let upright = roll.abs() < 90.0;
        let truth: Vec<[f64; 2]> = if upright {
            f.corners_px.clone()
        } else {
            (0..n).map(|k| f.corners_px[n - 1 - k]).collect()
        };
        let (mean, _) = errors(&b, &truth);
        assert!(
            mean < 0.01,
            "roll {roll}°: mean {mean:.4} px (wrong orientation?)"
        );
        let (first, last_of_row, first_of_last_row) =
            (b.corners_px[0], b.corners_px[6], b.corners_px[28]);
        assert!(
            last_of_row[0] > first[0] || roll.abs() > 60.0,
            "rows run rightwards (roll {roll}°)"
        );
        assert!(
            first_of_last_row[1] > first[1] || roll.abs() > 60.0,
            "rows go down (roll {roll}°)"
        );
    }
}

#[test]
fn region_of_interest_hint_finds_the_same_board_and_nothing_elsewhere() {
    let f = frame(9.0, [-0.8, 0.3], 20.0, 2.0, &SynthOptions::noisy(9));
    let full = detect_ok(&f);
    let hint = RoiHint {
        centre_px: [f.centre_px[0] + 20.0, f.centre_px[1] - 15.0],
        size_px: [220.0, 170.0],
    };
    let hinted = detect_with_hint(&f.image, [7, 5], hint)
        .unwrap()
        .expect("found with hint");
    for (a, b) in full.corners_px.iter().zip(&hinted.corners_px) {
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9);
    }
    let elsewhere = RoiHint {
        centre_px: [600.0, 450.0],
        size_px: [200.0, 150.0],
    };
    assert_eq!(detect_with_hint(&f.image, [7, 5], elsewhere).unwrap(), None);
    let outside = RoiHint {
        centre_px: [-500.0, 2000.0],
        size_px: [100.0, 100.0],
    };
    assert_eq!(detect_with_hint(&f.image, [7, 5], outside).unwrap(), None);
    // The centre is the homography image of the grid centre.
    assert!((full.centre_px[0] - f.centre_px[0]).hypot(full.centre_px[1] - f.centre_px[1]) < 0.05);
    assert!(full.homography_rms_px < 0.05, "{}", full.homography_rms_px);
}

#[test]
fn bad_arguments_are_errors_not_panics() {
    let f = frame(8.0, [0.0, 0.0], 0.0, 0.0, &SynthOptions::ideal());
    assert_eq!(
        detect(&f.image, [1, 5]),
        Err(ChessboardError::GridTooSmall(1, 5))
    );
    let nan = RoiHint {
        centre_px: [f64::NAN, 0.0],
        size_px: [10.0, 10.0],
    };
    assert!(matches!(
        detect_with_hint(&f.image, [7, 5], nan),
        Err(ChessboardError::BadHint(_))
    ));
    let opts = DetectOptions {
        gamma: Some(-1.0),
        ..Default::default()
    };
    assert_eq!(
        detect_with(&f.image, [7, 5], &opts),
        Err(ChessboardError::BadGamma(-1.0))
    );
    let tiny = GrayImage::new(8, 8);
    assert_eq!(
        detect(&tiny, [7, 5]),
        Err(ChessboardError::ImageTooSmall(8, 8))
    );
}

#[test]
fn cluttered_background_does_not_confuse_the_grid() {
    for (seed, slant, distance) in [
        (11, 0.0, 5.0),
        (12, 30.0, 9.0),
        (13, -20.0, 13.0),
        (14, 40.0, 7.0),
    ] {
        let opts = SynthOptions {
            clutter: 60,
            ..SynthOptions::noisy(seed)
        };
        let f = frame(distance, [0.3, -0.1], slant, 2.0, &opts);
        let (mean, _) = errors(&detect_ok(&f), &f.corners_px);
        assert!(mean < 0.04, "seed {seed}: mean {mean:.4}");
        let empty = frame(-5.0, [0.0, 0.0], 0.0, 0.0, &opts);
        assert_eq!(
            detect(&empty.image, [7, 5]).unwrap(),
            None,
            "seed {seed}: a board in clutter alone"
        );
    }
}
