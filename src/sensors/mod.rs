//! Sensor simulators: they read a [`crate::scene::Scene`] and produce what a real sensor records.

pub mod lidar;
