//! The operator-error model: from a scenario's truth to what the operator knows ([`RigDescription`]), with
//! the errors a tape measure, a datasheet and a lens marking carry — and the few truths a real rig draws too
//! (a principal point off the sensor centre, layer elevations off the datasheet's).
//!
//! Every draw is seeded by `seeds::derive(&[seed, stream::OPERATOR, sensor, quantity])`, so the same seed
//! gives the same rig in every shard and for any thread count. Nothing of the simulator's own settings
//! (sub-rays, true noise, CCD, samples per pixel) reaches the description.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use super::{CameraModel, LidarModel, OperatorModel, Scenario};
use crate::rig::{CameraDatasheet, LidarDatasheet, RigDescription, SensorDescription};
use crate::seeds::{self, stream};

/// What a seeded operator draw yields: the truth to simulate and the description the solver is given.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatorDraw {
    /// The scenario with the drawn truths (principal point, layer elevations) in its sensor models.
    pub truth: Scenario,
    pub nominal: RigDescription,
}

/// Quantities drawn per sensor (the last key of each stream).
mod quantity {
    pub const TRANSLATION: u64 = 1;
    pub const PRINCIPAL_POINT: u64 = 2;
    pub const LAYERS: u64 = 3;
    pub const DRAWING: u64 = 4;
}

/// The signs of a sensor's drawing errors, `[roll, pitch, yaw, x, y, z]`, ±1 each.
fn drawing_signs(seed: u64, sensor: u64) -> [f64; 6] {
    let z = normals(seed, &[sensor, quantity::DRAWING], 6);
    [0, 1, 2, 3, 4, 5].map(|k| if z[k] < 0.0 { -1.0 } else { 1.0 })
}

fn normals(seed: u64, keys: &[u64], n: usize) -> Vec<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seeds::derive(
        &[&[seed, stream::OPERATOR], keys].concat(),
    ));
    (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
}

/// Draws the truth and the operator's description of `scenario` with `model` (the scenario's own
/// [`OperatorModel`] unless a caller substitutes one, e.g. a perfect operator).
pub fn draw(scenario: &Scenario, model: &OperatorModel, seed: u64) -> OperatorDraw {
    let mut truth = scenario.clone();
    let mut sensors = Vec::new();
    for (index, spec) in truth.sensors.iter_mut().enumerate() {
        let i = index as u64;
        let n = spec.nominal.clone().unwrap_or_default();
        // Truths a real rig draws: the principal point off its nominal, the layers off the datasheet's.
        let datasheet_layers = spec.lidar.as_ref().map(|l| l.layers_elevation_deg.clone());
        if !model.perfect {
            if let Some(cam) = spec.camera.as_mut() {
                let z = normals(seed, &[i, quantity::PRINCIPAL_POINT], 2);
                for (p, z) in cam.principal_point_px.iter_mut().zip(z) {
                    *p += model.principal_point_sigma_px * z;
                }
            }
            if let Some(l) = spec.lidar.as_mut() {
                let z = normals(seed, &[i, quantity::LAYERS], l.layers_elevation_deg.len());
                for (e, z) in l.layers_elevation_deg.iter_mut().zip(z) {
                    *e += model.layer_elevation_sigma_deg * z;
                }
            }
        }
        let tape = if model.perfect {
            [0.0; 3]
        } else {
            let z = normals(seed, &[i, quantity::TRANSLATION], 3);
            [0, 1, 2].map(|k| model.translation_sigma_m * z[k])
        };
        // A wrong drawing (zero unless asked for): on top of the tape and the design angles.
        let gross = model.drawing_error;
        let signs = if gross.is_none() {
            [0.0; 6]
        } else {
            drawing_signs(seed, i)
        };
        // A stated nominal is read off the same drawing: the error applies to it too.
        let translation_m = n
            .translation_m
            .unwrap_or([0, 1, 2].map(|k| spec.translation_m[k] + tape[k]));
        let translation_m =
            [0, 1, 2].map(|k| translation_m[k] + gross.translation_m * signs[3 + k]);
        let rotation_deg = n.rotation_deg.unwrap_or(
            spec.rotation_deg
                .map(|a| round_to(a, model.rotation_rounding_deg)),
        );
        let angle_error = [gross.tilt_deg, gross.tilt_deg, gross.yaw_deg];
        let rotation_deg = [0, 1, 2].map(|k| rotation_deg[k] + angle_error[k] * signs[k]);
        sensors.push(SensorDescription {
            name: spec.name.clone(),
            kind: spec.kind,
            translation_m,
            translation_sigma_m: n
                .translation_sigma_m
                .unwrap_or([model.translation_sigma_m; 3]),
            rotation_deg,
            rotation_sigma_deg: n.rotation_sigma_deg.unwrap_or(model.rotation_sigma_deg),
            lidar: spec
                .lidar
                .as_ref()
                .zip(datasheet_layers)
                .map(|(l, layers)| lidar_datasheet(l, layers, &n, model)),
            camera: spec.camera.as_ref().map(|c| camera_datasheet(c, &n, model)),
        });
    }
    OperatorDraw {
        nominal: RigDescription {
            sensors,
            targets: truth.targets.clone(),
            ground_height_m: truth.ground.height_m,
        },
        truth,
    }
}

