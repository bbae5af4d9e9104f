//! # rigcal — extrinsic calibration of a two-lidar + CCD-camera vehicle rig
//!
//! The pipeline, one module per arrow, each boundary a file format:
//!
//! ```text
//! scenario (TOML) → scene (glTF) → sensors (lidar, camera) → dataset (files) → solve → verify
//! ```
//!
//! ## Conventions (docs/conventions.md)
//! * Vehicle frame DIN 70000: x forward, y left, z up, origin at the rear-axle centre on the ground.
//! * Sensor frames x forward, y left, z up; camera optical frame x right, y down, z forward.
//! * `R = Rz(yaw)·Ry(pitch)·Rx(roll)`; radians in code, degrees in files.
//! * Pixels: u right, v down, (0, 0) is the centre of the top-left pixel.
//! * Transforms are named `a_from_b`: `point_in_a = a_from_b * point_in_b`.
//! * f64 for geometry; f32 only where the GPU or a BVH wants it.
//!
//! `solve` reads only what a real rig records and never imports the simulator (`scene`, `sensors`).

pub mod calibration;
pub mod dataset;
pub mod export;
pub mod generate;
pub mod geometry;
pub mod outputs;
pub mod pinhole;
pub mod plot;
pub mod progress;
pub mod rig;
pub mod scenario;
pub mod scene;
pub mod seeds;
pub mod sensors;
pub mod solve;
pub mod stats;
pub mod stress;
pub mod validate;
pub mod verify;