fn round_to(v: f64, step: f64) -> f64 {
    if step > 0.0 {
        (v / step).round() * step
    } else {
        v
    }
}

fn lidar_datasheet(
    m: &LidarModel,
    datasheet_layers: Vec<f64>,
    n: &super::NominalSpec,
    op: &OperatorModel,
) -> LidarDatasheet {
    LidarDatasheet {
        layers_elevation_deg: n.layers_elevation_deg.clone().unwrap_or(datasheet_layers),
        layers_elevation_sigma_deg: n
            .layers_elevation_sigma_deg
            .unwrap_or(op.layer_elevation_sigma_deg),
        vertical_divergence_deg: m.vertical_divergence_deg,
        horizontal_divergence_deg: m.horizontal_divergence_deg,
        azimuth_min_deg: m.azimuth_min_deg,
        azimuth_max_deg: m.azimuth_max_deg,
        azimuth_step_deg: m.azimuth_step_deg,
        min_range_m: m.min_range_m,
        max_range_m: m.max_range_m,
        range_accuracy_m: n.range_accuracy_m.unwrap_or(op.lidar_range_accuracy_m),
        range_resolution_m: m.range_quantization_m,
        echo_separation_m: m.echo_separation_m,
    }
}

/// `truth` is the drawn camera.
fn camera_datasheet(
    truth: &CameraModel,
    n: &super::NominalSpec,
    op: &OperatorModel,
) -> CameraDatasheet {
    let centre = [
        (f64::from(truth.width_px) - 1.0) / 2.0,
        (f64::from(truth.height_px) - 1.0) / 2.0,
    ];
    let has_distortion = truth.distortion.iter().any(|k| *k != 0.0);
    let (pp, pp_sigma, distortion, distortion_sigma) = if op.perfect {
        (
            truth.principal_point_px,
            [op.principal_point_sigma_px; 2],
            truth.distortion,
            [0.0; 5],
        )
    } else {
        // The sensor centre, stated with the operator's σ — also where the scenario itself puts the true point
        // off centre (an offset the operator was not told).
        let sigma = [op.principal_point_sigma_px; 2];
        let dist_sigma = if has_distortion {
            op.distortion_sigma
        } else {
            [0.0; 5]
        };
        (centre, sigma, [0.0; 5], dist_sigma)
    };
    CameraDatasheet {
        width_px: truth.width_px,
        height_px: truth.height_px,
        focal_mm: n
            .focal_mm
            .unwrap_or(round_to(truth.focal_mm, op.focal_rounding_mm)),
        focal_sigma_mm: n.focal_sigma_mm.unwrap_or(op.focal_sigma_mm),
        pixel_pitch_um: n.pixel_pitch_um.unwrap_or(truth.pixel_pitch_um),
        pixel_pitch_sigma_um: n.pixel_pitch_sigma_um.unwrap_or([0.0; 2]),
        principal_point_px: n.principal_point_px.unwrap_or(pp),
        principal_point_sigma_px: n.principal_point_sigma_px.unwrap_or(pp_sigma),
        distortion: n.distortion.unwrap_or(distortion),
        distortion_sigma: n.distortion_sigma.unwrap_or(distortion_sigma),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{DrawingError, LoadedScenario};

    fn paper() -> Scenario {
        LoadedScenario::load("paper")
            .unwrap_or_else(|e| panic!("{e}"))
            .scenario
    }

    #[test]
    fn a_wrong_drawing_moves_every_nominal_by_its_magnitude_in_seeded_directions() {
        let sc = paper();
        let right = OperatorModel::default();
        let wrong = OperatorModel {
            drawing_error: DrawingError {
                yaw_deg: 20.0,
                tilt_deg: 4.0,
                translation_m: 0.1,
            },
            ..OperatorModel::default()
        };
        let mut signs = std::collections::BTreeSet::new();
        for seed in 0..4 {
            let a = draw(&sc, &right, seed);
            let b = draw(&sc, &wrong, seed);
            // Only the nominal poses change: the truth and the stated σ stay.
            assert_eq!(a.truth, b.truth);
            for (x, y) in a.nominal.sensors.iter().zip(&b.nominal.sensors) {
                assert_eq!(x.rotation_sigma_deg, y.rotation_sigma_deg);
                assert_eq!(x.translation_sigma_m, y.translation_sigma_m);
                let dr = [0, 1, 2].map(|k| y.rotation_deg[k] - x.rotation_deg[k]);
                let dt = [0, 1, 2].map(|k| y.translation_m[k] - x.translation_m[k]);
                for (d, m) in dr.iter().zip([4.0, 4.0, 20.0]) {
                    assert!((d.abs() - m).abs() < 1e-9, "{dr:?}");
                }
                for d in dt {
                    assert!((d.abs() - 0.1).abs() < 1e-9, "{dt:?}");
                }
                signs.insert(dr[2] > 0.0);
            }
        }
        assert_eq!(signs.len(), 2, "the yaw errors all went one way");
        // None by default, and a default drawing error is not written into the manifest's scenario.
        assert!(right.drawing_error.is_none());
        let json = serde_json::to_string(&right).unwrap();
        assert!(!json.contains("drawing_error"), "{json}");
    }

    #[test]
    fn the_tape_errs_by_its_sigma_and_the_draw_repeats_per_seed() {
        let sc = paper();
        let op = OperatorModel::default();
        let mut errors = Vec::new();
        for seed in 0..200 {
            let d = draw(&sc, &op, seed);
            assert_eq!(d, draw(&sc, &op, seed));
            for (n, t) in d.nominal.sensors.iter().zip(&d.truth.sensors) {
                assert_eq!(n.translation_sigma_m, [0.01; 3]);
                for k in 0..3 {
                    errors.push(n.translation_m[k] - t.translation_m[k]);
                }
            }
        }
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        assert!((rms / 0.01 - 1.0).abs() < 0.06, "tape RMS {rms}");
        assert_ne!(draw(&sc, &op, 1).nominal, draw(&sc, &op, 2).nominal);
    }

    #[test]
    fn the_principal_point_is_drawn_off_centre_and_the_nominal_is_the_centre() {
        let sc = paper();
        let d = draw(&sc, &OperatorModel::default(), 3);
        let cam = d.nominal.sensor("camera").and_then(|s| s.camera.clone());
        let cam = cam.unwrap_or_else(|| panic!("no camera"));
        assert_eq!(cam.principal_point_px, [359.5, 287.5]);
        assert_eq!(cam.principal_point_sigma_px, [5.0, 5.0]);
        let truth = d.truth.sensor("camera").and_then(|s| s.camera.clone());
        let truth = truth.unwrap_or_else(|| panic!("no camera"));
        assert_ne!(truth.principal_point_px, [359.5, 287.5]);
        // The lens marking, the design angles, no distortion stated for a distortion-free lens.
        assert_eq!(cam.focal_mm, 6.0);
        assert_eq!(cam.distortion_sigma, [0.0; 5]);
        let lidar = d.nominal.sensor("lidar_left").map(|s| s.rotation_deg);
        assert_eq!(lidar, Some([0.0, 0.0, 45.0]));
    }

    #[test]
    fn a_distorted_lens_is_stated_undistorted_with_a_sigma() {
        let mut sc = paper();
        for s in &mut sc.sensors {
            if let Some(c) = s.camera.as_mut() {
                c.distortion = [-0.2, 0.05, 0.0, 0.0, 0.0];
            }
        }
        let d = draw(&sc, &OperatorModel::default(), 0);
        let cam = d.nominal.sensor("camera").and_then(|s| s.camera.clone());
        let cam = cam.unwrap_or_else(|| panic!("no camera"));
        assert_eq!(cam.distortion, [0.0; 5]);
        assert!(cam.estimates_distortion());
    }

    #[test]
    fn a_perfect_operator_states_the_truth_but_not_the_angles() {
        let sc = paper();
        let d = draw(&sc, &OperatorModel::perfect(), 5);
        for (n, t) in d.nominal.sensors.iter().zip(&sc.sensors) {
            assert_eq!(n.translation_m, t.translation_m);
            assert_ne!(n.rotation_deg, t.rotation_deg);
        }
        assert_eq!(d.truth, sc);
    }

    #[test]
    fn stated_values_override_the_draw() {
        let mut sc = paper();
        sc.sensors[0].nominal = Some(super::super::NominalSpec {
            translation_m: Some([1.0, 2.0, 3.0]),
            translation_sigma_m: Some([0.05; 3]),
            range_accuracy_m: Some(0.02),
            ..Default::default()
        });
        let d = draw(&sc, &OperatorModel::default(), 0);
        let s = &d.nominal.sensors[0];
        assert_eq!(s.translation_m, [1.0, 2.0, 3.0]);
        assert_eq!(s.translation_sigma_m, [0.05; 3]);
        assert_eq!(s.lidar.as_ref().map(|l| l.range_accuracy_m), Some(0.02));
        assert!(
            d.nominal.problems().is_empty(),
            "{:?}",
            d.nominal.problems()
        );
    }
}
